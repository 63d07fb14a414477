#!/usr/bin/env python3
"""The paper's ablation studies with one command (scripts/ablations.sh is the entry point).

Trains every configuration of the paper's four ablation tables (feature aggregation, normal-depth
consistency, pixel-wise loss terms, VGG feature layers) for the same fixed budget on the same data
(synthetic training scans plus the real training fold), with several seeds, then scores each model
on held-out synthetic scans (depth within 2/4/8 mm, MAE; DTU accuracy, completeness and overall of
the fused cloud) and on the real test fold (sparse-point coverage and median relative error), and
writes tables with the mean and spread over seeds beside the paper's numbers.

Everything is resumable: a finished training run (model.ckpt + done marker) or evaluation
(metrics.json) is not redone, so a stopped suite continues where it stopped.

Usage: tools/ablations.py [--budget B] [--seeds N] [--out DIR] [--studies a,b] [--doc FILE] ...
(--help lists every option)
"""
import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

# Row label -> config file under configs/ablation/. Rows that share a config share its runs.
STUDIES = {
    "features": {
        "title": "Pyramid feature aggregation (paper Table 2)",
        "rows": [("paper's pyramid (feature_net: paper)", "with_pyramid"),
                 ("release's pyramid (feature_net: release)", "release_pyramid"),
                 ("without pyramid (feature_net: plain)", "no_pyramid")],
        "paper_metric": "dtu",
        "paper": {"with_pyramid": (0.636, 0.531, 0.583), "no_pyramid": (0.638, 0.554, 0.596)},
        "cpu_base": ("loss.feature.enabled=false", "loss.smooth.enabled=false"),
    },
    "normal": {
        "title": "Normal-depth consistency (paper Table 3)",
        "rows": [("with normal-depth consistency", "with_normal_depth"),
                 ("without normal-depth consistency", "no_normal_depth")],
        "paper_metric": "depth",
        "paper": {"with_normal_depth": (60.3, 76.9, 85.7), "no_normal_depth": (58.8, 74.8, 83.8)},
        "cpu_base": ("loss.feature.enabled=false", "loss.smooth.enabled=false"),
    },
    "loss": {
        "title": "Pixel-wise loss terms (paper Table 4)",
        "rows": [("B", "loss_B"), ("B+G", "loss_B_G"), ("B+G+SSIM", "loss_B_G_SSIM"),
                 ("B+G+SSIM+Smooth", "loss_B_G_SSIM_Smooth"),
                 ("multi-metric loss", "loss_multi_metric")],
        "paper_metric": "depth",
        "paper": {"loss_B": (22.1, 36.5, 50.8), "loss_B_G": (25.2, 40.7, 55.3),
                  "loss_B_G_SSIM": (27.5, 44.2, 58.8), "loss_B_G_SSIM_Smooth": (57.5, 75.2, 85.4),
                  "loss_multi_metric": (60.3, 76.9, 85.7)},
    },
    "vgg": {
        "title": "Feature-wise loss layers (paper Table 5)",
        "rows": [("only pixel-wise", "loss_B_G_SSIM_Smooth"),
                 ("pixel-wise + 1/4 (layer 15)", "vgg_15"),
                 ("pixel-wise + 1/2, 1/4, 1/8 (8, 15, 22)", "vgg_8_15_22"),
                 ("pixel-wise + 1/2 .. 1/16 (8, 15, 22, 29)", "vgg_8_15_22_29")],
        "paper_metric": "dtu",
        "paper": {"loss_B_G_SSIM_Smooth": (0.832, 0.924, 0.878), "vgg_15": (0.646, 0.591, 0.618),
                  "vgg_8_15_22": (0.636, 0.531, 0.583), "vgg_8_15_22_29": (0.566, 0.653, 0.609)},
        "cpu_base": ("loss.smooth.enabled=false",),
    },
}

REAL_TRAIN = ["castle-p30", "castle-p19", "entry-p10"]  # fold A (docs/real-scenes.md)
REAL_TEST = ["herz-jesus-p25", "herz-jesus-p8", "dino-sparse-ring"]  # fold B


def log(msg):
    print(f"[ablations {time.strftime('%H:%M:%S')}] {msg}", flush=True)


def run_cmd(cmd, log_path):
    """Runs cmd with its output in log_path; raises with the log's tail on failure."""
    os.makedirs(os.path.dirname(log_path), exist_ok=True)
    with open(log_path, "w") as f:
        rc = subprocess.call(cmd, stdout=f, stderr=subprocess.STDOUT)
    if rc != 0:
        tail = open(log_path).read()[-2000:]
        raise RuntimeError(f"{' '.join(cmd)} failed ({rc}); {log_path}:\n{tail}")


