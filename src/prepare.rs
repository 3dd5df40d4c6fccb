//! A scene packed for the GPU: the BVH and, per primitive kind, an array in leaf order holding
//! only what that kind's intersection needs.
//!
//! Slots are positions in the BVH's leaf order. Every kind's array is ordered by slot, so the
//! primitives of one leaf sit next to each other in memory. A scene of one kind indexes its array
//! by slot directly; a scene of several kinds reads `prim_refs[slot] = kind << 28 | local index`.
//! Materials and scene-order indices, needed only once per pixel, live in `hit_info`, apart
//! from the arrays the traversal reads.

use crate::Methods;
use crate::bvh::Bvh;
use crate::geom::Aabb;
use crate::gpu::kernel::{Entry, KIND_SHIFT, KernelSpec, LightSet, ShadeMode, kind_code};
use crate::gpu::layout::*;
use crate::scene::{Geometry, Kind, Light, Scene};
use glam::DVec3;
use std::collections::BTreeSet;
use std::time::Instant;

/// Everything the GPU needs of a scene, on the CPU side.
#[derive(Debug)]
pub struct Prepared {
    /// The hierarchy (its build tree is what the CPU reference walks).
    pub bvh: Bvh,
    /// Wall time of the BVH build.
    pub build_ms: f64,
    /// Kinds present.
    pub kinds: BTreeSet<Kind>,
    /// Whether some triangle has vertex normals.
    pub smooth: bool,
    /// Per slot, `kind << KIND_SHIFT | local`; empty for single-kind scenes.
    pub prim_refs: Vec<u32>,
    /// Per slot, scene index and material.
    pub hit_info: Vec<GpuHitInfo>,
    /// Triangles in slot order.
    pub triangles: Vec<GpuTriangle>,
    /// Their vertex normals (empty unless `smooth`).
    pub triangle_normals: Vec<GpuTriangleNormals>,
    /// Spheres in slot order.
    pub spheres: Vec<GpuSphere>,
    /// Ellipsoids in slot order.
    pub ellipsoids: Vec<GpuEllipsoid>,
    /// Materials, with the scene's ambient light folded in.
    pub materials: Vec<GpuMaterial>,
    /// Lights.
    pub lights: Vec<GpuLight>,
    /// Which light kinds there are.
    pub light_set: LightSet,
    /// Bounds of the scene.
    pub bounds: Aabb,
    /// Traversal stack entries the kernel needs: the BVH's depth, or the most any BVH may
    /// need for the generic kernel.
    pub stack_size: u32,
}

fn f3(v: DVec3) -> [f32; 3] {
    v.as_vec3().to_array()
}

/// Widen a curved primitive's bounds by a relative hair, so the f32 surface (rounded centre,
/// radius, matrix) cannot poke out of its f64 box.
fn pad(b: Aabb) -> Aabb {
    let e = b.diagonal().max_element() * 1e-6 + b.min.abs().max(b.max.abs()).max_element() * 1e-7;
    Aabb::new(b.min - DVec3::splat(e), b.max + DVec3::splat(e))
}

impl Prepared {
    /// Build the BVH and pack the arrays, for a kernel specialised to the scene.
    pub fn new(scene: &Scene) -> Prepared {
        Self::build(scene, false)
    }

    /// Pack for the generic kernel, which has every primitive kind compiled in: primitive
    /// references and vertex-normal slots for every scene, and a placeholder element in the
    /// array of each absent kind. Only for measuring what specialisation buys.
    pub fn generic(scene: &Scene) -> Prepared {
        Self::build(scene, true)
    }

