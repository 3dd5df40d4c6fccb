//! Benchmarks, run by `pinhole bench`: GPU time per frame (median over repeats after a
//! warm-up), BVH build time, the specialised kernel against the generic one, the intersection
//! methods against each other with their error against the f64 reference, and Embree
//! (`../shared/tools/embree_cast.cpp`) on the same rays.
//!
//! Everything reported is measured in the same process run, side by side, so that ratios hold
//! on a noisy shared machine.

use crate::Methods;
use crate::accel::{AccelChoice, AccelKind, AccelStats, AutoReport, BuildParams};
use crate::gpu::GpuError;
use crate::gpu::kernel::{Entry, ShadeMode};
use crate::gpu::pack::Prepared;
use crate::reference::{self, Agreement};
use crate::render::{Caster, RenderOptions};
use crate::scene::Scene;
use std::path::Path;
use std::process::Command;
use std::time::Instant;

/// The median of `v` (mean of the middle two for even lengths); NaN for none.
pub fn median(v: &[f64]) -> f64 {
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    let n = s.len();
    if n == 0 {
        f64::NAN
    } else if n % 2 == 1 {
        s[n / 2]
    } else {
        (s[n / 2 - 1] + s[n / 2]) * 0.5
    }
}

/// GPU timings of one kernel on one scene.
#[derive(Clone, Debug, serde::Serialize)]
pub struct KernelTiming {
    /// What was measured.
    pub label: String,
    /// The kernel's name.
    pub kernel: String,
    /// Shader module + pipeline creation + first dispatch.
    pub compile_ms: f64,
    /// GPU time of each timed frame.
    pub frames_ms: Vec<f64>,
    /// Their median.
    pub median_ms: f64,
    /// Rays per second at the median.
    pub mrays_per_s: f64,
    /// Agreement with the f64 reference, where it was measured.
    pub accuracy: Option<Agreement>,
}

/// How many frames to run: `warmup` untimed, then `repeat` timed.
#[derive(Clone, Copy, Debug)]
pub struct Runs {
    /// Untimed frames first (drivers compile lazily, caches warm up).
    pub warmup: usize,
    /// Timed frames; the median is reported.
    pub repeat: usize,
}

/// Time `runs.repeat` frames after `runs.warmup` untimed ones.
pub fn time_frames(
    device: &wgpu::Device,
    queue: &wgpu::Queue,
    caster: &mut Caster,
    scene: &Scene,
    opts: &RenderOptions,
    runs: Runs,
    label: &str,
) -> Result<KernelTiming, GpuError> {
    let Runs { warmup, repeat } = runs;
    let target = crate::gpu::renderer::Target::new(device, opts.width, opts.height, opts.aov)?;
    let params = caster.params(scene, opts);
    let spec = caster
        .scene
        .prepared
        .kernel_spec(Entry::Cast, opts.shade, opts.aov, opts.methods);
    for _ in 0..warmup {
        caster
            .renderer
            .cast(device, queue, &caster.scene, &target, &params)?;
    }
    let mut frames = Vec::with_capacity(repeat);
    for _ in 0..repeat.max(1) {
        frames.push(
            caster
                .renderer
                .cast(device, queue, &caster.scene, &target, &params)?
                .gpu_ms,
        );
    }
    let kernel = caster.renderer.kernel(device, &spec)?;
    let median_ms = median(&frames);
    Ok(KernelTiming {
        label: label.into(),
        kernel: kernel.name.clone(),
        compile_ms: *kernel.compile_ms.lock().unwrap_or_else(|p| p.into_inner()),
        frames_ms: frames,
        median_ms,
        mrays_per_s: opts.width as f64 * opts.height as f64 / (median_ms * 1e-3) / 1e6,
        accuracy: None,
    })
}

/// The GPU image with AOVs against the f64 reference for the same camera.
pub fn accuracy(
    device: &wgpu::Device,
    queue: &wgpu::Queue,
    caster: &mut Caster,
    scene: &Scene,
    opts: &RenderOptions,
    reference: &[Option<reference::RefHit>],
) -> Result<Agreement, GpuError> {
    let mut o = opts.clone();
    o.aov = true;
    let out = caster.render(device, queue, scene, &o)?;
    let rb = out.readback;
    let frame = o.camera.unwrap_or(scene.camera).frame(o.width, o.height);
    Ok(reference::compare_image(
        scene,
        &frame,
        rb.aov.as_deref().expect("aov requested"),
        rb.prim_ids.as_deref().expect("aov requested"),
        reference,
    ))
}

/// Traversal work per ray over a frame: steps (nodes or cells visited) and primitive tests.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize)]
pub struct Counters {
    /// Mean steps per ray.
    pub steps_mean: f64,
    /// Most steps of any ray.
    pub steps_max: u32,
    /// Mean primitive tests per ray.
    pub tests_mean: f64,
    /// Most primitive tests of any ray.
    pub tests_max: u32,
}

