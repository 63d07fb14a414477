#!/usr/bin/env bash
# Real-torchrun fault run of `m3vs train` (docs/reliability.md "Distributed faults"):
#   scripts/torchrun-faults.sh OUT_DIR        (M3VS: the binary, default build/m3vs)
# Two ranks under `/usr/bin/python3 -m torch.distributed.run --no-python m3vs train`, Gloo, one
# thread per rank, on a tiny synthetic dataset (64x48, D = 16), STEPS steps, a checkpoint every
# EVERY steps, train.distributed_timeout_s=TIMEOUT:
#   1. the reference: one uninterrupted run;
#   2. KILL: once rank 0's first checkpoint exists, kill -9 rank 1; measures how long rank 0 and
#      torchrun take to stop, checks torchrun's exit code and rank 0's message (the collective,
#      the rank, the timeout), that every checkpoint left loads, and that a torchrun restart with
#      --resume OUT/checkpoints logs the reference's rows (wall times aside) row for row;
#   3. HANG: the same with SIGSTOP: rank 0 must stop with the timeout error after about TIMEOUT
#      seconds; torchrun then ends the stopped worker (if it does not within a bound, the script
#      SIGKILLs it and says so); then the same checks and resume;
#   4. RESTART: torchrun --max_restarts=1 and `m3vs train --auto-resume` (one command for the
#      first start and every restart); once the step-EVERY checkpoint exists, kill -9 rank 1:
#      torchrun restarts both ranks, the new attempt resumes from the newest checkpoint, and the
#      run ends with exit 0 and the reference's rows;
#   5. the same with 3 ranks (global batch 3, its own uninterrupted reference), killing rank 2.
# Prints a summary table, then "torchrun-faults: OK" when every check passed (exit 0); exit 1 on
# a failed check, 2 when it cannot run; exit 0 with "skipped: no torchrun" without torchrun.
# Every wait is bounded; every process it started is killed on exit.
set -uo pipefail

PY=/usr/bin/python3
if ! "$PY" -c 'import torch.distributed.run' >/dev/null 2>&1; then
  echo "torchrun-faults: skipped: no torchrun ($PY -c 'import torch.distributed.run' fails)"
  exit 0