def settings(args):
    """The fixed budget, scaled by --budget (steps); every configuration gets the same."""
    return {
        "steps": max(1, int(round(args.budget * 300))),
        "paper_base": args.paper_base,
        "train_width": 320, "train_height": 256,
        "num_depth": 48, "interval_scale": 4.24,  # 48 planes spanning the DTU-like 192 x 1.06
        "test_scans": 2, "test_views": 10, "test_width": 448, "test_height": 352,
        "real_max_width": 384, "real_num_depth": 96, "real_interval_scale": 2.12,
        "overrides": list(args.set),  # applied to every configuration, after its file
    }


def make_data(args, s):
    data = os.path.join(args.out, "data")
    train = os.path.join(data, "train")
    if not os.path.isdir(os.path.join(train, "Cameras")):
        log("synthesising the training scans")
        run_cmd([args.m3vs, "synth", "--out", train, "--layout", "training", "--scans", "6",
             "--seed", "11", "--train-width", str(s["train_width"]),
             "--train-height", str(s["train_height"]), "--no-progress"],
            os.path.join(data, "synth-train.log"))
    test = os.path.join(data, "test")
    if not os.path.isdir(test):
        log("synthesising the held-out test scans (other seeds, so other scenes)")
        run_cmd([args.m3vs, "synth", "--out", test + ".tmp", "--layout", "scan",
             "--scans", str(s["test_scans"]), "--seed", "101", "--views", str(s["test_views"]),
             "--width", str(s["test_width"]), "--height", str(s["test_height"]), "--no-progress"],
            os.path.join(data, "synth-test.log"))
        os.replace(test + ".tmp", test)
    return train, test_scans(args)


def test_scans(args):
    """The held-out synthetic scan folders under OUT/data/test (none before they exist)."""
    scans = []
    for dirpath, dirnames, filenames in os.walk(os.path.join(args.out, "data", "test")):
        if "pair.txt" in filenames:
            scans.append(dirpath)
            dirnames[:] = []
    return sorted(scans)


def study_runs(args, key):
    """(label, run) per row of a study; a run is (config, row overrides). On the CPU budget
    (default) the feature, normal-depth and VGG studies train on the B+G+SSIM base: at a few
    hundred steps the smoothness term holds every model at a flat depth (docs/ablations.md), and
    the VGG term costs 2.3x a step. --paper-base keeps the paper's full loss everywhere."""
    st = STUDIES[key]
    extra = tuple(st.get("cpu_base", ())) if not args.paper_base else ()
    return [(label, (config, extra)) for label, config in st["rows"]]


def run_name(run):
    config, extra = run
    return config + ("-cpu" if extra else "")


def run_content(run):
    """The run's resolved config (file + row overrides) as a canonical string."""
    config, extra = run
    with open(os.path.join(ROOT, "configs", "ablation", config + ".json")) as f:
        d = json.load(f)
    for kv in extra:
        k, v = kv.split("=", 1)
        try:
            d[k] = json.loads(v)
        except ValueError:
            d[k] = v
    return json.dumps(d, sort_keys=True)


def train_run(args, s, train_root, run, seed):
    config, extra = run
    out = os.path.join(args.out, "runs", run_name(run), f"seed{seed}")
    done = os.path.join(out, "done.json")
    if os.path.exists(done):
        if json.load(open(done)).get("settings") == s:
            return out
        log(f"{out} was trained with other settings: training it again")
        shutil.rmtree(out)
    cmd = [args.m3vs, "train", "--config", os.path.join(ROOT, "configs", "ablation", config + ".json"),
           "--set", f"data.root={train_root}",
           "--set", "data.batch_size=1",
           "--set", f"data.num_depth={s['num_depth']}",
           "--set", f"data.interval_scale={s['interval_scale']}",
           "--set", f"data.max_width={s['train_width']}",
           "--set", f"data.max_height={s['train_height']}",
           "--set", "data.workers=1",
           "--set", "data.max_val_samples=4",
           "--set", f"train.max_steps={s['steps']}",
           "--set", "train.epochs=1000000",
           "--set", f"train.checkpoint_every={max(50, s['steps'] // 4)}",
           "--set", f"train.seed={seed}",
           "--set", f"train.threads={args.threads}",
           "--set", f"train.out_dir={out}",
           "--set", f"model.precision={args.precision}"]
    for kv in list(extra) + s["overrides"]:
        cmd += ["--set", kv]
    if args.real_scans:
        scans = ",".join(os.path.join(args.real_scans, n) for n in REAL_TRAIN)
        cmd += ["--set", f"data.scans={scans}", "--set", "data.scans_weight=0.5",
                "--set", f"data.crop_width={s['train_width']}",
                "--set", f"data.crop_height={s['train_height']}",
                "--set", "data.crops_per_view=2"]
    if os.path.isdir(os.path.join(out, "checkpoints")):
        cmd += ["--resume", os.path.join(out, "checkpoints")]
    t0 = time.time()
    log(f"train {run_name(run)} seed {seed} ({s['steps']} steps)")
    run_cmd(cmd, os.path.join(out, "train.log"))
    with open(done + ".tmp", "w") as f:
        json.dump({"seconds": time.time() - t0, "settings": s, "command": cmd}, f, indent=1)
    os.replace(done + ".tmp", done)
    return out


