#!/usr/bin/env bash
# Installs, idempotently, every Debian 12 package m3vs needs to build, test, run and benchmark.
# Usage: scripts/install-deps.sh [--tests] [--fuzz]   (as root, or with sudo available)
#   --tests  also the packages only the tests use: headless Chromium (the report-page check,
#            scripts/check-summary-page.sh) and clang-format (scripts/format.sh --check)
#   --fuzz   also clang (libFuzzer, ASan, UBSan) for the fuzz harnesses (make fuzz)
set -euo pipefail

tests=0
fuzz=0
for arg in "$@"; do
  case "$arg" in
    --tests) tests=1 ;;
    --fuzz) fuzz=1 ;;
    *) echo "usage: scripts/install-deps.sh [--tests] [--fuzz]" >&2; exit 2 ;;
  esac
done

PACKAGES=(
  build-essential cmake ninja-build ccache pkg-config git
  libtorch-dev libgloo-dev libopenblas0-pthread libdnnl-dev
  libopencv-dev libeigen3-dev libcli11-dev libfmt-dev libspdlog-dev nlohmann-json3-dev
  libnanoflann-dev libmatio-dev libyaml-cpp-dev libtomlplusplus-dev
  libgtest-dev libgmock-dev libbenchmark-dev
  python3 python3-numpy python3-torch python3-torchvision
)
TEST_PACKAGES=(chromium-headless-shell clang-format)
FUZZ_PACKAGES=(clang)
if ((tests)); then PACKAGES+=("${TEST_PACKAGES[@]}"); fi
if ((fuzz)); then PACKAGES+=("${FUZZ_PACKAGES[@]}"); fi

missing=()
for p in "${PACKAGES[@]}"; do
  if ! dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed"; then
    missing+=("$p")
  fi
done

if ((${#missing[@]} == 0)); then
  echo "install-deps: all ${#PACKAGES[@]} packages present"
  exit 0
fi

SUDO=""
if [[ $(id -u) -ne 0 ]]; then SUDO="sudo"; fi
echo "install-deps: installing ${missing[*]}"
$SUDO apt-get update -qq
DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}"
