//! Benchmarks, run by `pinhole bench`: for each scene of a [`Plan`] and each configuration
//! (acceleration structure, ray–triangle and ray–sphere routine, precision strategy, specialised
//! or generic kernel, BVH leaf size), the throughput (median of timed frames after a warm-up,
//! with min and max) and the error against the f64 reference, gathered into a typed
//! [`BenchReport`] that [`report`] writes as Markdown, CSV, JSON and a speed-against-error plot.
//! Embree (`../shared/tools/embree_cast.cpp`) can cast the same rays for comparison.
//!
//! Everything reported is measured in the same process run, side by side, so that ratios hold
//! on a noisy shared machine.

pub mod report;

use crate::Methods;
use crate::accel::{AccelChoice, AccelKind, AccelStats, BuildParams, SceneAccel};
use crate::error::Error;
use crate::geom::{SphereMethod, TriangleMethod};
use crate::gpu::GpuError;
use crate::gpu::pack::Prepared;
use crate::gpu::renderer::TimeSource;
use crate::precision::Precision;
use crate::reference::{self, Agreement, RefHit};
use crate::render::{Caster, RenderOptions};
use crate::scene::{Camera, FovSpan, Kind, Scene};
use glam::DVec3;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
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
    /// The kernel's name.
    pub kernel: String,
    /// Shader module + pipeline creation + first dispatch.
    pub compile_ms: f64,
    /// How the GPU time was measured (timestamp queries where the adapter has them).
    pub source: TimeSource,
    /// GPU time of each timed frame.
    pub frames_ms: Vec<f64>,
    /// Their median.
    pub median_ms: f64,
    /// The fastest frame.
    pub min_ms: f64,
    /// The slowest frame.
    pub max_ms: f64,
    /// Million rays per second at the median frame.
    pub mrays_per_s: f64,
    /// At the slowest frame.
    pub mrays_min: f64,
    /// At the fastest frame.
    pub mrays_max: f64,
    /// Pixels of a frame written as misses without a cast (they cannot see the scene's bounds,
    /// [`crate::gpu::renderer::cull_rect`], or they lie in a packet kernel's workgroup whose
    /// rays all miss, [`crate::gpu::entry::EntryTree::fill_record`]); they count as rays in the
    /// Mrays/s.
    pub culled_pixels: u64,
}

/// How many frames to run: `warmup` untimed, then `repeat` timed, in each of `rounds`.
#[derive(Clone, Copy, Debug, serde::Serialize)]
pub struct Runs {
    /// Untimed frames first (drivers compile lazily, caches warm up).
    pub warmup: usize,
    /// Timed frames per round; the median over all rounds is reported.
    pub repeat: usize,
    /// [`run`] times every configuration of a scene this many times in turn (1 for one
    /// measurement each), so that slow drifts of the machine are shared by all of them.
    pub rounds: usize,
}

/// Time `runs.repeat` frames after `runs.warmup` untimed ones.
pub fn time_frames(
    device: &wgpu::Device,
    queue: &wgpu::Queue,
    caster: &mut Caster,
    scene: &Scene,
    opts: &RenderOptions,
    runs: Runs,
) -> Result<KernelTiming, GpuError> {
    let Runs { warmup, repeat, .. } = runs;
    let target = crate::gpu::renderer::Target::new(device, opts.width, opts.height, opts.aov)?;
    let params = caster.params(scene, opts);
    for _ in 0..warmup {
        caster
            .renderer
            .cast(device, queue, &caster.scene, &target, &params)?;
    }
    let mut frames = Vec::with_capacity(repeat);
    let mut source = TimeSource::Timestamps;
    let mut culled = 0;
    for _ in 0..repeat.max(1) {
        let t = caster
            .renderer
            .cast(device, queue, &caster.scene, &target, &params)?;
        source = t.source;
        culled = t.culled;
        // The block entries are worked out on the same CPU before the frame's dispatches.
        frames.push(t.gpu_ms + t.entry_ms);
    }
    let kernel = caster
        .renderer
        .cast_kernel(device, &caster.scene, &target, &params)?;
    Ok(KernelTiming {
        culled_pixels: culled,
        ..KernelTiming::from_frames(
            kernel.name.clone(),
            *kernel.compile_ms.lock().unwrap_or_else(|p| p.into_inner()),
            source,
            frames,
            opts.width as f64 * opts.height as f64,
        )
    })
}

