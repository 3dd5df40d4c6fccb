//! Scene readers, without a GPU: what the real files hold, and errors that name file and line.

mod common;

use common::*;
use glam::DVec3;
use pinhole::accel::{AccelKind, BuildParams, SceneAccel, pad};
use pinhole::geom::Aabb;
use pinhole::scene::{Geometry, Kind, Light, Scene};
use std::path::Path;

fn kinds(s: &Scene) -> Vec<(Kind, usize)> {
    s.kind_counts()
}

#[test]
fn ray_test_scene_has_an_ellipsoid_and_a_rotated_square() {
    let Some(p) = shared("scenes/ray/test.ray") else {
        return;
    };
    let s = load(&p);
    assert_eq!(kinds(&s), vec![(Kind::Triangle, 2), (Kind::Ellipsoid, 1)]);
    assert!(s.camera_from_file);
    assert!((s.camera.fov_y - 0.523).abs() < 1e-12);
    assert_eq!(s.lights.len(), 1);
    assert!(matches!(s.lights[0], Light::Directional { .. }));
    let Geometry::Ellipsoid { to_world } = &s.shapes[0].geometry else {
        panic!()
    };
    assert!((to_world.translation - DVec3::new(0.0, 2.5, 0.0)).length() < 1e-12);
    // The square, rotated 45° about y and scaled by √2: its corners lie at distance 4 on the axes.
    let b = s.bounds();
    assert!(
        (b.max.x - 4.0).abs() < 1e-9 && (b.min.z + 4.0).abs() < 1e-9,
        "{b:?}"
    );
    // Materials come from the included files: the sphere's and the square's.
    assert_ne!(s.shapes[0].material, s.shapes[1].material);
}

#[test]
fn ray_dog_has_its_groups_and_large_coordinates() {
    let Some(p) = shared("scenes/ray/dog.ray") else {
        return;
    };
    let s = load(&p);
    assert_eq!(kinds(&s), vec![(Kind::Triangle, 3220)]);
    let b = s.bounds();
    assert!(b.diagonal().max_element() > 5e4, "{b:?}");
    assert!(
        s.shapes
            .iter()
            .all(|x| matches!(x.geometry, Geometry::Triangle { n: Some(_), .. }))
    );
}

#[test]
fn own_snowman_scene() {
    let s = load(&scene_file("ray/snowman.ray"));
    assert_eq!(
        kinds(&s),
        vec![(Kind::Triangle, 2), (Kind::Sphere, 5), (Kind::Ellipsoid, 1)]
    );
    assert!(s.warnings.is_empty(), "{:?}", s.warnings);
}

#[test]
fn bunny_obj() {
    let Some(p) = shared("scenes/meshes/stanford-bunny.obj") else {
        return;
    };
    let s = load(&p);
    assert_eq!(kinds(&s), vec![(Kind::Triangle, 69_451)]);
    assert!(!s.camera_from_file);
    check_accel(&s, &[AccelKind::Bvh]);
}

#[test]
fn cornell_box_finds_its_mtl_beside_the_obj() {
    let s = load(&scene_file("meshes/CornellBox-Original.obj"));
    assert_eq!(kinds(&s), vec![(Kind::Triangle, 36)]);
    assert!(
        s.materials
            .iter()
            .any(|m| m.name == "leftWall" && (m.diffuse.x - 0.63).abs() < 1e-9)
    );
    assert!(
        s.warnings
            .iter()
            .any(|w| w.message.contains("beside the OBJ file")),
        "{:?}",
        s.warnings
    );
}

