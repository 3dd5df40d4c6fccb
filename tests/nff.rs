//! The four SPD scenes: they load with the right primitives, agree with the f64 reference, and
//! match the POV-Ray reference renders in geometry and visibility (shading, shadows, reflection
//! and transparency differ by design, so colours are not compared).

mod common;

use common::*;
use pinhole::render::{Caster, RenderOptions};
use pinhole::scene::{Kind, Scene};

fn nff(name: &str) -> Scene {
    load(&scene_file(&format!("nff/{name}.nff")))
}

#[test]
fn nff_scenes_have_their_primitives() {
    let counts = |s: &Scene| s.kind_counts();
    assert_eq!(
        counts(&nff("balls")),
        vec![(Kind::Sphere, 7381), (Kind::ConvexPolygon, 1)]
    );
    // 9,217 quads and 128 concave 144-vertex gear faces.
    assert_eq!(
        counts(&nff("gears")),
        vec![(Kind::ConvexPolygon, 9217), (Kind::Polygon, 128)]
    );
    assert_eq!(
        counts(&nff("rings")),
        vec![
            (Kind::Sphere, 4200),
            (Kind::Cylinder, 4200),
            (Kind::ConvexPolygon, 1)
        ]
    );
    assert_eq!(counts(&nff("tetra")), vec![(Kind::Triangle, 4096)]);
    let b = nff("balls");
    assert_eq!(b.resolution, Some((512, 512)));
    assert_eq!(b.lights.len(), 3);
    assert_eq!(b.camera.span, pinhole::scene::FovSpan::PixelCenters);
}

#[test]
fn nff_scenes_agree_with_the_f64_reference() {
    for name in ["balls", "gears", "rings", "tetra"] {
        let scene = nff(name);
        let o = RenderOptions {
            width: 256,
            height: 256,
            ..Default::default()
        };
        assert_agrees(name, &gpu_vs_cpu(&scene, &o), 0.9999, 1e-6);
    }
}

/// Gradient magnitude of the luminance, for edge maps.
fn gradient(rgba: &[u8], w: usize, h: usize) -> Vec<f32> {
    let lum: Vec<f32> = rgba
        .chunks(4)
        .map(|p| 0.299 * p[0] as f32 + 0.587 * p[1] as f32 + 0.114 * p[2] as f32)
        .collect();
    let mut g = vec![0.0; w * h];
    for y in 1..h - 1 {
        for x in 1..w - 1 {
            let l = |dx: isize, dy: isize| {
                lum[(y as isize + dy) as usize * w + (x as isize + dx) as usize]
            };
            let gx = l(1, -1) + 2.0 * l(1, 0) + l(1, 1) - l(-1, -1) - 2.0 * l(-1, 0) - l(-1, 1);
            let gy = l(-1, 1) + 2.0 * l(0, 1) + l(1, 1) - l(-1, -1) - 2.0 * l(0, -1) - l(1, -1);
            g[y * w + x] = (gx * gx + gy * gy).sqrt();
        }
    }
    g
}

