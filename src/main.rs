//! The `pinhole` command line: render, info, bench and (with the `viewer` feature) view.

use anyhow::{Context, Result, bail};
use clap::{Args, Parser, Subcommand};
use glam::DVec3;
use pinhole::Methods;
use pinhole::accel::{AccelChoice, AccelKind, BuildParams};
use pinhole::bench::Axis;
use pinhole::geom::{SphereMethod, TriangleMethod};
use pinhole::gpu::kernel::{Entry, ShadeMode};
use pinhole::gpu::renderer::DEFAULT_TILE;
use pinhole::gpu::{Gpu, Walk};
use pinhole::precision::Precision;
use pinhole::render::{Caster, RenderOptions};
use pinhole::scene::{Camera, FovSpan, Scene};
use std::path::{Path, PathBuf};
use std::time::Instant;

#[derive(Parser)]
#[command(name = "pinhole", version, about = "A GPU compute-shader ray caster")]
struct Cli {
    /// More log output (-v: info, -vv: debug).
    #[arg(short, long, action = clap::ArgAction::Count, global = true)]
    verbose: u8,
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Render a scene to a PNG (and optionally AOVs and statistics).
    Render(RenderArgs),
    /// Describe a scene: primitives, bounds, acceleration structure, kernel.
    Info(InfoArgs),
    /// Measure: GPU time per frame, structure builds, the structures against each other,
    /// generic vs specialised kernel, methods, Embree.
    Bench(BenchArgs),
    /// Differential fuzzing: random small scenes of every primitive kind, cast on the GPU and
    /// in the f64 reference; reports rays that disagree beyond the f32 tolerance.
    FuzzDiff(FuzzDiffArgs),
    /// Fly through a scene in a window (W/A/S/D, Q/E, right mouse drag, scroll wheel, Home).
    #[cfg(feature = "viewer")]
    View(ViewArgs),
}

/// A three-component vector written `X,Y,Z`.
#[derive(Clone, Copy, Debug)]
struct V3(DVec3);

fn parse_v3(s: &str) -> Result<V3, String> {
    pinhole::scene::parse_xyz(s).map(V3)
}

#[cfg(feature = "viewer")]
fn parse_pixel(s: &str) -> Result<(u32, u32), String> {
    let (x, y) = s
        .split_once(',')
        .ok_or_else(|| format!("expected X,Y, found `{s}`"))?;
    let p = |v: &str| {
        v.trim()
            .parse::<u32>()
            .map_err(|_| format!("`{v}` is not a pixel coordinate"))
    };
    Ok((p(x)?, p(y)?))
}

fn parse_size(s: &str) -> Result<(u32, u32), String> {
    let (w, h) = s
        .split_once(['x', 'X'])
        .ok_or_else(|| format!("expected WxH, found `{s}`"))?;
    let p = |v: &str| {
        v.trim()
            .parse::<u32>()
            .ok()
            .filter(|&n| (1..=16384).contains(&n))
            .ok_or_else(|| format!("`{v}` is not a size between 1 and 16384"))
    };
    Ok((p(w)?, p(h)?))
}

/// Camera overrides, shared by `render`, `bench` and `view`.
#[derive(Args, Clone)]
struct CameraArgs {
    /// Eye position (overrides the scene's camera).
    #[arg(long, value_parser = parse_v3, allow_hyphen_values = true)]
    eye: Option<V3>,
    /// Point to look at (overrides the scene's view direction).
    #[arg(long, value_parser = parse_v3, allow_hyphen_values = true)]
    look_at: Option<V3>,
    /// Up vector.
    #[arg(long, value_parser = parse_v3, allow_hyphen_values = true)]
    up: Option<V3>,
    /// Full vertical field of view in degrees, from the top edge of the image to the bottom.
    #[arg(long)]
    fov: Option<f64>,
}

/// How the picture is made: colouring and intersection routines (render, bench and view).
#[derive(Args, Clone, Copy)]
struct LookArgs {
    /// Colouring: shaded, or a debug view.
    #[arg(long, value_enum, default_value_t = ShadeMode::Shaded)]
    shade: ShadeMode,
    /// Ray–triangle routine.
    #[arg(long, value_enum, default_value_t = TriangleMethod::default())]
    triangle: TriangleMethod,
    /// Ray–sphere routine.
    #[arg(long, value_enum, default_value_t = SphereMethod::default())]
    sphere: SphereMethod,
    /// Shadow rays in the shaded view (`off` to compare; `--shade lambert` also drops the
    /// highlights).
    #[arg(long, value_enum, default_value_t = OnOff::On)]
    shadows: OnOff,
}

/// A switch on the command line.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
enum OnOff {
    On,
    Off,
}

impl LookArgs {
    fn methods(&self) -> Methods {
        Methods {
            triangle: self.triangle,
            sphere: self.sphere,
        }
    }
}

