//! The shapes of primitives, in f64 world coordinates.
//!
//! Spheres, triangles, polygons and planes are stored as the file gives them. Every other
//! quadric is a canonical shape in object space with an affine `to_world` map: the unit sphere
//! (ellipsoid), the unit cylinder and the canonical cone frustum (z from 0 to 1), the unit cube.
//! That makes any of them exact under any `#group_begin` matrix (rotations, shears, non-uniform
//! scales), and the ray parameter t is the same in both spaces, so hits need no conversion.

use crate::geom::Aabb;
use glam::{DAffine3, DMat3, DVec2, DVec3};

/// The shape of a primitive.
#[derive(Clone, Debug, PartialEq)]
pub enum Geometry {
    /// A sphere.
    Sphere {
        /// Centre O.
        center: DVec3,
        /// Radius r > 0.
        radius: f64,
    },
    /// A triangle, with per-vertex normals for smooth shading where the file has them.
    Triangle {
        /// The corners, counter-clockwise seen from the front.
        p: [DVec3; 3],
        /// Unit vertex normals, if any.
        n: Option<[DVec3; 3]>,
    },
    /// An ellipsoid: the unit sphere mapped by `to_world` (a sphere under a non-uniform scale).
    Ellipsoid {
        /// Object (unit sphere) to world, invertible.
        to_world: DAffine3,
    },
    /// A cylinder: `to_world` maps the unit cylinder x² + y² ≤ 1, 0 ≤ z ≤ 1.
    Cylinder {
        /// Object to world, invertible.
        to_world: DAffine3,
        /// Whether the two ends are closed by disks.
        caps: bool,
    },
    /// A cone or cone frustum: `to_world` maps x² + y² ≤ (1 + (ratio − 1) z)², 0 ≤ z ≤ 1, the
    /// base of radius 1 at z = 0 and the top of radius `ratio` at z = 1.
    Cone {
        /// Object to world, invertible.
        to_world: DAffine3,
        /// Top radius over base radius, in [0, 1).
        ratio: f64,
        /// Whether the ends (those with a radius) are closed by disks.
        caps: bool,
    },
    /// A box: `to_world` maps the unit cube [0, 1]³ (axis-aligned boxes get a diagonal map).
    Box {
        /// Object to world, invertible.
        to_world: DAffine3,
    },
    /// A planar polygon of four or more corners; filled by the even-odd rule.
    Polygon {
        /// The corners in order (no two consecutive ones equal).
        points: Vec<DVec3>,
        /// Unit normal by the right-hand rule (Newell's method).
        normal: DVec3,
        /// Whether it is convex (then the cheaper edge-sign test applies).
        convex: bool,
    },
    /// An infinite plane n·p = offset. Unbounded, so it lives outside the BVH.
    Plane {
        /// Unit normal.
        normal: DVec3,
        /// n·p for points p on the plane.
        offset: f64,
    },
}

/// The kinds of primitive, one intersection routine each on the GPU.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Kind {
    /// [`Geometry::Triangle`].
    Triangle,
    /// [`Geometry::Sphere`].
    Sphere,
    /// [`Geometry::Ellipsoid`].
    Ellipsoid,
    /// [`Geometry::Cylinder`].
    Cylinder,
    /// [`Geometry::Cone`].
    Cone,
    /// [`Geometry::Box`].
    Box,
    /// [`Geometry::Polygon`] that is convex.
    ConvexPolygon,
    /// [`Geometry::Polygon`] that is not convex.
    Polygon,
    /// [`Geometry::Plane`].
    Plane,
}

impl Kind {
    /// Every kind, in the order of their GPU kind codes.
    pub const ALL: [Kind; 9] = [
        Kind::Triangle,
        Kind::Sphere,
        Kind::Ellipsoid,
        Kind::Cylinder,
        Kind::Cone,
        Kind::Box,
        Kind::ConvexPolygon,
        Kind::Polygon,
        Kind::Plane,
    ];