def evaluate(args, s, run_dir, scan, real):
    name = os.path.basename(scan.rstrip("/"))
    out = os.path.join(run_dir, "eval", name)
    metrics = os.path.join(out, "metrics.json")
    if os.path.exists(metrics):
        return json.load(open(metrics))
    if args.tables_only:
        return {}
    cmd = [args.m3vs, "reconstruct", scan, "--checkpoint", os.path.join(run_dir, "model.ckpt"),
           "--out", out, "--threads", str(args.threads),
           # Evaluated in fp32 on every CPU (the default, auto, would follow the CPU's bf16
           # support), so the tables of two machines compare.
           "--precision", "fp32"]
    if real:
        cmd += ["--max-width", str(s["real_max_width"]), "--num-depth", str(s["real_num_depth"]),
                "--interval-scale", str(s["real_interval_scale"])]
    else:
        cmd += ["--num-depth", str(s["num_depth"]), "--interval-scale", str(s["interval_scale"])]
    try:
        run_cmd(cmd, os.path.join(run_dir, "eval", name + ".log"))
    except RuntimeError as e:  # one failed evaluation must not stop the suite
        log(f"evaluation failed, its figures count as missing: {e}")
        return {}
    return json.load(open(metrics))


def synthetic_figures(ms):
    """Mean over the test scans: % within 2/4/8 mm, MAE (mm), DTU acc/comp/overall (mm)."""
    f = {}
    keys = [("d2", lambda m: 100 * m["depth"]["pooled"]["within"]["<=2"]),
            ("d4", lambda m: 100 * m["depth"]["pooled"]["within"]["<=4"]),
            ("d8", lambda m: 100 * m["depth"]["pooled"]["within"]["<=8"]),
            ("mae", lambda m: m["depth"]["pooled"]["mae"]),
            ("acc", lambda m: m["dtu"]["accuracy"]["mean"]),
            ("comp", lambda m: m["dtu"]["completeness"]["mean"]),
            ("overall", lambda m: m["dtu"]["overall"])]
    for k, get in keys:
        vals = []
        for m in ms:
            try:
                vals.append(get(m))
            except (KeyError, TypeError):
                vals.append(float("nan"))
        f[k] = sum(vals) / len(vals) if vals else float("nan")
    return f


def real_figures(ms):
    """Mean over the real test scans at confidence > 0.5: coverage (%), median rel. error (%)."""
    cov, rel = [], []
    for m in ms:
        rows = [r for r in m.get("sparse", {}).get("depth", []) if abs(r["confidence"] - 0.5) < 1e-9]
        if rows:
            cov.append(100 * rows[0]["coverage"])
            rel.append(100 * rows[0]["median_rel"] if rows[0]["median_rel"] is not None
                       else float("nan"))
    return {"cov": sum(cov) / len(cov) if cov else float("nan"),
            "rel": sum(rel) / len(rel) if rel else float("nan")}


def mean_sd(vals):
    """Mean ± sample standard deviation of the finite values; "(k of n)" when some seeds have no
    figure (e.g. a cloud with no point in the ObsMask)."""
    total = len(vals)
    vals = [v for v in vals if v == v]
    if not vals:
        return "—"
    m = sum(vals) / len(vals)
    missing = f" ({len(vals)} of {total})" if len(vals) < total else ""
    return _mean_sd(m, vals) + missing


def _mean_sd(m, vals):
    digits = 1 if abs(m) >= 10 else 2 if abs(m) >= 1 else 3
    if len(vals) == 1:
        return f"{m:.{digits}f}"
    return f"{m:.{digits}f} ± {statistics.stdev(vals):.{digits}f}"