    fn build(scene: &Scene, generic: bool) -> Prepared {
        let bounds: Vec<Aabb> = scene
            .shapes
            .iter()
            .map(|s| match s.geometry {
                Geometry::Triangle { .. } => s.geometry.bounds(),
                _ => pad(s.geometry.bounds()),
            })
            .collect();
        let start = Instant::now();
        let bvh = Bvh::build(&bounds);
        let build_ms = start.elapsed().as_secs_f64() * 1e3;

        let kinds: BTreeSet<Kind> = if generic {
            Kind::ALL.into_iter().collect()
        } else {
            scene.shapes.iter().map(|s| s.geometry.kind()).collect()
        };
        let smooth = generic
            || scene
                .shapes
                .iter()
                .any(|s| matches!(s.geometry, Geometry::Triangle { n: Some(_), .. }));
        let multi = kinds.len() > 1;
        let mut p = Prepared {
            bvh,
            build_ms,
            kinds,
            smooth,
            prim_refs: Vec::new(),
            hit_info: Vec::with_capacity(scene.shapes.len()),
            triangles: Vec::new(),
            triangle_normals: Vec::new(),
            spheres: Vec::new(),
            ellipsoids: Vec::new(),
            materials: Vec::new(),
            lights: Vec::new(),
            light_set: LightSet::default(),
            bounds: bounds.iter().fold(Aabb::EMPTY, |a, b| a.union(b)),
            stack_size: 0,
        };
        p.stack_size = if generic {
            crate::bvh::MAX_DEPTH as u32
        } else {
            p.bvh.stats.depth.max(1) as u32
        };
        for &prim in &p.bvh.order {
            let shape = &scene.shapes[prim as usize];
            let kind = shape.geometry.kind();
            let local = match &shape.geometry {
                Geometry::Triangle { p: v, n } => {
                    p.triangles.push(GpuTriangle {
                        p0: f3(v[0]),
                        p1: f3(v[1]),
                        p2: f3(v[2]),
                        ..Default::default()
                    });
                    if smooth {
                        let w = if n.is_some() { 1.0 } else { 0.0 };
                        let n = n.unwrap_or([DVec3::ZERO; 3]);
                        let q = |v: DVec3| [v.x as f32, v.y as f32, v.z as f32, w];
                        p.triangle_normals.push(GpuTriangleNormals {
                            n0: q(n[0]),
                            n1: q(n[1]),
                            n2: q(n[2]),
                        });
                    }
                    p.triangles.len() - 1
                }
                Geometry::Sphere { center, radius } => {
                    p.spheres.push(GpuSphere {
                        center: f3(*center),
                        radius: *radius as f32,
                    });
                    p.spheres.len() - 1
                }
                Geometry::Ellipsoid { to_world } => {
                    let inv = to_world.inverse();
                    let m = inv.matrix3;
                    let t = inv.translation;
                    let row = |i: usize| {
                        let r = m.row(i);
                        [r.x as f32, r.y as f32, r.z as f32, t[i] as f32]
                    };
                    p.ellipsoids.push(GpuEllipsoid {
                        rows: [row(0), row(1), row(2)],
                    });
                    p.ellipsoids.len() - 1
                }
            };
            if multi {
                p.prim_refs
                    .push(kind_code(kind) << KIND_SHIFT | local as u32);
            }
            p.hit_info.push(GpuHitInfo {
                prim,
                material: shape.material,
            });
        }
        p.materials = scene
            .materials
            .iter()
            .map(|m| GpuMaterial {
                diffuse: f3(m.diffuse),
                base: f3(m.emissive + m.ambient * scene.ambient),
                ..Default::default()
            })
            .collect();
        for l in &scene.lights {
            let g = match *l {
                Light::Point {
                    position,
                    color,
                    attenuation,
                } => GpuLight {
                    vector: f3(position),
                    kind: 0,
                    color: f3(color),
                    attenuation: f3(attenuation),
                    ..Default::default()
                },
                Light::Directional { direction, color } => {
                    p.light_set.directional = true;
                    GpuLight {
                        vector: f3(direction),
                        kind: 1,
                        color: f3(color),
                        ..Default::default()
                    }
                }
                Light::Spot {
                    position,
                    direction,
                    color,
                    attenuation,
                    cutoff,
                    dropoff,
                } => {
                    p.light_set.spot = true;
                    GpuLight {
                        vector: f3(position),
                        kind: 2,
                        color: f3(color),
                        spot_cos: cutoff.cos() as f32,
                        attenuation: f3(attenuation),
                        spot_exponent: dropoff as f32,
                        spot_dir: f3(direction),
                        ..Default::default()
                    }
                }
            };
            p.lights.push(g);
        }
        p.light_set.count = p.lights.len() as u32;
        if generic {
            p.light_set.directional = true;
            p.light_set.spot = true;
            if p.triangles.is_empty() {
                p.triangles.push(GpuTriangle::default());
                p.triangle_normals.push(GpuTriangleNormals::default());
            }
            if p.spheres.is_empty() {
                p.spheres.push(GpuSphere::default());
            }
            if p.ellipsoids.is_empty() {
                p.ellipsoids.push(GpuEllipsoid::default());
            }
        }
        p
    }

    /// The kernel for this scene with the given entry, shading, outputs and methods.
    pub fn kernel_spec(
        &self,
        entry: Entry,
        shade: ShadeMode,
        aov: bool,
        methods: Methods,
    ) -> KernelSpec {
        KernelSpec {
            entry,
            kinds: self.kinds.clone(),
            triangle: methods.triangle,
            sphere: methods.sphere,
            smooth: self.smooth,
            shade,
            lights: self.light_set,
            aov,
            stack_size: self.stack_size,
        }
    }

    /// Bytes of scene data on the GPU (nodes and primitive arrays; not the image).
    pub fn gpu_bytes(&self) -> usize {
        use std::mem::size_of_val;
        self.bvh.gpu_bytes()
            + size_of_val(self.prim_refs.as_slice())
            + size_of_val(self.hit_info.as_slice())
            + size_of_val(self.triangles.as_slice())
            + size_of_val(self.triangle_normals.as_slice())
            + size_of_val(self.spheres.as_slice())
            + size_of_val(self.ellipsoids.as_slice())
            + size_of_val(self.materials.as_slice())
            + size_of_val(self.lights.as_slice())
    }
}
