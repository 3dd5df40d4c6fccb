//! Ray–triangle intersection, three ways (f64; `shaders/triangle_*.wgsl` are the f32 twins).

use super::Ray;
use glam::DVec3;

/// How to intersect a ray with a triangle.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Default, clap::ValueEnum, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum TriangleMethod {
    /// The lecture: intersect the plane P·N + d = 0, then the edge-normal inside test
    /// N_i = (T_{i+1} − P0) × (T_i − P0), (P − P0)·N_i of one sign for all three sides.
    Lecture,
    /// Möller–Trumbore: the parametric test (α, β ≥ 0, α + β ≤ 1) solved with Cramer's rule.
    Mt,
    /// Woop, Benthin, Wald, "Watertight Ray/Triangle Intersection" (JCGT 2013): shear to ray
    /// space and test signed edge functions there; no ray slips between two triangles that share
    /// an edge.
    #[default]
    Watertight,
}

impl TriangleMethod {
    /// Every routine.
    pub const ALL: [TriangleMethod; 3] = [
        TriangleMethod::Lecture,
        TriangleMethod::Mt,
        TriangleMethod::Watertight,
    ];

    /// The name used on the command line and in kernel names.
    pub fn name(self) -> &'static str {
        match self {
            TriangleMethod::Lecture => "lecture",
            TriangleMethod::Mt => "mt",
            TriangleMethod::Watertight => "watertight",
        }
    }
}

/// A ray–triangle hit: distance and barycentrics (P = (1−u−v)·p0 + u·p1 + v·p2).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TriHit {
    /// Ray parameter.
    pub t: f64,
    /// Weight of p1.
    pub u: f64,
    /// Weight of p2.
    pub v: f64,
}

/// The hit of `ray` with triangle `p` for t > 0, with the chosen method.
pub fn intersect(ray: &Ray, p: &[DVec3; 3], method: TriangleMethod) -> Option<TriHit> {
    match method {
        TriangleMethod::Lecture => lecture(ray, p),
        TriangleMethod::Mt => moller_trumbore(ray, p),
        TriangleMethod::Watertight => watertight(ray, p),
    }
}

fn lecture(ray: &Ray, p: &[DVec3; 3]) -> Option<TriHit> {
    let n = (p[1] - p[0]).cross(p[2] - p[0]);
    let d = -n.dot(p[0]);
    let denom = ray.dir.dot(n);
    if denom == 0.0 {
        return None;
    }
    let t = -(ray.origin.dot(n) + d) / denom;
    if t <= 0.0 || !t.is_finite() {
        return None;
    }
    // (P − P0)·N_i = t V·N_i, so the sign test needs only V·N_i.
    let v = [p[0] - ray.origin, p[1] - ray.origin, p[2] - ray.origin];
    let s = [
        ray.dir.dot(v[1].cross(v[0])),
        ray.dir.dot(v[2].cross(v[1])),
        ray.dir.dot(v[0].cross(v[2])),
    ];
    let inside =
        (s[0] >= 0.0 && s[1] >= 0.0 && s[2] >= 0.0) || (s[0] <= 0.0 && s[1] <= 0.0 && s[2] <= 0.0);
    if !inside {
        return None;
    }
    let sum = s[0] + s[1] + s[2];
    if sum == 0.0 {
        return None;
    }
    // s[1] is the sub-volume opposite p0, etc.: they are the barycentric weights up to scale.
    Some(TriHit {
        t,
        u: s[2] / sum,
        v: s[0] / sum,
    })
}

fn moller_trumbore(ray: &Ray, p: &[DVec3; 3]) -> Option<TriHit> {
    let e1 = p[1] - p[0];
    let e2 = p[2] - p[0];
    let pv = ray.dir.cross(e2);
    let det = e1.dot(pv);
    if det == 0.0 {
        return None;
    }
    let inv = 1.0 / det;
    let s = ray.origin - p[0];
    let u = s.dot(pv) * inv;
    if !(0.0..=1.0).contains(&u) {
        return None;
    }
    let q = s.cross(e1);
    let v = ray.dir.dot(q) * inv;
    if v < 0.0 || u + v > 1.0 {
        return None;
    }
    let t = e2.dot(q) * inv;
    (t > 0.0).then_some(TriHit { t, u, v })
}

