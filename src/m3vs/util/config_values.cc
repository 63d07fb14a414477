#include "m3vs/util/config_values.h"

#include <cctype>
#include <cerrno>
#include <cstdlib>

#include "m3vs/util/errors.h"

namespace m3vs {

std::string TrimSpaces(const std::string& s) {
  size_t b = 0, e = s.size();
  while (b < e && std::isspace(static_cast<unsigned char>(s[b]))) ++b;
  while (e > b && std::isspace(static_cast<unsigned char>(s[e - 1]))) --e;
  return s.substr(b, e - b);
}

double ParseConfigDouble(const std::string& key, const std::string& value) {
  const std::string v = TrimSpaces(value);
  char* end = nullptr;
  errno = 0;
  const double d = std::strtod(v.c_str(), &end);
  CheckArg(!v.empty() && end == v.c_str() + v.size() && errno == 0,
           key + ": expected a number, got '" + value + "'");
  return d;
}

int64_t ParseConfigInt(const std::string& key, const std::string& value) {
  const std::string v = TrimSpaces(value);
  char* end = nullptr;
  errno = 0;
  const long long x = std::strtoll(v.c_str(), &end, 10);
  CheckArg(!v.empty() && end == v.c_str() + v.size() && errno == 0,
           key + ": expected an integer, got '" + value + "'");
  return x;
}

bool ParseConfigBool(const std::string& key, const std::string& value) {
  const std::string v = TrimSpaces(value);
  if (v == "true" || v == "1" || v == "on" || v == "yes") return true;
  if (v == "false" || v == "0" || v == "off" || v == "no") return false;
  throw InvalidArgument(key + ": expected true or false, got '" + value + "'");
}

std::vector<std::string> SplitConfigList(const std::string& value) {
  std::string s = TrimSpaces(value);
  if (s.size() >= 2 && s.front() == '[' && s.back() == ']') s = s.substr(1, s.size() - 2);
  std::vector<std::string> items;
  if (TrimSpaces(s).empty()) return items;
  size_t start = 0;
  while (true) {
    const size_t comma = s.find(',', start);
    items.push_back(TrimSpaces(s.substr(start, comma - start)));
    if (comma == std::string::npos) break;
    start = comma + 1;
  }
  return items;
}

}  // namespace m3vs
