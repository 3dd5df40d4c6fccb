#!/usr/bin/env bash
# Issue 12's table of hostile inputs, row by row: exit code, wall time and peak RSS of the release
# binary, each input generated here (about 150 MB of files and a 2 GB sparse one under $D).
# Run from the repository root after `cargo build --release`.
set -u
P=${P:-target/release/pinhole}
D=${D:-/tmp/issue12}
rm -rf "$D"; mkdir -p "$D/scene/sub"
row() { # name, then the command
  local name=$1; shift
  /usr/bin/time -f "%e %M" -o "$D/time" "$@" > "$D/out" 2> "$D/err"; local rc=$?
  read -r secs kb < <(tail -n 1 "$D/time")
  printf '| %s | %s | %.2f s | %d MB | %s |\n' "$name" "$rc" "$secs" $((kb / 1024)) \
    "$(grep -v '^\s*Command' "$D/err" | tr '\n' ' ' | cut -c1-220)"
}
ln -sf /dev/zero "$D/z.obj"
python3 - "$D" <<'PY'
import sys, zlib, math
d = sys.argv[1]
body = b"ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n"
c = zlib.compressobj(9, zlib.DEFLATED, 31)
out = [c.compress(body)]
zero = bytes(1 << 20)
for _ in range(1024):
    out.append(c.compress(zero))
out.append(c.flush())
open(f"{d}/bomb.ply.gz", "wb").write(b"".join(out))
with open(f"{d}/faces.obj", "w") as f:
    f.write("v 0 0 0\n")
    f.write("f 1 1 1\n" * 10_000_000)
open(f"{d}/flat.obj", "w").write("v 0 0 0\nv 1 1 1\nv 2 2 2\nf 1 2 3\nf 1 1 2\n")
open(f"{d}/bom.obj", "wb").write(b"\xef\xbb\xbfv 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")
open(f"{d}/strips.ply", "w").write("ply\nformat ascii 1.0\nelement vertex 4\nproperty float x\nproperty float y\nproperty float z\nelement tristrips 1\nproperty list int int vertex_indices\nend_header\n0 0 0\n1 0 0\n0 1 0\n1 1 0\n5 0 1 2 3 -1\n")
open(f"{d}/urandom.ray", "w").write("#ray_file /dev/urandom\n")
open(f"{d}/scene/sub/top.ray", "w").write("#ray_file ../../../../../../etc/shadow\n")
open(f"{d}/passwd.obj", "w").write("mtllib /etc/passwd\nv 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")
open(f"{d}/edges.obj", "w").write("v 0 0 0\nv 1e13 0 0\nv 0 1e13 0\nf 1 2 3\n")
open(f"{d}/planet.nff", "w").write("v\nfrom 0 0 3e20\nat 0 0 0\nup 0 1 0\nangle 45\nhither 0\nresolution 64 64\nl 1e21 1e21 1e21\nf 1 1 1 1 0 0 0 0\ns 0 0 0 1e20\n")
open(f"{d}/f32edge.obj", "w").write("v -3e38 -3e38 0\nv 3e38 -3e38 0\nv 0 3e38 0\nf 1 2 3\n")
n = 40000
with open(f"{d}/urchin.obj", "w") as f:
    for i in range(n):
        z = -0.5 + (i + 0.5) / n
        f.write(f"v -2 -2 {z}\nv 2 2 {z}\nv 2.0001 1.9999 {z}\n")
    for i in range(n):
        f.write(f"f {3*i+1} {3*i+2} {3*i+3}\n")
    b = 3 * n
    f.write(f"v -3 -3 -1\nv 3 -3 -1\nv 3 3 -1\nv -3 3 -1\nf {b+1} {b+2} {b+3}\nf {b+1} {b+3} {b+4}\n")
N = 1000000
with open(f"{d}/fan.obj", "w") as f:
    f.write("v 0 0 0\n")
    for i in range(N):
        a = 2 * math.pi * i / N
        f.write(f"v {math.cos(a):.9f} {math.sin(a):.9f} 0\n")
    for i in range(N):
        f.write(f"f 1 {i+2} {(i+1)%N+2}\n")
PY
truncate -s 2G "$D/sparse.obj"
echo "| input | exit | time | peak RSS | stderr |"
echo "|---|---|---|---|---|"
row "scene is /dev/zero (symlink)" $P info "$D/z.obj"
row "1 MB .ply.gz inflating to 1 GiB" $P info "$D/bomb.ply.gz"
row "80 MB OBJ, 10M faces f 1 1 1" $P info "$D/faces.obj"
row "2 GB sparse OBJ" $P info "$D/sparse.obj"
row "urchin, 64x64" $P render "$D/urchin.obj" --size 64x64 --eye=0,0,5 --look-at=0,0,0 --fov 20 -o "$D/u.png" --stats "$D/u.json"
row "urchin, 64x64, grid" $P render "$D/urchin.obj" --size 64x64 --eye=0,0,5 --look-at=0,0,0 --fov 20 -o "$D/ug.png" --accel grid
row "1M-triangle fan, 64x64" $P render "$D/fan.obj" --size 64x64 --eye=0.1,0.2,3 --look-at=0,0,0 --fov 45 -o "$D/f.png" --stats "$D/f.json"
row "triangle, 1e13 edges" $P render "$D/edges.obj" --size 64x64 -o "$D/e.png" --stats "$D/e.json"
row "sphere r=1e20" $P render "$D/planet.nff" -o "$D/p.png" --stats "$D/p.json"
row "coordinates near 3e38" $P render "$D/f32edge.obj" --size 64x64 -o "$D/c.png" --stats "$D/c.json"
row "OBJ, all triangles degenerate" $P info "$D/flat.obj"
row "--tile 8 at 512x512" $P render "$D/edges.obj" --size 512x512 --tile 8 -o "$D/t.png"
row "OBJ with a BOM" $P info "$D/bom.obj"
row "PLY tristrips" $P info "$D/strips.ply"
row "#ray_file /dev/urandom" $P info "$D/urandom.ray"
row "#ray_file ../../etc/shadow" $P info "$D/scene/sub/top.ray"
row "mtllib /etc/passwd" $P info "$D/passwd.obj"
for j in u f e p c; do python3 -c "import json;d=json.load(open('$D/$j.json'));print('$j', d['hits'], 'hits', d['unfinished_rays'], 'unfinished', d['resumed_rays'], 'resumed in', d['resume_passes'])"; done
