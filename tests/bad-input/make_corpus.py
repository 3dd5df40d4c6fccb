#!/usr/bin/env python3
"""Writes the bad-input corpus in this folder and its MANIFEST.tsv (standard library only).

Every file here must make `pinhole info FILE` fail with exit code 1 and a message that names the
file, the location and the problem; tests/bad_input.rs checks that, and that each run stays
within a second and 100 MB. Files that only warn live in warn-only/ with their own manifest.

The manifest is tab-separated: file, location, problem.
- location is a substring of the message: `name.ply:7` (a line), `name.glb: byte 1234` (a byte),
  or `-` when the error is about the file as a whole (the message then starts `name: `);
- problem is a substring of the message that says what is wrong.

Add a file: write it (here, or by hand) and add its row; the test refuses files without a row.
Expected byte offsets below are computed from how each file is built, not copied from pinhole's
output, so the test checks the reader against an independent account.
"""
import base64
import gzip
import json
import os
import random
import struct

HERE = os.path.dirname(os.path.abspath(__file__))
ROWS = []
WARN_ROWS = []


def put(name, data, loc, problem, folder=None):
    if isinstance(data, str):
        data = data.encode()
    d = os.path.join(HERE, folder) if folder else HERE
    os.makedirs(d, exist_ok=True)
    with open(os.path.join(d, name), "wb") as f:
        f.write(data)
    (WARN_ROWS if folder else ROWS).append((name, loc, problem))


def warn_only(name, data, loc, problem):
    put(name, data, loc, problem, folder="warn-only")


def garbage(seed, n):
    r = random.Random(seed)
    return bytes(r.randrange(256) for _ in range(n))


def invalid_utf8_at(b):
    try:
        b.decode("utf-8")
    except UnicodeDecodeError as e:
        return e.start
    raise AssertionError("garbage happens to be UTF-8")


# ---------------------------------------------------------------- .ray
MAT = "#material 0 0 0  0.1 0.1 0.1  0.5 0.5 0.5  0 0 0 1  0 0 0  1  -1 !!\n"
put("ray-empty.ray", "", "-", "the file is empty")
put("ray-truncated.ray", MAT + "#shape_sphere 0  0 0", "ray-truncated.ray:2",
    "unexpected end of file: expected sphere centre")
put("ray-vertex-num-huge.ray", "#vertex_num 99999999999\n", "ray-vertex-num-huge.ray:1",
    "more than this file can hold")
put("ray-material-num-huge.ray", "// a comment\n#material_num 4000000000\n" + MAT,
    "ray-material-num-huge.ray:2", "more than this file can hold")
put("ray-index-out-of-range.ray",
    MAT + "#vertex_num 3\n#vertex 0 0 0 0 0 1 0 0\n#vertex 1 0 0 0 0 1 0 0\n"
    "#vertex 0 1 0 0 0 1 0 0\n#shape_triangle 0\n 0 1\n 3\n",
    "ray-index-out-of-range.ray:8", "vertex index 3 out of range")
put("ray-nan.ray", MAT + "#shape_sphere 0 0 0 0 nan\n", "ray-nan.ray:2", "not finite")
put("ray-inf.ray", MAT + "#vertex_num 1\n#vertex 0 inf 0 0 0 1 0 0\n", "ray-inf.ray:3",
    "not finite")
put("ray-missing-include.ray", "#ray_file_num 1\n#ray_file does-not-exist.ray\n",
    "ray-missing-include.ray:2", "no such file")
put("ray-cycle-a.ray", "#ray_file_num 1\n#ray_file ray-cycle-b.ray\n", "ray-cycle-b.ray:3",
    "include cycle: ray-cycle-a.ray -> ray-cycle-b.ray -> ray-cycle-a.ray")
put("ray-cycle-b.ray", "// b includes a, which includes b\n#ray_file_num 1\n#ray_file ray-cycle-a.ray\n",
    "ray-cycle-a.ray:2", "include cycle")
put("ray-unknown-directive.ray",
    MAT + "#frobnicate 1 2 3\n#shape_sphere 7 0 0 0 1\n",
    "ray-unknown-directive.ray:3", "material index 7 out of range")
put("ray-camera-eye-is-look-at.ray", "#camera 1 2 3  0 0 0  0 1 0  0.5\n" + MAT,
    "ray-camera-eye-is-look-at.ray:1", "view direction is zero")