fn watertight(ray: &Ray, p: &[DVec3; 3]) -> Option<TriHit> {
    let d = ray.dir;
    // Largest component of d becomes z; swap x and y to keep the winding.
    let kz = d.abs().max_position();
    let mut kx = (kz + 1) % 3;
    let mut ky = (kx + 1) % 3;
    if d[kz] < 0.0 {
        std::mem::swap(&mut kx, &mut ky);
    }
    let sz = 1.0 / d[kz];
    let sx = d[kx] * sz;
    let sy = d[ky] * sz;
    let a = p[0] - ray.origin;
    let b = p[1] - ray.origin;
    let c = p[2] - ray.origin;
    let ax = a[kx] - sx * a[kz];
    let ay = a[ky] - sy * a[kz];
    let bx = b[kx] - sx * b[kz];
    let by = b[ky] - sy * b[kz];
    let cx = c[kx] - sx * c[kz];
    let cy = c[ky] - sy * c[kz];
    let u = cx * by - cy * bx;
    let v = ax * cy - ay * cx;
    let w = bx * ay - by * ax;
    if (u < 0.0 || v < 0.0 || w < 0.0) && (u > 0.0 || v > 0.0 || w > 0.0) {
        return None;
    }
    let det = u + v + w;
    if det == 0.0 {
        return None;
    }
    let az = sz * a[kz];
    let bz = sz * b[kz];
    let cz = sz * c[kz];
    let t_scaled = u * az + v * bz + w * cz;
    let t = t_scaled / det;
    if t <= 0.0 || !t.is_finite() {
        return None;
    }
    Some(TriHit {
        t,
        u: v / det,
        v: w / det,
    })
}

/// The geometric normal (p1 − p0) × (p2 − p0), unit length.
pub fn geometric_normal(p: &[DVec3; 3]) -> DVec3 {
    (p[1] - p[0]).cross(p[2] - p[0]).normalize_or_zero()
}

#[cfg(test)]
mod tests {
    use super::*;

    const METHODS: [TriangleMethod; 3] = [
        TriangleMethod::Lecture,
        TriangleMethod::Mt,
        TriangleMethod::Watertight,
    ];
    const TRI: [DVec3; 3] = [
        DVec3::new(0.0, 0.0, 0.0),
        DVec3::new(1.0, 0.0, 0.0),
        DVec3::new(0.0, 1.0, 0.0),
    ];

    #[test]
    fn all_methods_agree_on_a_plain_hit() {
        for m in METHODS {
            for dir in [DVec3::NEG_Z, DVec3::Z] {
                let r = Ray::new(DVec3::new(0.25, 0.5, -2.0 * dir.z), dir);
                let h = intersect(&r, &TRI, m).unwrap_or_else(|| panic!("{m:?} {dir}"));
                assert!((h.t - 2.0).abs() < 1e-12, "{m:?}");
                assert!(
                    (h.u - 0.25).abs() < 1e-12 && (h.v - 0.5).abs() < 1e-12,
                    "{m:?} {h:?}"
                );
            }
            let r = Ray::new(DVec3::new(0.75, 0.75, 1.0), DVec3::NEG_Z);
            assert_eq!(intersect(&r, &TRI, m), None, "{m:?} outside");
            let r = Ray::new(DVec3::new(0.25, 0.25, 1.0), DVec3::Z);
            assert_eq!(intersect(&r, &TRI, m), None, "{m:?} behind");
        }
    }

    #[test]
    fn watertight_on_a_shared_edge() {
        // Two triangles share the diagonal of the unit square; a ray through the diagonal must
        // hit at least one of them (no crack), for many points along it.
        let t2 = [TRI[1], DVec3::new(1.0, 1.0, 0.0), TRI[2]];
        for i in 1..1000 {
            let s = i as f64 / 1000.0;
            let on_edge = DVec3::new(s, 1.0 - s, 0.0);
            let dir = DVec3::new(0.1, 0.3, -1.0);
            let r = Ray::new(on_edge - dir * 3.0, dir);
            let a = intersect(&r, &TRI, TriangleMethod::Watertight);
            let b = intersect(&r, &t2, TriangleMethod::Watertight);
            assert!(a.is_some() || b.is_some(), "crack at {s}");
        }
    }
}
