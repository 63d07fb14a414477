// libFuzzer harness: YAML config files (io::ParseConfig, in memory).
#include "m3vs/io/config_file.h"
#include "m3vs/util/errors.h"

#include "fuzz/fuzz_util.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  try {
    (void)m3vs::io::ParseConfig(
        m3vs::fuzz::AsString(data, size), m3vs::io::ConfigFormat::kYaml, "fuzz/config.yaml");
  } catch (const m3vs::Error& e) {
    m3vs::fuzz::Report(e);
  }
  return 0;
}