/// The GPU image with AOVs against the f64 reference for the same camera.
pub fn accuracy(
    device: &wgpu::Device,
    queue: &wgpu::Queue,
    caster: &mut Caster,
    scene: &Scene,
    opts: &RenderOptions,
    reference: &[Option<RefHit>],
) -> Result<Agreement, GpuError> {
    let mut o = opts.clone();
    o.aov = true;
    // Geometry only: the hits do not depend on shading, and shadow rays would only cost time
    // (colour has its own comparison, `colour_accuracy`).
    o.shadows = false;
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

/// What the kernel for `opts` shades, for the f64 shading to do the same.
pub fn shade_options(caster: &Caster, opts: &RenderOptions) -> reference::ShadeOptions {
    let full = opts.shade == crate::gpu::kernel::ShadeMode::Shaded;
    reference::ShadeOptions {
        specular: full && caster.scene.prepared.light_set.specular,
        shadows: full && opts.shadows,
    }
}

/// The GPU's colours (with AOVs, shaded as `opts` says) against the f64 shading of the
/// reference hits of the same camera.
pub fn colour_accuracy(
    device: &wgpu::Device,
    queue: &wgpu::Queue,
    caster: &mut Caster,
    scene: &Scene,
    opts: &RenderOptions,
    hits: &[Option<RefHit>],
) -> Result<reference::ColourAgreement, GpuError> {
    let o = RenderOptions {
        aov: true,
        ..opts.clone()
    };
    let out = caster.render(device, queue, scene, &o)?;
    let rb = out.readback;
    let frame = o.camera.unwrap_or(scene.camera).frame(o.width, o.height);
    let r = reference::Reference::new(scene, &caster.scene.prepared.accel);
    Ok(reference::compare_colour(
        &r,
        &frame,
        &rb.rgba,
        rb.aov.as_deref().expect("aov requested"),
        rb.prim_ids.as_deref().expect("aov requested"),
        hits,
        shade_options(caster, &o),
    ))
}

/// Traversal work per ray over a frame: steps (nodes or cells visited), primitive tests, and
/// the traversal stack against its bound.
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
    /// The deepest any ray's traversal stack got.
    pub stack_max: u32,
    /// The stack's size in the kernel, derived from the structure by its builder.
    pub stack_bound: u32,
    /// Pushes refused because the stack was full, over all rays: 0 unless a bound is wrong.
    pub stack_overflows: u64,
    /// Shadow rays cast, over all pixels (none where the surface faces away from a light,
    /// none for misses: the SPD convention).
    pub shadow_rays: u64,
    /// Those that met a blocker.
    pub shadow_blocked: u64,
}

impl KernelTiming {
    /// A kernel's figures over `frames` (ms each) of `rays` rays.
    pub fn from_frames(
        kernel: String,
        compile_ms: f64,
        source: TimeSource,
        frames: Vec<f64>,
        rays: f64,
    ) -> KernelTiming {
        let median_ms = median(&frames);
        let min_ms = frames.iter().copied().fold(f64::INFINITY, f64::min);
        let max_ms = frames.iter().copied().fold(0.0, f64::max);
        let mrays = |ms: f64| rays / (ms * 1e-3) / 1e6;
        KernelTiming {
            kernel,
            compile_ms,
            source,
            mrays_per_s: mrays(median_ms),
            mrays_min: mrays(max_ms),
            mrays_max: mrays(min_ms),
            frames_ms: frames,
            median_ms,
            min_ms,
            max_ms,
            culled_pixels: 0,
        }
    }

    /// The same kernel's figures over other `frames` of `rays` rays.
    pub fn with_frames(&self, frames: Vec<f64>, rays: f64) -> KernelTiming {
        KernelTiming {
            culled_pixels: self.culled_pixels,
            ..Self::from_frames(
                self.kernel.clone(),
                self.compile_ms,
                self.source,
                frames,
                rays,
            )
        }
    }
}

impl Counters {
    /// Summarise per-pixel (steps, tests, deepest stack, overflows, shadow rays, blocked)
    /// counts.
    pub fn of(per_ray: &[[u32; 8]], stack_bound: u32) -> Counters {
        let n = per_ray.len().max(1) as f64;
        let sum = |i: usize| per_ray.iter().map(|c| c[i] as f64).sum::<f64>() / n;
        let max = |i: usize| per_ray.iter().map(|c| c[i]).max().unwrap_or(0);
        Counters {
            steps_mean: sum(0),
            steps_max: max(0),
            tests_mean: sum(1),
            tests_max: max(1),
            stack_max: max(2),
            stack_bound,
            stack_overflows: per_ray.iter().map(|c| c[3] as u64).sum(),
            shadow_rays: per_ray.iter().map(|c| c[4] as u64).sum(),
            shadow_blocked: per_ray.iter().map(|c| c[5] as u64).sum(),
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
        caster.scene.prepared.stack_size,
    ))
}

/// One configuration: every choice that changes what the kernel computes or how fast.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, serde::Serialize)]
pub struct Config {
    /// Acceleration structure.
    pub accel: AccelKind,
    /// Ray–triangle routine.
    pub triangle: TriangleMethod,
    /// Ray–sphere routine.
    pub sphere: SphereMethod,
    /// Where the GPU's coordinates are measured from.
    pub precision: Precision,
    /// The generic kernel (every primitive kind compiled in) instead of the scene's own.
    pub generic: bool,
    /// BVH leaves of at most this many primitives ([`BuildParams::bvh_max_leaf`]).
    pub bvh_max_leaf: usize,
}

impl Default for Config {
    /// What `pinhole render` does by default.
    fn default() -> Self {
        Config {
            accel: AccelKind::Bvh,
            triangle: TriangleMethod::default(),
            sphere: SphereMethod::default(),
            precision: Precision::default(),
            generic: false,
            bvh_max_leaf: BuildParams::default().bvh_max_leaf,
        }
    }
}

impl Config {
    /// How this configuration differs from `base`, in words: `default`, or `grid`,
    /// `triangle mt`, `precision world`, `generic kernel`, `leaf ≤ 2`, joined by `, `.
    pub fn label(&self, base: &Config) -> String {
        let mut v = Vec::new();
        if self.accel != base.accel {
            v.push(self.accel.name().to_string());
        }
        if self.triangle != base.triangle {
            v.push(format!("triangle {}", self.triangle.name()));
        }
        if self.sphere != base.sphere {
            v.push(format!("sphere {}", self.sphere.name()));
        }
        if self.precision != base.precision {
            v.push(format!("precision {}", self.precision));
        }
        if self.generic != base.generic {
            v.push(
                if self.generic {
                    "generic kernel"
                } else {
                    "specialised kernel"
                }
                .into(),
            );
        }
        if self.bvh_max_leaf != base.bvh_max_leaf {
            v.push(format!("leaf ≤ {}", self.bvh_max_leaf));
        }
        if v.is_empty() {
            "default".into()
        } else {
            v.join(", ")
        }
    }

