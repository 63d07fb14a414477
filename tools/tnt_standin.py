#!/usr/bin/python3
"""Stand-ins for a Tanks and Temples scene's evaluation files, made from a ground-truth cloud, so
that `m3vs eval-tnt` can be tried and tested without the benchmark's data.

Usage: tools/tnt_standin.py GT.ply OUT_DIR [--margin M]

Writes OUT_DIR/Scene.ply (a copy of GT.ply), OUT_DIR/Scene.json (a SelectionPolygonVolume around
the cloud's bounding box, grown by M scene units, the format of the benchmark's <Scene>.json)
and OUT_DIR/Scene_trans.txt (the identity: the reconstruction is already in the GT frame).
Python stdlib and numpy only; binary little-endian or ASCII PLY with float x y z.
"""
import argparse
import json
import os
import shutil

import numpy as np


def read_xyz(path):
    with open(path, "rb") as f:
        header, props, count, fmt, element = [], [], 0, "ascii", ""
        while True:
            line = f.readline().decode("ascii").strip()
            header.append(line)
            if line.startswith("format"):
                fmt = line.split()[1]
            elif line.startswith("element"):
                element = line.split()[1]
                if element == "vertex":
                    count = int(line.split()[2])
            elif line.startswith("property") and element == "vertex":
                props.append(line.split())
            elif line == "end_header":
                break
        types = {"float": "<f4", "double": "<f8", "uchar": "u1", "uint8": "u1", "int": "<i4",
                 "float32": "<f4", "float64": "<f8", "uint": "<u4", "short": "<i2", "ushort": "<u2"}
        names = [p[-1] for p in props]
        if fmt == "ascii":
            data = np.loadtxt(f, max_rows=count, ndmin=2)
            return data[:, [names.index(c) for c in "xyz"]]
        dtype = np.dtype([(p[-1], types[p[1]]) for p in props])
        data = np.frombuffer(f.read(count * dtype.itemsize), dtype=dtype, count=count)
        return np.stack([data[c].astype(np.float64) for c in "xyz"], axis=1)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("gt")
    ap.add_argument("out")
    ap.add_argument("--margin", type=float, default=1.0)
    a = ap.parse_args()
    xyz = read_xyz(a.gt)
    lo, hi = xyz.min(axis=0) - a.margin, xyz.max(axis=0) + a.margin
    os.makedirs(a.out, exist_ok=True)
    shutil.copyfile(a.gt, os.path.join(a.out, "Scene.ply"))
    crop = {
        "axis_max": float(hi[2]), "axis_min": float(lo[2]), "orthogonal_axis": "Z",
        "class_name": "SelectionPolygonVolume", "version_major": 1, "version_minor": 0,
        "bounding_polygon": [[float(lo[0]), float(lo[1]), 0.0], [float(hi[0]), float(lo[1]), 0.0],
                             [float(hi[0]), float(hi[1]), 0.0], [float(lo[0]), float(hi[1]), 0.0]],
    }
    with open(os.path.join(a.out, "Scene.json"), "w") as f:
        json.dump(crop, f, indent=1)
    with open(os.path.join(a.out, "Scene_trans.txt"), "w") as f:
        f.write("1 0 0 0\n0 1 0 0\n0 0 1 0\n0 0 0 1\n")
    print(f"tnt_standin: {len(xyz)} GT points, crop {lo.round(2).tolist()} .. {hi.round(2).tolist()}"
          f" -> {a.out}")


if __name__ == "__main__":
    main()