fi
[ $# -eq 1 ] || { echo "usage: scripts/torchrun-faults.sh OUT_DIR   (M3VS=path/to/m3vs)" >&2; exit 2; }
OUT=$1
M3VS=${M3VS:-build/m3vs}
[ -x "$M3VS" ] || { echo "torchrun-faults: no m3vs binary at $M3VS (set M3VS)" >&2; exit 2; }
M3VS=$(cd "$(dirname "$M3VS")" && pwd)/$(basename "$M3VS")
rm -rf "$OUT" && mkdir -p "$OUT" || exit 2
OUT=$(cd "$OUT" && pwd)

STEPS=6       # train.max_steps
EVERY=2       # train.checkpoint_every
TIMEOUT=10    # train.distributed_timeout_s
MONITOR=1     # torchrun --monitor_interval (its default, 5 s, only delays its reaction)
RUN_BOUND=300 # seconds any one torchrun may run before the script gives up on it
failures=0
fail() { echo "torchrun-faults: FAIL: $*"; failures=$((failures + 1)); }
now_ms() { echo $(($(date +%s%N) / 1000000)); }
secs() { awk -v ms="$1" 'BEGIN {printf "%.2f", ms / 1000}'; }

# Every torchrun not yet waited for, and its workers (children, or m3vs processes the script
# saw as its workers): killed (SIGKILL, by pid) on any exit.
STARTED=() WORKERS=()
kill_workers_of() {
  local c
  for c in $(ps -o pid= --ppid "$1" 2>/dev/null); do kill -9 "$c" 2>/dev/null; done
}
cleanup() {
  local p
  for p in "${STARTED[@]}"; do
    kill_workers_of "$p"
    kill -9 "$p" 2>/dev/null
    { wait "$p"; } 2>/dev/null
  done
  for p in "${WORKERS[@]}"; do
    [ "$(readlink "/proc/$p/exe" 2>/dev/null)" = "$M3VS" ] && kill -9 "$p" 2>/dev/null
  done
}
trap cleanup EXIT
trap 'exit 3' INT TERM HUP

# alive PID: running or stopped, not a zombie (kill -0 succeeds on zombies).
alive() {
  local s
  s=$(sed 's/^.*) //' "/proc/$1/stat" 2>/dev/null | cut -d' ' -f1) || return 1
  [ -n "$s" ] && [ "$s" != Z ] && [ "$s" != X ]
}
# worker TORCHRUN_PID RANK: the pid of torchrun's child with RANK=RANK in its environment.
worker() {
  local c
  for c in $(ps -o pid= --ppid "$1" 2>/dev/null); do
    tr '\0' '\n' <"/proc/$c/environ" 2>/dev/null | grep -qx "RANK=$2" && { echo "$c"; return; }
  done
}
free_port() {
  "$PY" -c 'import socket; s = socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])'
}

"$M3VS" synth --out "$OUT/data" --layout training --scans 2 --val-scans 1 --views 3 \
  --train-width 64 --train-height 48 --seed 3 --threads 1 --no-progress >"$OUT/synth.log" 2>&1 ||
  { echo "torchrun-faults: synth failed ($OUT/synth.log)"; exit 2; }

# torchrun_bg LOG RUN_DIR [m3vs train args...]: 2 ranks in the background; TR is torchrun's pid,
# each rank's stderr is also in LOG.ranks/*/attempt_0/RANK/stderr.log (and in LOG, prefixed).
# --redirects/--tee: with their default ("0"), this torchrun (1.13 on Python 3.11) fails before it
# starts a worker (Std.from_str("0") is None: Python 3.11's Flag iteration skips 0). The
# rendezvous is torchrun's default static one on a free MASTER_PORT, whose store the agent
# serves (m3vs connects to it as a client); RDZV=c10d uses the c10d rendezvous instead.
RDZV=${RDZV:-static}
torchrun_bg() {
  local log=$1 dir=$2 port rdzv
  shift 2
  port=$(free_port) || return 2
  case $RDZV in
    static) rdzv=(--master_addr=127.0.0.1 --master_port="$port") ;;
    *) rdzv=(--rdzv_backend=c10d --rdzv_endpoint="127.0.0.1:$port") ;;
  esac
  "$PY" -m torch.distributed.run --nnodes=1 --nproc_per_node="${NPROC:-2}" \
    --max_restarts="${RESTARTS:-0}" \
    "${rdzv[@]}" \
    --monitor_interval="$MONITOR" --redirects=2 --tee=2 --log_dir="$log.ranks" \
    --no_python "$M3VS" train \
    --set data.root="$OUT/data" --set data.num_depth=16 --set data.interval_scale=12.7 \
    --set data.batch_size="${NPROC:-2}" --set data.workers=1 --set data.max_val_samples=2 \
    --set train.threads=1 --set train.seed=1 --set train.epochs=1 --set train.max_steps="$STEPS" \
    --set train.checkpoint_every="$EVERY" --set train.distributed_timeout_s="$TIMEOUT" \
    --set train.out_dir="$dir" "$@" </dev/null >"$log" 2>&1 &
  TR=$!
  STARTED+=("$TR")
}
# rank_log LOG RANK [ATTEMPT]: that rank's stderr file (of the first attempt by default).
rank_log() { ls "$1".ranks/*/attempt_"${3:-0}"/"$2"/stderr.log 2>/dev/null | head -1; }
# wait_exit PID SECONDS: RC is torchrun's exit code, or 124 (it and its workers killed) past
# SECONDS.
wait_exit() {
  local end=$(($(now_ms) + $2 * 1000)) p keep=()
  while alive "$1" && [ "$(now_ms)" -lt "$end" ]; do sleep 0.05; done
  if alive "$1"; then
    kill_workers_of "$1"
    kill -9 "$1" 2>/dev/null
    { wait "$1"; } 2>/dev/null
    RC=124
  else
    { wait "$1"; } 2>/dev/null
    RC=$?
  fi
  for p in "${STARTED[@]}"; do [ "$p" = "$1" ] || keep+=("$p"); done
  STARTED=("${keep[@]}")
}
# torchrun_fg LOG RUN_DIR [args...]: the same, waited for (RC).
torchrun_fg() {
  torchrun_bg "$@" || { RC=2; return; }
  wait_exit "$TR" "$RUN_BOUND"
}
# Rows without their wall time (the JSON "seconds" field).
strip() { sed -E 's/"seconds":[^,]*,//' "$1"; }
ckpt_step() { local n; n=$(basename "$1" .ckpt); echo $((10#${n#step_})); }
# rows_check NAME DIR REF: DIR's metrics.jsonl must equal REF's row for row (wall times aside);
# ROWS says how it went.
rows_check() {
  if cmp -s <(strip "$2/metrics.jsonl") <(strip "$3/metrics.jsonl"); then
    ROWS="$(wc -l <"$2/metrics.jsonl") rows = reference"
  else
    fail "$1: metrics.jsonl differs from the reference's (compare $2/metrics.jsonl and" \
      "$3/metrics.jsonl without \"seconds\")"
    ROWS="rows DIFFER"
  fi
}

# 1. The reference.
t0=$(now_ms)
torchrun_fg "$OUT/reference.log" "$OUT/reference"
ref_ms=$(($(now_ms) - t0))
if [ "$RC" -ne 0 ]; then
  echo "torchrun-faults: the reference run exited $RC ($OUT/reference.log); rank 0:"
  tail -1 "$(rank_log "$OUT/reference.log" 0)"
  exit 2
fi
ref_rows=$(wc -l <"$OUT/reference/metrics.jsonl")
[ "$ref_rows" -eq "$STEPS" ] || { echo "torchrun-faults: the reference logged $ref_rows rows, not $STEPS"; exit 2; }
step_s=$(awk -F'"seconds":' '{split($2, a, ","); s += a[1]} END {printf "%.2f", s / NR}' "$OUT/reference/metrics.jsonl")
grep -q "data-parallel training: 2 ranks" "$(rank_log "$OUT/reference.log" 0)" ||
  fail "the reference did not run data-parallel ($OUT/reference.log)"

# verify_checkpoints CASE_DIR: every checkpoint left loads. The newest is what the resume below
# starts from (checked there); each older one resumes in a scratch folder for one step, which
# must equal the reference's next row; model.ckpt loads as train.init_weights (one rank).
# Sets VERIFIED, NEWEST.
verify_checkpoints() {
  local dir=$1 c s newest=0
  VERIFIED=0
  for c in "$dir"/checkpoints/step_*.ckpt; do
    [ -e "$c" ] || continue
    s=$(ckpt_step "$c")
    [ "$s" -gt "$newest" ] && newest=$s
  done
  NEWEST=$newest
  [ "$newest" -gt 0 ] || { fail "$dir: no checkpoint left"; return; }
  for c in "$dir"/checkpoints/step_*.ckpt; do
    s=$(ckpt_step "$c")
    [ "$s" -eq "$newest" ] && continue
    local scratch=$dir-verify-$s
    torchrun_fg "$scratch.log" "$scratch" --resume "$c" --set train.max_steps=$((s + 1))
    if [ "$RC" -ne 0 ] || ! cmp -s <(strip "$scratch/metrics.jsonl") \
      <(strip "$OUT/reference/metrics.jsonl" | sed -n "$((s + 1))p"); then
      fail "$c does not resume to the reference's step $((s + 1)) ($scratch.log)"
    else
      VERIFIED=$((VERIFIED + 1))
      rm -rf "$scratch"
    fi
  done
  if "$M3VS" train --set data.root="$OUT/data" --set data.num_depth=16 --set data.interval_scale=12.7 \
    --set data.batch_size=1 --set data.workers=1 --set train.threads=1 --set train.max_steps=1 \
    --set train.init_weights="$dir/model.ckpt" --set train.out_dir="$dir-verify-model" \
    >"$dir-verify-model.log" 2>&1 </dev/null; then
    VERIFIED=$((VERIFIED + 1))
    rm -rf "$dir-verify-model"
  else
    fail "$dir/model.ckpt does not load ($dir-verify-model.log)"
  fi
}

# fault_case NAME SIGNAL: one faulted run, its checks and its resume. Sets the R_* figures.
fault_case() {
  local name=$1 sig=$2 dir=$OUT/$1 log=$OUT/$1.log
  R_RANK0=- R_TORCHRUN=- R_RC=- R_MSG=- R_WORKER=- R_ROWS=- R_RESUME=- VERIFIED=0 NEWEST=0
  torchrun_bg "$log" "$dir" || { fail "$name: torchrun did not start"; return; }
  local tr=$TR end=$(($(now_ms) + RUN_BOUND * 1000)) r0= r1=
  local ckpt=$dir/checkpoints/step_$(printf %08d "$EVERY").ckpt
  # The workers' pids first, so that the signal follows the checkpoint by one poll (10 ms), not
  # by a lookup: a step takes 0.1-0.3 s here.
  while alive "$tr" && [ -z "$r1" ] && [ "$(now_ms)" -lt "$end" ]; do
    r0=$(worker "$tr" 0) r1=$(worker "$tr" 1)
    [ -n "$r0" ] || r1=
    sleep 0.05
  done
  WORKERS+=($r0 $r1)
  while alive "$tr" && [ ! -e "$ckpt" ] && [ "$(now_ms)" -lt "$end" ]; do sleep 0.01; done
  if [ -z "$r1" ] || [ ! -e "$ckpt" ] || ! alive "$r1"; then
    fail "$name: no step-$EVERY checkpoint with both ranks running ($log)"
    wait_exit "$tr" 1
    return
  fi
  local t_sig t_r0=0 t_tr=0 bound=$((TIMEOUT + 60)) killed_by_script=0
  kill -s "$sig" "$r1"
  t_sig=$(now_ms)
  end=$((t_sig + bound * 1000))
  while alive "$tr" && [ "$(now_ms)" -lt "$end" ]; do
    [ "$t_r0" -eq 0 ] && ! alive "$r0" && t_r0=$(now_ms)
    sleep 0.02
  done
  [ "$t_r0" -eq 0 ] && ! alive "$r0" && t_r0=$(now_ms)
  if alive "$tr"; then
    # torchrun did not end the stopped worker within the bound: the script does.
    alive "$r1" && { kill -9 "$r1" 2>/dev/null; killed_by_script=1; }
    wait_exit "$tr" 30
  else
    wait_exit "$tr" 1
  fi
  t_tr=$(now_ms)
  R_RC=$RC
  [ "$t_r0" -gt 0 ] && R_RANK0=$(secs $((t_r0 - t_sig)))
  R_TORCHRUN=$(secs $((t_tr - t_sig)))
  alive "$r1" && { kill -9 "$r1" 2>/dev/null; killed_by_script=1; }
  alive "$r0" && { kill -9 "$r0" 2>/dev/null; fail "$name: rank 0 outlived torchrun"; }
  if [ "$killed_by_script" -eq 1 ]; then
    R_WORKER="killed by the script after ${bound} s (torchrun did not)"
  elif [ "$sig" = STOP ]; then
    # torchrun sends SIGTERM (left pending: the worker is stopped, and m3vs handles SIGTERM),
    # waits 30 s, then SIGKILLs it ("forcefully exitting via 9").
    R_WORKER="ended by torchrun: SIGTERM"
    grep -q "forcefully exitting" "$log" && R_WORKER="$R_WORKER, SIGKILL $(secs $((t_tr - t_r0))) s after rank 0 stopped"
  else
    R_WORKER="died (kill -9)"
  fi

  [ "$R_RC" -ne 0 ] && [ "$R_RC" -ne 124 ] || fail "$name: torchrun exited $R_RC, not a failure code ($log)"
  [ "$t_r0" -gt 0 ] || fail "$name: rank 0 was still running when torchrun ended"
  local pattern='distributed [a-z-]+ failed on rank 0 \(timeout [0-9]+ s; a peer rank may have died or hung\): .*'
  R_MSG=$(grep -oE "$pattern" "$(rank_log "$log" 0)" | head -1)
  if [ -z "$R_MSG" ]; then
    fail "$name: rank 0's error does not name the collective, rank 0 and the timeout ($log)"
    R_MSG=-
  else
    echo "$R_MSG" | grep -q "(timeout $TIMEOUT s;" || fail "$name: rank 0's error names another timeout: $R_MSG"
  fi
  ! grep -q "frame #" "$log" || fail "$name: a LibTorch backtrace in the log ($log)"
  if [ "$sig" = STOP ] && [ "$t_r0" -gt 0 ]; then
    # Within about the timeout: at least TIMEOUT (the collective waited for it), at most TIMEOUT
    # plus the rest of the step rank 0 was in plus slack.
    local lo=$((TIMEOUT * 1000 - 200)) hi=$((TIMEOUT * 1000 + 10000))
    [ $((t_r0 - t_sig)) -ge "$lo" ] && [ $((t_r0 - t_sig)) -le "$hi" ] ||
      fail "$name: rank 0 stopped $R_RANK0 s after the SIGSTOP, not about the $TIMEOUT-s timeout"
  fi
  if [ "$sig" = KILL ] && [ "$t_r0" -gt 0 ] && [ $((t_r0 - t_sig)) -gt $((TIMEOUT * 1000 + 10000)) ]; then
    fail "$name: rank 0 took $R_RANK0 s to stop after its peer died"
  fi
  R_ROWS=$(wc -l <"$dir/metrics.jsonl" 2>/dev/null || echo 0)

  verify_checkpoints "$dir"
  [ "$NEWEST" -gt 0 ] || return
  torchrun_fg "$OUT/$name-resume.log" "$dir" --resume "$dir/checkpoints"
  local rrc=$RC
  R_RESUME="exit $rrc"
  [ "$rrc" -eq 0 ] || fail "$name: the resume exited $rrc ($OUT/$name-resume.log)"
  grep -qE "resumed from .*step_$(printf %08d "$NEWEST").ckpt at epoch [0-9]+, step $NEWEST\$" \
    "$(rank_log "$OUT/$name-resume.log" 0)" ||
    fail "$name: the resume did not start from the newest checkpoint, step $NEWEST ($OUT/$name-resume.log)"
  rows_check "$name" "$dir" "$OUT/reference"
  R_RESUME="from step $NEWEST: $ROWS"
  VERIFIED=$((VERIFIED + 1))  # the newest, through the resume
}

# restart_case NAME RANK REFERENCE: kill -9 rank RANK under torchrun --max_restarts=1 with
# --auto-resume (NPROC ranks, global batch NPROC); the rows must equal REFERENCE's (a run of as
# many ranks). Sets the S_* figures.
restart_case() {
  local name=$1 rank=$2 ref=$3 dir=$OUT/$1 log=$OUT/$1.log
  S_RC=- S_SECS=- S_RESUMED=- S_ROWS=-
  RESTARTS=1 torchrun_bg "$log" "$dir" --auto-resume || { fail "$name: torchrun did not start"; return; }
  local tr=$TR end=$(($(now_ms) + RUN_BOUND * 1000)) r1=
  local ckpt=$dir/checkpoints/step_$(printf %08d "$EVERY").ckpt
  while alive "$tr" && [ -z "$r1" ] && [ "$(now_ms)" -lt "$end" ]; do
    r1=$(worker "$tr" "$rank")
    sleep 0.05
  done
  WORKERS+=($r1)
  while alive "$tr" && [ ! -e "$ckpt" ] && [ "$(now_ms)" -lt "$end" ]; do sleep 0.01; done
  if [ -z "$r1" ] || [ ! -e "$ckpt" ] || ! alive "$r1"; then
    fail "$name: no step-$EVERY checkpoint with rank $rank running ($log)"
    wait_exit "$tr" 1
    return
  fi
  kill -9 "$r1"
  local t_sig
  t_sig=$(now_ms)
  wait_exit "$tr" "$RUN_BOUND"
  S_RC=$RC
  S_SECS=$(secs $(($(now_ms) - t_sig)))
  [ "$RC" -eq 0 ] || fail "$name: torchrun exited $RC after its restart, not 0 ($log)"
  grep -q "no checkpoint in .*: starting fresh" "$(rank_log "$log" 0 0)" ||
    fail "$name: the first attempt did not start fresh ($log)"
  local second
  second=$(rank_log "$log" 0 1)
  [ -n "$second" ] || { fail "$name: torchrun made no second attempt ($log)"; return; }
  S_RESUMED=$(grep -oE "resumed from .*step_[0-9]+\.ckpt at epoch [0-9]+, step [0-9]+" "$second" |
    head -1 | sed -E 's/.*(step_[0-9]+\.ckpt)/\1/')
  [ -n "$S_RESUMED" ] || { fail "$name: the second attempt did not resume ($second)"; S_RESUMED=-; }
  rows_check "$name" "$dir" "$ref"
  S_ROWS=$ROWS
}

fault_case kill KILL
K=("$R_RANK0" "$R_TORCHRUN" "$R_RC" "$R_WORKER" "$R_ROWS" "$VERIFIED" "$R_RESUME" "$R_MSG")
fault_case hang STOP
H=("$R_RANK0" "$R_TORCHRUN" "$R_RC" "$R_WORKER" "$R_ROWS" "$VERIFIED" "$R_RESUME" "$R_MSG")
restart_case restart 1 "$OUT/reference"
R2=("$S_RC" "$S_SECS" "$S_RESUMED" "$S_ROWS")
# 5. Three ranks (global batch 3): an uninterrupted reference, then the restart case killing rank 2.
NPROC=3 torchrun_fg "$OUT/reference3.log" "$OUT/reference3"
R3=(- - - -)
if [ "$RC" -ne 0 ] || ! grep -q "data-parallel training: 3 ranks" "$(rank_log "$OUT/reference3.log" 0)"; then
  fail "the 3-rank reference run exited $RC or did not run on 3 ranks ($OUT/reference3.log)"
elif [ "$(wc -l <"$OUT/reference3/metrics.jsonl")" -ne "$STEPS" ]; then
  fail "the 3-rank reference logged $(wc -l <"$OUT/reference3/metrics.jsonl") rows, not $STEPS"
else
  NPROC=3 restart_case restart3 2 "$OUT/reference3"
  R3=("$S_RC" "$S_SECS" "$S_RESUMED" "$S_ROWS")
fi

echo "torchrun-faults: 2 ranks (Gloo, 1 thread each), $STEPS steps, checkpoint every $EVERY," \
  "train.distributed_timeout_s=$TIMEOUT, torchrun --monitor_interval=$MONITOR"
echo "torchrun-faults: reference: $ref_rows rows in $(secs "$ref_ms") s (torchrun wall time; $step_s s per step)"
printf '| %-28s | %-60s | %-60s |\n' "" "kill -9 rank 1" "SIGSTOP rank 1"
printf '| %-28s | %-60s | %-60s |\n' "rank 0 stopped after (s)" "${K[0]}" "${H[0]}"
printf '| %-28s | %-60s | %-60s |\n' "torchrun exited after (s)" "${K[1]}" "${H[1]}"
printf '| %-28s | %-60s | %-60s |\n' "torchrun exit code" "${K[2]}" "${H[2]}"
printf '| %-28s | %-60s | %-60s |\n' "rank 1" "${K[3]}" "${H[3]}"
printf '| %-28s | %-60s | %-60s |\n' "rows logged before resume" "${K[4]}" "${H[4]}"
printf '| %-28s | %-60s | %-60s |\n' "checkpoints verified" "${K[5]}" "${H[5]}"
printf '| %-28s | %-60s | %-60s |\n' "resume (torchrun)" "${K[6]}" "${H[6]}"
echo "torchrun-faults: kill: rank 0: ${K[7]}"
echo "torchrun-faults: hang: rank 0: ${H[7]}"
echo "torchrun-faults: restart (2 ranks, --max_restarts=1, --auto-resume, kill -9 rank 1):" \
  "torchrun exit ${R2[0]}, ${R2[1]} s after the kill; the second attempt resumed from ${R2[2]};" \
  "${R2[3]}"
echo "torchrun-faults: restart (3 ranks, global batch 3, kill -9 rank 2): torchrun exit ${R3[0]}," \
  "${R3[1]} s after the kill; the second attempt resumed from ${R3[2]}; ${R3[3]}"
if [ "$failures" -gt 0 ]; then
  echo "torchrun-faults: FAIL ($failures failed checks; logs in $OUT)"
  exit 1
fi
rm -rf "$OUT"/{reference,reference3,kill,hang,restart,restart3}/checkpoints  # a few MB each; the logs stay
echo "torchrun-faults: OK"
