//! Camera paths for the viewer's scripted mode: a JSON list of keyframes, flown through at an
//! even pace per segment.
//!
//! ```json
//! [
//!   {"eye": [0, 1, 5], "look_at": [0, 1, 0], "up": [0, 1, 0], "fov": 40},
//!   {"eye": [3, 2, 3], "look_at": [0, 0.5, 0], "fov": 30}
//! ]
//! ```
//!
//! `fov` is the full vertical angle between the image's top and bottom edges in degrees, as
//! `pinhole render --fov` takes it; `up` may be left out (+y). Of N frames, frame i sits at
//! s = i / (N − 1) along the path (a single frame: the first keyframe); with K keyframes, keyframe
//! k sits at s = k / (K − 1), and eye, look-at point, up and fov are interpolated linearly in
//! between.

use crate::scene::Camera;
use glam::DVec3;
use std::path::Path;

/// One keyframe.
#[derive(Clone, Debug, PartialEq, serde::Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct Keyframe {
    /// Eye position.
    pub eye: [f64; 3],
    /// The point looked at.
    pub look_at: [f64; 3],
    /// Roughly up (made perpendicular to the view direction); +y if absent.
    #[serde(default = "default_up")]
    pub up: [f64; 3],
    /// Full vertical field of view in degrees, edge to edge.
    pub fov: f64,
}

fn default_up() -> [f64; 3] {
    [0.0, 1.0, 0.0]
}

impl Keyframe {
    /// The camera this keyframe describes.
    pub fn camera(&self) -> Result<Camera, String> {
        Camera::look_at(
            DVec3::from_array(self.eye),
            DVec3::from_array(self.look_at),
            DVec3::from_array(self.up),
            self.fov.to_radians(),
        )
    }
}

/// A camera path: at least one keyframe, each a valid camera.
#[derive(Clone, Debug, PartialEq)]
pub struct CameraPath {
    keyframes: Vec<Keyframe>,
}

impl CameraPath {
    /// A path through `keyframes`; an error names the first keyframe that is no camera.
    pub fn new(keyframes: Vec<Keyframe>) -> Result<CameraPath, String> {
        if keyframes.is_empty() {
            return Err("the camera path has no keyframes".into());
        }
        for (i, k) in keyframes.iter().enumerate() {
            k.camera().map_err(|e| format!("keyframe {i}: {e}"))?;
        }
        Ok(CameraPath { keyframes })
    }

    /// Parse the JSON form (a list of keyframes).
    pub fn from_json(text: &str) -> Result<CameraPath, String> {
        let keyframes: Vec<Keyframe> = serde_json::from_str(text).map_err(|e| {
            format!(
                "{e} (expected a list of {{\"eye\": [x, y, z], \"look_at\": [x, y, z], \
                 \"up\": [x, y, z], \"fov\": degrees}})"
            )
        })?;
        Self::new(keyframes)
    }

    /// Read and parse a camera-path file.
    pub fn load(path: &Path) -> Result<CameraPath, String> {
        let text = std::fs::read_to_string(path)
            .map_err(|e| format!("reading camera path {}: {e}", path.display()))?;
        Self::from_json(&text).map_err(|e| format!("camera path {}: {e}", path.display()))
    }

    /// The keyframes.
    pub fn keyframes(&self) -> &[Keyframe] {
        &self.keyframes
    }

    /// The interpolated keyframe at `s` ∈ [0, 1] along the path (clamped).
    pub fn keyframe_at(&self, s: f64) -> Keyframe {
        let k = &self.keyframes;
        if k.len() == 1 || !s.is_finite() {
            return k[0].clone();
        }
        let x = s.clamp(0.0, 1.0) * (k.len() - 1) as f64;
        let i = (x.floor() as usize).min(k.len() - 2);
        let f = x - i as f64;
        let (a, b) = (&k[i], &k[i + 1]);
        let lerp3 = |p: [f64; 3], q: [f64; 3]| {
            DVec3::from_array(p)
                .lerp(DVec3::from_array(q), f)
                .to_array()
        };
        Keyframe {
            eye: lerp3(a.eye, b.eye),
            look_at: lerp3(a.look_at, b.look_at),
            up: lerp3(a.up, b.up),
            fov: a.fov + (b.fov - a.fov) * f,
        }
    }

