#include "m3vs/model/zip_check.h"

#include <gtest/gtest.h>

#include <fstream>
#include <string>
#include <vector>

#include "m3vs/model/checkpoint.h"
#include "m3vs/model/model_file.h"
#include "m3vs/util/errors.h"

#include "tests/testing.h"

namespace m3vs::model {
namespace {

namespace fs = std::filesystem;

std::string U16(uint32_t v) { return {static_cast<char>(v), static_cast<char>(v >> 8)}; }
std::string U32(uint32_t v) { return U16(v & 0xFFFF) + U16(v >> 16); }
std::string U64(uint64_t v) { return U32(v & 0xFFFFFFFFu) + U32(v >> 32); }

// `zip` with a zip64 end record and locator before its end record (as PyTorch's writer adds),
// claiming `entries` records in an empty directory.
std::string WithZip64(const std::string& zip, uint64_t entries) {
  const size_t eocd = zip.size() - 22;
  const std::string z64 = U32(0x06064b50) + U64(44) + U16(45) + U16(45) + U32(0) + U32(0) +
                          U64(entries) + U64(entries) + U64(0) + U64(eocd);
  const std::string locator = U32(0x07064b50) + U32(0) + U64(eocd) + U32(1);
  return zip.substr(0, eocd) + z64 + locator + zip.substr(eocd);
}

uint32_t Crc32(const std::string& data) {
  uint32_t c = 0xFFFFFFFFu;
  for (unsigned char byte : data) {
    c ^= byte;
    for (int k = 0; k < 8; ++k) c = (c & 1) ? 0xEDB88320u ^ (c >> 1) : c >> 1;
  }
  return c ^ 0xFFFFFFFFu;
}

struct Entry {
  std::string name, data;
  uint16_t method = 0;
  int64_t claimed_size = -1;         // the uncompressed size the directory claims (-1: true)
  int64_t claimed_stored_size = -1;  // the compressed size it claims (-1: true)
};

// A zip as PyTorch's writer lays it out (local headers, central directory, end record), with
// the sizes each entry claims.
std::string Zip(const std::vector<Entry>& entries) {
  std::string out, central;
  for (const Entry& e : entries) {
    const uint32_t size = e.claimed_size < 0 ? e.data.size() : e.claimed_size;
    const uint32_t stored = e.claimed_stored_size < 0 ? e.data.size() : e.claimed_stored_size;
    const std::string common = U16(20) + U16(0) + U16(e.method) + U32(0) + U32(Crc32(e.data)) +
                               U32(stored) + U32(size) + U16(e.name.size()) + U16(0);
    central += U32(0x02014b50) + U16(20) + common + U16(0) + U16(0) + U16(0) + U32(0) +
               U32(out.size()) + e.name;
    out += U32(0x04034b50) + common + e.name + e.data;
  }
  const uint32_t n = entries.size();
  return out + central + U32(0x06054b50) + U16(0) + U16(0) + U16(n) + U16(n) + U32(central.size()) +
         U32(out.size()) + U16(0);
}

const std::string kDictPickle = std::string("\x80\x02}q\x00.", 6);  // protocol 2: {}

// Writes `bytes` to DIR/NAME.pt and expects the pre-check to refuse it with `reason`, naming the
// file; returns the path.
fs::path ExpectRefused(const fs::path& dir,
                       const std::string& name,
                       const std::string& bytes,
                       const std::string& reason) {
  const fs::path path = dir / (name + ".pt");
  std::ofstream(path, std::ios::binary) << bytes;
  try {
    CheckTorchZipFile(path);
    ADD_FAILURE() << name << ": accepted";
  } catch (const CheckpointError& e) {
    EXPECT_NE(std::string(e.what()).find(reason), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find(path.string()), std::string::npos) << e.what();
  }
  return path;
}

// Each hostile container is refused by the pre-check with its reason, and by the loaders as a
// CheckpointError naming the file, before LibTorch reads it.
TEST(ZipCheck, HostileContainersAreRefusedWithTheirReason) {
  const fs::path dir = testing::CreateTestDir();
  const std::string big_unicode = std::string("\x80\x02X", 3) + U32(0x7FFFFFF0) + "abc.";
  const std::string big_memo = std::string("\x80\x02}r", 4) + U32(0xFFFFFFF0) + ".";
  struct Case {
    const char* name;
    std::string bytes;
    const char* reason;
  } cases[] = {
      {"no_end_record",
       Zip({{"a/data.pkl", kDictPickle}}).substr(0, 40),
       "no end-of-central-directory record"},
      {"huge_stored",
       Zip({{"a/data.pkl", kDictPickle, 0, 0x7FFFFFF0, 0x7FFFFFF0}}),
       "overruns the file"},
      {"sizes_differ", Zip({{"a/data.pkl", kDictPickle, 0, 100, -1}}), "stored sizes differ"},
      {"huge_deflate", Zip({{"a/code/x.py", "0123456789", 8, 0x7FFFFFF0, -1}}), "claims"},
      {"bzip2", Zip({{"a/data.pkl", kDictPickle, 12}}), "compression method 12"},
      {"twice", Zip({{"a/data.pkl", kDictPickle}, {"a/data.pkl", kDictPickle}}), "twice"},
      {"big_unicode", Zip({{"a/data.pkl", big_unicode}}), "overruns"},
      {"big_memo", Zip({{"a/data.pkl", big_memo}}), "memo index"},
      {"big_memo_upper_case", Zip({{"a/data.Pkl", big_memo}}), "memo index"},
      {"no_stop", Zip({{"a/data.pkl", kDictPickle.substr(0, 5)}}), "no STOP"},
      // miniz takes the zip64 record's counts over the 32-bit ones (fuzzer finding: 0 records
      // made LibTorch's reader throw from its constructor and leak).
      {"zip64_no_records", WithZip64(Zip({{"a/data.pkl", kDictPickle}}), 0), "no records"},
      {"bad_opcode", Zip({{"a/data.pkl", std::string("\x80\x02\xff.", 4)}}), "unknown opcode"},
      // A SETITEMS with one item above its mark, then BUILD (fuzzer finding: LibTorch's
      // unpickler freed memory it had not allocated).
      {"odd_setitems",
       Zip({{"a/data.pkl",
             std::string("\x80\x02}q\x00(X\x01\x00\x00\x00"
                         "aub.",
                         15)}}),
       "does not fit the stack"},
      {"two_left_at_stop", Zip({{"a/data.pkl", std::string("\x80\x02}}.", 5)}}), "does not fit"},
  };
  for (const Case& c : cases) {
    const fs::path path = ExpectRefused(dir, c.name, c.bytes, c.reason);
    EXPECT_THROW(DetectModelFileFormat(path), CheckpointError) << c.name;
    EXPECT_THROW(LoadAnyModel(path), CheckpointError) << c.name;
  }
}

// What PyTorch writes passes: a native checkpoint (with deflated code/ records) and a pickle.
TEST(ZipCheck, PyTorchsOwnFilesPass) {
  const fs::path dir = testing::CreateTestDir();
  M3vsNet net;
  SaveCheckpoint(dir / "model.ckpt", net);
  WriteStateDict(dir / "sd.pt", GetStateDict(*net));
  for (const char* name : {"model.ckpt", "sd.pt"}) {
    const std::vector<ZipRecord> records = CheckTorchZipFile(dir / name);
    bool has_data = false;
    for (const ZipRecord& r : records) {
      has_data = has_data || r.name.find("/data.pkl") != std::string::npos;
    }
    EXPECT_TRUE(has_data) << name;
  }
  std::ofstream(dir / "empty_dict.pt", std::ios::binary)
      << Zip({{"a/data.pkl", kDictPickle}, {"a/version", "3\n"}});
  EXPECT_EQ(CheckTorchZipFile(dir / "empty_dict.pt").size(), 2u);
  EXPECT_EQ(ReadStateDict(dir / "empty_dict.pt").size(), 0u);  // and LibTorch reads it
}

// What PyTorchStreamReader's constructor would throw on (and leak its zip state, LibTorch 1.13)
// is refused first.
TEST(ZipCheck, WhatLibTorchsReaderRefusesIsRefusedFirst) {
  const fs::path dir = testing::CreateTestDir();
  const Entry data{"a/data.pkl", kDictPickle};
  struct Case {
    const char* name;
    std::string bytes;
    const char* reason;
  } cases[] = {
      {"no_folder", Zip({{"data.pkl", kDictPickle}, {"version", "3\n"}}), "not in a folder"},
      {"no_version", Zip({data}), "no version record"},
      {"version_99", Zip({data, {"a/version", "99\n"}}), "version '99"},
      {"version_text", Zip({data, {"a/version", "three"}}), "version 'three'"},
      {"case_twice", Zip({data, {"a/version", "3"}, {"a/VERSION", "x"}}), "twice"},
      {"nul_name", Zip({data, {std::string("a/version\0x", 11), "3"}}), "NUL"},
  };
  for (const Case& c : cases) ExpectRefused(dir, c.name, c.bytes, c.reason);
  // The version record flagged as a directory (DOS attribute 0x10): miniz would extract nothing
  // and LibTorch parse an unwritten buffer (fuzzer finding).
  std::string directory = Zip({data, {"a/version", "3"}});
  directory[directory.rfind("a/version") - 46 + 38] = 0x10;
  std::ofstream(dir / "directory.pt", std::ios::binary) << directory;
  EXPECT_THROW(CheckTorchZipFile(dir / "directory.pt"), CheckpointError);
  // The version record flagged as patched data (general purpose bit 5): miniz's stat fails with
  // "unsupported feature" and LibTorch's reader leaked its zip state (fuzzer finding).
  std::string patched = Zip({data, {"a/version", "3"}});
  patched[patched.rfind("a/version") - 46 + 8] = 0x20;
  ExpectRefused(dir, "patched", patched, "unsupported zip feature");
  // A CRC that does not match the version's bytes.
  std::string bad_crc = Zip({data, {"a/version", "3"}});
  bad_crc[bad_crc.find("a/version") - 30 + 14] ^= 1;  // the local header's CRC, first byte
  const size_t central = bad_crc.rfind("a/version") - 46;
  bad_crc[central + 16] ^= 1;  // and the central directory's
  std::ofstream(dir / "bad_crc.pt", std::ios::binary) << bad_crc;
  EXPECT_THROW(CheckTorchZipFile(dir / "bad_crc.pt"), CheckpointError);
}

// The TorchScript sources of a torch::serialize archive: what OutputArchive writes passes, the
// rest (the importer crashed on a mutated one: fuzzer finding) is refused before it compiles.
TEST(ZipCheck, OnlyOutputArchivesTorchScriptIsCompiled) {
  const fs::path dir = testing::CreateTestDir();
  M3vsNet net;
  SaveCheckpoint(dir / "model.ckpt", net);
  EXPECT_NO_THROW(CheckModelFileContainer(dir / "model.ckpt"));

  const std::string root =
      "class Module(Module):\n  __parameters__ = [\"weight\", ]\n  __buffers__ = []\n"
      "  weight : Tensor\n  epoch : int\n  child : __torch__.___torch_mangle_0.Module\n";
  const std::string child =
      "class Module(Module):\n  __parameters__ = []\n  __buffers__ = []\n"
      "  __annotations__ = []\n  __annotations__[\"0\"] = __torch__.___torch_mangle_1.Module\n";
  const std::string leaf = "class Module(Module):\n  __parameters__ = []\n  name : str\n";
  using Sources = std::vector<std::pair<std::string, std::string>>;
  const Sources good = {{"code/__torch__.py", root},
                        {"code/__torch__/___torch_mangle_0.py", child},
                        {"code/__torch__/___torch_mangle_1.py", leaf}};
  EXPECT_NO_THROW(CheckTorchScriptSources(dir, good));
  struct Case {
    const char* name;
    Sources sources;
    const char* reason;
  } cases[] = {
      {"undefined", {good[0], good[1]}, "no code/ record defines it"},
      {"cycle",
       {good[0],
        good[1],
        {"code/__torch__/___torch_mangle_1.py", leaf + "  up : __torch__.Module\n"}},
       "contains itself"},
      {"method",
       {{"code/__torch__.py", root + "  def forward(self):\n    return 1\n"}},
       "unexpected line"},
      {"constant",
       {{"code/__torch__.py", "class Module(Module):\n  x : Final[int] = 3\n"}},
       "unexpected line"},
      {"two_classes", {{"code/__torch__.py", leaf + leaf}}, "a second class"},
      {"no_class", {{"code/__torch__.py", "  weight : Tensor\n"}}, "before the class"},
  };
  for (const Case& c : cases) {
    try {
      CheckTorchScriptSources(dir, c.sources);
      ADD_FAILURE() << c.name << ": accepted";
    } catch (const CheckpointError& e) {
      EXPECT_NE(std::string(e.what()).find(c.reason), std::string::npos) << c.name << e.what();
    }
  }
}

}  // namespace
}  // namespace m3vs::model