/// Invariants of every acceleration structure on a real mesh: each primitive in the slot order
/// exactly once; a BVH leaf's box holds its primitives; a cell or leaf of a spatial partition
/// references every primitive whose shape meets its interior and none that misses it (tested
/// with the exact overlap test, on the box shrunk or grown by a hair so that shapes lying in a
/// cell's boundary may go either way).
fn check_accel(s: &Scene, kinds: &[AccelKind]) {
    for &kind in kinds {
        let a = SceneAccel::build(s, kind.into(), &BuildParams::default());
        let mut seen = vec![false; s.shapes.len()];
        for &p in &a.prims {
            assert!(
                !seen[p as usize],
                "{kind}: primitive {p} in the order twice"
            );
            seen[p as usize] = true;
        }
        assert!(seen.iter().all(|&x| x), "{kind}: a primitive is missing");
        let stats = a.accel.stats();
        assert!(stats.depth <= 64 || kind != AccelKind::Bvh);
        let mut refs = 0;
        for (cell, slots) in a.accel.leaves() {
            refs += slots.len();
            let prims: Vec<u32> = slots.iter().map(|&sl| a.prims[sl as usize]).collect();
            if kind == AccelKind::Bvh {
                for p in &prims {
                    assert!(cell.contains(&s.shapes[*p as usize].geometry.bounds()));
                }
                continue;
            }
            let hair = cell.diagonal().max_element() * 1e-9;
            let inner = Aabb::new(cell.min + DVec3::splat(hair), cell.max - DVec3::splat(hair));
            for p in &prims {
                let g = &s.shapes[*p as usize].geometry;
                // The kd-tree sorts primitives into children by their clipped bounds (perfect
                // splits); a curved shape's clip is its bounds ∩ the node, so a leaf may hold a
                // curved shape whose bounds, not its oriented box, reach into it.
                let curved = !matches!(
                    g.kind(),
                    Kind::Triangle | Kind::ConvexPolygon | Kind::Polygon
                );
                let touches = if kind == AccelKind::Kdtree && curved {
                    pad(g.bounds()).overlaps(&cell)
                } else {
                    g.overlaps(&pad(cell))
                };
                assert!(
                    touches,
                    "{} [{kind}]: cell {cell:?} references primitive {p} ({:?}), which misses it",
                    s.path.display(),
                    s.shapes[*p as usize].geometry
                );
            }
            for (i, shape) in s.shapes.iter().enumerate() {
                let b = shape.geometry.bounds();
                let near = b.overlaps(&cell);
                if near && !inner.is_empty() && shape.geometry.overlaps(&inner) {
                    assert!(
                        prims.contains(&(i as u32)),
                        "{} [{kind}]: cell {cell:?} misses primitive {i}, which meets it",
                        s.path.display()
                    );
                }
            }
        }
        assert_eq!(refs, stats.refs, "{kind}: reference count");
    }
}

#[test]
fn accel_invariants_on_the_meshes_in_scenes() {
    for m in [
        "spot.obj",
        "odedstein-torus.obj",
        "cube.obj",
        "CornellBox-Original.obj",
    ] {
        check_accel(&load(&scene_file(&format!("meshes/{m}"))), &AccelKind::ALL);
    }
}

#[test]
fn accel_invariants_on_spd_and_primitive_scenes() {
    // Spheres, cylinders, cones, polygons: the overlap tests of every curved and flat kind.
    for m in [
        "nff/balls.nff",
        "nff/rings.nff",
        "primitives/cones.ray",
        "primitives/stars.nff",
    ] {
        check_accel(&load(&scene_file(m)), &AccelKind::ALL);
    }
}

/// Write `files` into a fresh temporary directory and load the first.
fn load_text(files: &[(&str, &str)]) -> Result<Scene, String> {
    let tmp = tempdir("pinhole-scenes-");
    let dir = tmp.path();
    for (name, text) in files {
        let p = dir.join(name);
        if let Some(parent) = p.parent() {
            std::fs::create_dir_all(parent).unwrap();
        }
        std::fs::write(p, text).unwrap();
    }
    Scene::load(&dir.join(files[0].0)).map_err(|e| e.to_string())
}

const MATERIAL: &str = "#material 0 0 0  0.1 0.1 0.1  0.5 0.5 0.5  0 0 0 1  0 0 0  1  -1 !!\n";

/// Files to write (the first is loaded), and what the error must name.
type ErrorCase<'a> = (&'a [(&'a str, &'a str)], &'a str, &'a str);

