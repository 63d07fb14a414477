// Parsing of config values given as text (from JSON/YAML/TOML files flattened by
// m3vs::io::ReadConfigFile, or from --set key=value). Each throws InvalidArgument naming the key.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

namespace m3vs {

std::string TrimSpaces(const std::string& s);
double ParseConfigDouble(const std::string& key, const std::string& value);
int64_t ParseConfigInt(const std::string& key, const std::string& value);
bool ParseConfigBool(const std::string& key, const std::string& value);
// "1,3,5,7" or "[1, 3, 5, 7]" -> {"1", "3", "5", "7"}; "" -> {}.
std::vector<std::string> SplitConfigList(const std::string& value);

}  // namespace m3vs
