//! Inputs the fuzz targets (`fuzz/`) found to crash a reader, kept as literal test cases.
//!
//! Each test names the target and the artifact; the raw artifacts live in `tests/fuzz-regressions/`.
//! The property is the fuzz targets' own: a result, never a panic.

mod common;

use common::root;
use pinhole::scene::Scene;
use std::path::Path;

fn parse(name: &str, bytes: &[u8]) -> Result<Scene, String> {
    // A panic fails the test by itself; the Result is what the caller checks.
    Scene::from_bytes(Path::new(name), bytes).map_err(|e| e.to_string())
}

fn artifact(name: &str) -> Vec<u8> {
    std::fs::read(root().join("tests").join("fuzz-regressions").join(name)).unwrap()
}

/// gltf target, crash-c79244a4: a GLB whose one triangle repeats one vertex far from the origin
/// (x = 2.7e37). The framing camera's absolute 1e-6 radius floor vanished into the rounding of
/// the eye position, the eye landed on the point it looked at, and `framing_camera` panicked
/// ("framing camera is not degenerate"). The floor is now relative to the scene's position.
/// Since issue 12 that triangle, having no area, is dropped and the scene refused by name;
/// `speck_far_from_the_origin_in_every_format` keeps the framing case with a real triangle.
#[test]
fn gltf_speck_far_from_the_origin_is_framed() {
    let e = parse("fuzz.gltf", &artifact("gltf-crash-c79244a4.glb")).unwrap_err();
    assert!(e.contains("fuzz.gltf") && e.contains("degenerate"), "{e}");
}

/// The same failure through the text formats: any reader could hand `finish` such a speck.
#[test]
fn speck_far_from_the_origin_in_every_format() {
    let ply = "ply\nformat ascii 1.0\nelement vertex 3\nproperty double x\nproperty double y\nproperty double z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n1e12 0 1e12\n1.000000000001e12 0 1e12\n1e12 1 1e12\n3 0 1 2\n";
    // A triangle of size 1 at 1e12: far below the framing camera's relative floor (1e6).
    let obj = "v 1e12 0 1e12\nv 1.000000000001e12 0 1e12\nv 1e12 1 1e12\nf 1 2 3\n";
    for (name, text) in [("a.ply", ply), ("a.obj", obj)] {
        let s = parse(name, text.as_bytes()).unwrap_or_else(|e| panic!("{name}: {e}"));
        assert!(s.camera.eye.is_finite(), "{name}");
    }
}

/// Found while fixing the above: a transform can overflow what each number in the file kept
/// finite (here a group scale of 1e100 on a sphere of radius 1e300 gives radius inf), and the
/// framing camera then panicked on infinite bounds. Such scenes are now refused by name.
#[test]
fn coordinates_that_overflow_under_a_transform_are_refused() {
    let ray = "#material 0 0 0  0.1 0.1 0.1  0.5 0.5 0.5  0 0 0 1  0 0 0  1  -1 !!\n#group_begin 1e100 0 0 0  0 1e100 0 0  0 0 1e100 0  0 0 0 1\n#shape_sphere 0 0 0 0 1e300\n#group_end\n";
    let e = parse("a.ray", ray.as_bytes()).unwrap_err();
    assert!(
        e.contains("a.ray") && e.contains("beyond the f32 range"),
        "{e}"
    );
    let ply = "ply\nformat ascii 1.0\nelement vertex 3\nproperty double x\nproperty double y\nproperty double z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n-1e39 0 0\n1e39 0 0\n0 1e39 0\n3 0 1 2\n";
    let e = parse("a.ply", ply.as_bytes()).unwrap_err();
    assert!(
        e.contains("a.ply") && e.contains("beyond the f32 range"),
        "{e}"
    );
}