put("ray-camera-up-parallel.ray", "#camera 0 0 5  0 0 -1  0 0 2  0.5\n" + MAT,
    "ray-camera-up-parallel.ray:1", "parallel to the view direction")
put("ray-camera-fov.ray", "#camera 0 0 5  0 0 -1  0 1 0  3.5\n" + MAT,
    "ray-camera-fov.ray:1", "field of view")
g = b"#camera 0 0 5 " + garbage(1, 300)
put("ray-binary-garbage.ray", g, "ray-binary-garbage.ray: byte %d" % invalid_utf8_at(g),
    "not a text file")
put("ray-transform-overflow.ray",
    MAT + "#group_begin 1e100 0 0 0  0 1e100 0 0  0 0 1e100 0  0 0 0 1\n#shape_sphere 0 0 0 0 1e300\n#group_end\n",
    "-", "the scene reaches coordinate inf (after its transforms), beyond the f32 range")
put("ray-group-end.ray", MAT + "#group_end\n", "ray-group-end.ray:2", "without a matching")
put("ray-group-unclosed.ray",
    MAT + "#group_begin 1 0 0 0 0 1 0 0 0 0 1 0 0 0 0 1\n#shape_sphere 0 0 0 0 1\n",
    "ray-group-unclosed.ray:2", "never closed")

# ---------------------------------------------------------------- OBJ
TRI = "v 0 0 0\nv 1 0 0\nv 0 1 0\n"
put("obj-empty.obj", "", "-", "no faces")
put("obj-index-out-of-range.obj", TRI + "f 1 2 4\n", "obj-index-out-of-range.obj:4",
    "index 4 out of range")
put("obj-nan.obj", "v 0 0 0\nv 1 NaN 0\nv 0 1 0\nf 1 2 3\n", "obj-nan.obj:2",
    "not a finite number")
put("obj-inf.obj", TRI + "vn 0 0 inf\nf 1//1 2//1 3//1\n", "obj-inf.obj:4",
    "not a finite number")
put("obj-truncated.obj", TRI + "f 1 2", "obj-truncated.obj:4", "needs at least 3")
put("obj-index-zero.obj", TRI + "f 0 1 2\n", "obj-index-zero.obj:4", "index 0")
put("obj-index-huge.obj", TRI + "f 1 2 99999999999999999999\n", "obj-index-huge.obj:4",
    "is not an index")
put("obj-unknown-directive.obj", TRI + "frobnicate 1 2\nf 1 2 -4\n",
    "obj-unknown-directive.obj:5", "relative index -4")
g = b"v 0 0 0\n" + garbage(2, 300)
put("obj-binary-garbage.obj", g, "obj-binary-garbage.obj: byte %d" % invalid_utf8_at(g),
    "not a text file")


# ---------------------------------------------------------------- PLY
def ply_header(fmt, nv, nf, vprops="property float x\nproperty float y\nproperty float z\n",
               flist="property list uchar int vertex_indices\n"):
    return ("ply\nformat %s 1.0\nelement vertex %s\n%selement face %s\n%send_header\n"
            % (fmt, nv, vprops, nf, flist))


SQUARE_V = "0 0 0\n1 0 0\n1 1 0\n0 1 0\n"
# Header lines: ply, format, element vertex (3), x y z (4-6), element face (7), list (8),
# end_header (9); data starts on line 10.
put("ply-empty.ply", "", "-", "the file is empty")
put("ply-huge-vertex-count.ply", ply_header("ascii", 4000000000, 1) + SQUARE_V + "4 0 1 2 3\n",
    "ply-huge-vertex-count.ply:3", "declares 4000000000 items, more than the")
put("ply-huge-face-count.ply", ply_header("ascii", 4, 18446744073709551615) + SQUARE_V,
    "ply-huge-face-count.ply:7", "more than the")
put("ply-count-overflow.ply", ply_header("ascii", 4, 99999999999999999999999) + SQUARE_V,
    "ply-count-overflow.ply:7", "is not a non-negative integer")
put("ply-index-out-of-range.ply", ply_header("ascii", 4, 2) + SQUARE_V + "3 0 1 2\n3 0 2 4\n",
    "ply-index-out-of-range.ply:15", "vertex index 4 is out of range")
put("ply-negative-index.ply", ply_header("ascii", 4, 1) + SQUARE_V + "3 0 -1 2\n",
    "ply-negative-index.ply:14", "vertex index -1 is out of range")
