//! NFF, the Neutral File Format of Eric Haines' Standard Procedural Databases
//! (`../shared/scenes/nff/NFF.TXT`).
//!
//! Read as a stream of whitespace-separated words, because the SPD generators print a cone on one
//! line where NFF.TXT shows two. `#` starts a comment to the end of the line. The view `angle`
//! spans from the centre of the top pixel row to the centre of the bottom row
//! ([`FovSpan::PixelCenters`]); `hither` is the near clipping plane. NFF has no light intensities: each of the n lights gets white of
//! 1/√n, so that scenes with many lights do not wash out. NFF says objects are one-sided; pinhole
//! shades both sides (it warns where a file asks for inside-only shapes).

use super::tokens::{Tokens, shorten};
use super::{Camera, FovSpan, Geometry, Light, Material, Scene, Shape, Source};
use crate::error::SceneError;
use glam::DVec3;
use std::path::Path;

/// Parse an NFF file's `bytes`, read from `path`.
pub fn parse(path: &Path, bytes: &[u8]) -> Result<Scene, SceneError> {
    let text = std::str::from_utf8(bytes).map_err(|e| {
        SceneError::new(
            crate::error::FileLoc::byte(path, e.valid_up_to() as u64),
            "not a text file (invalid UTF-8)",
        )
    })?;
    let mut t = Tokens::new(path, text, Some("#"));
    let mut scene = Scene::empty(path);
    let file: std::sync::Arc<Path> = std::sync::Arc::from(path);
    let source = |line: usize| Source {
        file: file.clone(),
        line: line as u32,
    };
    // NFF's ambient is not specified; POV-Ray's default of 0.1 keeps unlit sides readable.
    scene.ambient = DVec3::splat(0.1);
    let mut view_seen = false;
    let mut current: Option<u32> = None;
    let mut unmodelled: Option<(usize, usize)> = None;
    let mut light_positions: Vec<(DVec3, Option<DVec3>)> = Vec::new();
    while let Some(tok) = t.next() {
        let line = tok.line;
        match tok.text {
            "v" => {
                if view_seen {
                    scene.warn(t.loc(line), "a second view `v` is ignored");
                }
                let (camera, resolution) = view(&mut t, line)?;
                if !view_seen {
                    scene.camera = camera;
                    scene.camera_from_file = true;
                    scene.resolution = resolution;
                    view_seen = true;
                }
            }
            "b" => scene.background = t.vec3("background colour")?,
            "l" => {
                let p = t.vec3("light position")?;
                // An optional colour, on the same line.
                let color = match t.peek() {
                    Some(n) if n.line == line && n.text.parse::<f64>().is_ok() => {
                        Some(t.vec3("light colour")?)
                    }
                    _ => None,
                };
                light_positions.push((p, color));
            }
            "f" => {
                let rgb = t.vec3("fill colour")?;
                let kd = t.f64("Kd")?;
                let ks = t.f64("Ks")?;
                let shine = t.f64("Shine")?;
                let tr = t.f64("T")?;
                let _ior = t.f64("index of refraction")?;
                if ks != 0.0 || tr != 0.0 {
                    let u = unmodelled.get_or_insert((line, 0));
                    u.1 += 1;
                }
                current = Some(scene.materials.len() as u32);
                scene.materials.push(Material {
                    name: format!("f line {line}"),
                    emissive: DVec3::ZERO,
                    ambient: rgb,
                    diffuse: rgb * kd,
                    // The SPD's highlights are white, Ks of the light's colour.
                    specular: DVec3::splat(ks),
                    shininess: shine,
                });
            }
            "s" => {
                let center = t.vec3("sphere centre")?;
                let r = t.f64("sphere radius")?;
                if r == 0.0 {
                    return Err(t.error(line, "sphere radius is zero"));
                }
                if r < 0.0 {
                    scene.warn(
                        t.loc(line),
                        "inside-only sphere (negative radius) is shaded on both sides",
                    );
                }
                push(
                    &mut scene,
                    &mut current,
                    Geometry::Sphere {
                        center,
                        radius: r.abs(),
                    },
                    source(line),
                );
            }
            "c" => {
                let base = t.vec3("cone base")?;
                let rb = t.f64("cone base radius")?;
                let apex = t.vec3("cone apex")?;
                let ra = t.f64("cone apex radius")?;
                if rb < 0.0 && ra < 0.0 {
                    scene.warn(
                        t.loc(line),
                        "inside-only cone (negative radii) is shaded on both sides",
                    );
                }
                // NFF.TXT: "the surface exists without endcaps".
                let g = Geometry::cone_between(base, rb, apex, ra, false)
                    .map_err(|m| t.error(line, m))?;
                push(&mut scene, &mut current, g, source(line));
            }
            "p" | "pp" => {
                let patch = tok.text == "pp";
                let per = if patch { 6 } else { 3 };
                let max = t.remaining_bytes() / (2 * per) + 1;
                let (n, _) = t.count("polygon vertex count", max)?;
                let mut pts = Vec::with_capacity(n);
                let mut normals = Vec::with_capacity(if patch { n } else { 0 });
                for _ in 0..n {
                    pts.push(t.vec3("polygon vertex")?);
                    if patch {
                        normals.push(t.vec3("polygon vertex normal")?);
                    }
                }
                if patch && n > 3 {
                    scene.warn(
                        t.loc(line),
                        format!("`pp` with {n} vertices: its vertex normals are not interpolated (flat shading)"),
                    );
                }
                // No area is dropped with one warning for all, as every reader does; a polygon
                // that is not planar stays an error (there is no right way to cast it).
                if super::is_degenerate_polygon(&pts) {
                    let loc = t.loc(line);
                    scene.drop_degenerate(|| (loc, String::new()));
                    continue;
                }
                let g = Geometry::polygon(&pts, patch.then_some(normals.as_slice()))
                    .map_err(|m| t.error(line, m))?;
                push(&mut scene, &mut current, g, source(line));
            }
            other => {
                scene.warn(
                    t.loc(line),
                    format!("unknown entity `{}`: its line is skipped", shorten(other)),
                );
                while t.peek().is_some_and(|n| n.line == line) {
                    t.next();
                }
            }
        }
    }
    if let Some((line, n)) = unmodelled {
        scene.warn(
            t.loc(line),
            format!(
                "reflection (Ks as the mirror coefficient) and transmission (T) of {n} fill colour(s) are not modelled: pinhole casts primary and shadow rays, no reflection or refraction rays (Ks and Shine give Phong highlights)"
            ),
        );
    }
    let k = 1.0 / (light_positions.len().max(1) as f64).sqrt();
    scene.lights = light_positions
        .into_iter()
        .map(|(position, color)| Light::Point {
            position,
            color: color.unwrap_or(DVec3::ONE) * k,
            attenuation: DVec3::new(1.0, 0.0, 0.0),
        })
        .collect();
    Ok(scene)
}

