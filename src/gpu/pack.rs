//! A scene packed for the GPU: the acceleration structure's buffers and, per primitive kind, an
//! array in slot order holding only what that kind's intersection needs.
//!
//! Slots are the structure's order of the bounded primitives ([`crate::accel::Accel::order`]:
//! a BVH's leaf order); unbounded primitives (planes) take the slots after. Every kind's array
//! is ordered by slot, so the primitives of one BVH leaf sit next to each other in memory. A scene of one kind indexes its array by slot directly; a scene
//! of several kinds reads `prim_refs[slot] = kind << 28 | local index`. Materials and
//! scene-order indices, needed only once per pixel, live in `hit_info`, apart from the arrays
//! the traversal reads.

use crate::Methods;
use crate::accel::{AccelBuffer, AccelChoice, AccelKind, BuildParams, SceneAccel};
use crate::geom::Aabb;
use crate::gpu::kernel::{Entry, KIND_SHIFT, KernelSpec, LightSet, Resource, ShadeMode, kind_code};
use crate::gpu::layout::*;
use crate::precision::Precision;
use crate::scene::{Geometry, Kind, Light, Scene, dominant_axis, project};
use bytemuck::Pod;
use glam::DVec3;
use std::collections::{BTreeMap, BTreeSet};

/// Everything the GPU needs of a scene, on the CPU side.
#[derive(Debug)]
pub struct Prepared {
    /// The acceleration structure over the bounded primitives, which the CPU reference walks
    /// too, and the slot → scene map.
    pub accel: SceneAccel,
    /// Kinds present.
    pub kinds: BTreeSet<Kind>,
    /// Whether some triangle has vertex normals.
    pub smooth: bool,
    /// The buffers, by what they hold: per-kind arrays, `PrimRefs`, `HitInfo`, `Materials`,
    /// `Lights`, `TriangleNormals`, `PolygonPoints`, and the structure's.
    pub buffers: BTreeMap<Resource, Vec<u8>>,
    /// Elements in each per-kind array.
    pub counts: BTreeMap<Kind, usize>,
    /// Primitives in the structure (the planes' slots start here).
    pub bounded: u32,
    /// Planes (slots `bounded..bounded + planes`).
    pub planes: u32,
    /// Which light kinds there are.
    pub light_set: LightSet,
    /// Bounds of the bounded primitives, in the structure's frame (world − [`Prepared::origin`]).
    pub bounds: Aabb,
    /// Traversal stack entries the kernel needs: what the structure asks for, or for the
    /// generic kernel the most any BVH may need.
    pub stack_size: u32,
    /// Where the BVH node buffer holds the triangles too ([`KernelSpec::triangles_at`]).
    pub triangles_at: Option<u32>,
}

