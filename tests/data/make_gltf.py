#!/usr/bin/env python3
"""Writes the small glTF test files in this folder (run from anywhere; standard library only).

hierarchy.gltf (buffer as a base64 data URI), hierarchy-external.gltf + hierarchy.bin, and
hierarchy.glb all hold the same scene, which tests/formats.rs checks:

- mesh 0 `tri`: primitive 0 is one triangle (0,0,0) (1,0,0) (0,1,0) with +z normals and u16
  indices, material 0; primitive 1 is the same vertices as LINES (pinhole warns and skips it);
- node 0 `root` translates by (10,0,0) and has child node 1 `spin`, which rotates 90 degrees about
  +y and scales by 2 (TRS), and has child node 2 `lift`, which translates by (0,1,0) (a matrix)
  and holds mesh 0: the triangle lands at (10,2,0) (10,2,-2) (10,4,0);
- node 3 `eye` at (0,0,10) holds camera 0 (perspective, yfov 0.8);
- node 4 `copy` instances mesh 0 again, translated by (-5,0,0) with a mirroring scale x -1.
"""
import base64
import json
import math
import os
import struct

HERE = os.path.dirname(os.path.abspath(__file__))

positions = [(0, 0, 0), (1, 0, 0), (0, 1, 0)]
normals = [(0, 0, 1)] * 3
indices = [0, 1, 2]
lines = [0, 1, 1, 2]

pos_bytes = b"".join(struct.pack("<3f", *p) for p in positions)  # 36
nrm_bytes = b"".join(struct.pack("<3f", *n) for n in normals)  # 36
idx_bytes = struct.pack("<3H", *indices) + b"\0\0"  # 6 + 2 padding
line_bytes = struct.pack("<4B", *lines)  # 4
blob = pos_bytes + nrm_bytes + idx_bytes + line_bytes  # 84
assert len(blob) == 84

s = math.sin(math.pi / 4)


def doc(buffer):
    return {
        "asset": {"version": "2.0", "generator": "pinhole tests/data/make_gltf.py"},
        "scene": 0,
        "scenes": [{"nodes": [0, 3, 4]}],
        "nodes": [
            {"name": "root", "translation": [10, 0, 0], "children": [1]},
            {"name": "spin", "rotation": [0, s, 0, s], "scale": [2, 2, 2], "children": [2]},
            {
                "name": "lift",
                "matrix": [1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 1, 0, 1],
                "mesh": 0,
            },
            {"name": "eye", "translation": [0, 0, 10], "camera": 0},
            {"name": "copy", "translation": [-5, 0, 0], "scale": [-1, 1, 1], "mesh": 0},
        ],
        "cameras": [
            {"type": "perspective", "perspective": {"yfov": 0.8, "znear": 0.1, "aspectRatio": 1.5}}
        ],
        "meshes": [
            {
                "name": "tri",
                "primitives": [
                    {"attributes": {"POSITION": 0, "NORMAL": 1}, "indices": 2, "material": 0},
                    {"attributes": {"POSITION": 0}, "indices": 3, "mode": 1},
                ],
            }
        ],
        "materials": [
            {"name": "red", "pbrMetallicRoughness": {"baseColorFactor": [0.8, 0.2, 0.1, 1.0]}}
        ],
        "accessors": [
            {"bufferView": 0, "componentType": 5126, "count": 3, "type": "VEC3",
             "min": [0, 0, 0], "max": [1, 1, 0]},
            {"bufferView": 1, "componentType": 5126, "count": 3, "type": "VEC3"},
            {"bufferView": 2, "componentType": 5123, "count": 3, "type": "SCALAR"},
            {"bufferView": 3, "componentType": 5121, "count": 4, "type": "SCALAR"},
        ],
        "bufferViews": [
            {"buffer": 0, "byteOffset": 0, "byteLength": 36},
            {"buffer": 0, "byteOffset": 36, "byteLength": 36},
            {"buffer": 0, "byteOffset": 72, "byteLength": 6},
            {"buffer": 0, "byteOffset": 80, "byteLength": 4},
        ],
        "buffers": [dict(byteLength=len(blob), **buffer)],
    }


def write(name, data):
    with open(os.path.join(HERE, name), "wb") as f:
        f.write(data)


def text(d):
    return (json.dumps(d, indent=1) + "\n").encode()


uri = "data:application/octet-stream;base64," + base64.b64encode(blob).decode()
write("hierarchy.gltf", text(doc({"uri": uri})))
write("hierarchy-external.gltf", text(doc({"uri": "hierarchy.bin"})))
write("hierarchy.bin", blob)

js = json.dumps(doc({}), separators=(",", ":")).encode()
js += b" " * (-len(js) % 4)
glb = struct.pack("<I4s", len(js), b"JSON") + js + struct.pack("<I4s", len(blob), b"BIN\0") + blob
write("hierarchy.glb", struct.pack("<4sII", b"glTF", 2, 12 + len(glb)) + glb)
