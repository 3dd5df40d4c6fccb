//! Helpers shared by the integration tests.
#![allow(dead_code)] // each test binary uses its own subset

use pinhole::accel::{AccelChoice, AccelKind, BuildParams, SceneAccel};
use pinhole::gpu::Gpu;
use pinhole::reference::{self, Agreement};
use pinhole::render::{Caster, RenderOptions};
use pinhole::scene::Scene;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

/// The repository root.
pub fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// A file under `../shared/`, or `None` after saying plainly that the test is skipped.
///
/// A clone without `../shared` still passes its tests; CI has the folder, so there these run.
pub fn shared(rel: &str) -> Option<PathBuf> {
    let p = root().join("..").join("shared").join(rel);
    if p.exists() {
        Some(p)
    } else {
        skipped(&format!(
            "{} is absent (tests that read ../shared run where it exists, as in CI)",
            p.display()
        ));
        None
    }
}

/// Say that a test is skipped, and why, where `cargo test` shows it: straight to the stderr
/// handle, past the harness's capture of `eprintln!` (which hides a passing test's output).
pub fn skipped(why: &str) {
    use std::io::Write;
    let _ = writeln!(std::io::stderr(), "SKIPPED: {why}");
}

/// A file under `scenes/`.
pub fn scene_file(rel: &str) -> PathBuf {
    root().join("scenes").join(rel)
}

/// The one device every GPU test shares, as the command line and the viewer would create it.
///
/// No adapter is a failure, not a skip: the tests are meant to run on lavapipe at least.
pub fn gpu() -> &'static Gpu {
    static GPU: OnceLock<Gpu> = OnceLock::new();
    GPU.get_or_init(|| {
        quiet_lavapipe();
        Gpu::new().unwrap_or_else(|e| panic!("{e}"))
    })
}

/// A private XDG_RUNTIME_DIR for lavapipe, which complains on every start where there is none:
/// one folder a user, made once and reused by every test process and every `pinhole` it starts
/// (one folder a process left thousands of them in the temporary directory).
pub fn xdg_runtime_dir() -> PathBuf {
    // SAFETY: getuid has no preconditions and cannot fail.
    #[cfg(unix)]
    let user = unsafe { libc::getuid() }.to_string();
    #[cfg(not(unix))]
    let user = "user";
    let dir = std::env::temp_dir().join(format!("pinhole-test-xdg-{user}"));
    let _ = std::fs::create_dir_all(&dir);
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        let _ = std::fs::set_permissions(&dir, std::fs::Permissions::from_mode(0o700));
    }
    dir
}

/// A fresh temporary directory named `prefix…`, removed with everything in it when dropped.
pub fn tempdir(prefix: &str) -> tempfile::TempDir {
    tempfile::Builder::new().prefix(prefix).tempdir().unwrap()
}

/// Lavapipe complains about a missing XDG_RUNTIME_DIR on every start; give it a private one.
fn quiet_lavapipe() {
    if std::env::var_os("XDG_RUNTIME_DIR").is_none() {
        let dir = xdg_runtime_dir();
        // SAFETY: called once, from the first test to need the GPU, before wgpu starts threads.
        unsafe { std::env::set_var("XDG_RUNTIME_DIR", dir) };
    }
}

/// Default render options at the given size.
pub fn opts(width: u32, height: u32) -> RenderOptions {
    RenderOptions {
        width,
        height,
        ..Default::default()
    }
}

/// Render `scene` on the GPU with AOVs and in f64 on the CPU with the same camera; compare.
pub fn gpu_vs_cpu(scene: &Scene, opts: &RenderOptions) -> Agreement {
    let g = gpu();
    let mut caster = Caster::new(&g.device, &g.queue, scene).unwrap_or_else(|e| panic!("{e}"));
    let camera = opts
        .camera
        .unwrap_or(scene.camera)
        .frame(opts.width, opts.height);
    let reference = reference::Reference::new(scene, &caster.scene.prepared.accel).render(&camera);
    let a = pinhole::bench::accuracy(&g.device, &g.queue, &mut caster, scene, opts, &reference)
        .unwrap_or_else(|e| panic!("{e}"));
    g.errors
        .check("test render")
        .unwrap_or_else(|e| panic!("{e}"));
    a
}

