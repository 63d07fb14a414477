// m3vs inspect PATH: recognises a data folder's layout (training / scan / collection of scans),
// checks it and prints a summary and every problem (see m3vs/io/layout_check.h, docs/formats.md).
// Exits 0 when the data can be used, 1 otherwise.
#include <CLI/CLI.hpp>

#include <cstdio>
#include <string>

#include "m3vs/cli/commands.h"
#include "m3vs/cli/flags.h"
#include "m3vs/io/layout_check.h"

namespace m3vs::cli {

int RunInspectCommand(int argc, char** argv) {
  CLI::App app =
      MakeApp("inspect",
              "Check a data folder (DTU training layout, a scan folder or a folder of scans): "
              "missing files, cams that do not parse, pair.txt views without images, empty or "
              "inverted depth ranges, image sizes that disagree. Exits non-zero when unusable.",
              "data/dtu_testing/scan1");
  std::string path;
  app.add_option("PATH", path, "training root, scan folder or folder of scans")->required();
  bool quick = false;
  app.add_flag("--quick", quick, "read one image size per scan and skip the ground-truth files");
  if (const int code = Parse(app, argc, argv); code >= 0) return code;
  io::InspectOptions options;
  options.check_all_image_sizes = !quick;
  options.check_ground_truth = !quick;
  options.Check();
  const io::InspectReport report = io::InspectPath(path, options);
  std::fputs(report.ToString().c_str(), stdout);
  return report.usable ? 0 : 1;
}

}  // namespace m3vs::cli
