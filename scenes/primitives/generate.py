#!/usr/bin/env python3
"""Generates the one-kind benchmark scenes in this folder (deterministic: fixed seed).

Each scene holds about 2,000 primitives of one kind in a cube, seen from outside, so that
`pinhole bench FILE --accuracy --methods` measures that kind's intersection routine with
traversal around it. Run from anywhere: `python3 scenes/primitives/generate.py`.
"""
import math
import os
import random

HERE = os.path.dirname(os.path.abspath(__file__))
N = 2000


def header(out, lights=True):
    out.append("#camera 7.5 5.5 9.0   -0.6 -0.42 -0.68   0 1 0   0.75")
    out.append("#background 0.1 0.12 0.15")
    out.append("#ambient 0.3 0.3 0.3")
    if lights:
        out.append("#light_num 2")
        out.append("#light_dir 0.8 0.8 0.75   -0.3 -1.0 -0.5")
        out.append("#light_point 0.4 0.4 0.5   6 8 6   1 0 0")
    out.append("#material_num 3")
    for rgb in ("0.9 0.5 0.3", "0.3 0.7 0.9", "0.8 0.8 0.4"):
        out.append(f"#material 0 0 0  {rgb}  {rgb}  0 0 0 1  0 0 0  1  -1  !!")


def rotation(rng):
    """A random rotation matrix (rows) from a random unit quaternion."""
    u1, u2, u3 = rng.random(), rng.random(), rng.random()
    q = (math.sqrt(1 - u1) * math.sin(2 * math.pi * u2), math.sqrt(1 - u1) * math.cos(2 * math.pi * u2),
         math.sqrt(u1) * math.sin(2 * math.pi * u3), math.sqrt(u1) * math.cos(2 * math.pi * u3))
    x, y, z, w = q
    return [[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]]


def group(out, rng, p, scale=(1, 1, 1)):
    r = rotation(rng)
    rows = []
    for i in range(3):
        rows.append(" ".join(f"{r[i][j] * scale[j]:.6f}" for j in range(3)) + f" {p[i]:.6f}")
    out.append("#group_begin " + "   ".join(rows) + "   0 0 0 1")


def point(rng):
    return [rng.uniform(-3, 3) for _ in range(3)]


def write(name, lines):
    with open(os.path.join(HERE, name), "w") as f:
        f.write("\n".join(lines) + "\n")


def main():
    rng = random.Random(4810)
    # Spheres, as they are.
    out = []
    header(out)
    for i in range(N):
        p = point(rng)
        out.append(f"#shape_sphere {i % 3}  {p[0]:.6f} {p[1]:.6f} {p[2]:.6f}  {rng.uniform(0.05, 0.22):.6f}")
    write("spheres.ray", out)
    # Ellipsoids: unit spheres under rotated non-uniform scales.
    out = []
    header(out)
    for i in range(N):
        group(out, rng, point(rng), [rng.uniform(0.05, 0.3) for _ in range(3)])
        out.append(f"#shape_sphere {i % 3}  0 0 0  1")
        out.append("#group_end")
    write("ellipsoids.ray", out)
    # Cylinders and cones, closed, rotated.
    for kind in ("cylinder", "cone"):
        out = []
        header(out)
        for i in range(N):
            group(out, rng, point(rng))
            out.append(f"#shape_{kind} {i % 3}  0 0 0  {rng.uniform(0.05, 0.18):.6f} {rng.uniform(0.2, 0.6):.6f}")
            out.append("#group_end")
        write(f"{kind}s.ray", out)
    # Boxes: axis-aligned, and rotated (then they are boxes under a map, like any other).
    out = []
    header(out)
    for i in range(N):
        p = point(rng)
        s = [rng.uniform(0.08, 0.35) for _ in range(3)]
        out.append(f"#shape_box {i % 3}  {p[0]:.6f} {p[1]:.6f} {p[2]:.6f}  {s[0]:.6f} {s[1]:.6f} {s[2]:.6f}")
    write("boxes.ray", out)
    out = []
    header(out)
    for i in range(N):
        group(out, rng, point(rng))
        s = [rng.uniform(0.08, 0.35) for _ in range(3)]
        out.append(f"#shape_box {i % 3}  0 0 0  {s[0]:.6f} {s[1]:.6f} {s[2]:.6f}")
        out.append("#group_end")
    write("rotated-boxes.ray", out)
    # Planes: a room of six walls and a tilted floor, seen from inside (pinhole's #shape_plane).
    out = []
    out.append("#camera 0.5 0.3 0.8   -0.3 -0.2 -1.0   0 1 0   1.2")
    out.append("#background 0 0 0")
    out.append("#ambient 0.3 0.3 0.3")
    out.append("#light_num 1")
    out.append("#light_point 1 1 1   0.2 1.5 0.4   1 0 0.05")
    out.append("#material_num 3")
    for rgb in ("0.9 0.5 0.3", "0.3 0.7 0.9", "0.8 0.8 0.4"):
        out.append(f"#material 0 0 0  {rgb}  {rgb}  0 0 0 1  0 0 0  1  -1  !!")
    walls = [((0, -2, 0), (0, 1, 0)), ((0, 3, 0), (0, -1, 0)), ((-3, 0, 0), (1, 0, 0)),
             ((3, 0, 0), (-1, 0, 0)), ((0, 0, -4), (0, 0, 1)), ((0, 0, 3), (0, 0, -1)),
             ((0, -1.5, -1), (0.1, 1, 0.3))]
    for i, (p, n) in enumerate(walls):
        out.append(f"#shape_plane {i % 3}  {p[0]} {p[1]} {p[2]}  {n[0]} {n[1]} {n[2]}")
    write("planes.ray", out)
    # Polygons (NFF, the only format with them): convex hexagons and concave stars, rotated.
    for name, concave in (("hexagons.nff", False), ("stars.nff", True)):
        out = ["b 0.1 0.12 0.15", "v", "from 7.5 5.5 9.0", "at 0 0 0", "up 0 1 0", "angle 40",
               "hither 0.01", "resolution 512 512", "l 6 8 6", "l -6 7 4"]
        for i in range(N if not concave else N // 2):
            if i % 200 == 0:
                out.append(["f 0.9 0.5 0.3 0.8 0 1 0 1", "f 0.3 0.7 0.9 0.8 0 1 0 1"][(i // 200) % 2])
            r = rotation(rng)
            p = point(rng)
            size = rng.uniform(0.1, 0.35)
            k = 12 if concave else 6
            out.append(f"p {k}")
            for j in range(k):
                a = 2 * math.pi * j / k
                rad = size * (0.45 if concave and j % 2 else 1.0)
                v = (rad * math.cos(a), rad * math.sin(a), 0.0)
                w = [p[m] + sum(r[m][c] * v[c] for c in range(3)) for m in range(3)]
                out.append(f"{w[0]:.6f} {w[1]:.6f} {w[2]:.6f}")
        write(name, out)


if __name__ == "__main__":
    main()
