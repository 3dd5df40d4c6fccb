#!/usr/bin/env bash
# The viewer's frame-time table (README, *Viewer*, "Flying"): the bunny and the dragon flown along
# a camera path in scripted mode at three 3D-area sizes, with adaptive resolution (33 ms target)
# and with the panel shown and hidden; then the still frame, and the dragon at --scale 0.1.
# Needs a release build, Xvfb, ../shared (the meshes) and /tmp/dragon_vrip.ply.gz:
#   cat ../shared/scenes/meshes/dragon/dragon_vrip.ply.gz.part* > /tmp/dragon_vrip.ply.gz
# Prints one markdown row per run: the medians the scripted mode prints (--print-frame-times).
set -euo pipefail
cd "$(dirname "$0")/.."
BIN=${BIN:-target/release/pinhole}
FRAMES=${FRAMES:-30}
BUNNY=../shared/scenes/meshes/stanford-bunny.obj
DRAGON=${DRAGON:-/tmp/dragon_vrip.ply.gz}
export WINIT_X11_SCALE_FACTOR=1
run() { # name mesh path size extra...
    local name=$1 mesh=$2 path=$3 size=$4
    shift 4
    local out
    out=$(xvfb-run -a -s "-screen 0 2400x1300x24 -noreset" "$BIN" view "$mesh" --view-size "$size" \
        --frames "$FRAMES" --camera-path "$path" --print-frame-times "$@" 2>/dev/null)
    # The last cast line is the still frame at full scale; the median line sums up the moving ones.
    local still median
    still=$(grep '^cast' <<<"$out" | tail -1 | sed -E 's/.*wall +([0-9.]+) ms.*/\1/')
    median=$(grep '^median' <<<"$out")
    local gpu wall interval scale
    gpu=$(sed -E 's/.*gpu ([0-9.]+) ms,.*/\1/' <<<"$median")
    wall=$(sed -E 's/.*wall ([0-9.]+) ms,.*/\1/' <<<"$median")
    interval=$(sed -E 's/.*frame interval ([0-9.]+) ms.*/\1/' <<<"$median")
    scale=$(sed -E 's/.*scale while moving ([0-9.NaN]+).*/\1/' <<<"$median")
    draws=$(sed -E 's/.*the panel drawn ([0-9]+) times.*/\1/' <<<"$median")
    echo "| $name | $size | $* | $scale | $wall | $interval | $still | $draws |"
}
echo "| scene | 3D area | flags | scale while moving | cast (wall, median) | frame interval (median) | still frame's cast | panel draws |"
echo "|---|---|---|---|---|---|---|---|"
for size in 640x360 1280x720 1920x1080; do
    for panel in "" "--hide-panel"; do
        run bunny "$BUNNY" tools/viewer-paths/bunny.json "$size" --target-ms 33 $panel
    done
done
for size in 640x360 1280x720 1920x1080; do
    run dragon "$DRAGON" tools/viewer-paths/dragon.json "$size" --target-ms 33
done
for panel in "" "--hide-panel" "--no-panel-cache"; do
    run dragon "$DRAGON" tools/viewer-paths/dragon.json 1280x720 --target-ms 0 --scale 0.1 $panel
    run bunny "$BUNNY" tools/viewer-paths/bunny.json 1280x720 --target-ms 0 $panel
done
uptime
