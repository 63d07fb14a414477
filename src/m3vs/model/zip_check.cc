#include "m3vs/model/zip_check.h"

#include <caffe2/serialize/versions.h>

#include <algorithm>
#include <array>
#include <cctype>
#include <cstring>
#include <functional>
#include <map>
#include <regex>
#include <set>
#include <sstream>

#include "m3vs/util/errors.h"
#include "m3vs/util/file_utils.h"

namespace m3vs::model {
namespace {

namespace fs = std::filesystem;

constexpr uint32_t kEocdSig = 0x06054b50, kZip64LocatorSig = 0x07064b50, kZip64EocdSig = 0x06064b50;
constexpr uint32_t kCentralSig = 0x02014b50, kLocalSig = 0x04034b50;
constexpr size_t kEocdSize = 22, kCentralSize = 46, kLocalSize = 30;
constexpr uint64_t kDeflateMaxRatio = 1032;  // deflate cannot expand data more than this

[[noreturn]] void Fail(const fs::path& path, const std::string& what) {
  throw CheckpointError(path.string() + ": corrupt zip container (" + what + ")");
}

uint64_t Le(const std::string& b, uint64_t at, int n) {  // caller checked at + n <= size
  uint64_t v = 0;
  for (int i = n - 1; i >= 0; --i) v = (v << 8) | static_cast<unsigned char>(b[at + i]);
  return v;
}

// [at, at + n) lies inside [0, limit), without overflow.
bool Fits(uint64_t at, uint64_t n, uint64_t limit) { return at <= limit && n <= limit - at; }

uint32_t Crc32(const std::string& b, uint64_t at, uint64_t n) {
  static const std::array<uint32_t, 256> table = [] {
    std::array<uint32_t, 256> t{};
    for (uint32_t i = 0; i < 256; ++i) {
      uint32_t c = i;
      for (int k = 0; k < 8; ++k) c = (c & 1) ? 0xEDB88320u ^ (c >> 1) : c >> 1;
      t[i] = c;
    }
    return t;
  }();
  uint32_t c = 0xFFFFFFFFu;
  for (uint64_t i = at; i < at + n; ++i)
    c = table[(c ^ static_cast<unsigned char>(b[i])) & 0xFF] ^ (c >> 8);
  return c ^ 0xFFFFFFFFu;
}

// For messages: what() ends at a NUL, and a hostile name can hold anything.
std::string Printable(const std::string& s) {
  std::string out = s.substr(0, 200);
  for (char& ch : out) {
    if (!std::isprint(static_cast<unsigned char>(ch))) ch = '?';
  }
  return out;
}

std::string Lower(std::string s) {
  std::transform(s.begin(), s.end(), s.begin(), [](unsigned char c) { return std::tolower(c); });
  return s;
}

// The zip64 values of a central entry's extra field that the 32-bit fields defer to.
void ReadZip64Extra(const fs::path& path,
                    const std::string& b,
                    uint64_t extra,
                    uint64_t extra_len,
                    ZipRecord& r,
                    uint64_t& local) {
  for (uint64_t p = extra; p + 4 <= extra + extra_len;) {
    const uint64_t id = Le(b, p, 2), len = Le(b, p + 2, 2);
    if (!Fits(p + 4, len, extra + extra_len)) Fail(path, "extra field overruns its entry");
    if (id == 1) {
      uint64_t q = p + 4;
      auto take = [&](uint64_t& field) {
        if (field != 0xFFFFFFFFu) return;
        if (q + 8 > p + 4 + len) Fail(path, "short zip64 extra field");
        field = Le(b, q, 8);
        q += 8;
      };
      take(r.size);
      take(r.stored_size);
      take(local);
      return;
    }
    p += 4 + len;
  }
}

// The pickle opcodes' argument sizes (protocol 0-5): >= 0 fixed bytes, kLine one newline-ended
// line, kTwoLines two, kLen1/2/4/8 a little-endian length of that width then as many bytes,
// kBad for bytes that are no opcode.
enum Arg : int { kBad = -1, kLine = -2, kTwoLines = -3, kLen1 = -4, kLen4 = -5, kLen8 = -6 };

int ArgOf(unsigned char op) {
  struct Class {
    const char* ops;  // the opcodes, as bytes
    int arg;
  };
  static const Class kClasses[] = {
      {"(.012Nabd}el]oRst)uQ"
       "\x81\x85\x86\x87\x88\x89\x8f\x90\x91\x92\x93\x94\x97\x98",
       0},
      {"Khq"
       "\x80\x82",
       1},
      {"M"
       "\x83",
       2},
      {"Jjr"
       "\x84",
       4},
      {"G", 8},
      {"ILSVFgpP", kLine},
      {"ci", kTwoLines},
      {"UC"
       "\x8c\x8a",
       kLen1},
      {"TXB"
       "\x8b",
       kLen4},
      {"\x95\x8d\x8e\x96", kLen8},  // FRAME's length must fit too; nothing is skipped
  };
  for (const Class& c : kClasses) {
    if (op != 0 && std::strchr(c.ops, op) != nullptr) return c.arg;
  }
  return kBad;
}

// The pickle stack's shape, as the unpickler would build it: items, and MARKs between them.
// LibTorch 1.13's unpickler trusts it (found by fuzz/fuzz_checkpoint: a SETITEMS with one item
// above its mark, then BUILD, freed memory it had not allocated).
class PickleStack {
 public:
  // Applies `op`'s stack effect; returns false where the stack cannot take it.
  bool Apply(unsigned char op) {
    switch (op) {  // opcodes >= 0x80 as ints: a char literal '\x80' is negative
      case '(':
        marks_.push_back(items_);
        return true;
      case '0':
        return Pop(1);  // POP
      case '1':
        return PopMark();  // POP_MARK
      case '2':
        return items_ > Floor() && Push();  // DUP
      case 'a':
        return Pop(1) && items_ > Floor();  // APPEND
      case 's':
        return Pop(2) && items_ > Floor();  // SETITEM
      case 'b':
        return Pop(1) && items_ > Floor();  // BUILD
      case 'e':
      case 0x90:
        return PopMark() && items_ > Floor();  // APPENDS, ADDITEMS
      case 'u': {  // SETITEMS: key-value pairs above the mark, a dict below it
        if (marks_.empty() || (items_ - marks_.back()) % 2 != 0) return false;
        return PopMark() && items_ > Floor();
      }
      case 'd': {  // DICT
        if (marks_.empty() || (items_ - marks_.back()) % 2 != 0) return false;
        return PopMark() && Push();
      }
      case 't':
      case 'l':
      case 'o':
      case 'i':
      case 0x91:
        return PopMark() && Push();
      case 'R':
      case 0x81:
      case 0x93:
        return Pop(2) && Push();  // REDUCE, NEWOBJ, STACK_GLOBAL
      case 0x92:
        return Pop(3) && Push();  // NEWOBJ_EX
      case 0x85:
      case 'Q':
        return Pop(1) && Push();  // TUPLE1, BINPERSID
      case 0x86:
        return Pop(2) && Push();  // TUPLE2
      case 0x87:
        return Pop(3) && Push();  // TUPLE3
      case 'p':
      case 'q':
      case 'r':
      case 0x94:
      case 0x80:
      case 0x95:
      case 0x98:
        return items_ > Floor() || (op == 0x80 || op == 0x95);  // PUT needs a top item
      case '.':
        return Pop(1) && items_ == 0 && marks_.empty();  // STOP: one item, no mark
      default:
        return Push();  // every other known opcode pushes one item
    }
  }

