#!/bin/bash
# Interleaved A/B: session-3 binary (65dc142) against session-4 HEAD, same machine, one at a time.
cd /work/main
OLD=/tmp/ci-clone/build/m3vs
NEW=build/m3vs
for round in 1 2; do
  for spec in "infer-640 3" "infer-640-bf16 3" "infer-dtu 2" "infer-dtu-bf16 3" "train-160 5" "train-160-bf16 5" "train-640 2" "train-640-bf16 2"; do
    set -- $spec
    for which in old new; do
      bin=$OLD; [ $which = new ] && bin=$NEW
      env -u OPENBLAS_CORETYPE -u OPENBLAS_L2_SIZE $bin bench --preset $1 --no-stages --iters $2 --json /tmp/sweep/$1-$which-$round.json >/dev/null 2>&1
      echo "$(date +%T) $1 $which $round $(python3 /tmp/b/show.py /tmp/sweep/$1-$which-$round.json)"
    done
  done
done
echo DONE