fn f3(v: DVec3) -> [f32; 3] {
    v.as_vec3().to_array()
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
    /// Build a BVH and pack the arrays, for a kernel specialised to the scene.
    pub fn new(scene: &Scene) -> Prepared {
        Self::with_accel(scene, AccelChoice::Bvh, &BuildParams::default())
    }

    /// Build the chosen structure and pack, for a kernel specialised to the scene, with the
    /// default precision strategy ([`Precision::Scene`], which does not depend on the eye).
    pub fn with_accel(scene: &Scene, choice: AccelChoice, params: &BuildParams) -> Prepared {
        Self::with_precision(
            scene,
            choice,
            params,
            Precision::default(),
            scene.camera.eye,
        )
    }

    /// Build and pack with the given precision strategy, for an eye at `eye` (which only
    /// [`Precision::Local`] reads).
    pub fn with_precision(
        scene: &Scene,
        choice: AccelChoice,
        params: &BuildParams,
        precision: Precision,
        eye: DVec3,
    ) -> Prepared {
        Self::at_origin(scene, choice, params, precision.origin(scene, eye))
    }

    /// Build and pack with the GPU's coordinates measured from `origin` (world − origin).
    pub fn at_origin(
        scene: &Scene,
        choice: AccelChoice,
        params: &BuildParams,
        origin: DVec3,
    ) -> Prepared {
        let (accel, moved) = SceneAccel::build_at(scene, choice, params, origin);
        Self::pack(&moved, accel, false)
    }

    /// Pack for the generic kernel, which has every primitive kind compiled in: primitive
    /// references and vertex-normal slots for every scene, and a placeholder element in the
    /// array of each absent kind. Only for measuring what specialisation buys.
    pub fn generic(scene: &Scene) -> Prepared {
        Self::generic_at(scene, Precision::default().origin(scene, scene.camera.eye))
    }

    /// [`Prepared::generic`] with the GPU's coordinates measured from `origin`.
    pub fn generic_at(scene: &Scene, origin: DVec3) -> Prepared {
        let (accel, moved) =
            SceneAccel::build_at(scene, AccelChoice::Bvh, &BuildParams::default(), origin);
        Self::pack(&moved, accel, true)
    }

    /// The world point the GPU's coordinates are measured from ([`crate::precision`]).
    pub fn origin(&self) -> DVec3 {
        self.accel.origin
    }

    /// A probe ray from world `origin` along unit `dir`, in the GPU's frame: the origin moved
    /// (and, for a scaled frame, scaled: [`SceneAccel::scale`]) in f64 before it is rounded to
    /// f32, and `t_max` with it; the probe scales its hits' t back to world units. `t_max` of 3e38 or more (the kernel's MISS) means no
    /// limit.
    pub fn gpu_ray(&self, origin: DVec3, dir: DVec3, t_max: f64, any_hit: bool) -> GpuRay {
        GpuRay {
            origin: f3(self.accel.to_frame(origin)),
            t_max: (t_max * self.accel.scale).min(3.0e38) as f32,
            dir: f3(dir),
            any_hit: any_hit as u32,
        }
    }

    /// Pack `scene` for the GPU around an already built structure. `scene` must be in the
    /// structure's frame: moved by −`accel.origin`, as [`SceneAccel::build_at`] returns it.
    pub fn pack(scene: &Scene, accel: SceneAccel, generic: bool) -> Prepared {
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
        let slots: Vec<u32> = accel.slots().collect();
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
                    shininess: m.shininess as f32,
                    base: f3(m.emissive + m.ambient * scene.ambient),
                    specular: f3(m.specular),
                    ..Default::default()
                },
            );
        }
        let mut light_set = LightSet {
            // Only materials a shape uses: an unused shiny material needs no highlight code.
            specular: scene
                .shapes
                .iter()
                .any(|s| scene.materials[s.material as usize].specular != DVec3::ZERO),
            one_material: match scene.shapes.split_first() {
                Some((first, rest))
                    if !generic && rest.iter().all(|s| s.material == first.material) =>
                {
                    Some(first.material)
                }
                _ => None,
            },
            ..LightSet::default()
        };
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
            // Placeholders only grow a buffer: a scene's own polygon points must survive (they
            // were once cut to one point, and the generic kernel drew polygons wrong).
            let grow = |b: &mut Vec<u8>, need: usize| {
                if b.len() < need {
                    b.resize(need, 0);
                }
            };
            let need = (slots.len() * size_of::<GpuTriangleNormals>()).max(48);
            grow(buffers.entry(Resource::TriangleNormals).or_default(), need);
            grow(buffers.entry(Resource::PolygonPoints).or_default(), 8);
        }
        for (r, data) in accel.accel.gpu_buffers() {
            buffers.insert(Resource::Accel(r), data);
        }
        let stack_size = if generic && accel.kind() == AccelKind::Bvh {
            crate::accel::bvh::MAX_DEPTH as u32
        } else {
            accel.accel.stack_size()
        };
        Prepared {
            kinds,
            smooth,
            buffers,
            counts,
            bounded: accel.prims.len() as u32,
            planes: accel.unbounded.len() as u32,
            light_set,
            bounds: accel.bounds,
            stack_size,
            triangles_at: None,
            accel,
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
            accel: self.accel.kind(),
            counters: false,
            shadows: true,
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
            packet: false,
            packet_words: false,
            packet_pair: false,
            triangles_at: self.triangles_at,
        }
    }

    /// Where the scene is triangles only in a BVH, copy the triangles (in slot order) after the
    /// nodes in the node buffer, so that the walk fetches a triangle as it fetches a pair of
    /// nodes, one fetch an iteration (shaders/accel/bvh.wgsl `bvh_fetch`), if the two fit in
    /// `binding_limit` bytes; sets [`Prepared::triangles_at`]. The triangle array stays, for the
    /// shading. [`super::renderer::GpuScene::upload`] calls it with the device's limit.
    pub fn fetch_triangles_with_nodes(&mut self, binding_limit: u64) {
        if self.triangles_at.is_some()
            || self.accel.kind() != AccelKind::Bvh
            || self.kinds.len() != 1
            || !self.kinds.contains(&Kind::Triangle)
        {
            return;
        }
        let (Some(tris), Some(nodes)) = (
            self.buffers.get(&Resource::Kind(Kind::Triangle)),
            self.buffers.get(&Resource::Accel(AccelBuffer::Nodes)),
        ) else {
            return;
        };
        // The fetch of the last triangle reads one 16-byte word beyond it.
        let len = nodes.len() + tris.len() + 16;
        if len as u64 > binding_limit || nodes.len() % 16 != 0 {
            return;
        }
        let at = (nodes.len() / 16) as u32;
        // Taken out of the map while it grows, so that the triangles are read in place.
        let mut nodes = self
            .buffers
            .remove(&Resource::Accel(AccelBuffer::Nodes))
            .expect("looked up above");
        nodes.reserve_exact(len - nodes.len());
        let tris_at = nodes.len();
        nodes.extend_from_slice(&self.buffers[&Resource::Kind(Kind::Triangle)]);
        // Each copy's first two pad words hold its slot's primitive index and material (its
        // GpuHitInfo), so that the packet walk keeps them with the closest hit's triangle and
        // the shading reads neither array (shaders/accel/bvh.wgsl `packet_hit_q0`).
        // (Byte offsets: a Vec<u8> need not be aligned for a cast to GpuTriangle.)
        if let Some(info) = self.buffers.get(&Resource::HitInfo) {
            let info: Vec<GpuHitInfo> = bytemuck::pod_collect_to_vec(info);
            let copy = nodes[tris_at..].chunks_exact_mut(size_of::<GpuTriangle>());
            let (prim, material) = (
                std::mem::offset_of!(GpuTriangle, _pad0),
                std::mem::offset_of!(GpuTriangle, _pad1),
            );
            for (t, i) in copy.zip(&info) {
                t[prim..prim + 4].copy_from_slice(&i.prim.to_le_bytes());
                t[material..material + 4].copy_from_slice(&i.material.to_le_bytes());
            }
        }
        nodes.extend_from_slice(&[0; 16]);
        self.buffers
            .insert(Resource::Accel(AccelBuffer::Nodes), nodes);
        self.triangles_at = Some(at);
    }

    /// Bytes of scene data on the GPU (the structure and primitive arrays; not the image).
    pub fn gpu_bytes(&self) -> usize {
        self.buffers.values().map(Vec::len).sum()
    }
}
