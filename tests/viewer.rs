//! The viewer window end to end, under Xvfb on whatever Vulkan driver there is (lavapipe in CI):
//! the scripted mode's screenshot against the headless render of the same camera, idle frames
//! that cast nothing, load errors shown in the window, a lost device replaced, and failures as
//! exit codes.
//!
//! How the comparison works: `pinhole view --screenshot-layout` writes where the 3D area sits in
//! the screenshot (in physical pixels) and the `pinhole render` arguments of the image it shows
//! (the same text "copy camera" puts on the clipboard). The test crops that rectangle out of the
//! screenshot and renders the arguments headless. At resolution scale 1 the window shows the cast
//! texture 1:1 with nearest sampling, egui samples the `Rgba8Unorm` texture as the gamma-space
//! bytes the kernel wrote and writes them to a non-sRGB framebuffer unchanged, and dithering is
//! off, so the two images should agree to the byte. The tolerance allows 1/255 on at most 0.1% of
//! the pixels, for a driver that rounds in its blending unit; a colour-space mistake (sampling the
//! sRGB view) moves mid-tones by tens of levels and fails at once.
#![cfg(feature = "viewer")]

mod common;

use common::*;
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::sync::Mutex;
use std::time::{Duration, Instant};

/// One X server at a time: the tests are small, and lavapipe on two cores gains nothing from
/// two windows at once.
static XVFB: Mutex<()> = Mutex::new(());

/// A private Xvfb, killed on drop.
struct Xvfb {
    child: Child,
    display: String,
}

impl Xvfb {
    /// Start Xvfb on a display it picks itself (`-displayfd`, so parallel runs cannot race for a
    /// number), or `None` after saying why the test is skipped.
    fn start() -> Option<Xvfb> {
        // -noreset: by default the server resets when its last client leaves, and a client
        // that connects during the reset is refused.
        let spawned = Command::new("Xvfb")
            .args(["-displayfd", "1", "-noreset", "-nolisten", "tcp"])
            .args(["-screen", "0", "1280x800x24"])
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::null())
            .spawn();
        let mut child = match spawned {
            Ok(c) => c,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
                skipped("Xvfb is not installed (Debian: apt-get install xvfb; .ci/setup does)");
                return None;
            }
            Err(e) => panic!("starting Xvfb: {e}"),
        };
        // Xvfb writes the display number once it accepts connections.
        let mut line = String::new();
        let stdout = child.stdout.take().expect("piped stdout");
        BufReader::new(stdout)
            .read_line(&mut line)
            .expect("reading Xvfb's display number");
        let n = line.trim();
        assert!(
            !n.is_empty() && n.chars().all(|c| c.is_ascii_digit()),
            "Xvfb gave no display number (got {line:?})"
        );
        Some(Xvfb {
            display: format!(":{n}"),
            child,
        })
    }
}

impl Drop for Xvfb {
    fn drop(&mut self) {
        // SIGTERM, so that Xvfb removes its lock file and socket: a later Xvfb that finds them
        // stale may take the same display number while the old socket still lingers.
        let terminated = Command::new("kill")
            .arg(self.child.id().to_string())
            .status()
            .is_ok_and(|s| s.success());
        if !terminated {
            let _ = self.child.kill();
        }
        let _ = self.child.wait();
    }
}

fn pinhole() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_pinhole"));
    c.env("XDG_RUNTIME_DIR", xdg_runtime_dir());
    c
}

/// Run `cmd` to completion or kill it after `limit`.
fn run_with_limit(mut cmd: Command, limit: Duration) -> Output {
    let mut child = cmd
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // Drain the pipes on threads so that a chatty child cannot block on a full pipe.
    let mut out = child.stdout.take().unwrap();
    let mut err = child.stderr.take().unwrap();
    let t_out = std::thread::spawn(move || {
        let mut v = Vec::new();
        std::io::Read::read_to_end(&mut out, &mut v).ok();
        v
    });
    let t_err = std::thread::spawn(move || {
        let mut v = Vec::new();
        std::io::Read::read_to_end(&mut err, &mut v).ok();
        v
    });
    let start = Instant::now();
    let status = loop {
        if let Some(s) = child.try_wait().unwrap() {
            break s;
        }
        if start.elapsed() > limit {
            let _ = child.kill();
            let _ = child.wait();
            panic!(
                "{:?} ran longer than {limit:?}; stderr so far:\n{}",
                cmd.get_args().collect::<Vec<_>>(),
                String::from_utf8_lossy(&t_err.join().unwrap_or_default())
            );
        }
        std::thread::sleep(Duration::from_millis(50));
    };
    Output {
        status,
        stdout: t_out.join().unwrap_or_default(),
        stderr: t_err.join().unwrap_or_default(),
    }
}