    /// The lower-case name used in messages, `info` and kernel names.
    pub fn name(self) -> &'static str {
        match self {
            Kind::Triangle => "triangle",
            Kind::Sphere => "sphere",
            Kind::Ellipsoid => "ellipsoid",
            Kind::Cylinder => "cylinder",
            Kind::Cone => "cone",
            Kind::Box => "box",
            Kind::ConvexPolygon => "convex-polygon",
            Kind::Polygon => "polygon",
            Kind::Plane => "plane",
        }
    }

    /// The plural, for kernel names ("triangles+boxes").
    pub fn plural(self) -> String {
        match self {
            Kind::Box => "boxes".into(),
            k => format!("{}s", k.name()),
        }
    }

    /// Whether the kind has finite bounds (and so lives in the BVH).
    pub fn bounded(self) -> bool {
        self != Kind::Plane
    }
}

/// An orthonormal pair perpendicular to the unit vector `w`.
fn basis(w: DVec3) -> (DVec3, DVec3) {
    let a = if w.x.abs() < 0.9 { DVec3::X } else { DVec3::Y };
    let u = w.cross(a).normalize();
    (u, w.cross(u))
}

/// Whether the corners `points` (in order) enclose no area: fewer than three, a non-finite
/// coordinate, or a Newell normal (twice the signed area vector; for a triangle the cross product
/// of two edges) shorter than 1e-12 of the squared size of their bounds, which is zero up to
/// rounding. Repeated corners and collinear ones both land here. Every reader drops such
/// triangles and polygons by this one test (see [`crate::scene::Scene::drop_degenerate`]).
pub fn is_degenerate(points: &[DVec3]) -> bool {
    if points.len() < 3 || !points.iter().all(|p| p.is_finite()) {
        return true;
    }
    let n = newell(points);
    let size = Aabb::from_points(points.iter().copied())
        .diagonal()
        .length();
    // A NaN (an overflowing product) counts as degenerate too.
    let len = n.length();
    len.is_nan() || len <= 1e-12 * size * size
}

/// Newell's method: the normal of a planar polygon scaled by twice its area, robust for concave
/// ones.
fn newell(pts: &[DVec3]) -> DVec3 {
    let mut n = DVec3::ZERO;
    for i in 0..pts.len() {
        let (a, b) = (pts[i], pts[(i + 1) % pts.len()]);
        n += DVec3::new(
            (a.y - b.y) * (a.z + b.z),
            (a.z - b.z) * (a.x + b.x),
            (a.x - b.x) * (a.y + b.y),
        );
    }
    n
}

impl Geometry {
    /// Whether this is a triangle or polygon without area ([`is_degenerate`]); other kinds are
    /// checked where they are made.
    pub fn is_degenerate(&self) -> bool {
        match self {
            Geometry::Triangle { p, .. } => is_degenerate(p),
            Geometry::Polygon { points, .. } => is_degenerate(points),
            _ => false,
        }
    }

    /// Which kind of primitive this is.
    pub fn kind(&self) -> Kind {
        match self {
            Geometry::Sphere { .. } => Kind::Sphere,
            Geometry::Triangle { .. } => Kind::Triangle,
            Geometry::Ellipsoid { .. } => Kind::Ellipsoid,
            Geometry::Cylinder { .. } => Kind::Cylinder,
            Geometry::Cone { .. } => Kind::Cone,
            Geometry::Box { .. } => Kind::Box,
            Geometry::Polygon { convex: true, .. } => Kind::ConvexPolygon,
            Geometry::Polygon { convex: false, .. } => Kind::Polygon,
            Geometry::Plane { .. } => Kind::Plane,
        }
    }

    /// A cylinder or cone between two end points, each with a radius (NFF's `c`).
    ///
    /// Equal radii give a cylinder; otherwise the ends are ordered so that the canonical cone's
    /// base is the wider one.
    pub fn cone_between(
        base: DVec3,
        base_radius: f64,
        apex: DVec3,
        apex_radius: f64,
        caps: bool,
    ) -> Result<Geometry, String> {
        let (r0, r1) = (base_radius.abs(), apex_radius.abs());
        let axis = apex - base;
        if axis.length() == 0.0 || !axis.is_finite() {
            return Err("cone/cylinder base and apex coincide".into());
        }
        if r0 == 0.0 && r1 == 0.0 {
            return Err("cone/cylinder has two zero radii".into());
        }
        let (b, a, rb, ra) = if r0 >= r1 {
            (base, apex, r0, r1)
        } else {
            (apex, base, r1, r0)
        };
        let h = a - b;
        let (u, v) = basis(h.normalize());
        let to_world = DAffine3 {
            matrix3: DMat3::from_cols(u * rb, v * rb, h),
            translation: b,
        };
        Ok(if ra == rb {
            Geometry::Cylinder { to_world, caps }
        } else {
            Geometry::Cone {
                to_world,
                ratio: ra / rb,
                caps,
            }
        })
    }

