//! PLY and glTF readers: the Stanford dragon at every resolution, one mesh in every PLY encoding,
//! and a glTF node hierarchy in all three glTF containers.

mod common;

use common::*;
use glam::DVec3;
use pinhole::render::RenderOptions;
use pinhole::scene::{Geometry, Kind, Scene};
use std::io::Write;
use std::path::Path;
use std::time::Instant;

const DRAGON: &str = "scenes/meshes/dragon";

fn triangles(s: &Scene) -> usize {
    s.kind_counts()
        .iter()
        .find(|(k, _)| *k == Kind::Triangle)
        .map_or(0, |(_, n)| *n)
}

#[test]
fn dragon_decimations_load_with_their_triangle_counts() {
    for (name, tris) in [
        ("dragon_vrip_res4.ply.gz", 11_102),
        ("dragon_vrip_res3.ply.gz", 47_794),
        ("dragon_vrip_res2.ply.gz", 202_520),
    ] {
        let Some(p) = shared(&format!("{DRAGON}/{name}")) else {
            return;
        };
        let t = Instant::now();
        let s = load(&p);
        eprintln!("{name}: {} triangles in {:?}", triangles(&s), t.elapsed());
        assert_eq!(triangles(&s), tris, "{name}");
        assert!(s.warnings.is_empty(), "{name}: {:?}", s.warnings);
    }
}

#[test]
fn full_dragon_from_its_three_parts() {
    let mut gz = Vec::new();
    for k in 0..3 {
        let Some(p) = shared(&format!("{DRAGON}/dragon_vrip.ply.gz.part{k}")) else {
            return;
        };
        gz.extend(std::fs::read(p).unwrap());
    }
    let t = Instant::now();
    let s =
        Scene::from_bytes(Path::new("dragon_vrip.ply.gz"), &gz).unwrap_or_else(|e| panic!("{e}"));
    eprintln!(
        "dragon_vrip.ply.gz: {} triangles in {:?}",
        triangles(&s),
        t.elapsed()
    );
    // 871,414 faces, of which 108 have no area (repeated or collinear corners): dropped, and
    // reported in one warning.
    assert_eq!(triangles(&s), 871_306);
    assert!(
        s.warnings
            .iter()
            .any(|w| w.message.starts_with("108 degenerate triangles")),
        "{:?}",
        s.warnings
    );
    // The dragon is about 0.2 units long (metres in the scanner's frame).
    let d = s.bounds().diagonal();
    assert!(d.x > 0.15 && d.x < 0.25, "{d}");
}

#[test]
fn dragon_res4_agrees_with_the_gpu() {
    let Some(p) = shared(&format!("{DRAGON}/dragon_vrip_res4.ply.gz")) else {
        return;
    };
    // 502 of the decimated dragon's faces repeat another face's three vertices (its README
    // calls the decimation crude). Where two coincide, which one a ray reports is up to rounding;
    // the comparison counts those pixels as ties, not as disagreement.
    let scene = load(&p);
    let opts = RenderOptions {
        width: 320,
        height: 240,
        ..Default::default()
    };
    let a = gpu_vs_cpu(&scene, &opts);
    assert_agrees("dragon_vrip_res4", &a, 0.9999, 1e-6);
}

/// A small mesh with normals, a quad and a pentagon, and properties pinhole ignores.
struct Mesh {
    v: Vec<([f32; 3], [f32; 3])>,
    f: Vec<Vec<u32>>,
}

fn mesh() -> Mesh {
    let mut v = Vec::new();
    for i in 0..6 {
        let a = i as f32 * 0.9;
        let p = [
            a.cos() * 1.7,
            a.sin() * 0.3 + 0.1 * i as f32,
            0.37 * i as f32 - 1.0,
        ];
        let n = [a.cos(), 0.25, a.sin()];
        v.push((p, n));
    }
    let f = vec![
        vec![0, 1, 2],
        vec![0, 2, 3, 4],
        vec![5, 4, 3, 2, 1],
        vec![1, 3, 5],
    ];
    Mesh { v, f }
}

fn ply_header(format: &str, m: &Mesh) -> String {
    format!(
        "ply\nformat {format} 1.0\ncomment written by tests/formats.rs\nelement vertex {}\nproperty float x\nproperty float y\nproperty float z\nproperty float nx\nproperty float ny\nproperty float nz\nproperty uchar confidence\nelement face {}\nproperty list uchar int vertex_indices\nproperty int flags\nelement edge 1\nproperty int vertex1\nproperty int vertex2\nend_header\n",
        m.v.len(),
        m.f.len()
    )
}

fn ascii_ply(m: &Mesh) -> Vec<u8> {
    let mut s = ply_header("ascii", m);
    for (p, n) in &m.v {
        // `{}` prints the shortest text that reads back as the same f32.
        s += &format!("{} {} {} {} {} {} 7\n", p[0], p[1], p[2], n[0], n[1], n[2]);
    }
    for f in &m.f {
        s += &f.len().to_string();
        for i in f {
            s += &format!(" {i}");
        }
        s += " 0\n";
    }
    s += "0 1\n";
    s.into_bytes()
}

