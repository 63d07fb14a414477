#!/usr/bin/env bash
# Trains the model that `m3vs demo` ships (models/m3vs-synthetic.ckpt), with m3vs's own tools only:
# synthetic DTU-layout training data and configs/default-synthetic.json (D = 48 planes of 10.6 mm
# on 320x256 training images, batch 1, to fit a 2-core CPU).
#
# The shipped model is trained in train.mode=supervised (L1 on the synthetic GT depth). The
# unsupervised run (configs/default-synthetic-unsupervised.json: pixel-wise multi-metric loss; the
# feature term needs ImageNet VGG16 weights that cannot be downloaded here) lowered its loss but
# after 350 CPU steps still predicted near-uniform probabilities (constant depth, no confident
# pixels to fuse), so it could not serve as the demo model in the time a 2-core CPU allows.
# Pass the unsupervised config as the 4th argument to train that one instead.
# Usage: scripts/train-default-model.sh [BUILD_DIR] [WORK_DIR] [MAX_STEPS]
set -euo pipefail
BUILD=${1:-build}
WORK=${2:-/tmp/m3vs-default-model}
STEPS=${3:-1000}
CONFIG=${4:-configs/default-synthetic.json}
M3VS="$BUILD/m3vs"
mkdir -p "$WORK"
[[ -d "$WORK/data/Cameras" ]] || "$M3VS" synth --out "$WORK/data" --layout training --scans 6 --seed 11 --train-width 320 --train-height 256
"$M3VS" train --config "$CONFIG" \
  --set data.root="$WORK/data" --set train.out_dir="$WORK/run" --set train.max_steps="$STEPS"
mkdir -p models
cp "$WORK/run/model.ckpt" models/m3vs-synthetic.ckpt
echo "models/m3vs-synthetic.ckpt written; metrics in $WORK/run/metrics.csv"
