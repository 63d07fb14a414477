// Internal helpers for the text formats: a whitespace tokenizer that remembers line numbers,
// strict number parsing and round-trip number formatting.
#pragma once

#include <cstdint>
#include <filesystem>
#include <string>
#include <string_view>
#include <vector>

namespace m3vs::io {

struct TextToken {
  std::string_view text;
  int line = 1;  // 1-based line of the token
};

// Splits `text` at ASCII whitespace. The views point into `text`, which must outlive them.
std::vector<TextToken> Tokenize(std::string_view text);
// The 1-based line after the last character (for "unexpected end of file" messages).
int LastLine(std::string_view text);

// Strict parsing: the whole token must be a number. Return false otherwise (or when non-finite /
// out of range).
bool ParseFiniteDouble(std::string_view token, double* value);
bool ParseInt64(std::string_view token, int64_t* value);

// Shortest "%.*g" text that parses back to exactly `value` (at most 17 significant digits).
std::string FormatDouble(double value);

}  // namespace m3vs::io
