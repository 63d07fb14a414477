#!/usr/bin/env bash
# Checks that every module includes only modules of lower layers (docs/architecture.md), and that
# the LibTorch-only modules include nothing but LibTorch and the standard library.
set -euo pipefail
cd "$(dirname "$0")/.."

rank() {
  case "$1" in
    util) echo 0 ;; geometry) echo 1 ;; io) echo 2 ;; synth|data) echo 3 ;;
    model|loss) echo 4 ;; train) echo 5 ;; infer) echo 6 ;; fusion|eval) echo 7 ;;
    pipeline) echo 8 ;; cli) echo 9 ;;
    *) echo -1 ;;
  esac
}

status=0
for dir in src/m3vs/*/; do
  module=$(basename "$dir")
  mine=$(rank "$module")
  [[ $mine -lt 0 ]] && continue
  while IFS= read -r line; do
    file=${line%%:*}
    dep=$(sed -E 's/.*#include "m3vs\/([a-z_]+)\/.*/\1/' <<<"$line")
    theirs=$(rank "$dep")
    # Tests may use lower or equal layers; same-layer peers are never allowed in sources.
    if [[ $dep != "$module" && $theirs -ge $mine ]]; then
      echo "layer violation: $file includes m3vs/$dep (layer $theirs >= $module's $mine)"
      status=1
    fi
    # fusion and eval never include model.
    if [[ ($module == fusion || $module == eval) && $dep == model ]]; then
      echo "layer violation: $file ($module) includes the model"
      status=1
    fi
  done < <(grep -H '#include "m3vs/' "$dir"*.h "$dir"*.cc 2>/dev/null || true)
done

# LibTorch-only modules (built with -DM3VS_TORCH_ONLY=ON against a CUDA LibTorch).
for module in util geometry model loss; do
  if grep -nE '#include <(opencv2|Eigen|fmt|spdlog|nlohmann|CLI|matio|nanoflann|yaml-cpp|toml\+\+)' \
       src/m3vs/$module/*.h src/m3vs/$module/*.cc 2>/dev/null; then
    echo "the LibTorch-only module $module includes a non-LibTorch dependency"
    status=1
  fi
done
for f in src/m3vs/train/*.h src/m3vs/train/*.cc; do
  case "$f" in *dataset_source*|*training_data*|*adapt.*|*_test.cc) continue ;; esac
  if grep -nE '#include <(opencv2|Eigen|fmt|spdlog|nlohmann|CLI|matio|nanoflann)|#include "m3vs/(io|data|synth)/' "$f"; then
    echo "$f: train must build with LibTorch alone (only dataset_source, training_data and adapt, left out of M3VS_TORCH_ONLY, may use data/)"
    status=1
  fi
done
[[ $status -eq 0 ]] && echo "layers ok"
exit $status
