//! f64 geometry: boxes, rays and the ray–primitive intersections of the CPU reference.
//!
//! These are the "what the kernel computes, in f64" half of the GPU/CPU diff. Each routine
//! returns the nearest hit with t > 0 (the lecture's "first hit with positive t"), from outside
//! or inside. The WGSL twins in `shaders/` compute the same in f32.

pub mod overlap;
pub mod polygon;
pub mod quadric;
pub mod sphere;
pub mod triangle;

use glam::DVec3;

pub use sphere::SphereMethod;
pub use triangle::TriangleMethod;

/// An axis-aligned bounding box. An empty box has min > max.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Aabb {
    /// Smallest corner.
    pub min: DVec3,
    /// Largest corner.
    pub max: DVec3,
}

impl Aabb {
    /// The empty box, identity of [`Aabb::union`].
    pub const EMPTY: Aabb = Aabb {
        min: DVec3::splat(f64::INFINITY),
        max: DVec3::splat(f64::NEG_INFINITY),
    };

    /// A box from its corners.
    pub fn new(min: DVec3, max: DVec3) -> Aabb {
        Aabb { min, max }
    }

    /// The smallest box holding all `points`.
    pub fn from_points(points: impl IntoIterator<Item = DVec3>) -> Aabb {
        points.into_iter().fold(Aabb::EMPTY, |b, p| b.grow(p))
    }

    /// This box grown to hold `p`.
    pub fn grow(&self, p: DVec3) -> Aabb {
        Aabb::new(self.min.min(p), self.max.max(p))
    }

    /// The smallest box holding both.
    pub fn union(&self, o: &Aabb) -> Aabb {
        Aabb::new(self.min.min(o.min), self.max.max(o.max))
    }

    /// Whether the box holds no point.
    pub fn is_empty(&self) -> bool {
        self.min.cmpgt(self.max).any()
    }

    /// Centre point.
    pub fn center(&self) -> DVec3 {
        (self.min + self.max) * 0.5
    }

    /// max − min.
    pub fn diagonal(&self) -> DVec3 {
        self.max - self.min
    }

    /// Surface area (0 for an empty box).
    pub fn surface_area(&self) -> f64 {
        if self.is_empty() {
            return 0.0;
        }
        let d = self.diagonal();
        2.0 * (d.x * d.y + d.y * d.z + d.z * d.x)
    }

    /// The box both boxes hold (empty where they do not meet).
    pub fn intersection(&self, o: &Aabb) -> Aabb {
        let b = Aabb::new(self.min.max(o.min), self.max.min(o.max));
        if b.is_empty() { Aabb::EMPTY } else { b }
    }

    /// Whether the two closed boxes share a point (touching counts).
    pub fn overlaps(&self, o: &Aabb) -> bool {
        self.min.cmple(o.max).all() && o.min.cmple(self.max).all()
    }

    /// Whether `o` lies inside this box (boundaries included).
    pub fn contains(&self, o: &Aabb) -> bool {
        o.is_empty() || (self.min.cmple(o.min).all() && self.max.cmpge(o.max).all())
    }

    /// The parametric entry distance of `ray` into the box, if it enters before `t_max`.
    ///
    /// Slab test. A direction component of ±0 constrains nothing where the origin lies in that
    /// slab (its boundary planes included) and misses otherwise: decided apart, because 0·∞
    /// would be NaN (and a −0 component gives −∞, which no ordering of comparisons survives for
    /// a ray lying in the box's upper face).
    pub fn hit(&self, ray: &Ray, t_max: f64) -> Option<f64> {
        let mut t0 = 0.0f64;
        let mut t1 = t_max;
        for a in 0..3 {
            if ray.dir[a] == 0.0 {
                if ray.origin[a] < self.min[a] || ray.origin[a] > self.max[a] {
                    return None;
                }
                continue;
            }
            let inv = ray.inv_dir[a];
            let mut near = (self.min[a] - ray.origin[a]) * inv;
            let mut far = (self.max[a] - ray.origin[a]) * inv;
            if near > far {
                std::mem::swap(&mut near, &mut far);
            }
            // `x > NaN` is false, so a NaN bound leaves t0/t1 as they were.
            if near > t0 {
                t0 = near;
            }
            if far < t1 {
                t1 = far;
            }
            if t0 > t1 {
                return None;
            }
        }
        Some(t0)
    }
}

/// A ray P = origin + t · dir.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Ray {
    /// P0.
    pub origin: DVec3,
    /// V; unit length for camera rays, any length for transformed ones.
    pub dir: DVec3,
    /// Component-wise 1/V.
    pub inv_dir: DVec3,
}

impl Ray {
    /// A ray from `origin` along `dir`.
    pub fn new(origin: DVec3, dir: DVec3) -> Ray {
        Ray {
            origin,
            dir,
            inv_dir: DVec3::ONE / dir,
        }
    }

    /// The point at parameter t.
    pub fn at(&self, t: f64) -> DVec3 {
        self.origin + self.dir * t
    }
}

/// The first of two ascending distances that is positive: the nearest hit in front of the ray's
/// origin, from outside (t0) or from inside (t1).
pub fn first_positive(t0: f64, t1: f64) -> Option<f64> {
    [t0, t1].into_iter().find(|&t| t > 0.0 && t.is_finite())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn slabs_handle_axis_parallel_rays() {
        let b = Aabb::new(DVec3::ZERO, DVec3::ONE);
        // Along +x inside the y/z slabs, with ±0 in the other components.
        for dir in [DVec3::new(1.0, 0.0, 0.0), DVec3::new(1.0, -0.0, -0.0)] {
            let r = Ray::new(DVec3::new(-1.0, 0.5, 0.5), dir);
            assert_eq!(b.hit(&r, f64::INFINITY), Some(1.0));
        }
        // Outside the y slab: miss.
        let r = Ray::new(DVec3::new(-1.0, 2.0, 0.5), DVec3::X);
        assert_eq!(b.hit(&r, f64::INFINITY), None);
        // Origin exactly on a slab plane, parallel to it: 0·∞ is NaN and must not drop the box,
        // with either sign of zero, on the lower and the upper face.
        for (y, dir) in [
            (1.0, DVec3::X),
            (1.0, DVec3::new(1.0, -0.0, 0.0)),
            (0.0, DVec3::new(1.0, -0.0, -0.0)),
        ] {
            let r = Ray::new(DVec3::new(-1.0, y, 0.5), dir);
            assert_eq!(b.hit(&r, f64::INFINITY), Some(1.0), "{dir:?} at y = {y}");
        }
        // Starting inside: entry at 0.
        let r = Ray::new(DVec3::splat(0.5), DVec3::NEG_Y);
        assert_eq!(b.hit(&r, f64::INFINITY), Some(0.0));
        // Behind: miss.
        let r = Ray::new(DVec3::new(2.0, 0.5, 0.5), DVec3::X);
        assert_eq!(b.hit(&r, f64::INFINITY), None);
    }

    #[test]
    fn roots_without_cancellation() {
        // t² − 1e8 t + 1 = 0 has a root near 1e-8 that the textbook formula loses.
        let (t0, t1) = quadric::roots(1.0, -0.5e8, 1.0, 0.25e16 - 1.0).unwrap();
        let t = first_positive(t0, t1).unwrap();
        assert!((t - 1e-8).abs() / 1e-8 < 1e-12, "{t}");
        assert_eq!(first_positive(-2.0, 3.0), Some(3.0));
        assert_eq!(first_positive(-2.0, -1.0), None);
    }
}
