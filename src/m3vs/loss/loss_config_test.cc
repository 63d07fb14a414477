#include "m3vs/loss/loss_config.h"

#include <gtest/gtest.h>

#include <cctype>
#include <filesystem>
#include <map>

#include "m3vs/util/errors.h"
#include "m3vs/util/file_utils.h"

#include "tests/testing.h"

namespace m3vs::loss {
namespace {

namespace fs = std::filesystem;

// Reads the flat JSON objects of configs/ ({"key": scalar or [numbers], ...}) into key -> text the
// way m3vs::io::FlatConfig does (arrays comma-separated, booleans true/false). Test-only: the loss
// module itself must not depend on a JSON library.
std::map<std::string, std::string> ReadFlatJson(const fs::path& path) {
  const std::string s = ReadFileToString(path);
  std::map<std::string, std::string> out;
  size_t i = 0;
  const auto skip = [&] {
    while (i < s.size() && (std::isspace(static_cast<unsigned char>(s[i])) || s[i] == ',')) ++i;
  };
  const auto string_at = [&] {
    EXPECT_EQ(s[i], '"') << path;
    const size_t end = s.find('"', i + 1);
    std::string v = s.substr(i + 1, end - i - 1);
    i = end + 1;
    return v;
  };
  skip();
  EXPECT_EQ(s[i++], '{') << path;
  while (true) {
    skip();
    if (i >= s.size() || s[i] == '}') break;
    const std::string key = string_at();
    skip();
    EXPECT_EQ(s[i++], ':') << path << " " << key;
    skip();
    std::string value;
    if (s[i] == '"') {
      value = string_at();
    } else if (s[i] == '[') {
      const size_t end = s.find(']', i);
      for (char c : s.substr(i + 1, end - i - 1)) {
        if (!std::isspace(static_cast<unsigned char>(c))) value += c;
      }
      i = end + 1;
    } else {
      const size_t end = s.find_first_of(",}\n", i);
      value = s.substr(i, end - i);
      i = end;
    }
    EXPECT_TRUE(out.emplace(key, value).second) << path << ": duplicate " << key;
  }
  return out;
}

std::map<std::string, LossOptions> AllConfigs() {
  std::map<std::string, LossOptions> configs;
  for (const auto& e : fs::recursive_directory_iterator(testing::SourceDir() / "configs")) {
    if (e.path().extension() != ".json") continue;
    LossOptions o;
    ApplyLossConfig(ReadFlatJson(e.path()), &o);
    configs[fs::relative(e.path(), testing::SourceDir() / "configs").string()] = o;
  }
  return configs;
}

TEST(LossConfig, EveryConfigFileAppliesAndMatchesItsAblation) {
  const auto c = AllConfigs();
  ASSERT_GE(c.size(), 12u);
  const auto& b = c.at("ablation/loss_B.json");
  EXPECT_TRUE(b.photo.enabled);
  EXPECT_FALSE(b.photo.gradient_enabled || b.ssim.enabled || b.smooth.enabled || b.feature.enabled);
  const auto& bg = c.at("ablation/loss_B_G.json");
  EXPECT_TRUE(bg.photo.gradient_enabled);
  EXPECT_FALSE(bg.ssim.enabled);
  EXPECT_TRUE(c.at("ablation/loss_B_G_SSIM.json").ssim.enabled);
  EXPECT_FALSE(c.at("ablation/loss_B_G_SSIM.json").smooth.enabled);
  EXPECT_TRUE(c.at("ablation/loss_B_G_SSIM_Smooth.json").smooth.enabled);
  EXPECT_FALSE(c.at("ablation/loss_B_G_SSIM_Smooth.json").feature.enabled);
  EXPECT_EQ(c.at("ablation/vgg_15.json").RequiredVggLayers(), (std::vector<int>{15}));
  EXPECT_EQ(c.at("ablation/vgg_8_15_22_29.json").RequiredVggLayers(),
            (std::vector<int>{8, 15, 22, 29}));
  // The paper's config is the default options.
  const LossOptions defaults;
  EXPECT_EQ(c.at("paper.json").ToString(), defaults.ToString());
  EXPECT_EQ(c.at("ablation/loss_multi_metric.json").ToString(), defaults.ToString());
  EXPECT_EQ(c.at("release.json").ToString(), LossOptions::Release().ToString());
  EXPECT_TRUE(c.at("supervised_mvsnet.json").supervised.enabled);
  EXPECT_FALSE(c.at("supervised_mvsnet.json").photo.enabled);
}

TEST(LossConfig, SettersParseAndRejectBadValues) {
  LossOptions o;
  SetLossOption("loss.photo.weight", "0.5", &o);
  SetLossOption("loss.ssim.enabled", "false", &o);
  SetLossOption("loss.ssim.window", "box3", &o);
  SetLossOption("loss.feature.layers", "[8, 29]", &o);
  EXPECT_DOUBLE_EQ(o.photo.weight, 0.5);
  EXPECT_FALSE(o.ssim.enabled);
  EXPECT_EQ(o.ssim.window, SsimWindow::kBox3);
  ASSERT_EQ(o.feature.layers.size(), 2u);
  EXPECT_DOUBLE_EQ(o.feature.layers[0].weight, 0.2);  // the paper's beta for layer 8
  SetLossOption("loss.feature.weights", "1.5,2", &o);
  EXPECT_DOUBLE_EQ(o.feature.layers[1].weight, 2.0);
  EXPECT_THROW(SetLossOption("loss.feature.weights", "1", &o), InvalidArgument);
  EXPECT_THROW(SetLossOption("loss.photo.weight", "abc", &o), InvalidArgument);
  EXPECT_THROW(SetLossOption("loss.photo.enabled", "yes", &o), InvalidArgument);
  EXPECT_THROW(SetLossOption("loss.photo.penalty", "l2", &o), InvalidArgument);
  EXPECT_THROW(SetLossOption("loss.feature.layers", "8.5", &o), InvalidArgument);
  EXPECT_THROW(SetLossOption("loss.nope", "1", &o), InvalidArgument);

  // The preset applies first, whatever the key order; non-loss keys are ignored; Check() runs.
  LossOptions p;
  ApplyLossConfig({{"loss.ssim.mode", "windowed"}, {"loss.preset", "release"}, {"model.x", "1"}},
                  &p);
  EXPECT_EQ(p.ssim.mode, SsimMode::kWindowed);
  EXPECT_EQ(p.photo.penalty, Penalty::kSmoothL1);
  LossOptions q;
  EXPECT_THROW(ApplyLossConfig({{"loss.feature.layers", "7"}}, &q), InvalidArgument);
}

TEST(LossOptions, CheckRejectsBadValues) {
  LossOptions o;
  EXPECT_NO_THROW(o.Check());
  o.feature.layers = {{15, 0.8}, {15, 0.4}};
  EXPECT_THROW(o.Check(), InvalidArgument);
  o = LossOptions();
  o.photo.weight = -1;
  EXPECT_THROW(o.Check(), InvalidArgument);
  o = LossOptions();
  o.photo.enabled = o.ssim.enabled = o.smooth.enabled = o.feature.enabled = false;
  EXPECT_THROW(o.Check(), InvalidArgument);
  o.supervised.enabled = true;
  EXPECT_NO_THROW(o.Check());
  EXPECT_NE(LossOptions().ToString().find("layers=[8:0.2, 15:0.8, 22:0.4]"), std::string::npos);
}

TEST(LossConfig, DocsListEveryKey) {
  const std::string doc = ReadFileToString(testing::SourceDir() / "docs" / "loss.md");
  for (const auto& key : LossConfigKeys()) {
    EXPECT_NE(doc.find("`" + key + "`"), std::string::npos) << key << " missing in docs/loss.md";
  }
}

}  // namespace
}  // namespace m3vs::loss
