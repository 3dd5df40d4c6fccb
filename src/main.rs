//! The `pinhole` command line: render, info, bench and (with the `viewer` feature) view.

use anyhow::{Context, Result};
use clap::{Args, Parser, Subcommand};
use glam::DVec3;
use pinhole::Methods;
use pinhole::geom::{SphereMethod, TriangleMethod};
use pinhole::gpu::Gpu;
use pinhole::gpu::kernel::{Entry, ShadeMode};
use pinhole::gpu::renderer::DEFAULT_TILE;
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
    /// Describe a scene: primitives, bounds, BVH, kernel.
    Info(InfoArgs),
}

/// A three-component vector written `X,Y,Z`.
#[derive(Clone, Copy, Debug)]
struct V3(DVec3);

fn parse_v3(s: &str) -> Result<V3, String> {
    let parts: Vec<&str> = s.split(',').collect();
    if parts.len() != 3 {
        return Err(format!("expected X,Y,Z, found `{s}`"));
    }
    let mut v = [0.0; 3];
    for (i, p) in parts.iter().enumerate() {
        v[i] = p
            .trim()
            .parse::<f64>()
            .ok()
            .filter(|x| x.is_finite())
            .ok_or_else(|| format!("`{p}` is not a finite number"))?;
    }
    Ok(V3(DVec3::from_array(v)))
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

/// Options shared by everything that casts rays.
#[derive(Args, Clone)]
struct CastArgs {
    /// Image size in pixels.
    #[arg(long, value_parser = parse_size, default_value = "800x600")]
    size: (u32, u32),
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
    /// Colouring: shaded, or a debug view.
    #[arg(long, value_enum, default_value_t = ShadeMode::Shaded)]
    shade: ShadeMode,
    /// Ray–triangle routine.
    #[arg(long, value_enum, default_value_t = TriangleMethod::default())]
    triangle: TriangleMethod,
    /// Ray–sphere routine.
    #[arg(long, value_enum, default_value_t = SphereMethod::default())]
    sphere: SphereMethod,
    /// Tile edge in pixels: each tile is one dispatch and one submission.
    #[arg(long, default_value_t = DEFAULT_TILE)]
    tile: u32,
}

#[derive(Args)]
struct RenderArgs {
    /// Scene file (.ray, .obj).
    scene: PathBuf,
    /// Output PNG.
    #[arg(short, long, default_value = "out.png")]
    output: PathBuf,
    #[command(flatten)]
    cast: CastArgs,
    /// Write depth.exr, normal.exr and primitive.exr into this directory.
    #[arg(long)]
    aov_dir: Option<PathBuf>,
    /// Write statistics as JSON to this file.
    #[arg(long)]
    stats: Option<PathBuf>,
}

#[derive(Args)]
struct InfoArgs {
    /// Scene file.
    scene: PathBuf,
    /// Print JSON instead of text.
    #[arg(long)]
    json: bool,
}

/// The camera after command-line overrides.
fn camera_from(scene: &Scene, a: &CastArgs) -> Result<Camera> {
    let c = scene.camera;
    if a.eye.is_none() && a.look_at.is_none() && a.up.is_none() && a.fov.is_none() {
        return Ok(c);
    }
    let eye = a.eye.map_or(c.eye, |v| v.0);
    let towards = match a.look_at {
        Some(at) => at.0 - eye,
        None => c.towards,
    };
    let up = a.up.map_or(c.up, |v| v.0);
    let (fov, span) = match a.fov {
        Some(deg) => (deg.to_radians(), FovSpan::Edges),
        None => (c.fov_y, c.span),
    };
    Camera::new(eye, towards, up, fov, span)
        .map_err(|m| anyhow::anyhow!("camera from the command line: {m}"))
}

fn load(path: &Path) -> Result<(Scene, f64)> {
    let start = Instant::now();
    let scene = Scene::load(path)?;
    Ok((scene, start.elapsed().as_secs_f64() * 1e3))
}

fn options(scene: &Scene, a: &CastArgs, aov: bool) -> Result<RenderOptions> {
    Ok(RenderOptions {
        width: a.size.0,
        height: a.size.1,
        camera: Some(camera_from(scene, a)?),
        shade: a.shade,
        methods: Methods {
            triangle: a.triangle,
            sphere: a.sphere,
        },
        aov,
        tile: a.tile,
        ..Default::default()
    })
}

fn render(a: &RenderArgs) -> Result<()> {
    let (scene, load_ms) = load(&a.scene)?;
    let gpu = Gpu::new()?;
    let opts = options(&scene, &a.cast, a.aov_dir.is_some() || a.stats.is_some())?;
    let mut caster = Caster::new(&gpu.device, &gpu.queue, &scene)?;
    let out = caster.render(&gpu.device, &gpu.queue, &scene, &opts)?;
    gpu.errors.check("rendering")?;
    let rb = &out.readback;
    pinhole::output::write_png(&a.output, rb.width, rb.height, &rb.rgba)?;
    if let (Some(dir), Some(aov), Some(ids)) = (&a.aov_dir, &rb.aov, &rb.prim_ids) {
        pinhole::output::write_aovs(dir, rb.width, rb.height, aov, ids)?;
    }
    let rays = rb.width as u64 * rb.height as u64;
    let mrays = rays as f64 / (out.timing.gpu_ms * 1e-3) / 1e6;
    eprintln!(
        "{}: {}×{} in {:.2} ms GPU ({:.2} Mrays/s, {:?}), kernel {}",
        a.output.display(),
        rb.width,
        rb.height,
        out.timing.gpu_ms,
        mrays,
        out.timing.source,
        out.kernel
    );
    if let Some(path) = &a.stats {
        let p = &caster.scene.prepared;
        let hits = rb
            .prim_ids
            .as_ref()
            .map(|ids| ids.iter().filter(|&&i| i != u32::MAX).count());
        let stats = serde_json::json!({
            "scene": a.scene,
            "width": rb.width,
            "height": rb.height,
            "rays": rays,
            "hits": hits,
            "primitives": scene.shapes.len(),
            "kinds": scene.kind_counts().iter().map(|(k, n)| (k.name(), *n)).collect::<std::collections::BTreeMap<_, _>>(),
            "bvh_nodes": p.bvh.stats.nodes,
            "bvh_leaves": p.bvh.stats.leaves,
            "bvh_depth": p.bvh.stats.depth,
            "bvh_sah_cost": p.bvh.stats.sah_cost,
            "bvh_build_ms": p.build_ms,
            "gpu_bytes": caster.scene.bytes,
            "load_ms": load_ms,
            "gpu_ms": out.timing.gpu_ms,
            "gpu_time_source": out.timing.source,
            "wall_ms": out.timing.wall_ms,
            "mrays_per_s": mrays,
            "tiles": out.timing.tiles,
            "tile_size": opts.tile,
            "kernel": out.kernel,
            "kernel_compile_ms": out.compile_ms,
            "adapter": gpu.adapter_name(),
            "warnings": scene.warnings.len(),
        });
        std::fs::write(path, serde_json::to_string_pretty(&stats)? + "\n")
            .with_context(|| format!("writing {}", path.display()))?;
    }
    Ok(())
}

fn info(a: &InfoArgs) -> Result<()> {
    let (scene, load_ms) = load(&a.scene)?;
    let prepared = pinhole::prepare::Prepared::new(&scene);
    let s = &prepared.bvh.stats;
    let b = scene.bounds();
    let kernel = prepared
        .kernel_spec(Entry::Cast, ShadeMode::Shaded, false, Methods::default())
        .name();
    let c = scene.camera;
    if a.json {
        let v = serde_json::json!({
            "scene": a.scene,
            "primitives": scene.shapes.len(),
            "kinds": scene.kind_counts().iter().map(|(k, n)| (k.name(), *n)).collect::<std::collections::BTreeMap<_, _>>(),
            "materials": scene.materials.len(),
            "lights": scene.lights.len(),
            "bounds_min": b.min.to_array(),
            "bounds_max": b.max.to_array(),
            "camera": {"eye": c.eye.to_array(), "towards": c.towards.to_array(), "up": c.up.to_array(),
                       "fov_deg": c.fov_y.to_degrees(), "from_file": scene.camera_from_file},
            "bvh": s,
            "bvh_gpu_bytes": prepared.bvh.gpu_bytes(),
            "scene_gpu_bytes": prepared.gpu_bytes(),
            "load_ms": load_ms,
            "bvh_build_ms": prepared.build_ms,
            "kernel": kernel,
            "warnings": scene.warnings.iter().map(|w| w.to_string()).collect::<Vec<_>>(),
        });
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
        "camera     eye ({:.4}, {:.4}, {:.4}) towards ({:.4}, {:.4}, {:.4}) fov {:.3}°{}",
        c.eye.x,
        c.eye.y,
        c.eye.z,
        c.towards.x,
        c.towards.y,
        c.towards.z,
        c.fov_y.to_degrees(),
        if scene.camera_from_file {
            ""
        } else {
            " (framed automatically)"
        }
    );
    println!(
        "bvh        {} nodes, {} leaves, depth {}, largest leaf {}, SAH cost {:.2}",
        s.nodes, s.leaves, s.depth, s.max_leaf_size, s.sah_cost
    );
    println!(
        "gpu bytes  {} in BVH nodes, {} in all scene buffers ({:.1} per primitive)",
        prepared.bvh.gpu_bytes(),
        prepared.gpu_bytes(),
        prepared.gpu_bytes() as f64 / scene.shapes.len() as f64
    );
    println!(
        "times      load {load_ms:.1} ms, BVH build {:.1} ms",
        prepared.build_ms
    );
    println!("kernel     {kernel}");
    if !scene.warnings.is_empty() {
        println!("warnings   {}", scene.warnings.len());
    }
    Ok(())
}

fn main() {
    let cli = Cli::parse();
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
    };
    if let Err(e) = result {
        eprintln!("error: {e:#}");
        std::process::exit(1);
    }
}
