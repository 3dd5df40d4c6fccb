//! Whether a primitive's shape meets a closed axis-aligned box: what lets a grid cell, octree
//! leaf or kd-tree leaf reference a primitive only where the shape really is, not wherever its
//! bounding box reaches (a long diagonal triangle's box covers many cells it never touches).
//!
//! Convex shapes are tested with the separating axis theorem (Gottschalk, Lin & Manocha 1996;
//! for triangles, Akenine-Möller 2001): two convex sets are disjoint exactly when their
//! projections onto some axis are, and for polyhedra it suffices to try the face normals of
//! both and the cross products of their edge directions. Touching counts as overlap.
//!
//! | shape | test |
//! |---|---|
//! | triangle, convex polygon | exact (SAT: box axes, the plane's normal, edge × box axis) |
//! | box (any affine map of the unit cube) | exact (SAT: 3 + 3 face normals, 9 edge crosses) |
//! | sphere | exact (distance from the centre to the box) |
//! | concave polygon | its fan triangles (a superset of the even-odd interior) |
//! | ellipsoid, cylinder, cone | their oriented bounding box: the unit shape's local box under the map |
//! | plane | exact (the box's corners on both sides) |

use super::Aabb;
use glam::{DAffine3, DVec3};

/// Whether the convex hull of `points` meets `b`, given the hull's edge directions and face
/// normals (any lengths; zero vectors are harmless).
pub fn convex_hull_box(points: &[DVec3], edges: &[DVec3], normals: &[DVec3], b: &Aabb) -> bool {
    if points.is_empty() || b.is_empty() {
        return false;
    }
    let c = b.center();
    let h = b.diagonal() * 0.5;
    // Separated along `axis` when the hull's projection lies wholly beyond the box's radius.
    let separated = |axis: DVec3| {
        let r = h.x * axis.x.abs() + h.y * axis.y.abs() + h.z * axis.z.abs();
        let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
        for p in points {
            let s = axis.dot(*p - c);
            lo = lo.min(s);
            hi = hi.max(s);
        }
        lo > r || hi < -r
    };
    for axis in [DVec3::X, DVec3::Y, DVec3::Z] {
        if separated(axis) {
            return false;
        }
    }
    for &n in normals {
        if separated(n) {
            return false;
        }
    }
    for &e in edges {
        for axis in [DVec3::X, DVec3::Y, DVec3::Z] {
            if separated(axis.cross(e)) {
                return false;
            }
        }
    }
    true
}

/// Whether the triangle meets the closed box.
pub fn triangle_box(p: &[DVec3; 3], b: &Aabb) -> bool {
    let edges = [p[1] - p[0], p[2] - p[1], p[0] - p[2]];
    let n = edges[0].cross(edges[1]);
    convex_hull_box(p, &edges, &[n], b)
}

/// Whether the planar polygon meets the closed box: exact for convex ones, its fan triangles for
/// the others (every point of an even-odd interior lies in some fan triangle).
pub fn polygon_box(points: &[DVec3], normal: DVec3, convex: bool, b: &Aabb) -> bool {
    if convex {
        let edges: Vec<DVec3> = (0..points.len())
            .map(|i| points[(i + 1) % points.len()] - points[i])
            .collect();
        return convex_hull_box(points, &edges, &[normal], b);
    }
    (1..points.len().saturating_sub(1))
        .any(|i| triangle_box(&[points[0], points[i], points[i + 1]], b))
}

/// Whether the sphere's surface meets the closed box. A box wholly inside the sphere holds no
/// point of the surface, and a ray meets a sphere only on its surface, so such a box need not
/// reference it.
pub fn sphere_box(center: DVec3, radius: f64, b: &Aabb) -> bool {
    let nearest = center.clamp(b.min, b.max);
    if (nearest - center).length_squared() > radius * radius {
        return false;
    }
    // Farthest corner inside the sphere: the box is inside, away from the surface.
    let far = DVec3::select((center - b.min).cmpgt(b.max - center), b.min, b.max);
    (far - center).length_squared() >= radius * radius
}

/// Whether the image of the box `local` under `to_world` (a parallelepiped) meets the box `b`.
pub fn mapped_box(to_world: &DAffine3, local: &Aabb, b: &Aabb) -> bool {
    let corners: Vec<DVec3> = (0..8)
        .map(|i| {
            to_world.transform_point3(DVec3::new(
                if i & 1 == 0 { local.min.x } else { local.max.x },
                if i & 2 == 0 { local.min.y } else { local.max.y },
                if i & 4 == 0 { local.min.z } else { local.max.z },
            ))
        })
        .collect();
    let m = to_world.matrix3;
    let edges = [m.x_axis, m.y_axis, m.z_axis];
    let normals = [
        edges[1].cross(edges[2]),
        edges[2].cross(edges[0]),
        edges[0].cross(edges[1]),
    ];
    convex_hull_box(&corners, &edges, &normals, b)
}

