//! The `pinhole` binary end to end: outputs, statistics, errors and exit codes.

mod common;

use common::*;
use std::path::PathBuf;
use std::process::Command;

fn pinhole() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_pinhole"));
    c.env("XDG_RUNTIME_DIR", xdg_runtime_dir());
    c
}

fn outdir(name: &str) -> PathBuf {
    let d = root().join("target").join("cli-test").join(name);
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

#[test]
fn render_writes_png_aovs_and_stats() {
    let dir = outdir("render");
    let png = dir.join("snowman.png");
    let out = pinhole()
        .args([
            "render",
            scene_file("ray/snowman.ray").to_str().unwrap(),
            "-o",
        ])
        .arg(&png)
        .args(["--size", "160x120", "--aov-dir"])
        .arg(dir.join("aov"))
        .arg("--stats")
        .arg(dir.join("stats.json"))
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let img = image::open(&png).unwrap();
    assert_eq!((img.width(), img.height()), (160, 120));

    let stats: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join("stats.json")).unwrap()).unwrap();
    for key in [
        "width",
        "height",
        "rays",
        "hits",
        "primitives",
        "accel",
        "accel_stats",
        "accel_build_ms",
        "counters",
        "precision",
        "origin",
        "scene_gpu_bytes",
        "gpu_ms",
        "gpu_time_source",
        "mrays_per_s",
        "adapter",
        "kernel",
    ] {
        assert!(
            stats.get(key).is_some_and(|v| !v.is_null()),
            "stats lack {key}: {stats}"
        );
    }
    assert_eq!(stats["rays"], 160 * 120);
    assert_eq!(stats["primitives"], 8);
    let hits = stats["hits"].as_u64().unwrap();
    assert!(hits > 0 && hits < 160 * 120, "some pixels show sky: {hits}");
    assert!(stats["gpu_ms"].as_f64().unwrap() > 0.0);
    let c = &stats["counters"];
    assert!(c["steps_mean"].as_f64().unwrap() > 0.0, "{c}");
    assert!(c["stack_bound"].as_u64().unwrap() >= c["stack_max"].as_u64().unwrap());
    assert_eq!(
        c["stack_overflows"], 0,
        "no ray overflowed its traversal stack"
    );
    assert_eq!(stats["precision"], "scene");

    let (w, h, depth) = pinhole::output::read_exr_channel(&dir.join("aov/depth.exr"), "Z").unwrap();
    assert_eq!((w, h), (160, 120));
    let (_, _, prim) =
        pinhole::output::read_exr_channel(&dir.join("aov/primitive.exr"), "Y").unwrap();
    let (_, _, nx) = pinhole::output::read_exr_channel(&dir.join("aov/normal.exr"), "R").unwrap();
    assert_eq!(nx.len(), depth.len());
    let mut finite = 0;
    for (d, p) in depth.iter().zip(&prim) {
        if d.is_finite() {
            finite += 1;
            assert!(*p >= 0.0 && *p < 8.0, "a hit has a primitive index");
        } else {
            assert_eq!(*d, f32::INFINITY, "misses are +inf");
            assert_eq!(*p, -1.0, "misses have primitive -1");
        }
    }
    assert_eq!(finite as u64, hits);
    // The top row looks over the snowman into the sky.
    assert!(!depth[0].is_finite());
}

#[test]
fn camera_flags_override_the_scene_camera() {
    let dir = outdir("camera");
    let run = |extra: &[&str]| {
        let png = dir.join("c.png");
        let out = pinhole()
            .args([
                "render",
                scene_file("ray/snowman.ray").to_str().unwrap(),
                "--size",
                "64x48",
                "-o",
            ])
            .arg(&png)
            .args(extra)
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        image::open(&png).unwrap().to_rgba8().into_raw()
    };
    let a = run(&[]);
    let b = run(&[
        "--eye",
        "0,2.6,10.5",
        "--look-at",
        "0,2.54,9.5",
        "--up",
        "0,1,0",
        "--fov",
        "35.524",
    ]);
    let c = run(&["--eye", "5,1,5", "--look-at", "0,1,0"]);
    // The same camera spelled on the command line (0.62 rad = 35.5234°) gives nearly the same image.
    let differ = a.chunks(4).zip(b.chunks(4)).filter(|(x, y)| x != y).count();
    assert!(differ < 64 * 48 / 50, "{differ} pixels differ");
    assert_ne!(a, c);
}