    /// An axis-aligned box from its corners.
    pub fn aabb(min: DVec3, max: DVec3) -> Result<Geometry, String> {
        let size = max - min;
        if !size.is_finite()
            || size.min_element().partial_cmp(&0.0) != Some(std::cmp::Ordering::Greater)
        {
            return Err(format!(
                "box has a side of length {} (must be positive)",
                size.min_element()
            ));
        }
        Ok(Geometry::Box {
            to_world: DAffine3::from_translation(min) * DAffine3::from_scale(size),
        })
    }

    /// A planar polygon from its corners in order: a triangle for three (with `normals` if
    /// given), else a convex or general polygon. Corners off the plane by more than 1e-4 of the
    /// polygon's size are an error; so are fewer than three distinct corners or no area.
    ///
    /// Vertex normals of polygons with more than three corners are dropped (the caller warns):
    /// interpolating them has no single right answer.
    pub fn polygon(points: &[DVec3], normals: Option<&[DVec3]>) -> Result<Geometry, String> {
        let mut pts: Vec<DVec3> = Vec::with_capacity(points.len());
        let mut nrm: Vec<DVec3> = Vec::new();
        for (i, &p) in points.iter().enumerate() {
            if pts.last() != Some(&p) {
                pts.push(p);
                if let Some(n) = normals {
                    nrm.push(n[i]);
                }
            }
        }
        while pts.len() > 1 && pts.first() == pts.last() {
            pts.pop();
            nrm.pop();
        }
        if pts.len() < 3 {
            return Err(format!(
                "polygon has {} distinct corners, needs at least 3",
                pts.len()
            ));
        }
        let n = newell(&pts);
        let size = Aabb::from_points(pts.iter().copied()).diagonal().length();
        let Some(normal) = n
            .try_normalize()
            .filter(|_| n.length() > 1e-12 * size * size)
        else {
            return Err("polygon has no area (its corners are collinear)".into());
        };
        let offset = normal.dot(pts[0]);
        let off_plane = pts
            .iter()
            .map(|p| (normal.dot(*p) - offset).abs())
            .fold(0.0, f64::max);
        if off_plane > 1e-4 * size {
            return Err(format!(
                "polygon is not planar: a corner lies {off_plane:.3e} off its plane ({:.1e} of its size)",
                off_plane / size
            ));
        }
        if pts.len() == 3 {
            let n =
                (nrm.len() == 3).then(|| [nrm[0], nrm[1], nrm[2]].map(|v| v.normalize_or_zero()));
            let n = n.filter(|ns| !ns.contains(&DVec3::ZERO));
            return Ok(Geometry::Triangle {
                p: [pts[0], pts[1], pts[2]],
                n,
            });
        }
        let convex = is_convex(&project(&pts, normal));
        Ok(Geometry::Polygon {
            points: pts,
            normal,
            convex,
        })
    }

    /// Whether the shape meets the closed box `b` (see [`crate::geom::overlap`] for how exact
    /// each kind's test is; every one is conservative).
    pub fn overlaps(&self, b: &Aabb) -> bool {
        use crate::geom::overlap;
        let local = |min: f64| Aabb::new(DVec3::new(min, min, 0.0), DVec3::ONE);
        match self {
            Geometry::Sphere { center, radius } => overlap::sphere_box(*center, *radius, b),
            Geometry::Triangle { p, .. } => overlap::triangle_box(p, b),
            Geometry::Polygon {
                points,
                normal,
                convex,
            } => overlap::polygon_box(points, *normal, *convex, b),
            Geometry::Ellipsoid { to_world } => {
                overlap::mapped_box(to_world, &Aabb::new(DVec3::NEG_ONE, DVec3::ONE), b)
            }
            Geometry::Cylinder { to_world, .. } | Geometry::Cone { to_world, .. } => {
                overlap::mapped_box(to_world, &local(-1.0), b)
            }
            Geometry::Box { to_world } => overlap::mapped_box(to_world, &local(0.0), b),
            Geometry::Plane { normal, offset } => overlap::plane_box(*normal, *offset, b),
        }
    }

