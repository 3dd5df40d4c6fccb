//! pinhole: a GPU compute-shader ray caster.
//!
//! The CPU loads a scene ([`scene`]), builds an acceleration structure over it ([`accel`]: BVH,
//! uniform grid, octree or kd-tree), packs it and what each primitive kind needs for the GPU
//! ([`gpu::pack`]), and a WGSL compute shader assembled for that scene and structure
//! ([`gpu::kernel`]) casts one ray per invocation ([`gpu::renderer`]). [`mod@reference`] does the
//! same casting in f64 on the CPU, through the same structure's f64 traversal, so that tests can
//! diff the two. The layers depend downwards only: scene → accel → gpu → render / view.
//!
//! ```no_run
//! use pinhole::{gpu::Gpu, render::render_scene, render::RenderOptions, scene::Scene};
//! let scene = Scene::load("scenes/nff/balls.nff".as_ref())?;
//! let gpu = Gpu::new()?;
//! let out = render_scene(&gpu.device, &gpu.queue, &scene, &RenderOptions::default())?;
//! println!("{} × {} in {:.2} ms", out.readback.width, out.readback.height, out.timing.gpu_ms);
//! # Ok::<(), pinhole::Error>(())
//! ```

pub mod accel;
pub mod bench;
pub mod error;
pub mod fuzzdiff;
pub mod geom;
pub mod gpu;
pub mod output;
pub mod precision;
pub mod reference;
pub mod render;
pub mod scene;
pub mod stats;
#[cfg(feature = "viewer")]
pub mod viewer;

pub use error::{Error, FileLoc, SceneError, Warning};

use geom::{SphereMethod, TriangleMethod};

/// The intersection routines a frame uses.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, serde::Serialize)]
pub struct Methods {
    /// Ray–triangle routine.
    pub triangle: TriangleMethod,
    /// Ray–sphere routine.
    pub sphere: SphereMethod,
}