    /// The camera at `s` ∈ [0, 1]. In between two valid keyframes the camera can still degenerate
    /// (the eye passing through the look-at point, up turning through the view direction).
    pub fn at(&self, s: f64) -> Result<Camera, String> {
        self.keyframe_at(s)
            .camera()
            .map_err(|e| format!("camera path at s = {s:.4}: {e}"))
    }

    /// Where frame `i` of `n` sits along the path.
    pub fn frame_position(i: u32, n: u32) -> f64 {
        if n <= 1 {
            0.0
        } else {
            i.min(n - 1) as f64 / (n - 1) as f64
        }
    }

    /// The camera of frame `i` of `n`.
    pub fn frame(&self, i: u32, n: u32) -> Result<Camera, String> {
        self.at(Self::frame_position(i, n))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const TWO: &str = r#"[
        {"eye": [0, 0, 10], "look_at": [0, 0, 0], "fov": 40},
        {"eye": [10, 0, 0], "look_at": [0, 0, 0], "up": [0, 1, 0], "fov": 60}
    ]"#;

    #[test]
    fn endpoints_are_the_keyframes() {
        let p = CameraPath::from_json(TWO).unwrap();
        let first = p.frame(0, 5).unwrap();
        let last = p.frame(4, 5).unwrap();
        assert_eq!(first, p.keyframes()[0].camera().unwrap());
        assert_eq!(last, p.keyframes()[1].camera().unwrap());
        assert!((last.fov_y.to_degrees() - 60.0).abs() < 1e-12);
    }

    #[test]
    fn frames_interpolate_linearly() {
        let p = CameraPath::from_json(TWO).unwrap();
        let mid = p.keyframe_at(CameraPath::frame_position(2, 5));
        assert_eq!(mid.eye, [5.0, 0.0, 5.0]);
        assert_eq!(mid.fov, 50.0);
        let c = p.frame(2, 5).unwrap();
        let towards = DVec3::new(-1.0, 0.0, -1.0).normalize();
        assert!((c.towards - towards).length() < 1e-12);
        assert!((c.up - DVec3::Y).length() < 1e-12);
    }

    #[test]
    fn three_keyframes_split_evenly() {
        let p = CameraPath::from_json(
            r#"[{"eye": [0, 0, 1], "look_at": [0, 0, 0], "fov": 10},
                {"eye": [0, 0, 2], "look_at": [0, 0, 0], "fov": 20},
                {"eye": [0, 0, 4], "look_at": [0, 0, 0], "fov": 40}]"#,
        )
        .unwrap();
        assert_eq!(p.keyframe_at(0.5).eye, [0.0, 0.0, 2.0]);
        assert_eq!(p.keyframe_at(0.75).eye, [0.0, 0.0, 3.0]);
        assert_eq!(p.keyframe_at(0.25).fov, 15.0);
        assert_eq!(p.keyframe_at(7.0).eye, [0.0, 0.0, 4.0], "clamped");
        assert_eq!(CameraPath::frame_position(0, 1), 0.0);
        assert_eq!(CameraPath::frame_position(9, 10), 1.0);
    }

    #[test]
    fn bad_paths_say_why() {
        assert!(
            CameraPath::from_json("[]")
                .unwrap_err()
                .contains("no keyframes")
        );
        let e = CameraPath::from_json(
            r#"[{"eye": [0, 0, 1], "look_at": [0, 0, 0], "fov": 10},
                {"eye": [1, 1, 1], "look_at": [1, 1, 1], "fov": 10}]"#,
        )
        .unwrap_err();
        assert!(e.starts_with("keyframe 1:"), "{e}");
        let e = CameraPath::from_json(r#"[{"eye": [0, 0, 1], "fov": 10}]"#).unwrap_err();
        assert!(e.contains("look_at"), "{e}");
        let e = CameraPath::from_json(
            r#"[{"eye": [0,0,1], "look_at": [0,0,0], "fov": 10, "zoom": 2}]"#,
        )
        .unwrap_err();
        assert!(e.contains("zoom"), "{e}");
        // Valid ends, degenerate middle: the eye passes through the look-at point.
        let p = CameraPath::from_json(
            r#"[{"eye": [0, 0, 1], "look_at": [0, 0, 0], "fov": 10},
                {"eye": [0, 0, -1], "look_at": [0, 0, 0], "fov": 10}]"#,
        )
        .unwrap();
        assert!(p.at(0.5).is_err());
    }
}