/// `pinhole view` on `display`, in a known, unscaled window.
fn view(display: &str, scene: &Path, args: &[&str]) -> Output {
    view_with(display, scene, args, &[])
}

fn view_with(display: &str, scene: &Path, args: &[&str], env: &[(&str, &str)]) -> Output {
    let mut c = pinhole();
    c.envs(env.iter().copied());
    c.env("DISPLAY", display)
        .env_remove("WAYLAND_DISPLAY")
        // Xvfb reports no physical size winit trusts; pin one point to one pixel.
        .env("WINIT_X11_SCALE_FACTOR", "1")
        .arg("view")
        .arg(scene)
        .args(args);
    run_with_limit(c, Duration::from_secs(240))
}

fn outdir(name: &str) -> PathBuf {
    let d = root().join("target").join("viewer-test").join(name);
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn succeed(what: &str, out: &Output) {
    assert!(
        out.status.success(),
        "{what} failed ({}):\n{}\n{}",
        out.status,
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
}

fn read_json(path: &Path) -> serde_json::Value {
    serde_json::from_slice(
        &std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display())),
    )
    .unwrap()
}

fn rgba(path: &Path) -> image::RgbaImage {
    image::open(path)
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
        .to_rgba8()
}

/// The 3D area of a screenshot, as the layout file places it.
fn crop(shot: &image::RgbaImage, layout: &serde_json::Value) -> (Vec<u8>, u32, u32) {
    let r = &layout["image_rect"];
    let g = |k: &str| r[k].as_u64().unwrap() as u32;
    let (x, y, w, h) = (g("x"), g("y"), g("width"), g("height"));
    assert!(
        x + w <= shot.width() && y + h <= shot.height(),
        "{r} outside the screenshot"
    );
    let img = image::imageops::crop_imm(shot, x, y, w, h).to_image();
    (img.into_raw(), w, h)
}

/// Render headless with the arguments the layout recorded.
fn headless(scene: &Path, layout: &serde_json::Value, out: &Path) -> image::RgbaImage {
    let args: Vec<String> = layout["render_args"]
        .as_array()
        .unwrap()
        .iter()
        .map(|a| a.as_str().unwrap().to_string())
        .collect();
    let o = pinhole()
        .arg("render")
        .arg(scene)
        .arg("-o")
        .arg(out)
        .args(&args)
        .output()
        .unwrap();
    succeed("pinhole render", &o);
    rgba(out)
}

