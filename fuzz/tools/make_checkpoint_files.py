#!/usr/bin/env python3
"""Writes the Python seed of fuzz/corpus/checkpoint/ and the hostile-size files of
fuzz/regressions/checkpoint/ (run from the repository root with Debian's python3-torch:
/usr/bin/python3 fuzz/tools/make_checkpoint_files.py). The seed is torch.save of a plain dict, as
tools/export_release_state_dict.py writes; the hostile files are zip containers whose claimed
sizes or pickle lengths would make LibTorch allocate gigabytes if m3vs handed them over unchecked
(model/zip_check.h refuses them), laid out as PyTorch's: local headers, central directory, end
record, with true CRCs. The other seeds come from fuzz_make_checkpoint_seeds (fuzz/README.md)."""
import os
import struct
import zlib

C = "fuzz/corpus/checkpoint"
R = "fuzz/regressions/checkpoint"


def zip_bytes(entries):
    """entries: (name, data, method, claimed_size, claimed_stored_size); None = the true size."""
    out, central = b"", b""
    for name, data, method, size, stored in entries:
        size = len(data) if size is None else size
        stored = len(data) if stored is None else stored
        name = name.encode()
        common = struct.pack("<HHHHHIIIHH", 20, 0, method, 0, 0, zlib.crc32(data), stored, size,
                             len(name), 0)
        central += (struct.pack("<IH", 0x02014B50, 20) + common +
                    struct.pack("<HHHIi", 0, 0, 0, 0, len(out)) + name)
        out += struct.pack("<I", 0x04034B50) + common + name + data
    n = len(entries)
    return out + central + struct.pack("<IHHHHIIH", 0x06054B50, 0, 0, n, n, len(central), len(out), 0)


def put(name, data):
    os.makedirs(R, exist_ok=True)
    with open(os.path.join(R, name), "wb") as f:
        f.write(data)


pkl = b"\x80\x02}q\x00."  # protocol 2: {}
version = ("a/version", b"3\n", 0, None, None)  # LibTorch's reader wants it before any pickle
put("record-claims-2gb.pt", zip_bytes([("a/data.pkl", pkl, 0, 0x7FFFFFF0, 0x7FFFFFF0), version]))
put("deflate-claims-2gb.pt", zip_bytes([("a/data.pkl", pkl, 0, None, None),
                                        ("a/code/x.py", b"0123456789", 8, 0x7FFFFFF0, None), version]))
put("pickle-string-2gb.pt",
    zip_bytes([("a/data.pkl", b"\x80\x02X" + struct.pack("<I", 0x7FFFFFF0) + b"abc.", 0, None, None), version]))
put("pickle-memo-4g.pt",
    zip_bytes([("a/data.pkl", b"\x80\x02}r" + struct.pack("<I", 0xFFFFFFF0) + b".", 0, None, None), version]))

import torch  # noqa: E402 (only the seed needs it)

torch.manual_seed(0)
os.makedirs(C, exist_ok=True)
torch.save({"module.feature.conv0.conv.weight": torch.randn(2, 3),
            "module.feature.conv0.bn.running_mean": torch.zeros(2),
            "module.feature.conv0.bn.num_batches_tracked": torch.tensor(5)},
           os.path.join(C, "release-state-dict-small.pt"), _use_new_zipfile_serialization=True)
