#!/usr/bin/python3
"""The m3vs CLI, tested as a user runs it: through the binary, one ctest per command.

Usage: tests/cli_test.py --m3vs BIN --scan SCAN --work DIR COMMAND
  SCAN  a small synthetic scan with ground truth (m3vs synth --layout scan), shared read-only
  DIR   this command's own folder (emptied first)

For each command: the happy path on the small scan, checking that the outputs exist and that their
shapes and values are right (recomputed here from the files where that is possible), and bad input
(a missing file, a bad flag value, a wrong layout), each of which must exit with code 1 (never a
signal), print a one-line cause naming the path or flag, and leave no output behind.
Python stdlib and numpy only.
"""
import argparse
import json
import math
import os
import re
import shutil
import subprocess
import sys

import numpy as np

SRC = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.join(SRC, "tools"))
from tnt_standin import read_xyz as read_ply_xyz  # noqa: E402  (the stand-in's PLY reader)
SYNTH_MODEL = os.path.join(SRC, "models", "m3vs-synthetic.ckpt")
SYNTH_VIEWS = ["--num-depth", "48", "--interval-scale", "4.24"]  # as the synthetic model trained
A = None  # the parsed arguments
failures = []


def run(args, expect=0, cwd=None):
    p = subprocess.run([A.m3vs] + args, capture_output=True, text=True, cwd=cwd, timeout=900)
    if p.returncode < 0:
        fail(f"m3vs {' '.join(args)}: killed by signal {-p.returncode}\n{p.stderr[-2000:]}")
    elif expect is not None and p.returncode != expect:
        fail(f"m3vs {' '.join(args)}: exit {p.returncode}, expected {expect}\n"
             f"{p.stdout[-1500:]}{p.stderr[-2000:]}")
    return p


def fail(message):
    failures.append(message)
    print("FAIL: " + message, flush=True)


def check(cond, message):
    if not cond:
        fail(message)
    return cond


def bad(args, cause, outputs):
    """A bad invocation: exit 1, an error line matching `cause`, none of `outputs` written."""
    for o in outputs:
        check(not os.path.exists(o), f"test setup: {o} exists before the bad run")
    p = run(args, expect=1)
    text = p.stdout + p.stderr
    lines = [l for l in text.splitlines() if re.search(cause, l)]
    check(lines, f"m3vs {' '.join(args)}: no line names the cause /{cause}/:\n{text[-1500:]}")
    check("terminate called" not in text and "Traceback" not in text,
          f"m3vs {' '.join(args)}: crashed:\n{text[-1500:]}")
    for o in outputs:
        check(not os.path.exists(o), f"m3vs {' '.join(args)}: left {o} behind")
        parent = os.path.dirname(o) or "."
        if os.path.isdir(parent):
            tmp = [n for n in os.listdir(parent) if ".tmp" in n or n.startswith(".m3vs")]
            check(not tmp, f"m3vs {' '.join(args)}: left temporary files {tmp} in {parent}")
    print(f"ok   bad input: m3vs {' '.join(args)[:110]}", flush=True)


def read_pfm(path):
    with open(path, "rb") as f:
        kind = f.readline().strip()
        w, h = (int(x) for x in f.readline().split())
        scale = float(f.readline())
        c = 3 if kind == b"PF" else 1
        data = np.frombuffer(f.read(w * h * c * 4), dtype="<f4" if scale < 0 else ">f4")
    return np.flipud(data.reshape((h, w, c) if c == 3 else (h, w))).astype(np.float64)


def read_cam(path):
    rows = [l.split() for l in open(path) if l.strip()]
    return (np.array([[float(x) for x in r] for r in rows[1:5]]),
            np.array([[float(x) for x in r] for r in rows[6:9]]),
            [float(x) for x in rows[9]])


def views_of(scan):
    return sorted(os.path.splitext(n)[0] for n in os.listdir(os.path.join(scan, "images")))


def w(*parts):
    return os.path.join(A.work, *parts)


