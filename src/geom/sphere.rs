//! Ray–sphere intersection, three ways (f64; `shaders/sphere_*.wgsl` are the f32 twins).

use super::{Ray, first_positive, quadric};
use glam::DVec3;

/// How to intersect a ray with a sphere.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Default, clap::ValueEnum, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum SphereMethod {
    /// The lecture's algebraic method: solve a t² + b t + c = 0 with the textbook formula.
    Algebraic,
    /// The lecture's geometric method: t_ca = L·V, d² = L·L − t_ca², t_hc = √(r² − d²).
    Geometric,
    /// Haines et al., "Precision Improvements for Ray/Sphere Intersection" (Ray Tracing Gems,
    /// ch. 7): the discriminant from |f − (f·d)d|² and the roots as c/q and q/a, which keeps
    /// its accuracy for small spheres far away and for huge radii.
    #[default]
    Stable,
}

impl SphereMethod {
    /// Every routine.
    pub const ALL: [SphereMethod; 3] = [
        SphereMethod::Algebraic,
        SphereMethod::Geometric,
        SphereMethod::Stable,
    ];

    /// The name used on the command line and in kernel names.
    pub fn name(self) -> &'static str {
        match self {
            SphereMethod::Algebraic => "algebraic",
            SphereMethod::Geometric => "geometric",
            SphereMethod::Stable => "stable",
        }
    }
}

/// The nearest t > 0 where `ray` meets the sphere, with the chosen method.
pub fn intersect(ray: &Ray, center: DVec3, radius: f64, method: SphereMethod) -> Option<f64> {
    match method {
        SphereMethod::Algebraic => algebraic(ray, center, radius),
        SphereMethod::Geometric => geometric(ray, center, radius),
        SphereMethod::Stable => stable(ray, center, radius),
    }
}

fn algebraic(ray: &Ray, center: DVec3, radius: f64) -> Option<f64> {
    let oc = ray.origin - center;
    let a = ray.dir.dot(ray.dir);
    let b = 2.0 * ray.dir.dot(oc);
    let c = oc.dot(oc) - radius * radius;
    let disc = b * b - 4.0 * a * c;
    if disc < 0.0 {
        return None;
    }
    let s = disc.sqrt();
    first_positive((-b - s) / (2.0 * a), (-b + s) / (2.0 * a))
}

fn geometric(ray: &Ray, center: DVec3, radius: f64) -> Option<f64> {
    // The lecture assumes |V| = 1; scale t back for transformed rays.
    let len = ray.dir.length();
    let v = ray.dir / len;
    let l = center - ray.origin;
    let t_ca = l.dot(v);
    let d2 = l.dot(l) - t_ca * t_ca;
    let r2 = radius * radius;
    if d2 > r2 {
        return None;
    }
    let t_hc = (r2 - d2).sqrt();
    first_positive(t_ca - t_hc, t_ca + t_hc).map(|t| t / len)
}

fn stable(ray: &Ray, center: DVec3, radius: f64) -> Option<f64> {
    let f = ray.origin - center;
    let a = ray.dir.dot(ray.dir);
    let h = f.dot(ray.dir);
    let c = f.dot(f) - radius * radius;
    // h² − ac = a(r² − |f − (h/a) d|²): the squared distance from the centre to the line,
    // computed from a vector difference instead of a difference of large squares.
    // Where a·c is small against h² (a huge sphere seen from near its surface), h² − ac has no
    // cancellation while r² − |perp|² would subtract two squares of the radius: use it there
    // (as shaders/sphere_stable.wgsl does).
    let perp = f - ray.dir * (h / a);
    let disc = if (a * c).abs() < 0.5 * h * h {
        h * h - a * c
    } else {
        a * (radius * radius - perp.dot(perp))
    };
    let (t0, t1) = quadric::roots(a, h, c, disc)?;
    first_positive(t0, t1)
}

#[cfg(test)]
mod tests {
    use super::*;

    const METHODS: [SphereMethod; 3] = [
        SphereMethod::Algebraic,
        SphereMethod::Geometric,
        SphereMethod::Stable,
    ];

    #[test]
    fn from_outside_and_inside() {
        for m in METHODS {
            let r = Ray::new(DVec3::new(0.0, 0.0, 5.0), DVec3::NEG_Z);
            assert!(
                (intersect(&r, DVec3::ZERO, 1.0, m).unwrap() - 4.0).abs() < 1e-12,
                "{m:?}"
            );
            let r = Ray::new(DVec3::ZERO, DVec3::NEG_Z);
            assert!(
                (intersect(&r, DVec3::ZERO, 1.0, m).unwrap() - 1.0).abs() < 1e-12,
                "{m:?}"
            );
            let r = Ray::new(DVec3::new(0.0, 0.0, 5.0), DVec3::Z);
            assert_eq!(intersect(&r, DVec3::ZERO, 1.0, m), None, "{m:?} behind");
            let r = Ray::new(DVec3::new(0.0, 2.0, 5.0), DVec3::NEG_Z);
            assert_eq!(intersect(&r, DVec3::ZERO, 1.0, m), None, "{m:?} beside");
        }
    }

    #[test]
    fn stable_form_keeps_a_small_far_sphere() {
        // A 1e-3 sphere 1e5 away: the textbook discriminant b² − 4ac cancels catastrophically
        // in f32 (and loses digits in f64); the stable one keeps the hit distance.
        let r = Ray::new(DVec3::new(0.0, 0.0, 1e5), DVec3::NEG_Z);
        let t = intersect(&r, DVec3::ZERO, 1e-3, SphereMethod::Stable).unwrap();
        assert!((t - (1e5 - 1e-3)).abs() < 1e-9, "{t}");
    }
}