put("ply-nan.ply", ply_header("ascii", 4, 1) + "0 0 0\n1 0 0\n1 nan 0\n0 1 0\n4 0 1 2 3\n",
    "ply-nan.ply:12", "`y` is not a finite number")
put("ply-inf.ply", ply_header("ascii", 4, 1) + "0 0 0\n1 0 0\n1 1 0\n-inf 1 0\n4 0 1 2 3\n",
    "ply-inf.ply:13", "`x` is not a finite number")
put("ply-float-overflow.ply", ply_header("ascii", 4, 1) + "0 0 1e39\n1 0 0\n1 1 0\n0 1 0\n4 0 1 2 3\n",
    "ply-float-overflow.ply:10", "`z` is not a finite number")
put("ply-truncated.ply", ply_header("ascii", 4, 2) + SQUARE_V + "3 0 1 2\n",
    "ply-truncated.ply:14", "the file ends after 1 of the 2 `face` items")
put("ply-short-line.ply", ply_header("ascii", 4, 1) + "0 0 0\n1 0\n1 1 0\n0 1 0\n4 0 1 2 3\n",
    "ply-short-line.ply:11", "vertex 1: the line ends before property `z`")
put("ply-long-line.ply", ply_header("ascii", 4, 1) + SQUARE_V + "3 0 1 2 3\n",
    "ply-long-line.ply:14", "unexpected `3` after its last property")
put("ply-list-too-long.ply", ply_header("ascii", 4, 1) + SQUARE_V + "200 0 1 2 3\n",
    "ply-list-too-long.ply:14", "the line ends before property `vertex_indices`")
put("ply-face-too-small.ply", ply_header("ascii", 4, 1) + SQUARE_V + "2 0 1\n",
    "ply-face-too-small.ply:14", "has 2 vertices; a face needs at least 3")
put("ply-uchar-range.ply", ply_header("ascii", 4, 1) + SQUARE_V + "300 0 1 2\n",
    "ply-uchar-range.ply:14", "not inside the range of its type uchar")
put("ply-unknown-type.ply",
    ply_header("ascii", 4, 1, vprops="property float x\nproperty float128 y\nproperty float z\n")
    + SQUARE_V + "4 0 1 2 3\n", "ply-unknown-type.ply:5", "unknown property type `float128`")
put("ply-float-indices.ply",
    ply_header("ascii", 4, 1, flist="property list uchar float vertex_indices\n") + SQUARE_V
    + "4 0 1 2 3\n", "ply-float-indices.ply:7", "holds float, not integers")
put("ply-no-end-header.ply", "ply\nformat ascii 1.0\nelement vertex 4\nproperty float x\n",
    "ply-no-end-header.ply:4", "without an `end_header`")
put("ply-bad-format.ply", ply_header("binary_middle_endian", 4, 1) + SQUARE_V,
    "ply-bad-format.ply:2", "unknown PLY format `binary_middle_endian`")
put("ply-no-faces-element.ply",
    "ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\n"
    "property float z\nend_header\n0 0 0\n", "ply-no-faces-element.ply:7",
    "no `face` or `tristrips` element")
put("ply-no-y.ply", ply_header("ascii", 4, 1, vprops="property float x\nproperty float z\n")
    + SQUARE_V + "4 0 1 2 3\n", "ply-no-y.ply:3", "has no property `y`")
put("ply-no-properties.ply",
    "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\n"
    "property float z\nelement nothing 18446744073709551615\nend_header\n0 0 0\n1 0 0\n0 1 0\n",
    "ply-no-properties.ply:7", "declares 18446744073709551615 items but no properties")
g = garbage(3, 500)
put("ply-binary-garbage.ply", g, "ply-binary-garbage.ply:1", "not a PLY file")
put("ply-not-text-header.ply", b"ply\nformat ascii 1.0\ncomment \xff\xfe\n", "ply-not-text-header.ply:3",
    "not ASCII text")


def bin_ply(big, verts, faces, nf=None, list_type="uchar"):
    e = ">" if big else "<"
    fmt = "binary_big_endian" if big else "binary_little_endian"
    h = ply_header(fmt, len(verts), len(faces) if nf is None else nf,
                   flist="property list %s int vertex_indices\n" % list_type).encode()
    body = b"".join(struct.pack(e + "3f", *v) for v in verts)
    for f in faces:
        body += struct.pack(e + ("B" if list_type == "uchar" else "I"), len(f))
        body += struct.pack(e + "%di" % len(f), *f)
    return h, body