 private:
  uint64_t Floor() const { return marks_.empty() ? 0 : marks_.back(); }
  bool Push() {
    ++items_;
    return true;
  }
  bool Pop(uint64_t n) {  // items above the topmost mark only
    if (items_ - Floor() < n) return false;
    items_ -= n;
    return true;
  }
  bool PopMark() {
    if (marks_.empty()) return false;
    items_ = marks_.back();
    marks_.pop_back();
    return true;
  }
  uint64_t items_ = 0;
  std::vector<uint64_t> marks_;  // the item count at each MARK
};

}  // namespace

std::vector<ZipRecord> CheckZipContainer(const fs::path& path, const std::string& b) {
  const uint64_t size = b.size();
  if (size < kEocdSize) Fail(path, std::to_string(size) + " bytes");
  // The end-of-central-directory record: the last one within its comment's 64 KiB of the end.
  uint64_t eocd = size;
  for (uint64_t p = size - kEocdSize + 1; p-- > 0 && size - p <= kEocdSize + 0xFFFF;) {
    if (Le(b, p, 4) == kEocdSig) {
      eocd = p;
      break;
    }
  }
  if (eocd == size) Fail(path, "no end-of-central-directory record");
  uint64_t entries = Le(b, eocd + 10, 2), cd_size = Le(b, eocd + 12, 4),
           cd_offset = Le(b, eocd + 16, 4), cd_end_limit = eocd;
  if (Le(b, eocd + 4, 2) != 0 || Le(b, eocd + 6, 2) != 0 || Le(b, eocd + 8, 2) != entries) {
    Fail(path, "a multi-disk archive");
  }
  // A zip64 locator right before the end record: its values count, whatever the 32-bit fields
  // say (miniz reads them so, and PyTorch's writer always adds one).
  const bool zip64 = eocd >= 20 && Le(b, eocd - 20, 4) == kZip64LocatorSig;
  if (zip64) {
    const uint64_t z = Le(b, eocd - 20 + 8, 8);
    if (!Fits(z, 56, eocd - 20) || Le(b, z, 4) != kZip64EocdSig) {
      Fail(path, "zip64 end record outside the file");
    }
    if (Le(b, z + 16, 4) != 0 || Le(b, z + 20, 4) != 0 || Le(b, z + 24, 8) != Le(b, z + 32, 8)) {
      Fail(path, "a multi-disk zip64 archive");
    }
    entries = Le(b, z + 32, 8);
    cd_size = Le(b, z + 40, 8);
    cd_offset = Le(b, z + 48, 8);
    cd_end_limit = z;
  } else if (entries == 0xFFFF || cd_size == 0xFFFFFFFFu || cd_offset == 0xFFFFFFFFu) {
    Fail(path, "zip64 sizes without a zip64 locator");
  }
  if (!Fits(cd_offset, cd_size, cd_end_limit)) Fail(path, "central directory outside the file");
  if (entries == 0) Fail(path, "no records");
  if (entries > cd_size / kCentralSize) Fail(path, "more entries than the directory holds");

  std::vector<ZipRecord> records;
  std::set<std::string> names;
  const uint64_t cd_end = cd_offset + cd_size;
  uint64_t p = cd_offset;
  for (uint64_t i = 0; i < entries; ++i) {
    if (!Fits(p, kCentralSize, cd_end) || Le(b, p, 4) != kCentralSig) {
      Fail(path, "central entry " + std::to_string(i) + " malformed");
    }
    ZipRecord r;
    const uint64_t flags = Le(b, p + 8, 2);
    r.method = static_cast<uint16_t>(Le(b, p + 10, 2));
    r.crc32 = static_cast<uint32_t>(Le(b, p + 16, 4));
    r.stored_size = Le(b, p + 20, 4);
    r.size = Le(b, p + 24, 4);
    const uint64_t name_len = Le(b, p + 28, 2), extra_len = Le(b, p + 30, 2),
                   comment_len = Le(b, p + 32, 2);
    uint64_t local = Le(b, p + 42, 4);
    if (!Fits(p + kCentralSize, name_len + extra_len + comment_len, cd_end)) {
      Fail(path, "central entry " + std::to_string(i) + " overruns the directory");
    }
    r.name = b.substr(p + kCentralSize, name_len);
    ReadZip64Extra(path, b, p + kCentralSize + name_len, extra_len, r, local);
    const std::string what = "record '" + Printable(r.name) + "'";
    if (flags & 1) Fail(path, what + " is encrypted");
    // Patched data (bit 5), strong encryption (6), a masked directory (13): miniz's stat fails
    // with "unsupported feature" and LibTorch's reader leaks its zip state (fuzzer finding).
    if (flags & 0x2060)
      Fail(path, what + " uses an unsupported zip feature (flags " + std::to_string(flags) + ")");
    // miniz extracts nothing for a directory (leaving LibTorch's buffer unwritten: fuzzer finding).
    if ((Le(b, p + 38, 4) & 0x10) != 0 || (!r.name.empty() && r.name.back() == '/')) {
      Fail(path, what + " is a directory");
    }
    if (r.method != 0 && r.method != 8) {
      Fail(path, what + " uses compression method " + std::to_string(r.method));
    }
    if (r.method == 0 && r.size != r.stored_size) Fail(path, what + ": stored sizes differ");
    if (r.method == 8 && r.size / kDeflateMaxRatio > r.stored_size) {
      Fail(path,
           what + " claims " + std::to_string(r.size) + " bytes from " +
               std::to_string(r.stored_size));
    }
    if (r.name.find('\0') != std::string::npos) Fail(path, what + " has a NUL in its name");
    if (!names.insert(Lower(r.name)).second) Fail(path, what + " appears twice");
    if (!Fits(local, kLocalSize, cd_offset) || Le(b, local, 4) != kLocalSig) {
      Fail(path, what + ": local header outside the file");
    }
    r.data_offset = local + kLocalSize + Le(b, local + 26, 2) + Le(b, local + 28, 2);
    if (!Fits(r.data_offset, r.stored_size, cd_offset)) Fail(path, what + " overruns the file");
    records.push_back(std::move(r));
    p += kCentralSize + name_len + extra_len + comment_len;
  }
  return records;
}

void CheckPickleRecord(const fs::path& path, const std::string& b, const ZipRecord& r) {
  if (r.method != 0) return;
  const uint64_t end = r.data_offset + r.size;
  auto fail = [&](uint64_t at, const std::string& what) {
    throw CheckpointError(path.string() + ": corrupt pickle '" + r.name + "' at byte " +
                          std::to_string(at - r.data_offset) + " (" + what + ")");
  };
  uint64_t ops = 0;
  PickleStack stack;
  for (uint64_t p = r.data_offset; p < end; ++ops) {
    const uint64_t at = p;
    const unsigned char op = static_cast<unsigned char>(b[p++]);
    const int arg = op == '.' ? 0 : ArgOf(op);
    if (arg == kBad) fail(at, "unknown opcode " + std::to_string(op));
    if (!stack.Apply(op)) fail(at, "opcode " + std::to_string(op) + " does not fit the stack");
    if (op == '.') return;  // STOP
    uint64_t skip = 0;
    if (arg >= 0) {
      skip = static_cast<uint64_t>(arg);
    } else if (arg == kLine || arg == kTwoLines) {
      for (int line = 0; line < (arg == kLine ? 1 : 2); ++line) {
        const void* nl = std::memchr(b.data() + p, '\n', end - p);
        if (nl == nullptr) fail(at, "unterminated line");
        p = static_cast<uint64_t>(static_cast<const char*>(nl) - b.data()) + 1;
      }
    } else {
      const int width = arg == kLen1 ? 1 : arg == kLen4 ? 4 : 8;
      if (!Fits(p, width, end)) fail(at, "truncated length");
      skip = Le(b, p, width);
      p += width;
      if (op == 0x95) skip = 0;  // FRAME announces the bytes that follow: they must exist
      if (op == 0x95 && !Fits(p, Le(b, p - width, width), end)) fail(at, "frame overruns");
      if (op == 'T' && skip > 0x7FFFFFFFu) fail(at, "negative length");
    }
    if ((op == 'q' || op == 'r') && Fits(p, skip, end)) {  // BINPUT, LONG_BINPUT: memo index
      if (Le(b, p, static_cast<int>(skip)) > ops) fail(at, "memo index out of sequence");
    }
    if (!Fits(p, skip, end)) fail(at, "argument of " + std::to_string(skip) + " bytes overruns");
    p += skip;
  }
  fail(end, "no STOP opcode");
}

std::vector<ZipRecord> CheckTorchZipFile(const fs::path& path) {
  const std::string bytes = ReadFileToString(path);
  std::vector<ZipRecord> records = CheckZipContainer(path, bytes);
  for (const ZipRecord& r : records) {
    // miniz finds names ignoring case, so "data.PKL" is LibTorch's data.pkl (fuzzer finding).
    const std::string lower = Lower(r.name);
    if (lower.size() >= 4 && lower.compare(lower.size() - 4, 4, ".pkl") == 0) {
      CheckPickleRecord(path, bytes, r);
    }
  }
  const std::string& first = records.front().name;
  if (first.find('/') == std::string::npos) {
    Fail(path, "the first record '" + Printable(first) + "' is not in a folder");
  }
  const std::string folder = Lower(first.substr(0, first.find('/') + 1));
  const ZipRecord* version = nullptr;
  for (const char* name : {".data/version", "version"}) {
    for (const ZipRecord& r : records) {
      if (version == nullptr && Lower(r.name) == folder + name) version = &r;
    }
  }
  if (version == nullptr) Fail(path, "no version record");
  if (version->method != 0 || Crc32(bytes, version->data_offset, version->size) != version->crc32) {
    Fail(path, "the version record is compressed or fails its CRC");
  }
  // As LibTorch parses it (std::stoull): leading white space, then digits.
  const std::string text =
      bytes.substr(version->data_offset, std::min<uint64_t>(version->size, 32));
  size_t i = 0;
  while (i < text.size() && std::isspace(static_cast<unsigned char>(text[i]))) ++i;
  uint64_t number = 0;
  size_t digits = 0;
  for (; i < text.size() && std::isdigit(static_cast<unsigned char>(text[i])) && digits < 6; ++i) {
    number = number * 10 + (text[i] - '0');
    ++digits;
  }
  if (digits == 0 || digits == 6 || number < caffe2::serialize::kMinSupportedFileFormatVersion ||
      number > caffe2::serialize::kMaxSupportedFileFormatVersion) {
    Fail(path, "version '" + Printable(text.substr(0, 16)) + "' is not one LibTorch reads");
  }
  return records;
}

void CheckTorchScriptSources(const fs::path& path,
                             const std::vector<std::pair<std::string, std::string>>& sources) {
  // The names torch::serialize gives (optimizer state: "param_groups/0"), the types it writes.
  static const std::regex kClass(R"(class Module\(Module\):)");
  static const std::regex kList(
      R"(  __(parameters|buffers|annotations)__ = \[("[A-Za-z0-9_./]+", )*\])");
  static const std::regex kAttr(
      R"(  (?:[A-Za-z_][A-Za-z0-9_]*|__annotations__\["[A-Za-z0-9_./]+"\]) (?::|=) )"
      R"((Tensor|int|float|bool|str|(?:Tuple|List)\[(?:Tensor|int|float|bool|str)(?:, (?:Tensor|int|float|bool|str))*\]|)"
      R"(__torch__(?:\.[A-Za-z_][A-Za-z0-9_]*)*\.Module))");
  std::map<std::string, std::vector<std::string>> refs;  // class -> the classes it uses
  for (const auto& [name, text] : sources) {
    const auto fail = [&, &name = name](size_t line, const std::string& what) {
      throw CheckpointError(path.string() + ": TorchScript record '" + Printable(name) + "' line " +
                            std::to_string(line) + ": " + what +
                            " (not what torch::serialize writes)");
    };
    // code/__torch__/a/b.py defines __torch__.a.b.Module.
    if (name.rfind("code/", 0) != 0 || name.size() < 8) fail(0, "outside code/");
    std::string module = name.substr(5, name.size() - 8);
    std::replace(module.begin(), module.end(), '/', '.');
    const std::string cls = module + ".Module";
    if (refs.count(cls)) fail(0, "defined twice");
    std::vector<std::string>& uses = refs[cls];
    std::istringstream in(text);
    size_t number = 0;
    bool seen_class = false;
    for (std::string line; std::getline(in, line);) {
      ++number;
      std::smatch m;
      if (line.empty()) continue;
      if (std::regex_match(line, kClass)) {
        if (seen_class) fail(number, "a second class");
        seen_class = true;
      } else if (!seen_class) {
        fail(number, "code before the class");
      } else if (std::regex_match(line, m, kAttr)) {
        if (m[1].str().rfind("__torch__", 0) == 0) uses.push_back(m[1].str());
      } else if (!std::regex_match(line, kList)) {
        fail(number, "unexpected line '" + Printable(line.substr(0, 60)) + "'");
      }
    }
    if (!seen_class) fail(number, "no class");
  }
  // Every class used is defined, and none uses itself through others.
  std::map<std::string, int> state;  // 1 visiting, 2 done
  const std::function<void(const std::string&)> visit = [&](const std::string& cls) {
    if (state[cls] == 2) return;
    if (state[cls] == 1) {
      throw CheckpointError(path.string() + ": TorchScript class " + Printable(cls) +
                            " contains itself");
    }
    state[cls] = 1;
    for (const std::string& used : refs[cls]) {
      if (!refs.count(used)) {
        throw CheckpointError(path.string() + ": TorchScript class " + Printable(used) +
                              " is used but no code/ record defines it");
      }
      visit(used);
    }
    state[cls] = 2;
  };
  for (const auto& [name, text] : sources) {
    std::string module = name.substr(5, name.size() - 8);
    std::replace(module.begin(), module.end(), '/', '.');
    visit(module + ".Module");
  }
}

}  // namespace m3vs::model
