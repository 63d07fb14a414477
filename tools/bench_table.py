#!/usr/bin/python3
"""The side-by-side table of scripts/bench-vs-release.sh from its run folder's JSON files.

usage: /usr/bin/python3 tools/bench_table.py OUT_DIR CONFIG...   (prints Markdown)
Times are the median over rounds; memory is the largest peak RSS over rounds.
"""
import glob
import json
import os
import statistics
import sys

GIB = 1024.0 ** 3
NAMES = {"infer-640": "inference 640x512, D=192, V=3", "infer-dtu": "inference 1600x1184, D=192, V=3",
         "train-640": "training step 640x512, D=192, V=3, B=1", "train-160": "training step 160x128, D=48",
         "infer-160": "inference 160x128, D=48"}


def runs(out, pattern):
    return [json.load(open(f)) for f in sorted(glob.glob(os.path.join(out, pattern)))]


def m3vs_figure(out, config, precision):
    rs = [r["runs"][0] for r in runs(out, f"{config}-m3vs-{precision}-r*.json")]
    if not rs:
        return None
    return (statistics.median(r["totals"]["full_seconds"] for r in rs),
            max(r["peak_rss_bytes"] for r in rs) / GIB, len(rs))


def main():
    out, configs = sys.argv[1], sys.argv[2:]
    machine = None
    for c in configs:
        for r in runs(out, f"{c}-m3vs-stages*.json"):
            machine = machine or r.get("machine")
    lines = []
    if machine:
        lines.append(f"Machine: {machine['cpu']}, {machine['threads']} threads. Peaks measured by "
                     f"`m3vs bench`: sgemm {machine['sgemm_gflops']:.0f} GFLOP/s, bf16 matmul "
                     f"{machine['bf16_matmul_gflops']:.0f}, conv2d {machine['conv2d_gflops']:.0f}, "
                     f"conv3d {machine['conv3d_gflops']:.0f} GFLOP/s; copy "
                     f"{machine['copy_gbytes_per_s']:.1f} GB/s.")
        lines.append("")
    lines.append("| configuration | release (s, GiB) | m3vs fp32 (s, GiB) | m3vs bf16 (s, GiB) | "
                 "speed-up fp32 / bf16 |")
    lines.append("|---|---|---|---|---|")
    for c in configs:
        rel = runs(out, f"{c}-release-r*.json")
        if not rel:
            continue
        rs = statistics.median(r["seconds"] for r in rel)
        rm = max(r["peak_rss_bytes"] for r in rel) / GIB
        cells = [f"{rs:.2f} s, {rm:.2f} GiB"]
        ratios = []
        for p in ("fp32", "bf16"):
            f = m3vs_figure(out, c, p)
            cells.append(f"{f[0]:.2f} s, {f[1]:.2f} GiB" if f else "—")
            ratios.append(f"{rs / f[0]:.1f}x" if f else "—")
        lines.append(f"| {NAMES[c]} | " + " | ".join(cells) + " | " + " / ".join(ratios) + " |")
    lines.append("")
    lines.append(f"Rounds: {len(runs(out, configs[0] + '-release-r*.json'))} (median time, largest "
                 "peak RSS). Release: " + (rel[0]["source"] if rel else "?") + ".")
    # One staged run per configuration and precision (older folders: fp32 only, no suffix).
    staged = [(c, p, f"{c}-m3vs-stages-{p}.json") for c in configs for p in ("fp32", "bf16")]
    staged += [(c, "fp32", f"{c}-m3vs-stages.json") for c in configs]
    for c, precision, pattern in staged:
        st = runs(out, pattern)
        if not st or not machine:
            continue
        r = st[0]["runs"][0]
        # The fastest fp32 rate measured (older JSON: computed here the same way).
        peak = machine.get("fp32_peak_gflops") or max(
            machine["sgemm_gflops"], machine["conv2d_gflops"], machine["conv3d_gflops"])
        lines.append("")
        lines.append(f"Stages of m3vs {precision}, {NAMES[c]} (staged pass; % of this machine's "
                     f"fp32 peak, {peak:.0f} GFLOP/s):")
        lines.append("")
        lines.append("| stage | s | GFLOP | GFLOP/s | % peak |")
        lines.append("|---|---|---|---|---|")
        for s in r["stages"]:
            pct = "—" if s["gflop_estimated"] else f"{100 * s['gflop_per_s'] / peak:.0f} %"
            lines.append(f"| {s['name']} | {s['seconds']:.3f} | {s['gflop']:.1f} | "
                         f"{s['gflop_per_s']:.1f} | {pct} |")
        t = r["totals"]
        lines.append(f"| whole call | {t['full_seconds']:.3f} | {t['full_gflop']:.1f} | "
                     f"{t['full_gflop_per_s']:.1f} | {100 * t['full_gflop_per_s'] / peak:.0f} % |")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