/// Options shared by everything that casts rays.
#[derive(Args, Clone)]
struct CastArgs {
    /// Image size in pixels [default: the scene's own (NFF `resolution`), else 800x600].
    #[arg(long, value_parser = parse_size)]
    size: Option<(u32, u32)>,
    #[command(flatten)]
    camera: CameraArgs,
    #[command(flatten)]
    look: LookArgs,
    /// Tile edge in pixels: each tile is one dispatch and one submission.
    #[arg(long, default_value_t = DEFAULT_TILE)]
    tile: u32,
    /// How camera rays walk the BVH: `auto` (a subgroup's rays together where the image has
    /// at least one pixel for every 64 primitives and the device has subgroups, two rays a lane
    /// where its subgroups have 8 lanes and the image a pixel a primitive), `per-ray`, `packet`
    /// (one ray a lane) or `pair` (two; triangle-only scenes, else one). The image is the
    /// same.
    #[arg(long, value_enum, default_value_t = Walk::Auto)]
    walk: Walk,
    /// Cast every pixel, also those whose rays cannot reach the scene's bounds (by default those
    /// are filled as misses without a cast). The image is the same.
    #[arg(long)]
    no_cull: bool,
}

/// How the scene is prepared for the GPU: which acceleration structure, with its tunables, and
/// which precision strategy (render, info and view).
#[derive(Args, Clone, Copy)]
struct AccelArgs {
    /// Acceleration structure; `auto` picks the one with the lowest estimated cost.
    #[arg(long, value_enum, default_value_t = AccelChoice::Bvh)]
    accel: AccelChoice,
    /// Where the GPU's f32 coordinates are measured from: the world origin, the scene's
    /// centre, or the eye (see the README's "Precision").
    #[arg(long, value_enum, default_value_t = Precision::default())]
    precision: Precision,
    /// Uniform grid: cells per primitive (D in cells = D · N).
    #[arg(long, default_value_t = BuildParams::default().grid_density)]
    grid_density: f64,
}

impl AccelArgs {
    fn params(&self) -> Result<BuildParams> {
        if !(self.grid_density > 0.0 && self.grid_density <= 1000.0) {
            bail!(
                "--grid-density must be in (0, 1000], not {}",
                self.grid_density
            );
        }
        Ok(BuildParams {
            grid_density: self.grid_density,
            ..BuildParams::default()
        })
    }
}

/// Loading and moving a scene (render, info and view).
#[derive(Args, Clone, Copy)]
struct MoveArgs {
    /// Read includes (`#ray_file`, `mtllib`, glTF buffer URIs) from outside the scene file's
    /// folder too; without it they are refused, so that a scene cannot read other files.
    #[arg(long)]
    allow_outside_includes: bool,
    /// Move the scene and its camera by X,Y,Z (in f64, before anything else) to see how far
    /// from the origin precision holds. `--eye` and `--look-at` are in the moved coordinates.
    #[arg(long, value_parser = parse_v3, allow_hyphen_values = true)]
    offset: Option<V3>,
}

#[derive(Args)]
struct RenderArgs {
    /// Scene file (.ray, .nff, .obj, .ply, .gltf, .glb), or `gen:sphere` / `gen:quads`.
    scene: PathBuf,
    #[command(flatten)]
    moved: MoveArgs,
    /// Output PNG.
    #[arg(short, long, default_value = "out.png")]
    output: PathBuf,
    #[command(flatten)]
    cast: CastArgs,
    #[command(flatten)]
    accel: AccelArgs,
    /// Write depth.exr, normal.exr and primitive.exr into this directory.
    #[arg(long)]
    aov_dir: Option<PathBuf>,
    /// Write statistics as JSON to this file.
    #[arg(long)]
    stats: Option<PathBuf>,
    /// Exit 0 even when some rays did not finish (their pixels may be wrong); without it such a
    /// render writes its image, then fails with the count.
    #[arg(long)]
    allow_unfinished: bool,
}

#[derive(Args)]
struct InfoArgs {
    /// Scene file (.ray, .nff, .obj, .ply, .gltf, .glb), or `gen:sphere` / `gen:quads`.
    scene: PathBuf,
    #[command(flatten)]
    moved: MoveArgs,
    /// Print JSON instead of text.
    #[arg(long)]
    json: bool,
    /// Print the WGSL of the kernel this scene gets (shaded view) instead.
    #[arg(long)]
    wgsl: bool,
    #[command(flatten)]
    accel: AccelArgs,
}

