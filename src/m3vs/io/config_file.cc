#include "m3vs/io/config_file.h"

#include <nlohmann/json.hpp>
#include <toml++/toml.h>
#include <yaml-cpp/yaml.h>

#include <sstream>
#include <stdexcept>

#include "m3vs/util/errors.h"
#include "m3vs/util/file_utils.h"

namespace m3vs::io {
namespace {

std::string Join(const std::string& prefix, const std::string& key) {
  return prefix.empty() ? key : prefix + "." + key;
}

void FlattenJson(const nlohmann::json& j, const std::string& prefix, FlatConfig* out) {
  if (j.is_object()) {
    for (auto it = j.begin(); it != j.end(); ++it)
      FlattenJson(it.value(), Join(prefix, it.key()), out);
  } else if (j.is_array()) {
    std::string s;
    for (size_t i = 0; i < j.size(); ++i) {
      s += (i ? "," : "") + (j[i].is_string() ? j[i].get<std::string>() : j[i].dump());
    }
    (*out)[prefix] = s;
  } else if (j.is_string()) {
    (*out)[prefix] = j.get<std::string>();
  } else {
    (*out)[prefix] = j.dump();
  }
}

// Deeper nesting than any m3vs config has is refused, never recursed into: a YAML alias inside
// its own anchor (`a: &x {b: *x}`) makes the node graph a cycle, and a deep JSON file would
// otherwise exhaust the stack.
constexpr int kMaxConfigDepth = 64;
const std::string kTooDeep =
    "nested deeper than " + std::to_string(kMaxConfigDepth) + " levels (or a cyclic alias)";

void FlattenYaml(const YAML::Node& n, const std::string& prefix, FlatConfig* out, int depth = 0) {
  if (depth > kMaxConfigDepth) throw YAML::Exception(n.Mark(), kTooDeep);
  if (n.IsMap()) {
    for (const auto& kv : n) {
      FlattenYaml(kv.second, Join(prefix, kv.first.as<std::string>()), out, depth + 1);
    }
  } else if (n.IsSequence()) {
    std::string s;
    for (size_t i = 0; i < n.size(); ++i) s += (i ? "," : "") + n[i].as<std::string>();
    (*out)[prefix] = s;
  } else if (n.IsScalar()) {
    (*out)[prefix] = n.as<std::string>();
  } else if (n.IsNull() && !prefix.empty()) {
    (*out)[prefix] = "";
  }
}

std::string TomlScalar(const toml::node& n) {
  if (auto s = n.as_string()) return s->get();
  if (auto b = n.as_boolean()) return b->get() ? "true" : "false";
  if (auto i = n.as_integer()) return std::to_string(i->get());
  if (auto f = n.as_floating_point()) {
    std::ostringstream os;
    os.precision(17);
    os << f->get();
    return os.str();
  }
  throw InvalidArgument("TOML dates and times are not valid m3vs config values");
}

void FlattenToml(const toml::node& n, const std::string& prefix, FlatConfig* out) {
  if (auto t = n.as_table()) {
    for (const auto& [k, v] : *t) FlattenToml(v, Join(prefix, std::string(k.str())), out);
  } else if (auto a = n.as_array()) {
    std::string s;
    for (size_t i = 0; i < a->size(); ++i) s += (i ? "," : "") + TomlScalar(*a->get(i));
    (*out)[prefix] = s;
  } else {
    (*out)[prefix] = TomlScalar(n);
  }
}

}  // namespace

ConfigFormat ConfigFormatFromPath(const std::filesystem::path& path) {
  const std::string ext = path.extension().string();
  if (ext == ".json") return ConfigFormat::kJson;
  if (ext == ".yaml" || ext == ".yml") return ConfigFormat::kYaml;
  if (ext == ".toml") return ConfigFormat::kToml;
  throw InvalidArgument(path.string() + ": config files must be .json, .yaml/.yml or .toml");
}

FlatConfig ParseConfig(const std::string& text,
                       ConfigFormat format,
                       const std::filesystem::path& path) {
  FlatConfig out;
  switch (format) {
    case ConfigFormat::kJson:
      try {
        const auto too_deep = [](int depth, nlohmann::json::parse_event_t, nlohmann::json&) {
          if (depth > kMaxConfigDepth) throw std::length_error(kTooDeep);
          return true;
        };
        FlattenJson(nlohmann::json::parse(text, too_deep), "", &out);
      } catch (const nlohmann::json::parse_error& e) {
        // e.byte is the offset; count lines up to it for a path:line message.
        const size_t upto = std::min<size_t>(e.byte, text.size());
        const int line = 1 + static_cast<int>(std::count(text.begin(), text.begin() + upto, '\n'));
        throw FormatError(path, line, std::string("invalid JSON: ") + e.what());
      } catch (const nlohmann::json::exception& e) {
        // The other parse failures (out_of_range.406: a number that overflows a double).
        throw FormatError(path, 0, std::string("invalid JSON: ") + e.what());
      } catch (const std::length_error& e) {
        throw FormatError(path, 0, std::string("invalid JSON: ") + e.what());
      }
      break;
    case ConfigFormat::kYaml:
      try {
        FlattenYaml(YAML::Load(text), "", &out);
      } catch (const YAML::Exception& e) {
        throw FormatError(path, e.mark.line + 1, "invalid YAML: " + e.msg);
      }
      break;
    case ConfigFormat::kToml:
      try {
        FlattenToml(toml::parse(text, path.string()), "", &out);
      } catch (const toml::parse_error& e) {
        throw FormatError(path,
                          static_cast<int>(e.source().begin.line),
                          "invalid TOML: " + std::string(e.description()));
      }
      break;
  }
  return out;
}

FlatConfig ReadConfigFile(const std::filesystem::path& path) {
  const ConfigFormat format = ConfigFormatFromPath(path);
  return ParseConfig(ReadFileToString(path), format, path);
}

void ApplyOverrides(const std::vector<std::string>& overrides, FlatConfig* config) {
  for (const auto& o : overrides) {
    const auto eq = o.find('=');
    if (eq == std::string::npos || eq == 0) {
      throw InvalidArgument("--set expects key=value, got '" + o + "'");
    }
    (*config)[o.substr(0, eq)] = o.substr(eq + 1);
  }
}

}  // namespace m3vs::io