#[test]
fn bad_scene_exits_non_zero_naming_file_and_line() {
    let dir = outdir("bad");
    let bad = dir.join("bad.ray");
    std::fs::write(&bad, "#material_num 1\n#shape_sphere 0 0 0 0 1\n").unwrap();
    let out = pinhole()
        .args(["render"])
        .arg(&bad)
        .arg("-o")
        .arg(dir.join("x.png"))
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("bad.ray:2") && err.contains("material index 0 out of range"),
        "{err}"
    );
    assert!(!err.contains("panicked"), "{err}");
    assert!(!dir.join("x.png").exists());
}

#[test]
fn bad_arguments_are_rejected_by_the_parser() {
    for args in [
        vec!["render", "x.ray", "--size", "0x10"],
        vec!["render", "x.ray", "--eye", "1,2"],
        vec!["render", "x.ray", "--shade", "sparkly"],
    ] {
        let out = pinhole().args(&args).output().unwrap();
        assert_eq!(out.status.code(), Some(2), "{args:?}");
    }
    let out = pinhole()
        .args([
            "render",
            scene_file("ray/snowman.ray").to_str().unwrap(),
            "--fov",
            "200",
            "-o",
            "/dev/null",
        ])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&out.stderr).contains("field of view"));
}

#[test]
fn info_describes_the_scene() {
    let out = pinhole()
        .args([
            "info",
            scene_file("ray/snowman.ray").to_str().unwrap(),
            "--json",
        ])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["primitives"], 8);
    assert_eq!(v["kinds"]["sphere"], 5);
    assert!(v["accel_stats"]["nodes"].as_u64().unwrap() >= 1);
    assert_eq!(v["accel"], "bvh");
    // A ray through the root's box costs at least one visit or test, and the SAH never picks a
    // tree dearer than the one leaf of all 8 primitives it weighs at the root.
    let sah = v["accel_stats"]["sah_cost"].as_f64().unwrap();
    assert!((1.0..=8.0).contains(&sah), "SAH cost {sah}");
    assert!(
        v["kernel"]
            .as_str()
            .unwrap()
            .starts_with("triangles+spheres+ellipsoids")
    );
    let text = pinhole()
        .args(["info", scene_file("ray/snowman.ray").to_str().unwrap()])
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&text.stdout);
    assert!(
        text.contains("references per primitive")
            && text.contains("gpu bytes")
            && text.contains("SAH cost"),
        "{text}"
    );
}

#[test]
fn bench_quick_writes_its_report() {
    let dir = outdir("bench");
    let out = pinhole()
        .args(["bench", "--quick", "--out"])
        .arg(&dir)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    for f in pinhole::bench::report::FILES {
        let len = std::fs::metadata(dir.join(f)).map(|m| m.len()).unwrap_or(0);
        assert!(len > 0, "bench --quick wrote no {f}");
    }
    let v: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join("results.json")).unwrap()).unwrap();
    let scenes = v["scenes"].as_array().unwrap();
    assert_eq!(scenes.len(), 2);
    // The far sphere: the default strategy agrees everywhere, world coordinates do not.
    let far = &scenes[1];
    assert!(far["label"].as_str().unwrap().starts_with("gen:sphere@"));
    let row = |p: &str| {
        far["rows"]
            .as_array()
            .unwrap()
            .iter()
            .find(|r| r["config"]["precision"] == p)
            .unwrap_or_else(|| panic!("no {p} row"))
            .clone()
    };
    assert_eq!(row("scene")["error"]["agree_fraction"], 1.0);
    assert!(row("world")["error"]["agree_fraction"].as_f64().unwrap() < 0.999);
    for r in far["rows"].as_array().unwrap() {
        assert_eq!(r["counters"]["stack_overflows"], 0);
        assert!(r["timing"]["frames_ms"].as_array().unwrap().len() >= 5);
    }
    let csv = std::fs::read_to_string(dir.join("results.csv")).unwrap();
    assert_eq!(
        csv.lines().count(),
        1 + 6,
        "a header and a line per scene and configuration"
    );
    let png = image::open(dir.join("speed_vs_error.png")).unwrap();
    assert_eq!(
        (png.width(), png.height()),
        pinhole::bench::report::PLOT_SIZE
    );
    let md = std::fs::read_to_string(dir.join("report.md")).unwrap();
    assert!(md.contains("### gen:sphere@") && md.contains("| precision world |"));
}