#[test]
fn ray_errors_name_file_and_line() {
    let cases: &[ErrorCase] = &[
        (
            &[(
                "a.ray",
                &format!(
                    "{MATERIAL}#group_begin 1 0 0 0 0 1 0 0 0 0 1 0 0 0 0 1\n#shape_sphere 0 0 0 0 1\n"
                ),
            )],
            "a.ray:2",
            "never closed",
        ),
        (
            &[
                ("a.ray", "#ray_file_num 1\n#ray_file b.ray\n"),
                ("b.ray", "#ray_file_num 1\n#ray_file a.ray\n"),
            ],
            "b.ray:2",
            "include cycle",
        ),
        (
            &[("a.ray", "#ray_file_num 1\n#ray_file missing.ray\n")],
            "a.ray:2",
            "no such file",
        ),
        (
            &[("a.ray", &format!("{MATERIAL}#shape_sphere 3 0 0 0 1\n"))],
            "a.ray:2",
            "material index 3",
        ),
        (
            &[("a.ray", &format!("{MATERIAL}#shape_sphere 0 0 0 0 -1\n"))],
            "a.ray:2",
            "not positive",
        ),
        (
            &[(
                "a.ray",
                &format!(
                    "{MATERIAL}#vertex_num 1\n#vertex 0 0 0 0 1 0 0 0\n#shape_triangle 0 0 0 5\n"
                ),
            )],
            "a.ray:4",
            "vertex index 5",
        ),
        (
            &[("a.ray", &format!("{MATERIAL}\n#shape_sphere 0 0 0 nan 1\n"))],
            "a.ray:3",
            "not finite",
        ),
        (
            &[("a.ray", "#camera 0 0 0  0 0 0  0 1 0  0.5\n")],
            "a.ray:1",
            "view direction is zero",
        ),
        (
            &[("a.ray", "#group_end\n")],
            "a.ray:1",
            "without a matching",
        ),
        (
            &[("a.ray", "#vertex_num 99999999999\n")],
            "a.ray:1",
            "more than this file can hold",
        ),
        (
            &[("a.ray", "sphere 1 2 3\n")],
            "a.ray:1",
            "expected a `#` command",
        ),
        (
            &[("a.ray", "#shape_sphere 0 0 0\n")],
            "a.ray:1",
            "material index 0 out of range",
        ),
        (&[("a.ray", "")], "a.ray", "empty"),
        (
            &[(
                "a.ray",
                &format!(
                    "{MATERIAL}#group_begin 1 0 0 0 0 1 0 0 0 0 0 0 0 0 0 1 #shape_sphere 0 0 0 0 1 #group_end\n"
                ),
            )],
            "a.ray:2",
            "singular",
        ),
    ];
    for (files, loc, msg) in cases {
        let e = load_text(files).expect_err(files[0].1);
        assert!(
            e.contains(loc) && e.contains(msg),
            "expected `{loc}` and `{msg}` in: {e}"
        );
    }
}

#[test]
fn ray_unknown_and_unsupported_directives_warn_with_their_line() {
    let s = load_text(&[("a.ray", &format!("{MATERIAL}#shape_sphere 0 0 0 0 1\n#frobnicate 1 2 3\n#texture_num 1\n#texture wood.bmp\n"))]).unwrap();
    let w: Vec<String> = s.warnings.iter().map(|w| w.to_string()).collect();
    assert!(
        w.iter()
            .any(|w| w.contains("a.ray:3") && w.contains("#frobnicate")),
        "{w:?}"
    );
    assert!(
        w.iter()
            .any(|w| w.contains("a.ray:5") && w.contains("textures are not supported")),
        "{w:?}"
    );
    assert_eq!(s.shapes.len(), 1);
}

#[test]
fn ray_comments_and_crlf() {
    let s = load_text(&[(
        "a.ray",
        &format!("// a comment\r\n{MATERIAL}#shape_sphere 0 0 0 0 1 // trailing\r\n"),
    )])
    .unwrap();
    assert_eq!(s.shapes.len(), 1);
}

#[test]
fn obj_errors_name_file_and_line() {
    let cases: &[(&str, &str, &str)] = &[
        (
            "v 0 0 0\nv 1 0 0\nf 1 2 3\n",
            "a.obj:3",
            "index 3 out of range",
        ),
        (
            "v 0 0 0\nv 1 nan 0\nv 0 1 0\nf 1 2 3\n",
            "a.obj:2",
            "not a finite number",
        ),
        (
            "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2\n",
            "a.obj:4",
            "needs at least 3",
        ),
        ("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 0 1 2\n", "a.obj:4", "index 0"),
        ("v 0 0\n", "a.obj:1", "expected 3"),
        ("# nothing\n", "a.obj", "no faces"),
    ];
    for (text, loc, msg) in cases {
        let e = load_text(&[("a.obj", text)]).expect_err(text);
        assert!(
            e.contains(loc) && e.contains(msg),
            "expected `{loc}` and `{msg}` in: {e}"
        );
    }
}

