#!/usr/bin/env bash
# Trains the model that `m3vs demo` ships (models/m3vs-synthetic.ckpt), with m3vs's own tools only:
# synthetic DTU-layout training data (no GT depth is used by the loss), the paper's unsupervised
# multi-metric loss (with a seeded random VGG16: no pretrained weights can be downloaded here),
# and configs/default-synthetic.json (D = 48 planes of 10.6 mm on 320x256 training images to fit a 2-core CPU).
# Usage: scripts/train-default-model.sh [BUILD_DIR] [WORK_DIR] [MAX_STEPS]
set -euo pipefail
BUILD=${1:-build}
WORK=${2:-/tmp/m3vs-default-model}
STEPS=${3:-1200}
M3VS="$BUILD/m3vs"
mkdir -p "$WORK"
[[ -d "$WORK/data/Cameras" ]] || "$M3VS" synth --out "$WORK/data" --layout training --scans 6 --seed 11 --train-width 320 --train-height 256
"$M3VS" train --config configs/default-synthetic.json \
  --set data.root="$WORK/data" --set train.out_dir="$WORK/run" --set train.max_steps="$STEPS"
mkdir -p models
cp "$WORK/run/model.ckpt" models/m3vs-synthetic.ckpt
echo "models/m3vs-synthetic.ckpt written; metrics in $WORK/run/metrics.csv"