#[derive(Args)]
struct BenchArgs {
    /// Scenes: PATH, or PATH@X,Y,Z to move it by X,Y,Z (`gen:sphere` and `gen:quads` are
    /// generated). None: the default set (see the README).
    scenes: Vec<String>,
    /// Write report.md, results.csv, results.json and speed_vs_error.svg/.png here.
    #[arg(long)]
    out: Option<PathBuf>,
    /// What to vary, one axis at a time, away from the base configuration (`--vary` alone:
    /// nothing, the base configuration only).
    #[arg(long, value_enum, value_delimiter = ',', num_args = 0.., default_values_t = Axis::ALL)]
    vary: Vec<Axis>,
    /// Base configuration: acceleration structure.
    #[arg(long, value_enum, default_value_t = AccelKind::Bvh)]
    accel: AccelKind,
    /// Base configuration: ray–triangle routine.
    #[arg(long, value_enum, default_value_t = TriangleMethod::default())]
    triangle: TriangleMethod,
    /// Base configuration: ray–sphere routine.
    #[arg(long, value_enum, default_value_t = SphereMethod::default())]
    sphere: SphereMethod,
    /// Base configuration: precision strategy.
    #[arg(long, value_enum, default_value_t = Precision::default())]
    precision: Precision,
    /// Image size [default: the scene's own (NFF `resolution`), else 640x480].
    #[arg(long, value_parser = parse_size)]
    size: Option<(u32, u32)>,
    /// Uniform grid: cells per primitive (D in cells = D · N).
    #[arg(long, default_value_t = BuildParams::default().grid_density)]
    grid_density: f64,
    /// Timed frames per configuration and round (the median over all rounds is reported;
    /// rounds × repeat must be at least 5).
    #[arg(long, default_value_t = 3)]
    repeat: usize,
    /// Rounds: every configuration of a scene is timed this many times in turn, so that the
    /// machine's slow drifts are shared by all of them.
    #[arg(long, default_value_t = 3)]
    rounds: usize,
    /// Untimed frames before the timed ones.
    #[arg(long, default_value_t = 2)]
    warmup: usize,
    /// A smoke run of a few seconds: two scenes at 64x64, the precision strategies only.
    #[arg(long, conflicts_with_all = ["scenes", "vary", "size"])]
    quick: bool,
    /// Path to a built `embree_cast` (../shared/tools/embree_cast.cpp): cast each unmoved OBJ
    /// scene with it too, in the base configuration's run.
    #[arg(long)]
    embree: Option<PathBuf>,
    /// Path to a built `embree_occluded` (tools/embree_occluded.cpp): with --embree, also cast
    /// the base configuration's shadow rays with Embree's any-hit query.
    #[arg(long, requires = "embree")]
    embree_occluded: Option<PathBuf>,
    /// Threads for Embree.
    #[arg(long, default_value_t = 2)]
    embree_threads: usize,
    /// Read includes (`#ray_file`, `mtllib`, glTF buffer URIs) from outside each scene file's
    /// folder too; without it they are refused, so that a scene cannot read other files.
    #[arg(long)]
    allow_outside_includes: bool,
    /// Camera overrides, for every scene of the run.
    #[command(flatten)]
    camera: CameraArgs,
}

#[cfg(feature = "viewer")]
#[derive(Args)]
struct ViewArgs {
    /// Scene file (.ray, .nff, .obj, .ply, .gltf, .glb), or `gen:sphere` / `gen:quads`.
    scene: PathBuf,
    #[command(flatten)]
    moved: MoveArgs,
    #[command(flatten)]
    accel: AccelArgs,
    /// Inner window size in points.
    #[arg(long, value_parser = parse_size, default_value = "1280x800")]
    window: (u32, u32),
    /// Size the window so that the 3D area is exactly WxH pixels (overrides --window).
    #[arg(long, value_parser = parse_size)]
    view_size: Option<(u32, u32)>,
    // Where to start instead of the scene's camera (Home returns here).
    #[command(flatten)]
    camera: CameraArgs,
    // The colouring and routines to start with.
    #[command(flatten)]
    look: LookArgs,
    /// Cast still frames at this fraction of the 3D area's resolution and scale up (0.1 to 1);
    /// moving frames get at most this.
    #[arg(long, default_value_t = 1.0)]
    scale: f32,
    /// While the camera moves, cast at the resolution that holds this frame interval (ms);
    /// 0 casts every frame at --scale.
    #[arg(long, default_value_t = pinhole::viewer::DEFAULT_TARGET_MS)]
    target_ms: f64,
    /// Scripted mode: cast this many frames (every one, moving or not), then close.
    #[arg(long)]
    frames: Option<u32>,
    /// Scripted mode: save a screenshot of the whole window here (PNG) before closing.
    #[arg(long, requires = "frames")]
    screenshot: Option<PathBuf>,
    /// Scripted mode: write where the 3D area sits in the screenshot and its camera (JSON).
    #[arg(long, requires = "frames")]
    screenshot_layout: Option<PathBuf>,
    /// Scripted mode: fly along this camera path (JSON list of {eye, look_at, up, fov}).
    #[arg(long, requires = "frames")]
    camera_path: Option<PathBuf>,
    /// Scripted mode: after the frames, open this scene as if typed into the path field.
    #[arg(long, requires = "frames")]
    open: Option<PathBuf>,
    /// Scripted mode: after the frames, pick pixel X,Y of the image on screen (as a left click
    /// would); the layout file reports the primitive, t, point and normal.
    #[arg(long, requires = "frames", value_parser = parse_pixel)]
    pick: Option<(u32, u32)>,
    /// Print each cast's GPU and wall time, and the medians at the end of a script.
    #[arg(long)]
    print_frame_times: bool,
    /// Start with the side panel hidden (Tab shows it).
    #[arg(long)]
    hide_panel: bool,
    /// Scripted mode: draw the frame-rate overlay too (off by default, so that screenshots
    /// compare with `pinhole render`).
    #[arg(long, requires = "frames")]
    overlay: bool,
    /// Let egui draw the side panel every frame, instead of drawing it into a texture when it
    /// changes and showing that texture (the default, which spares lavapipe's CPU); for
    /// comparison.
    #[arg(long)]
    no_panel_cache: bool,
}