    /// Bounds of the part of the shape inside `b` (empty if none), for the kd-tree's perfect
    /// splits. Triangles and polygons are clipped to the box (Sutherland–Hodgman,
    /// [`crate::geom::overlap::clip_polygon_bounds`]) and give the bounds of what is left; the
    /// other shapes give their bounds clipped to `b` where they overlap it, which is conservative.
    pub fn clip_bounds(&self, b: &Aabb) -> Aabb {
        use crate::geom::overlap::clip_polygon_bounds;
        let clipped = match self {
            Geometry::Triangle { p, .. } => clip_polygon_bounds(p, b),
            Geometry::Polygon {
                points,
                convex: true,
                ..
            } => clip_polygon_bounds(points, b),
            // Clipping a concave polygon leaves bridging edges along the box's faces, whose
            // bounds can reach where the polygon does not; its fan triangles (the same superset
            // the overlap test uses) clip exactly.
            Geometry::Polygon { points, .. } => (1..points.len().saturating_sub(1))
                .map(|i| clip_polygon_bounds(&[points[0], points[i], points[i + 1]], b))
                .fold(Aabb::EMPTY, |acc, c| acc.union(&c)),
            _ => Aabb::EMPTY,
        };
        if !clipped.is_empty() {
            return clipped.intersection(b);
        }
        // Not flat, or a flat shape the clipper finds outside, where a touching shape may still
        // pass the overlap test through rounding: the bounds are the safe answer.
        if !self.overlaps(b) {
            return Aabb::EMPTY;
        }
        self.bounds().intersection(b)
    }

    /// A box that holds the whole shape; infinite for planes.
    pub fn bounds(&self) -> Aabb {
        match self {
            Geometry::Sphere { center, radius } => Aabb::new(
                *center - DVec3::splat(*radius),
                *center + DVec3::splat(*radius),
            ),
            Geometry::Triangle { p, .. } => Aabb::from_points(p.iter().copied()),
            Geometry::Polygon { points, .. } => Aabb::from_points(points.iter().copied()),
            Geometry::Ellipsoid { to_world } => {
                // The extent along axis i is the length of row i of the linear part.
                let m = to_world.matrix3;
                let half = DVec3::new(m.row(0).length(), m.row(1).length(), m.row(2).length());
                Aabb::new(to_world.translation - half, to_world.translation + half)
            }
            Geometry::Cylinder { to_world, .. } => {
                disk_bounds(to_world, 0.0, 1.0).union(&disk_bounds(to_world, 1.0, 1.0))
            }
            Geometry::Cone {
                to_world, ratio, ..
            } => disk_bounds(to_world, 0.0, 1.0).union(&disk_bounds(to_world, 1.0, *ratio)),
            Geometry::Box { to_world } => Aabb::from_points((0..8).map(|i| {
                to_world.transform_point3(DVec3::new(
                    (i & 1) as f64,
                    ((i >> 1) & 1) as f64,
                    ((i >> 2) & 1) as f64,
                ))
            })),
            Geometry::Plane { .. } => Aabb::new(DVec3::NEG_INFINITY, DVec3::INFINITY),
        }
    }

    /// Apply an affine map. Spheres under a non-uniform map become ellipsoids; everything else
    /// keeps its kind.
    pub fn transformed(&self, m: &DAffine3) -> Geometry {
        let normal_matrix = m.matrix3.inverse().transpose();
        let map_normal = |n: DVec3| (normal_matrix * n).normalize_or_zero();
        match self {
            Geometry::Sphere { center, radius } => match uniform_scale(m) {
                Some(s) => Geometry::Sphere {
                    center: m.transform_point3(*center),
                    radius: radius * s,
                },
                None => Geometry::Ellipsoid {
                    to_world: *m
                        * DAffine3::from_translation(*center)
                        * DAffine3::from_scale(DVec3::splat(*radius)),
                },
            },
            Geometry::Triangle { p, n } => Geometry::Triangle {
                p: p.map(|q| m.transform_point3(q)),
                n: n.map(|ns| ns.map(map_normal)),
            },
            Geometry::Polygon {
                points,
                normal,
                convex,
            } => {
                let points: Vec<DVec3> = points.iter().map(|p| m.transform_point3(*p)).collect();
                Geometry::Polygon {
                    points,
                    normal: map_normal(*normal),
                    // Affine maps keep convexity and straight edges.
                    convex: *convex,
                }
            }
            Geometry::Ellipsoid { to_world } => Geometry::Ellipsoid {
                to_world: *m * *to_world,
            },
            Geometry::Cylinder { to_world, caps } => Geometry::Cylinder {
                to_world: *m * *to_world,
                caps: *caps,
            },
            Geometry::Cone {
                to_world,
                ratio,
                caps,
            } => Geometry::Cone {
                to_world: *m * *to_world,
                ratio: *ratio,
                caps: *caps,
            },
            Geometry::Box { to_world } => Geometry::Box {
                to_world: *m * *to_world,
            },
            Geometry::Plane { normal, offset } => {
                let p = m.transform_point3(*normal * *offset);
                let n = map_normal(*normal);
                Geometry::Plane {
                    normal: n,
                    offset: n.dot(p),
                }
            }
        }
    }
}