#[test]
fn obj_unsupported_directives_warn_once_each() {
    let s = load_text(&[(
        "a.obj",
        "v 0 0 0\nv 1 0 0\nv 0 1 0\nl 1 2\nl 2 3\ncurv 0 1 1 2\nf 1 2 3\nusemtl nothing\n",
    )])
    .unwrap();
    let w: Vec<String> = s.warnings.iter().map(|w| w.to_string()).collect();
    assert!(
        w.iter()
            .any(|w| w.contains("a.obj:4") && w.contains("2 line(s)")),
        "{w:?}"
    );
    assert!(
        w.iter()
            .any(|w| w.contains("a.obj:6") && w.contains("free-form")),
        "{w:?}"
    );
    assert!(
        w.iter()
            .any(|w| w.contains("a.obj:8") && w.contains("usemtl")),
        "{w:?}"
    );
}

#[test]
fn obj_quads_fan_split_and_normals_interpolate() {
    let s = load_text(&[(
        "a.obj",
        "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nvn 0 0 2\nf 1//1 2//1 3//1 4//1\n",
    )])
    .unwrap();
    assert_eq!(s.shapes.len(), 2);
    let Geometry::Triangle { n: Some(n), .. } = &s.shapes[0].geometry else {
        panic!()
    };
    assert!(
        (n[0].length() - 1.0).abs() < 1e-12,
        "normals are normalised"
    );
}

#[test]
fn unknown_extension_is_an_error() {
    let e = Scene::load(Path::new("model.xyz")).unwrap_err().to_string();
    assert!(
        e.contains("model.xyz") && e.contains("unknown scene format"),
        "{e}"
    );
}

#[test]
fn ray_boxes_cylinders_cones_and_planes() {
    let s = load_text(&[(
        "a.ray",
        &format!(
            "{MATERIAL}#shape_box 0  1 2 3  2 4 6\n#shape_cylinder 0  0 0 0  0.5 2\n#shape_cone 0  0 0 0  1 3\n#shape_plane 0  0 -1 0  0 2 0\n\
             #group_begin 0 -1 0 0  1 0 0 0  0 0 1 0  0 0 0 1  #shape_box 0 0 0 0 1 1 1 #shape_cylinder 0 0 0 0 1 2 #group_end\n"
        ),
    )])
    .unwrap();
    let k: Vec<Kind> = s.shapes.iter().map(|x| x.geometry.kind()).collect();
    assert_eq!(
        k,
        [
            Kind::Box,
            Kind::Cylinder,
            Kind::Cone,
            Kind::Plane,
            Kind::Box,
            Kind::Cylinder
        ]
    );
    let b = s.shapes[0].geometry.bounds();
    assert!(
        (b.min - DVec3::new(0.0, 0.0, 0.0)).length() < 1e-12
            && (b.max - DVec3::new(2.0, 4.0, 6.0)).length() < 1e-12
    );
    // The cylinder's axis is y, from -1 to 1; rotated 90° about z it lies along x.
    let c = s.shapes[5].geometry.bounds();
    assert!(
        (c.max.x - 1.0).abs() < 1e-12 && (c.max.y - 1.0).abs() < 1e-12,
        "{c:?}"
    );
    let Geometry::Plane { normal, offset } = &s.shapes[3].geometry else {
        panic!()
    };
    assert_eq!((*normal, *offset), (DVec3::Y, -1.0));
    let e = load_text(&[(
        "a.ray",
        &format!("{MATERIAL}#shape_cylinder 0 0 0 0 -1 2\n"),
    )])
    .unwrap_err();
    assert!(
        e.contains("a.ray:2") && e.contains("must be positive"),
        "{e}"
    );
    let e = load_text(&[("a.ray", &format!("{MATERIAL}#shape_box 0 0 0 0 1 0 1\n"))]).unwrap_err();
    assert!(e.contains("a.ray:2") && e.contains("side of length"), "{e}");
}