def infer_small(out):
    """The shipped synthetic model's maps of the small scan (a prerequisite of several tests)."""
    if not os.path.isdir(out):
        run(["infer", A.scan, "--checkpoint", SYNTH_MODEL, "--out", out, "--no-progress"] +
            SYNTH_VIEWS)
    return out


def fuse_small(out):
    if not os.path.exists(out):
        run(["fuse", A.scan, infer_small(w("depths")), "--out", out, "--no-progress"])
    return out


# ---- one function per command ----------------------------------------------------------------

def test_synth():
    out = w("synth")
    run(["synth", "--out", out, "--layout", "both", "--scans", "1", "--views", "4", "--width", "160",
         "--height", "128", "--train-width", "160", "--train-height", "128", "--seed", "5",
         "--no-progress"])
    scan = os.path.join(out, "dtu_testing", "scan1")
    views = views_of(scan)
    check(len(views) == 4, f"synth: {len(views)} images, expected 4")
    for v in views:
        ext, k, rng = read_cam(os.path.join(scan, "cams", v + "_cam.txt"))
        d = read_pfm(os.path.join(scan, "depth_gt", v + ".pfm"))
        check(d.shape == (128, 160), f"synth: depth_gt {v} shape {d.shape}")
        r = ext[:3, :3]
        check(np.allclose(r @ r.T, np.eye(3), atol=1e-9), f"synth: cam {v} rotation not orthonormal")
        valid = d[np.isfinite(d) & (d > 0)]
        check(valid.size > 0.3 * d.size, f"synth: {v} has {valid.size} valid GT depths")
        lo, hi = rng[0], rng[0] + rng[1] * (rng[2] if len(rng) > 2 else 192)
        inside = ((valid > lo) & (valid < hi)).mean()  # the far table may leave the range
        check(inside > 0.95, f"synth: {v}: {100 * inside:.1f} % of the GT depths in the cam's range")
    check(os.path.isfile(os.path.join(out, "dtu_training", "train.txt")), "synth: no train.txt")
    bad(["synth", "--out", w("bad1"), "--layout", "cube"], r"--layout", [w("bad1")])
    bad(["synth", "--out", w("bad2"), "--views", "abc"], r"--views", [w("bad2")])
    open(w("a-file"), "w").close()
    bad(["synth", "--out", w("a-file", "sub"), "--scans", "1", "--views", "4", "--width", "64",
         "--height", "64", "--layout", "scan", "--no-progress"], r"a-file", [w("a-file", "sub")])


def test_inspect():
    p = run(["inspect", A.scan])
    check(re.search(r"scan", p.stdout, re.I) and str(len(views_of(A.scan))) in p.stdout,
          f"inspect: the summary does not name the scan and its {len(views_of(A.scan))} views:\n"
          f"{p.stdout}")
    bad(["inspect", w("missing")], r"missing", [])
    bad(["inspect", os.path.join(SRC, "docs")], r"docs", [])
    bad(["inspect", A.scan, "--bogus"], r"--bogus", [])


def make_colmap():
    out = w("colmap")
    subprocess.run([sys.executable, os.path.join(SRC, "tools", "colmap_standin.py"), A.scan, out],
                   check=True, capture_output=True)
    return out


def test_import_colmap():
    colmap = make_colmap()
    out = w("imported")
    run(["import-colmap", os.path.join(colmap, "sparse"), os.path.join(colmap, "images"), out])
    views = views_of(A.scan)
    check(views_of(out) == views, f"import-colmap: views {views_of(out)} != {views}")
    for v in views:
        e1, k1, r1 = read_cam(os.path.join(out, "cams", v + "_cam.txt"))
        e0, k0, r0 = read_cam(os.path.join(A.scan, "cams", v + "_cam.txt"))
        check(np.allclose(e1, e0, atol=1e-6) and np.allclose(k1, k0, atol=1e-6),
              f"import-colmap: view {v}'s camera differs from the scan's")
        gt = read_pfm(os.path.join(A.scan, "depth_gt", v + ".pfm"))
        g = gt[np.isfinite(gt) & (gt > 0)]
        check(r1[0] <= np.quantile(g, 0.05) and r1[-1] >= np.quantile(g, 0.95) * 0.9,
              f"import-colmap: view {v}'s depth range {r1} misses the scene")
    check(os.path.isfile(os.path.join(out, "pair.txt")), "import-colmap: no pair.txt")
    s = os.path.join(colmap, "sparse")
    bad(["import-colmap", w("no-model"), os.path.join(colmap, "images"), w("bad1")], r"no-model",
        [w("bad1")])
    bad(["import-colmap", s, os.path.join(colmap, "images"), w("bad2"), "--num-sources", "x"],
        r"--num-sources", [w("bad2")])
    bad(["import-colmap", A.scan, os.path.join(colmap, "images"), w("bad3")], re.escape(A.scan),
        [w("bad3")])


