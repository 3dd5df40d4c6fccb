//! Ray–polygon and ray–plane intersection (f64; `shaders/polygon*.wgsl`, `plane.wgsl` are the
//! f32 twins).
//!
//! As in the lecture: intersect the polygon's plane, then test the point in 2D, projected along
//! the normal's dominant axis. Convex polygons use the edge-sign test (the lecture's triangle
//! test, generalised); others the crossing-number test, which implements the **even-odd** fill
//! rule (for simple polygons, as the formats require, even-odd and non-zero agree).

use super::Ray;
use glam::{DVec2, DVec3};

/// Where `ray` meets the plane n·p = offset, for t > 0.
pub fn plane(ray: &Ray, normal: DVec3, offset: f64) -> Option<f64> {
    let denom = normal.dot(ray.dir);
    if denom == 0.0 {
        return None;
    }
    let t = (offset - normal.dot(ray.origin)) / denom;
    (t > 0.0 && t.is_finite()).then_some(t)
}

/// Whether 2D point `q` lies in the convex polygon `p` (boundary included): the signs of
/// (p\[i+1\] − p\[i\]) × (q − p\[i\]) never disagree.
pub fn inside_convex(p: &[DVec2], q: DVec2) -> bool {
    let (mut pos, mut neg) = (false, false);
    for i in 0..p.len() {
        let a = p[i];
        let b = p[(i + 1) % p.len()];
        let c = (b - a).perp_dot(q - a);
        pos |= c > 0.0;
        neg |= c < 0.0;
        if pos && neg {
            return false;
        }
    }
    true
}

/// Whether 2D point `q` lies in polygon `p` by the even-odd rule: the number of edges a ray
/// from q along +x crosses is odd. Each edge counts its lower end point and not its upper one,
/// so a vertex exactly at q's height is crossed once, not twice.
pub fn inside_even_odd(p: &[DVec2], q: DVec2) -> bool {
    let mut inside = false;
    let mut j = p.len() - 1;
    for i in 0..p.len() {
        let (a, b) = (p[i], p[j]);
        if (a.y > q.y) != (b.y > q.y) {
            let x = a.x + (q.y - a.y) * (b.x - a.x) / (b.y - a.y);
            if q.x < x {
                inside = !inside;
            }
        }
        j = i;
    }
    inside
}

/// Where `ray` meets the polygon (corners `points`, unit `normal`), for t > 0.
pub fn polygon(ray: &Ray, points: &[DVec3], normal: DVec3, convex: bool) -> Option<f64> {
    let t = plane(ray, normal, normal.dot(points[0]))?;
    let hit = ray.at(t);
    let k = crate::scene::dominant_axis(normal);
    let (a, b) = ((k + 1) % 3, (k + 2) % 3);
    let q = DVec2::new(hit[a], hit[b]);
    let p2 = crate::scene::project(points, normal);
    let inside = if convex {
        inside_convex(&p2, q)
    } else {
        inside_even_odd(&p2, q)
    };
    inside.then_some(t)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn even_odd_handles_vertices_on_the_scanline() {
        // A diamond whose left and right corners lie exactly on the test point's height.
        let d = [
            DVec2::new(0.0, -1.0),
            DVec2::new(1.0, 0.0),
            DVec2::new(0.0, 1.0),
            DVec2::new(-1.0, 0.0),
        ];
        assert!(inside_even_odd(&d, DVec2::ZERO));
        assert!(!inside_even_odd(&d, DVec2::new(-2.0, 0.0)));
        assert!(inside_convex(&d, DVec2::ZERO));
        assert!(!inside_convex(&d, DVec2::new(0.9, 0.9)));
    }

    #[test]
    fn concave_notch_is_outside() {
        // A U shape: the notch between the arms is outside.
        let u: Vec<DVec2> = [
            (0.0, 0.0),
            (3.0, 0.0),
            (3.0, 3.0),
            (2.0, 3.0),
            (2.0, 1.0),
            (1.0, 1.0),
            (1.0, 3.0),
            (0.0, 3.0),
        ]
        .iter()
        .map(|&(x, y)| DVec2::new(x, y))
        .collect();
        assert!(!inside_even_odd(&u, DVec2::new(1.5, 2.0)));
        assert!(inside_even_odd(&u, DVec2::new(0.5, 2.0)));
        assert!(inside_even_odd(&u, DVec2::new(1.5, 0.5)));
    }
}