fn binary_ply(m: &Mesh, big: bool) -> Vec<u8> {
    let format = if big {
        "binary_big_endian"
    } else {
        "binary_little_endian"
    };
    let mut b = ply_header(format, m).into_bytes();
    let f32b = |x: f32| {
        if big {
            x.to_be_bytes()
        } else {
            x.to_le_bytes()
        }
    };
    let i32b = |x: i32| {
        if big {
            x.to_be_bytes()
        } else {
            x.to_le_bytes()
        }
    };
    for (p, n) in &m.v {
        for x in p.iter().chain(n) {
            b.extend(f32b(*x));
        }
        b.push(7);
    }
    for f in &m.f {
        b.push(f.len() as u8);
        for &i in f {
            b.extend(i32b(i as i32));
        }
        b.extend(i32b(0));
    }
    b.extend(i32b(0));
    b.extend(i32b(1));
    b
}

fn gzip(data: &[u8]) -> Vec<u8> {
    let mut e = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::default());
    e.write_all(data).unwrap();
    e.finish().unwrap()
}

fn from_bytes(name: &str, bytes: &[u8]) -> Scene {
    Scene::from_bytes(Path::new(name), bytes).unwrap_or_else(|e| panic!("{e}"))
}

#[test]
fn ply_encodings_of_one_mesh_give_identical_scenes() {
    let m = mesh();
    let ascii = from_bytes("m.ply", &ascii_ply(&m));
    // 1 + 2 + 3 + 1 triangles from the fan split.
    assert_eq!(ascii.shapes.len(), 7);
    let Geometry::Triangle { p, n: Some(n) } = &ascii.shapes[3].geometry else {
        panic!("{:?}", ascii.shapes[3])
    };
    // The pentagon's first fan triangle: 5 4 3.
    assert_eq!(p[0], DVec3::from_array(m.v[5].0.map(f64::from)));
    assert_eq!(p[2], DVec3::from_array(m.v[3].0.map(f64::from)));
    assert!(
        (n[1].length() - 1.0).abs() < 1e-12,
        "normals are normalised"
    );
    let w: Vec<String> = ascii.warnings.iter().map(|w| w.to_string()).collect();
    assert!(
        w.iter()
            .any(|w| w.contains("m.ply:4") && w.contains("`confidence`")),
        "{w:?}"
    );
    assert!(
        w.iter()
            .any(|w| w.contains("m.ply:15") && w.contains("`edge`")),
        "{w:?}"
    );

    for (name, bytes) in [
        ("binary little-endian", binary_ply(&m, false)),
        ("binary big-endian", binary_ply(&m, true)),
        ("gzipped ascii", gzip(&ascii_ply(&m))),
        ("gzipped big-endian", gzip(&binary_ply(&m, true))),
    ] {
        let s = from_bytes("m.ply", &bytes);
        assert_eq!(s.shapes, ascii.shapes, "{name}");
        assert_eq!(s.materials, ascii.materials, "{name}");
        assert_eq!(s.camera, ascii.camera, "{name}");
        assert_eq!(s.warnings.len(), ascii.warnings.len(), "{name}");
    }
    // A .ply.gz name and a gzipped file under a plain .ply name both inflate.
    let gz = gzip(&binary_ply(&m, false));
    assert_eq!(from_bytes("m.ply.gz", &gz).shapes, ascii.shapes);
    assert_eq!(from_bytes("M.PLY.GZ", &gz).shapes, ascii.shapes);
}

#[test]
fn ply_errors_in_gzip_say_positions_are_decompressed() {
    let m = mesh();
    let bad = String::from_utf8(ascii_ply(&m))
        .unwrap()
        .replacen("7\n", "7 8\n", 1);
    let e = Scene::from_bytes(Path::new("m.ply.gz"), &gzip(bad.as_bytes()))
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("m.ply.gz:19") && e.contains("decompressed") && e.contains("`8`"),
        "{e}"
    );
}

fn data(name: &str) -> std::path::PathBuf {
    root().join("tests").join("data").join(name)
}

fn close(a: DVec3, b: DVec3) -> bool {
    (a - b).length() < 1e-6
}