/// Bounds of the disk of radius `r` at height z of a canonical cylinder/cone: its image is an
/// ellipse with axes L·x·r and L·y·r, whose extent along world axis i is r·√(Lx_i² + Ly_i²).
fn disk_bounds(to_world: &DAffine3, z: f64, r: f64) -> Aabb {
    let c = to_world.transform_point3(DVec3::new(0.0, 0.0, z));
    let (u, v) = (to_world.matrix3.x_axis, to_world.matrix3.y_axis);
    let half = DVec3::new(u.x.hypot(v.x), u.y.hypot(v.y), u.z.hypot(v.z)) * r;
    Aabb::new(c - half, c + half)
}

/// The axis a polygon with this normal is projected along: the normal's largest component
/// (the projection onto the other two axes is then the least foreshortened).
pub fn dominant_axis(normal: DVec3) -> usize {
    normal.abs().max_position()
}

/// The 2D points of `points` projected along the dominant axis of `normal`, keeping the
/// remaining two axes in cyclic order (so the projected winding matches the normal's sign).
pub fn project(points: &[DVec3], normal: DVec3) -> Vec<DVec2> {
    let k = dominant_axis(normal);
    let (a, b) = ((k + 1) % 3, (k + 2) % 3);
    points.iter().map(|p| DVec2::new(p[a], p[b])).collect()
}

/// Whether a closed 2D polygon is convex: all turns one way and one full turn in total (a
/// pentagram turns one way but twice round).
pub fn is_convex(p: &[DVec2]) -> bool {
    let n = p.len();
    let mut sign = 0.0f64;
    let mut total = 0.0;
    for i in 0..n {
        let e0 = p[(i + 1) % n] - p[i];
        let e1 = p[(i + 2) % n] - p[(i + 1) % n];
        let cross = e0.perp_dot(e1);
        if cross != 0.0 {
            if sign == 0.0 {
                sign = cross.signum();
            } else if cross.signum() != sign {
                return false;
            }
        }
        total += cross.atan2(e0.dot(e1));
    }
    (total.abs() - std::f64::consts::TAU).abs() < 1e-6
}

