#!/usr/bin/env python3
"""One Markdown row per `m3vs reconstruct` metrics.json: the real-scene figures of
docs/real-scenes.md (sparse coverage and median relative error at confidence 0.5 and 0.8, fused
points, sparse points within tau = 0.5 % and 1 % of the median depth, and the time of each step).
Usage: tools/real_table.py OUT/*/metrics.json"""
import json
import os
import sys


def row_at(depth_rows, conf):
    for r in depth_rows:
        if abs(r["confidence"] - conf) < 1e-9:
            return r
    return None


def pct(v, digits=1):
    return "—" if v is None else f"{100 * v:.{digits}f}"


def main(paths):
    print("| scan | views | cov. > 0.5 | med. rel. > 0.5 | cov. > 0.8 | med. rel. > 0.8 | "
          "fused points | fused med. rel. | within 0.5 % | within 1 % | adapt / infer / fuse s |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for p in paths:
        m = json.load(open(p))
        scan = os.path.basename(os.path.dirname(p))
        s = m.get("sparse", {})
        d5, d8 = row_at(s.get("depth", []), 0.5), row_at(s.get("depth", []), 0.8)
        within = {round(w["tau"] / s["median_depth"], 4): w["share"]
                  for w in s.get("cloud", {}).get("within_tau", [])} if s else {}
        t = m["seconds"]
        print(f"| {scan} | {m['views']} | {pct(d5 and d5['coverage'])} % | "
              f"{pct(d5 and d5['median_rel'], 2)} % | {pct(d8 and d8['coverage'])} % | "
              f"{pct(d8 and d8['median_rel'], 2)} % | {m['points']} | "
              f"{pct(s.get('fused', {}).get('median_rel'), 2)} % | {pct(within.get(0.005))} % | "
              f"{pct(within.get(0.01))} % | {t.get('adapt', 0):.0f} / {t['infer']:.0f} / "
              f"{t['fusion']:.0f} |")


if __name__ == "__main__":
    main(sys.argv[1:])