def recorded_seconds(args, runs):
    """Training (done.json) plus scoring (metrics.json) seconds of every finished run."""
    total = 0.0
    for run in runs:
        for seed in args.seed_list:
            d = os.path.join(args.out, "runs", run_name(run), f"seed{seed}")
            if os.path.exists(os.path.join(d, "done.json")):
                total += json.load(open(os.path.join(d, "done.json"))).get("seconds", 0)
            ev = os.path.join(d, "eval")
            for name in (os.listdir(ev) if os.path.isdir(ev) else []):
                m = os.path.join(ev, name, "metrics.json")
                if os.path.exists(m):
                    total += sum(json.load(open(m)).get("seconds", {}).values())
    return total


def tables(args, results, s, wall):
    lines = [f"Budget: {s['steps']} steps per run at {s['train_width']}x{s['train_height']}, "
             f"batch 1, D = {s['num_depth']}, {args.precision}; seeds {', '.join(map(str, args.seed_list))}; "
             f"mean ± sample standard deviation over seeds. Synthetic: {s['test_scans']} held-out "
             f"scans of {s['test_views']} views at {s['test_width']}x{s['test_height']} "
             f"(depth figures pooled over the scan's pixels, then averaged over scans). Real: "
             f"{', '.join(REAL_TEST) if args.real_scans else 'not run'} at most "
             f"{s['real_max_width']} px wide, D = {s['real_num_depth']}, coverage and median "
             f"relative error of the depth maps at confidence > 0.5 against the sparse points, "
             f"averaged over the scans. The VGG16 is seeded and random (no ImageNet weights can be "
             f"had here), in every row that uses the feature loss. Time of all runs (training plus "
             f"scoring, summed; cached runs count their recorded time): {wall / 60:.0f} min."
             + (f" Overrides for every configuration: {', '.join(s['overrides'])}."
                if s["overrides"] else ""), ""]
    for key in args.study_list:
        st = STUDIES[key]
        lines.append(f"### {st['title']}")
        lines.append("")
        if st.get("cpu_base") and not args.paper_base:
            lines.append("CPU base: every row trains with `" + "`, `".join(st["cpu_base"])
                         + "` on top of its config (so the pixel-wise loss is B+G+SSIM); the "
                         "paper's rows use its full loss.")
            lines.append("")
        pm = "Acc. / Comp. / overall (mm)" if st["paper_metric"] == "dtu" else "% < 2 / 4 / 8 mm"
        lines.append(f"| configuration | paper: {pm} | %<2 mm | %<4 mm | %<8 mm | MAE (mm) | "
                     "Acc. (mm) | Comp. (mm) | overall (mm) | real cov. (%) | real med. rel. (%) | "
                     "seeds with more % < 2 mm than the first row |")
        lines.append("|---|---|---|---|---|---|---|---|---|---|---|---|")
        rows = study_runs(args, key)
        first = {r["seed"]: r["synthetic"]["d2"] for r in results.get(run_name(rows[0][1]), [])}
        for label, run in rows:
            config = run[0]
            per_seed = results.get(run_name(run), [])
            paper = st["paper"].get(config)
            cells = [label, " / ".join(f"{v:g}" for v in paper) if paper else "—"]
            for k in ["d2", "d4", "d8", "mae", "acc", "comp", "overall"]:
                cells.append(mean_sd([r["synthetic"][k] for r in per_seed]))
            for k in ["cov", "rel"]:
                cells.append(mean_sd([r["real"][k] for r in per_seed if r.get("real")]))
            # Paired by seed: the same seed gives the same batch order to every configuration.
            pairs = [(r["synthetic"]["d2"], first[r["seed"]]) for r in per_seed
                     if r["seed"] in first]
            wins = sum(1 for a, b in pairs if a > b)
            cells.append("(first row)" if run == rows[0][1]
                         else f"{wins} of {len(pairs)}" if pairs else "—")
            lines.append("| " + " | ".join(cells) + " |")
        lines.append("")
    return "\n".join(lines)


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--budget", type=float, default=1.0,
                   help="scales the training steps (1 = 300 steps; e.g. 50 on a GPU)")
    p.add_argument("--seeds", type=int, default=3)
    p.add_argument("--out", default="runs/ablations")
    p.add_argument("--studies", default="features,normal,loss,vgg")
    p.add_argument("--m3vs", default=os.path.join(ROOT, "build", "m3vs"))
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--precision", default="bf16", help="fp32 or bf16 (the U-Net's precision)")
    p.add_argument("--real-scans", default=os.path.join(os.path.dirname(ROOT), "shared", "data",
                                                        "real-scans"))
    p.add_argument("--no-real", action="store_true", help="synthetic training and scoring only")
    p.add_argument("--tables-only", action="store_true", help="tabulate finished runs only")
    p.add_argument("--paper-base", action="store_true",
                   help="train every study on the paper's full loss (for GPU budgets; default: "
                        "the CPU base, B+G+SSIM, for the feature, normal-depth and VGG studies)")
    p.add_argument("--doc", help="also write the tables into this Markdown file, between its "
                                 "ablation-table markers (docs/ablations.md)")
    p.add_argument("--configs", default="",
                   help="train and score only these config names (comma-separated)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="a train config override for every configuration (repeatable)")
    args = p.parse_args()
    args.study_list = [x for x in args.studies.split(",") if x]
    args.configs = [x for x in args.configs.split(",") if x]
    for x in args.study_list:
        if x not in STUDIES:
            sys.exit(f"ablations: unknown study '{x}' (expected {', '.join(STUDIES)})")
    if args.seeds < 1:
        sys.exit("ablations: --seeds must be at least 1")
    if args.budget <= 0:
        sys.exit("ablations: --budget must be positive")
    if args.no_real or not os.path.isdir(args.real_scans):
        if not args.no_real:
            log(f"no real scans at {args.real_scans}: synthetic only")
        args.real_scans = None
    args.seed_list = list(range(1, args.seeds + 1))
    args.out = os.path.abspath(args.out)
    if not args.tables_only and not os.access(args.m3vs, os.X_OK):
        sys.exit(f"ablations: {args.m3vs} is not an executable (build it, or pass --m3vs)")
    s = settings(args)
    train_root, synth_scans = (None, test_scans(args))
    if not args.tables_only:
        train_root, synth_scans = make_data(args, s)
    # Rows with the same resolved config share their runs (e.g. the full model in every study).
    seen, canon, runs = {}, {}, []
    for key in args.study_list:
        for _, run in study_runs(args, key):
            first = seen.setdefault(run_content(run), run)
            canon[run_name(run)] = run_name(first)
            if first is run and (not args.configs or run_name(run) in args.configs):
                runs.append(run)
    log(f"{len(runs)} distinct configurations x {len(args.seed_list)} seeds: "
        + ", ".join(map(run_name, runs)))
    results = {}
    # Seed-major order: a stopped suite has every configuration at the same number of seeds.
    for seed in args.seed_list:
        for run in runs:
            c = run_name(run)
            run_dir = os.path.join(args.out, "runs", c, f"seed{seed}")
            if not args.tables_only:
                train_run(args, s, train_root, run, seed)
            done = os.path.join(run_dir, "done.json")
            if not os.path.exists(done) or json.load(open(done)).get("settings") != s:
                continue
            r = {"seed": seed}
            # With --tables-only, evaluate() only reads the scores already written.
            synth = [evaluate(args, s, run_dir, t, False) for t in synth_scans]
            real = [evaluate(args, s, run_dir, os.path.join(args.real_scans, n), True)
                    for n in REAL_TEST] if args.real_scans else []
            r["synthetic"] = synthetic_figures(synth)
            r["real"] = real_figures(real) if real else None
            results.setdefault(c, []).append(r)
            log(f"{c} seed {seed}: {json.dumps(r)}")
    for n, first in canon.items():
        results[n] = results.get(first, [])
    wall = recorded_seconds(args, runs)
    os.makedirs(args.out, exist_ok=True)
    prev = os.path.join(args.out, "results.json")
    text = tables(args, results, s, wall)
    with open(prev + ".tmp", "w") as f:
        json.dump({"settings": s, "seeds": args.seed_list, "results": results,
                   "run_seconds": wall}, f, indent=1)
    os.replace(prev + ".tmp", prev)
    with open(os.path.join(args.out, "tables.md.tmp"), "w") as f:
        f.write(text + "\n")
    os.replace(os.path.join(args.out, "tables.md.tmp"), os.path.join(args.out, "tables.md"))
    if args.doc:
        write_doc(args.doc, text)
    print(text)


BEGIN, END = "<!-- ablation tables: begin (tools/ablations.py --doc) -->", "<!-- ablation tables: end -->"


def write_doc(path, text):
    """Replaces the region between the markers in a Markdown file with the tables."""
    doc = open(path).read()
    if BEGIN not in doc or END not in doc:
        sys.exit(f"ablations: {path} has no '{BEGIN}' ... '{END}' region")
    head, rest = doc.split(BEGIN, 1)
    tail = rest.split(END, 1)[1]
    with open(path + ".tmp", "w") as f:
        f.write(head + BEGIN + "\n" + text + "\n" + END + tail)
    os.replace(path + ".tmp", path)
    log(f"tables written into {path}")


if __name__ == "__main__":
    main()