def test_train():
    data = w("data")
    run(["synth", "--out", data, "--layout", "training", "--scans", "3", "--views", "4",
         "--train-width", "160", "--train-height", "128", "--seed", "2", "--no-progress"])
    root = data  # --layout training writes the layout at --out itself
    out = w("run")
    common = ["--set", "data.batch_size=1", "--set", "data.num_depth=48", "--set",
              "data.interval_scale=4.24", "--set",
              "train.max_steps=2", "--set", "data.max_val_samples=1", "--set", "train.threads=2"]
    run(["train", "--config", os.path.join(SRC, "configs", "paper.json"), "--set",
         f"data.root={root}", "--set", f"train.out_dir={out}"] + common)
    check(os.path.isfile(os.path.join(out, "model.ckpt")), "train: no model.ckpt")
    rows = [json.loads(l) for l in open(os.path.join(out, "metrics.jsonl")) if l.strip()]
    steps = [r for r in rows if "total" in r]
    check(len(steps) == 2, f"train: {len(steps)} step rows in metrics.jsonl, expected 2")
    check(all(math.isfinite(r["total"]) and r["photo"] > 0 and r["valid_fraction"] > 0.1
              for r in steps), f"train: the photometric loss saw no pixels: {steps}")
    paper = os.path.join(SRC, "configs", "paper.json")
    bad(["train", "--config", w("missing.json"), "--set", f"train.out_dir={w('bad1')}"],
        r"missing\.json", [w("bad1")])
    bad(["train", "--config", paper, "--set", f"data.root={root}", "--set",
         f"train.out_dir={w('bad2')}", "--set", "data.num_depth=7"], r"data\.num_depth",
        [w("bad2")])
    bad(["train", "--config", paper, "--set", f"data.root={os.path.join(SRC, 'docs')}", "--set",
         f"train.out_dir={w('bad3')}"] + common, r"docs", [w("bad3")])


def test_infer():
    out = infer_small(w("depths"))
    views = views_of(A.scan)
    for v in views:
        d = read_pfm(os.path.join(out, "depth_est", v + ".pfm"))
        c = read_pfm(os.path.join(out, "confidence", v + ".pfm"))
        n = read_pfm(os.path.join(out, "normal", v + ".pfm"))
        check(d.shape == (32, 40) and c.shape == (32, 40) and n.shape == (32, 40, 3),
              f"infer: view {v} shapes {d.shape} {c.shape} {n.shape}, expected 1/4 of 160x128")
        _, _, r = read_cam(os.path.join(A.scan, "cams", v + "_cam.txt"))
        lo, hi = r[0], r[0] + r[1] * 4.24 * 47
        check(np.all(np.isfinite(d)) and d.min() >= lo - 1e-3 and d.max() <= hi + 1e-3,
              f"infer: view {v} depths {d.min():.1f}..{d.max():.1f} outside [{lo}, {hi}]")
        check(c.min() >= 0 and c.max() <= 1 + 1e-6, f"infer: view {v} confidence outside [0, 1]")
        norms = np.linalg.norm(n.reshape(-1, 3), axis=1)
        check(np.allclose(norms[np.isfinite(norms)], 1, atol=1e-3), f"infer: {v} normals not unit")
    bad(["infer", w("missing-scan"), "--out", w("bad1")], r"missing-scan", [w("bad1")])
    bad(["infer", A.scan, "--out", w("bad2"), "--precision", "fp8"], r"--precision", [w("bad2")])
    bad(["infer", os.path.join(SRC, "docs"), "--out", w("bad3")], r"docs", [w("bad3")])
    bad(["infer", A.scan, "--out", w("bad4"), "--checkpoint", w("none.ckpt")], r"none\.ckpt",
        [w("bad4")])