#[test]
fn scripted_screenshot_matches_the_headless_render() {
    let _one = XVFB.lock().unwrap_or_else(|p| p.into_inner());
    let Some(x) = Xvfb::start() else { return };
    let dir = outdir("path");
    let scene = scene_file("ray/snowman.ray");
    // Frame 0 starts near the scene's camera; the last frame, the one in the screenshot, sits at
    // the second keyframe.
    let path = dir.join("path.json");
    std::fs::write(
        &path,
        r#"[
            {"eye": [0, 2.6, 10.5], "look_at": [0, 2, 0], "up": [0, 1, 0], "fov": 35},
            {"eye": [4, 3.5, 7], "look_at": [0, 1.6, 0], "up": [0, 1, 0], "fov": 40}
        ]"#,
    )
    .unwrap();
    let shot = dir.join("window.png");
    let layout = dir.join("layout.json");
    let out = view(
        &x.display,
        &scene,
        &[
            "--view-size",
            "320x240",
            "--frames",
            "4",
            "--camera-path",
            path.to_str().unwrap(),
            "--screenshot",
            shot.to_str().unwrap(),
            "--screenshot-layout",
            layout.to_str().unwrap(),
            "--print-frame-times",
        ],
    );
    succeed("pinhole view", &out);
    eprintln!("{}", String::from_utf8_lossy(&out.stdout));
    let l = read_json(&layout);
    eprintln!("layout: {l}");
    let img = rgba(&shot);
    assert_eq!(
        [img.width() as u64, img.height() as u64],
        [
            l["screenshot_size"][0].as_u64().unwrap(),
            l["screenshot_size"][1].as_u64().unwrap()
        ]
    );
    assert!(
        img.width() > 320,
        "the screenshot is of the whole window, side panel included"
    );
    assert_eq!(l["render_size"], serde_json::json!([320, 240]));
    assert_eq!(l["image_rect"]["width"], 320);
    assert_eq!(l["image_rect"]["height"], 240);
    assert_eq!(l["frames"]["count"], 4, "every scripted frame casts");
    assert_eq!(l["idle_casts"], 0, "idle frames must not cast");
    let eye: Vec<f64> = serde_json::from_value(l["camera"]["eye"].clone()).unwrap();
    assert_eq!(eye, [4.0, 3.5, 7.0], "the screenshot shows the path's end");

    let (window, w, h) = crop(&img, &l);
    let expected = headless(&scene, &l, &dir.join("headless.png"));
    assert_eq!((expected.width(), expected.height()), (w, h));
    let (differ, worst) = window
        .chunks(4)
        .zip(expected.as_raw().chunks(4))
        .map(|(a, b)| (0..3).map(|i| a[i].abs_diff(b[i])).max().unwrap_or(0))
        .fold((0, 0), |(n, m), d| (n + usize::from(d > 0), m.max(d)));
    eprintln!(
        "viewer vs headless: {differ} of {} pixels differ, by at most {worst}/255",
        w * h
    );
    assert_images_close(
        "viewer-vs-headless",
        &window,
        expected.as_raw(),
        w,
        h,
        1,
        0.001,
    );
}

/// Adaptive resolution end to end: with a target interval no cast can meet, the moving frames
/// of a path drop to a lower scale at once, and the path's last frame, where the camera stops,
/// is cast at full scale and matches the headless render to the byte.
#[test]
fn moving_frames_drop_resolution_and_the_still_one_is_full() {
    let _one = XVFB.lock().unwrap_or_else(|p| p.into_inner());
    let Some(x) = Xvfb::start() else { return };
    let dir = outdir("adaptive");
    let scene = scene_file("ray/snowman.ray");
    let path = dir.join("path.json");
    std::fs::write(
        &path,
        r#"[
            {"eye": [0, 2.6, 10.5], "look_at": [0, 2, 0], "up": [0, 1, 0], "fov": 35},
            {"eye": [3, 3, 8], "look_at": [0, 1.8, 0], "up": [0, 1, 0], "fov": 38}
        ]"#,
    )
    .unwrap();
    let shot = dir.join("window.png");
    let layout = dir.join("layout.json");
    let out = view(
        &x.display,
        &scene,
        &[
            "--view-size",
            "320x240",
            "--frames",
            "6",
            "--camera-path",
            path.to_str().unwrap(),
            // 0.05 ms: every moving frame is too slow.
            "--target-ms",
            "0.05",
            "--screenshot",
            shot.to_str().unwrap(),
            "--screenshot-layout",
            layout.to_str().unwrap(),
            "--print-frame-times",
        ],
    );
    succeed("pinhole view", &out);
    eprintln!("{}", String::from_utf8_lossy(&out.stdout));
    let l = read_json(&layout);
    let scales: Vec<f64> = serde_json::from_value(l["cast_scales"].clone()).unwrap();
    assert_eq!(scales.len(), 6, "{l}");
    // The first moving frame already learns from the full-scale cast while the window settled.
    assert!(
        scales[..5].iter().all(|&s| s < 1.0) && scales[4] <= scales[0],
        "the moving frames go down: {scales:?}"
    );
    assert_eq!(
        scales[5], 1.0,
        "the still frame is at full scale: {scales:?}"
    );
    assert_eq!(l["render_size"], serde_json::json!([320, 240]));
    assert_eq!(l["idle_casts"], 0, "nothing is cast once still: {l}");
    let (window, w, h) = crop(&rgba(&shot), &l);
    let expected = headless(&scene, &l, &dir.join("headless.png"));
    assert_images_close(
        "viewer-vs-headless-adaptive",
        &window,
        expected.as_raw(),
        w,
        h,
        1,
        0.001,
    );
}

