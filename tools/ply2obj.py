#!/usr/bin/env python3
"""ASCII PLY (x y z vertices, polygon faces) to OBJ, the numbers copied verbatim, so that
`pinhole bench --embree` (which hands Embree OBJ files only) can cast the dragon:
    python3 tools/ply2obj.py /tmp/dragon_vrip.ply.gz /tmp/dragon.obj
"""
import gzip, sys
src, dst = sys.argv[1], sys.argv[2]
f = gzip.open(src, 'rt') if src.endswith('.gz') else open(src)
nv = nf = 0
for l in f:
    p = l.split()
    if p[:2] == ['element', 'vertex']: nv = int(p[2])
    if p[:2] == ['element', 'face']: nf = int(p[2])
    if p == ['end_header']: break
with open(dst, 'w') as o:
    for _ in range(nv):
        x, y, z = f.readline().split()[:3]
        o.write(f"v {x} {y} {z}\n")
    for _ in range(nf):
        p = f.readline().split()
        n = int(p[0])
        o.write("f " + " ".join(str(int(i) + 1) for i in p[1:1 + n]) + "\n")
