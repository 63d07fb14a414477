#include "m3vs/io/text_tokens.h"

#include <cerrno>
#include <cmath>
#include <cstdio>
#include <cstdlib>

namespace m3vs::io {

namespace {
bool IsSpace(char c) {
  return c == ' ' || c == '\t' || c == '\n' || c == '\r' || c == '\v' || c == '\f';
}
}  // namespace

std::vector<TextToken> Tokenize(std::string_view text) {
  std::vector<TextToken> tokens;
  int line = 1;
  size_t i = 0;
  while (i < text.size()) {
    if (IsSpace(text[i])) {
      if (text[i] == '\n') ++line;
      ++i;
      continue;
    }
    size_t j = i;
    while (j < text.size() && !IsSpace(text[j])) ++j;
    tokens.push_back({text.substr(i, j - i), line});
    i = j;
  }
  return tokens;
}

int LastLine(std::string_view text) {
  int line = 1;
  for (char c : text) line += (c == '\n');
  // A final newline ends the last line rather than starting a new one.
  if (!text.empty() && text.back() == '\n') --line;
  return line;
}

bool ParseFiniteDouble(std::string_view token, double* value) {
  if (token.empty() || token.size() > 64) return false;
  const std::string s(token);
  char* end = nullptr;
  errno = 0;
  const double v = std::strtod(s.c_str(), &end);
  if (end != s.c_str() + s.size() || !std::isfinite(v)) return false;
  // strtod sets ERANGE for subnormal results too; only overflow (inf) is rejected above.
  *value = v;
  return true;
}

bool ParseInt64(std::string_view token, int64_t* value) {
  if (token.empty() || token.size() > 32) return false;
  const std::string s(token);
  char* end = nullptr;
  errno = 0;
  const long long v = std::strtoll(s.c_str(), &end, 10);
  if (end != s.c_str() + s.size() || errno == ERANGE) return false;
  *value = v;
  return true;
}

std::string FormatDouble(double value) {
  char buffer[64];
  for (int precision = 6; precision <= 17; ++precision) {
    std::snprintf(buffer, sizeof(buffer), "%.*g", precision, value);
    if (precision == 17 || std::strtod(buffer, nullptr) == value) break;
  }
  return buffer;
}

}  // namespace m3vs::io