#[test]
fn gltf_hierarchy_lands_where_its_transforms_say() {
    let s = load(&data("hierarchy.gltf"));
    assert_eq!(s.shapes.len(), 2, "two instances of one triangle");
    let Geometry::Triangle { p, n: Some(n) } = &s.shapes[0].geometry else {
        panic!("{:?}", s.shapes[0])
    };
    // T(10,0,0) · R_y(90°) · S(2) · T(0,1,0) applied to (0,0,0) (1,0,0) (0,1,0).
    for (got, want) in p.iter().zip([
        DVec3::new(10.0, 2.0, 0.0),
        DVec3::new(10.0, 2.0, -2.0),
        DVec3::new(10.0, 4.0, 0.0),
    ]) {
        assert!(close(*got, want), "{got} != {want}");
    }
    // The +z normal turns with the rotation to +x.
    assert!(close(n[0], DVec3::X), "{}", n[0]);

    // The mirrored copy (scale x -1 at (-5,0,0)) keeps its winding counter-clockwise: glTF flips
    // the order under a negative determinant, so corners 1 and 2 trade places.
    let Geometry::Triangle { p, .. } = &s.shapes[1].geometry else {
        panic!()
    };
    assert!(close(p[0], DVec3::new(-5.0, 0.0, 0.0)), "{}", p[0]);
    assert!(close(p[1], DVec3::new(-5.0, 1.0, 0.0)), "{}", p[1]);
    assert!(close(p[2], DVec3::new(-6.0, 0.0, 0.0)), "{}", p[2]);

    // Camera from node 3.
    assert!(s.camera_from_file);
    assert!(close(s.camera.eye, DVec3::new(0.0, 0.0, 10.0)));
    assert!(close(s.camera.towards, DVec3::NEG_Z));
    assert!(close(s.camera.up, DVec3::Y));
    assert!((s.camera.fov_y - 0.8).abs() < 1e-6);

    // Material 0 is the base colour; the LINES primitive is reported by mesh name.
    let m = &s.materials[s.shapes[0].material as usize];
    assert!(close(m.diffuse, DVec3::new(0.8, 0.2, 0.1)) && m.ambient == m.diffuse);
    assert!(
        s.warnings
            .iter()
            .any(|w| w.message.contains("mesh `tri`") && w.message.contains("Lines")),
        "{:?}",
        s.warnings
    );
}

#[test]
fn gltf_containers_agree() {
    let a = load(&data("hierarchy.gltf"));
    for name in ["hierarchy-external.gltf", "hierarchy.glb"] {
        let b = load(&data(name));
        assert_eq!(a.shapes, b.shapes, "{name}");
        assert_eq!(a.camera, b.camera, "{name}");
        assert_eq!(a.materials, b.materials, "{name}");
    }
}

#[test]
fn gltf_errors_inside_a_glb_name_the_byte() {
    let mut glb = std::fs::read(data("hierarchy.glb")).unwrap();
    // Index 2 of the triangle (a u16 at BIN offset 76) becomes 9: out of range for 3 vertices.
    let json_len = u32::from_le_bytes(glb[12..16].try_into().unwrap()) as usize;
    let at = 20 + json_len + 8 + 72 + 4;
    glb[at] = 9;
    let e = Scene::from_bytes(Path::new("h.glb"), &glb)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains(&format!("h.glb: byte {at}")) && e.contains("is 9, out of range"),
        "{e}"
    );
}

#[test]
fn gltf_scene_agrees_with_the_gpu() {
    let scene = load(&data("hierarchy.glb"));
    let opts = RenderOptions {
        width: 160,
        height: 120,
        ..Default::default()
    };
    let a = gpu_vs_cpu(&scene, &opts);
    assert_agrees("hierarchy.glb", &a, 0.9999, 1e-6);
}

/// gltf-json 1.4.1's validation indexes `accessors` with a POSITION index before checking it
/// (found by the bad-input corpus, `gltf-bad-reference.gltf`): pinhole checks first, so this is an
/// error naming the primitive, not a panic.
#[test]
fn gltf_position_index_out_of_bounds_is_an_error() {
    let json =
        r#"{"asset":{"version":"2.0"},"meshes":[{"primitives":[{"attributes":{"POSITION":7}}]}]}"#;
    let e = Scene::from_bytes(Path::new("a.gltf"), json.as_bytes())
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("a.gltf") && e.contains("meshes[0].primitives[0]: attribute accessor 7"),
        "{e}"
    );
}

/// Text formats record the file and line of each primitive (the viewer's pick shows them);
/// binary ones have no lines to give.
#[test]
fn text_formats_record_where_each_primitive_is_defined() {
    let lines = |s: &Scene| -> Vec<Option<u32>> {
        s.shapes
            .iter()
            .map(|p| p.source.as_ref().map(|s| s.line))
            .collect()
    };
    // OBJ: the face's line, for each triangle of a fan.
    let obj = from_bytes(
        "quad.obj",
        b"v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\n# a comment\nf 1 2 3 4\nf 1 2 3\n",
    );
    assert_eq!(lines(&obj), [Some(6), Some(6), Some(7)]);
    let src = obj.shapes[0].source.as_ref().unwrap();
    assert_eq!(src.to_string(), "quad.obj:6");
    // NFF: the primitive statement's line.
    let nff = from_bytes(
        "two.nff",
        b"b 0 0 0\nf 1 1 1 1 0 0 0 1\ns 0 0 0 1\n\ns 3 0 0 1\n",
    );
    assert_eq!(lines(&nff), [Some(3), Some(5)]);
    // .ray: the `#shape_*` statement's line.
    let ray = from_bytes(
        "one.ray",
        b"#material_num 1\n#material 0 0 0  0.9 0.5 0.3  0.9 0.5 0.3  0 0 0 1  0 0 0  1  -1  !!\n#shape_sphere 0 0 0 0 1\n",
    );
    assert_eq!(lines(&ray), [Some(3)]);
    // Binary PLY: none.
    let ply = from_bytes("mesh.ply", &binary_ply(&mesh(), false));
    assert!(ply.shapes.iter().all(|s| s.source.is_none()));
}