def test_fuse():
    cloud = fuse_small(w("cloud.ply"))
    xyz = read_ply_xyz(cloud)
    gt = read_ply_xyz(os.path.join(A.scan, "gt", "points.ply"))
    check(len(xyz) > 100, f"fuse: {len(xyz)} points")
    lo, hi = gt.min(axis=0) - 50, gt.max(axis=0) + 50
    inside = np.all((xyz > lo) & (xyz < hi), axis=1).mean()
    check(inside > 0.9, f"fuse: only {100 * inside:.0f} % of the points lie near the GT cloud")
    depths = w("depths")
    bad(["fuse", A.scan, w("missing"), "--out", w("bad1.ply")], r"missing", [w("bad1.ply")])
    bad(["fuse", A.scan, depths, "--out", w("bad2.ply"), "--fusion", "best"], r"--fusion",
        [w("bad2.ply")])
    bad(["fuse", A.scan, A.scan, "--out", w("bad3.ply")], r"depth_est", [w("bad3.ply")])


def test_eval_depth():
    depths = infer_small(w("depths"))
    out = w("eval")
    run(["eval-depth", depths, A.scan, "--out", out, "--interval-scale", "4.24"])
    j = json.load(open(os.path.join(out, "depth_metrics.json")))
    for view in j["views"]:
        stem = f"{view['id']:08d}"
        est = read_pfm(os.path.join(depths, "depth_est", stem + ".pfm"))
        gt = read_pfm(os.path.join(A.scan, "depth_gt", stem + ".pfm"))[::4, ::4]
        ok = np.isfinite(gt) & (gt > 0)
        err = np.abs(est - gt)[ok]
        check(abs(err.mean() - view["mae"]) < 1e-3 * max(1, err.mean()),
              f"eval-depth: view {stem} MAE {view['mae']} != recomputed {err.mean()}")
        check(abs((err <= 8).mean() - view["within"]["<=8"]) < 1e-9,
              f"eval-depth: view {stem} within 8 differs from the recomputed {(err <= 8).mean()}")
        check(abs(view["interval"] - 2.5 * 4.24) < 1e-9, f"eval-depth: interval {view['interval']}")
    check(len(os.listdir(os.path.join(out, "error_maps"))) == len(j["views"]), "eval-depth: maps")
    bad(["eval-depth", w("missing"), A.scan, "--out", w("bad1")], r"missing", [w("bad1")])
    bad(["eval-depth", depths, A.scan, "--out", w("bad2"), "--interval-scale", "-1"],
        r"--interval-scale|interval_scale", [w("bad2")])
    bad(["eval-depth", depths, os.path.join(SRC, "docs"), "--out", w("bad3")], r"docs",
        [w("bad3")])


def test_eval_sparse():
    depths = infer_small(w("depths"))
    colmap = make_colmap()
    out = w("sparse.json")
    run(["eval-sparse", depths, A.scan, "--colmap", os.path.join(colmap, "sparse"), "--json", out])
    j = json.load(open(out))
    text = json.dumps(j)
    check("coverage" in text and "median" in text, f"eval-sparse: JSON lacks coverage: {text[:300]}")
    bad(["eval-sparse", depths, A.scan, "--colmap", w("missing"), "--json", w("bad1.json")],
        r"missing", [w("bad1.json")])
    bad(["eval-sparse", depths, A.scan, "--colmap", os.path.join(colmap, "sparse"), "--json",
         w("bad2.json"), "--threads", "-3"], r"--threads", [w("bad2.json")])
    bad(["eval-sparse", depths, os.path.join(SRC, "docs"), "--json", w("bad3.json")], r"docs",
        [w("bad3.json")])


