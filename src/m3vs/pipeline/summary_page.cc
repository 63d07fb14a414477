#include "m3vs/pipeline/summary_page.h"

#include <algorithm>
#include <sstream>
#include <vector>

#include "m3vs/util/file_utils.h"

namespace m3vs::pipeline {

namespace fs = std::filesystem;

void WriteSummaryPages(const ReconstructReport& r,
                       const std::string& title,
                       const std::string& notes) {
  const std::string table = SummaryTable(r);
  std::vector<std::string> views;
  for (const auto& e : fs::directory_iterator(r.out / "depth_est")) {
    views.push_back(e.path().stem().string());
  }
  std::sort(views.begin(), views.end());
  if (views.size() > 3) views = {views[0], views[views.size() / 2], views.back()};
  std::ostringstream md, html;
  md << "# " << title << "\n\n" << notes << "\n\n```\n" << table << "```\n\n";
  md << "![fused cloud](preview/cloud.png)\n\n| view | depth | confidence | error "
        "|\n|---|---|---|---|\n";
  html << "<!doctype html><html><head><meta charset=\"utf-8\"><title>" << title
       << "</title><style>body{font-family:sans-serif;margin:2em}img{width:400px;margin:4px}"
          "pre{background:#f4f4f4;padding:1em}</style></head><body><h1>"
       << title << "</h1><p>" << notes << "</p><pre>" << table
       << "</pre><h2>Fused point cloud (seen from the first camera)</h2>"
          "<img src=\"preview/cloud.png\" style=\"width:640px\"><h2>Depth maps</h2><table>"
          "<tr><th>view</th><th>depth</th><th>confidence</th><th>error</th></tr>";
  for (const auto& v : views) {
    const std::string err = "eval/error_maps/" + v + ".png";
    md << "| " << v << " | ![](preview/" << v << "_depth.png) | ![](preview/" << v
       << "_confidence.png) | " << (fs::exists(r.out / err) ? "![](" + err + ")" : "") << " |\n";
    html << "<tr><td>" << v << "</td><td><img src=\"preview/" << v
         << "_depth.png\"></td><td><img src=\"preview/" << v << "_confidence.png\"></td><td>"
         << (fs::exists(r.out / err) ? "<img src=\"" + err + "\">" : "") << "</td></tr>";
  }
  html << "</table></body></html>\n";
  WriteStreamAtomically(r.out / "summary.md", [&](std::ostream& o) { o << md.str(); });
  WriteStreamAtomically(r.out / "summary.html", [&](std::ostream& o) { o << html.str(); });
}

}  // namespace m3vs::pipeline