#[cfg(feature = "viewer")]
fn view(a: &ViewArgs) -> Result<()> {
    use pinhole::viewer::{Script, ViewOptions, path::CameraPath};
    if !(a.scale > 0.0 && a.scale <= 1.0) {
        bail!("--scale must be in (0, 1], not {}", a.scale);
    }
    if !(a.target_ms.is_finite() && a.target_ms >= 0.0) {
        bail!("--target-ms must be 0 (off) or a positive number of milliseconds");
    }
    if a.frames == Some(0) {
        bail!("--frames must be at least 1");
    }
    let path = match &a.camera_path {
        Some(p) => Some(CameraPath::load(p).map_err(|e| anyhow::anyhow!(e))?),
        None => None,
    };
    let (scene, _) = load(&a.scene, &a.moved)?;
    let camera = Some(camera_from(&scene, &a.camera)?);
    let window = match a.view_size {
        // A first guess: the side panel's default width beside the view; the script corrects it.
        Some((w, h)) if !a.hide_panel => (w + 340, h),
        Some(size) => size,
        None => a.window,
    };
    let opts = ViewOptions {
        camera,
        window,
        view_size: a.view_size,
        shade: a.look.shade,
        methods: a.look.methods(),
        shadows: a.look.shadows == OnOff::On,
        accel: a.accel.accel,
        accel_params: a.accel.params()?,
        precision: a.accel.precision,
        offset: a.moved.offset.map(|V3(v)| v),
        scale: a.scale,
        target_ms: a.target_ms,
        print_frame_times: a.print_frame_times,
        hide_panel: a.hide_panel,
        overlay: a.overlay,
        panel_cache: !a.no_panel_cache,
        script: a.frames.map(|frames| Script {
            frames,
            screenshot: a.screenshot.clone(),
            layout: a.screenshot_layout.clone(),
            path,
            open: a.open.clone(),
            pick: a.pick,
        }),
    };
    pinhole::viewer::run(scene, opts)
}