    fn methods(&self) -> Methods {
        Methods {
            triangle: self.triangle,
            sphere: self.sphere,
        }
    }

    /// What the CPU side of this configuration depends on (the kernel's routines do not).
    fn build_key(&self) -> BuildKey {
        (self.accel, self.precision, self.generic, self.bvh_max_leaf)
    }
}

/// What a configuration's CPU side (build and upload) depends on.
type BuildKey = (AccelKind, Precision, bool, usize);

/// What a [`Plan`] varies, one at a time, away from its base configuration.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, clap::ValueEnum, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Axis {
    /// Every acceleration structure.
    Accel,
    /// Every ray–triangle routine (scenes with triangles).
    Triangle,
    /// Every ray–sphere routine (scenes with spheres).
    Sphere,
    /// Every precision strategy.
    Precision,
    /// The generic kernel against the specialised one (on the BVH).
    Kernel,
    /// BVH leaf sizes ([`LEAF_SIZES`]).
    Leaf,
}

impl Axis {
    /// Every axis.
    pub const ALL: [Axis; 6] = [
        Axis::Accel,
        Axis::Triangle,
        Axis::Sphere,
        Axis::Precision,
        Axis::Kernel,
        Axis::Leaf,
    ];
}

/// The BVH leaf sizes [`Axis::Leaf`] measures.
pub const LEAF_SIZES: [usize; 4] = [1, 2, 4, 16];

/// The configurations to measure on a scene with `kinds`: `base` first, then each axis's other
/// values one at a time (an axis that cannot matter for the scene is left out: triangle routines
/// without triangles, leaf sizes away from the BVH).
pub fn configs(base: Config, vary: &[Axis], kinds: &[Kind]) -> Vec<Config> {
    let mut v = vec![base];
    let mut add = |c: Config| {
        if !v.contains(&c) {
            v.push(c);
        }
    };
    for axis in vary {
        match axis {
            Axis::Accel => AccelKind::ALL
                .into_iter()
                .for_each(|accel| add(Config { accel, ..base })),
            Axis::Triangle if kinds.contains(&Kind::Triangle) => TriangleMethod::ALL
                .into_iter()
                .for_each(|triangle| add(Config { triangle, ..base })),
            Axis::Sphere if kinds.contains(&Kind::Sphere) => SphereMethod::ALL
                .into_iter()
                .for_each(|sphere| add(Config { sphere, ..base })),
            Axis::Precision => Precision::ALL
                .into_iter()
                .for_each(|precision| add(Config { precision, ..base })),
            Axis::Kernel if base.accel == AccelKind::Bvh => add(Config {
                generic: true,
                ..base
            }),
            Axis::Leaf if base.accel == AccelKind::Bvh => {
                LEAF_SIZES.into_iter().for_each(|bvh_max_leaf| {
                    add(Config {
                        bvh_max_leaf,
                        ..base
                    })
                })
            }
            _ => {}
        }
    }
    v
}

/// A scene to measure: a file (or `gen:NAME`), moved by `offset`.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct SceneSpec {
    /// The file, or a generated scene's name.
    pub path: PathBuf,
    /// Where to move it (in f64, scene and camera, after loading).
    pub offset: [f64; 3],
    /// Read includes outside the scene's folder (`--allow-outside-includes`).
    #[serde(skip)]
    pub allow_outside_includes: bool,
    /// Camera overrides (`--eye`, `--look-at`, `--up`, `--fov`), applied after the move.
    pub camera: CameraOverride,
}

/// Command-line overrides of a scene's camera; the fields left `None` keep the scene's.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize)]
pub struct CameraOverride {
    /// Eye position.
    pub eye: Option<[f64; 3]>,
    /// Point to look at (sets the view direction).
    pub look_at: Option<[f64; 3]>,
    /// Up vector.
    pub up: Option<[f64; 3]>,
    /// Full vertical field of view in degrees, edge to edge.
    pub fov_deg: Option<f64>,
}

impl CameraOverride {
    /// `camera` with these overrides; the near plane (NFF `hither`) stays, as the flags move the
    /// camera, not the clipping.
    pub fn apply(&self, camera: Camera) -> Result<Camera, String> {
        if *self == CameraOverride::default() {
            return Ok(camera);
        }
        let c = camera;
        let eye = self.eye.map_or(c.eye, DVec3::from_array);
        let towards = self
            .look_at
            .map_or(c.towards, |at| DVec3::from_array(at) - eye);
        let up = self.up.map_or(c.up, DVec3::from_array);
        let (fov, span) = match self.fov_deg {
            Some(deg) => (deg.to_radians(), FovSpan::Edges),
            None => (c.fov_y, c.span),
        };
        let mut out = Camera::new(eye, towards, up, fov, span)
            .map_err(|m| format!("camera from the command line: {m}"))?;
        out.near = c.near;
        Ok(out)
    }
}

impl SceneSpec {
    /// Parse `PATH` or `PATH@X,Y,Z` (moved by X,Y,Z).
    pub fn parse(s: &str) -> Result<SceneSpec, String> {
        let (path, offset) = match s.rsplit_once('@') {
            Some((p, o)) => {
                let v = crate::scene::parse_xyz(o).map_err(|e| {
                    format!("`{s}`: expected PATH@X,Y,Z with three finite numbers ({e})")
                })?;
                (p, v.to_array())
            }
            None => (s, [0.0; 3]),
        };
        Ok(SceneSpec {
            path: PathBuf::from(path),
            offset,
            allow_outside_includes: false,
            camera: CameraOverride::default(),
        })
    }

