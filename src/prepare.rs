//! A scene packed for the GPU: the BVH and, per primitive kind, an array in leaf order holding
//! only what that kind's intersection needs.
//!
//! Slots are positions in the BVH's leaf order; unbounded primitives (planes) take the slots
//! after the tree's. Every kind's array is ordered by slot, so the primitives of one leaf sit
//! next to each other in memory. A scene of one kind indexes its array by slot directly; a scene
//! of several kinds reads `prim_refs[slot] = kind << 28 | local index`. Materials and
//! scene-order indices, needed only once per pixel, live in `hit_info`, apart from the arrays
//! the traversal reads.

use crate::Methods;
use crate::bvh::Bvh;
use crate::geom::Aabb;
use crate::gpu::kernel::{Entry, KIND_SHIFT, KernelSpec, LightSet, Resource, ShadeMode, kind_code};
use crate::gpu::layout::*;
use crate::scene::{Geometry, Kind, Light, Scene, dominant_axis, project};
use bytemuck::Pod;
use glam::DVec3;
use std::collections::{BTreeMap, BTreeSet};
use std::time::Instant;

/// Everything the GPU needs of a scene, on the CPU side.
#[derive(Debug)]
pub struct Prepared {
    /// The hierarchy over the bounded primitives (its build tree is what the CPU reference
    /// walks); `bvh.order` holds scene indices.
    pub bvh: Bvh,
    /// Wall time of the BVH build.
    pub build_ms: f64,
    /// Kinds present.
    pub kinds: BTreeSet<Kind>,
    /// Whether some triangle has vertex normals.
    pub smooth: bool,
    /// The buffers, by what they hold: per-kind arrays, `PrimRefs`, `HitInfo`, `Materials`,
    /// `Lights`, `TriangleNormals`, `PolygonPoints`, `Nodes`.
    pub buffers: BTreeMap<Resource, Vec<u8>>,
    /// Elements in each per-kind array.
    pub counts: BTreeMap<Kind, usize>,
    /// Primitives in the BVH (the planes' slots start here).
    pub bounded: u32,
    /// Planes (slots `bounded..bounded + planes`).
    pub planes: u32,
    /// Which light kinds there are.
    pub light_set: LightSet,
    /// Bounds of the bounded primitives.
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

fn push<T: Pod>(buffers: &mut BTreeMap<Resource, Vec<u8>>, r: Resource, v: &T) {
    buffers
        .entry(r)
        .or_default()
        .extend_from_slice(bytemuck::bytes_of(v));
}

/// Bytes of one element of a kind's array.
pub fn element_size(kind: Kind) -> usize {
    use std::mem::size_of;
    match kind {
        Kind::Triangle => size_of::<GpuTriangle>(),
        Kind::Sphere => size_of::<GpuSphere>(),
        Kind::Ellipsoid | Kind::Box => size_of::<GpuAffine>(),
        Kind::Cylinder => size_of::<GpuCylinder>(),
        Kind::Cone => size_of::<GpuCone>(),
        Kind::ConvexPolygon | Kind::Polygon => size_of::<GpuPolygon>(),
        Kind::Plane => size_of::<GpuPlane>(),
    }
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
        let mut bounded_ids = Vec::new();
        let mut bounds = Vec::new();
        let mut planes = Vec::new();
        for (i, s) in scene.shapes.iter().enumerate() {
            match s.geometry.kind() {
                Kind::Plane => planes.push(i as u32),
                Kind::Triangle | Kind::ConvexPolygon | Kind::Polygon => {
                    bounded_ids.push(i as u32);
                    bounds.push(s.geometry.bounds());
                }
                _ => {
                    bounded_ids.push(i as u32);
                    bounds.push(pad(s.geometry.bounds()));
                }
            }
        }
        let start = Instant::now();
        let mut bvh = Bvh::build(&bounds);
        let build_ms = start.elapsed().as_secs_f64() * 1e3;
        for o in bvh.order.iter_mut() {
            *o = bounded_ids[*o as usize];
        }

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
        let mut buffers: BTreeMap<Resource, Vec<u8>> = BTreeMap::new();
        let mut counts: BTreeMap<Kind, usize> = BTreeMap::new();
        let mut points = 0u32;
        let slots: Vec<u32> = bvh.order.iter().chain(&planes).copied().collect();
        for &prim in &slots {
            let shape = &scene.shapes[prim as usize];
            let kind = shape.geometry.kind();
            let b = &mut buffers;
            let r = Resource::Kind(kind);
            match &shape.geometry {
                Geometry::Triangle { p: v, n } => {
                    push(
                        b,
                        r,
                        &GpuTriangle {
                            p0: f3(v[0]),
                            p1: f3(v[1]),
                            p2: f3(v[2]),
                            ..Default::default()
                        },
                    );
                    if smooth {
                        let w = if n.is_some() { 1.0 } else { 0.0 };
                        let n = n.unwrap_or([DVec3::ZERO; 3]);
                        let q = |v: DVec3| [v.x as f32, v.y as f32, v.z as f32, w];
                        push(
                            b,
                            Resource::TriangleNormals,
                            &GpuTriangleNormals {
                                n0: q(n[0]),
                                n1: q(n[1]),
                                n2: q(n[2]),
                            },
                        );
                    }
                }
                Geometry::Sphere { center, radius } => push(
                    b,
                    r,
                    &GpuSphere {
                        center: f3(*center),
                        radius: *radius as f32,
                    },
                ),
                Geometry::Ellipsoid { to_world } | Geometry::Box { to_world } => {
                    push(b, r, &GpuAffine::to_object(to_world))
                }
                Geometry::Cylinder { to_world, caps } => push(
                    b,
                    r,
                    &GpuCylinder {
                        m: GpuAffine::to_object(to_world),
                        caps: *caps as u32,
                        _pad: [0; 3],
                    },
                ),
                Geometry::Cone {
                    to_world,
                    ratio,
                    caps,
                } => push(
                    b,
                    r,
                    &GpuCone {
                        m: GpuAffine::to_object(to_world),
                        ratio: *ratio as f32,
                        caps: *caps as u32,
                        _pad: [0; 2],
                    },
                ),
                Geometry::Polygon {
                    points: pts,
                    normal,
                    ..
                } => {
                    let axis = dominant_axis(*normal) as u32;
                    // Corners relative to the first, projected: small numbers keep f32 digits.
                    let rel: Vec<DVec3> = pts.iter().map(|p| *p - pts[0]).collect();
                    for q in project(&rel, *normal) {
                        push(b, Resource::PolygonPoints, &[q.x as f32, q.y as f32]);
                    }
                    push(
                        b,
                        r,
                        &GpuPolygon {
                            p0: f3(pts[0]),
                            first: points,
                            normal: f3(*normal),
                            count_axis: pts.len() as u32 | axis << 30,
                        },
                    );
                    points += pts.len() as u32;
                }
                Geometry::Plane { normal, offset } => push(
                    b,
                    r,
                    &GpuPlane {
                        normal: f3(*normal),
                        offset: *offset as f32,
                    },
                ),
            }
            let local = counts.entry(kind).or_insert(0);
            if multi {
                push(
                    b,
                    Resource::PrimRefs,
                    &(kind_code(kind) << KIND_SHIFT | *local as u32),
                );
            }
            *local += 1;
            push(
                b,
                Resource::HitInfo,
                &GpuHitInfo {
                    prim,
                    material: shape.material,
                },
            );
        }
        for m in &scene.materials {
            push(
                &mut buffers,
                Resource::Materials,
                &GpuMaterial {
                    diffuse: f3(m.diffuse),
                    base: f3(m.emissive + m.ambient * scene.ambient),
                    ..Default::default()
                },
            );
        }
        let mut light_set = LightSet::default();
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
                    light_set.directional = true;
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
                    light_set.spot = true;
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
            push(&mut buffers, Resource::Lights, &g);
            light_set.count += 1;
        }
        if generic {
            light_set.directional = true;
            light_set.spot = true;
            for k in Kind::ALL {
                if !counts.contains_key(&k) {
                    buffers
                        .entry(Resource::Kind(k))
                        .or_default()
                        .resize(element_size(k), 0);
                }
            }
            let need = (slots.len() * std::mem::size_of::<GpuTriangleNormals>()).max(48);
            buffers
                .entry(Resource::TriangleNormals)
                .or_default()
                .resize(need, 0);
            buffers
                .entry(Resource::PolygonPoints)
                .or_default()
                .resize(8, 0);
        }
        buffers.insert(Resource::Nodes, bytemuck::cast_slice(&bvh.nodes).to_vec());
        let stack_size = if generic {
            crate::bvh::MAX_DEPTH as u32
        } else {
            bvh.stats.depth.max(1) as u32
        };
        Prepared {
            build_ms,
            kinds,
            smooth,
            buffers,
            counts,
            bounded: bvh.order.len() as u32,
            planes: planes.len() as u32,
            light_set,
            bounds: bounds.iter().fold(Aabb::EMPTY, |a, b| a.union(b)),
            stack_size,
            bvh,
        }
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
            planes: self.planes,
            bounded: self.bounded,
            stack_size: self.stack_size,
        }
    }

    /// Bytes of scene data on the GPU (nodes and primitive arrays; not the image).
    pub fn gpu_bytes(&self) -> usize {
        self.buffers.values().map(Vec::len).sum()
    }
}
