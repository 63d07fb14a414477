#!/usr/bin/env python3
"""Writes the binary and generated seeds of fuzz/corpus/ and the hostile-size files of
fuzz/regressions/ (run from the repository root: python3 fuzz/tools/make_seeds.py). The text seeds
are committed as they are; the .mat seeds come from fuzz_make_mat_seeds (matio)."""
import os
import struct

C = "fuzz/corpus"
R = "fuzz/regressions"


def put(path, data):
    os.makedirs(os.path.dirname(path), exist_ok=True)
    with open(path, "wb") as f:
        f.write(data if isinstance(data, bytes) else data.encode())


# --- PLY: ASCII, binary little-endian, with normals and colours, a list property.
pts = [(0.0, 0.0, 0.0), (1.0, 2.0, 3.0), (-1.5, 0.25, 9.0)]
put(f"{C}/ply/ascii-xyz.ply",
    "ply\nformat ascii 1.0\ncomment tiny\nelement vertex 3\nproperty float x\nproperty float y\n"
    "property float z\nend_header\n" + "".join(f"{x} {y} {z}\n" for x, y, z in pts))
hdr = ("ply\nformat binary_little_endian 1.0\nelement vertex 3\nproperty float x\nproperty float y\n"
       "property float z\nproperty float nx\nproperty float ny\nproperty float nz\n"
       "property uchar red\nproperty uchar green\nproperty uchar blue\nend_header\n")
body = b"".join(struct.pack("<6f3B", x, y, z, 0, 0, 1, 10, 20, 30) for x, y, z in pts)
put(f"{C}/ply/binary-normals-colors.ply", hdr.encode() + body)
hdr = ("ply\nformat binary_little_endian 1.0\nelement vertex 2\nproperty double x\n"
       "property double y\nproperty double z\nelement face 1\nproperty list uchar int vertex_indices\n"
       "end_header\n")
body = struct.pack("<3d", 1, 2, 3) + struct.pack("<3d", 4, 5, 6) + struct.pack("<B3i", 3, 0, 1, 1)
put(f"{C}/ply/binary-face-list.ply", hdr.encode() + body)
put(f"{C}/ply/ascii-face-list.ply",
    "ply\nformat ascii 1.0\nelement vertex 2\nproperty int x\nproperty short y\nproperty uint z\n"
    "property uchar r\nproperty uchar g\nproperty uchar b\nelement face 1\n"
    "property list uchar int vertex_indices\nend_header\n1 2 3 4 5 6\n7 8 9 10 11 12\n3 0 1 1\n")

# --- PFM: Pf 3x2 little-endian, PF 2x2 big-endian.
put(f"{C}/pfm/gray-le.pfm", b"Pf\n3 2\n-1.0\n" + struct.pack("<6f", *range(6)))
put(f"{C}/pfm/color-be.pfm", b"PF\n2 2\n1.0\n" + struct.pack(">12f", *range(12)))
put(f"{C}/pfm/gray-1x1.pfm", b"Pf 1 1 -2.5 " + struct.pack("<f", 4.0))

# --- COLMAP text (first byte: 0 cameras, 1 images, 2 points3D).
put(f"{C}/colmap_text/cameras.txt",
    b"\x00# Camera list\n1 PINHOLE 640 480 500 500 320 240\n2 SIMPLE_RADIAL 640 480 500 320 240 0.01\n"
    b"3 OPENCV 64 48 50 51 32 24 0.1 -0.1 0.001 0.002\n")
put(f"{C}/colmap_text/images.txt",
    b"\x01# Image list\n1 1 0 0 0 0.1 0.2 0.3 1 a.png\n10.5 20.5 -1 30 40 1\n"
    b"2 0.7071 0 0.7071 0 1 2 3 2 dir/b.jpg\n\n")
put(f"{C}/colmap_text/points3D.txt",
    b"\x02# 3D point list\n1 0.5 0.25 3 255 128 0 0.75 1 1 2 0\n2 1 1 1 0 0 0 0 1 0\n")

