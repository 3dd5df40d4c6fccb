//! Wavefront OBJ meshes with MTL colours.
//!
//! The geometry reader is our own, because every error must name its line and nothing may be
//! skipped silently: tobj reports no line numbers, accepts NaN coordinates and drops directives it
//! does not know without a word. MTL files go through tobj's `load_mtl_buf`, wrapped in a reader
//! that counts lines so that its errors get a line too.
//!
//! Polygons are fan-triangulated, as tobj and Embree's loaders do, so triangle indices match
//! other tools'. Triangles keep the file's order, and that is the primitive index.

use super::{Geometry, Kind, Load, Material, Scene, Shape, Source, tokens::shorten};
use crate::error::{FileLoc, SceneError};
use glam::DVec3;
use std::collections::HashMap;
use std::io::{BufRead, Read};
use std::path::{Path, PathBuf};

/// Parse an OBJ file's `bytes`, read from `path` (MTL files are looked for beside it).
pub fn parse(path: &Path, bytes: &[u8]) -> Result<Scene, SceneError> {
    parse_with(path, bytes, &Load::new(path, &Default::default()))
}

/// [`parse`] within a [`Load`]: its include rule for `mtllib` and its GPU buffer limit.
pub fn parse_with(path: &Path, bytes: &[u8], load: &Load) -> Result<Scene, SceneError> {
    let text = std::str::from_utf8(bytes).map_err(|e| {
        SceneError::new(
            FileLoc::byte(path, e.valid_up_to() as u64),
            "not a text file (invalid UTF-8)",
        )
    })?;
    let mut scene = Scene::empty(path);
    let mut positions: Vec<DVec3> = Vec::new();
    let mut normals: Vec<DVec3> = Vec::new();
    let mut material_ids: HashMap<String, u32> = HashMap::new();
    let mut current_material = 0u32;
    // The default material comes first so that faces before any `usemtl` have one.
    scene.materials.push(Material::default());
    // Unsupported directives: (first line, count), reported once each at the end.
    let mut skipped: HashMap<String, (usize, usize)> = HashMap::new();
    let dir = path.parent().unwrap_or(Path::new("")).to_path_buf();

    // OBJ declares no counts, but counting the `f` lines is one quick pass, and every face is
    // at least one triangle: a scene the GPU cannot hold is refused before it is parsed.
    let faces = text
        .split('\n')
        .filter(|l| {
            let l = l.trim_start().as_bytes();
            l.len() > 1 && l[0] == b'f' && l[1].is_ascii_whitespace()
        })
        .count() as u64;
    load.check_gpu_fit(FileLoc::file(path), "faces", Kind::Triangle, faces)?;
    let max_triangles =
        load.options.max_buffer_bytes / crate::gpu::pack::element_size(Kind::Triangle) as u64;

    // Shared by every triangle's `source`.
    let file: std::sync::Arc<Path> = std::sync::Arc::from(path);
    let mut lines = text.split('\n').enumerate();
    let mut joined = String::new();
    while let Some((i, raw)) = lines.next() {
        let lineno = i + 1;
        let mut line: &str = raw.trim_end_matches('\r');
        if line.ends_with('\\') {
            // A trailing backslash continues the line.
            joined.clear();
            let mut cur = line;
            while let Some(head) = cur.strip_suffix('\\') {
                joined.push_str(head);
                joined.push(' ');
                match lines.next() {
                    Some((_, next)) => cur = next.trim_end_matches('\r'),
                    None => {
                        cur = "";
                        break;
                    }
                }
            }
            joined.push_str(cur);
            line = joined.as_str();
        }
        let line = line.split('#').next().unwrap_or("");
        let mut words = line.split_ascii_whitespace();
        let Some(tag) = words.next() else { continue };
        let err = |msg: String| SceneError::new(FileLoc::line(path, lineno), msg);
        match tag {
            "v" | "vn" => {
                let what = if tag == "v" { "vertex" } else { "normal" };
                let mut c = [0.0f64; 3];
                for (k, v) in c.iter_mut().enumerate() {
                    let w = words
                        .next()
                        .ok_or_else(|| err(format!("`{tag}` has {k} coordinates, expected 3")))?;
                    *v = parse_finite(w).ok_or_else(|| {
                        err(format!(
                            "{what} coordinate `{}` is not a finite number",
                            shorten(w)
                        ))
                    })?;
                }
                let mut p = DVec3::from_array(c);
                if tag == "v" {
                    // Optional w (homogeneous) or r g b (vertex colour, ignored).
                    let rest: Vec<&str> = words.collect();
                    if rest.len() == 1 {
                        let w = parse_finite(rest[0]).filter(|w| *w != 0.0).ok_or_else(|| {
                            err(format!(
                                "vertex weight `{}` is zero or not a number",
                                shorten(rest[0])
                            ))
                        })?;
                        p /= w;
                    } else if !(rest.is_empty() || rest.len() == 3) {
                        return Err(err(format!(
                            "`v` has {} values, expected 3, 4 or 6",
                            3 + rest.len()
                        )));
                    }
                    positions.push(p);
                } else {
                    normals.push(p);
                }
            }
            "f" => {
                let mut corners: Vec<(usize, Option<usize>)> = Vec::new();
                for w in words {
                    let mut parts = w.split('/');
                    let v = parts.next().unwrap_or("");
                    let _vt = parts.next();
                    let vn = parts.next().filter(|s| !s.is_empty());
                    let vi = resolve_index(v, positions.len())
                        .map_err(|m| err(format!("face vertex `{}`: {m}", shorten(w))))?;
                    let ni = vn
                        .map(|s| resolve_index(s, normals.len()))
                        .transpose()
                        .map_err(|m| err(format!("face normal `{}`: {m}", shorten(w))))?;
                    corners.push((vi, ni));
                }
                if corners.len() < 3 {
                    return Err(err(format!(
                        "face has {} vertices, needs at least 3",
                        corners.len()
                    )));
                }
                for k in 1..corners.len() - 1 {
                    let c = [corners[0], corners[k], corners[k + 1]];
                    let p = c.map(|(v, _)| positions[v]);
                    let n = match c.map(|(_, n)| n) {
                        [Some(a), Some(b), Some(d)] => {
                            let ns = [a, b, d].map(|i| normals[i].normalize_or_zero());
                            (!ns.contains(&DVec3::ZERO)).then_some(ns)
                        }
                        _ => None,
                    };
                    if scene.shapes.len() as u64 >= max_triangles {
                        load.check_gpu_fit(
                            FileLoc::line(path, lineno),
                            "triangles (after fan-splitting polygons)",
                            Kind::Triangle,
                            scene.shapes.len() as u64 + 1,
                        )?;
                    }
                    scene.push_shape(
                        Shape {
                            geometry: Geometry::Triangle { p, n },
                            material: current_material,
                            source: Some(Source {
                                file: file.clone(),
                                line: lineno as u32,
                            }),
                        },
                        || (FileLoc::line(path, lineno), String::new()),
                    );
                }
            }
            "vt" | "o" | "g" | "s" => {}
            "mtllib" => {
                let rest = line.trim_start()[tag.len()..].trim();
                if rest.is_empty() {
                    return Err(err("`mtllib` names no file".into()));
                }
                load_mtllib(&mut scene, load, &dir, rest, lineno, &mut material_ids)?;
            }
            "usemtl" => {
                let name = line.trim_start()[tag.len()..].trim();
                match material_ids.get(name) {
                    Some(&m) => current_material = m,
                    None => {
                        scene.warn(
                            FileLoc::line(path, lineno),
                            format!("usemtl `{}`: no such material in the MTL files read so far; using the default", shorten(name)),
                        );
                        current_material = 0;
                    }
                }
            }
            other => {
                // Shortened as the key, so that a huge garbage "word" is not copied whole.
                let e = skipped.entry(shorten(other)).or_insert((lineno, 0));
                e.1 += 1;
            }
        }
    }
    let mut skipped: Vec<_> = skipped.into_iter().collect();
    skipped.sort_by_key(|(_, (line, _))| *line);
    for (tag, (line, n)) in skipped {
        let what = match tag.as_str() {
            "l" => "polylines",
            "p" => "points",
            "curv" | "curv2" | "surf" | "cstype" | "deg" | "bmat" | "step" | "parm" | "trim"
            | "hole" | "end" | "vp" => "free-form geometry",
            _ => "an unknown directive",
        };
        scene.warn(
            FileLoc::line(path, line),
            format!("`{}` ({what}) is not supported: {n} line(s) skipped", tag),
        );
    }
    // Faces that were all degenerate are reported by `Scene::finish`, which names them.
    if scene.shapes.is_empty() && scene.dropped_degenerate() == 0 {
        return Err(SceneError::file(path, "no faces (`f` lines) in the file"));
    }
    Ok(scene)
}