/// A pick (here the script's `--pick`, what a left click does) names the primitive that
/// `pinhole render --aov-dir`'s `primitive.exr` has at that pixel, at the distance `depth.exr`
/// has.
#[test]
fn a_pick_agrees_with_the_primitive_aov() {
    let _one = XVFB.lock().unwrap_or_else(|p| p.into_inner());
    let Some(x) = Xvfb::start() else { return };
    let dir = outdir("pick");
    let scene = scene_file("ray/snowman.ray");
    let layout = dir.join("layout.json");
    let (px, py) = (160u32, 150u32);
    let out = view(
        &x.display,
        &scene,
        &[
            "--view-size",
            "320x240",
            "--frames",
            "1",
            "--pick",
            &format!("{px},{py}"),
            "--screenshot-layout",
            layout.to_str().unwrap(),
        ],
    );
    succeed("pinhole view", &out);
    let l = read_json(&layout);
    let pick = &l["pick"];
    assert_eq!(pick["pixel"], serde_json::json!([px, py]), "{l}");
    let hit = &pick["hit"];
    assert!(
        hit.is_object(),
        "the middle of the snowman is not background: {l}"
    );
    // The pick ray's own traversal cost: at least the root and one primitive test for a hit.
    let cost = &pick["cost"];
    assert!(
        cost["steps"].as_u64().unwrap() >= 1 && cost["tests"].as_u64().unwrap() >= 1,
        "{cost}"
    );

    let args: Vec<String> = l["render_args"]
        .as_array()
        .unwrap()
        .iter()
        .map(|a| a.as_str().unwrap().to_string())
        .collect();
    let aov = dir.join("aov");
    let o = pinhole()
        .arg("render")
        .arg(&scene)
        .arg("-o")
        .arg(dir.join("headless.png"))
        .arg("--aov-dir")
        .arg(&aov)
        .args(&args)
        .output()
        .unwrap();
    succeed("pinhole render --aov-dir", &o);
    let (w, _, prim) = pinhole::output::read_exr_channel(&aov.join("primitive.exr"), "Y").unwrap();
    let (_, _, depth) = pinhole::output::read_exr_channel(&aov.join("depth.exr"), "Z").unwrap();
    let i = py as usize * w + px as usize;
    assert_eq!(
        hit["index"].as_f64().unwrap(),
        f64::from(prim[i]),
        "pick {hit} vs primitive.exr"
    );
    let t = hit["t"].as_f64().unwrap();
    let d = f64::from(depth[i]);
    assert!((t - d).abs() <= 1e-4 * d, "pick t {t} vs depth.exr {d}");
    // The file and line that define the primitive: the snowball file that snowman.ray includes
    // (`#ray_file`), at a `#shape_<kind>` statement.
    let source = hit["source"]
        .as_str()
        .expect("a .ray primitive has a source");
    let (file, line) = source.rsplit_once(':').unwrap();
    assert!(file.ends_with("snowball.ray"), "{source}");
    let line: usize = line.parse().unwrap();
    let text = std::fs::read_to_string(file).unwrap();
    let statement = text.lines().nth(line - 1).unwrap_or("");
    let kind = hit["kind"].as_str().unwrap();
    assert!(
        statement
            .trim_start()
            .starts_with(&format!("#shape_{kind}")),
        "line {line} of {file} defines a {kind}: {statement:?}"
    );
}

