//! Scenes made by code rather than read from a file, named `gen:NAME` wherever a scene path is
//! taken: the hard cases of the precision tests and the bench, which are exact by construction
//! (the vertices of the sphere are computed in f64 from its parametrisation) and would be
//! megabytes as files. Move them anywhere with `--offset`.
//!
//! - `gen:sphere`: a closed sphere of radius 2 at the origin, 100 stacks × 200 slices = 39,600
//!   triangles sharing their vertices, seen from its own centre (fov 90°, 513×513).
//! - `gen:quads`: a 12 × 12 grid of unit quads (288 triangles) in the plane z = 0, seen from
//!   above.

use super::{Camera, Geometry, Scene, Shape};
use crate::error::SceneError;
use glam::DVec3;
use std::f64::consts::PI;
use std::path::Path;

/// The names `gen:` accepts.
pub const NAMES: [&str; 2] = ["sphere", "quads"];

/// Radius of `gen:sphere`.
pub const SPHERE_RADIUS: f64 = 2.0;
/// Stacks (rings of latitude) of `gen:sphere`.
pub const SPHERE_STACKS: usize = 100;
/// Slices (meridians) of `gen:sphere`.
pub const SPHERE_SLICES: usize = 200;
/// Quads per side of `gen:quads`.
pub const QUADS: usize = 12;

/// The generated scene for `path` = `gen:NAME`, or `None` if `path` is not of that form.
pub fn scene(path: &Path) -> Option<Result<Scene, SceneError>> {
    let name = path.to_str()?.strip_prefix("gen:")?;
    let mut s = Scene::empty(path);
    let (triangles, camera, size) = match name {
        "sphere" => (
            sphere_triangles(),
            Camera::look_at(DVec3::ZERO, DVec3::X, DVec3::Y, 90f64.to_radians()),
            (513, 513),
        ),
        "quads" => {
            let half = QUADS as f64 / 2.0;
            (
                quad_triangles(),
                Camera::look_at(
                    DVec3::new(0.0, -0.5 * half, 2.0 * half),
                    DVec3::ZERO,
                    DVec3::Z,
                    60f64.to_radians(),
                ),
                (512, 512),
            )
        }
        _ => {
            return Some(Err(SceneError::file(
                path,
                format!(
                    "no generated scene `{name}` (there are: {})",
                    NAMES.map(|n| format!("gen:{n}")).join(", ")
                ),
            )));
        }
    };
    s.camera = camera.expect("constant camera is valid");
    s.camera_from_file = true;
    s.resolution = Some(size);
    s.shapes = triangles
        .into_iter()
        .map(|p| Shape {
            geometry: Geometry::Triangle { p, n: None },
            material: 0,
            source: None,
        })
        .collect();
    Some(s.finish().map(|()| s))
}

/// The vertices of `gen:sphere`, by stack (0: the north pole) and slice; each computed once,
/// so that triangles sharing a vertex share its exact coordinates.
pub fn sphere_vertices() -> Vec<DVec3> {
    let mut v = vec![DVec3::new(0.0, SPHERE_RADIUS, 0.0)];
    for i in 1..SPHERE_STACKS {
        let theta = PI * i as f64 / SPHERE_STACKS as f64;
        for j in 0..SPHERE_SLICES {
            let phi = 2.0 * PI * j as f64 / SPHERE_SLICES as f64;
            v.push(
                SPHERE_RADIUS
                    * DVec3::new(
                        theta.sin() * phi.cos(),
                        theta.cos(),
                        theta.sin() * phi.sin(),
                    ),
            );
        }
    }
    v.push(DVec3::new(0.0, -SPHERE_RADIUS, 0.0));
    v
}

/// The triangles of `gen:sphere`, wound outwards.
pub fn sphere_triangles() -> Vec<[DVec3; 3]> {
    let v = sphere_vertices();
    let (n, m) = (SPHERE_STACKS, SPHERE_SLICES);
    let ring = |i: usize, j: usize| v[1 + (i - 1) * m + j % m];
    let south = v[v.len() - 1];
    let mut t = Vec::with_capacity(2 * m * (n - 1));
    for j in 0..m {
        t.push([v[0], ring(1, j + 1), ring(1, j)]);
    }
    for i in 1..n - 1 {
        for j in 0..m {
            let (a, b, c, d) = (
                ring(i, j),
                ring(i, j + 1),
                ring(i + 1, j + 1),
                ring(i + 1, j),
            );
            t.push([a, b, c]);
            t.push([a, c, d]);
        }
    }
    for j in 0..m {
        t.push([south, ring(n - 1, j), ring(n - 1, j + 1)]);
    }
    t
}

/// The triangles of `gen:quads`: unit quads over [−6, 6]² at z = 0, two triangles each.
pub fn quad_triangles() -> Vec<[DVec3; 3]> {
    let h = QUADS as f64 / 2.0;
    let p = |i: usize, j: usize| DVec3::new(i as f64 - h, j as f64 - h, 0.0);
    let mut t = Vec::new();
    for i in 0..QUADS {
        for j in 0..QUADS {
            t.push([p(i, j), p(i + 1, j), p(i + 1, j + 1)]);
            t.push([p(i, j), p(i + 1, j + 1), p(i, j + 1)]);
        }
    }
    t
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sphere_is_closed_and_outward() {
        let t = sphere_triangles();
        assert_eq!(t.len(), 39_600);
        // Closed: every edge is used once in each direction.
        let key = |p: DVec3| p.to_array().map(f64::to_bits);
        let mut edges = std::collections::HashMap::new();
        for tri in &t {
            for k in 0..3 {
                *edges
                    .entry((key(tri[k]), key(tri[(k + 1) % 3])))
                    .or_insert(0) += 1;
            }
            let n = (tri[1] - tri[0]).cross(tri[2] - tri[0]);
            assert!(n.dot(tri[0] + tri[1] + tri[2]) > 0.0, "inward triangle");
        }
        for (&(a, b), &c) in &edges {
            assert_eq!(c, 1);
            assert_eq!(edges.get(&(b, a)), Some(&1));
        }
    }

    #[test]
    fn unknown_name_is_an_error() {
        let e = scene(Path::new("gen:cube")).unwrap().unwrap_err();
        assert!(e.to_string().contains("gen:sphere"), "{e}");
        assert!(scene(Path::new("scenes/x.obj")).is_none());
    }
}
