#!/usr/bin/env bash
# Trains the model that `m3vs demo` ships (models/m3vs-synthetic.ckpt), with m3vs's own tools only:
# synthetic DTU-layout training data and configs/default-synthetic-unsupervised.json (D = 48
# planes of 10.6 mm on 320x256 training images, batch 1, to fit a 2-core CPU).
#
# The shipped model is UNSUPERVISED: the pixel-wise multi-metric loss (photometric with gradient
# term, SSIM, edge-aware smoothness; the feature term needs ImageNet VGG16 weights, which cannot
# be downloaded here), no GT depth, 1200 steps with the 3-D U-Net in bf16 (float32 master
# weights): 8 min on the 2-core CPU. On the demo scene (a different scene) it reaches 48 / 64 / 73 %
# of depths within 2 / 4 / 8 mm (the initial network: 1.3 / 2.7 / 5.4 %). An earlier 350-step
# fp32 run still predicted near-uniform probabilities; the steps, not the loss, were missing.
# configs/default-synthetic.json trains the supervised (L1 on GT) comparison instead (4th argument).
# Usage: scripts/train-default-model.sh [BUILD_DIR] [WORK_DIR] [MAX_STEPS] [CONFIG] [PRECISION]
set -euo pipefail
BUILD=${1:-build}
WORK=${2:-/tmp/m3vs-default-model}
STEPS=${3:-1200}
CONFIG=${4:-configs/default-synthetic-unsupervised.json}
PRECISION=${5:-bf16}
M3VS="$BUILD/m3vs"
mkdir -p "$WORK"
[[ -d "$WORK/data/Cameras" ]] || "$M3VS" synth --out "$WORK/data" --layout training --scans 6 --seed 11 --train-width 320 --train-height 256
"$M3VS" train --config "$CONFIG" \
  --set data.root="$WORK/data" --set train.out_dir="$WORK/run" --set train.max_steps="$STEPS" \
  --set model.precision="$PRECISION" --set train.checkpoint_every=400
mkdir -p models
cp "$WORK/run/model.ckpt" models/m3vs-synthetic.ckpt
echo "models/m3vs-synthetic.ckpt written; metrics in $WORK/run/metrics.csv"