impl Counters {
    /// Summarise per-pixel (steps, tests) pairs.
    pub fn of(per_ray: &[[u32; 2]]) -> Counters {
        let n = per_ray.len().max(1) as f64;
        let sum = |i: usize| per_ray.iter().map(|c| c[i] as f64).sum::<f64>() / n;
        let max = |i: usize| per_ray.iter().map(|c| c[i]).max().unwrap_or(0);
        Counters {
            steps_mean: sum(0),
            steps_max: max(0),
            tests_mean: sum(1),
            tests_max: max(1),
        }
    }
}

/// Cast one frame with a counting kernel (untimed: counting costs time) and summarise.
pub fn counters(
    device: &wgpu::Device,
    queue: &wgpu::Queue,
    caster: &mut Caster,
    scene: &Scene,
    opts: &RenderOptions,
) -> Result<Counters, GpuError> {
    let o = RenderOptions {
        counters: true,
        ..opts.clone()
    };
    let out = caster.render(device, queue, scene, &o)?;
    Ok(Counters::of(
        out.readback.counters.as_deref().unwrap_or_default(),
    ))
}

/// One structure measured on one scene: `pinhole bench --accel`.
#[derive(Clone, Debug, serde::Serialize)]
pub struct AccelRun {
    /// The structure (the one `auto` picked, for `auto`).
    pub accel: AccelKind,
    /// Whether this row is `auto`'s, and what it weighed.
    pub auto: Option<AutoReport>,
    /// Build and packing times.
    pub build: BuildTimes,
    /// The structure's figures (GPU bytes, references per primitive, depth, ...).
    pub stats: AccelStats,
    /// Bytes of all the scene's buffers on the GPU (structure and primitives).
    pub scene_gpu_bytes: u64,
    /// GPU time per frame.
    pub timing: KernelTiming,
    /// Traversal work per ray.
    pub counters: Counters,
    /// What the build gave up.
    pub warnings: Vec<String>,
}

/// Build `choice` over `scene`, upload it, time frames, count work, and compare with the
/// reference hits if given.
#[allow(clippy::too_many_arguments)]
pub fn accel_run(
    device: &wgpu::Device,
    queue: &wgpu::Queue,
    scene: &Scene,
    choice: AccelChoice,
    params: &BuildParams,
    opts: &RenderOptions,
    runs: Runs,
    reference: Option<&[Option<reference::RefHit>]>,
) -> Result<AccelRun, GpuError> {
    let prepared = Prepared::with_accel(scene, choice, params);
    let kind = prepared.accel.kind();
    let auto = prepared.accel.auto.clone();
    let stats = prepared.accel.accel.stats();
    let warnings = prepared.accel.accel.warnings();
    // Builds again for the median; `auto` times the structure it picked.
    let build = build_ms(scene, kind, params, runs.repeat.clamp(1, 5));
    let mut caster = Caster::from_prepared(device, queue, prepared)?;
    let label = match &auto {
        Some(_) => format!("auto ({kind})"),
        None => kind.name().to_string(),
    };
    let mut timing = time_frames(device, queue, &mut caster, scene, opts, runs, &label)?;
    let counters = counters(device, queue, &mut caster, scene, opts)?;
    if let Some(r) = reference {
        timing.accuracy = Some(accuracy(device, queue, &mut caster, scene, opts, r)?);
    }
    Ok(AccelRun {
        accel: kind,
        auto,
        build,
        stats,
        scene_gpu_bytes: caster.scene.bytes,
        timing,
        counters,
        warnings,
    })
}

/// Median build and preparation times of one structure over `repeat` preparations.
pub fn build_ms(scene: &Scene, kind: AccelKind, params: &BuildParams, repeat: usize) -> BuildTimes {
    let mut build = Vec::new();
    let mut prepare = Vec::new();
    for _ in 0..repeat.max(1) {
        let start = Instant::now();
        let p = Prepared::with_accel(scene, kind.into(), params);
        prepare.push(start.elapsed().as_secs_f64() * 1e3);
        build.push(p.accel.build_ms);
        std::hint::black_box(p);
    }
    BuildTimes {
        accel: kind,
        build_ms: median(&build),
        prepare_ms: median(&prepare),
        runs: build.len(),
    }
}

/// Medians of repeated CPU-side preparations of a scene.
#[derive(Clone, Copy, Debug, serde::Serialize)]
pub struct BuildTimes {
    /// The structure built.
    pub accel: AccelKind,
    /// The build alone (including flattening to the GPU layout).
    pub build_ms: f64,
    /// All of [`Prepared::with_accel`]: the build plus packing the GPU arrays.
    pub prepare_ms: f64,
    /// How many preparations the medians are over.
    pub runs: usize,
}

/// One Embree run's figures, from `embree_cast`'s output line.
#[derive(Clone, Debug, serde::Serialize)]
pub struct EmbreeRun {
    /// `single` or `packet8`.
    pub mode: String,
    /// Rays per second (one repeat per process; the median is over processes).
    pub mrays_per_s: Vec<f64>,
    /// Their median.
    pub median_mrays_per_s: f64,
    /// Embree's build time (median).
    pub build_ms: f64,
    /// Threads it ran on.
    pub threads: usize,
}