SQ = [(0, 0, 0), (1, 0, 0), (1, 1, 0), (0, 1, 0)]
h, b = bin_ply(False, SQ, [(0, 1, 2), (0, 2, 3)])
# Cut inside face 1's indices: its list length no longer fits in what is left.
put("ply-bin-truncated.ply", (h + b)[:len(h) + 48 + 13 + 1 + 2],
    "ply-bin-truncated.ply: byte %d" % (len(h) + 48 + 13),
    "face 1: list `vertex_indices` declares 3 items, more than the 2 bytes left in the file can hold (is it truncated?)")
h, b = bin_ply(True, SQ, [(0, 1, 2), (0, 2, 9)])
put("ply-bin-be-index-out-of-range.ply", h + b,
    "ply-bin-be-index-out-of-range.ply: byte %d" % (len(h) + 48 + 13 + 1 + 8),
    "face 1: vertex index 9 is out of range")
nan = [(0, 0, 0), (1, float("nan"), 0), (1, 1, 0), (0, 1, 0)]
h, b = bin_ply(False, nan, [(0, 1, 2, 3)])
put("ply-bin-nan.ply", h + b, "ply-bin-nan.ply: byte %d" % (len(h) + 12 + 4),
    "vertex 1: `y` is not a finite number")
inf = [(0, 0, 0), (1, 0, 0), (1, 1, float("inf")), (0, 1, 0)]
h, b = bin_ply(True, inf, [(0, 1, 2, 3)])
put("ply-bin-be-inf.ply", h + b, "ply-bin-be-inf.ply: byte %d" % (len(h) + 24 + 8),
    "vertex 2: `z` is not a finite number")
h, b = bin_ply(False, SQ, [(0, 1, 2)], list_type="uint")
b = b[:48] + struct.pack("<I", 4000000000) + b[52:]
put("ply-bin-huge-list.ply", h + b, "ply-bin-huge-list.ply: byte %d" % (len(h) + 48),
    "list `vertex_indices` declares 4000000000 items, more than the 12 bytes left")
h, b = bin_ply(True, SQ, [(0, 1, 2)], nf=1000000)
put("ply-bin-huge-face-count.ply", h + b, "ply-bin-huge-face-count.ply:7",
    "declares 1000000 items, more than the 61 bytes")