def test_adapt():
    out = w("adapted.ckpt")
    run(["adapt", A.scan, "--checkpoint", SYNTH_MODEL, "--out", out, "--steps", "2",
         "--crop-width", "128", "--crop-height", "96"] + SYNTH_VIEWS)
    check(os.path.getsize(out) > 1e6, "adapt: the adapted model is missing or tiny")
    run(["infer", A.scan, "--checkpoint", out, "--out", w("adapted-depths"), "--no-progress"] +
        SYNTH_VIEWS)
    bad(["adapt", A.scan, "--checkpoint", w("none.ckpt"), "--out", w("bad1.ckpt")], r"none\.ckpt",
        [w("bad1.ckpt")])
    bad(["adapt", A.scan, "--out", w("bad2.ckpt"), "--precision", "fp4"], r"--precision",
        [w("bad2.ckpt")])
    bad(["adapt", os.path.join(SRC, "docs"), "--out", w("bad3.ckpt"), "--steps", "1"], r"docs",
        [w("bad3.ckpt")])


def test_eval_dtu():
    cloud = fuse_small(w("cloud.ply"))
    gt = os.path.join(A.scan, "gt")
    single = w("dtu.json")
    run(["eval-dtu", "--pred", cloud, "--gt", os.path.join(gt, "points.ply"), "--obsmask",
         os.path.join(gt, "ObsMask.mat"), "--plane", os.path.join(gt, "Plane.mat"), "--json", single])
    s = json.load(open(single))
    check(0 < s["accuracy"]["mean"] < 20 and 0 < s["completeness"]["mean"] < 20,
          f"eval-dtu: {s['accuracy']} {s['completeness']}")
    check(abs(s["overall"] - (s["accuracy"]["mean"] + s["completeness"]["mean"]) / 2) < 1e-9,
          "eval-dtu: overall is not the mean of accuracy and completeness")
    # A batch over a DTU-layout folder made of the scan's GT, and the name m3vs writes.
    dtu = w("MVS Data")
    os.makedirs(os.path.join(dtu, "Points", "stl"))
    os.makedirs(os.path.join(dtu, "ObsMask"))
    os.symlink(os.path.join(gt, "points.ply"), os.path.join(dtu, "Points", "stl", "stl001_total.ply"))
    os.symlink(os.path.join(gt, "ObsMask.mat"), os.path.join(dtu, "ObsMask", "ObsMask1_10.mat"))
    os.symlink(os.path.join(gt, "Plane.mat"), os.path.join(dtu, "ObsMask", "Plane1.mat"))
    os.makedirs(w("preds", "scan1"))
    shutil.copyfile(cloud, w("preds", "scan1", "cloud.ply"))
    run(["eval-dtu", "--pred-dir", w("preds"), "--dtu", dtu, "--scans", "1", "--json", w("b.json")])
    b = json.load(open(w("b.json")))
    check(abs(b["summary"]["overall"] - s["overall"]) < 1e-9,
          f"eval-dtu: batch overall {b['summary']['overall']} != single {s['overall']}")
    p = run(["eval-dtu", "--pred", cloud, "--gt", os.path.join(gt, "points.ply"), "--obsmask",
             os.path.join(gt, "ObsMask.mat"), "--plane", os.path.join(gt, "Plane.mat")])
    check("scan -1" not in p.stdout, "eval-dtu: prints 'scan -1' without --scan")
    args = ["--gt", os.path.join(gt, "points.ply"), "--obsmask", os.path.join(gt, "ObsMask.mat"),
            "--plane", os.path.join(gt, "Plane.mat")]
    bad(["eval-dtu", "--pred", w("missing.ply"), "--json", w("bad1.json")] + args, r"missing\.ply",
        [w("bad1.json")])
    bad(["eval-dtu", "--pred", cloud, "--json", w("bad2.json"), "--spacing", "abc"] + args,
        r"--spacing", [w("bad2.json")])
    bad(["eval-dtu", "--pred-dir", w("preds"), "--dtu", A.scan, "--scans", "1", "--json",
         w("bad3.json")], r"stl001_total|ObsMask", [w("bad3.json")])