fn bench(a: &BenchArgs) -> Result<()> {
    use pinhole::bench::{self, Config, EmbreePlan, Plan, SceneSpec};
    if a.repeat * a.rounds.max(1) < 5 {
        bail!("--repeat × --rounds must be at least 5 (the median of fewer frames is noise)");
    }
    let mut plan = if a.quick {
        Plan::quick()
    } else {
        let scenes = if a.scenes.is_empty() {
            bench::default_scenes()
        } else {
            a.scenes
                .iter()
                .map(|s| SceneSpec::parse(s).map_err(|e| anyhow::anyhow!(e)))
                .collect::<Result<Vec<_>>>()?
        };
        Plan {
            vary: a.vary.clone(),
            size: a.size,
            runs: bench::Runs {
                warmup: a.warmup,
                repeat: a.repeat,
                rounds: a.rounds.max(1),
            },
            ..Plan::new(scenes)
        }
    };
    for spec in &mut plan.scenes {
        spec.allow_outside_includes = a.allow_outside_includes;
        spec.camera = a.camera.overrides();
    }
    plan.base = Config {
        accel: a.accel,
        triangle: a.triangle,
        sphere: a.sphere,
        precision: a.precision,
        ..Config::default()
    };
    plan.params = AccelArgs {
        accel: AccelChoice::Bvh,
        precision: a.precision,
        grid_density: a.grid_density,
    }
    .params()?;
    plan.embree = a.embree.clone().map(|binary| EmbreePlan {
        binary,
        occluded: a.embree_occluded.clone(),
        threads: a.embree_threads,
    });
    let gpu = Gpu::new()?;
    let bar = indicatif::ProgressBar::new(plan.scenes.len() as u64);
    bar.set_style(
        indicatif::ProgressStyle::with_template("{elapsed:>4} [{bar:30}] {pos}/{len} {wide_msg}")
            .expect("constant template")
            .progress_chars("=> "),
    );
    let report = bench::run(
        &gpu.device,
        &gpu.queue,
        &gpu.adapter_name(),
        &plan,
        &mut |p| {
            bar.set_length(p.total as u64);
            bar.set_position(p.done as u64);
            bar.set_message(p.what.clone());
        },
    );
    bar.finish_and_clear();
    let report = report?;
    gpu.errors.check("benchmarking")?;
    println!(
        "adapter {}, {} CPU threads; per configuration {} untimed frames, then the median of {} rounds × {} timed frames\n",
        report.adapter, report.threads, plan.runs.warmup, plan.runs.rounds, plan.runs.repeat
    );
    for s in &report.scenes {
        println!("{}", bench::report::scene_table(s));
        for r in &s.rows {
            for w in &r.accel_warnings {
                eprintln!("warning: {} ({}): {w}", s.label, r.label);
            }
            if let Some(c) = r.accel_stats.sah_cost {
                println!(
                    "{}: BVH built in {:.1} ms, SAH cost {c:.2}",
                    r.label, r.build_ms
                );
            }
        }
        if let Some(e) = &s.embree {
            let shadows = s.rows.first().and_then(|r| r.shadows.as_ref());
            println!("{}", bench::report::embree_text(e, shadows));
        }
    }
    if let Some(dir) = &a.out {
        for p in bench::report::write_all(&report, dir)? {
            println!("wrote {}", p.display());
        }
    }
    Ok(())
}

/// The image height `info` states the field of view for: the scene's own size, else render's
/// default.
fn fov_height(scene: &Scene) -> u32 {
    scene.resolution.map_or(600, |(_, h)| h)
}

/// The camera after command-line overrides.
fn camera_from(scene: &Scene, a: &CameraArgs) -> Result<Camera> {
    a.overrides()
        .apply(scene.camera)
        .map_err(|m| anyhow::anyhow!(m))
}

impl CameraArgs {
    fn overrides(&self) -> pinhole::bench::CameraOverride {
        pinhole::bench::CameraOverride {
            eye: self.eye.map(|v| v.0.to_array()),
            look_at: self.look_at.map(|v| v.0.to_array()),
            up: self.up.map(|v| v.0.to_array()),
            fov_deg: self.fov,
        }
    }
}

fn load(path: &Path, moved: &MoveArgs) -> Result<(Scene, f64)> {
    let start = Instant::now();
    let options = pinhole::scene::LoadOptions {
        allow_outside_includes: moved.allow_outside_includes,
        ..Default::default()
    };
    let mut scene = Scene::load_with(path, &options)?;
    if let Some(V3(by)) = moved.offset {
        scene.translate(by);
    }
    Ok((scene, start.elapsed().as_secs_f64() * 1e3))
}

fn options(scene: &Scene, a: &CastArgs, aov: bool) -> Result<RenderOptions> {
    if a.tile < pinhole::gpu::renderer::MIN_TILE {
        bail!(
            "--tile {} is too small: a tile is at least {} pixels on a side (one 8×8 workgroup)",
            a.tile,
            pinhole::gpu::renderer::MIN_TILE
        );
    }
    let (width, height) = a.size.or(scene.resolution).unwrap_or((800, 600));
    Ok(RenderOptions {
        width,
        height,
        camera: Some(camera_from(scene, &a.camera)?),
        shade: a.look.shade,
        methods: a.look.methods(),
        aov,
        tile: a.tile,
        shadows: a.look.shadows == OnOff::On,
        walk: a.walk,
        cull: !a.no_cull,
        ..Default::default()
    })
}

