#!/bin/bash
# Wall-clock comparison of two pinhole binaries on one scene, in an order that cancels the drift
# of a noisy machine: QUADS times A B B A, each one `pinhole render` (GPU time plus the block
# entries' CPU time where the render prints one). Per quad the ratio sqrt(B1*B2 / (A1*A2)); prints
# every quad's times, each binary's median and the median of the quad ratios (B against A).
#
#   bash tools/ab-render.sh QUADS BIN_A BIN_B SCENE [render flags...]
#   bash tools/ab-render.sh 5 /tmp/pinhole-old target/release/pinhole \
#       ../shared/scenes/meshes/stanford-bunny.obj --size 1920x1080 --shadows off
#
# (Run one after the other, A then B, the second run of a pair came out about 5 % slower on a
# 2-core VM even with the same binary twice: hence A B B A.)
set -euo pipefail
n=$1; a=$2; b=$3; shift 3
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
ms() {
    "$@" -o "$tmp/out.png" 2>&1 | grep -o 'in [0-9.]* ms GPU\( + [0-9.]* ms CPU\)\?' | awk '{print $2 + $5}'
}
for _ in $(seq "$n"); do
    a1=$(ms "$a" render "$@"); b1=$(ms "$b" render "$@")
    b2=$(ms "$b" render "$@"); a2=$(ms "$a" render "$@")
    echo "$a1 $b1 $b2 $a2"
done | python3 -c '
import math, statistics as st, sys
r = [tuple(map(float, l.split())) for l in sys.stdin if l.strip()]
q = [math.sqrt(b1 * b2 / (a1 * a2)) for a1, b1, b2, a2 in r]
print("quads (A B B A, ms):", "  ".join("%.0f %.0f %.0f %.0f" % t for t in r))
print("median A %.1f ms, B %.1f ms; B/A per quad: median %.3f (%.3f to %.3f)" % (
    st.median([t[0] for t in r] + [t[3] for t in r]),
    st.median([t[1] for t in r] + [t[2] for t in r]),
    st.median(q), min(q), max(q)))
'