# gzip: positions inside are of the decompressed data, and the messages say so.
good = (ply_header("ascii", 4, 1) + SQUARE_V + "4 0 1 2 3\n").encode()
gz = gzip.compress(good, mtime=0)
put("ply-gz-truncated.ply.gz", gz[:len(gz) // 2], "ply-gz-truncated.ply.gz: byte %d" % (len(gz) // 2),
    "the gzip data ends early")
bad = bytearray(gz)
bad[3] = 0xE0  # reserved FLG bits set: not a valid gzip header
put("ply-gz-corrupt.ply.gz", bytes(bad), "ply-gz-corrupt.ply.gz: byte", "the gzip data is corrupt")
put("ply-gz-index-out-of-range.ply.gz",
    gzip.compress((ply_header("ascii", 4, 1) + SQUARE_V + "4 0 1 2 7\n").encode(), mtime=0),
    "ply-gz-index-out-of-range.ply.gz:14", "vertex index 7 is out of range (the file declares 4 vertices) (position in the decompressed data)")
put("ply-gz-huge-count.ply.gz",
    gzip.compress((ply_header("ascii", 4, 1) + SQUARE_V).encode().replace(b"face 1", b"face 77777777777"), mtime=0),
    "ply-gz-huge-count.ply.gz:7", "declares 77777777777 items")
put("ply-gz-binary-garbage.ply.gz", gzip.compress(garbage(4, 300), mtime=0),
    "ply-gz-binary-garbage.ply.gz:1", "not a PLY file")


# ---------------------------------------------------------------- glTF / GLB
POS = struct.pack("<9f", 0, 0, 0, 1, 0, 0, 0, 1, 0)


def gltf_doc(blob_len, uri=None, indices=True, count=3, extra=None):
    d = {
        "asset": {"version": "2.0"},
        "scene": 0,
        "scenes": [{"nodes": [0]}],
        "nodes": [{"mesh": 0}],
        "meshes": [{"name": "tri", "primitives": [{"attributes": {"POSITION": 0}}]}],
        "accessors": [{"bufferView": 0, "componentType": 5126, "count": count, "type": "VEC3"}],
        "bufferViews": [{"buffer": 0, "byteOffset": 0, "byteLength": 36}],
        "buffers": [{"byteLength": blob_len}],
    }
    if uri is not None:
        d["buffers"][0]["uri"] = uri
    if indices:
        d["meshes"][0]["primitives"][0]["indices"] = 1
        d["accessors"].append({"bufferView": 1, "componentType": 5123, "count": 3, "type": "SCALAR"})
        d["bufferViews"].append({"buffer": 0, "byteOffset": 36, "byteLength": 6})
    for k, v in (extra or {}).items():
        d[k] = v
    return d


def data_uri(b):
    return "data:application/octet-stream;base64," + base64.b64encode(b).decode()


def text(d):
    return json.dumps(d, indent=1) + "\n"


IDX = struct.pack("<3H", 0, 1, 2) + b"\0\0"
put("gltf-empty.gltf", "", "-", "the file is empty")
t = text(gltf_doc(44, data_uri(POS + IDX)))
put("gltf-truncated.gltf", t[:len(t) // 2], "gltf-truncated.gltf:%d" % (t[:len(t) // 2].count("\n") + 1),
    "the JSON ends early")
lines = t.split("\n")
lines[4] = lines[4] + " oops"
put("gltf-syntax.gltf", "\n".join(lines), "gltf-syntax.gltf:5", "JSON: ")
d = gltf_doc(44, data_uri(POS + struct.pack("<3H", 0, 1, 7) + b"\0\0"))
put("gltf-index-out-of-range.gltf", text(d), "-",
    "indices (accessors[1]) element 2 is 7, out of range for 3 vertices (byte 40 of a data URI buffer)")
d = gltf_doc(44, data_uri(struct.pack("<9f", 0, 0, 0, 1, float("nan"), 0, 0, 1, 0) + IDX))
put("gltf-nan.gltf", text(d), "-", "POSITION (accessors[0]) element 1 has a component that is not a finite number")
put("gltf-missing-bin.gltf", text(gltf_doc(44, "no%20such.bin")), "-", "buffers[0]: `no such.bin`")
# Outside the scene's folder, so refused before it is opened (with --allow-outside-includes the
# regular-file check refuses it; tests/cli.rs covers that).
put("gltf-device-bin.gltf", text(gltf_doc(44, "../../../../../../../../dev/zero")),
    "gltf-device-bin.gltf:60", "outside the scene's folder")
put("gltf-uri-scheme.gltf", text(gltf_doc(44, "https://example.com/a.bin")), "-",
    "has a scheme; pinhole reads relative paths and data URIs only")
put("gltf-bad-percent.gltf", text(gltf_doc(44, "%ff%fe.bin")), "-", "does not decode to UTF-8")
put("gltf-bad-base64.gltf", text(gltf_doc(44, "data:application/octet-stream;base64,AAA*AAAA")), "-",
    "not valid base64")
put("gltf-short-buffer.gltf", text(gltf_doc(4400, data_uri(POS + IDX))), "-",
    "declares byteLength 4400 but holds only 44 bytes")
put("gltf-huge-count.gltf", text(gltf_doc(44, data_uri(POS + IDX), indices=False, count=4000000000)), "-",
    "declares 4000000000 elements, more than bufferViews[0]")
d = gltf_doc(44, data_uri(POS + IDX))
d["meshes"][0]["primitives"][0]["attributes"]["POSITION"] = 99
put("gltf-bad-reference.gltf", text(d), "-",
    "meshes[0].primitives[0]: attribute accessor 99 is out of bounds (the file has 2 accessors)")
d = gltf_doc(44, data_uri(POS + IDX))
d["meshes"][0]["primitives"][0]["material"] = 5
put("gltf-bad-material.gltf", text(d), "-", "meshes[0].primitives[0].material: index out of bounds")
d = gltf_doc(44, data_uri(POS + IDX))
d["nodes"] = [{"children": [1]}, {"children": [0], "mesh": 0}]
put("gltf-node-cycle.gltf", text(d), "-", "is reached twice: the node hierarchy must be a tree")
d = gltf_doc(44, data_uri(POS + IDX))
d["scenes"] = [{"nodes": [0, 1]}]
d["nodes"].append({"camera": 0, "matrix": [1, 0, 0, 0, 0, 0, 1, 0, 0, 0, -1, 0, 0, 0, 5, 1]})
d["cameras"] = [{"type": "perspective", "perspective": {"yfov": 0.7, "znear": 0.1}}]
put("gltf-camera-up-parallel.gltf", text(d), "-",
    "cameras[0], placed by nodes[1]: camera up vector is zero or parallel to the view direction")
d = gltf_doc(44, data_uri(POS + IDX))
d["extensionsRequired"] = ["KHR_draco_mesh_compression"]
d["extensionsUsed"] = ["KHR_draco_mesh_compression"]
put("gltf-requires-draco.gltf", text(d), "-", "requires extension `KHR_draco_mesh_compression`")
d = gltf_doc(44, data_uri(POS + IDX))
d["meshes"][0]["primitives"][0]["mode"] = 1
put("gltf-only-lines.gltf", text(d), "-", "the scene has no shapes to render")
d = gltf_doc(44, data_uri(POS + IDX))
d["nodes"][0]["matrix"] = [1, 0, 0, 0.5, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1]
put("gltf-projective.gltf", text(d), "-", "nodes[0] has a projective matrix")
# Amplification: one index accessor of 2,000 triangles, reused by 200 primitives of one mesh, or
# one mesh placed by 300 nodes; either expands past 16 triangles per byte of input.
tris = 2000
amp_idx = struct.pack("<%dB" % (3 * tris), *([0, 1, 2] * tris))
amp = POS + amp_idx
d = gltf_doc(len(amp), data_uri(amp), indices=False)
d["accessors"].append({"bufferView": 1, "componentType": 5121, "count": 3 * tris, "type": "SCALAR"})
d["bufferViews"].append({"buffer": 0, "byteOffset": 36, "byteLength": 3 * tris})
d["meshes"][0]["primitives"] = [{"attributes": {"POSITION": 0}, "indices": 1}] * 200
put("gltf-primitive-amplification.gltf", json.dumps(d), "-",
    "the scene expands to more triangles than pinhole accepts from a file this size (16 per byte of input")
d = gltf_doc(len(amp), data_uri(amp), indices=False)
d["accessors"].append({"bufferView": 1, "componentType": 5121, "count": 3 * tris, "type": "SCALAR"})
d["bufferViews"].append({"buffer": 0, "byteOffset": 36, "byteLength": 3 * tris})
d["meshes"][0]["primitives"][0]["indices"] = 1
d["nodes"] = [{"mesh": 0}] * 300
d["scenes"] = [{"nodes": list(range(300))}]
put("gltf-instance-amplification.gltf", json.dumps(d), "-",
    "the scene expands to more triangles than pinhole accepts from a file this size")
g = b"{" + garbage(5, 200)
put("gltf-binary-garbage.gltf", g, "gltf-binary-garbage.gltf:1", "JSON: ")


def glb(doc, blob, version=2, length_delta=0, first_chunk=b"JSON"):
    js = json.dumps(doc, separators=(",", ":")).encode()
    js += b" " * (-len(js) % 4)
    blob += b"\0" * (-len(blob) % 4)
    body = struct.pack("<I4s", len(js), first_chunk) + js + struct.pack("<I4s", len(blob), b"BIN\0") + blob
    return struct.pack("<4sII", b"glTF", version, 12 + len(body) + length_delta) + body, 20 + len(js) + 8


good_glb, bin_at = glb(gltf_doc(44), POS + IDX)
put("glb-truncated.glb", good_glb[:len(good_glb) - 10], "glb-truncated.glb: byte 8",
    "declares %d bytes but the file has %d" % (len(good_glb), len(good_glb) - 10))
put("glb-short-header.glb", b"glTF\x02\x00", "glb-short-header.glb: byte 6", "the GLB header is truncated")
put("glb-version-1.glb", glb(gltf_doc(44), POS + IDX, version=1)[0], "glb-version-1.glb: byte 4",
    "GLB container version 1")
put("glb-first-chunk-bin.glb", glb(gltf_doc(44), POS + IDX, first_chunk=b"BIN\0")[0],
    "glb-first-chunk-bin.glb: byte 16", "the first GLB chunk must be JSON")
f, at = glb(gltf_doc(44), POS + struct.pack("<3H", 0, 8, 2) + b"\0\0")
put("glb-index-out-of-range.glb", f, "glb-index-out-of-range.glb: byte %d" % (at + 36 + 2),
    "element 1 is 8, out of range for 3 vertices")
f, at = glb(gltf_doc(44), struct.pack("<9f", 0, 0, 0, 1, 0, 0, 0, float("-inf"), 0) + IDX)
put("glb-inf.glb", f, "glb-inf.glb: byte %d" % (at + 24), "element 2 has a component that is not a finite number")
chunk = bytearray(good_glb)
struct.pack_into("<I", chunk, 12, 0xFFFFFFF0)
put("glb-huge-chunk.glb", bytes(chunk), "glb-huge-chunk.glb: byte 12", "a GLB chunk declares 4294967280 bytes")
js = b'{"asset":{"version":"2.0"},\n"meshes":[{"primitives":[{"attributes":{"POSITION":0}}]}]'
js += b" " * (-len(js) % 4)
f = struct.pack("<4sII", b"glTF", 2, 20 + len(js)) + struct.pack("<I4s", len(js), b"JSON") + js
put("glb-json-truncated.glb", f, "glb-json-truncated.glb: byte", "the JSON ends early")
put("glb-binary-garbage.glb", b"glTF" + garbage(6, 200), "glb-binary-garbage.glb: byte 4",
    "GLB container version")
js = json.dumps(gltf_doc(44), separators=(",", ":")).encode()
js += b" " * (-len(js) % 4)
f = struct.pack("<4sII", b"glTF", 2, 20 + len(js)) + struct.pack("<I4s", len(js), b"JSON") + js
put("glb-no-bin.glb", f, "-", "buffers[0]: has no uri and the file has no GLB binary chunk")

# ---------------------------------------------------------------- NFF
VIEW = "v\nfrom 0 0 5\nat 0 0 0\nup 0 1 0\nangle 40\nhither 0.01\nresolution 64 64\n"
put("nff-empty.nff", "", "-", "the scene has no shapes to render")
put("nff-only-comments.nff", "# nothing but a comment\n", "-", "the scene has no shapes to render")
put("nff-truncated-sphere.nff", VIEW + "s 0 0 0", "nff-truncated-sphere.nff:8",
    "unexpected end of file: expected sphere radius")
put("nff-nan.nff", VIEW + "s 0 0 nan 1\n", "nff-nan.nff:8", "sphere centre is not finite")
put("nff-inf.nff", VIEW + "c 0 0 0 1  0 0 inf 1\n", "nff-inf.nff:8", "cone apex is not finite")
put("nff-word-for-number.nff", VIEW + "s 0 zero 0 1\n", "nff-word-for-number.nff:8",
    "expected sphere centre (a number), found `zero`")
put("nff-polygon-count-huge.nff", VIEW + "p 4000000000\n0 0 0\n", "nff-polygon-count-huge.nff:8",
    "more than this file can hold")
put("nff-polygon-count-negative.nff", VIEW + "p -3\n0 0 0\n", "nff-polygon-count-negative.nff:8",
    "polygon vertex count is negative")
put("nff-polygon-truncated.nff", VIEW + "p 4\n0 0 0\n1 0 0\n1 1 0\n", "nff-polygon-truncated.nff:11",
    "unexpected end of file: expected polygon vertex")
put("nff-polygon-not-planar.nff", VIEW + "p 4\n0 0 0\n1 0 0\n1 1 1\n0 1 0\n",
    "nff-polygon-not-planar.nff:8", "polygon is not planar")
put("nff-polygon-collinear.nff", VIEW + "p 4\n0 0 0\n1 0 0\n2 0 0\n3 0 0\n",
    "nff-polygon-collinear.nff:8", "are degenerate (zero area")
put("nff-patch-missing-normals.nff", VIEW + "pp 3\n0 0 0 0 0 1\n1 0 0 0 0 1\n0 1 0\n",
    "nff-patch-missing-normals.nff:11", "unexpected end of file: expected polygon vertex normal")
put("nff-cone-ends-coincide.nff", VIEW + "c 1 2 3 0.5  1 2 3 0.5\n", "nff-cone-ends-coincide.nff:8",
    "cone/cylinder base and apex coincide")
put("nff-cone-zero-radii.nff", VIEW + "c 0 0 0 0  0 1 0 0\n", "nff-cone-zero-radii.nff:8",
    "cone/cylinder has two zero radii")
put("nff-sphere-zero-radius.nff", VIEW + "zz an unknown entity\ns 0 0 0 0\n", "nff-sphere-zero-radius.nff:9",
    "sphere radius is zero")
put("nff-camera-eye-is-at.nff", "v\nfrom 1 2 3\nat 1 2 3\nup 0 1 0\nangle 40\ns 0 0 0 1\n",
    "nff-camera-eye-is-at.nff:1", "view direction is zero")
put("nff-camera-up-parallel.nff", "v\nfrom 0 0 5\nat 0 0 0\nup 0 0 1\nangle 40\ns 0 0 0 1\n",
    "nff-camera-up-parallel.nff:1", "parallel to the view direction")
put("nff-camera-angle-180.nff", "v\nfrom 0 0 5\nat 0 0 0\nup 0 1 0\nangle 180\ns 0 0 0 1\n",
    "nff-camera-angle-180.nff:1", "field of view")
put("nff-camera-no-up.nff", "v\nfrom 0 0 5\nat 0 0 0\nangle 40\ns 0 0 0 1\n",
    "nff-camera-no-up.nff:1", "view `v` lacks `up`")
put("nff-zero-resolution.nff", "v\nfrom 0 0 5\nat 0 0 0\nup 0 1 0\nangle 40\nresolution 0 64\ns 0 0 0 1\n",
    "nff-zero-resolution.nff:6", "resolution has a zero side")
put("nff-negative-hither.nff", "v\nfrom 0 0 5\nat 0 0 0\nup 0 1 0\nangle 40\nhither -2\ns 0 0 0 1\n",
    "nff-negative-hither.nff:6", "hither distance -2 is negative")
g = garbage(5, 300)
put("nff-binary-garbage.nff", g, "nff-binary-garbage.nff: byte %d" % invalid_utf8_at(g), "not a text file")

# ---------------------------------------------------------------- warnings only
warn_only("unknown-directive.ray", MAT + "#frobnicate 1 2 3\n#shape_sphere 0 0 0 0 1\n",
          "unknown-directive.ray:2", "unknown directive `#frobnicate` skipped")
warn_only("unknown-directive.obj", TRI + "frobnicate 1 2\nf 1 2 3\n",
          "unknown-directive.obj:4", "`frobnicate` (an unknown directive) is not supported")
warn_only("extra-properties.ply",
          ply_header("ascii", 4, 1, vprops="property float x\nproperty float y\nproperty float z\n"
                     "property uchar red\n") + "0 0 0 1\n1 0 0 2\n1 1 0 3\n0 1 0 4\n4 0 1 2 3\n",
          "extra-properties.ply:3", "element `vertex`: property `red` is ignored")
warn_only("trailing-data.ply", bin_ply(False, SQ, [(0, 1, 2)])[0] + bin_ply(False, SQ, [(0, 1, 2)])[1] + b"junk",
          "trailing-data.ply: byte", "4 byte(s) after the last element are ignored")
d = gltf_doc(44, data_uri(POS + IDX))
d["meshes"][0]["primitives"].append({"attributes": {"POSITION": 0}, "mode": 0})
warn_only("points-primitive.gltf", text(d), "-",
          "meshes[0].primitives[1] (mesh `tri`): mode Points is not supported (only triangles); skipped")
d = gltf_doc(44, data_uri(POS + IDX))
d["scenes"] = [{"nodes": [0, 1]}]
d["nodes"].append({"camera": 0, "translation": [0, 0, 5]})
d["cameras"] = [{"type": "orthographic", "orthographic": {"xmag": 1, "ymag": 1, "znear": 0.1, "zfar": 10}}]
warn_only("orthographic.gltf", text(d), "-", "cameras[0] is orthographic")


def write_manifest(path, rows, header):
    with open(path, "w") as f:
        f.write(header)
        for r in rows:
            assert all("\t" not in c and "\n" not in c for c in r), r
            f.write("\t".join(r) + "\n")


write_manifest(os.path.join(HERE, "MANIFEST.tsv"), ROWS,
               "# file\tlocation (- = the file as a whole)\tproblem\n")
write_manifest(os.path.join(HERE, "warn-only", "MANIFEST.tsv"), WARN_ROWS,
               "# file\tlocation of the warning (- = the file as a whole)\twarning\n")
print("%d bad files, %d warning-only files" % (len(ROWS), len(WARN_ROWS)))
