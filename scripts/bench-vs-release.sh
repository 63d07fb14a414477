#!/usr/bin/env bash
# The release and m3vs side by side on THIS machine (issue 15): each configuration is run by the
# release (tools/release_bench.py: the cross-checked replica on Debian's python3-torch, or the
# authors' code with --release-code DIR) and by `m3vs bench` (fp32 and bf16, --no-stages so the
# peak RSS is the real call's), interleaved, one process per run, the same threads. Then one staged
# `m3vs bench` per configuration and precision (fp32, bf16) gives each stage as a percentage of
# this machine's fp32 peak (the fastest of its measured sgemm, conv2d and conv3d rates).
# Writes OUT/table.md (and every run's JSON) and prints the table.
#
# usage: scripts/bench-vs-release.sh [--out DIR] [--m3vs BIN] [--threads T] [--rounds N]
#            [--configs "infer-640 infer-dtu train-640"] [--release-code DIR] [--iters N]
# Configurations: infer-640 (640x512, D=192, V=3), infer-dtu (1600x1184, D=192, V=3),
# train-640 (a training step at 640x512, D=192, V=3, B=1), train-160 and infer-160 (quick).
# The full default set takes about 15 minutes on a 2-core machine; --configs "infer-160 train-160"
# about 1 minute. OPENBLAS_* and OMP_NUM_THREADS are unset for every run.
set -euo pipefail
here="$(cd "$(dirname "$0")/.." && pwd)"
out=bench-vs-release
m3vs="$here/build/m3vs"
threads=2
rounds=1
iters=1
configs="infer-640 infer-dtu train-640"
release_code=""
while [[ $# -gt 0 ]]; do
  case "$1" in
    --out) out="$2"; shift 2 ;;
    --m3vs) m3vs="$2"; shift 2 ;;
    --threads) threads="$2"; shift 2 ;;
    --rounds) rounds="$2"; shift 2 ;;
    --iters) iters="$2"; shift 2 ;;
    --configs) configs="$2"; shift 2 ;;
    --release-code) release_code="$2"; shift 2 ;;
    -h|--help) sed -n 2,15p "$0"; exit 0 ;;
    *) echo "bench-vs-release: unknown argument '$1' (see --help)" >&2; exit 1 ;;
  esac
done
[[ -x "$m3vs" ]] || { echo "bench-vs-release: no m3vs binary at $m3vs (make build)" >&2; exit 1; }
for c in $configs; do
  case "$c" in infer-640|infer-dtu|train-640|train-160|infer-160) ;;
    *) echo "bench-vs-release: unknown configuration '$c'" >&2; exit 1 ;; esac
done
unset OPENBLAS_CORETYPE OPENBLAS_L2_SIZE OPENBLAS_NUM_THREADS OMP_NUM_THREADS
mkdir -p "$out"

# mode width height
size_of() {
  case "$1" in
    infer-640) echo "inference 640 512" ;;
    infer-dtu) echo "inference 1600 1184" ;;
    train-640) echo "train 640 512" ;;
    train-160) echo "train 160 128" ;;
    infer-160) echo "inference 160 128" ;;
  esac
}
depths_of() { case "$1" in *-160) echo 48 ;; *) echo 192 ;; esac; }

release_args=()
[[ -n "$release_code" ]] && release_args=(--release-code "$release_code")
for ((r = 1; r <= rounds; r++)); do
  for c in $configs; do
    read -r mode w h <<<"$(size_of "$c")"
    d="$(depths_of "$c")"
    echo "== round $r: $c ($mode ${w}x${h}, D=$d): release" >&2
    /usr/bin/python3 "$here/tools/release_bench.py" --mode "$mode" --width "$w" --height "$h" \
      --num-depth "$d" --threads "$threads" --iters "$iters" --warmup 1 "${release_args[@]}" \
      --json "$out/$c-release-r$r.json" >/dev/null
    for p in fp32 bf16; do
      echo "== round $r: $c: m3vs $p" >&2
      "$m3vs" bench --mode "$mode" --width "$w" --height "$h" --num-depth "$d" --precision "$p" \
        --threads "$threads" --iters "$iters" --warmup 1 --no-stages --no-peaks \
        --json "$out/$c-m3vs-$p-r$r.json" >/dev/null
    done
  done
done
for c in $configs; do
  read -r mode w h <<<"$(size_of "$c")"
  d="$(depths_of "$c")"
  for p in fp32 bf16; do
    echo "== stages: $c (m3vs $p, with this machine's peaks)" >&2
    "$m3vs" bench --mode "$mode" --width "$w" --height "$h" --num-depth "$d" --precision "$p" \
      --threads "$threads" --iters "$iters" --warmup 1 --json "$out/$c-m3vs-stages-$p.json" \
      >/dev/null
  done
done
/usr/bin/python3 "$here/tools/bench_table.py" "$out" $configs | tee "$out/table.md"