/// Flying inside the far sphere (`gen:sphere` moved to 1.5·10⁵, where world f32 coordinates
/// agree with f64 on 88.5 % of pixels): the window casts with the same precision strategy as the
/// headless render its copied command makes, so the two agree to the byte along the flight.
#[test]
fn flying_far_from_the_origin_matches_the_headless_render() {
    let _one = XVFB.lock().unwrap_or_else(|p| p.into_inner());
    let Some(x) = Xvfb::start() else { return };
    let dir = outdir("far");
    let scene = Path::new("gen:sphere");
    let path = dir.join("path.json");
    std::fs::write(
        &path,
        r#"[
            {"eye": [148376, 1234, -223423], "look_at": [148400, 1234, -223423], "up": [0, 1, 0], "fov": 90},
            {"eye": [148376.75, 1234.5, -223422.5], "look_at": [148376.75, 1230, -223440], "up": [0, 1, 0], "fov": 70}
        ]"#,
    )
    .unwrap();
    let shot = dir.join("window.png");
    let layout = dir.join("layout.json");
    let out = view(
        &x.display,
        scene,
        &[
            "--offset=148376,1234,-223423",
            "--view-size",
            "200x150",
            "--frames",
            "3",
            "--camera-path",
            path.to_str().unwrap(),
            "--screenshot",
            shot.to_str().unwrap(),
            "--screenshot-layout",
            layout.to_str().unwrap(),
        ],
    );
    succeed("pinhole view", &out);
    let l = read_json(&layout);
    let args: Vec<&str> = l["render_args"]
        .as_array()
        .unwrap()
        .iter()
        .map(|a| a.as_str().unwrap())
        .collect();
    assert!(
        args.contains(&"--precision") && args.contains(&"--offset=148376,1234,-223423"),
        "the copied command keeps the precision strategy and the offset: {args:?}"
    );
    let (window, w, h) = crop(&rgba(&shot), &l);
    let expected = headless(scene, &l, &dir.join("headless.png"));
    assert_images_close(
        "viewer-vs-headless-far",
        &window,
        expected.as_raw(),
        w,
        h,
        1,
        0.001,
    );
}

/// Destroy every top-level window on `display` through Xlib, as `xdotool windowclose` does
/// (xdotool is not in .ci/setup; libX11 is, for the viewer itself). libX11 is opened with
/// dlopen, so the tests need no X11 crate. Returns how many windows were destroyed, or `None`
/// when libX11 cannot be loaded.
#[cfg(unix)]
fn destroy_windows(display: &str) -> Option<usize> {
    use std::ffi::{CString, c_char, c_int, c_uint, c_ulong, c_void};
    type Display = *mut c_void;
    unsafe {
        let lib = libc::dlopen(c"libX11.so.6".as_ptr(), libc::RTLD_NOW | libc::RTLD_LOCAL);
        if lib.is_null() {
            return None;
        }
        macro_rules! sym {
            ($name:literal, $ty:ty) => {{
                let f = libc::dlsym(lib, $name.as_ptr());
                assert!(!f.is_null(), "libX11 has no {:?}", $name);
                std::mem::transmute::<*mut c_void, $ty>(f)
            }};
        }
        let open = sym!(
            c"XOpenDisplay",
            unsafe extern "C" fn(*const c_char) -> Display
        );
        let root = sym!(
            c"XDefaultRootWindow",
            unsafe extern "C" fn(Display) -> c_ulong
        );
        let query = sym!(
            c"XQueryTree",
            unsafe extern "C" fn(
                Display,
                c_ulong,
                *mut c_ulong,
                *mut c_ulong,
                *mut *mut c_ulong,
                *mut c_uint,
            ) -> c_int
        );
        let destroy = sym!(
            c"XDestroyWindow",
            unsafe extern "C" fn(Display, c_ulong) -> c_int
        );
        let sync = sym!(c"XSync", unsafe extern "C" fn(Display, c_int) -> c_int);
        let free = sym!(c"XFree", unsafe extern "C" fn(*mut c_void) -> c_int);
        let close = sym!(c"XCloseDisplay", unsafe extern "C" fn(Display) -> c_int);
        let name = CString::new(display).unwrap();
        let d = open(name.as_ptr());
        assert!(!d.is_null(), "XOpenDisplay({display}) failed");
        let (mut r, mut p, mut children, mut n) = (0, 0, std::ptr::null_mut(), 0);
        query(d, root(d), &mut r, &mut p, &mut children, &mut n);
        for i in 0..n as usize {
            destroy(d, *children.add(i));
        }
        if !children.is_null() {
            free(children.cast());
        }
        sync(d, 0);
        close(d);
        Some(n as usize)
    }
}

/// An interactive `pinhole view` on `display`, and a receiver of its stdout lines.
fn interactive(display: &str) -> (Child, std::sync::mpsc::Receiver<String>) {
    let mut child = pinhole()
        .env("DISPLAY", display)
        .env_remove("WAYLAND_DISPLAY")
        .env("WINIT_X11_SCALE_FACTOR", "1")
        .arg("view")
        .arg(scene_file("meshes/cube.obj"))
        .args(["--window", "480x320", "--print-frame-times"])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let out = child.stdout.take().unwrap();
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        for line in BufReader::new(out).lines().map_while(Result::ok) {
            let _ = tx.send(line);
        }
    });
    (child, rx)
}