/// Whether the plane n·p = offset meets the closed box.
pub fn plane_box(normal: DVec3, offset: f64, b: &Aabb) -> bool {
    let c = b.center();
    let h = b.diagonal() * 0.5;
    let r = h.x * normal.x.abs() + h.y * normal.y.abs() + h.z * normal.z.abs();
    (normal.dot(c) - offset).abs() <= r
}

/// The part of the planar polygon `points` (a triangle or any closed loop of corners) inside the
/// closed box `b`, by Sutherland–Hodgman: the loop is clipped against the six slab planes in
/// turn, each pass keeping the corners on the inner side and adding the crossings of the edges
/// that cross the plane. Empty where the polygon misses the box.
///
/// The box is convex, so the result is exact for convex polygons; for a concave loop it holds the
/// clipped region plus zero-width edges along the box's faces, whose corners still lie in the
/// region's closure, so the bounds of the result are the bounds of the polygon's part inside the
/// box either way (up to rounding in the crossings; callers pad).
pub fn clip_polygon_box(points: &[DVec3], b: &Aabb) -> Vec<DVec3> {
    let mut poly = points.to_vec();
    let mut next = Vec::with_capacity(poly.len() + 6);
    if b.is_empty() {
        poly.clear();
        return poly;
    }
    for axis in 0..3 {
        for (bound, upper) in [(b.min[axis], false), (b.max[axis], true)] {
            next.clear();
            clip_pass(&poly, axis, bound, upper, |p| next.push(p));
            std::mem::swap(&mut poly, &mut next);
        }
    }
    poly
}

/// The bounds of [`clip_polygon_box`]'s result (empty where it is), without allocating for
/// polygons of up to 10 corners (triangles, in the kd-tree's build, call this millions of times).
pub fn clip_polygon_bounds(points: &[DVec3], b: &Aabb) -> Aabb {
    // Each pass adds at most one corner: a polygon of k corners never exceeds k + 6.
    const CAP: usize = 16;
    if points.len() > CAP - 6 {
        return Aabb::from_points(clip_polygon_box(points, b));
    }
    if b.is_empty() {
        return Aabb::EMPTY;
    }
    let mut bufs = [[DVec3::ZERO; CAP]; 2];
    let mut len = points.len();
    bufs[0][..len].copy_from_slice(points);
    let mut cur = 0;
    for axis in 0..3 {
        for (bound, upper) in [(b.min[axis], false), (b.max[axis], true)] {
            let (src, dst) = if cur == 0 {
                let (x, y) = bufs.split_at_mut(1);
                (&x[0], &mut y[0])
            } else {
                let (x, y) = bufs.split_at_mut(1);
                (&y[0], &mut x[0])
            };
            let mut n = 0;
            clip_pass(&src[..len], axis, bound, upper, |p| {
                dst[n] = p;
                n += 1;
            });
            len = n;
            cur ^= 1;
        }
    }
    Aabb::from_points(bufs[cur][..len].iter().copied())
}

