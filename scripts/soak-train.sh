#!/usr/bin/env bash
# Kill -9 soak of `m3vs train` (docs/reliability.md "Faults"):
#   scripts/soak-train.sh [KILLS] [OUT]      (default 30 kills, OUT build/soak-train)
# Trains a tiny config on synthetic data (64x48, D = 16, a checkpoint every 4 steps, 1 thread)
# once without interruption (the reference), then again while killing it with SIGKILL KILLS times
# at seeded random moments (startup, steps, checkpoint writes, validation), resuming with
# --resume each time, until it reaches its last step. Then it checks
#   (a) every checkpoint left loads: resumed from, in a scratch folder, its next step's loss row
#       equals the reference's (model.ckpt: loaded as train.init_weights);
#   (b) no temporary file is left (those a kill leaves are removed by the next start);
#   (c) metrics.jsonl, metrics.csv and validation.jsonl equal the reference's, bitwise, but for
#       the wall-time column (CPU, 1 thread: training is deterministic);
#   (d) no kill cost more than one checkpoint interval of logged steps;
# and two more faults through the command line: a second `m3vs train` into a held folder fails
# naming the holder's pid (and a kill -9 of the holder frees it), and a full disk
# (M3VS_WRITE_FAULT, /dev/full) under a checkpoint exits 1 naming the file and ENOSPC, the
# previous checkpoint resuming to the reference's rows. Prints a summary; exits 1 on a violation.
# Environment: M3VS (the binary, default build/m3vs), SOAK_SEED (default 1), SOAK_KEEP (keep
# the checkpoints after a pass).
set -uo pipefail

KILLS=${1:-30}
OUT=${2:-build/soak-train}
M3VS=${M3VS:-build/m3vs}
SEED=${SOAK_SEED:-1}
EVERY=4                                    # train.checkpoint_every
PER_EPOCH=21                               # 1 training scan x 3 views x 7 lights
EPOCHS=$(((KILLS * EVERY * 2) / PER_EPOCH + 1))
[ -x "$M3VS" ] || { echo "soak-train: no m3vs binary at $M3VS (set M3VS)" >&2; exit 2; }
M3VS=$(cd "$(dirname "$M3VS")" && pwd)/$(basename "$M3VS")
rm -rf "$OUT" && mkdir -p "$OUT" || exit 2
OUT=$(cd "$OUT" && pwd)
RANDOM=$SEED
violations=0
fail() { echo "soak-train: VIOLATION: $*"; violations=$((violations + 1)); }

"$M3VS" synth --out "$OUT/data" --layout training --scans 2 --val-scans 1 --views 3 \
  --train-width 64 --train-height 48 --seed 3 --threads 1 --no-progress >"$OUT/synth.log" 2>&1 ||
  { echo "soak-train: synth failed ($OUT/synth.log)"; exit 2; }

# train OUT_DIR [extra args...]: the tiny config. bg_train runs it in the background as the
# shell's child itself (exec), so that $! is m3vs's pid, the one killed.
EXEC=
train() {
  local dir=$1
  shift
  $EXEC "$M3VS" train --set data.root="$OUT/data" --set data.num_depth=16 --set data.interval_scale=12.7 \
    --set data.batch_size=1 --set data.workers=1 --set data.max_val_samples=2 \
    --set train.threads=1 --set train.seed=1 --set train.epochs="$EPOCHS" \
    --set train.checkpoint_every="$EVERY" --set train.out_dir="$dir" "$@"
}
# Rows without their wall time: the JSON "seconds" field, the CSV's fifth column.
strip() {
  case $1 in
    *.csv) cut -d, -f5 --complement "$1" ;;
    *) sed -E 's/"seconds":[^,]*,//' "$1" ;;
  esac
}
last_step() { # the step of the last complete row of metrics.jsonl (0: none)
  [ -f "$1" ] || { echo 0; return; }
  local s
  s=$(sed -n '$p' "$1" | grep -oE '^\{"step":[0-9]+' | grep -oE '[0-9]+$')
  # A torn last row (no newline) is not complete: take the one before.
  if [ -n "$(tail -c1 "$1")" ]; then s=$(sed -n 'x;$p' "$1" | grep -oE '^\{"step":[0-9]+' | grep -oE '[0-9]+$'); fi
  echo "${s:-0}"
}
bg_train() { EXEC="exec" train "$@"; }
temporaries() { find "$@" -maxdepth 1 -name '.*.tmp-*' 2>/dev/null | wc -l; }

