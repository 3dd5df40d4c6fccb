//! What the side panel says about the scene on screen, worked out once per scene (or rebuild)
//! rather than once per frame: counting the primitives of a 871,414-triangle mesh, or walking a
//! grid's cells for its statistics, costs tens of milliseconds, and egui may run a frame's UI
//! twice.

use crate::accel::AccelStats;
use crate::gpu::pack::Prepared;
use crate::scene::{Kind, Scene};

/// `n` and the kind's name, singular for one ("1 ellipsoid", "2 boxes").
pub fn count_label(n: usize, kind: Kind) -> String {
    if n == 1 {
        format!("1 {}", kind.name())
    } else {
        format!("{n} {}", kind.plural())
    }
}

/// `n` and a noun, singular for one; `plural` is the noun's plural ("1 warning", "3 warnings").
pub fn plural(n: usize, singular: &str, plural: &str) -> String {
    format!("{n} {}", if n == 1 { singular } else { plural })
}

/// The panel's figures for one prepared scene.
#[derive(Clone, Debug, PartialEq)]
pub struct SceneInfo {
    /// "871414 triangles", or "3 spheres, 1 plane".
    pub kinds: String,
    /// Every primitive, of all kinds.
    pub primitives: usize,
    /// The reader's warnings, one line each.
    pub warnings: Vec<String>,
    /// The structure's figures.
    pub stats: AccelStats,
    /// What the structure is, as the panel names it.
    pub accel: String,
    /// Why `auto` chose it, when it did.
    pub auto_reason: Option<String>,
    /// How long the build took.
    pub build_ms: f64,
    /// The centre of the scene's bounds: orbit mode's pivot when nothing is picked
    /// ([`Scene::bounds`] walks every shape, so not every frame).
    pub centre: glam::DVec3,
}

impl SceneInfo {
    /// Count and describe `scene` as prepared in `prepared` (slow for big scenes: call once).
    pub fn new(scene: &Scene, prepared: &Prepared) -> SceneInfo {
        let counts = scene.kind_counts();
        let kinds = if counts.is_empty() {
            "no primitives".to_string()
        } else {
            counts
                .iter()
                .map(|&(k, n)| count_label(n, k))
                .collect::<Vec<_>>()
                .join(", ")
        };
        SceneInfo {
            kinds,
            primitives: counts.iter().map(|&(_, n)| n).sum(),
            warnings: scene.warnings.iter().map(|w| w.to_string()).collect(),
            stats: prepared.accel.accel.stats(),
            accel: prepared.accel.kind().describe().to_string(),
            auto_reason: prepared.accel.auto.as_ref().map(|a| a.reason()),
            build_ms: prepared.accel.build_ms,
            centre: {
                let b = scene.bounds();
                if b.is_empty() {
                    glam::DVec3::ZERO
                } else {
                    b.center()
                }
            },
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn one_is_singular() {
        assert_eq!(count_label(1, Kind::Ellipsoid), "1 ellipsoid");
        assert_eq!(count_label(2, Kind::Ellipsoid), "2 ellipsoids");
        assert_eq!(count_label(1, Kind::Box), "1 box");
        assert_eq!(count_label(3, Kind::Box), "3 boxes");
        assert_eq!(count_label(0, Kind::Triangle), "0 triangles");
        assert_eq!(plural(1, "warning", "warnings"), "1 warning");
        assert_eq!(plural(4, "warning", "warnings"), "4 warnings");
    }
}
