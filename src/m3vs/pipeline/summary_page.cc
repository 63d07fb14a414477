#include "m3vs/pipeline/summary_page.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <ostream>
#include <sstream>
#include <vector>

#include "m3vs/io/layout.h"
#include "m3vs/io/mvsnet_cam.h"
#include "m3vs/util/errors.h"
#include "m3vs/util/file_utils.h"
#include "m3vs/util/logging.h"

namespace m3vs::pipeline {

namespace fs = std::filesystem;

void CloudViewerOptions::Check() const {
  if (max_points < 1) throw InvalidArgument("viewer max_points must be at least 1");
  if (view_rotation && !view_rotation->allFinite()) {
    throw InvalidArgument("viewer view_rotation must be finite");
  }
}

namespace {

// Canvas background of the 3D view; viewer.js and scripts/check-summary-page.sh use the same.
constexpr const char* kViewerBackground = "#181a20";

std::string Html(const std::string& text) {
  std::string out;
  out.reserve(text.size());
  for (char c : text) {
    switch (c) {
      case '&':
        out += "&amp;";
        break;
      case '<':
        out += "&lt;";
        break;
      case '>':
        out += "&gt;";
        break;
      case '"':
        out += "&quot;";
        break;
      default:
        out += c;
    }
  }
  return out;
}

// Streams base64 of `bytes` without building the whole string (cloud.js runs to megabytes).
void WriteBase64(std::ostream& out, const std::vector<uint8_t>& bytes) {
  static const char* kDigits = "ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
  std::string chunk;
  chunk.reserve(1 << 16);
  for (size_t i = 0; i < bytes.size(); i += 3) {
    const size_t n = std::min<size_t>(3, bytes.size() - i);
    const uint32_t v = (uint32_t(bytes[i]) << 16) | (n > 1 ? uint32_t(bytes[i + 1]) << 8 : 0) |
                       (n > 2 ? uint32_t(bytes[i + 2]) : 0);
    chunk += kDigits[(v >> 18) & 63];
    chunk += kDigits[(v >> 12) & 63];
    chunk += n > 1 ? kDigits[(v >> 6) & 63] : '=';
    chunk += n > 2 ? kDigits[v & 63] : '=';
    if (chunk.size() + 4 > chunk.capacity()) {
      out << chunk;
      chunk.clear();
    }
  }
  out << chunk;
}

std::string Number(double v) {
  char b[32];
  std::snprintf(b, sizeof(b), "%.9g", v);  // round-trips a float
  return b;
}

// The first view's world->camera rotation, so that the 3D view opens like preview/cloud.png.
std::optional<Eigen::Matrix3d> FirstCameraRotation(const ReconstructReport& r,
                                                   const std::vector<std::string>& views) {
  if (views.empty()) return std::nullopt;
  try {
    const fs::path path = io::ScanLayout{r.scan}.CameraPath(std::stoi(views.front()));
    if (!fs::exists(path)) return std::nullopt;
    return io::ReadMvsCamera(path).cam_from_world.topLeftCorner<3, 3>().eval();
  } catch (const std::exception& e) {  // a view name that is no number, a malformed cam.txt
    LogWarning("summary page: the 3D view starts from the default direction (" +
               std::string(e.what()) + ")");
    return std::nullopt;
  }
}

std::vector<std::string> PreviewViews(const fs::path& out) {
  std::vector<std::string> views;
  for (const int id : io::DepthsLayout{out}.ListViews()) views.push_back(io::ViewFileStem(id));
  if (views.size() > 3) views = {views[0], views[views.size() / 2], views.back()};
  return views;
}

}  // namespace

int64_t WriteCloudViewer(const io::PointCloud& cloud,
                         const fs::path& dir,
                         const CloudViewerOptions& options) {
  options.Check();
  std::vector<size_t> finite;
  finite.reserve(cloud.size());
  for (size_t i = 0; i < cloud.size(); ++i) {
    if (cloud.points[i].allFinite()) finite.push_back(i);
  }
  // An even stride over the cloud (in fusion order: view by view, row by row) thins it
  // uniformly and gives the same page for the same cloud.
  const int64_t total = static_cast<int64_t>(finite.size());
  const int64_t n = std::min(total, options.max_points);
  std::vector<size_t> keep(n);
  for (int64_t i = 0; i < n; ++i) keep[i] = finite[i * total / n];

  Eigen::Vector3f lo = Eigen::Vector3f::Zero(), hi = Eigen::Vector3f::Zero();
  if (n > 0) {
    lo = hi = cloud.points[keep[0]];
    for (size_t i : keep) {
      lo = lo.cwiseMin(cloud.points[i]);
      hi = hi.cwiseMax(cloud.points[i]);
    }
  }
  const bool has_colors = cloud.colors.size() == cloud.size() && n > 0;
  std::vector<uint8_t> positions(6 * n), colors(has_colors ? 3 * n : 0);
  for (int64_t i = 0; i < n; ++i) {
    const Eigen::Vector3f& p = cloud.points[keep[i]];
    for (int k = 0; k < 3; ++k) {
      const double extent = double(hi[k]) - lo[k];
      const double t = extent > 0 ? (double(p[k]) - lo[k]) / extent : 0.0;
      const auto q = static_cast<uint16_t>(std::clamp(std::lround(t * 65535.0), 0L, 65535L));
      positions[6 * i + 2 * k] = q & 0xff;  // little-endian
      positions[6 * i + 2 * k + 1] = q >> 8;
    }
    if (has_colors) {
      for (int k = 0; k < 3; ++k) colors[3 * i + k] = cloud.colors[keep[i]][k];
    }
  }

  // The body is JSON (tests and tools parse it as such); a <script src> assignment, since a page
  // opened from file:// may not fetch() its own files.
  WriteStreamAtomically(dir / "cloud.js", [&](std::ostream& o) {
    o << "// m3vs fused cloud for viewer.js (docs/report.md): uint16 positions over [min, max],\n"
         "// uint8 RGB, base64.\nwindow.M3VS_CLOUD = {\"format\": \"m3vs-cloud-1\", \"count\": "
      << n << ", \"total\": " << total << ",\n\"min\": [" << Number(lo.x()) << ", "
      << Number(lo.y()) << ", " << Number(lo.z()) << "], \"max\": [" << Number(hi.x()) << ", "
      << Number(hi.y()) << ", " << Number(hi.z()) << "],\n";
    if (options.view_rotation) {
      const Eigen::Matrix3d& R = *options.view_rotation;
      o << "\"view\": [";
      for (int row = 0; row < 3; ++row) {
        o << (row ? ", [" : "[") << Number(R(row, 0)) << ", " << Number(R(row, 1)) << ", "
          << Number(R(row, 2)) << "]";
      }
      o << "],\n";
    }
    o << "\"colors\": ";
    if (has_colors) {
      o << "\"";
      WriteBase64(o, colors);
      o << "\"";
    } else {
      o << "null";
    }
    o << ",\n\"positions\": \"";
    WriteBase64(o, positions);
    o << "\"};\n";
  });
  WriteStreamAtomically(dir / "viewer.js", [](std::ostream& o) { o << ViewerScript(); });
  return n;
}

void WriteSummaryPages(const ReconstructReport& r,
                       const std::string& title,
                       const std::string& notes,
                       const SummaryPageOptions& options) {
  options.viewer.Check();
  const std::string table = SummaryTable(r);
  const auto rows = SummaryRows(r);
  const std::vector<std::string> views = PreviewViews(r.out);

  // The 3D view; the cloud was written by Reconstruct, so a read error is a real error.
  int64_t shown = 0;
  if (!r.cloud.empty() && fs::exists(r.cloud)) {
    CloudViewerOptions vo = options.viewer;
    if (!vo.view_rotation) vo.view_rotation = FirstCameraRotation(r, views);
    shown = WriteCloudViewer(io::ReadPly(r.cloud), r.out / "viewer", vo);
  }
  if (shown == 0) {  // no stale viewer from an earlier run into the same folder
    std::error_code ignored;
    fs::remove(r.out / "viewer" / "cloud.js", ignored);
    fs::remove(r.out / "viewer" / "viewer.js", ignored);
  }

  // Paths relative to the pages, which lie in the DEPTHS folder r.out.
  const io::DepthsLayout page;
  const std::string cloud_png = page.CloudPreviewPath().generic_string();
  std::ostringstream md, html;
  md << "# " << title << "\n\n" << notes << "\n\n```\n" << table << "```\n\n";
  if (shown > 0) {
    md << "Interactive 3D view of the fused cloud (" << shown
       << " points): open summary.html in a browser.\n\n";
  } else {
    md << "The fused cloud has no points.\n\n";
  }
  md << "![fused cloud](" << cloud_png
     << ")\n\n| view | depth | confidence | error "
        "|\n|---|---|---|---|\n";

  html << "<!doctype html><html><head><meta charset=\"utf-8\"><title>" << Html(title)
       << "</title><style>"
          "body{font-family:sans-serif;margin:2em;background:#fff;color:#111}"
          "pre{background:#f4f4f4;padding:1em;overflow-x:auto}"
          "table.metrics{border-collapse:collapse}"
          "table.metrics td,table.metrics th{border:1px solid #ccc;padding:3px 10px;"
          "text-align:left}table.metrics td:last-child{font-variant-numeric:tabular-nums}"
          "#m3vs-viewer{max-width:1280px}#m3vs-viewer canvas{display:block;background:"
       << kViewerBackground
       << ";cursor:grab;touch-action:none;outline:none}"
          ".m3vs-controls{margin:4px 0;font-size:90%;color:#444}"
          ".m3vs-message{padding:2em;background:#fff3f0;border:1px solid #e0b0a0}"
          ".maps{display:flex;flex-wrap:wrap;gap:8px}.maps figure{margin:0}"
          ".maps img{width:480px;max-width:100%;display:block;border:1px solid #ccc}"
          // summary.html#viewer-only (viewer.js sets the class): the 3D view alone, full window.
          "html.m3vs-viewer-only body{margin:0;overflow:hidden}"
          "html.m3vs-viewer-only body>*:not(#m3vs-viewer){display:none}"
          "html.m3vs-viewer-only #m3vs-viewer{max-width:none}"
          "html.m3vs-viewer-only .m3vs-controls{display:none}"
          "</style></head><body>\n<h1>"
       << Html(title) << "</h1>\n<p>" << Html(notes) << "</p>\n";
  // The 3D view comes first, so that it is in the first screen (and in a screenshot).
  html << "<h2>Fused point cloud</h2>\n<div id=\"m3vs-viewer\">";
  if (shown > 0) {
    html << "<canvas width=\"960\" height=\"600\" tabindex=\"0\"></canvas>"
            "<div class=\"m3vs-controls\"><button class=\"m3vs-reset\">Reset view</button> "
            "Drag: orbit &middot; shift-drag or right-drag: pan &middot; wheel: zoom &middot; "
            "R: reset &middot; + / &minus;: point size &middot; <span class=\"m3vs-status\">"
            "</span></div></div>\n<script src=\"viewer/cloud.js\"></script>\n"
            "<script src=\"viewer/viewer.js\"></script>\n";
  } else {
    html << "<p class=\"m3vs-message\">The fused cloud has no points: nothing to show in 3D."
            "</p></div>\n";
  }
  html << "<h2>Figures</h2>\n<table class=\"metrics\"><tr><th>figure</th><th>value</th></tr>";
  for (const auto& [name, value] : rows) {
    html << "<tr><td>" << Html(name) << "</td><td>" << Html(value) << "</td></tr>";
  }
  html
      << "</table>\n<details><summary>As printed by m3vs</summary><pre>" << Html(table)
      << "</pre></details>\n"
         "<h2>Fused point cloud seen from the first camera</h2>\n"
         "<a href=\""
      << cloud_png << "\"><img src=\"" << cloud_png
      << "\" style=\"width:640px;max-width:100%\"></a>\n<h2>Depth, confidence and error maps</h2>\n"
         "<p>Click a map to open it at full size.</p>\n";
  for (const auto& v : views) {
    const std::string err = "eval/error_maps/" + v + ".png";
    const bool has_err = fs::exists(r.out / err);
    const std::string depth_png = page.DepthPreviewPath(std::stoi(v)).generic_string();
    const std::string confidence_png = page.ConfidencePreviewPath(std::stoi(v)).generic_string();
    md << "| " << v << " | ![](" << depth_png << ") | ![](" << confidence_png << ") | "
       << (has_err ? "![](" + err + ")" : "") << " |\n";
    html << "<h3>View " << Html(v) << "</h3>\n<div class=\"maps\">";
    auto figure = [&](const std::string& src, const std::string& caption) {
      html << "<figure><a href=\"" << Html(src) << "\"><img src=\"" << Html(src) << "\" alt=\""
           << caption << "\"></a><figcaption>" << caption << "</figcaption></figure>";
    };
    figure(depth_png, "depth");
    figure(confidence_png, "confidence");
    if (has_err) figure(err, "error");
    html << "</div>\n";
  }
  html << "</body></html>\n";
  WriteStreamAtomically(r.out / "summary.md", [&](std::ostream& o) { o << md.str(); });
  WriteStreamAtomically(r.out / "summary.html", [&](std::ostream& o) { o << html.str(); });
}

}  // namespace m3vs::pipeline