fn render(a: &RenderArgs) -> Result<()> {
    let (scene, load_ms) = load(&a.scene, &a.moved)?;
    let gpu = Gpu::new()?;
    let opts = options(&scene, &a.cast, a.aov_dir.is_some() || a.stats.is_some())?;
    let eye = opts.camera.unwrap_or(scene.camera).eye;
    let prepared = pinhole::gpu::pack::Prepared::with_precision(
        &scene,
        a.accel.accel,
        &a.accel.params()?,
        a.accel.precision,
        eye,
    );
    let mut caster = Caster::from_prepared(&gpu.device, &gpu.queue, prepared)?;
    for w in caster.scene.prepared.accel.accel.warnings() {
        eprintln!("warning: {w}");
    }
    if let Some(auto) = &caster.scene.prepared.accel.auto {
        log::info!("{}", auto.reason());
    }
    let out = caster.render(&gpu.device, &gpu.queue, &scene, &opts)?;
    gpu.errors.check("rendering")?;
    let rb = &out.readback;
    pinhole::output::write_png(&a.output, rb.width, rb.height, &rb.rgba)?;
    if let (Some(dir), Some(aov), Some(ids)) = (&a.aov_dir, &rb.aov, &rb.prim_ids) {
        pinhole::output::write_aovs(dir, rb.width, rb.height, aov, ids)?;
    }
    if out.timing.tile != opts.tile {
        eprintln!(
            "note: --tile {} raised to {}: {} tiles of two timestamp queries each would pass wgpu's {} queries per set",
            opts.tile,
            out.timing.tile,
            (rb.width.div_ceil(opts.tile) * rb.height.div_ceil(opts.tile)),
            wgpu::QUERY_SET_MAX_QUERIES
        );
    }
    let rays = rb.width as u64 * rb.height as u64;
    // The packet walk's block entries are worked out on the CPU before the dispatches: the
    // frame's time is both.
    let frame_ms = out.timing.gpu_ms + out.timing.entry_ms;
    let mrays = rays as f64 / (frame_ms * 1e-3) / 1e6;
    let entries = if out.timing.entry_ms > 0.0 {
        format!(" + {:.2} ms CPU (block entries)", out.timing.entry_ms)
    } else {
        String::new()
    };
    eprintln!(
        "{}: {}×{} in {:.2} ms GPU{entries} ({:.2} Mrays/s, {:?}), kernel {}",
        a.output.display(),
        rb.width,
        rb.height,
        out.timing.gpu_ms,
        mrays,
        out.timing.source,
        out.kernel
    );
    if let Some(path) = &a.stats {
        // Counting costs time, so the counts come from a second, untimed frame.
        let counters =
            pinhole::bench::counters(&gpu.device, &gpu.queue, &mut caster, &scene, &opts)?;
        gpu.errors.check("counting")?;
        let hits = rb
            .prim_ids
            .as_ref()
            .map(|ids| ids.iter().filter(|&&i| i != u32::MAX).count());
        let stats = pinhole::stats::RenderStats {
            scene: pinhole::stats::SceneSummary::of(&scene),
            accel: pinhole::stats::AccelSummary::of(&caster.scene.prepared, a.accel.precision),
            width: rb.width,
            height: rb.height,
            rays,
            hits,
            counters,
            load_ms,
            gpu_ms: out.timing.gpu_ms,
            entry_ms: out.timing.entry_ms,
            gpu_time_source: out.timing.source,
            wall_ms: out.timing.wall_ms,
            mrays_per_s: mrays,
            tiles: out.timing.tiles,
            tile_size: out.timing.tile,
            unfinished_rays: out.timing.unfinished,
            resumed_rays: out.timing.resumed,
            resume_passes: out.timing.resume_passes,
            culled_pixels: out.timing.culled,
            kernel: out.kernel.clone(),
            kernel_compile_ms: out.compile_ms,
            adapter: gpu.adapter_name(),
        };
        std::fs::write(path, serde_json::to_string_pretty(&stats)? + "\n")
            .with_context(|| format!("writing {}", path.display()))?;
    }
    if out.timing.resumed > 0 {
        log::info!(
            "{} rays ran past one dispatch's loop budget and were resumed in {} more",
            out.timing.resumed,
            out.timing.resume_passes
        );
    }
    if out.timing.unfinished > 0 {
        let msg = format!(
            "{} of {rays} rays did not finish (a walk still unfinished after {} resume passes, a \
             walk the spill buffer could not take, or the driver's loop limit); their pixels in {} may \
             be wrong",
            out.timing.unfinished,
            pinhole::gpu::renderer::MAX_RESUME_PASSES,
            a.output.display()
        );
        if !a.allow_unfinished {
            bail!("{msg} (--allow-unfinished accepts such a picture)");
        }
        eprintln!("warning: {msg}");
    }
    Ok(())
}