fn parse_finite(w: &str) -> Option<f64> {
    w.parse::<f64>().ok().filter(|v| v.is_finite())
}

/// A 1-based (or negative, relative) OBJ index as a 0-based one.
fn resolve_index(s: &str, len: usize) -> Result<usize, String> {
    let i: i64 = s
        .parse()
        .map_err(|_| format!("`{}` is not an index", shorten(s)))?;
    let r = if i > 0 {
        (i - 1) as u64
    } else if i < 0 {
        (len as i64 + i)
            .try_into()
            .map_err(|_| format!("relative index {i} reaches before the first of {len}"))?
    } else {
        return Err("index 0 (OBJ indices start at 1)".into());
    };
    if r >= len as u64 {
        return Err(format!(
            "index {i} out of range (only {len} defined so far)"
        ));
    }
    Ok(r as usize)
}

/// A reader that counts the lines it hands out, so that a line-by-line parser's failure can be
/// placed: after an error, the parser has consumed exactly the line that failed.
struct LineCounter<'a> {
    data: &'a [u8],
    pos: usize,
}

impl LineCounter<'_> {
    /// The line that holds the last byte consumed (1-based).
    fn line(&self) -> usize {
        let end = self.pos.saturating_sub(1);
        self.data[..end].iter().filter(|&&b| b == b'\n').count() + 1
    }
}

