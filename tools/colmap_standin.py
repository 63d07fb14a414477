#!/usr/bin/python3
"""A small COLMAP model made from an m3vs scan with depth ground truth (m3vs synth), so that
`m3vs import-colmap` can be tried, and tested, without COLMAP.

Usage: tools/colmap_standin.py SCAN OUT [--points N] [--seed S]

Writes OUT/sparse/{cameras,images,points3D}.txt (one PINHOLE camera per image, world-to-camera
poses as COLMAP stores them) and copies the images to OUT/images/. The 3D points are GT depths of
random pixels, back-projected; each is observed in every image where it projects inside the
image and agrees with that image's GT depth within 0.5 % (so tracks respect occlusion), and kept
when seen at least twice. Python stdlib and numpy only.
"""
import argparse
import math
import os
import shutil
import sys

import numpy as np


def read_cam(path):
    rows = [l.split() for l in open(path) if l.strip()]
    ext = np.array([[float(x) for x in r] for r in rows[1:5]])
    k = np.array([[float(x) for x in r] for r in rows[6:9]])
    return ext, k


def read_pfm(path):
    with open(path, "rb") as f:
        kind = f.readline().strip()
        if kind != b"Pf":
            sys.exit(f"{path}: not a one-channel PFM")
        w, h = (int(x) for x in f.readline().split())
        scale = float(f.readline())
        data = np.frombuffer(f.read(w * h * 4), dtype="<f4" if scale < 0 else ">f4")
    return np.flipud(data.reshape(h, w)).astype(np.float64)


def quaternion(r):
    """(qw, qx, qy, qz) of a rotation matrix (COLMAP's convention, w >= 0)."""
    t = np.trace(r)
    if t > 0:
        s = math.sqrt(t + 1.0) * 2
        q = [0.25 * s, (r[2, 1] - r[1, 2]) / s, (r[0, 2] - r[2, 0]) / s, (r[1, 0] - r[0, 1]) / s]
    else:
        i = int(np.argmax(np.diag(r)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = math.sqrt(1.0 + r[i, i] - r[j, j] - r[k, k]) * 2
        q = [0.0] * 4
        q[0] = (r[k, j] - r[j, k]) / s
        q[1 + i] = 0.25 * s
        q[1 + j] = (r[j, i] + r[i, j]) / s
        q[1 + k] = (r[k, i] + r[i, k]) / s
    q = np.array(q)
    return q if q[0] >= 0 else -q


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("scan")
    ap.add_argument("out")
    ap.add_argument("--points", type=int, default=3000, help="back-projected pixels tried")
    ap.add_argument("--seed", type=int, default=1)
    a = ap.parse_args()
    names = sorted(n for n in os.listdir(os.path.join(a.scan, "images")) if n[0] != ".")
    if not names:
        sys.exit(f"{a.scan}/images: no images")
    views = []
    for n in names:
        stem = os.path.splitext(n)[0]
        ext, k = read_cam(os.path.join(a.scan, "cams", stem + "_cam.txt"))
        depth = read_pfm(os.path.join(a.scan, "depth_gt", stem + ".pfm"))
        views.append({"name": n, "ext": ext, "k": k, "depth": depth})
    h, w = views[0]["depth"].shape

    rng = np.random.default_rng(a.seed)
    points = []  # world xyz
    for _ in range(a.points):
        v = views[rng.integers(len(views))]
        u, y = rng.integers(w), rng.integers(h)
        d = v["depth"][y, u]
        if not (np.isfinite(d) and d > 0):
            continue
        cam = d * np.linalg.solve(v["k"], np.array([u, y, 1.0]))
        r, t = v["ext"][:3, :3], v["ext"][:3, 3]
        points.append(r.T @ (cam - t))

    obs = [[] for _ in views]  # per image: (x, y, point id)
    tracks = {}
    for pid, x in enumerate(points, start=1):
        track = []
        for iid, v in enumerate(views):
            c = v["ext"][:3, :3] @ x + v["ext"][:3, 3]
            if c[2] <= 0:
                continue
            p = v["k"] @ c
            u, y = p[0] / p[2], p[1] / p[2]
            iu, iy = int(round(u)), int(round(y))
            if not (0 <= iu < w and 0 <= iy < h):
                continue
            g = v["depth"][iy, iu]
            if np.isfinite(g) and abs(g - c[2]) < 0.005 * c[2]:
                track.append((iid, len(obs[iid])))
                obs[iid].append((u, y, pid))
        if len(track) >= 2:
            tracks[pid] = track
        else:  # unused: drop its observations' point id
            for iid, idx in track:
                u, y, _ = obs[iid][idx]
                obs[iid][idx] = (u, y, -1)

    sparse = os.path.join(a.out, "sparse")
    os.makedirs(sparse, exist_ok=True)
    os.makedirs(os.path.join(a.out, "images"), exist_ok=True)
    with open(os.path.join(sparse, "cameras.txt"), "w") as f:
        f.write("# CAMERA_ID, MODEL, WIDTH, HEIGHT, PARAMS[]\n")
        for i, v in enumerate(views, start=1):
            k = v["k"]
            f.write(f"{i} PINHOLE {w} {h} {k[0,0]!r} {k[1,1]!r} {k[0,2]!r} {k[1,2]!r}\n")
    with open(os.path.join(sparse, "images.txt"), "w") as f:
        f.write("# IMAGE_ID, QW, QX, QY, QZ, TX, TY, TZ, CAMERA_ID, NAME\n# POINTS2D[] as (X, Y, POINT3D_ID)\n")
        for i, v in enumerate(views, start=1):
            q, t = quaternion(v["ext"][:3, :3]), v["ext"][:3, 3]
            f.write(f"{i} " + " ".join(repr(float(x)) for x in [*q, *t]) + f" {i} {v['name']}\n")
            f.write(" ".join(f"{u:.3f} {y:.3f} {pid}" for u, y, pid in obs[i - 1]) + "\n")
            shutil.copyfile(os.path.join(a.scan, "images", v["name"]),
                            os.path.join(a.out, "images", v["name"]))
    with open(os.path.join(sparse, "points3D.txt"), "w") as f:
        f.write("# POINT3D_ID, X, Y, Z, R, G, B, ERROR, TRACK[] as (IMAGE_ID, POINT2D_IDX)\n")
        for pid, track in tracks.items():
            x = points[pid - 1]
            t = " ".join(f"{iid + 1} {idx}" for iid, idx in track)
            f.write(f"{pid} {x[0]!r} {x[1]!r} {x[2]!r} 128 128 128 0.5 {t}\n")
    print(f"colmap_standin: {len(views)} images, {len(tracks)} points -> {sparse}")


if __name__ == "__main__":
    main()