    /// `PATH` or `PATH@X,Y,Z`, as parsed.
    pub fn label(&self) -> String {
        if self.offset == [0.0; 3] {
            self.path.display().to_string()
        } else {
            let [x, y, z] = self.offset;
            format!("{}@{x},{y},{z}", self.path.display())
        }
    }

    /// Load and move the scene.
    pub fn load(&self) -> Result<Scene, Error> {
        let options = crate::scene::LoadOptions {
            allow_outside_includes: self.allow_outside_includes,
            ..Default::default()
        };
        let mut scene = Scene::load_with(&self.path, &options)?;
        scene.translate(DVec3::from_array(self.offset));
        scene.camera = self
            .camera
            .apply(scene.camera)
            .map_err(|m| crate::error::SceneError::file(&self.path, m))?;
        Ok(scene)
    }
}

/// The scenes `pinhole bench` measures when given none: from `scenes/`, one of each kind of
/// input (meshes, NFF, `.ray`), and the hard cases far from the origin.
pub fn default_scenes() -> Vec<SceneSpec> {
    [
        "scenes/meshes/spot.obj",
        "scenes/nff/balls.nff",
        "scenes/nff/gears.nff",
        "scenes/ray/snowman.ray",
        "gen:sphere@148376,1234,-223423",
        "scenes/meshes/spot.obj@1000000,-1000000,1000000",
    ]
    .into_iter()
    .map(|s| SceneSpec::parse(s).expect("constant scene list parses"))
    .collect()
}

/// Everything `pinhole bench` is to measure.
#[derive(Clone, Debug, serde::Serialize)]
pub struct Plan {
    /// The scenes.
    pub scenes: Vec<SceneSpec>,
    /// The configuration the others vary from.
    pub base: Config,
    /// What to vary, one axis at a time.
    pub vary: Vec<Axis>,
    /// Image size; `None`: the scene's own (NFF `resolution`), else [`DEFAULT_SIZE`].
    pub size: Option<(u32, u32)>,
    /// Frames per configuration.
    pub runs: Runs,
    /// Build parameters other than the leaf size (which [`Config`] sets).
    pub params: BuildParams,
    /// Also cast each OBJ scene (unmoved) with Embree, in the base configuration's run.
    pub embree: Option<EmbreePlan>,
}

/// Running `embree_cast` beside pinhole.
#[derive(Clone, Debug, serde::Serialize)]
pub struct EmbreePlan {
    /// A built `embree_cast` (`../shared/tools/embree_cast.cpp`).
    pub binary: PathBuf,
    /// A built `embree_occluded` (`tools/embree_occluded.cpp`), to cast the kernel's shadow
    /// rays with `rtcOccluded1`.
    pub occluded: Option<PathBuf>,
    /// Threads it may use.
    pub threads: usize,
}

/// Embree's any-hit query on the very shadow rays pinhole's kernel casts for the frame.
#[derive(Clone, Debug, serde::Serialize)]
pub struct EmbreeOccluded {
    /// Shadow rays cast (rebuilt on the CPU from the frame's hits, as the kernel forms them).
    pub rays: usize,
    /// Those Embree found blocked.
    pub blocked: usize,
    /// Its rate, best of `repeat` runs (millions per second).
    pub mrays_per_s: f64,
    /// Its build, ms.
    pub build_ms: f64,
    /// Threads it ran on.
    pub threads: usize,
}

/// Embree on the same rays as the base configuration, measured between two runs of it.
#[derive(Clone, Debug, serde::Serialize)]
pub struct EmbreeComparison {
    /// Embree's runs, per mode.
    pub runs: Vec<EmbreeRun>,
    /// pinhole's base configuration timed again between Embree's runs, all rounds' frames.
    pub pinhole_again: KernelTiming,
    /// Pixels where Embree and pinhole disagree on hit or miss.
    pub hit_miss_differ: usize,
    /// Median relative difference of t where both hit.
    pub rel_t_p50: f64,
    /// Largest relative difference of t where both hit.
    pub rel_t_max: f64,
    /// The shadow rays through `rtcOccluded1`, if the plan has `embree_occluded`.
    pub occluded: Option<EmbreeOccluded>,
}

/// The image size of a bench frame when neither the plan nor the scene says.
pub const DEFAULT_SIZE: (u32, u32) = (640, 480);

impl Plan {
    /// The default plan over `scenes`: every axis; per configuration 2 warm-up frames, then
    /// 3 rounds of 3 timed frames (the median of 9).
    pub fn new(scenes: Vec<SceneSpec>) -> Plan {
        Plan {
            scenes,
            base: Config::default(),
            vary: Axis::ALL.to_vec(),
            size: None,
            runs: Runs {
                warmup: 2,
                repeat: 3,
                rounds: 3,
            },
            params: BuildParams::default(),
            embree: None,
        }
    }

    /// A smoke run of a few seconds: two scenes (a mesh and the far sphere) at 64×64, the
    /// precision strategies only, 5 frames after 1 in one round.
    pub fn quick() -> Plan {
        let d = default_scenes();
        Plan {
            scenes: vec![d[0].clone(), d[4].clone()],
            vary: vec![Axis::Precision],
            size: Some((64, 64)),
            runs: Runs {
                warmup: 1,
                repeat: 5,
                rounds: 1,
            },
            ..Plan::new(Vec::new())
        }
    }
}

