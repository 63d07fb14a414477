#!/usr/bin/env bash
# Scores a model on real scans: `m3vs reconstruct` (infer at full resolution, D = 192, fuse,
# score against the scans' sparse points) per scan, optionally after `--adapt-steps N` of
# self-supervised adaptation to each scan, then one Markdown table of the figures that
# docs/real-scenes.md reports (tools/real_table.py).
# Usage: scripts/eval-real.sh CHECKPOINT OUT_DIR ADAPT_STEPS SCAN... [-- extra reconstruct args]
set -euo pipefail
CK=$1; OUT=$2; ADAPT=$3; shift 3
SCANS=(); EXTRA=()
while (($#)); do
  if [[ $1 == -- ]]; then shift; EXTRA=("$@"); break; fi
  SCANS+=("$1"); shift
done
M3VS=${M3VS:-build/m3vs}
mkdir -p "$OUT"
for s in "${SCANS[@]}"; do
  name=$(basename "$s")
  "$M3VS" reconstruct "$s" --checkpoint "$CK" --out "$OUT/$name" --adapt-steps "$ADAPT" \
    ${EXTRA[@]+"${EXTRA[@]}"} > "$OUT/$name.log" 2>&1 || { tail -5 "$OUT/$name.log"; exit 1; }
  tail -n 20 "$OUT/$name.log" | grep -E "sparse|fused|time" || true
done
/usr/bin/python3 tools/real_table.py "$OUT"/*/metrics.json | tee "$OUT/table.md"