/// Wait for the first cast, so that the window is up and drawing.
fn wait_for_a_cast(child: &mut Child, lines: &std::sync::mpsc::Receiver<String>) {
    let start = Instant::now();
    loop {
        match lines.recv_timeout(Duration::from_millis(200)) {
            Ok(l) if l.starts_with("cast") => return,
            Ok(_) | Err(std::sync::mpsc::RecvTimeoutError::Timeout) => {}
            Err(e) => panic!("the viewer stopped before its first cast: {e}"),
        }
        if start.elapsed() > Duration::from_secs(120) {
            let _ = child.kill();
            panic!("no cast within two minutes");
        }
    }
}

/// Its exit status and stderr, or a kill after `limit`.
fn wait_exit(mut child: Child, limit: Duration) -> (std::process::ExitStatus, String) {
    let start = Instant::now();
    let status = loop {
        if let Some(s) = child.try_wait().unwrap() {
            break s;
        }
        if start.elapsed() > limit {
            let _ = child.kill();
            panic!("the viewer did not exit within {limit:?}");
        }
        std::thread::sleep(Duration::from_millis(50));
    };
    let mut err = String::new();
    if let Some(mut e) = child.stderr.take() {
        std::io::Read::read_to_string(&mut e, &mut err).ok();
    }
    (status, err)
}

#[cfg(unix)]
#[test]
fn a_window_destroyed_from_outside_exits_cleanly() {
    let _one = XVFB.lock().unwrap_or_else(|p| p.into_inner());
    let Some(x) = Xvfb::start() else { return };
    let (mut child, lines) = interactive(&x.display);
    wait_for_a_cast(&mut child, &lines);
    let Some(n) = destroy_windows(&x.display) else {
        let _ = child.kill();
        skipped("libX11.so.6 could not be loaded to destroy the window");
        return;
    };
    assert!(n > 0, "no window to destroy");
    let (status, err) = wait_exit(child, Duration::from_secs(60));
    assert_eq!(status.code(), Some(0), "{err}");
    assert!(
        !err.contains("panicked") && !err.contains("backtrace"),
        "{err}"
    );
    assert!(err.contains("closed from outside"), "{err}");
}

#[cfg(unix)]
#[test]
fn ctrl_c_exits_cleanly() {
    let _one = XVFB.lock().unwrap_or_else(|p| p.into_inner());
    let Some(x) = Xvfb::start() else { return };
    let (mut child, lines) = interactive(&x.display);
    wait_for_a_cast(&mut child, &lines);
    unsafe { libc::kill(child.id() as libc::pid_t, libc::SIGINT) };
    let (status, err) = wait_exit(child, Duration::from_secs(60));
    assert_eq!(status.code(), Some(0), "{err}");
    assert!(!err.contains("panicked"), "{err}");
}

#[test]
fn a_scene_that_fails_to_load_keeps_the_old_one() {
    let _one = XVFB.lock().unwrap_or_else(|p| p.into_inner());
    let Some(x) = Xvfb::start() else { return };
    let dir = outdir("bad-open");
    let bad = dir.join("broken.obj");
    std::fs::write(&bad, "v 0 0 0\nv 1 0 0\nf 1 2 7\n").unwrap();
    let layout = dir.join("layout.json");
    let shot = dir.join("window.png");
    let scene = scene_file("meshes/cube.obj");
    let out = view(
        &x.display,
        &scene,
        &[
            "--view-size",
            "240x180",
            "--frames",
            "1",
            "--open",
            bad.to_str().unwrap(),
            "--screenshot",
            shot.to_str().unwrap(),
            "--screenshot-layout",
            layout.to_str().unwrap(),
        ],
    );
    succeed("pinhole view", &out);
    let l = read_json(&layout);
    let error = l["load_error"]
        .as_str()
        .unwrap_or_else(|| panic!("no load error in {l}"));
    assert!(error.contains("broken.obj"), "{error}");
    assert_eq!(
        l["scene"].as_str().unwrap(),
        scene.to_str().unwrap(),
        "the old scene stays"
    );
    assert_eq!(l["idle_casts"], 0);

    // And a good one replaces it.
    let good = scene_file("ray/snowman.ray");
    let out = view(
        &x.display,
        &scene,
        &[
            "--view-size",
            "240x180",
            "--frames",
            "1",
            "--open",
            good.to_str().unwrap(),
            "--screenshot-layout",
            layout.to_str().unwrap(),
        ],
    );
    succeed("pinhole view", &out);
    let l = read_json(&layout);
    assert!(l["load_error"].is_null(), "{l}");
    assert_eq!(l["scene"].as_str().unwrap(), good.to_str().unwrap());
}

