#!/usr/bin/env bash
# Checks that a report page (OUT/summary.html of `m3vs reconstruct` / `m3vs demo`) draws its
# fused cloud: opens PAGE#viewer-only (the 3D view alone, filling the window) in headless
# Chromium, takes a screenshot and requires that the canvas fills the window (its background at
# the corners) and that enough pixels, spread over the view, differ from that background.
# Usage: scripts/check-summary-page.sh PAGE [--screenshot FILE] [--size WxH] [--min-pixels N]
# Exit: 0 drawn, 1 not drawn (a message says why), 2 usage, 77 no headless Chromium (skip).
# Chromium: $CHROMIUM, else chromium-headless-shell or chromium on PATH
# (bash scripts/install-deps.sh --tests installs chromium-headless-shell).
set -euo pipefail

say() { echo "check-summary-page: $*"; }
usage() { sed -n '2,9p' "$0" | sed 's/^# \{0,1\}//' >&2; exit 2; }

page="" shot="" size="960x640" min_pixels=500
while (($#)); do
  case "$1" in
    --screenshot) shot="$2"; shift 2 ;;
    --size) size="$2"; shift 2 ;;
    --min-pixels) min_pixels="$2"; shift 2 ;;
    -h|--help) usage ;;
    -*) echo "check-summary-page: unknown option $1" >&2; usage ;;
    *) [[ -z "$page" ]] || usage; page="$1"; shift ;;
  esac
done
[[ -n "$page" && "$size" =~ ^[0-9]+x[0-9]+$ && "$min_pixels" =~ ^[0-9]+$ ]] || usage

chrome="${CHROMIUM:-}"
if [[ -z "$chrome" ]]; then
  for c in chromium-headless-shell chromium chromium-browser google-chrome; do
    if command -v "$c" >/dev/null 2>&1; then chrome="$(command -v "$c")"; break; fi
  done
fi
if [[ -z "$chrome" || ! -x "$chrome" ]]; then
  say "SKIP: no headless Chromium (install it: bash scripts/install-deps.sh --tests)"
  exit 77
fi
if [[ ! -f "$page" ]]; then
  say "FAIL: no page $page"
  exit 1
fi

work="$(mktemp -d "${TMPDIR:-/tmp}/check-summary-page.XXXXXX")"
trap 'rm -rf "$work"' EXIT
label="$shot"
[[ -n "$shot" ]] || shot="$work/screenshot.png"
rm -f "$shot"
url="file://$(cd "$(dirname "$page")" && pwd)/$(basename "$page")#viewer-only"
# A private profile (ctest's HOME may be read-only); virtual time lets the page's scripts finish
# before the shot without a fixed sleep.
if ! timeout 120 "$chrome" --headless --no-sandbox --disable-gpu --hide-scrollbars \
    --no-first-run --user-data-dir="$work/profile" --window-size="${size/x/,}" \
    --virtual-time-budget=30000 --screenshot="$shot" "$url" >"$work/chrome.log" 2>&1 ||
    [[ ! -s "$shot" ]]; then
  say "FAIL: $chrome took no screenshot of $url"
  tail -20 "$work/chrome.log" >&2
  exit 1
fi

# The canvas background is #181a20 (viewer.js, summary_page.cc).
/usr/bin/python3 - "$shot" "$min_pixels" "$label" <<'EOF'
import struct, sys, zlib

BACKGROUND = (24, 26, 32)
TOLERANCE = 16   # a pixel is drawn when a channel differs from the background by more
GRID = 16        # the spread check counts drawn cells of a GRID x GRID partition


def read_png(path):
    with open(path, "rb") as f:
        data = f.read()
    if data[:8] != b"\x89PNG\r\n\x1a\n":
        sys.exit("check-summary-page: FAIL: the screenshot is not a PNG")
    pos, idat, header = 8, b"", None
    while pos < len(data):
        length, kind = struct.unpack(">I4s", data[pos:pos + 8])
        body = data[pos + 8:pos + 8 + length]
        if kind == b"IHDR":
            header = struct.unpack(">IIBBBBB", body)
        elif kind == b"IDAT":
            idat += body
        pos += 12 + length
    width, height, depth, color, _, _, interlace = header
    channels = {2: 3, 6: 4}.get(color)
    if depth != 8 or channels is None or interlace:
        sys.exit("check-summary-page: FAIL: unexpected PNG (depth %d, colour type %d)"
                 % (depth, color))
    raw, stride = zlib.decompress(idat), width * channels
    rows, prev = [], bytearray(stride)
    for y in range(height):
        kind, line = raw[y * (stride + 1)], bytearray(raw[y * (stride + 1) + 1:(y + 1) * (stride + 1)])
        for i in range(stride):
            a = line[i - channels] if i >= channels else 0
            b, c = prev[i], prev[i - channels] if i >= channels else 0
            if kind == 1:
                line[i] = (line[i] + a) & 255
            elif kind == 2:
                line[i] = (line[i] + b) & 255
            elif kind == 3:
                line[i] = (line[i] + (a + b) // 2) & 255
            elif kind == 4:
                p = a + b - c
                pa, pb, pc = abs(p - a), abs(p - b), abs(p - c)
                line[i] = (line[i] + (a if pa <= pb and pa <= pc else b if pb <= pc else c)) & 255
        rows.append(line)
        prev = line
    return width, height, channels, rows


shot, min_pixels = sys.argv[1], int(sys.argv[2])
w, h, ch, rows = read_png(shot)
pixel = lambda x, y: tuple(rows[y][x * ch:x * ch + 3])
near = lambda p: all(abs(p[k] - BACKGROUND[k]) <= 2 for k in range(3))
corners = [pixel(x, y) for x, y in ((0, 0), (w - 1, 0), (0, h - 1), (w - 1, h - 1))]
if not all(near(p) for p in corners):
    sys.exit("check-summary-page: FAIL: no 3D view fills the window (corner colours %s, canvas "
             "background %s): the page shows no viewer (an empty cloud, or viewer/*.js missing "
             "or broken?)" % (corners, BACKGROUND))
drawn, cells, colours = 0, set(), set()
x0, y0, x1, y1 = w, h, -1, -1
for y in range(h):
    line = rows[y]
    for x in range(w):
        i = x * ch
        p = (line[i], line[i + 1], line[i + 2])
        if max(abs(p[k] - BACKGROUND[k]) for k in range(3)) > TOLERANCE:
            drawn += 1
            cells.add((x * GRID // w, y * GRID // h))
            colours.add(p)
            x0, y0, x1, y1 = min(x0, x), min(y0, y), max(x1, x), max(y1, y)
extent = (x1 - x0 + 1) / w if drawn else 0, (y1 - y0 + 1) / h if drawn else 0
summary = ("%d of %d pixels drawn (%.2f %%), over %.0f %% x %.0f %% of the view, in %d of %d "
           "grid cells, %d colours" % (drawn, w * h, 100.0 * drawn / (w * h), 100 * extent[0],
                                       100 * extent[1], len(cells), GRID * GRID, len(colours)))
problems = []
if drawn < min_pixels:
    problems.append("fewer than %d pixels drawn" % min_pixels)
if min(extent) < 0.15 or len(cells) < 8:
    problems.append("not spread over the view (a bounding box under 15 % or under 8 cells)")
if drawn > 0.98 * w * h:
    problems.append("the whole view is covered")
if problems:
    sys.exit("check-summary-page: FAIL: the cloud is not drawn: %s; %s" % ("; ".join(problems), summary))
print("check-summary-page: OK: %s%s" % (summary, " (%s)" % sys.argv[3] if sys.argv[3] else ""))
EOF
