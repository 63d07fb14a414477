#include "m3vs/train/training_data.h"

#include "m3vs/util/errors.h"

namespace m3vs::train {
namespace {

data::ViewOptions ViewsOf(const TrainConfig& c, int views) {
  data::ViewOptions v;
  static_cast<geometry::ViewOptions&>(v) = c.data.view;
  v.num_views = views;
  v.resolution.max_width = static_cast<int>(c.data.max_width);
  v.resolution.max_height = static_cast<int>(c.data.max_height);
  return v;
}

data::OpenDatasetOptions RootOptions(const TrainConfig& c, int views, const std::string& list) {
  data::OpenDatasetOptions o;
  o.root = c.data.root;
  o.format = ToDatasetFormat(c.data.format);
  o.list = list;
  o.views = ViewsOf(c, views);
  return o;
}

}  // namespace

data::DatasetFormat ToDatasetFormat(DataFormat format) {
  switch (format) {
    case DataFormat::kAuto:
      return data::DatasetFormat::kAuto;
    case DataFormat::kDtu:
      return data::DatasetFormat::kDtuTraining;
    case DataFormat::kScans:
      return data::DatasetFormat::kScans;
    case DataFormat::kBlendedMvs:
      return data::DatasetFormat::kBlendedMvs;
  }
  throw InvalidArgument("data.format: unknown value");
}

TrainingData MakeTrainingData(const TrainConfig& c) {
  data::OpenDatasetOptions o = RootOptions(c, c.data.view.num_views, c.data.train_list);
  for (const auto& s : c.data.scans) o.scans.push_back(s);
  o.scans_weight = c.data.scans_weight;
  o.crop_width = static_cast<int>(c.data.crop_width);
  o.crop_height = static_cast<int>(c.data.crop_height);
  o.crops_per_view = static_cast<int>(c.data.crops_per_view);
  o.crop_seed = c.train.seed;
  data::OpenedDataset opened = data::OpenDataset(o);
  return {std::move(opened.dataset), std::move(opened.description)};
}

std::optional<TrainingData> MakeValidationData(const TrainConfig& c) {
  if (c.data.root.empty() || c.data.val_list.empty()) return std::nullopt;
  data::OpenDatasetOptions o = RootOptions(c, static_cast<int>(c.data.val_views), c.data.val_list);
  o.required = false;
  data::OpenedDataset opened = data::OpenDataset(o);
  if (!opened.dataset) return std::nullopt;
  TrainingData out;
  out.description = c.data.root + " (" + c.data.val_list +
                    "): " + std::to_string(opened.dataset->size()) + " validation samples\n";
  out.dataset = std::move(opened.dataset);
  return out;
}

}  // namespace m3vs::train