/// One configuration measured on one scene.
#[derive(Clone, Debug, serde::Serialize)]
pub struct Row {
    /// How it differs from the plan's base configuration.
    pub label: String,
    /// The configuration.
    pub config: Config,
    /// The structure's build, in ms (one build).
    pub build_ms: f64,
    /// The structure's figures.
    pub accel_stats: AccelStats,
    /// What the build gave up.
    pub accel_warnings: Vec<String>,
    /// Bytes of all the scene's buffers on the GPU.
    pub gpu_bytes: u64,
    /// GPU time per frame.
    pub timing: KernelTiming,
    /// Traversal work per ray and the stack against its bound.
    pub counters: Counters,
    /// Error against the f64 reference.
    pub error: Agreement,
    /// The single error figure plotted: the larger of the fraction of pixels that disagree and
    /// the 99th-percentile relative t error.
    pub error_score: f64,
    /// Whether no other configuration of this scene is both faster and at most as wrong.
    pub pareto: bool,
    /// Primary and shadow rays timed apart (the base configuration of a scene whose frames
    /// cast shadow rays).
    pub shadows: Option<ShadowTiming>,
}

/// Shadow rays against primary rays, in one configuration: the row's frame (without shadow
/// rays) gives the primary rate, and the time shadow rays add to it gives theirs.
#[derive(Clone, Debug, serde::Serialize)]
pub struct ShadowTiming {
    /// The same configuration with shadow rays, timed in the same rounds.
    pub with: KernelTiming,
    /// Its traversal work per pixel, shadow rays included.
    pub counters: Counters,
    /// Shadow rays per frame (the counting frame).
    pub rays: u64,
    /// Those that met a blocker.
    pub blocked: u64,
    /// Primary rays per second, from the row's frame without shadows (millions).
    pub primary_mrays_per_s: f64,
    /// Shadow rays per second: their count over the median time they add (millions).
    pub shadow_mrays_per_s: f64,
}

/// One scene measured.
#[derive(Clone, Debug, serde::Serialize)]
pub struct SceneReport {
    /// What was asked for.
    pub spec: SceneSpec,
    /// Its label in tables and the plot (`PATH` or `PATH@X,Y,Z`).
    pub label: String,
    /// Primitives.
    pub primitives: usize,
    /// Primitives per kind.
    pub kinds: BTreeMap<String, usize>,
    /// Image width.
    pub width: u32,
    /// Image height.
    pub height: u32,
    /// Loading the file, in ms.
    pub load_ms: f64,
    /// The f64 CPU reference cast, in ms.
    pub reference_ms: f64,
    /// One row per configuration, the base first.
    pub rows: Vec<Row>,
    /// Embree on the same rays, if the plan asked and the scene is an unmoved OBJ file.
    pub embree: Option<EmbreeComparison>,
}

/// Everything `pinhole bench` measured: what [`report`] writes.
#[derive(Clone, Debug, serde::Serialize)]
pub struct BenchReport {
    /// The GPU adapter.
    pub adapter: String,
    /// CPU threads for builds and the reference.
    pub threads: usize,
    /// What was asked for.
    pub plan: Plan,
    /// Per scene.
    pub scenes: Vec<SceneReport>,
}

/// Progress of [`run`], for a progress bar.
#[derive(Clone, Debug)]
pub struct Progress {
    /// Configurations measured so far, over all scenes.
    pub done: usize,
    /// Configurations in all (grows as scenes are loaded and their kinds are known).
    pub total: usize,
    /// What is being measured now.
    pub what: String,
}

/// The error figure that [`Row::error_score`] and the plot use.
pub fn error_score(a: &Agreement) -> f64 {
    (1.0 - a.agree_fraction).max(a.rel_t_p99)
}

/// Mark the rows on the Pareto front of (higher throughput, lower error score).
pub fn mark_pareto(rows: &mut [Row]) {
    let points: Vec<(f64, f64)> = rows
        .iter()
        .map(|r| (r.timing.mrays_per_s, r.error_score))
        .collect();
    for (i, r) in rows.iter_mut().enumerate() {
        let (s, e) = points[i];
        r.pareto = !points
            .iter()
            .enumerate()
            .any(|(j, &(s2, e2))| j != i && s2 >= s && e2 <= e && (s2 > s || e2 < e));
    }
}

