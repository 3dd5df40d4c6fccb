//! Canonical quadrics and the unit box in object space (f64; `shaders/cylinder.wgsl`,
//! `cone.wgsl`, `box.wgsl`, `ellipsoid.wgsl` are the f32 twins).
//!
//! The ray comes in already mapped to object space, its direction of any length, so the t found
//! here is the world t too. Every routine returns the nearest t > 0, from outside or inside.

use glam::DVec3;

/// Both roots of a·t² + 2h·t + c = 0 in ascending order, given disc = h² − ac ≥ 0, computed
/// without cancellation (q = −(h + sign(h)√disc), roots q/a and c/q).
pub fn roots(a: f64, h: f64, c: f64, disc: f64) -> Option<(f64, f64)> {
    if disc < 0.0 {
        return None;
    }
    if a == 0.0 {
        // Linear: 2h·t + c = 0.
        return (h != 0.0).then(|| {
            let t = -c / (2.0 * h);
            (t, t)
        });
    }
    let q = -(h + if h >= 0.0 { 1.0 } else { -1.0 } * disc.sqrt());
    let t0 = q / a;
    let t1 = if q != 0.0 { c / q } else { t0 };
    Some(if t0 <= t1 { (t0, t1) } else { (t1, t0) })
}

fn nearer(best: Option<f64>, t: f64) -> Option<f64> {
    if t > 0.0 && t.is_finite() && best.is_none_or(|b| t < b) {
        Some(t)
    } else {
        best
    }
}

/// The disk of radius `r` in the plane z = `z`: nearest hit, folded into `best`.
fn disk(o: DVec3, d: DVec3, z: f64, r: f64, best: Option<f64>) -> Option<f64> {
    if d.z == 0.0 {
        return best;
    }
    let t = (z - o.z) / d.z;
    let p = o + d * t;
    if p.x * p.x + p.y * p.y <= r * r {
        nearer(best, t)
    } else {
        best
    }
}

/// The unit sphere |p| = 1.
pub fn unit_sphere(o: DVec3, d: DVec3) -> Option<f64> {
    let a = d.dot(d);
    let h = o.dot(d);
    let perp = o - d * (h / a);
    let disc = a * (1.0 - perp.dot(perp));
    let (t0, t1) = roots(a, h, o.dot(o) - 1.0, disc)?;
    super::first_positive(t0, t1)
}

/// The unit cylinder x² + y² = 1, 0 ≤ z ≤ 1, closed by two unit disks if `caps`.
pub fn unit_cylinder(o: DVec3, d: DVec3, caps: bool) -> Option<f64> {
    let mut best = None;
    let a = d.x * d.x + d.y * d.y;
    if a > 0.0 {
        let h = o.x * d.x + o.y * d.y;
        // The 2D distance of the axis from the ray's line, as a vector difference.
        let px = o.x - d.x * (h / a);
        let py = o.y - d.y * (h / a);
        let disc = a * (1.0 - (px * px + py * py));
        if let Some((t0, t1)) = roots(a, h, o.x * o.x + o.y * o.y - 1.0, disc) {
            for t in [t0, t1] {
                let z = o.z + t * d.z;
                if (0.0..=1.0).contains(&z) {
                    best = nearer(best, t);
                }
            }
        }
    }
    if caps {
        best = disk(o, d, 0.0, 1.0, best);
        best = disk(o, d, 1.0, 1.0, best);
    }
    best
}

/// The canonical cone frustum x² + y² = (1 + (ratio − 1)z)², 0 ≤ z ≤ 1, closed if `caps`.
///
/// Solved from the ray's closest approach to the cone's centre (then that distance is added
/// back), as the f32 twin must do to keep its discriminant from cancelling.
pub fn unit_cone(o_far: DVec3, d: DVec3, ratio: f64, caps: bool) -> Option<f64> {
    let shift = -(o_far - DVec3::new(0.0, 0.0, 0.5)).dot(d) / d.dot(d);
    let o = o_far + d * shift;
    let k = ratio - 1.0;
    let r0 = 1.0 + k * o.z;
    let a = d.x * d.x + d.y * d.y - k * k * d.z * d.z;
    let h = o.x * d.x + o.y * d.y - k * d.z * r0;
    let c = o.x * o.x + o.y * o.y - r0 * r0;
    let mut best = None;
    if let Some((t0, t1)) = roots(a, h, c, h * h - a * c) {
        for t in [t0, t1] {
            let z = o.z + t * d.z;
            if (0.0..=1.0).contains(&z) {
                best = nearer(best, t + shift);
            }
        }
    }
    if caps {
        best = disk(o_far, d, 0.0, 1.0, best);
        if ratio > 0.0 {
            best = disk(o_far, d, 1.0, ratio, best);
        }
    }
    best
}

/// The unit cube [0, 1]³, by slabs.
pub fn unit_box(o: DVec3, d: DVec3) -> Option<f64> {
    let inv = DVec3::ONE / d;
    let t0 = -o * inv;
    let t1 = (DVec3::ONE - o) * inv;
    let (mut near, mut far) = (f64::NEG_INFINITY, f64::INFINITY);
    for a in 0..3 {
        let (lo, hi) = if t0[a] <= t1[a] {
            (t0[a], t1[a])
        } else {
            (t1[a], t0[a])
        };
        // A ray parallel to a slab and outside it gives NaN or ±∞ bounds; NaN never narrows.
        if d[a] == 0.0 {
            if o[a] < 0.0 || o[a] > 1.0 {
                return None;
            }
            continue;
        }
        near = near.max(lo);
        far = far.min(hi);
    }
    if near > far {
        return None;
    }
    super::first_positive(near, far)
}

