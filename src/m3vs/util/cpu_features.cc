#include "m3vs/util/cpu_features.h"

#include <cstdlib>
#include <fstream>
#include <set>
#include <sstream>

#include "m3vs/util/logging.h"

namespace m3vs {
namespace {

// "key\t: value" -> value for the first line whose key is `key`.
std::string FirstValue(const std::string& text, const std::string& key) {
  std::istringstream is(text);
  std::string line;
  while (std::getline(is, line)) {
    const auto colon = line.find(':');
    if (colon == std::string::npos) continue;
    std::string k = line.substr(0, colon);
    while (!k.empty() && (k.back() == ' ' || k.back() == '\t')) k.pop_back();
    if (k != key) continue;
    std::string v = line.substr(colon + 1);
    const auto first = v.find_first_not_of(" \t");
    return first == std::string::npos ? "" : v.substr(first);
  }
  return "";
}

}  // namespace

std::string CpuFeatures::ToString() const {
  std::string has, lacks;
  auto add = [&](bool on, const char* name) {
    std::string& s = on ? has : lacks;
    s += (s.empty() ? "" : " ") + std::string(name);
  };
  add(avx2, "avx2");
  add(avx512f, "avx512f");
  add(avx512_bf16, "avx512_bf16");
  add(amx_bf16, "amx_bf16");
  std::string out = model_name.empty() ? "unknown CPU" : model_name;
  out += " (" + (has.empty() ? std::string("none of avx2/avx512") : has);
  if (!lacks.empty()) out += ", no " + lacks;
  return out + ")";
}

CpuFeatures ParseCpuInfo(const std::string& cpuinfo) {
  CpuFeatures f;
  f.model_name = FirstValue(cpuinfo, "model name");
  std::istringstream flags(FirstValue(cpuinfo, "flags"));
  std::set<std::string> set;
  for (std::string flag; flags >> flag;) set.insert(flag);
  f.avx2 = set.count("avx2") > 0;
  f.avx512f = set.count("avx512f") > 0;
  f.avx512_bf16 = set.count("avx512_bf16") > 0;
  f.amx_bf16 = set.count("amx_bf16") > 0;
  return f;
}

const CpuFeatures& HostCpu() {
  static const CpuFeatures features = [] {
    std::ifstream in("/proc/cpuinfo");
    std::ostringstream text;
    text << in.rdbuf();
    return ParseCpuInfo(text.str());
  }();
  return features;
}

bool HostHasNativeBf16() {
  if (const char* env = std::getenv("M3VS_CPU_BF16")) {
    const std::string v = env;
    if (v == "0") return false;
    if (v == "1") return true;
    static bool warned = false;
    if (!warned) LogWarning("M3VS_CPU_BF16='" + v + "' ignored (expected 0 or 1)");
    warned = true;
  }
  return HostCpu().avx512_bf16 || HostCpu().amx_bf16;
}

}  // namespace m3vs