/// The scale factor of `m` if its linear part is a rotation (or reflection) times a uniform scale.
pub fn uniform_scale(m: &DAffine3) -> Option<f64> {
    let l = m.matrix3;
    let (a, b, c) = (l.x_axis, l.y_axis, l.z_axis);
    let s = a.length();
    let tol = 4e-12 * s.max(1e-300);
    let same_len = (b.length() - s).abs() <= tol && (c.length() - s).abs() <= tol;
    let orthogonal =
        a.dot(b).abs() <= tol * s && a.dot(c).abs() <= tol * s && b.dot(c).abs() <= tol * s;
    (s > 0.0 && same_len && orthogonal).then_some(s)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spheres_under_non_uniform_scale_become_ellipsoids() {
        let s = Geometry::Sphere {
            center: DVec3::ZERO,
            radius: 1.0,
        };
        let rot = DAffine3::from_rotation_y(0.7) * DAffine3::from_scale(DVec3::splat(2.0));
        assert!(
            matches!(s.transformed(&rot), Geometry::Sphere { radius, .. } if (radius - 2.0).abs() < 1e-12)
        );
        let squash = DAffine3::from_scale(DVec3::new(0.5, 1.0, 0.5));
        let e = s.transformed(&squash);
        assert_eq!(e.kind(), Kind::Ellipsoid);
        let b = e.bounds();
        assert!((b.max - DVec3::new(0.5, 1.0, 0.5)).length() < 1e-12);
    }

    #[test]
    fn cone_bounds_are_the_caps_hull() {
        let c = Geometry::cone_between(DVec3::ZERO, 1.0, DVec3::new(0.0, 0.0, 2.0), 0.5, false)
            .unwrap();
        assert_eq!(c.kind(), Kind::Cone);
        let b = c.bounds();
        assert!(
            (b.min - DVec3::new(-1.0, -1.0, 0.0)).length() < 1e-12,
            "{b:?}"
        );
        assert!(
            (b.max - DVec3::new(1.0, 1.0, 2.0)).length() < 1e-12,
            "{b:?}"
        );
        // Narrow end first: swapped so the base is the wider one.
        let c = Geometry::cone_between(DVec3::ZERO, 0.0, DVec3::Z, 1.0, false).unwrap();
        let Geometry::Cone {
            to_world, ratio, ..
        } = c
        else {
            panic!()
        };
        assert_eq!(ratio, 0.0);
        assert!((to_world.translation - DVec3::Z).length() < 1e-15);
        let cyl = Geometry::cone_between(DVec3::ZERO, 0.5, DVec3::X, 0.5, true).unwrap();
        assert_eq!(cyl.kind(), Kind::Cylinder);
        assert!(Geometry::cone_between(DVec3::ZERO, 0.5, DVec3::ZERO, 0.5, true).is_err());
    }

    #[test]
    fn polygons_classify_and_validate() {
        let sq = [DVec3::ZERO, DVec3::X, DVec3::new(1.0, 1.0, 0.0), DVec3::Y];
        let g = Geometry::polygon(&sq, None).unwrap();
        assert_eq!(g.kind(), Kind::ConvexPolygon);
        let Geometry::Polygon { normal, .. } = g else {
            panic!()
        };
        assert!((normal - DVec3::Z).length() < 1e-15);
        // An L shape is concave.
        let l = [0.0, 0.0, 2.0, 0.0, 2.0, 1.0, 1.0, 1.0, 1.0, 2.0, 0.0, 2.0]
            .chunks(2)
            .map(|c| DVec3::new(c[0], c[1], 0.0))
            .collect::<Vec<_>>();
        assert_eq!(Geometry::polygon(&l, None).unwrap().kind(), Kind::Polygon);
        // A pentagram turns one way all along, but twice round: not convex.
        let star: Vec<DVec3> = (0..5)
            .map(|i| {
                let a = i as f64 * 4.0 * std::f64::consts::PI / 5.0;
                DVec3::new(a.cos(), a.sin(), 0.0)
            })
            .collect();
        assert_eq!(
            Geometry::polygon(&star, None).unwrap().kind(),
            Kind::Polygon
        );
        assert_eq!(
            Geometry::polygon(&sq[..3], None).unwrap().kind(),
            Kind::Triangle
        );
        let bent = [DVec3::ZERO, DVec3::X, DVec3::new(1.0, 1.0, 0.3), DVec3::Y];
        assert!(
            Geometry::polygon(&bent, None)
                .unwrap_err()
                .contains("not planar")
        );
        let line = [DVec3::ZERO, DVec3::X, DVec3::X * 2.0, DVec3::X * 3.0];
        assert!(
            Geometry::polygon(&line, None)
                .unwrap_err()
                .contains("no area")
        );
        assert!(Geometry::polygon(&[DVec3::ZERO, DVec3::ZERO, DVec3::X], None).is_err());
    }

    #[test]
    fn planes_transform_through_the_inverse_transpose() {
        let p = Geometry::Plane {
            normal: DVec3::Y,
            offset: 1.0,
        };
        let m = DAffine3::from_translation(DVec3::new(0.0, 2.0, 0.0))
            * DAffine3::from_scale(DVec3::new(1.0, 3.0, 1.0));
        let Geometry::Plane { normal, offset } = p.transformed(&m) else {
            panic!()
        };
        assert!((normal - DVec3::Y).length() < 1e-15 && (offset - 5.0).abs() < 1e-12);
    }
}
