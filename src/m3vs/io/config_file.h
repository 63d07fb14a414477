// Config files for `m3vs train` and friends: JSON, YAML or TOML (by extension), flattened into
// "section.key" -> value-text pairs, so the library's option structs can be filled from any of
// them with the same setter (m3vs::train::ApplyConfig). Nested tables join with '.', arrays
// become comma-separated text ("1,3,5,7"), booleans "true"/"false".
#pragma once

#include <filesystem>
#include <map>
#include <string>
#include <vector>

namespace m3vs::io {

using FlatConfig = std::map<std::string, std::string>;

enum class ConfigFormat { kJson, kYaml, kToml };

// Format from the extension (.json, .yaml/.yml, .toml); InvalidArgument otherwise.
ConfigFormat ConfigFormatFromPath(const std::filesystem::path& path);

// Reads and flattens; FormatError (with the parser's line) on syntax errors.
FlatConfig ReadConfigFile(const std::filesystem::path& path);
FlatConfig ParseConfig(const std::string& text,
                       ConfigFormat format,
                       const std::filesystem::path& path_for_errors);

// Applies "key=value" overrides (the CLI's --set), InvalidArgument when '=' is missing.
void ApplyOverrides(const std::vector<std::string>& overrides, FlatConfig* config);

}  // namespace m3vs::io