/// Measure every configuration of `plan` on every scene, side by side in this one process.
///
/// The reference for each scene is cast once, in f64 on the CPU through a BVH built in the
/// scene strategy's frame (whose boxes stay tight far from the origin), and every configuration
/// is compared with it.
pub fn run(
    device: &wgpu::Device,
    queue: &wgpu::Queue,
    adapter: &str,
    plan: &Plan,
    progress: &mut dyn FnMut(&Progress),
) -> Result<BenchReport, Error> {
    let mut scenes = Vec::new();
    let mut p = Progress {
        done: 0,
        total: plan.scenes.len(),
        what: String::new(),
    };
    for spec in &plan.scenes {
        let label = spec.label();
        p.what = format!("{label}: loading");
        progress(&p);
        let start = Instant::now();
        let scene = spec.load()?;
        let load_ms = ms_since(start);
        let kinds: Vec<Kind> = scene.kind_counts().iter().map(|(k, _)| *k).collect();
        let configs = configs(plan.base, &plan.vary, &kinds);
        // This scene's one placeholder becomes its configurations.
        p.total += configs.len() - 1;
        let (width, height) = plan.size.or(scene.resolution).unwrap_or(DEFAULT_SIZE);
        let opts = RenderOptions {
            width,
            height,
            camera: Some(scene.camera),
            ..Default::default()
        };
        p.what = format!("{label}: f64 reference");
        progress(&p);
        let start = Instant::now();
        let frame = scene.camera.frame(width, height);
        let ref_accel = SceneAccel::build_at(
            &scene,
            AccelChoice::Bvh,
            &BuildParams::default(),
            Precision::Scene.origin(&scene, scene.camera.eye),
        )
        .0;
        let reference = reference::Reference::new(&scene, &ref_accel).render(&frame);
        let reference_ms = ms_since(start);
        // Every distinct CPU side (structure, precision, kernel kind, leaf size) is built and
        // uploaded once and kept, so that the timing rounds below can visit every
        // configuration in turn.
        let mut built: Vec<(BuildKey, Caster, f64)> = Vec::new();
        let mut embree_cmp = None;
        let mut rows: Vec<Row> = Vec::with_capacity(configs.len());
        let mut frames: Vec<Vec<f64>> = vec![Vec::new(); configs.len()];
        // The base configuration with shadow rays, where it has them: timing and counts.
        let mut with: Option<(KernelTiming, Counters)> = None;
        let mut frames_with: Vec<f64> = Vec::new();
        // Every configuration is timed on primary rays (no shadow rays, which are the same
        // for all and would only blur the comparison); the base one also with them.
        let options = |c: &Config| RenderOptions {
            methods: c.methods(),
            shadows: false,
            ..opts.clone()
        };
        for (k, c) in configs.iter().enumerate() {
            let label = c.label(&plan.base);
            p.what = format!("{}: {label}", spec.label());
            progress(&p);
            let b = match built.iter().position(|b| b.0 == c.build_key()) {
                Some(b) => b,
                None => {
                    let params = BuildParams {
                        bvh_max_leaf: c.bvh_max_leaf,
                        ..plan.params
                    };
                    let origin = c.precision.origin(&scene, scene.camera.eye);
                    let prepared = if c.generic {
                        Prepared::generic_at(&scene, origin)
                    } else {
                        Prepared::at_origin(&scene, c.accel.into(), &params, origin)
                    };
                    let build_ms = prepared.accel.build_ms;
                    built.push((
                        c.build_key(),
                        Caster::from_prepared(device, queue, prepared)?,
                        build_ms,
                    ));
                    built.len() - 1
                }
            };
            let (_, caster, build_ms) = &mut built[b];
            let o = options(c);
            // The first round: compile, warm up, time; then count and compare (untimed).
            let timing = time_frames(device, queue, caster, &scene, &o, plan.runs)?;
            frames[k] = timing.frames_ms.clone();
            let counters = counters(device, queue, caster, &scene, &o)?;
            let error = accuracy(device, queue, caster, &scene, &o, &reference)?;
            let accel = &caster.scene.prepared.accel;
            rows.push(Row {
                label,
                config: *c,
                build_ms: *build_ms,
                accel_stats: accel.accel.stats(),
                accel_warnings: accel.accel.warnings(),
                gpu_bytes: caster.scene.bytes,
                timing,
                counters,
                error_score: error_score(&error),
                error,
                pareto: false,
                shadows: None,
            });
            if k == 0 {
                let on = RenderOptions {
                    shadows: true,
                    ..o.clone()
                };
                let c = self::counters(device, queue, caster, &scene, &on)?;
                if c.shadow_rays > 0 {
                    let t = time_frames(device, queue, caster, &scene, &on, plan.runs)?;
                    frames_with = t.frames_ms.clone();
                    with = Some((t, c));
                }
            }
            p.done += 1;
            if k == 0
                && let Some(e) = &plan.embree
                && spec.offset == [0.0; 3]
                && spec
                    .path
                    .extension()
                    .is_some_and(|x| x.eq_ignore_ascii_case("obj"))
            {
                p.what = format!("{}: Embree", spec.label());
                progress(&p);
                embree_cmp = Some(compare_embree(
                    device, queue, caster, &scene, &o, plan.runs, e,
                )?);
            }
        }
        // Further rounds visit every configuration in turn, so that a machine that slows down
        // or speeds up for a while (other load, clocks) moves every row alike, not one.
        for round in 1..plan.runs.rounds.max(1) {
            p.what = format!("{}: timing round {}", spec.label(), round + 1);
            progress(&p);
            for (k, c) in configs.iter().enumerate() {
                let b = built
                    .iter()
                    .position(|b| b.0 == c.build_key())
                    .expect("built in the first round");
                let again = Runs {
                    warmup: 1,
                    ..plan.runs
                };
                let t = time_frames(device, queue, &mut built[b].1, &scene, &options(c), again)?;
                frames[k].extend(t.frames_ms);
                if k == 0 && with.is_some() {
                    let on = RenderOptions {
                        shadows: true,
                        ..options(c)
                    };
                    let t = time_frames(device, queue, &mut built[b].1, &scene, &on, again)?;
                    frames_with.extend(t.frames_ms);
                }
            }
        }
        let rays = width as f64 * height as f64;
        for (row, f) in rows.iter_mut().zip(frames) {
            row.timing = row.timing.with_frames(f, rays);
        }
        if let (Some((w, c)), Some(base)) = (with, rows.first_mut()) {
            let w = w.with_frames(frames_with, rays);
            let added_ms = (w.median_ms - base.timing.median_ms).max(f64::MIN_POSITIVE);
            base.shadows = Some(ShadowTiming {
                primary_mrays_per_s: base.timing.mrays_per_s,
                shadow_mrays_per_s: c.shadow_rays as f64 / (added_ms * 1e-3) / 1e6,
                rays: c.shadow_rays,
                blocked: c.shadow_blocked,
                counters: c,
                with: w,
            });
        }
        drop(built);
        mark_pareto(&mut rows);
        scenes.push(SceneReport {
            spec: spec.clone(),
            label,
            primitives: scene.shapes.len(),
            kinds: scene.kinds_by_name(),
            width,
            height,
            load_ms,
            reference_ms,
            rows,
            embree: embree_cmp,
        });
    }
    p.what = "done".into();
    progress(&p);
    Ok(BenchReport {
        adapter: adapter.to_string(),
        threads: rayon::current_num_threads(),
        plan: plan.clone(),
        scenes,
    })
}

