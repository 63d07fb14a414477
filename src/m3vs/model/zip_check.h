// A cheap structural check of a PyTorch zip container (torch::serialize archives, pickles written
// by torch::pickle_save or Python's torch.save) before LibTorch's reader and unpickler see it:
// LibTorch trusts the sizes and lengths a file claims, so a hostile one can make it allocate
// gigabytes (a record's claimed size, a pickle string's length, a memo index) before it fails
// (docs/reliability.md, "Fuzzing"). The check walks the central directory and every pickle
// program; it does not decompress or interpret anything.
#pragma once

#include <cstdint>
#include <filesystem>
#include <string>
#include <utility>
#include <vector>

namespace m3vs::model {

struct ZipRecord {
  std::string name;          // as stored, e.g. "archive/data.pkl"
  uint64_t data_offset = 0;  // of the (possibly compressed) bytes in the file
  uint64_t stored_size = 0;  // compressed size
  uint64_t size = 0;         // uncompressed size
  uint16_t method = 0;       // 0 stored, 8 deflate
  uint32_t crc32 = 0;        // as the central directory claims it
};

// The records of the zip in `bytes` (the file at `path`). CheckpointError naming `path` when the
// end-of-central-directory record is missing, an entry or its data lies outside the file, a
// method is neither stored nor deflate, a claimed size is impossible for the method (stored:
// sizes differ; deflate: above its 1032:1 ratio), names repeat, or there are no records.
std::vector<ZipRecord> CheckZipContainer(const std::filesystem::path& path,
                                         const std::string& bytes);

// Walks the pickle program of a stored record (protocol <= 5 opcodes): every length-prefixed
// argument fits in the record, memo indices stay below the number of opcodes read, the program
// ends with STOP. CheckpointError naming `path` and `record` otherwise. Deflated records are
// not walked (PyTorch stores its pickles).
void CheckPickleRecord(const std::filesystem::path& path,
                       const std::string& bytes,
                       const ZipRecord& record);

// Reads `path` and runs both checks (every record whose name ends in ".pkl"), then what
// PyTorchStreamReader's constructor requires, which LibTorch 1.13 does not clean up after when it
// throws (the zip reader's state leaks): names without NUL bytes and unique ignoring case (as
// its look-up compares them), the first record in a folder, a stored "version" record in that
// folder with a matching CRC and a number LibTorch supports. Returns the records. IoError when
// unreadable, CheckpointError naming `path` otherwise.
std::vector<ZipRecord> CheckTorchZipFile(const std::filesystem::path& path);

// Checks the TorchScript sources of a torch::serialize archive before LibTorch compiles them
// (its importer crashes on hostile ones: docs/reliability.md, "Fuzzing"): `sources` maps each
// record name under the archive's folder ("code/__torch__/___torch_mangle_0.py") to its text.
// Only what OutputArchive writes is accepted: per file one `class Module(Module):` with
// `__parameters__` / `__buffers__` / `__annotations__` lists of quoted names, `name : type` and
// `__annotations__["name"] = type` lines, the types Tensor, int, float, bool, str, Tuple/List of
// those, or a `__torch__....Module` class that one of the files defines, without cycles.
// CheckpointError naming `path` and the record otherwise.
void CheckTorchScriptSources(const std::filesystem::path& path,
                             const std::vector<std::pair<std::string, std::string>>& sources);

}  // namespace m3vs::model
