#!/usr/bin/env bash
# The README's picture of the Rerun viewer, regenerated rather than drawn: runs the demo (or
# takes a recording you name), opens it in the real viewer on a virtual X display with
# software Vulkan (Mesa's lavapipe), grabs the screen, and writes a small PNG.
#
#   deploy/screenshot.sh [RECORDING.rrd] [OUT.png]      (default: a fresh demo -> docs/viewer.png)
#
# Needs (Debian/Ubuntu): apt-get install -y xvfb mesa-vulkan-drivers imagemagick
# Notes: Xvfb needs -extension Composite, or the grab is black; the viewer's GL backend fails
# under Xvfb ("Adapter does not support drawing to texture format R32Float"), Vulkan works.
set -euo pipefail
cd "$(dirname "$0")/.."

RRD="${1:-}"
OUT="${2:-docs/viewer.png}"
DISPLAY_NUM="${SCREENSHOT_DISPLAY:-:99}"
WAIT_S="${SCREENSHOT_WAIT:-60}"   # s for the viewer to load and draw (software rendering; 25 s is short on a loaded machine)

for tool in Xvfb import convert; do
  command -v "$tool" >/dev/null || { echo "screenshot: $tool not found (apt-get install -y xvfb mesa-vulkan-drivers imagemagick)" >&2; exit 2; }
done

if [[ -z "$RRD" ]]; then
  uv run musclenet demo --runs runs --id screenshot
  RRD="runs/screenshot/recording.rrd"
fi
[[ -f "$RRD" ]] || { echo "screenshot: no recording at $RRD" >&2; exit 2; }

pids=()
cleanup() { for p in "${pids[@]}"; do kill "$p" 2>/dev/null || true; done; }
trap cleanup EXIT

Xvfb "$DISPLAY_NUM" -screen 0 1920x1080x24 -extension Composite >/dev/null 2>&1 &
pids+=($!)
sleep 2
# Vulkan (lavapipe): WGPU_BACKEND picks it; the viewer opens on the recording's blueprint.
DISPLAY="$DISPLAY_NUM" WGPU_BACKEND=vulkan uv run rerun --window-size 1920x1080 "$RRD" >/dev/null 2>&1 &
pids+=($!)
sleep "$WAIT_S"
tmp="$(mktemp --suffix .png)"
DISPLAY="$DISPLAY_NUM" import -window root "$tmp"
# 1920x1080 -> 1440 wide, 64 colours: a few hundred KB at most, text still readable
convert "$tmp" -resize 1440x -colors 64 -strip "PNG8:$OUT"
rm -f "$tmp"
echo "screenshot: $OUT ($(stat -c %s "$OUT") bytes) from $RRD"
