#!/usr/bin/env bash
# Runs the libFuzzer harnesses (fuzz/fuzz_*.cc; built by `make fuzz` into build-fuzz/).
# Usage: scripts/fuzz.sh SECONDS [HARNESS...]     (default: every harness, one after the other)
#   For each harness: first replays fuzz/regressions/HARNESS/* (crash reproducers and hostile-size
#   files, -malloc_limit_mb=512), then fuzzes for SECONDS on a copy of fuzz/corpus/HARNESS in
#   build-fuzz/corpus-work/HARNESS (the committed corpus never grows), with fuzz/HARNESS.dict
#   when there is one. Prints executions, exec/s, coverage (cov/ft) and crashes per harness;
#   exits non-zero on any crash, leak, timeout or out-of-memory, naming the reproducer.
# Environment: FUZZ_BUILD (default build-fuzz), FUZZ_MAX_LEN (default per harness, 65536),
#   FUZZ_NICE (default 10: the runs yield the CPU to other work), FUZZ_SEED and FUZZ_RUNS (unset:
#   a random seed and no cap on executions; `make fuzz-ci` sets both, so that CI replays one fixed
#   mutation sequence, or a prefix of it on a slower machine, instead of a new one each time).
set -uo pipefail

cd "$(dirname "$0")/.."
if [[ $# -lt 1 || ! $1 =~ ^[0-9]+$ || $1 -lt 1 ]]; then  # 0 would mean "forever" to libFuzzer
  echo "usage: scripts/fuzz.sh SECONDS [HARNESS...]" >&2
  exit 2
fi
seconds=$1
shift
build=${FUZZ_BUILD:-build-fuzz}
nice_level=${FUZZ_NICE:-10}

all=(mvsnet_cam pair pfm ply colmap_text colmap_binary mat config_json config_yaml config_toml
     sparse_gt checkpoint)
harnesses=("$@")
if ((${#harnesses[@]} == 0)); then harnesses=("${all[@]}"); fi

max_len_of() {
  if [[ -n ${FUZZ_MAX_LEN:-} ]]; then echo "$FUZZ_MAX_LEN"; return; fi
  case $1 in
    config_*) echo 16384 ;;  # configs are small; shorter inputs explore the grammars faster
    *) echo 65536 ;;
  esac
}

common=(-rss_limit_mb=2048 -malloc_limit_mb=512 -timeout=10)
fixed=()
if [[ -n ${FUZZ_SEED:-} ]]; then fixed+=(-seed="$FUZZ_SEED"); fi
if [[ -n ${FUZZ_RUNS:-} ]]; then fixed+=(-runs="$FUZZ_RUNS"); fi
failed=0
summary=()
for h in "${harnesses[@]}"; do
  bin=$build/fuzz/fuzz_$h
  if [[ ! -x $bin ]]; then
    echo "fuzz.sh: $bin not built (make fuzz)" >&2
    failed=1
    summary+=("$h: NOT BUILT")
    continue
  fi
  art=$build/fuzz-artifacts/$h
  work=$build/corpus-work/$h
  log=$build/fuzz-logs/$h.log
  rm -rf "$work" "$art"
  mkdir -p "$work" "$art" "$(dirname "$log")"
  cp fuzz/corpus/"$h"/* "$work"/ 2>/dev/null || true
  status=ok
  replayed=0

  # 1. The regression files (libFuzzer runs each named file once).
  if compgen -G "fuzz/regressions/$h/*" >/dev/null; then
    mapfile -t files < <(find "fuzz/regressions/$h" -type f | sort)
    replayed=${#files[@]}
    if ! nice -n "$nice_level" "$bin" "${common[@]}" -artifact_prefix="$art/" "${files[@]}" \
        >"$log.replay" 2>&1; then
      status="REGRESSION FAILED (see $log.replay)"
      failed=1
    fi
  fi

  # 2. Fuzzing.
  dict=()
  if [[ -f fuzz/$h.dict ]]; then dict=(-dict="fuzz/$h.dict"); fi
  nice -n "$nice_level" "$bin" "${common[@]}" "${fixed[@]}" -max_len="$(max_len_of "$h")" \
      -max_total_time="$seconds" -print_final_stats=1 -artifact_prefix="$art/" "${dict[@]}" \
      "$work" >"$log" 2>&1
  rc=$?
  execs=$(sed -n 's/^stat::number_of_executed_units: *//p' "$log" | tail -1)
  rate=$(sed -n 's/^stat::average_exec_per_sec: *//p' "$log" | tail -1)
  last=$(grep -E '^#[0-9]+' "$log" | tail -1)
  init=$(grep -E '^#[0-9]+.*INITED' "$log" | tail -1)
  cov=$(sed -nE 's/.* cov: ([0-9]+) ft: ([0-9]+).*/\1\/\2/p' <<<"$last")
  cov0=$(sed -nE 's/.* cov: ([0-9]+) ft: ([0-9]+).*/\1\/\2/p' <<<"$init")
  crashes=$(grep -c 'Test unit written to' "$log")
  if ((rc != 0)); then
    failed=1
    repro=$(sed -n 's/.*Test unit written to //p' "$log" | tail -1)
    kind=$(grep -m1 -oE 'ERROR: (libFuzzer|AddressSanitizer|LeakSanitizer): [a-z-]+|runtime error:.*|deadly signal|out-of-memory[^)]*\)|timeout' "$log" | head -1)
    status="FAILED rc=$rc ${kind:-} reproducer: ${repro:-none} (log $log)"
  fi
  line=$(printf '%-14s %3ss  execs %-9s exec/s %-6s cov/ft %-11s (start %s)  crashes %s  regressions %s  %s' \
    "$h" "$seconds" "${execs:-?}" "${rate:-?}" "${cov:-?}" "${cov0:-?}" "$crashes" "$replayed" \
    "$status")
  echo "$line"
  summary+=("$line")
done

echo "---- fuzz.sh summary (${seconds}s per harness) ----"
printf '%s\n' "${summary[@]}"
exit $failed
