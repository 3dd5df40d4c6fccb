//! Where the GPU's f32 coordinates are measured from: the precision strategies of `--precision`.
//!
//! The kernel computes in f32, and an f32 coordinate x carries an absolute error of up to
//! |x| · 2⁻²⁴. In world coordinates that error grows with the distance from the world origin,
//! not with anything the picture shows: a sphere of radius 2 at 1.5·10⁵ has its vertices rounded
//! to 1/64, and a bunny at 10⁶ spans a few f32 steps, so its boxes stop separating anything.
//!
//! Each strategy picks an *origin* in f64; the scene (shapes, lights) and the camera are moved by
//! minus that origin in f64 on the CPU before anything is rounded to f32, and the structure is
//! built over the moved scene. Translation does not change any hit distance or normal, so the
//! images, AOVs and primitive indices mean the same; only which errors f32 makes changes:
//!
//! - [`Precision::World`]: origin 0, the coordinates of the file. Error ∝ distance from the
//!   world origin. Kept for measuring what the others buy.
//! - [`Precision::Scene`] (the default): origin at the centre of the scene's bounds, where the
//!   scene lies farther from the world origin than its own size (nearer, the error is ∝ its
//!   size already and the file's coordinates are kept). Error ∝ the scene's extent, wherever
//!   it sits in the world. Free at run time; fixed per build.
//! - [`Precision::Local`]: origin at the eye. The ray origin is then (near) 0 exactly and every
//!   coordinate the kernel sees is a distance from the eye, so its error is ∝ that distance:
//!   the relative error of t stays near 2⁻²⁴ however large the scene is and wherever the eye is
//!   in it. The price is a rebuild whenever the eye moves far from where the build put it.
//!
//! Why eye-local rather than per-leaf origins (vertices stored relative to a leaf's corner, the
//! eye kept as two f32s): a per-leaf scheme must still round the ray origin relative to the leaf,
//! o − corner, to f32, which costs an error of |o − corner| · 2⁻²⁴ ≈ t · 2⁻²⁴ — the same relative
//! t error as eye-local, paid with double-float arithmetic in every leaf visit and per-leaf
//! anchors in memory; and its boxes would still need a near frame to stay tight. Eye-local gets
//! that bound with no work per ray. The numbers are in the README (`pinhole bench --precision`).

use crate::scene::Scene;
use glam::DVec3;

/// Where the f32 coordinates sent to the GPU are measured from.
#[derive(
    Clone,
    Copy,
    Debug,
    Default,
    PartialEq,
    Eq,
    Hash,
    PartialOrd,
    Ord,
    clap::ValueEnum,
    serde::Serialize,
    serde::Deserialize,
)]
#[serde(rename_all = "lowercase")]
pub enum Precision {
    /// The file's world coordinates (error grows with the distance from the world origin).
    World,
    /// Rebased to the centre of the scene's bounds (error grows with the scene's extent).
    #[default]
    Scene,
    /// Rebased to the eye (error grows with the distance from the eye, so relative t error is
    /// constant); rebuilt when the eye moves away.
    Local,
}

impl Precision {
    /// Every strategy, in the order reports list them.
    pub const ALL: [Precision; 3] = [Precision::World, Precision::Scene, Precision::Local];

    /// The name used on the command line and in reports.
    pub fn name(self) -> &'static str {
        match self {
            Precision::World => "world",
            Precision::Scene => "scene",
            Precision::Local => "local",
        }
    }

    /// The origin this strategy measures `scene` from, for a camera at `eye`.
    pub fn origin(self, scene: &Scene, eye: DVec3) -> DVec3 {
        match self {
            Precision::World => DVec3::ZERO,
            Precision::Scene => {
                let b = scene.bounds();
                let c = b.center();
                // A scene no farther from the world origin than its own size already has errors
                // ∝ its size; it keeps the file's coordinates, so that its f32 numbers are the
                // file's own. (Only planes: nothing bounded to centre on.)
                if b.is_empty() || c.length() <= b.diagonal().length() {
                    DVec3::ZERO
                } else {
                    c
                }
            }
            Precision::Local => eye,
        }
    }

    /// Whether a build for an eye at `built_for` still serves an eye at `eye`: always for
    /// `world` and `scene`; for `local`, while the eye has moved less than `tolerance` times its
    /// distance `reach` to the scene (the error then grows by at most that factor).
    pub fn still_serves(self, built_for: DVec3, eye: DVec3, reach: f64, tolerance: f64) -> bool {
        match self {
            Precision::World | Precision::Scene => true,
            Precision::Local => {
                (eye - built_for).length() <= tolerance * reach.max(f64::MIN_POSITIVE)
            }
        }
    }
}

impl std::fmt::Display for Precision {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}
