#!/bin/bash
# Instructions of one `pinhole render` under callgrind, split the way the README's tables give
# them: the kernel (the code llvmpipe compiled, which callgrind sees as the object `???`), the
# compile (libLLVM) and the whole process. One lavapipe thread (LP_NUM_THREADS=0: llvmpipe runs
# the kernel in the calling thread) and Mesa's shader cache off, so that the counts repeat from
# run to run where wall time does not.
#
#   bash tools/callgrind-kernel.sh BIN SCENE SIZE [render flags...]
#   bash tools/callgrind-kernel.sh target/release/pinhole ../shared/scenes/meshes/stanford-bunny.obj \
#       1920x1080 --shadows off
#
# Needs valgrind. Prints one line: kernel M, llvm M, total M.
set -euo pipefail
bin=$1; scene=$2; size=$3; shift 3
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
LP_NUM_THREADS=0 MESA_SHADER_CACHE_DISABLE=true valgrind --tool=callgrind \
    --callgrind-out-file="$tmp/cg.out" "$bin" render "$scene" --size "$size" -o "$tmp/out.png" "$@" \
    >/dev/null 2>&1
callgrind_annotate --threshold=100 --inclusive=no --auto=no "$tmp/cg.out" 2>/dev/null | awk '
  /^ *[0-9,]+ .*PROGRAM TOTALS/ { t = $1; gsub(",", "", t) }
  /^ *[0-9,]+ \(/ && !/PROGRAM TOTALS/ { n = $1; gsub(",", "", n);
    if ($NF == "[???]") k += n; else if ($NF ~ /libLLVM/) l += n }
  END { printf "kernel %.1f M  llvm %.0f M  total %.0f M\n", k / 1e6, l / 1e6, t / 1e6 }'