/// The outward normal of the unit cylinder at object-space point `p` (side or cap, whichever
/// surface `p` is closest to; at the rim either is right).
pub fn cylinder_normal(p: DVec3, caps: bool) -> DVec3 {
    let side = ((p.x * p.x + p.y * p.y).sqrt() - 1.0).abs();
    if caps && p.z.abs() < side && p.z.abs() <= (p.z - 1.0).abs() {
        return DVec3::NEG_Z;
    }
    if caps && (p.z - 1.0).abs() < side {
        return DVec3::Z;
    }
    DVec3::new(p.x, p.y, 0.0).normalize_or_zero()
}

/// The outward normal of the canonical cone at object-space point `p`: the gradient of
/// x² + y² − r(z)², or ∓z on the caps.
pub fn cone_normal(p: DVec3, ratio: f64, caps: bool) -> DVec3 {
    let k = ratio - 1.0;
    let r = 1.0 + k * p.z;
    let side = ((p.x * p.x + p.y * p.y).sqrt() - r).abs();
    if caps && p.z.abs() < side && p.z.abs() <= (p.z - 1.0).abs() {
        return DVec3::NEG_Z;
    }
    if caps && ratio > 0.0 && (p.z - 1.0).abs() < side {
        return DVec3::Z;
    }
    DVec3::new(p.x, p.y, -k * r).normalize_or_zero()
}

/// The outward normal of the unit cube at object-space point `p`: the face it is closest to.
pub fn box_normal(p: DVec3) -> DVec3 {
    let q = p - DVec3::splat(0.5);
    let a = q.abs().max_position();
    let mut n = DVec3::ZERO;
    n[a] = q[a].signum();
    n
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cylinder_side_caps_and_inside() {
        // Through the side, along x.
        assert_eq!(
            unit_cylinder(DVec3::new(-3.0, 0.0, 0.5), DVec3::X, false),
            Some(2.0)
        );
        // From inside, hits the far wall.
        assert_eq!(
            unit_cylinder(DVec3::new(0.0, 0.0, 0.5), DVec3::X, false),
            Some(1.0)
        );
        // Down the axis: only the caps.
        assert_eq!(
            unit_cylinder(DVec3::new(0.0, 0.0, 3.0), DVec3::NEG_Z, false),
            None
        );
        assert_eq!(
            unit_cylinder(DVec3::new(0.0, 0.0, 3.0), DVec3::NEG_Z, true),
            Some(2.0)
        );
        // Above the top, missing the side's z range.
        assert_eq!(
            unit_cylinder(DVec3::new(-3.0, 0.0, 1.5), DVec3::X, true),
            None
        );
        // Open cylinder seen from outside at an angle: enters through the top opening, hits the inside wall.
        let t =
            unit_cylinder(DVec3::new(0.0, 0.0, 2.0), DVec3::new(1.0, 0.0, -1.0), false).unwrap();
        assert!((t - 1.0).abs() < 1e-12, "{t}");
    }

    #[test]
    fn cone_side_apex_and_caps() {
        // A point cone (ratio 0): radius 1 at z = 0 down to 0 at z = 1.
        let t = unit_cone(DVec3::new(-3.0, 0.0, 0.5), DVec3::X, 0.0, false).unwrap();
        assert!((t - 2.5).abs() < 1e-12, "{t}");
        // The mirror nappe above the apex is not part of it.
        assert_eq!(
            unit_cone(DVec3::new(-3.0, 0.0, 1.5), DVec3::X, 0.0, false),
            None
        );
        // Base cap from below.
        assert_eq!(
            unit_cone(DVec3::new(0.2, 0.0, -1.0), DVec3::Z, 0.0, true),
            Some(1.0)
        );
        let n = cone_normal(DVec3::new(0.5, 0.0, 0.5), 0.0, false);
        assert!(
            (n - DVec3::new(1.0, 0.0, 1.0).normalize()).length() < 1e-12,
            "{n}"
        );
    }

    #[test]
    fn box_from_outside_inside_and_parallel() {
        assert_eq!(unit_box(DVec3::new(-1.0, 0.5, 0.5), DVec3::X), Some(1.0));
        assert_eq!(unit_box(DVec3::new(0.5, 0.5, 0.5), DVec3::X), Some(0.5));
        assert_eq!(unit_box(DVec3::new(-1.0, 1.5, 0.5), DVec3::X), None);
        assert_eq!(
            unit_box(DVec3::new(-1.0, 1.0, 0.5), DVec3::new(1.0, -0.0, 0.0)),
            Some(1.0)
        );
        assert_eq!(box_normal(DVec3::new(0.0, 0.5, 0.4)), DVec3::NEG_X);
    }

    #[test]
    fn unit_sphere_from_far_away() {
        let t = unit_sphere(DVec3::new(0.0, 0.0, 1e6), DVec3::NEG_Z).unwrap();
        assert!((t - (1e6 - 1.0)).abs() < 1e-9);
    }
}