/// Render `scene` on the GPU with every acceleration structure and compare each with one f64
/// reference image, cast through the reference's own BVH walk (itself checked against brute
/// force), so that a structure's GPU traversal is checked against an independent one.
pub fn gpu_vs_cpu_every_accel(scene: &Scene, opts: &RenderOptions) -> Vec<(AccelKind, Agreement)> {
    let g = gpu();
    let camera = opts
        .camera
        .unwrap_or(scene.camera)
        .frame(opts.width, opts.height);
    let bvh = SceneAccel::build(scene, AccelChoice::Bvh, &BuildParams::default());
    let reference = reference::Reference::new(scene, &bvh).render(&camera);
    AccelKind::ALL
        .into_iter()
        .map(|kind| {
            let mut caster = Caster::with_accel(
                &g.device,
                &g.queue,
                scene,
                kind.into(),
                &BuildParams::default(),
            )
            .unwrap_or_else(|e| panic!("{kind}: {e}"));
            let a =
                pinhole::bench::accuracy(&g.device, &g.queue, &mut caster, scene, opts, &reference)
                    .unwrap_or_else(|e| panic!("{kind}: {e}"));
            // The counting kernel proves the builder's stack bound: no push was refused.
            let c = pinhole::bench::counters(&g.device, &g.queue, &mut caster, scene, opts)
                .unwrap_or_else(|e| panic!("{kind}: {e}"));
            assert_eq!(
                c.stack_overflows, 0,
                "{kind}: a traversal stack overflowed: {c:?}"
            );
            assert!(c.stack_max <= c.stack_bound, "{kind}: {c:?}");
            g.errors
                .check("test render")
                .unwrap_or_else(|e| panic!("{kind}: {e}"));
            (kind, a)
        })
        .collect()
}

/// Assert the agreement the issue asks for: hit/miss and primitive equal on at least
/// `min_agree` of the pixels, median relative t error at most `max_p50`.
pub fn assert_agrees(name: &str, a: &Agreement, min_agree: f64, max_p50: f64) {
    eprintln!("{name}: {a:?}");
    assert!(
        a.agree_fraction >= min_agree,
        "{name}: only {:.5}% of pixels agree with the f64 reference (need {:.3}%): {a:?}",
        a.agree_fraction * 100.0,
        min_agree * 100.0
    );
    assert!(
        a.rel_t_p50 <= max_p50,
        "{name}: median relative t error {:.3e} > {max_p50:.0e}",
        a.rel_t_p50
    );
}

/// Compare two rgba8 images: the fraction of pixels whose largest channel difference exceeds
/// `tolerance` (0..255). On failure of `max_bad_fraction`, writes `<name>-actual.png` and
/// `<name>-diff.png` into the target directory and panics naming them.
pub fn assert_images_close(
    name: &str,
    actual: &[u8],
    expected: &[u8],
    width: u32,
    height: u32,
    tolerance: u8,
    max_bad_fraction: f64,
) {
    assert_eq!(actual.len(), expected.len(), "{name}: image sizes differ");
    let mut bad = 0usize;
    let mut diff = vec![0u8; actual.len()];
    for (i, (a, e)) in actual.chunks(4).zip(expected.chunks(4)).enumerate() {
        let d = a
            .iter()
            .zip(e)
            .take(3)
            .map(|(x, y)| x.abs_diff(*y))
            .max()
            .unwrap_or(0);
        if d > tolerance {
            bad += 1;
        }
        let v = d.saturating_mul(4);
        diff[i * 4..i * 4 + 4].copy_from_slice(&[v, v, v, 255]);
    }
    let frac = bad as f64 / (width as f64 * height as f64);
    if frac > max_bad_fraction {
        let dir = root().join("target").join("test-images");
        std::fs::create_dir_all(&dir).unwrap();
        let a = dir.join(format!("{name}-actual.png"));
        let d = dir.join(format!("{name}-diff.png"));
        pinhole::output::write_png(&a, width, height, actual).unwrap();
        pinhole::output::write_png(&d, width, height, &diff).unwrap();
        panic!(
            "{name}: {:.3}% of pixels differ by more than {tolerance}/255 (allowed {:.3}%); wrote {} and {}",
            frac * 100.0,
            max_bad_fraction * 100.0,
            a.display(),
            d.display()
        );
    }
}

/// `scene` built with `accel` and the `precision` strategy for an eye at `eye`, uploaded to the
/// shared device.
pub fn upload(
    scene: &Scene,
    accel: AccelKind,
    precision: pinhole::precision::Precision,
    eye: glam::DVec3,
) -> Caster {
    let g = gpu();
    let prepared = pinhole::gpu::pack::Prepared::with_precision(
        scene,
        accel.into(),
        &BuildParams::default(),
        precision,
        eye,
    );
    Caster::from_prepared(&g.device, &g.queue, prepared).unwrap_or_else(|e| panic!("{e}"))
}

/// A scene of `shapes` with one default material, for probing shapes one by one.
pub fn scene_of(shapes: Vec<pinhole::scene::Geometry>) -> Scene {
    let mut s = Scene::empty(Path::new("probe"));
    s.materials.push(pinhole::scene::Material::default());
    s.shapes = shapes
        .into_iter()
        .map(|geometry| pinhole::scene::Shape {
            geometry,
            material: 0,
            source: None,
        })
        .collect();
    s
}

/// Load a scene or fail the test with the loader's message.
pub fn load(path: &Path) -> Scene {
    Scene::load(path).unwrap_or_else(|e| panic!("{e}"))
}