/// Compare with a POV-Ray reference at its own 512×512:
/// * visibility: 99 % of the pixels we miss must show the background colour in the reference,
///   and (for scenes without reflection or transparency) 99 % of the reference's background
///   must be misses for us (away from antialiased silhouettes);
/// * geometry: our silhouettes (depth jumps of more than 5 %) must lie on an edge of the
///   reference image, within 2 pixels.
fn compare_with_pov(name: &str, background_both_ways: bool) {
    let scene = nff(name);
    let reference = image::open(scene_file(&format!("nff/reference-images/{name}.png")))
        .unwrap()
        .to_rgba8();
    let (w, h) = (reference.width() as usize, reference.height() as usize);
    assert_eq!((w, h), (512, 512));
    let g = gpu();
    let mut caster = Caster::new(&g.device, &g.queue, &scene).unwrap();
    let o = RenderOptions {
        width: w as u32,
        height: h as u32,
        aov: true,
        ..Default::default()
    };
    let out = caster
        .render(&g.device, &g.queue, &scene, &o)
        .unwrap()
        .readback;
    let ids = out.prim_ids.unwrap();
    let depth: Vec<f32> = out.aov.unwrap().iter().map(|a| a.t).collect();
    let bg = (scene.background * 255.0).round().as_ivec3();
    let is_bg = |i: usize| {
        let p = reference.as_raw()[i * 4..i * 4 + 3]
            .iter()
            .map(|&c| c as i32)
            .collect::<Vec<_>>();
        (p[0] - bg.x).abs() <= 3 && (p[1] - bg.y).abs() <= 3 && (p[2] - bg.z).abs() <= 3
    };
    // The reference is antialiased: silhouette pixels blend object and background. Compare
    // only pixels whose 3×3 neighbourhood is all miss (ours) or all background (theirs).
    let all3 = |x: usize, y: usize, f: &dyn Fn(usize) -> bool| {
        (0..3).all(|dy| (0..3).all(|dx| f((y + dy - 1) * w + x + dx - 1)))
    };
    let (mut miss, mut miss_on_bg, mut ref_bg, mut ref_bg_missed) = (0, 0, 0, 0);
    for y in 1..h - 1 {
        for x in 1..w - 1 {
            let i = y * w + x;
            if all3(x, y, &|j| ids[j] == u32::MAX) {
                miss += 1;
                miss_on_bg += is_bg(i) as usize;
            }
            if all3(x, y, &is_bg) {
                ref_bg += 1;
                ref_bg_missed += (ids[i] == u32::MAX) as usize;
            }
        }
    }
    eprintln!(
        "{name}: {miss} misses, {miss_on_bg} of them on reference background; {ref_bg} reference background, {ref_bg_missed} missed"
    );
    if miss > 0 {
        assert!(
            miss_on_bg as f64 >= 0.99 * miss as f64,
            "{name}: our misses show something in the reference"
        );
    }
    if background_both_ways && ref_bg > 0 {
        assert!(
            ref_bg_missed as f64 >= 0.99 * ref_bg as f64,
            "{name}: reference background where we hit"
        );
    }

    let grad = gradient(reference.as_raw(), w, h);
    let (mut edges, mut matched) = (0usize, 0usize);
    for y in 2..h - 2 {
        for x in 2..w - 2 {
            let i = y * w + x;
            let (a, b) = (depth[i], depth[i + 1].min(depth[i + w]));
            let jump = if a.is_finite() && b.is_finite() {
                (a - b).abs() > 0.05 * a.min(b)
            } else {
                a.is_finite() != b.is_finite()
            };
            if !jump {
                continue;
            }
            edges += 1;
            let near = (-2..=2).any(|dy: isize| {
                (-2..=2).any(|dx: isize| {
                    grad[(y as isize + dy) as usize * w + (x as isize + dx) as usize] > 30.0
                })
            });
            matched += near as usize;
        }
    }
    let frac = matched as f64 / edges.max(1) as f64;
    eprintln!(
        "{name}: {edges} silhouette pixels, {:.2}% on a reference edge",
        frac * 100.0
    );
    assert!(edges > 500, "{name}: too few silhouettes to compare");
    assert!(
        frac >= 0.95,
        "{name}: only {:.2}% of our silhouettes lie on an edge of the reference",
        frac * 100.0
    );
}

#[test]
fn balls_matches_pov_ray_geometry() {
    compare_with_pov("balls", false);
}

#[test]
fn gears_matches_pov_ray_geometry() {
    // Transparent gears show the background through them in the reference: one way only.
    compare_with_pov("gears", false);
}

#[test]
fn rings_matches_pov_ray_geometry() {
    compare_with_pov("rings", true);
}

#[test]
fn tetra_matches_pov_ray_geometry() {
    compare_with_pov("tetra", true);
}

/// NFF's `hither` clips: a sphere in front of the near plane is not seen, the one behind it is,
/// at its distance from the eye; GPU and reference agree.
#[test]
fn hither_clips_what_lies_in_front_of_it() {
    let dir = tempdir("pinhole-hither-");
    let path = dir.path().join("hither.nff");
    let text = "v\nfrom 0 0 10\nat 0 0 0\nup 0 1 0\nangle 30\nhither 3\nresolution 64 64\nl 0 5 10\n\
                f 1 0 0 1 0 1 0 1\ns 0 0 8 0.5\nf 0 1 0 1 0 1 0 1\ns 0 0 0 1\n";
    std::fs::write(&path, text).unwrap();
    let scene = load(&path);
    assert_eq!(scene.camera.near, 3.0);
    let o = RenderOptions {
        width: 64,
        height: 64,
        aov: true,
        ..Default::default()
    };
    let g = gpu();
    let mut caster = Caster::new(&g.device, &g.queue, &scene).unwrap();
    let out = caster
        .render(&g.device, &g.queue, &scene, &o)
        .unwrap()
        .readback;
    let centre = 32 * 64 + 32;
    assert_eq!(
        out.prim_ids.as_ref().unwrap()[centre],
        1,
        "the far sphere, behind the near plane"
    );
    let t = out.aov.as_ref().unwrap()[centre].t;
    assert!(
        (t - 9.0).abs() < 0.05,
        "distance from the eye, not from the near plane: {t}"
    );
    assert_agrees("hither", &gpu_vs_cpu(&scene, &o), 0.9999, 1e-6);
}
