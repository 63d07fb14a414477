#!/usr/bin/env bash
# Runs the README's command block (between <!-- walkthrough:begin --> and <!-- walkthrough:end -->)
# as written, line by line and in order, so that the README and the CLI cannot drift apart.
#
# Usage: scripts/readme-walkthrough.sh [--m3vs BUILD/m3vs] [--work DIR]
#   --m3vs  the binary that `m3vs` means (default: build/m3vs)
#   --work  where to run (default: build/readme-walkthrough). It gets links to the source tree's
#           configs/, models/, tools/ and data/, as the README's "run it from the source tree"
#           implies, and everything the block writes lands in DIR/try/. Emptied first.
# Exits non-zero at the first line that fails, naming it; prints each line's time at the end.
set -euo pipefail
src=$(cd "$(dirname "$0")/.." && pwd)
bin=$src/build/m3vs
work=$src/build/readme-walkthrough
while (($#)); do
  case $1 in
    --m3vs) bin=$(realpath "$2"); shift 2 ;;
    --work) work=$2; shift 2 ;;
    *) echo "readme-walkthrough: unknown argument $1" >&2; exit 2 ;;
  esac
done
[[ -x $bin ]] || { echo "readme-walkthrough: $bin: no m3vs binary (make build)" >&2; exit 1; }

# The block's commands, continuation lines joined.
mapfile -t commands < <(awk '
  /<!-- walkthrough:begin -->/ { on = 1; next }
  /<!-- walkthrough:end -->/ { on = 0 }
  on && /^```/ { next }
  on && NF {
    line = $0
    if (line ~ /\\$/) { sub(/\\$/, "", line); pending = pending line; next }
    print pending line; pending = ""
  }' "$src/README.md")
((${#commands[@]} > 0)) || { echo "readme-walkthrough: no walkthrough block in README.md" >&2; exit 1; }

rm -rf "$work"
mkdir -p "$work/.bin"
ln -s "$bin" "$work/.bin/m3vs"
for d in configs models tools data; do ln -s "$src/$d" "$work/$d"; done
cd "$work"
export PATH=$work/.bin:$PATH

times=()
for i in "${!commands[@]}"; do
  cmd=${commands[$i]}
  echo "=== [$((i + 1))/${#commands[@]}] $cmd"
  start=$(date +%s.%N)
  if ! bash -euo pipefail -c "$cmd"; then
    echo "readme-walkthrough: README line $((i + 1)) failed: $cmd" >&2
    exit 1
  fi
  times+=("$(awk -v a="$start" -v b="$(date +%s.%N)" 'BEGIN { printf "%7.1f", b - a }')")
done
echo "=== README walkthrough: all ${#commands[@]} lines ran"
for i in "${!commands[@]}"; do
  printf '%s s  %s\n' "${times[$i]}" "$(cut -c1-90 <<<"${commands[$i]}")"
done