fn push(scene: &mut Scene, current: &mut Option<u32>, geometry: Geometry, source: Source) {
    // Objects before any `f` get the default material.
    let material = *current.get_or_insert_with(|| {
        scene.materials.push(Material::default());
        scene.materials.len() as u32 - 1
    });
    scene.shapes.push(Shape {
        geometry,
        material,
        source: Some(source),
    });
}

/// The `v` block: from, at, up, angle, hither, resolution.
fn view(t: &mut Tokens, line: usize) -> Result<(Camera, Option<(u32, u32)>), SceneError> {
    let (mut from, mut at, mut up, mut angle) = (None, None, None, None);
    let mut hither = 0.0;
    let mut resolution = None;
    while let Some(k) = t.peek() {
        match k.text {
            "from" | "at" | "up" | "angle" | "hither" | "resolution" => {
                t.next();
            }
            _ => break,
        }
        match k.text {
            "from" => from = Some(t.vec3("view from")?),
            "at" => at = Some(t.vec3("view at")?),
            "up" => up = Some(t.vec3("view up")?),
            "angle" => angle = Some(t.f64("view angle")?),
            "hither" => {
                let l = t.line();
                let h = t.f64("hither distance")?;
                if h < 0.0 {
                    return Err(t.error(l, format!("hither distance {h} is negative")));
                }
                hither = h;
            }
            _ => {
                let l = t.line();
                let (w, _) = t.count("resolution width", 65536)?;
                let (h, _) = t.count("resolution height", 65536)?;
                if w == 0 || h == 0 {
                    return Err(t.error(l, "resolution has a zero side"));
                }
                resolution = Some((w as u32, h as u32));
            }
        }
    }
    let missing = |what: &str| t.error(line, format!("view `v` lacks `{what}`"));
    let from = from.ok_or_else(|| missing("from"))?;
    let at = at.ok_or_else(|| missing("at"))?;
    let up = up.ok_or_else(|| missing("up"))?;
    let angle = angle.ok_or_else(|| missing("angle"))?;
    let mut camera = Camera::new(
        from,
        at - from,
        up,
        angle.to_radians(),
        FovSpan::PixelCenters,
    )
    .map_err(|m| t.error(line, m))?;
    camera.near = hither;
    Ok((camera, resolution))
}