/// Cast the frame of `opts` with Embree, then with `caster` again, and compare their depths.
fn compare_embree(
    device: &wgpu::Device,
    queue: &wgpu::Queue,
    caster: &mut Caster,
    scene: &Scene,
    opts: &RenderOptions,
    runs: Runs,
    plan: &EmbreePlan,
) -> Result<EmbreeComparison, Error> {
    let depth =
        std::env::temp_dir().join(format!("pinhole-embree-depth-{}.f32", std::process::id()));
    let output = |m: String| Error::Output {
        path: plan.binary.clone(),
        message: m,
    };
    // Rounds of Embree single, pinhole, Embree packets, each ratio from a pinhole timing and the
    // Embree run just before or after it: on a machine whose speed drifts by tens of percent
    // within a minute, one Embree stretch against one pinhole stretch gave ratios that differed
    // by ×1.8 between two runs of the same binaries.
    let rounds = runs.repeat.max(1);
    let mut single = Vec::with_capacity(rounds);
    let mut packet = Vec::with_capacity(rounds);
    let mut timings: Vec<KernelTiming> = Vec::with_capacity(rounds);
    let embree = |packet: bool, depth_out: Option<&Path>| {
        embree_once(
            &plan.binary,
            &scene.path,
            scene,
            opts,
            packet,
            plan.threads,
            depth_out,
        )
        .map_err(output)
    };
    for i in 0..rounds {
        // Embree's depth image for the oracle, from the first single-ray run.
        single.push(embree(false, (i == 0).then_some(depth.as_path()))?);
        timings.push(time_frames(device, queue, caster, scene, opts, runs)?);
        packet.push(embree(true, None)?);
    }
    let pin: Vec<f64> = timings.iter().map(|t| t.mrays_per_s).collect();
    let runs_e = vec![
        EmbreeRun::from_rounds("single", &single, &pin, plan.threads),
        EmbreeRun::from_rounds("packet8", &packet, &pin, plan.threads),
    ];
    let last = timings.last().expect("at least one round");
    let pinhole_again = KernelTiming {
        culled_pixels: last.culled_pixels,
        ..KernelTiming::from_frames(
            last.kernel.clone(),
            last.compile_ms,
            last.source,
            timings.iter().flat_map(|t| t.frames_ms.clone()).collect(),
            opts.width as f64 * opts.height as f64,
        )
    };
    let bytes =
        std::fs::read(&depth).map_err(|e| output(format!("reading {}: {e}", depth.display())))?;
    let _ = std::fs::remove_file(&depth);
    let edepth: Vec<f32> = bytemuck::pod_collect_to_vec(&bytes);
    let o = RenderOptions {
        aov: true,
        ..opts.clone()
    };
    let out = caster.render(device, queue, scene, &o)?;
    let gdepth: Vec<f32> = out
        .readback
        .aov
        .as_ref()
        .map(|a| a.iter().map(|a| a.t).collect())
        .unwrap_or_default();
    let (hit_miss_differ, rel_t_p50, rel_t_max) = compare_depth(&edepth, &gdepth);
    let occluded = match &plan.occluded {
        Some(bin) => {
            let frame = o.camera.unwrap_or(scene.camera).frame(o.width, o.height);
            let rb = &out.readback;
            let rays = kernel_shadow_rays(
                scene,
                &caster.scene.prepared,
                &frame,
                rb.aov.as_deref().unwrap_or_default(),
                rb.prim_ids.as_deref().unwrap_or_default(),
            );
            Some(embree_occluded(
                bin,
                &scene.path,
                &rays,
                runs.repeat,
                plan.threads,
            )?)
        }
        None => None,
    };
    Ok(EmbreeComparison {
        runs: runs_e,
        pinhole_again,
        hit_miss_differ,
        rel_t_p50,
        rel_t_max,
        occluded,
    })
}

/// The shadow rays the kernel casts for a frame, rebuilt on the CPU from its hits (t, normal)
/// as `shade_surface` forms them, in f32: the hit point, Wächter & Binder's offset along the
/// facing normal, a ray per light the surface faces and that reaches it, limited at the light.
/// In world coordinates, as f32 `[origin, direction, t_max]`.
pub fn kernel_shadow_rays(
    scene: &Scene,
    prepared: &Prepared,
    frame: &crate::scene::CameraFrame,
    aov: &[crate::gpu::layout::GpuAov],
    ids: &[u32],
) -> Vec<[f32; 7]> {
    use crate::scene::Light;
    use glam::Vec3;
    let accel = &prepared.accel;
    let scale = accel.scale as f32;
    let eye = accel.to_frame(frame.eye).as_vec3();
    let lights: Vec<(Light, Vec3)> = scene
        .lights
        .iter()
        .map(|l| {
            let pos = match *l {
                Light::Point { position, .. } | Light::Spot { position, .. } => position,
                Light::Directional { .. } => DVec3::ZERO,
            };
            (*l, accel.to_frame(pos).as_vec3())
        })
        .collect();
    let mut rays = Vec::new();
    for (i, (a, &id)) in aov.iter().zip(ids).enumerate() {
        if id == u32::MAX {
            continue;
        }
        let w = frame.width as usize;
        let d = frame.direction((i % w) as u32, (i / w) as u32).as_vec3();
        let p = eye + d * (a.t * scale);
        let n = Vec3::from_array(a.normal);
        let n = if n.dot(d) > 0.0 { -n } else { n };
        let o = reference::offset_ray(p, n);
        let world = accel.to_world(o.as_dvec3()).as_vec3();
        for (l, pos) in &lights {
            let (to, dist, reaches) = match *l {
                Light::Directional { direction, color } => {
                    (-direction.as_vec3(), f32::MAX, color != DVec3::ZERO)
                }
                Light::Point { color, .. } => {
                    let v = *pos - p;
                    (v / v.length(), v.length(), color != DVec3::ZERO)
                }
                Light::Spot {
                    direction,
                    color,
                    cutoff,
                    ..
                } => {
                    let v = *pos - p;
                    let to = v / v.length();
                    let inside = (-to).dot(direction.as_vec3()) >= cutoff.cos() as f32;
                    (to, v.length(), inside && color != DVec3::ZERO)
                }
            };
            if reaches && n.dot(to) > 0.0 {
                let dist = if dist == f32::MAX { dist } else { dist / scale };
                rays.push([world.x, world.y, world.z, to.x, to.y, to.z, dist]);
            }
        }
    }
    rays
}