/// One Sutherland–Hodgman pass: the corners of `poly` on the inner side of the plane
/// `p[axis] = bound` (below it where `upper`), with the crossings of the edges that cross it.
fn clip_pass(poly: &[DVec3], axis: usize, bound: f64, upper: bool, mut emit: impl FnMut(DVec3)) {
    let Some(&last) = poly.last() else {
        return;
    };
    let inside = |p: &DVec3| {
        if upper {
            p[axis] <= bound
        } else {
            p[axis] >= bound
        }
    };
    let mut prev = last;
    for &cur in poly {
        let (ci, pi) = (inside(&cur), inside(&prev));
        if ci != pi {
            let t = (bound - prev[axis]) / (cur[axis] - prev[axis]);
            let mut x = prev + (cur - prev) * t;
            // On the plane exactly, whatever the rounding of t.
            x[axis] = bound;
            emit(x);
        }
        if ci {
            emit(cur);
        }
        prev = cur;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{RngExt, SeedableRng};

    fn unit() -> Aabb {
        Aabb::new(DVec3::ZERO, DVec3::ONE)
    }

    #[test]
    fn triangles_near_and_far_from_a_box() {
        let b = unit();
        // Inside, touching a face, crossing a corner region without a vertex inside.
        assert!(triangle_box(
            &[
                DVec3::splat(0.2),
                DVec3::splat(0.3),
                DVec3::new(0.2, 0.8, 0.5)
            ],
            &b
        ));
        assert!(triangle_box(
            &[
                DVec3::new(1.0, 0.0, 0.0),
                DVec3::new(2.0, 0.0, 0.0),
                DVec3::new(1.0, 1.0, 0.0)
            ],
            &b
        ));
        assert!(triangle_box(
            &[
                DVec3::new(-1.0, 0.5, 0.5),
                DVec3::new(2.0, 0.5, -1.0),
                DVec3::new(2.0, 0.5, 2.0)
            ],
            &b
        ));
        // Its bounding box covers the unit box, the triangle passes beside the corner (1,1,·):
        // the plane x + y = 2.5 misses the box.
        assert!(!triangle_box(
            &[
                DVec3::new(2.5, 0.0, -1.0),
                DVec3::new(0.0, 2.5, -1.0),
                DVec3::new(1.25, 1.25, 2.0)
            ],
            &b
        ));
        // A sliver beside the box's edge at (1, 1, ·), its bounding box over the box.
        assert!(!triangle_box(
            &[
                DVec3::new(2.6, -0.5, 0.5),
                DVec3::new(-0.5, 2.6, 0.5),
                DVec3::new(-0.5, 2.6, 0.50001)
            ],
            &b
        ));
        assert!(triangle_box(
            &[
                DVec3::new(1.6, -0.5, 0.5),
                DVec3::new(-0.5, 1.6, 0.5),
                DVec3::new(-0.5, 1.6, 0.50001)
            ],
            &b
        ));
    }

    /// Sample points of each shape: where a sample lies in the box the test must say yes, and
    /// where it says no, no sample may lie in the box.
    #[test]
    fn tests_agree_with_sampled_points() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let mut yes = 0;
        for _ in 0..3000 {
            let r = |rng: &mut rand_chacha::ChaCha8Rng| {
                DVec3::new(rng.random(), rng.random(), rng.random()) * 3.0 - DVec3::ONE
            };
            let tri = [r(&mut rng), r(&mut rng), r(&mut rng)];
            let hit = triangle_box(&tri, &unit());
            let mut sampled = false;
            for _ in 0..200 {
                let (mut u, mut v): (f64, f64) = (rng.random(), rng.random());
                if u + v > 1.0 {
                    (u, v) = (1.0 - u, 1.0 - v);
                }
                let p = tri[0] + (tri[1] - tri[0]) * u + (tri[2] - tri[0]) * v;
                if p.cmpge(DVec3::ZERO).all() && p.cmple(DVec3::ONE).all() {
                    sampled = true;
                }
            }
            assert!(hit || !sampled, "{tri:?}: a sample lies in the box");
            yes += hit as u32;
        }
        assert!(yes > 300);
    }

    #[test]
    fn spheres_boxes_and_planes() {
        let b = unit();
        assert!(sphere_box(DVec3::new(1.5, 0.5, 0.5), 0.6, &b));
        assert!(!sphere_box(DVec3::new(1.5, 1.5, 1.5), 0.8, &b)); // 0.866 to the corner
        assert!(!sphere_box(DVec3::splat(0.5), 10.0, &b)); // box deep inside: no surface
        assert!(sphere_box(DVec3::splat(0.5), 0.7, &b)); // surface crosses the corners
        let rot = DAffine3::from_rotation_z(std::f64::consts::FRAC_PI_4);
        // A unit cube rotated 45° about z at x = 2.3: its nearest edge reaches 2.3 − 0.707.
        let m = DAffine3::from_translation(DVec3::new(2.3, 0.5, 0.0))
            * rot
            * DAffine3::from_translation(DVec3::splat(-0.5));
        let cube = Aabb::new(DVec3::ZERO, DVec3::ONE);
        assert!(!mapped_box(&m, &cube, &b));
        let m = DAffine3::from_translation(DVec3::new(1.6, 0.5, 0.0))
            * rot
            * DAffine3::from_translation(DVec3::splat(-0.5));
        assert!(mapped_box(&m, &cube, &b));
        assert!(plane_box(DVec3::new(1.0, 1.0, 0.0).normalize(), 1.0, &b));
        assert!(!plane_box(DVec3::X, 1.5, &b));
        assert!(plane_box(DVec3::X, 1.0, &b));
        // A concave L-shaped polygon whose notch holds the box's corner region.
        let l = [
            DVec3::new(-1.0, -1.0, 0.5),
            DVec3::new(3.0, -1.0, 0.5),
            DVec3::new(3.0, -0.5, 0.5),
            DVec3::new(-0.5, -0.5, 0.5),
            DVec3::new(-0.5, 3.0, 0.5),
            DVec3::new(-1.0, 3.0, 0.5),
        ];
        assert!(!polygon_box(&l, DVec3::Z, false, &b));
        assert!(polygon_box(
            &l,
            DVec3::Z,
            false,
            &Aabb::new(DVec3::new(-0.6, -0.6, 0.4), DVec3::new(0.0, 0.0, 0.6))
        ));
    }

    #[test]
    fn sutherland_hodgman_clips_polygons_to_the_box() {
        let b = unit();
        // A triangle in the plane y = 0.5 that covers the box's whole cross-section there.
        let t = [
            DVec3::new(-1.0, 0.5, 0.5),
            DVec3::new(2.0, 0.5, -1.0),
            DVec3::new(2.0, 0.5, 2.0),
        ];
        let c = Aabb::from_points(clip_polygon_box(&t, &b));
        assert_eq!(
            c,
            Aabb::new(DVec3::new(0.0, 0.5, 0.0), DVec3::new(1.0, 0.5, 1.0))
        );
        assert_eq!(clip_polygon_bounds(&t, &b), c);
        // x + y ≤ 3 meets the box [1.5, 3]² × [−1, 1] in one corner point, where the triangle's
        // bounds clipped to the box would keep the whole box's xy extent.
        let t = [
            DVec3::ZERO,
            DVec3::new(3.0, 0.0, 0.0),
            DVec3::new(0.0, 3.0, 0.0),
        ];
        let corner = Aabb::new(DVec3::new(1.5, 1.5, -1.0), DVec3::new(3.0, 3.0, 1.0));
        let c = Aabb::from_points(clip_polygon_box(&t, &corner));
        assert!(
            (c.min - DVec3::new(1.5, 1.5, 0.0)).abs().max_element() < 1e-12,
            "{c:?}"
        );
        assert!(
            (c.max - DVec3::new(1.5, 1.5, 0.0)).abs().max_element() < 1e-12,
            "{c:?}"
        );
        // Missing the box: nothing left.
        let far = [
            DVec3::splat(2.0),
            DVec3::splat(3.0),
            DVec3::new(2.0, 3.0, 2.5),
        ];
        assert!(clip_polygon_box(&far, &b).is_empty());
        // Random triangles: every sample inside the box lies in the clipped bounds, which lie in
        // the triangle's bounds clipped to the box.
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(9);
        let mut tighter = 0;
        for _ in 0..2000 {
            let r = |rng: &mut rand_chacha::ChaCha8Rng| {
                DVec3::new(rng.random(), rng.random(), rng.random()) * 3.0 - DVec3::ONE
            };
            let tri = [r(&mut rng), r(&mut rng), r(&mut rng)];
            let pts = clip_polygon_box(&tri, &b);
            let c = Aabb::from_points(pts.iter().copied());
            assert_eq!(clip_polygon_bounds(&tri, &b), c);
            let loose = Aabb::from_points(tri).intersection(&b);
            let grown_loose = Aabb::new(
                loose.min - DVec3::splat(1e-12),
                loose.max + DVec3::splat(1e-12),
            );
            assert!(grown_loose.contains(&c), "{tri:?}: {c:?} outside {loose:?}");
            assert_eq!(pts.is_empty(), !triangle_box(&tri, &b), "{tri:?}");
            if !c.is_empty() && (loose.diagonal() - c.diagonal()).max_element() > 1e-3 {
                tighter += 1;
            }
            for _ in 0..100 {
                let (mut u, mut v): (f64, f64) = (rng.random(), rng.random());
                if u + v > 1.0 {
                    (u, v) = (1.0 - u, 1.0 - v);
                }
                let p = tri[0] + (tri[1] - tri[0]) * u + (tri[2] - tri[0]) * v;
                if p.cmpge(DVec3::ZERO).all() && p.cmple(DVec3::ONE).all() {
                    let grown = Aabb::new(c.min - DVec3::splat(1e-12), c.max + DVec3::splat(1e-12));
                    assert!(
                        grown.contains(&Aabb::new(p, p)),
                        "{tri:?}: sample {p} outside {c:?}"
                    );
                }
            }
        }
        assert!(tighter > 100, "{tighter}");
    }
}