def make_tnt():
    out = w("tnt")
    subprocess.run([sys.executable, os.path.join(SRC, "tools", "tnt_standin.py"),
                    os.path.join(A.scan, "gt", "points.ply"), out], check=True, capture_output=True)
    return out


def test_eval_tnt():
    cloud = fuse_small(w("cloud.ply"))
    t = make_tnt()
    args = ["--gt", os.path.join(t, "Scene.ply"), "--crop", os.path.join(t, "Scene.json"),
            "--align", os.path.join(t, "Scene_trans.txt")]
    run(["eval-tnt", "--pred", cloud, "--tau", "5", "--json", w("tnt.json")] + args)
    j = json.load(open(w("tnt.json")))
    text = json.dumps(j)
    f = re.search(r'"f_?score": ([0-9.eE+-]+)', text)
    check(f and 0 < float(f.group(1)) <= 100, f"eval-tnt: F-score missing or out of range: {text[:400]}")
    bad(["eval-tnt", "--pred", cloud, "--json", w("bad1.json"), "--gt", os.path.join(t, "Scene.ply"),
         "--crop", w("missing.json"), "--align", os.path.join(t, "Scene_trans.txt")],
        r"missing\.json", [w("bad1.json")])
    bad(["eval-tnt", "--pred", cloud, "--json", w("bad2.json"), "--tau", "big"] + args, r"--tau",
        [w("bad2.json")])
    bad(["eval-tnt", "--pred", cloud, "--json", w("bad3.json"), "--gt", os.path.join(t, "Scene.ply"),
         "--crop", os.path.join(t, "Scene_trans.txt"), "--align", os.path.join(t, "Scene.json")],
        r"Scene_trans\.txt|Scene\.json", [w("bad3.json")])


def test_eval_cloud():
    cloud = fuse_small(w("cloud.ply"))
    gt = os.path.join(A.scan, "gt", "points.ply")
    run(["eval-cloud", "--pred", cloud, "--gt", gt, "--tau", "2,8", "--json", w("c.json")])
    j = json.load(open(w("c.json")))
    text = json.dumps(j)
    check("accuracy" in text and "completeness" in text, f"eval-cloud: {text[:300]}")
    bad(["eval-cloud", "--pred", w("missing.ply"), "--gt", gt, "--json", w("bad1.json")],
        r"missing\.ply", [w("bad1.json")])
    bad(["eval-cloud", "--pred", cloud, "--gt", gt, "--json", w("bad2.json"), "--tau", "x"],
        r"--tau", [w("bad2.json")])
    bad(["eval-cloud", "--pred", os.path.join(A.scan, "pair.txt"), "--gt", gt, "--json",
         w("bad3.json")], r"pair\.txt", [w("bad3.json")])


def test_reconstruct():
    # A scan fresh from import-colmap, with no --checkpoint: the shipped default model.
    colmap = make_colmap()
    scan = w("imported")
    run(["import-colmap", os.path.join(colmap, "sparse"), os.path.join(colmap, "images"), scan])
    out = w("recon")
    run(["reconstruct", scan, "--out", out, "--num-depth", "64"])
    m = json.load(open(os.path.join(out, "metrics.json")))
    check(m["points"] > 0 and m["views"] == len(views_of(scan)), f"reconstruct: {m}")
    check(os.path.isfile(os.path.join(out, "summary.html")), "reconstruct: no summary.html")
    bad(["reconstruct", w("missing"), "--out", w("bad1")], r"missing", [w("bad1")])
    bad(["reconstruct", A.scan, "--out", w("bad2"), "--views", "1"], r"--views", [w("bad2")])
    bad(["reconstruct", os.path.join(SRC, "docs"), "--out", w("bad3")], r"docs", [w("bad3")])


def test_demo():
    out = w("demo")
    run(["demo", "--out", out, "--views", "5", "--width", "160", "--height", "128"])
    m = json.load(open(os.path.join(out, "reconstruction", "metrics.json")))
    check("dtu" in m or "dtu_error" in m, f"demo: no DTU figures: {list(m)}")
    check(os.path.isfile(os.path.join(out, "reconstruction", "summary.html")), "demo: no page")
    bad(["demo", "--out", w("bad1"), "--checkpoint", w("none.ckpt")], r"none\.ckpt", [w("bad1")])
    bad(["demo", "--out", w("bad2"), "--views", "x"], r"--views", [w("bad2")])
    bad(["demo", "--out", w("bad3"), "--precision", "fp2"], r"--precision", [w("bad3")])