#[test]
fn a_lost_device_is_replaced_not_a_crash() {
    let _one = XVFB.lock().unwrap_or_else(|p| p.into_inner());
    let Some(x) = Xvfb::start() else { return };
    let dir = outdir("lost-device");
    let layout = dir.join("layout.json");
    let out = view_with(
        &x.display,
        &scene_file("meshes/cube.obj"),
        &[
            "--view-size",
            "240x180",
            "--frames",
            "3",
            "--screenshot-layout",
            layout.to_str().unwrap(),
        ],
        // Destroy the device before the second cast of the first window.
        &[("PINHOLE_VIEWER_LOSE_DEVICE_AFTER", "1")],
    );
    succeed("pinhole view", &out);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("device was lost") && err.contains("new device"),
        "{err}"
    );
    assert!(!err.contains("panicked"), "{err}");
    let l = read_json(&layout);
    assert_eq!(l["device_losses"], 1, "{l}");
    assert_eq!(
        l["frames"]["count"], 3,
        "the script ran again on the new device: {l}"
    );
}

/// Two scripted frames of `scene` in a 320×240 3D area with `extra` flags: the screenshot
/// `dir/name.png` and its layout `dir/name.json`.
fn scripted_shot(
    x: &Xvfb,
    dir: &Path,
    scene: &Path,
    name: &str,
    extra: &[&str],
) -> (image::RgbaImage, serde_json::Value) {
    let png = dir.join(format!("{name}.png"));
    let layout = dir.join(format!("{name}.json"));
    let mut args = vec![
        "--view-size",
        "320x240",
        "--frames",
        "2",
        "--screenshot",
        png.to_str().unwrap(),
        "--screenshot-layout",
        layout.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    let out = view(&x.display, scene, &args);
    succeed(&format!("pinhole view {}", extra.join(" ")), &out);
    (rgba(&png), read_json(&layout))
}

/// `--hide-panel` gives the whole window to the 3D area, still the exact `pinhole render` image;
/// `--overlay` draws the frame-rate overlay over its top right corner and nowhere else.
#[test]
fn the_panel_hides_and_the_overlay_shows() {
    let _one = XVFB.lock().unwrap_or_else(|p| p.into_inner());
    let Some(x) = Xvfb::start() else { return };
    let dir = outdir("hide-panel");
    let scene = scene_file("ray/snowman.ray");
    let shot = |name: &str, extra: &[&str]| {
        let mut args = vec!["--hide-panel"];
        args.extend_from_slice(extra);
        scripted_shot(&x, &dir, &scene, name, &args)
    };
    let (img, l) = shot("hidden", &[]);
    assert_eq!(l["image_rect"]["x"], 0, "no panel beside the 3D area: {l}");
    assert_eq!(l["image_rect"]["y"], 0, "{l}");
    assert_eq!(l["render_size"], serde_json::json!([320, 240]));
    assert_eq!(
        [img.width(), img.height()],
        [320, 240],
        "the window is the 3D area"
    );
    let (window, w, h) = crop(&img, &l);
    let expected = headless(&scene, &l, &dir.join("headless.png"));
    assert_images_close(
        "hidden-panel-vs-headless",
        &window,
        expected.as_raw(),
        w,
        h,
        1,
        0.001,
    );

    let (with_overlay, l2) = shot("overlay", &["--overlay"]);
    let (over, _, _) = crop(&with_overlay, &l2);
    let changed: Vec<(u32, u32)> = over
        .chunks(4)
        .zip(window.chunks(4))
        .enumerate()
        .filter(|(_, (a, b))| a[..3] != b[..3])
        .map(|(i, _)| (i as u32 % w, i as u32 / w))
        .collect();
    assert!(
        changed.len() > 200,
        "the overlay is drawn: {} pixels changed",
        changed.len()
    );
    assert!(
        changed.iter().all(|&(px, py)| px >= w / 3 && py < h / 2),
        "the overlay stays in the top right corner"
    );
}

/// The side panel is drawn into its texture when it changes, not every frame: idle frames draw it
/// at most once (the last cast's figures reach it a frame late), and what the window shows of it
/// is what egui draws there without the cache (`--no-panel-cache`), at the same place.
#[test]
fn the_panel_is_drawn_again_only_when_it_changes() {
    let _one = XVFB.lock().unwrap_or_else(|p| p.into_inner());
    let Some(x) = Xvfb::start() else { return };
    let dir = outdir("panel-cache");
    let scene = scene_file("ray/snowman.ray");
    let shot = |name: &str, extra: &[&str]| scripted_shot(&x, &dir, &scene, name, extra);
    let (cached, l) = shot("cached", &[]);
    let draws = l["panel_draws"].as_u64().unwrap();
    assert!(draws >= 1, "the panel went through its texture: {l}");
    assert!(
        l["idle_panel_draws"].as_u64().unwrap() <= 1,
        "idle frames do not draw the panel again: {l}"
    );
    let (direct, l2) = shot("direct", &["--no-panel-cache"]);
    assert_eq!(l2["panel_draws"], 0, "no texture without the cache: {l2}");
    assert_eq!(
        [cached.width(), cached.height()],
        [direct.width(), direct.height()]
    );
    // The panel's top rows (title, buttons, scene path) hold no figure that changes from run to
    // run; below them come the frame times.
    let panel_width = l["image_rect"]["x"].as_u64().unwrap() as u32;
    assert!(panel_width > 200, "the panel is beside the 3D area: {l}");
    let rows = 60;
    let differ = (0..rows)
        .flat_map(|y| (0..panel_width).map(move |x| (x, y)))
        .filter(|&(x, y)| cached.get_pixel(x, y) != direct.get_pixel(x, y))
        .count();
    assert_eq!(
        differ, 0,
        "pixels of the panel's top {rows} rows that differ with and without the cache"
    );
    let background = (0..rows)
        .flat_map(|y| (0..panel_width).map(move |x| (x, y)))
        .filter(|&(x, y)| cached.get_pixel(x, y) != cached.get_pixel(0, 0))
        .count();
    assert!(
        background > 300,
        "the top rows hold text ({background} pixels)"
    );
}

#[test]
fn failures_exit_non_zero_with_a_message() {
    // None of these gets as far as a window.
    let missing = root().join("target").join("no-such-scene.obj");
    let o = pinhole()
        .args(["view", missing.to_str().unwrap(), "--frames", "1"])
        .env_remove("DISPLAY")
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(1));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("no-such-scene.obj"), "{err}");

    let dir = outdir("bad-path");
    let path = dir.join("path.json");
    std::fs::write(
        &path,
        r#"[{"eye": [0, 0, 1], "look_at": [0, 0, 1], "fov": 40}]"#,
    )
    .unwrap();
    let o = pinhole()
        .arg("view")
        .arg(scene_file("meshes/cube.obj"))
        .args(["--frames", "2", "--camera-path", path.to_str().unwrap()])
        .env_remove("DISPLAY")
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(1));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("keyframe 0") && err.contains("coincide"),
        "{err}"
    );

    let o = pinhole()
        .arg("view")
        .arg(scene_file("meshes/cube.obj"))
        .args(["--screenshot", "x.png"])
        .output()
        .unwrap();
    assert!(!o.status.success(), "--screenshot needs --frames");
}

#[test]
fn no_display_is_an_error_not_a_crash() {
    let o = pinhole()
        .arg("view")
        .arg(scene_file("meshes/cube.obj"))
        .args(["--frames", "1"])
        .env_remove("DISPLAY")
        .env_remove("WAYLAND_DISPLAY")
        .output()
        .unwrap();
    assert_eq!(
        o.status.code(),
        Some(1),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("could not open the viewer window"), "{err}");
}