#[test]
fn offset_and_precision_flags_reach_the_render() {
    let dir = outdir("precision");
    let stats = dir.join("stats.json");
    let out = pinhole()
        .args([
            "render",
            "gen:sphere",
            "--offset=148376,1234,-223423",
            "--size",
            "64x64",
            "--precision",
            "local",
            "-o",
        ])
        .arg(dir.join("far.png"))
        .arg("--stats")
        .arg(&stats)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&std::fs::read(&stats).unwrap()).unwrap();
    assert_eq!(v["precision"], "local");
    // Local: measured from the eye, the sphere's centre.
    assert_eq!(
        v["origin"],
        serde_json::json!([148376.0, 1234.0, -223423.0])
    );
    assert_eq!(
        v["hits"],
        64 * 64,
        "from inside a closed sphere every ray hits"
    );
    let bad = pinhole()
        .args(["render", "gen:cube", "-o"])
        .arg(dir.join("x.png"))
        .output()
        .unwrap();
    assert!(!bad.status.success());
    assert!(String::from_utf8_lossy(&bad.stderr).contains("gen:sphere"));
}

/// A successful headless render prints only pinhole's own line, even without XDG_RUNTIME_DIR
/// (Mesa's device-select layer used to make libwayland complain twice about it).
#[test]
fn a_headless_render_prints_only_its_own_line() {
    let dir = outdir("quiet");
    let out = Command::new(env!("CARGO_BIN_EXE_pinhole"))
        .env_remove("XDG_RUNTIME_DIR")
        .env_remove("NODEVICE_SELECT")
        .env_remove("MESA_VK_DEVICE_SELECT")
        .env_remove("DRI_PRIME")
        .env_remove("RUST_LOG")
        .args([
            "render",
            scene_file("nff/tetra.nff").to_str().unwrap(),
            "--size",
            "32x32",
            "-o",
        ])
        .arg(dir.join("t.png"))
        .output()
        .unwrap();
    assert!(out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    let lines: Vec<&str> = err.lines().collect();
    assert_eq!(lines.len(), 1, "stderr: {err}");
    assert!(lines[0].contains("t.png: 32×32 in"), "stderr: {err}");
}

/// `--tile` below one workgroup is refused; a tile too small for the timestamp queries of one
/// query set is raised to the smallest that fits, with a note (it was a GPU validation error).
#[test]
fn tile_sizes_are_refused_or_raised_with_a_note() {
    let dir = outdir("tiles");
    let run = |tile: &str| {
        pinhole()
            .args([
                "render",
                scene_file("nff/tetra.nff").to_str().unwrap(),
                "--size",
                "512x512",
                "--tile",
                tile,
                "-o",
            ])
            .arg(dir.join("t.png"))
            .output()
            .unwrap()
    };
    for bad in ["0", "7"] {
        let out = run(bad);
        assert!(!out.status.success(), "--tile {bad} accepted");
        assert!(String::from_utf8_lossy(&out.stderr).contains("too small"));
    }
    let out = run("8");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let err = String::from_utf8_lossy(&out.stderr);
    // With timestamp queries (lavapipe has them): 2 · 64² queries do not fit 4,096; 12 is the
    // smallest edge whose 43² tiles do.
    if err.contains("Timestamps") {
        assert!(err.contains("--tile 8 raised to 12"), "{err}");
    }
}

/// `info` states the field of view as `--fov` takes it (edge to edge), with the file's own
/// angle beside it: NFF's `angle` spans the centres of the outer pixel rows.
#[test]
fn info_states_the_fov_as_fov_takes_it() {
    let out = pinhole()
        .args([
            "info",
            scene_file("nff/balls.nff").to_str().unwrap(),
            "--json",
        ])
        .output()
        .unwrap();
    assert!(out.status.success());
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let file = v["camera"]["fov_file_deg"].as_f64().unwrap();
    let edges = v["camera"]["fov_deg"].as_f64().unwrap();
    assert!((file - 45.0).abs() < 1e-9, "{file}");
    // 512 rows: tan(edges/2) = tan(45°/2) · 512/511.
    let want = 2.0
        * ((22.5f64).to_radians().tan() * 512.0 / 511.0)
            .atan()
            .to_degrees();
    assert!((edges - want).abs() < 1e-9, "{edges} against {want}");
}

/// Run `render` on `file` at 32×32 with `--stats`; (success, stderr, stats JSON).
fn render_stats(
    dir: &std::path::Path,
    file: &std::path::Path,
    extra: &[&str],
) -> (bool, String, serde_json::Value) {
    let stats = dir.join("stats.json");
    let out = pinhole()
        .args(["render", file.to_str().unwrap(), "--size", "32x32", "-o"])
        .arg(dir.join("out.png"))
        .arg("--stats")
        .arg(&stats)
        .args(extra)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr).into_owned();
    let v = std::fs::read_to_string(&stats)
        .ok()
        .and_then(|s| serde_json::from_str(&s).ok())
        .unwrap_or(serde_json::Value::Null);
    (out.status.success(), err, v)
}