/// Run `embree_cast` on `mesh` with the camera of `opts`, `repeat` times per mode.
///
/// The camera is passed as eye, look-at (eye + towards), up, and the vertical half angle θ with
/// tan θ the film's half height at distance 1: the same pixel-centre rays as the kernel's.
pub fn embree(
    binary: &Path,
    mesh: &Path,
    scene: &Scene,
    opts: &RenderOptions,
    repeat: usize,
    threads: usize,
    depth_out: Option<&Path>,
) -> Result<Vec<EmbreeRun>, String> {
    let cam = opts.camera.unwrap_or(scene.camera);
    let half_fov = cam.tan_half_fov(opts.height).atan().to_degrees();
    let at = cam.eye + cam.towards;
    let v = |x: glam::DVec3| [x.x, x.y, x.z].map(|c| format!("{c:.17e}"));
    let mut runs = Vec::new();
    for packet in [false, true] {
        let mut mrays = Vec::new();
        let mut builds = Vec::new();
        for i in 0..repeat.max(1) {
            let mut cmd = Command::new(binary);
            cmd.arg(mesh)
                .arg("--eye")
                .args(v(cam.eye))
                .arg("--at")
                .args(v(at))
                .arg("--up")
                .args(v(cam.up));
            cmd.arg("--half-fov").arg(format!("{half_fov:.17e}"));
            cmd.arg("--size")
                .arg(opts.width.to_string())
                .arg(opts.height.to_string());
            cmd.arg("--threads")
                .arg(threads.to_string())
                .arg("--repeat")
                .arg("1");
            if packet {
                cmd.arg("--packet");
            }
            if let (Some(d), false, 0) = (depth_out, packet, i) {
                cmd.arg("--depth").arg(d);
            }
            let out = cmd
                .output()
                .map_err(|e| format!("running {}: {e}", binary.display()))?;
            if !out.status.success() {
                return Err(format!(
                    "{} failed: {}",
                    binary.display(),
                    String::from_utf8_lossy(&out.stderr)
                ));
            }
            let line = String::from_utf8_lossy(&out.stdout).to_string();
            let field = |name: &str| -> Result<f64, String> {
                line.split_whitespace()
                    .find_map(|w| w.strip_prefix(name).and_then(|v| v.strip_prefix('=')))
                    .and_then(|v| v.parse().ok())
                    .ok_or_else(|| format!("no {name}= in embree output `{}`", line.trim()))
            };
            mrays.push(field("mrays_per_s")?);
            builds.push(field("build_s")? * 1e3);
        }
        runs.push(EmbreeRun {
            mode: if packet {
                "packet8".into()
            } else {
                "single".into()
            },
            median_mrays_per_s: median(&mrays),
            mrays_per_s: mrays,
            build_ms: median(&builds),
            threads,
        });
    }
    Ok(runs)
}

/// Compare a depth image from Embree (f32 per pixel, +∞ for a miss) with GPU AOV depths:
/// (pixels where hit/miss differ, median relative t difference where both hit).
pub fn compare_depth(embree: &[f32], gpu: &[f32]) -> (usize, f64, f64) {
    let mut mismatch = 0;
    let mut rel = Vec::new();
    for (&e, &g) in embree.iter().zip(gpu) {
        match (e.is_finite(), g.is_finite()) {
            (true, true) => rel.push(((g as f64 - e as f64) / e as f64).abs()),
            (false, false) => {}
            _ => mismatch += 1,
        }
    }
    let p50 = if rel.is_empty() { 0.0 } else { median(&rel) };
    let max = rel.iter().copied().fold(0.0, f64::max);
    (mismatch, p50, max)
}

/// Options for the shaded frames timed by `bench`.
pub fn shaded(opts: &RenderOptions) -> RenderOptions {
    RenderOptions {
        shade: ShadeMode::Shaded,
        aov: false,
        ..opts.clone()
    }
}

/// All method pairs that matter for `scene`: every triangle method if it has triangles, every
/// sphere method if it has spheres, else just the defaults.
pub fn method_variants(prepared: &Prepared) -> Vec<Methods> {
    use crate::geom::{SphereMethod as S, TriangleMethod as T};
    use crate::scene::Kind;
    let mut v = Vec::new();
    let tris = prepared.kinds.contains(&Kind::Triangle);
    // Ellipsoids always use the stable form in object space; only spheres have a choice.
    let spheres = prepared.kinds.contains(&Kind::Sphere);
    if tris {
        for t in [T::Lecture, T::Mt, T::Watertight] {
            v.push(Methods {
                triangle: t,
                sphere: S::default(),
            });
        }
    }
    if spheres {
        for s in [S::Algebraic, S::Geometric, S::Stable] {
            let m = Methods {
                triangle: T::default(),
                sphere: s,
            };
            if !v.contains(&m) {
                v.push(m);
            }
        }
    }
    if v.is_empty() {
        // Kinds with one routine only.
        v.push(Methods::default());
    }
    v
}