fn info(a: &InfoArgs) -> Result<()> {
    let (scene, load_ms) = load(&a.scene, &a.moved)?;
    let prepared = pinhole::gpu::pack::Prepared::with_precision(
        &scene,
        a.accel.accel,
        &a.accel.params()?,
        a.accel.precision,
        scene.camera.eye,
    );
    let accel = &prepared.accel;
    let s = accel.accel.stats();
    let b = scene.bounds();
    let spec = prepared.kernel_spec(Entry::Cast, ShadeMode::Shaded, false, Methods::default());
    if a.wgsl {
        print!("{}", spec.source().map_err(|e| anyhow::anyhow!(e))?);
        return Ok(());
    }
    let kernel = spec.name();
    let c = scene.camera;
    if a.json {
        let v = pinhole::stats::SceneInfo {
            scene: pinhole::stats::SceneSummary::of(&scene),
            camera: pinhole::stats::CameraSummary {
                eye: c.eye.to_array(),
                towards: c.towards.to_array(),
                up: c.up.to_array(),
                fov_deg: c.edge_fov_y(fov_height(&scene)).to_degrees(),
                fov_file_deg: c.fov_y.to_degrees(),
                from_file: scene.camera_from_file,
            },
            accel: pinhole::stats::AccelSummary::of(&prepared, a.accel.precision),
            load_ms,
            kernel,
        };
        println!("{}", serde_json::to_string_pretty(&v)?);
        return Ok(());
    }
    println!("scene      {}", a.scene.display());
    let kinds: Vec<String> = scene
        .kind_counts()
        .iter()
        .map(|(k, n)| format!("{n} {}", k.name()))
        .collect();
    println!("primitives {} ({})", scene.shapes.len(), kinds.join(", "));
    println!(
        "materials  {}   lights {}",
        scene.materials.len(),
        scene.lights.len()
    );
    println!(
        "bounds     ({:.6}, {:.6}, {:.6}) .. ({:.6}, {:.6}, {:.6})",
        b.min.x, b.min.y, b.min.z, b.max.x, b.max.y, b.max.z
    );
    println!(
        "camera     eye ({:.4}, {:.4}, {:.4}) towards ({:.4}, {:.4}, {:.4}) fov {:.3}° (edge to edge, as --fov{}){}",
        c.eye.x,
        c.eye.y,
        c.eye.z,
        c.towards.x,
        c.towards.y,
        c.towards.z,
        c.edge_fov_y(fov_height(&scene)).to_degrees(),
        match c.span {
            FovSpan::PixelCenters => format!(
                "; the file's angle {:.3}° spans the centres of the top and bottom pixel rows of {} rows",
                c.fov_y.to_degrees(),
                fov_height(&scene)
            ),
            FovSpan::Edges => String::new(),
        },
        if scene.camera_from_file {
            ""
        } else {
            " (framed automatically)"
        }
    );
    println!(
        "accel      {}: {} nodes, {} leaves ({} empty), depth {}, largest leaf {}, {:.2} references per primitive{}",
        accel.kind().describe(),
        s.nodes,
        s.leaves,
        s.empty_leaves,
        s.depth,
        s.max_leaf_size,
        s.refs_per_prim,
        s.resolution.map_or(String::new(), |r| format!(
            ", {}×{}×{} cells",
            r[0], r[1], r[2]
        ))
    );
    println!(
        "estimate   {:.1} steps and {:.1} primitive tests per ray through the bounds{}",
        s.expected_steps,
        s.expected_tests,
        s.sah_cost
            .map_or(String::new(), |c| format!("; SAH cost {c:.2}"))
    );
    if let Some(auto) = &accel.auto {
        println!("auto       {}", auto.reason());
    }
    for w in accel.accel.warnings() {
        println!("warning    {w}");
    }
    println!(
        "gpu bytes  {} in the structure, {} in all scene buffers ({:.1} per primitive)",
        s.gpu_bytes,
        prepared.gpu_bytes(),
        prepared.gpu_bytes() as f64 / scene.shapes.len() as f64
    );
    println!(
        "times      load {load_ms:.1} ms, {} build {:.1} ms",
        accel.kind(),
        accel.build_ms
    );
    println!("kernel     {kernel}");
    if !scene.warnings.is_empty() {
        println!("warnings   {}", scene.warnings.len());
    }
    Ok(())
}

#[derive(Args)]
struct FuzzDiffArgs {
    /// Executions (scenes) to run.
    #[arg(long, default_value_t = 10_000)]
    execs: u64,
    /// Seed; execution i of seed s is the same scene and rays every time.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// First execution index (to replay one: `--start I --execs 1`).
    #[arg(long, default_value_t = 0)]
    start: u64,
    /// Magnitudes: `normal` (the kernel's contract) or `extreme` (beyond f32; failures expected).
    #[arg(long, value_enum, default_value_t = pinhole::fuzzdiff::Mode::Normal)]
    mode: pinhole::fuzzdiff::Mode,
    /// Rays per execution.
    #[arg(long, default_value_t = 8)]
    rays: usize,
    /// Executions per batch.
    #[arg(long, default_value_t = 1024)]
    batch: usize,
    /// Stop after this many failing rays (0: run them all).
    #[arg(long, default_value_t = 0)]
    stop_after: usize,
    /// Shrink and print (as Rust literals) up to this many failing executions at the end.
    #[arg(long, default_value_t = 5)]
    shrink: usize,
    /// Append each failure as `MODE SEED INDEX RAY WHAT` to this file.
    #[arg(long)]
    corpus: Option<PathBuf>,
    /// Seconds between progress lines.
    #[arg(long, default_value_t = 30.0)]
    every: f64,
}