impl Read for LineCounter<'_> {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        let n = buf.len().min(self.data.len() - self.pos);
        buf[..n].copy_from_slice(&self.data[self.pos..self.pos + n]);
        self.pos += n;
        Ok(n)
    }
}

impl BufRead for LineCounter<'_> {
    fn fill_buf(&mut self) -> std::io::Result<&[u8]> {
        Ok(&self.data[self.pos..])
    }
    fn consume(&mut self, amt: usize) {
        self.pos = (self.pos + amt).min(self.data.len());
    }
}

fn load_mtllib(
    scene: &mut Scene,
    load: &Load,
    dir: &Path,
    names: &str,
    obj_line: usize,
    ids: &mut HashMap<String, u32>,
) -> Result<(), SceneError> {
    let obj_path = scene.path.clone();
    for name in names.split_ascii_whitespace() {
        let mut candidates: Vec<PathBuf> = vec![dir.join(name)];
        if let Some(base) = Path::new(name).file_name() {
            candidates.push(dir.join(base));
        }
        let Some(mtl_path) = candidates.iter().find(|p| p.is_file()).cloned() else {
            scene.warn(
                FileLoc::line(&obj_path, obj_line),
                format!(
                    "mtllib `{}` not found; its materials fall back to the default",
                    shorten(name)
                ),
            );
            continue;
        };
        if mtl_path != candidates[0] {
            scene.warn(
                FileLoc::line(&obj_path, obj_line),
                format!(
                    "mtllib `{}` not found; using {} beside the OBJ file",
                    shorten(name),
                    mtl_path.display()
                ),
            );
        }
        load.check_include(&mtl_path).map_err(|m| {
            SceneError::new(
                FileLoc::line(&obj_path, obj_line),
                format!("mtllib `{}` {m}", shorten(name)),
            )
        })?;
        let data = super::read_text_file(&mtl_path)?;
        let mut reader = LineCounter {
            data: super::skip_bom(&data),
            pos: 0,
        };
        let (mats, _) = tobj::load_mtl_buf(&mut reader).map_err(|e| {
            SceneError::new(FileLoc::line(&mtl_path, reader.line()), format!("MTL: {e}"))
        })?;
        for m in mats {
            let v = |c: Option<[f64; 3]>| c.map(DVec3::from_array);
            let diffuse = v(m.diffuse).unwrap_or(DVec3::splat(0.8));
            let finite = [m.diffuse, m.ambient, m.emissive]
                .iter()
                .flatten()
                .all(|c| c.iter().all(|x| x.is_finite()));
            if !finite {
                return Err(SceneError::file(
                    &mtl_path,
                    format!(
                        "material `{}` has a colour that is not a finite number",
                        shorten(&m.name)
                    ),
                ));
            }
            if m.diffuse_texture.is_some() || m.ambient_texture.is_some() {
                scene.warn(
                    FileLoc::file(&mtl_path),
                    format!(
                        "material `{}`: textures are not supported yet; using its flat colour",
                        shorten(&m.name)
                    ),
                );
            }
            ids.insert(m.name.clone(), scene.materials.len() as u32);
            scene.materials.push(Material {
                name: m.name,
                emissive: v(m.emissive).unwrap_or(DVec3::ZERO),
                ambient: v(m.ambient).unwrap_or(diffuse),
                diffuse,
                specular: v(m.specular).unwrap_or(DVec3::ZERO),
                shininess: m.shininess.unwrap_or(0.0),
            });
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn indices_resolve_like_obj() {
        assert_eq!(resolve_index("1", 3), Ok(0));
        assert_eq!(resolve_index("-1", 3), Ok(2));
        assert!(resolve_index("0", 3).is_err());
        assert!(resolve_index("4", 3).is_err());
        assert!(resolve_index("-4", 3).is_err());
        assert!(resolve_index("x", 3).is_err());
        assert!(resolve_index("99999999999999999999", 3).is_err());
    }

    #[test]
    fn line_counter_places_the_failing_line() {
        let data = b"a\nb\nc\n";
        let mut r = LineCounter { data, pos: 0 };
        let mut s = String::new();
        r.read_line(&mut s).unwrap();
        r.read_line(&mut s).unwrap();
        assert_eq!(r.line(), 2);
    }
}
