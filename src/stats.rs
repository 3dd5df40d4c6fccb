//! The typed JSON of `pinhole render --stats FILE` ([`RenderStats`]) and `pinhole info --json`
//! ([`SceneInfo`]). Both embed [`SceneSummary`] and [`AccelSummary`], so a key means the same
//! in both; the README documents the schema, and `tests/cli.rs` reads it back.

use crate::accel::{AccelKind, AccelStats, AutoCandidate};
use crate::bench::Counters;
use crate::gpu::pack::Prepared;
use crate::gpu::renderer::TimeSource;
use crate::precision::Precision;
use crate::scene::Scene;
use std::collections::BTreeMap;
use std::path::PathBuf;

/// What a scene holds.
#[derive(Clone, Debug, serde::Serialize)]
pub struct SceneSummary {
    /// The file (or `gen:NAME`).
    pub scene: PathBuf,
    /// Primitives.
    pub primitives: usize,
    /// Primitives per kind.
    pub kinds: BTreeMap<String, usize>,
    /// Materials.
    pub materials: usize,
    /// Light sources.
    pub lights: usize,
    /// Smallest corner of the bounded primitives' box (world coordinates, after `--offset`).
    pub bounds_min: [f64; 3],
    /// Largest corner.
    pub bounds_max: [f64; 3],
    /// What the readers ignored or repaired, one line each with file and line.
    pub warnings: Vec<String>,
}

impl SceneSummary {
    /// Summarise `scene`.
    pub fn of(scene: &Scene) -> SceneSummary {
        let b = scene.bounds();
        SceneSummary {
            scene: scene.path.clone(),
            primitives: scene.shapes.len(),
            kinds: scene.kinds_by_name(),
            materials: scene.materials.len(),
            lights: scene.lights.len(),
            bounds_min: b.min.to_array(),
            bounds_max: b.max.to_array(),
            warnings: scene.warnings.iter().map(|w| w.to_string()).collect(),
        }
    }
}

/// How the scene was prepared for the GPU: the structure and the precision strategy.
#[derive(Clone, Debug, serde::Serialize)]
pub struct AccelSummary {
    /// The structure built (the one `auto` picked, for `auto`).
    pub accel: AccelKind,
    /// Its figures.
    pub accel_stats: AccelStats,
    /// Wall time of the build, ms.
    pub accel_build_ms: f64,
    /// Why `auto` picked it, if it chose.
    pub accel_auto: Option<AutoSummary>,
    /// What the build gave up.
    pub accel_warnings: Vec<String>,
    /// The precision strategy.
    pub precision: Precision,
    /// The world point the GPU's coordinates are measured from.
    pub origin: [f64; 3],
    /// Bytes of all the scene's buffers on the GPU.
    pub scene_gpu_bytes: usize,
}

/// `auto`'s choice.
#[derive(Clone, Debug, serde::Serialize)]
pub struct AutoSummary {
    /// In words.
    pub reason: String,
    /// What it weighed.
    pub candidates: Vec<AutoCandidate>,
}

impl AccelSummary {
    /// Summarise `prepared`, made with `precision`.
    pub fn of(prepared: &Prepared, precision: Precision) -> AccelSummary {
        let a = &prepared.accel;
        AccelSummary {
            accel: a.kind(),
            accel_stats: a.accel.stats(),
            accel_build_ms: a.build_ms,
            accel_auto: a.auto.as_ref().map(|r| AutoSummary {
                reason: r.reason(),
                candidates: r.candidates.clone(),
            }),
            accel_warnings: a.accel.warnings(),
            precision,
            origin: prepared.origin().to_array(),
            scene_gpu_bytes: prepared.gpu_bytes(),
        }
    }
}

/// The camera, as `info` reports it.
#[derive(Clone, Debug, serde::Serialize)]
pub struct CameraSummary {
    /// Eye position.
    pub eye: [f64; 3],
    /// Unit view direction.
    pub towards: [f64; 3],
    /// Unit up.
    pub up: [f64; 3],
    /// Full vertical field of view in degrees, edge to edge as `--fov` takes it (for the scene's
    /// own image height, else 600).
    pub fov_deg: f64,
    /// The angle as the file gives it (NFF's `angle` spans pixel centres; `.ray` and the others
    /// edges, where it equals `fov_deg`).
    pub fov_file_deg: f64,
    /// Whether it came from the file (else it frames the bounds).
    pub from_file: bool,
}

/// `pinhole info --json`.
#[derive(Clone, Debug, serde::Serialize)]
pub struct SceneInfo {
    /// The scene.
    #[serde(flatten)]
    pub scene: SceneSummary,
    /// Its camera.
    pub camera: CameraSummary,
    /// Its preparation.
    #[serde(flatten)]
    pub accel: AccelSummary,
    /// Loading, ms.
    pub load_ms: f64,
    /// The kernel the scene gets (shaded view).
    pub kernel: String,
}

/// `pinhole render --stats FILE`.
#[derive(Clone, Debug, serde::Serialize)]
pub struct RenderStats {
    /// The scene.
    #[serde(flatten)]
    pub scene: SceneSummary,
    /// Its preparation.
    #[serde(flatten)]
    pub accel: AccelSummary,
    /// Image width.
    pub width: u32,
    /// Image height.
    pub height: u32,
    /// Rays cast (one per pixel).
    pub rays: u64,
    /// Rays that hit something.
    pub hits: Option<usize>,
    /// Traversal work per ray and the stack against its bound, from a second (counting) frame.
    pub counters: Counters,
    /// Loading, ms.
    pub load_ms: f64,
    /// GPU time of the frame, ms.
    pub gpu_ms: f64,
    /// CPU time before the dispatches for the packet walk's block entries, ms
    /// ([`crate::gpu::entry`]); `mrays_per_s` counts it.
    pub entry_ms: f64,
    /// How it was measured.
    pub gpu_time_source: TimeSource,
    /// Wall time from the first submit to completion, ms.
    pub wall_ms: f64,
    /// Million rays per second at `gpu_ms`.
    pub mrays_per_s: f64,
    /// Dispatches.
    pub tiles: u32,
    /// Tile edge, pixels.
    pub tile_size: u32,
    /// Rays that did not finish; their pixels may be wrong (the render then exits non-zero
    /// unless `--allow-unfinished`).
    pub unfinished_rays: u64,
    /// Pixels whose walk (camera or shadow ray) outran one dispatch's loop budget and was resumed.
    pub resumed_rays: u64,
    /// Resume dispatches the frame needed.
    pub resume_passes: u32,
    /// Pixels written as misses without a cast: their rays cannot reach the scene's bounds, or
    /// (packet walks into an image without AOVs) any box of a cut through its BVH (`--no-cull`
    /// casts them too).
    pub culled_pixels: u64,
    /// The kernel's name.
    pub kernel: String,
    /// Its compile time (module, pipeline and first dispatch), ms.
    pub kernel_compile_ms: f64,
    /// The adapter.
    pub adapter: String,
}
