#include "m3vs/io/mvsnet_cam.h"

#include <Eigen/Core>
#include <algorithm>
#include <cmath>
#include <ostream>
#include <set>
#include <sstream>

#include "m3vs/io/text_tokens.h"
#include "m3vs/util/errors.h"
#include "m3vs/util/file_utils.h"

namespace m3vs::io {

namespace fs = std::filesystem;

namespace {

std::string Quote(std::string_view token) {
  constexpr size_t kMaxShown = 40;
  if (token.size() > kMaxShown) return "'" + std::string(token.substr(0, kMaxShown)) + "...'";
  return "'" + std::string(token) + "'";
}

double NumberAt(const std::vector<TextToken>& tokens,
                size_t i,
                const fs::path& path,
                const std::string& what) {
  double value = 0.0;
  if (!ParseFiniteDouble(tokens[i].text, &value)) {
    throw FormatError(path,
                      tokens[i].line,
                      "expected a finite number for " + what + ", found " + Quote(tokens[i].text));
  }
  return value;
}

void CheckFiniteCamera(const MvsCamera& camera) {
  bool finite = camera.cam_from_world.allFinite() && camera.K.allFinite() &&
                std::isfinite(camera.depth_min) && std::isfinite(camera.depth_interval);
  if (camera.depth_num) finite = finite && std::isfinite(*camera.depth_num);
  if (camera.depth_max) finite = finite && std::isfinite(*camera.depth_max);
  if (!finite) throw InvalidArgument("WriteMvsCamera: the camera has non-finite values");
  if (camera.depth_max && !camera.depth_num) {
    throw InvalidArgument("WriteMvsCamera: depth_max requires depth_num (31-token layout)");
  }
}

}  // namespace

Eigen::Vector3d MvsCamera::Center() const {
  const Eigen::Matrix3d R = cam_from_world.topLeftCorner<3, 3>();
  const Eigen::Vector3d t = cam_from_world.topRightCorner<3, 1>();
  return -R.transpose() * t;
}

MvsCamera MvsCamera::Scaled(double sx, double sy) const {
  MvsCamera out = *this;
  out.K.row(0) *= sx;
  out.K.row(1) *= sy;
  return out;
}

MvsCamera MvsCamera::Cropped(double x0, double y0) const {
  MvsCamera out = *this;
  out.K(0, 2) -= x0;
  out.K(1, 2) -= y0;
  return out;
}

bool MvsCamera::SamePose(const MvsCamera& other, double tolerance) const {
  const double scale = std::max(
      {1.0, cam_from_world.cwiseAbs().maxCoeff(), other.cam_from_world.cwiseAbs().maxCoeff()});
  return (cam_from_world - other.cam_from_world).cwiseAbs().maxCoeff() <= tolerance * scale;
}

MvsCamera ParseMvsCamera(const std::string& text, const fs::path& path) {
  const std::vector<TextToken> tokens = Tokenize(text);
  if (tokens.size() < 29) {
    const int line = tokens.empty() ? LastLine(text) : tokens.back().line;
    throw FormatError(
        path,
        line,
        "expected 29, 30 or 31 tokens ('extrinsic', 16 numbers, 'intrinsic', 9 "
        "numbers, depth_min depth_interval [depth_num [depth_max]]), file ends after " +
            std::to_string(tokens.size()));
  }
  if (tokens.size() > 31) {
    throw FormatError(path,
                      tokens[31].line,
                      "expected at most 31 tokens, found extra token " + Quote(tokens[31].text) +
                          " (" + std::to_string(tokens.size()) + " tokens in total)");
  }
  if (tokens[0].text != "extrinsic") {
    throw FormatError(
        path, tokens[0].line, "expected keyword 'extrinsic', found " + Quote(tokens[0].text));
  }
  if (tokens[17].text != "intrinsic") {
    throw FormatError(path,
                      tokens[17].line,
                      "expected keyword 'intrinsic' after the 16 extrinsic numbers, found " +
                          Quote(tokens[17].text));
  }
  MvsCamera camera;
  for (int i = 0; i < 16; ++i) {
    camera.cam_from_world(i / 4, i % 4) =
        NumberAt(tokens, 1 + i, path, "extrinsic element " + std::to_string(i));
  }
  for (int i = 0; i < 9; ++i) {
    camera.K(i / 3, i % 3) =
        NumberAt(tokens, 18 + i, path, "intrinsic element " + std::to_string(i));
  }
  const Eigen::RowVector4d bottom = camera.cam_from_world.row(3);
  if ((bottom - Eigen::RowVector4d(0, 0, 0, 1)).cwiseAbs().maxCoeff() > 1e-6) {
    throw FormatError(path,
                      tokens[13].line,
                      "expected the last extrinsic row to be '0 0 0 1' (world->camera [R|t])");
  }
  camera.depth_min = NumberAt(tokens, 27, path, "depth_min");
  camera.depth_interval = NumberAt(tokens, 28, path, "depth_interval");
  if (tokens.size() >= 30) camera.depth_num = NumberAt(tokens, 29, path, "depth_num");
  if (tokens.size() >= 31) camera.depth_max = NumberAt(tokens, 30, path, "depth_max");
  return camera;
}

MvsCamera ReadMvsCamera(const fs::path& path) {
  return ParseMvsCamera(ReadFileToString(path), path);
}

void WriteMvsCamera(const fs::path& path, const MvsCamera& camera) {
  CheckFiniteCamera(camera);
  std::ostringstream ss;
  ss << "extrinsic\n";
  for (int r = 0; r < 4; ++r) {
    for (int c = 0; c < 4; ++c) ss << (c ? " " : "") << FormatDouble(camera.cam_from_world(r, c));
    ss << "\n";
  }
  ss << "\nintrinsic\n";
  for (int r = 0; r < 3; ++r) {
    for (int c = 0; c < 3; ++c) ss << (c ? " " : "") << FormatDouble(camera.K(r, c));
    ss << "\n";
  }
  ss << "\n" << FormatDouble(camera.depth_min) << " " << FormatDouble(camera.depth_interval);
  if (camera.depth_num) ss << " " << FormatDouble(*camera.depth_num);
  if (camera.depth_max) ss << " " << FormatDouble(*camera.depth_max);
  ss << "\n";
  const std::string text = ss.str();
  WriteStreamAtomically(path, [&](std::ostream& out) { out << text; });
}

const ViewPair* PairFile::Find(int ref_id) const {
  for (const ViewPair& view : views) {
    if (view.ref_id == ref_id) return &view;
  }
  return nullptr;
}

PairFile ParsePairFile(const std::string& text, const fs::path& path) {
  const std::vector<TextToken> tokens = Tokenize(text);
  size_t pos = 0;
  auto next = [&](const std::string& what) -> const TextToken& {
    if (pos >= tokens.size()) {
      throw FormatError(path, LastLine(text), "unexpected end of file, expected " + what);
    }
    return tokens[pos++];
  };
  auto next_count = [&](const std::string& what, int64_t max_value) -> int64_t {
    const TextToken& t = next(what);
    int64_t value = 0;
    if (!ParseInt64(t.text, &value)) {
      throw FormatError(path, t.line, "expected an integer " + what + ", found " + Quote(t.text));
    }
    if (value < 0) {
      throw FormatError(
          path, t.line, "expected a non-negative " + what + ", found " + Quote(t.text));
    }
    if (value > max_value) {
      throw FormatError(path,
                        t.line,
                        what + " " + std::to_string(value) + " is larger than the file can hold (" +
                            std::to_string(max_value) + " at most)");
    }
    return value;
  };
  constexpr int64_t kMaxId = 1 << 30;
  // Each view needs at least two tokens (ref id, source count), each source two (id, score).
  const int64_t num_views =
      next_count("view count", tokens.empty() ? 0 : static_cast<int64_t>(tokens.size() - 1) / 2);
  PairFile pairs;
  pairs.views.reserve(num_views);
  std::set<int> seen;
  for (int64_t v = 0; v < num_views; ++v) {
    ViewPair view;
    const int line = pos < tokens.size() ? tokens[pos].line : LastLine(text);
    view.ref_id = static_cast<int>(next_count("reference view id", kMaxId));
    if (!seen.insert(view.ref_id).second) {
      throw FormatError(path,
                        line,
                        "reference view " + std::to_string(view.ref_id) +
                            " appears twice (expected each view once)");
    }
    const int64_t available =
        static_cast<int64_t>(tokens.size() - std::min(pos + 1, tokens.size()));
    const int64_t n = next_count("source count of view " + std::to_string(view.ref_id),
                                 std::max<int64_t>(0, available / 2));
    view.sources.reserve(n);
    for (int64_t s = 0; s < n; ++s) {
      const int src = static_cast<int>(next_count("source view id", kMaxId));
      const TextToken& t = next("score");
      double score = 0.0;
      if (!ParseFiniteDouble(t.text, &score)) {
        throw FormatError(path, t.line, "expected a finite score, found " + Quote(t.text));
      }
      view.sources.emplace_back(src, score);
    }
    pairs.views.push_back(std::move(view));
  }
  if (pos < tokens.size()) {
    throw FormatError(path,
                      tokens[pos].line,
                      "expected end of file after " + std::to_string(num_views) + " views, found " +
                          Quote(tokens[pos].text));
  }
  return pairs;
}

PairFile ReadPairFile(const fs::path& path) { return ParsePairFile(ReadFileToString(path), path); }

void WritePairFile(const fs::path& path, const PairFile& pairs) {
  std::ostringstream ss;
  ss << pairs.views.size() << "\n";
  for (const ViewPair& view : pairs.views) {
    CheckArg(view.ref_id >= 0, "WritePairFile: negative reference id");
    ss << view.ref_id << "\n" << view.sources.size();
    for (const auto& [src, score] : view.sources) {
      CheckArg(src >= 0, "WritePairFile: negative source id");
      CheckArg(std::isfinite(score), "WritePairFile: non-finite score");
      ss << " " << src << " " << FormatDouble(score);
    }
    ss << "\n";
  }
  const std::string text = ss.str();
  WriteStreamAtomically(path, [&](std::ostream& out) { out << text; });
}

}  // namespace m3vs::io