def test_bench():
    out = w("bench.json")
    run(["bench", "--width", "64", "--height", "64", "--num-depth", "8", "--warmup", "0", "--iters",
         "1", "--json", out])
    j = json.load(open(out))
    stages = {s["name"]: s for s in j["runs"][0]["stages"]}
    check({"features", "cost_volume"} <= set(stages) and
          all(s["seconds"] > 0 and s["gflop"] >= 0 for s in stages.values()),
          f"bench: stages {list(stages)}")
    check(j["runs"][0]["config"]["num_depth"] == 8, "bench: --num-depth not applied")
    bad(["bench", "--mode", "fly", "--json", w("bad1.json")], r"--mode|fly", [w("bad1.json")])
    bad(["bench", "--num-depth", "x", "--json", w("bad2.json")], r"--num-depth", [w("bad2.json")])
    bad(["bench", "--preset", "nope", "--json", w("bad3.json")], r"--preset|nope", [w("bad3.json")])


def test_empty():
    """Every command given an empty folder where it expects data: exit 1, the folder named."""
    e = w("empty")
    os.makedirs(e)
    cases = [
        (["inspect", e], []),
        (["infer", e, "--out", w("o1")], [w("o1")]),
        (["fuse", e, e, "--out", w("o2.ply")], [w("o2.ply")]),
        (["eval-depth", e, e, "--out", w("o3")], [w("o3")]),
        (["eval-sparse", e, e, "--json", w("o4.json")], [w("o4.json")]),
        (["adapt", e, "--out", w("o5.ckpt")], [w("o5.ckpt")]),
        (["reconstruct", e, "--out", w("o6")], [w("o6")]),
        (["import-colmap", e, e, w("o7")], [w("o7")]),
        (["train", "--set", f"data.root={e}", "--set", f"train.out_dir={w('o8')}"], [w("o8")]),
        (["eval-dtu", "--pred-dir", e, "--dtu", e, "--scans", "1", "--json", w("o9.json")],
         [w("o9.json")]),
        (["eval-cloud", "--pred", e, "--gt", e, "--json", w("o10.json")], [w("o10.json")]),
        (["eval-tnt", "--pred", e, "--gt", e, "--crop", e, "--align", e, "--json", w("o11.json")],
         [w("o11.json")]),
    ]
    for args, outputs in cases:
        bad(args, re.escape(e), outputs)


def test_help():
    """Every command's --help exits 0 and shows an example; unknown commands exit 1."""
    for c in ["synth", "import-colmap", "inspect", "train", "infer", "fuse", "eval-depth",
              "eval-sparse", "adapt", "eval-dtu", "eval-tnt", "reconstruct", "demo", "eval-cloud",
              "bench"]:
        p = run([c, "--help"])
        check(f"Example: m3vs {c} " in p.stdout, f"{c} --help shows no example")
    p = run(["frobnicate"], expect=1)
    check("frobnicate" in p.stderr, "an unknown command is not named")


def main():
    global A
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--m3vs", required=True)
    ap.add_argument("--scan", required=True)
    ap.add_argument("--work", required=True)
    ap.add_argument("command")
    A = ap.parse_args()
    A.m3vs, A.scan, A.work = (os.path.abspath(p) for p in (A.m3vs, A.scan, A.work))
    test = globals().get("test_" + A.command.replace("-", "_"))
    if not test:
        sys.exit(f"cli_test: no test for command {A.command}")
    shutil.rmtree(A.work, ignore_errors=True)
    os.makedirs(A.work)
    test()
    if failures:
        print(f"cli_test {A.command}: {len(failures)} failure(s)")
        sys.exit(1)
    print(f"cli_test {A.command}: OK")


if __name__ == "__main__":
    main()
