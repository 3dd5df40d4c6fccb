//! Includes stay inside the top scene file's folder (issue 12): `#ray_file`, OBJ `mtllib` and
//! glTF buffer URIs (relative, absolute, `file://`, through a symlink) that lead out of it are
//! refused with the include and its line, unless `--allow-outside-includes` is given.

#![cfg(unix)]

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

fn dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("pinhole-includes-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(d.join("scene")).unwrap();
    d
}

/// `pinhole info FILE [--allow-outside-includes]`: exit code and stderr.
fn info(file: &Path, allow: bool) -> (Option<i32>, String) {
    let mut c = Command::new(env!("CARGO_BIN_EXE_pinhole"));
    c.arg("info").arg(file);
    if allow {
        c.arg("--allow-outside-includes");
    }
    let out = c
        .env_remove("RUST_LOG")
        .stdin(Stdio::null())
        .output()
        .unwrap();
    (
        out.status.code(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

const SPHERE: &str = "#material 0 0 0  0.9 0.5 0.3  0.9 0.5 0.3  0 0 0 1  0 0 0  1  -1  !!\n#shape_sphere 0 0 0 0 1\n";

fn refused(file: &Path, at: &str, include: &str) {
    let (code, err) = info(file, false);
    assert_eq!(code, Some(1), "{err}");
    let line = err.lines().find(|l| l.starts_with("error: ")).unwrap_or("");
    assert!(
        line.contains(at) && line.contains(include) && line.contains("outside the scene's folder"),
        "expected `{at}` and `{include}` in: {err}"
    );
    let (code, err) = info(file, true);
    assert_eq!(code, Some(0), "with --allow-outside-includes: {err}");
}

#[test]
fn ray_file_includes_stay_in_the_folder() {
    let d = dir("ray");
    std::fs::write(d.join("outside.ray"), SPHERE).unwrap();
    let top = d.join("scene").join("top.ray");
    // `..` traversal.
    std::fs::write(
        &top,
        "#ray_file_num 1\n#ray_file ../outside.ray\n#ray_file_instance 0\n",
    )
    .unwrap();
    refused(&top, "top.ray:2", "`../outside.ray`");
    // An absolute path.
    let abs = d.join("outside.ray").canonicalize().unwrap();
    std::fs::write(
        &top,
        format!(
            "#ray_file_num 1\n#ray_file {}\n#ray_file_instance 0\n",
            abs.display()
        ),
    )
    .unwrap();
    refused(&top, "top.ray:2", "#ray_file `");
    // A symlink inside the folder that points out of it.
    std::os::unix::fs::symlink(&abs, d.join("scene").join("link.ray")).unwrap();
    std::fs::write(
        &top,
        "#ray_file_num 1\n#ray_file link.ray\n#ray_file_instance 0\n",
    )
    .unwrap();
    refused(&top, "top.ray:2", "`link.ray`");
    // Inside the folder is fine.
    std::fs::write(d.join("scene").join("inside.ray"), SPHERE).unwrap();
    std::fs::write(
        &top,
        "#ray_file_num 1\n#ray_file inside.ray\n#ray_file_instance 0\n",
    )
    .unwrap();
    assert_eq!(info(&top, false).0, Some(0));
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn obj_mtllib_stays_in_the_folder() {
    let d = dir("obj");
    std::fs::write(d.join("outside.mtl"), "newmtl red\nKd 1 0 0\n").unwrap();
    let obj = d.join("scene").join("m.obj");
    let abs = d.join("outside.mtl").canonicalize().unwrap();
    std::fs::write(
        &obj,
        format!(
            "mtllib {}\nv 0 0 0\nv 1 0 0\nv 0 1 0\nusemtl red\nf 1 2 3\n",
            abs.display()
        ),
    )
    .unwrap();
    refused(&obj, "m.obj:1", "mtllib `");
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn gltf_file_uris_stay_in_the_folder() {
    let d = dir("gltf");
    let mut bin = Vec::new();
    for c in [0f32, 0., 0., 1., 0., 0., 0., 1., 0.] {
        bin.extend_from_slice(&c.to_le_bytes());
    }
    std::fs::write(d.join("outside.bin"), &bin).unwrap();
    let abs = d.join("outside.bin").canonicalize().unwrap();
    let doc = format!(
        r#"{{
"asset": {{"version": "2.0"}},
"buffers": [{{"byteLength": 36,
  "uri": "file://{}"}}],
"bufferViews": [{{"buffer": 0, "byteLength": 36}}],
"accessors": [{{"bufferView": 0, "componentType": 5126, "count": 3, "type": "VEC3",
  "min": [0, 0, 0], "max": [1, 1, 0]}}],
"meshes": [{{"primitives": [{{"attributes": {{"POSITION": 0}}}}]}}],
"nodes": [{{"mesh": 0}}],
"scenes": [{{"nodes": [0]}}],
"scene": 0
}}"#,
        abs.display()
    );
    let g = d.join("scene").join("t.gltf");
    std::fs::write(&g, doc).unwrap();
    refused(&g, "t.gltf:4", "file://");
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn quoted_content_of_an_allowed_include_is_a_short_excerpt() {
    let d = dir("quote");
    std::fs::write(
        d.join("secret"),
        format!("{}\n", "root:x:0:0:\u{1b}[2J".repeat(20)),
    )
    .unwrap();
    let top = d.join("scene").join("top.ray");
    std::fs::write(&top, "#ray_file_num 1\n#ray_file ../secret\n").unwrap();
    let (code, err) = info(&top, true);
    assert_eq!(code, Some(1), "{err}");
    let line = err.lines().find(|l| l.starts_with("error: ")).unwrap();
    let quoted = line.split('`').nth(1).unwrap_or("");
    assert!(
        quoted.chars().count() <= 43 && !quoted.contains('\u{1b}'),
        "{line}"
    );
    let _ = std::fs::remove_dir_all(&d);
}
