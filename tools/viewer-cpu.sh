#!/usr/bin/env bash
# CPU time per frame of the viewer, by thread, while it flies a camera path (perf sampling at
# 999 Hz over the last 2.5 s of the run, divided by the frames in that window). On lavapipe the
# threads say where a frame goes: `llvmpipe-N` rasterise and shade what is drawn into the window
# (egui's shapes, the image pass), the unnamed ones (`pinhole`) run the compute cast, egui's own
# CPU work and presenting. Needs a release build, Xvfb, perf (Debian: linux-perf), ../shared and,
# for the default dragon, /tmp/dragon_vrip.ply.gz (see tools/viewer-table.sh).
#   bash tools/viewer-cpu.sh [viewer flags...]     e.g. --no-panel-cache, --hide-panel
# Prints the medians the scripted mode prints and the CPU milliseconds a frame per thread group.
set -euo pipefail
cd "$(dirname "$0")/.."
BIN=${BIN:-target/release/pinhole}
MESH=${MESH:-/tmp/dragon_vrip.ply.gz}
CPATH=${CPATH:-tools/viewer-paths/dragon.json}
FRAMES=${FRAMES:-150}
out=$(mktemp -d)
export WINIT_X11_SCALE_FACTOR=1
xvfb-run -a -s "-screen 0 2400x1300x24 -noreset" perf record -q -F 999 -o "$out/perf.data" \
    "$BIN" view "$MESH" --view-size "${SIZE:-1280x720}" --frames "$FRAMES" --camera-path "$CPATH" \
    --print-frame-times --target-ms 0 --scale "${SCALE:-0.1}" "$@" 2>/dev/null >"$out/frames.txt"
median=$(grep '^median' "$out/frames.txt")
interval=$(sed -E 's/.*frame interval ([0-9.]+) ms.*/\1/' <<<"$median")
last=$(perf script -i "$out/perf.data" -F time 2>/dev/null | tail -1 | tr -d ': ')
first=$(python3 -c "print($last - 2.5)")
perf script -i "$out/perf.data" --time "$first,$last" -F comm 2>/dev/null >"$out/comm.txt"
echo "$median"
python3 - "$out/comm.txt" "$interval" "$*" <<'PY'
import collections, sys
path, interval, flags = sys.argv[1], float(sys.argv[2]), sys.argv[3]
frames = 2500.0 / interval
c = collections.Counter()
for line in open(path):
    comm = line.strip()
    if comm:
        c["raster (llvmpipe-N)" if comm.startswith("llvmpipe") else "cast, egui, present (pinhole)" if comm == "pinhole" else "other"] += 1
total = sum(c.values())
parts = ", ".join(f"{k} {v / frames:.1f}" for k, v in c.most_common())
print(f"flags '{flags}': frame interval {interval} ms; CPU a frame {total / frames:.1f} ms: {parts}")
PY
rm -rf "$out"