# --- COLMAP binary (first byte: 0 cameras, 1 images, 2 points3D), little-endian.
cams = struct.pack("<Q", 2)
cams += struct.pack("<IiQQ", 1, 1, 640, 480) + struct.pack("<4d", 500, 500, 320, 240)  # PINHOLE
cams += struct.pack("<IiQQ", 2, 2, 64, 48) + struct.pack("<4d", 50, 32, 24, 0.01)  # SIMPLE_RADIAL
put(f"{C}/colmap_binary/cameras.bin", b"\x00" + cams)
imgs = struct.pack("<Q", 2)
imgs += struct.pack("<I4d3dI", 1, 1, 0, 0, 0, 0.1, 0.2, 0.3, 1) + b"a.png\0"
imgs += struct.pack("<Q", 2) + struct.pack("<ddQ", 10.5, 20.5, 2**64 - 1) + struct.pack("<ddQ", 30, 40, 1)
imgs += struct.pack("<I4d3dI", 2, 0.7071, 0, 0.7071, 0, 1, 2, 3, 2) + b"b.jpg\0" + struct.pack("<Q", 0)
put(f"{C}/colmap_binary/images.bin", b"\x01" + imgs)
pts3 = struct.pack("<Q", 2)
pts3 += struct.pack("<Q3d3Bd", 1, 0.5, 0.25, 3, 255, 128, 0, 0.75) + struct.pack("<Q", 2)
pts3 += struct.pack("<II", 1, 1) + struct.pack("<II", 2, 0)
pts3 += struct.pack("<Q3d3Bd", 2, 1, 1, 1, 0, 0, 0, 0) + struct.pack("<Q", 0)
put(f"{C}/colmap_binary/points3D.bin", b"\x02" + pts3)

# --- Hostile sizes (issue 14 item 3): headers that claim far more than the file holds.
put(f"{R}/ply/hostile-1e12-vertices-ascii.ply",
    "ply\nformat ascii 1.0\nelement vertex 1000000000000\nproperty float x\nproperty float y\n"
    "property float z\nend_header\n0 0 0\n")
put(f"{R}/ply/hostile-1e12-vertices-binary.ply",
    b"ply\nformat binary_little_endian 1.0\nelement vertex 1000000000000\nproperty float x\n"
    b"property float y\nproperty float z\nend_header\n" + struct.pack("<3f", 0, 0, 0))
put(f"{R}/ply/hostile-list-2e9.ply",
    b"ply\nformat binary_little_endian 1.0\nelement vertex 1\nproperty float x\nproperty float y\n"
    b"property float z\nelement face 1\nproperty list uint int vertex_indices\nend_header\n"
    + struct.pack("<3f", 0, 0, 0) + struct.pack("<I", 2000000000) + struct.pack("<i", 0))
put(f"{R}/pfm/hostile-100000x100000.pfm", b"Pf\n100000 100000\n-1.0\n" + struct.pack("<4f", 0, 0, 0, 0))
put(f"{R}/pfm/hostile-int-overflow.pfm", b"PF\n2147483647 2147483647\n-1.0\n" + struct.pack("<f", 0))
for sel, name in ((0, "cameras"), (1, "images"), (2, "points3D")):
    put(f"{R}/colmap_binary/hostile-count-2p40-{name}.bin", bytes([sel]) + struct.pack("<Q", 2**40)
        + b"\0" * 64)
put(f"{R}/colmap_binary/hostile-points2d-2p40.bin", b"\x01" + struct.pack("<Q", 1)
    + struct.pack("<I4d3dI", 1, 1, 0, 0, 0, 0, 0, 0, 1) + b"a.png\0" + struct.pack("<Q", 2**40))
put(f"{R}/colmap_binary/hostile-track-2p40.bin", b"\x02" + struct.pack("<Q", 1)
    + struct.pack("<Q3d3Bd", 1, 0, 0, 0, 0, 0, 0, 0) + struct.pack("<Q", 2**40))
put(f"{R}/colmap_binary/hostile-name-no-nul.bin", b"\x01" + struct.pack("<Q", 1)
    + struct.pack("<I4d3dI", 1, 1, 0, 0, 0, 0, 0, 0, 1) + b"a" * 4096)
put(f"{R}/colmap_binary/hostile-camera-size-2p63.bin", b"\x00" + struct.pack("<Q", 1)
    + struct.pack("<IiQQ", 1, 1, 2**63, 2**63) + struct.pack("<4d", 1, 1, 1, 1))

# --- .mat, zlib-compressed with huge dims: the hostile v5 file of make_mat_seeds.c (run it
# first) with its ObsMask element wrapped in an miCOMPRESSED element, so matio inflates a header
# that claims 10^15 elements.
import zlib  # noqa: E402

src = f"{R}/mat/hostile-dims-1e15-v5.mat"
if os.path.exists(src):
    raw = open(src, "rb").read()
    out, off = bytearray(raw[:128]), 128
    elements = []
    while off < len(raw):
        typ, length = struct.unpack_from("<II", raw, off)
        padded = (length + 7) // 8 * 8
        elements.append(raw[off:off + 8 + padded])
        off += 8 + padded
    for i, el in enumerate(elements):
        if i == len(elements) - 1:  # ObsMask, written last
            z = zlib.compress(el)
            el = struct.pack("<II", 15, len(z)) + z
        out += el
    put(f"{R}/mat/hostile-dims-1e15-v7-compressed.mat", bytes(out))
