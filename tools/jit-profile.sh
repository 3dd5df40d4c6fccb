#!/bin/bash
# Instruction-level profile of the kernel llvmpipe compiled (lavapipe, Mesa 22.3): which x86
# instructions of the JIT'd compute shader the samples fall on.
#
#   tools/jit-profile.sh OUT_PREFIX WAIT_S target/release/pinhole render SCENE --size 4096x4096 ...
#
# llvmpipe's JIT code has no symbols, and Debian's Mesa is a release build (no GALLIVM_DEBUG=asm).
# So: (1) run the command under gdb (which turns address randomisation off), interrupt it WAIT_S
# seconds in, while the kernel runs, and find the anonymous executable mappings (the JIT code,
# one per compiled pipeline); (2) run it again under gdb and dump them; (3) run it under
# `perf record` with address randomisation off (setarch -R), so that the JIT code lies at the
# same addresses; (4) disassemble the dumps and put each instruction's sample count in front of
# it. One lavapipe thread (LP_NUM_THREADS=1) and Mesa's shader cache off, so that the compile
# happens the same way each time. WAIT_S must fall inside the kernel's run (after the compile,
# before the end): 4 s for the bunny at 4096x4096, per-ray walk, --no-cull, on the 2-core machine
# of the README.
#
# Writes OUT_PREFIX.asm (the annotated disassembly: samples, address, bytes, instruction) and
# prints the total; sum ranges of it (awk '{s += $1} END {print s}') to weigh parts of the kernel.
# Needs gdb, perf (linux-perf) and objdump.
set -euo pipefail
out=$1
wait_s=$2
shift 2
bin=$1
name=$(basename "$bin")
export LP_NUM_THREADS=1 MESA_SHADER_CACHE_DISABLE=true

# Runs "$@" under gdb with the given commands after the interrupt; waits for it to end.
under_gdb() {
    local cmds=$1
    shift
    printf 'set pagination off\nset confirm off\nhandle SIGINT stop print nopass\nrun\n%s\nkill\n' "$cmds" >"$out.gdb"
    gdb -batch -x "$out.gdb" --args "$@" >"$out.gdb.log" 2>&1 &
    local gdb_pid=$!
    sleep "$wait_s"
    pkill -INT -x "$name" || { echo "the command ended before ${wait_s}s: give a smaller WAIT_S" >&2; exit 1; }
    wait "$gdb_pid" || true
}

under_gdb "info proc mappings" "$@"
# Every anonymous executable mapping: llvmpipe puts each compiled pipeline in its own.
mapfile -t ranges < <(awk '$5 == "r-xp" && NF == 5 {print $1, $2}' "$out.gdb.log")
[ ${#ranges[@]} -gt 0 ] || { echo "no anonymous executable mapping found (see $out.gdb.log)" >&2; exit 1; }
dumps=""
for i in "${!ranges[@]}"; do
    dumps+="dump binary memory $out.$i.bin ${ranges[$i]}"$'\n'
done
under_gdb "$dumps" "$@"
setarch "$(uname -m)" -R perf record -q -F 2000 -o "$out.perf" "$@" >/dev/null 2>&1
perf script -i "$out.perf" -F ip,dso 2>/dev/null | awk '/perf-[0-9]+\.map/ {print $1}' | sort | uniq -c >"$out.ips"
: >"$out.objdump"
for i in "${!ranges[@]}"; do
    objdump -D -b binary -mi386:x86-64 --adjust-vma="${ranges[$i]%% *}" "$out.$i.bin" >>"$out.objdump"
done
awk 'NR == FNR {n[$2] = $1; next}
     /:\t/ {a = $1; sub(":", "", a); c = n[a] + 0; total += c; printf "%6d %s\n", c, $0}
     END {printf "%d samples in the JIT code\n", total > "/dev/stderr"}' "$out.ips" "$out.objdump" >"$out.asm"