# The reference: one uninterrupted run.
t0=$(date +%s%N)
train "$OUT/reference" >"$OUT/reference.log" 2>&1 || { echo "soak-train: reference run failed"; exit 2; }
ref_ms=$((($(date +%s%N) - t0) / 1000000))
TOTAL=$(last_step "$OUT/reference/metrics.jsonl")
[ "$TOTAL" -eq $((EPOCHS * PER_EPOCH)) ] || { echo "soak-train: reference ran $TOTAL steps"; exit 2; }
step_ms=$(awk -F'"seconds":' '{split($2, a, ","); s += a[1]} END {printf "%d", 1000 * s / NR}' \
  "$OUT/reference/metrics.jsonl")
echo "soak-train: reference $TOTAL steps in ${ref_ms} ms (${step_ms} ms per step)"

# The step of the newest checkpoint in $1 (what --resume picks; 0: none).
newest_checkpoint() {
  local best=0 s f
  for f in "$1"/*.ckpt; do
    [ -e "$f" ] || continue
    f=$(basename "$f" .ckpt)
    case $f in
      step_*) s=$((10#${f#step_})) ;;
      epoch_*) s=$(((10#${f#epoch_} + 1) * PER_EPOCH)) ;;
      *) continue ;;
    esac
    [ "$s" -gt "$best" ] && best=$s
  done
  echo "$best"
}
sleep_ms() { sleep "$(printf '%d.%03d' $(($1 / 1000)) $(($1 % 1000)))"; }

# The soak. Each kill's moment is drawn (seeded) relative to the run's progress: a quarter
# during start-up (0.05-1.5 s after launch), the rest 0-1.5 steps after the row of step
# C + 1 + r, C the checkpoint it resumes from, r in [0, 2 x interval): so kills land in steps,
# checkpoint writes and validation, and no attempt runs more than 2 intervals.
RUN=$OUT/run
kills=0 attempts=0 lost_max=0 lost_sum=0 lost_n=0 startup_kills=0 tmp_left=0 tmp_kills=0 done=0
prev_last=-1
while [ "$done" -eq 0 ]; do
  attempts=$((attempts + 1))
  args=()
  ls "$RUN"/checkpoints/*.ckpt >/dev/null 2>&1 && args=(--resume "$RUN/checkpoints")
  ckpt=$(newest_checkpoint "$RUN/checkpoints")
  log=$OUT/attempt-$attempts.log
  bg_train "$RUN" "${args[@]}" >"$log" 2>&1 &
  pid=$!
  if [ "$kills" -lt "$KILLS" ]; then
    if [ $((RANDOM % 4)) -eq 0 ]; then
      sleep_ms $((50 + RANDOM % 1450))
    else
      target=$((ckpt + 1 + RANDOM % (2 * EVERY)))
      [ "$target" -le "$TOTAL" ] || target=$TOTAL
      extra=$((RANDOM % (step_ms * 3 / 2 + 1)))
      while kill -0 "$pid" 2>/dev/null && [ "$(last_step "$RUN/metrics.jsonl")" -lt "$target" ]; do
        sleep 0.01
      done
      sleep_ms "$extra"
    fi
    kill -9 "$pid" 2>/dev/null
  fi
  { wait "$pid"; } 2>/dev/null
  rc=$?
  # Where this attempt resumed from and what the last kill cost; an attempt killed before it
  # resumed changed nothing: the cost is counted at the next one that does.
  from=$(grep -oE 'resumed from .* step [0-9]+' "$log" | grep -oE '[0-9]+$')
  if [ -n "$from" ] || [ ${#args[@]} -eq 0 ]; then
    from=${from:-0}
    [ "$from" -eq "$ckpt" ] || fail "attempt $attempts resumed at step $from, not the newest checkpoint's $ckpt"
    if [ "$prev_last" -ge 0 ]; then
      lost=$((prev_last - from))
      [ "$lost" -ge 0 ] || fail "attempt $attempts resumed at step $from, past the last logged step $prev_last"
      [ "$lost" -le "$EVERY" ] || fail "attempt $attempts redid $lost logged steps (> $EVERY)"
      [ "$lost" -gt "$lost_max" ] && lost_max=$lost
      lost_sum=$((lost_sum + lost)) lost_n=$((lost_n + 1))
      prev_last=-1
    fi
    grep -q 'temporary files of a killed run' "$log" && tmp_kills=$((tmp_kills + 1))
  fi
  if [ "$rc" -eq 137 ]; then
    kills=$((kills + 1))
    last=$(last_step "$RUN/metrics.jsonl")
    [ "$last" -le "$ckpt" ] && startup_kills=$((startup_kills + 1))
    [ "$last" -gt "$prev_last" ] && prev_last=$last
    n=$(temporaries "$RUN" "$RUN/checkpoints")
    tmp_left=$((tmp_left + n))
  elif [ "$rc" -eq 0 ]; then
    done=1
  else
    fail "attempt $attempts exited $rc ($log)"
    tail -5 "$log"
    break
  fi
done
[ "$kills" -ge "$KILLS" ] || fail "only $kills kills before the run ended (of $KILLS)"
[ "$(last_step "$RUN/metrics.jsonl")" -eq "$TOTAL" ] || fail "the soaked run did not reach step $TOTAL"

# (b) no temporary file left.
n=$(temporaries "$RUN" "$RUN/checkpoints")
[ "$n" -eq 0 ] || fail "$n temporary files left in $RUN"
# (c) the logs equal the reference's.
for f in metrics.jsonl metrics.csv validation.jsonl; do
  cmp -s <(strip "$RUN/$f") <(strip "$OUT/reference/$f") ||
    fail "$f differs from the uninterrupted run's (diff <(strip $RUN/$f) <(strip $OUT/reference/$f))"
done
rows=$(wc -l <"$RUN/metrics.jsonl")
# (a) every checkpoint loads and continues as the reference did.
verified=0
for ckpt in "$RUN"/checkpoints/*.ckpt; do
  scratch=$OUT/verify/$(basename "$ckpt" .ckpt)
  vlog=$scratch.log
  mkdir -p "$OUT/verify"
  name=$(basename "$ckpt" .ckpt)
  case $name in
    step_*) s=$((10#${name#step_})) ;;
    epoch_*) s=$(((10#${name#epoch_} + 1) * PER_EPOCH)) ;;
  esac
  if ! train "$scratch" --resume "$ckpt" --set train.max_steps=$((s + 1)) >"$vlog" 2>&1; then
    fail "$ckpt does not resume ($vlog)"
    continue
  fi
  grep -q "resumed from .* step $s\$" "$vlog" || { fail "$ckpt: not at step $s ($vlog)"; continue; }
  if [ "$s" -lt "$TOTAL" ]; then
    cmp -s <(strip "$scratch/metrics.jsonl") <(strip "$OUT/reference/metrics.jsonl" | sed -n "$((s + 1))p") ||
      { fail "$ckpt: step $((s + 1)) differs from the reference's"; continue; }
  fi
  verified=$((verified + 1))
  rm -rf "$scratch"  # 8 MB per checkpoint; the log stays
done
if train "$OUT/verify/model" --set train.init_weights="$RUN/model.ckpt" --set train.max_steps=1 \
  >"$OUT/verify/model.log" 2>&1; then
  verified=$((verified + 1))
else
  fail "$RUN/model.ckpt does not load ($OUT/verify/model.log)"
fi

# A second writer into a held folder; a kill -9 frees it.
bg_train "$OUT/locked" >"$OUT/lock-holder.log" 2>&1 &
holder=$!
for _ in $(seq 200); do
  ls "$OUT/locked/checkpoints"/*.ckpt >/dev/null 2>&1 && break
  sleep 0.05
done
train "$OUT/locked" --set train.max_steps=1 >"$OUT/lock-second.log" 2>&1
rc=$?
[ "$rc" -eq 1 ] || fail "a second train into a held folder exited $rc, not 1"
grep -q "another process (pid $holder) is writing to this folder" "$OUT/lock-second.log" ||
  fail "the second train's message does not name the holder pid $holder ($OUT/lock-second.log)"
kill -9 "$holder" 2>/dev/null
{ wait "$holder"; } 2>/dev/null
train "$OUT/locked" --resume "$OUT/locked/checkpoints" --set train.max_steps=$((EVERY * 2)) \
  >"$OUT/lock-after.log" 2>&1 || fail "the folder stayed locked after its holder's kill -9"

# A full disk under the step-8 checkpoint, through the command line.
M3VS_WRITE_FAULT=step_00000008 train "$OUT/full" --set train.max_steps=12 >"$OUT/full-disk.log" 2>&1
rc=$?
[ "$rc" -eq 1 ] || fail "train on a full disk exited $rc, not 1"
grep -q "step_00000008.ckpt: cannot write.*No space left on device" "$OUT/full-disk.log" ||
  fail "the full-disk message lacks the file or ENOSPC ($OUT/full-disk.log)"
if [ ! -f "$OUT/full/checkpoints/step_00000004.ckpt" ] || [ -e "$OUT/full/checkpoints/step_00000008.ckpt" ]; then
  fail "after the full disk: step 4 should be there, step 8 not"
fi
[ "$(temporaries "$OUT/full" "$OUT/full/checkpoints")" -eq 0 ] || fail "the full disk left temporaries"
train "$OUT/full" --resume "$OUT/full/checkpoints" --set train.max_steps=12 >"$OUT/full-resume.log" 2>&1 ||
  fail "no resume after the full disk ($OUT/full-resume.log)"
cmp -s <(strip "$OUT/full/metrics.jsonl") <(strip "$OUT/reference/metrics.jsonl" | head -12) ||
  fail "after the full disk and a resume, the rows differ from the reference's first 12"

mean=$(awk -v s="$lost_sum" -v n="$lost_n" 'BEGIN {printf "%.2f", n ? s / n : 0}')
echo "soak-train: kills $kills (attempts $attempts; $startup_kills before a new step was logged;" \
  "$tmp_left temporary files left by kills; $tmp_kills restarts removed some)"
echo "soak-train: steps lost per kill: max $lost_max, mean $mean (checkpoint every $EVERY); run of $TOTAL steps, $rows metrics rows"
echo "soak-train: checkpoints verified $verified (each resumed and stepped like the reference; model.ckpt loaded)"
if [ "$violations" -gt 0 ]; then
  echo "soak-train: FAIL ($violations violations)"
  exit 1
fi
echo "soak-train: logs equal to the uninterrupted run's; second writer refused naming the holder;" \
  "full disk (ENOSPC) under a checkpoint: exit 1, previous checkpoint resumed"
# Passed: the checkpoints (8 MB each) go unless SOAK_KEEP is set; the logs stay.
[ -n "${SOAK_KEEP:-}" ] || rm -rf "$OUT"/{reference,run,locked,full}/checkpoints
echo "soak-train: OK"