/// The scale rows: a triangle of 1e13-unit edges, a sphere of radius 1e20 and a
/// triangle with coordinates near 3e38 used to render black with exit 0 (f32 products
/// overflowed); each now renders the very pixels its unit-size twin does.
#[test]
fn huge_scenes_render_as_their_unit_twins() {
    let dir = outdir("huge");
    let obj = |s: f64| format!("v 0 0 0\nv {s:e} 0 0\nv 0 {s:e} 0\nf 1 2 3\n");
    let nff = |s: f64| {
        format!(
            "v\nfrom 0 0 {}\nat 0 0 0\nup 0 1 0\nangle 45\nhither 0\nresolution 32 32\nl {l:e} {l:e} {l:e}\nf 1 1 1 1 0 0 0 0\ns 0 0 0 {s:e}\n",
            3.0 * s,
            l = 10.0 * s
        )
    };
    let wide = |s: f64| format!("v -{s:e} -{s:e} 0\nv {s:e} -{s:e} 0\nv 0 {s:e} 0\nf 1 2 3\n");
    // Each case: its file name, its text at a given unit, the unit of the huge one.
    type Text<'a> = &'a dyn Fn(f64) -> String;
    let cases: [(&str, Text, f64); 3] = [
        ("edges.obj", &obj, 1e13),
        ("planet.nff", &nff, 1e20),
        ("edge_of_f32.obj", &wide, 3e38),
    ];
    for (name, text, scale) in cases {
        let mut hits = Vec::new();
        for s in [1.0, scale] {
            let file = dir.join(name);
            std::fs::write(&file, text(s)).unwrap();
            let (ok, err, v) = render_stats(&dir, &file, &[]);
            assert!(ok, "{name} at {s:e}: {err}");
            assert_eq!(v["unfinished_rays"], 0, "{name}");
            hits.push(v["hits"].as_u64().unwrap_or(0));
        }
        assert!(hits[0] > 0, "{name}: the unit twin hits nothing");
        assert_eq!(
            hits[0], hits[1],
            "{name}: hits at unit size and at {scale:e}"
        );
    }
}

/// The urchin at 64×64 (the row: exit 0 with 64 of 4,096 pixels hit): every pixel now
/// reaches the quad, `--stats` reports the resumed walks and no unfinished ray; with the grid,
/// whose walk does not fit llvmpipe's loop limit, the render fails naming the count, unless
/// `--allow-unfinished`.
#[test]
fn unfinished_rays_fail_the_render_unless_allowed() {
    let dir = outdir("urchin");
    let mut obj = String::new();
    let n = 40_000;
    for i in 0..n {
        let z = -0.5 + (i as f64 + 0.5) / n as f64;
        obj.push_str(&format!("v -2 -2 {z}\nv 2 2 {z}\nv 2.0001 1.9999 {z}\n"));
    }
    for i in 0..n {
        obj.push_str(&format!("f {} {} {}\n", 3 * i + 1, 3 * i + 2, 3 * i + 3));
    }
    obj.push_str("v -3 -3 -1\nv 3 -3 -1\nv 3 3 -1\nv -3 3 -1\n");
    obj.push_str(&format!(
        "f {a} {b} {c}\nf {a} {c} {d}\n",
        a = 3 * n + 1,
        b = 3 * n + 2,
        c = 3 * n + 3,
        d = 3 * n + 4
    ));
    let file = dir.join("urchin.obj");
    std::fs::write(&file, obj).unwrap();
    let camera = [
        "--eye=0,0,5",
        "--look-at=0,0,0",
        "--fov",
        "20",
        "--shadows",
        "off",
    ];
    let (ok, err, v) = render_stats(&dir, &file, &camera);
    assert!(ok, "{err}");
    assert_eq!(v["hits"], 1024, "{err}");
    assert_eq!(v["unfinished_rays"], 0);
    assert!(v["resumed_rays"].as_u64().unwrap() > 0, "{v}");
    let grid = [&camera[..], &["--accel", "grid"]].concat();
    let (ok, err, v) = render_stats(&dir, &file, &grid);
    assert!(!ok, "the grid's unfinished rays must fail the render");
    assert!(
        err.contains("rays did not finish") && err.contains("--allow-unfinished"),
        "{err}"
    );
    assert!(v["unfinished_rays"].as_u64().unwrap() > 0);
    let allowed = [&grid[..], &["--allow-unfinished"]].concat();
    let (ok, err, _) = render_stats(&dir, &file, &allowed);
    assert!(ok && err.contains("warning:"), "{err}");
}