fn fuzz_diff(a: &FuzzDiffArgs) -> Result<()> {
    use pinhole::fuzzdiff::{self, Batcher, DriveOptions};
    use std::io::Write;
    let gpu = Gpu::new()?;
    println!("adapter    {}", gpu.adapter_name());
    let opts = DriveOptions {
        seed: a.seed,
        mode: a.mode,
        start: a.start,
        execs: a.execs,
        rays: a.rays,
        batch: a.batch,
        stop_after: a.stop_after,
    };
    let mut batcher = Batcher::new();
    let mut last = 0.0;
    let tally = fuzzdiff::drive(
        &gpu.device,
        &gpu.queue,
        &mut batcher,
        &opts,
        |t, compiled, secs| {
            if secs - last >= a.every || t.execs >= a.execs {
                last = secs;
                println!(
                    "execs {} rays {} agree {} explained {:?} failures {} | {:.1} s, {:.0} execs/s (kernels compiled {}, {:.1} s)",
                    t.execs,
                    t.rays,
                    t.agree,
                    t.explained,
                    t.failures.len(),
                    secs,
                    t.execs as f64 / secs.max(1e-9),
                    compiled.0,
                    compiled.1,
                );
                let _ = std::io::stdout().flush();
            }
        },
    )?;
    gpu.errors.check("fuzz-diff")?;
    println!(
        "done: {} executions, {} rays, {} agree, explained {:?}, {} failing rays; {} kernels compiled in {:.1} s",
        tally.execs,
        tally.rays,
        tally.agree,
        tally.explained,
        tally.failures.len(),
        batcher.compiled.0,
        batcher.compiled.1
    );
    if let Some(path) = &a.corpus {
        let mut f = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(path)
            .with_context(|| format!("opening {}", path.display()))?;
        for (seed, index, ray, what) in &tally.failures {
            writeln!(f, "{} {seed} {index} {ray} {what}", a.mode.name())?;
        }
    }
    let mut shown = std::collections::BTreeSet::new();
    for (seed, index, ray, what) in &tally.failures {
        println!("FAIL seed {seed} execution {index} ray {ray}: {what}");
        if shown.len() < a.shrink && shown.insert(*index) {
            let case = fuzzdiff::generate(*seed, *index, a.mode, a.rays);
            let small = fuzzdiff::shrink(&gpu.device, &gpu.queue, &mut batcher, &case, *ray)?;
            println!("{}", fuzzdiff::case_literal(&small));
            print!(
                "{}",
                fuzzdiff::describe(&gpu.device, &gpu.queue, &mut batcher, &small)?
            );
        }
    }
    if tally.failures.is_empty() {
        Ok(())
    } else {
        bail!(
            "{} rays disagree beyond the tolerance",
            tally.failures.len()
        )
    }
}

fn main() {
    let cli = Cli::parse();
    if matches!(cli.command, Command::Bench(_))
        && std::env::var_os("MESA_SHADER_CACHE_DISABLE").is_none()
    {
        // Compile times are only honest without Mesa's on-disk shader cache. Set before any
        // thread exists, as set_var requires.
        unsafe { std::env::set_var("MESA_SHADER_CACHE_DISABLE", "true") };
    }
    #[cfg(feature = "viewer")]
    let headless = !matches!(cli.command, Command::View(_));
    #[cfg(not(feature = "viewer"))]
    let headless = true;
    let choosing = ["NODEVICE_SELECT", "MESA_VK_DEVICE_SELECT", "DRI_PRIME"]
        .iter()
        .any(|v| std::env::var_os(v).is_some());
    if headless && !choosing {
        // Mesa's implicit Vulkan layer VK_LAYER_MESA_device_select connects to a Wayland
        // display while listing GPUs, only to rank the one showing the desktop first; without
        // XDG_RUNTIME_DIR libwayland then prints "error: XDG_RUNTIME_DIR is invalid or not set"
        // twice on every headless run. pinhole picks its adapter itself (PINHOLE_ADAPTER), so
        // headless commands turn the layer off unless the user is steering it. Set before any
        // thread exists.
        unsafe { std::env::set_var("NODEVICE_SELECT", "1") };
    }
    let level = match cli.verbose {
        0 => "warn",
        1 => "info",
        _ => "debug",
    };
    env_logger::Builder::from_env(env_logger::Env::default().default_filter_or(format!(
        "pinhole={level},wgpu_core=error,wgpu_hal=off,naga=error"
    )))
    .format_timestamp(None)
    .init();
    let result = match &cli.command {
        Command::Render(a) => render(a),
        Command::Info(a) => info(a),
        Command::Bench(a) => bench(a),
        Command::FuzzDiff(a) => fuzz_diff(a),
        #[cfg(feature = "viewer")]
        Command::View(a) => view(a),
    };
    if let Err(e) = result {
        eprintln!("error: {e:#}");
        std::process::exit(1);
    }
}