/// Cast `rays` with `embree_occluded` on `mesh`.
pub fn embree_occluded(
    binary: &Path,
    mesh: &Path,
    rays: &[[f32; 7]],
    repeat: usize,
    threads: usize,
) -> Result<EmbreeOccluded, Error> {
    let output = |m: String| Error::Output {
        path: binary.to_path_buf(),
        message: m,
    };
    let file = std::env::temp_dir().join(format!("pinhole-shadow-rays-{}.f32", std::process::id()));
    std::fs::write(&file, bytemuck::cast_slice(rays))
        .map_err(|e| output(format!("writing {}: {e}", file.display())))?;
    let out = Command::new(binary)
        .arg(mesh)
        .arg(&file)
        .args([
            "--threads",
            &threads.to_string(),
            "--repeat",
            &repeat.max(1).to_string(),
        ])
        .output()
        .map_err(|e| output(format!("running it: {e}")));
    let _ = std::fs::remove_file(&file);
    let out = out?;
    if !out.status.success() {
        return Err(output(format!(
            "failed: {}",
            String::from_utf8_lossy(&out.stderr).trim()
        )));
    }
    let line = String::from_utf8_lossy(&out.stdout).to_string();
    let field = |name: &str| -> Result<f64, Error> {
        line.split_whitespace()
            .find_map(|w| w.strip_prefix(name).and_then(|v| v.strip_prefix('=')))
            .and_then(|v| v.parse().ok())
            .ok_or_else(|| output(format!("no {name}= in `{}`", line.trim())))
    };
    Ok(EmbreeOccluded {
        rays: field("rays")? as usize,
        blocked: field("blocked")? as usize,
        mrays_per_s: field("mrays_per_s")?,
        build_ms: field("build_s")? * 1e3,
        threads,
    })
}

fn ms_since(start: Instant) -> f64 {
    start.elapsed().as_secs_f64() * 1e3
}

/// One Embree mode's figures, from `embree_cast`'s output lines, one process a round.
#[derive(Clone, Debug, serde::Serialize)]
pub struct EmbreeRun {
    /// `single` or `packet8`.
    pub mode: String,
    /// Rays per second (one repeat per process; the median is over processes).
    pub mrays_per_s: Vec<f64>,
    /// Their median.
    pub median_mrays_per_s: f64,
    /// pinhole's rate over Embree's, a round each: the pinhole timing of that round (its
    /// median frame) against this mode's run next to it.
    pub ratios: Vec<f64>,
    /// Their median: the figure to quote.
    pub median_ratio: f64,
    /// Embree's build time (median).
    pub build_ms: f64,
    /// Threads it ran on.
    pub threads: usize,
}

impl EmbreeRun {
    /// A mode's figures from its rounds' `(Mrays/s, build ms)` and pinhole's Mrays/s in the
    /// same rounds.
    pub fn from_rounds(
        mode: &str,
        runs: &[(f64, f64)],
        pinhole: &[f64],
        threads: usize,
    ) -> EmbreeRun {
        let mrays: Vec<f64> = runs.iter().map(|r| r.0).collect();
        let builds: Vec<f64> = runs.iter().map(|r| r.1).collect();
        let ratios: Vec<f64> = pinhole.iter().zip(&mrays).map(|(p, e)| p / e).collect();
        EmbreeRun {
            mode: mode.into(),
            median_mrays_per_s: median(&mrays),
            mrays_per_s: mrays,
            median_ratio: median(&ratios),
            ratios,
            build_ms: median(&builds),
            threads,
        }
    }
}

/// Run `embree_cast` once on `mesh` with the camera of `opts`, single rays or (`packet`) 8-wide
/// packets: its (Mrays/s, build ms). `depth_out`: where it writes its depth image.
///
/// The camera is passed as eye, look-at (eye + towards), up, and the vertical half angle θ with
/// tan θ the film's half height at distance 1: the same pixel-centre rays as the kernel's.
pub fn embree_once(
    binary: &Path,
    mesh: &Path,
    scene: &Scene,
    opts: &RenderOptions,
    packet: bool,
    threads: usize,
    depth_out: Option<&Path>,
) -> Result<(f64, f64), String> {
    let cam = opts.camera.unwrap_or(scene.camera);
    let half_fov = cam.tan_half_fov(opts.height).atan().to_degrees();
    let at = cam.eye + cam.towards;
    let v = |x: DVec3| [x.x, x.y, x.z].map(|c| format!("{c:.17e}"));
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
    if let Some(d) = depth_out {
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
    Ok((field("mrays_per_s")?, field("build_s")? * 1e3))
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
