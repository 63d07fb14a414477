#!/usr/bin/env bash
# Trains the shipped real-photograph model (models/m3vs-real.ckpt) WITHOUT labels, with m3vs's own
# tools: configs/real.json on the training fold of docs/real-scenes.md (Strecha castle-P30,
# castle-P19, entry-P10: one overlap group, 59 reference views at 768x512), 384x256 crops at the
# photographs' own scale (4 seeded windows per view), D = 192, bf16, starting from the synthetic
# model (models/m3vs-synthetic.ckpt, itself trained without labels on synthetic scans). The
# pixel-wise multi-metric loss only: the feature-wise term needs ImageNet VGG16 weights, which
# cannot be downloaded here (pass --set train.vgg_weights=vgg16.pt where you have them).
# 6 epochs of 236 samples (1416 steps), lr 5e-4 then 2.5e-4 from epoch 3: about 25 minutes at
# 1 s/step with 2 threads on a 2-core AMD EPYC with AVX512-BF16 (the shipped run used 1 thread
# after step 265 and resumed, which --resume reproduces exactly).
# Usage: scripts/train-real-model.sh [BUILD_DIR] [REAL_SCANS_DIR] [OUT_DIR] [extra --set ...]
set -euo pipefail
BUILD=${1:-build}
REAL=${2:-../shared/data/real-scans}
OUT=${3:-runs/real}
shift $(( $# < 3 ? $# : 3 ))
"$BUILD/m3vs" train --config configs/real.json \
  --set data.scans="$REAL/castle-p30,$REAL/castle-p19,$REAL/entry-p10" \
  --set train.out_dir="$OUT" "$@"
mkdir -p models
cp "$OUT/model.ckpt" models/m3vs-real.ckpt
echo "models/m3vs-real.ckpt written; metrics in $OUT/metrics.csv"