#[test]
fn nff_errors_name_file_and_line() {
    let cases: &[(&str, &str, &str)] = &[
        (
            "v\nfrom 0 0 0\nat 0 0 0\nup 0 1 0\nangle 40\ns 0 0 0 1\n",
            "a.nff:1",
            "view direction is zero",
        ),
        (
            "v\nfrom 0 0 5\nat 0 0 0\nup 0 1 0\nangle 40\nhither -1\ns 0 0 0 1\n",
            "a.nff:6",
            "negative",
        ),
        (
            "v\nfrom 0 0 5\nat 0 0 0\nangle 40\ns 0 0 0 1\n",
            "a.nff:1",
            "lacks `up`",
        ),
        ("s 0 0 0\n", "a.nff", "end of file"),
        ("p 4\n0 0 0\n1 0 0\n1 1 1\n0 1 0\n", "a.nff:1", "not planar"),
        (
            "p 99999999\n0 0 0\n",
            "a.nff:1",
            "more than this file can hold",
        ),
        ("c 0 0 0 1 0 0 0 1\n", "a.nff:1", "coincide"),
        ("s 0 0 0 0\n", "a.nff:1", "radius is zero"),
        ("s 0 0 x 1\n", "a.nff:1", "expected sphere centre"),
    ];
    for (text, loc, msg) in cases {
        let e = load_text(&[("a.nff", text)]).expect_err(text);
        assert!(
            e.contains(loc) && e.contains(msg),
            "expected `{loc}` and `{msg}` in: {e}"
        );
    }
    let s = load_text(&[(
        "a.nff",
        "zz 1 2 3\ns 0 0 0 1 # a comment\nl 1 1 1 0.5 0.5 0.5\n",
    )])
    .unwrap();
    assert!(
        s.warnings
            .iter()
            .any(|w| w.to_string().contains("a.nff:1") && w.message.contains("unknown entity"))
    );
    assert_eq!(s.shapes.len(), 1);
    let Light::Point { color, .. } = s.lights[0] else {
        panic!()
    };
    assert!(
        (color.x - 0.5).abs() < 1e-12,
        "one light keeps its colour: {color}"
    );
}

/// A UTF-8 byte-order mark at the start of a text file is skipped, in every text reader and in
/// included files: the OBJ's first vertex is no longer dropped (which shifted every index).
#[test]
fn byte_order_marks_are_skipped() {
    let bom = "\u{feff}";
    let obj = format!("{bom}v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n");
    let s = load_text(&[("bom.obj", &obj)]).unwrap();
    assert_eq!(s.shapes.len(), 1);
    match &s.shapes[0].geometry {
        Geometry::Triangle { p, .. } => assert_eq!(p[0], DVec3::ZERO),
        g => panic!("{g:?}"),
    }
    let nff = format!("{bom}f 1 0 0 1 0 0 0 1\ns 0 0 0 1\n");
    assert_eq!(load_text(&[("bom.nff", &nff)]).unwrap().shapes.len(), 1);
    let part = format!("{bom}#material_num 1\n{MATERIAL}#shape_sphere 0  0 0 0  1\n");
    let top = format!(
        "{bom}#material_num 1\n{MATERIAL}#ray_file_num 1\n#ray_file part.ray\n#ray_file_instance 0\n"
    );
    let s = load_text(&[("bom.ray", &top), ("part.ray", &part)]).unwrap();
    assert_eq!(
        s.shapes.len(),
        1,
        "the included file's sphere, with its BOM skipped"
    );
    let ply = format!(
        "{bom}ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n"
    );
    assert_eq!(load_text(&[("bom.ply", &ply)]).unwrap().shapes.len(), 1);
}

/// Only regular files are read: a scene that is a link to a device (which was read without
/// end), a directory, or an include that is a device gets a clear error at once.
#[cfg(unix)]
#[test]
fn only_regular_files_are_read() {
    let tmp = tempdir("pinhole-scenes-");
    let dir = tmp.path();
    let zero = dir.join("z.obj");
    std::os::unix::fs::symlink("/dev/zero", &zero).unwrap();
    let e = Scene::load(&zero).unwrap_err().to_string();
    assert!(
        e.contains("z.obj") && e.contains("not a regular file"),
        "{e}"
    );
    let folder = dir.join("folder.ray");
    std::fs::create_dir_all(&folder).unwrap();
    let e = Scene::load(&folder).unwrap_err().to_string();
    assert!(e.contains("a directory"), "{e}");
    let top = format!("#material_num 1\n{MATERIAL}#ray_file_num 1\n#ray_file /dev/zero\n");
    let e = load_text(&[("inc.ray", &top)]).unwrap_err();
    assert!(
        e.contains("/dev/zero") && e.contains("not a regular file"),
        "{e}"
    );
}
