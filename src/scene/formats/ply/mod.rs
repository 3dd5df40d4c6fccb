//! Stanford PLY meshes: ASCII, binary little-endian and binary big-endian, optionally gzipped.
//!
//! The reader is our own rather than `ply-rs-bw` (the maintained fork of `ply-rs`), because that
//! crate could not meet what pinhole promises about hostile input:
//!
//! - its binary errors carry an element index, not a byte offset, and its ASCII errors are
//!   multi-line `Debug` dumps; here every error names the file and the line (ASCII) or byte offset
//!   (binary) and says what is wrong in one sentence;
//! - a declared count it cannot satisfy is read until the file runs out (with capped
//!   preallocation); here a count that the bytes after the header cannot possibly hold is refused
//!   before anything is allocated, as [`super::tokens::Tokens::count`] does for `.ray`;
//! - its default element is a string-keyed map per vertex and per face, several hundred bytes
//!   each, which for the 871,414-triangle dragon costs more than the scene itself.
//!
//! The format is small enough that owning it is cheap: a text header, then per element a run of
//! fixed-size scalars and length-prefixed lists.
//!
//! What is read: the `vertex` element's `x y z` (any numeric type) and, when all three are
//! present, `nx ny nz` as vertex normals; the `face` element's `vertex_indices` (or
//! `vertex_index`) list of any integer type. Faces of more than three vertices are
//! fan-triangulated (v0 v1 v2, v0 v2 v3, ...), as the OBJ reader and most tools do, so triangle
//! indices match theirs; the triangles keep the file's order. Other elements and properties are
//! read past and named in a warning.
//!
//! ASCII data is read one element per line, as every writer we know and the format's own
//! description lay it out, so that a short or long line is caught on that line rather than
//! silently shifting every later value.
//!
//! Gzip (`.ply.gz`, or any PLY file that starts with the gzip magic) is inflated in memory first,
//! up to [`MAX_INFLATED_BYTES`]; lines and offsets then refer to the decompressed data, and the
//! messages say so.

use super::{Geometry, Kind, Load, Scene, Shape, ray::MAX_PRIMITIVES, tokens::shorten};
use crate::error::{FileLoc, Pos, SceneError};
use glam::DVec3;
use std::io::Read;
use std::path::Path;

mod ascii;
mod binary;
mod header;
mod input;

use ascii::Ascii;
use binary::Binary;
use header::{Element, Format, Scalar, Ty, header};
use input::Input;

/// The largest decompressed size accepted from a gzipped PLY file (4 GiB), a ceiling above
/// the bound the header's counts set: the full Stanford dragon inflates to about 30 MB.
pub const MAX_INFLATED_BYTES: u64 = 4 << 30;

/// The longest header inflated from a gzipped file (1 MiB, thousands of comment lines).
const MAX_GZ_HEADER: usize = 1 << 20;

/// How far past the last element the reader looks, to warn about what follows it (64 KiB).
const TRAILING_PEEK: usize = 64 << 10;

/// The two bytes every gzip stream starts with.
const GZIP_MAGIC: [u8; 2] = [0x1f, 0x8b];

/// Parse a PLY file's `bytes` (gzipped or not), read from `path`.
pub fn parse(path: &Path, bytes: &[u8]) -> Result<Scene, SceneError> {
    parse_with(path, bytes, &Load::new(path, &Default::default()))
}

/// [`parse`] within a [`Load`], whose GPU buffer limit bounds the face count.
///
/// Gzip is inflated as the reader goes, never further than the elements the header declares
/// need (and 64 KiB past them, to warn about what follows), several gzip members
/// (`cat a.gz b.gz`) being one stream.
pub fn parse_with(path: &Path, bytes: &[u8], load: &Load) -> Result<Scene, SceneError> {
    let gz = bytes.starts_with(&GZIP_MAGIC);
    let mut input = Input::new(bytes, gz);
    parse_ply(Ctx { path, gz }, &mut input, load)
}

/// The length of the header in `data`: through the newline after its `end_header` line.
fn header_end(data: &[u8]) -> Option<usize> {
    let mut start = 0;
    while let Some(i) = data[start..].iter().position(|&b| b == b'\n') {
        if data[start..start + i].trim_ascii() == b"end_header" {
            return Some(start + i + 1);
        }
        start += i + 1;
    }
    None
}

/// Where errors go: the file, and whether positions are inside inflated data.
#[derive(Clone, Copy)]
struct Ctx<'a> {
    path: &'a Path,
    gz: bool,
}

impl Ctx<'_> {
    fn err(&self, pos: Pos, message: impl Into<String>) -> SceneError {
        let mut message = message.into();
        if self.gz && pos != Pos::File {
            message.push_str(" (position in the decompressed data)");
        }
        SceneError::new(
            FileLoc {
                path: self.path.to_path_buf(),
                pos,
            },
            message,
        )
    }

    fn line(&self, line: usize, message: impl Into<String>) -> SceneError {
        self.err(Pos::Line(line), message)
    }

    fn loc(&self, pos: Pos) -> FileLoc {
        FileLoc {
            path: self.path.to_path_buf(),
            pos,
        }
    }
}

/// What the reader does with one property of an item.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Role {
    Position(usize),
    Normal(usize),
    Indices,
    /// A triangle strip's vertex indices, -1 restarting the strip.
    Strip,
    Ignore,
}

/// A cursor over the data section, ASCII or binary.
trait Data {
    /// Move to the next item (ASCII: its line).
    fn start_item(&mut self, e: &Element, i: u64) -> Result<(), SceneError>;
    /// One value of type `ty`, for property `prop` of item `i` of `e`.
    fn value(&mut self, ty: Scalar, e: &Element, i: u64, prop: &str) -> Result<f64, SceneError>;
    /// A list's length; lists cannot be longer than the data left could hold.
    fn list_len(
        &mut self,
        len: Scalar,
        item: Scalar,
        e: &Element,
        i: u64,
        prop: &str,
    ) -> Result<u64, SceneError>;
    /// The item is complete (ASCII: nothing may be left on its line).
    fn end_item(&mut self, e: &Element, i: u64) -> Result<(), SceneError>;
    /// Where the last value read starts.
    fn pos(&self) -> Pos;
    /// Something after the last element, for a warning.
    fn trailing(&mut self) -> Result<Option<(Pos, String)>, SceneError>;
}

fn item_name(e: &Element, i: u64) -> String {
    format!("{} {i}", shorten(&e.name))
}

fn parse_ply<'a>(ctx: Ctx<'a>, input: &mut Input<'a>, load: &Load) -> Result<Scene, SceneError> {
    let h = match input.plain() {
        Some(data) => header(ctx, data)?,
        None => {
            // Inflate the header alone first: the counts in it say how much data may follow.
            let mut want = 4096;
            loop {
                let got = input.upto(ctx, 0, want)?.len();
                let data = input.upto(ctx, 0, got)?;
                if let Some(end) = header_end(data) {
                    break header(ctx, &data[..end])?;
                }
                if got < want || want >= MAX_GZ_HEADER {
                    // The header does not end: `header` says so, on its last line.
                    break header(ctx, data)?;
                }
                want = (want * 4).min(MAX_GZ_HEADER);
            }
        }
    };
    let mut scene = Scene::empty(ctx.path);
    let available = input.bound_after(h.data_start);

    // Refuse counts the data cannot hold before allocating anything for them.
    let mut need = 0u64;
    for e in &h.elements {
        if e.count > 0 && e.props.is_empty() {
            return Err(ctx.line(
                e.line,
                format!(
                    "element `{}` declares {} items but no properties",
                    shorten(&e.name),
                    e.count
                ),
            ));
        }
        let min = if e.count == 0 {
            0
        } else {
            e.min_bytes(h.format)
        };
        need = need.saturating_add(e.count.saturating_mul(min));
        if need > available {
            let what = if ctx.gz {
                format!(
                    "the {available} bytes that the rest of the gzip data can inflate to at most"
                )
            } else {
                format!("the {available} bytes of data after the header")
            };
            return Err(ctx.line(
                e.line,
                format!(
                    "element `{}` declares {} items, more than {what} can hold (each takes at least {min} byte{})",
                    shorten(&e.name),
                    e.count,
                    if min == 1 { "" } else { "s" }
                ),
            ));
        }
    }

    let vertex = h
        .elements
        .iter()
        .position(|e| e.name == "vertex")
        .ok_or_else(|| ctx.line(h.lines, "the header declares no `vertex` element"))?;
    let face = h.elements.iter().position(|e| e.name == "face");
    let strips = h.elements.iter().position(|e| e.name == "tristrips");
    if face.is_none() && strips.is_none() {
        return Err(ctx.line(
            h.lines,
            "the header declares no `face` or `tristrips` element (point clouds are not supported)",
        ));
    }
    // Every face is at least one triangle: refuse what the GPU cannot hold before reading it.
    if let Some(f) = face {
        let e = &h.elements[f];
        load.check_gpu_fit(ctx.loc(Pos::Line(e.line)), "faces", Kind::Triangle, e.count)?;
    }
    let max_triangles = MAX_PRIMITIVES.min(
        (load.options.max_buffer_bytes / crate::gpu::pack::element_size(Kind::Triangle) as u64)
            as usize,
    );
    let roles = assign_roles(ctx, &h.elements, vertex, face, strips, &mut scene)?;
    let vertex_count = h.elements[vertex].count;
    if vertex_count > u32::MAX as u64 {
        return Err(ctx.line(
            h.elements[vertex].line,
            format!("{vertex_count} vertices are more than pinhole indexes (2^32)"),
        ));
    }
    let has_normals = roles[vertex].iter().any(|r| matches!(r, Role::Normal(_)));

    // Bounded by the check above for a plain file (each item takes at least one of its bytes);
    // gzip's bound is looser, so there the vectors grow with what is really read.
    let reserve = |n: u64| {
        if ctx.gz {
            n.min(1 << 16) as usize
        } else {
            n as usize
        }
    };
    let mut positions: Vec<DVec3> = Vec::with_capacity(reserve(vertex_count));
    let mut normals: Vec<DVec3> = Vec::with_capacity(if has_normals {
        reserve(vertex_count)
    } else {
        0
    });
    let mut triangles: Vec<[u32; 3]> =
        Vec::with_capacity(reserve(face.map_or(0, |f| h.elements[f].count)));

    let mut ascii;
    let mut binary;
    let cursor: &mut dyn Data = match h.format {
        Format::Ascii => {
            ascii = Ascii {
                ctx,
                input,
                pos: h.data_start,
                next_line: h.lines + 1,
                line: h.lines + 1,
                text: String::new(),
                word: 0,
            };
            &mut ascii
        }
        Format::Binary { big } => {
            binary = Binary {
                ctx,
                input,
                pos: h.data_start,
                big,
                last: h.data_start,
            };
            &mut binary
        }
    };

    let mut corners: Vec<i64> = Vec::new();
    let mut new: Vec<[u32; 3]> = Vec::new();
    for (ei, e) in h.elements.iter().enumerate() {
        let roles = &roles[ei];
        for i in 0..e.count {
            cursor.start_item(e, i)?;
            let mut p = [0.0f64; 3];
            let mut n = [0.0f64; 3];
            for (prop, role) in e.props.iter().zip(roles) {
                match (prop.ty, *role) {
                    (Ty::Scalar(s), Role::Position(k) | Role::Normal(k)) => {
                        let v = cursor.value(s, e, i, &prop.name)?;
                        if !v.is_finite() {
                            return Err(ctx.err(
                                cursor.pos(),
                                format!(
                                    "{}: `{}` is not a finite number ({v})",
                                    item_name(e, i),
                                    shorten(&prop.name)
                                ),
                            ));
                        }
                        if matches!(role, Role::Position(_)) {
                            p[k] = v;
                        } else {
                            n[k] = v;
                        }
                    }
                    (Ty::Scalar(s), _) => {
                        cursor.value(s, e, i, &prop.name)?;
                    }
                    (Ty::List { len, item }, role @ (Role::Indices | Role::Strip)) => {
                        let strip = role == Role::Strip;
                        let count = cursor.list_len(len, item, e, i, &prop.name)?;
                        // A face or strip of n corners is at most n - 2 triangles.
                        if triangles.len() as u64 + count.saturating_sub(2) > max_triangles as u64 {
                            load.check_gpu_fit(
                                ctx.loc(cursor.pos()),
                                "triangles",
                                Kind::Triangle,
                                triangles.len() as u64 + count.saturating_sub(2),
                            )?;
                            return Err(ctx.err(
                                cursor.pos(),
                                format!("more than {MAX_PRIMITIVES} triangles"),
                            ));
                        }
                        corners.clear();
                        for _ in 0..count {
                            let v = cursor.value(item, e, i, &prop.name)?;
                            let restart = strip && v == -1.0;
                            if !restart && (v < 0.0 || v >= vertex_count as f64) {
                                return Err(ctx.err(
                                    cursor.pos(),
                                    format!(
                                        "{}: vertex index {v} is out of range (the file declares {vertex_count} vertices{})",
                                        item_name(e, i),
                                        if strip { "; -1 restarts a strip" } else { "" }
                                    ),
                                ));
                            }
                            corners.push(v as i64);
                        }
                        new.clear();
                        if strip {
                            // Each run between -1s is a strip: triangle k is (v_k, v_k+1,
                            // v_k+2), every second one reversed so that all face one way.
                            for run in corners.split(|&c| c == -1) {
                                for k in 0..run.len().saturating_sub(2) {
                                    let t = [run[k], run[k + 1], run[k + 2]].map(|c| c as u32);
                                    new.push(if k % 2 == 0 { t } else { [t[1], t[0], t[2]] });
                                }
                            }
                        } else {
                            if corners.len() < 3 {
                                return Err(ctx.err(
                                    cursor.pos(),
                                    format!(
                                        "{} has {} vertices; a face needs at least 3",
                                        item_name(e, i),
                                        corners.len()
                                    ),
                                ));
                            }
                            for k in 1..corners.len() - 1 {
                                new.push(
                                    [corners[0], corners[k], corners[k + 1]].map(|c| c as u32),
                                );
                            }
                        }
                        for &t in &new {
                            // Vertices come first in every file we know; where they do not, the
                            // triangles are checked once the vertices are read, below.
                            if ei > vertex
                                && super::is_degenerate_polygon(&t.map(|c| positions[c as usize]))
                            {
                                let pos = cursor.pos();
                                scene.drop_degenerate(|| (ctx.loc(pos), item_name(e, i)));
                            } else {
                                triangles.push(t);
                            }
                        }
                    }
                    (Ty::List { len, item }, _) => {
                        let count = cursor.list_len(len, item, e, i, &prop.name)?;
                        for _ in 0..count {
                            cursor.value(item, e, i, &prop.name)?;
                        }
                    }
                }
            }
            cursor.end_item(e, i)?;
            if ei == vertex {
                positions.push(DVec3::from_array(p));
                if has_normals {
                    normals.push(DVec3::from_array(n).normalize_or_zero());
                }
            }
        }
    }
    if let Some((pos, msg)) = cursor.trailing()? {
        scene.warn(ctx.loc(pos), msg);
    }
    let mesh_line = face.or(strips).map_or(h.lines, |f| h.elements[f].line);
    if triangles.is_empty() && scene.dropped_degenerate() == 0 {
        return Err(ctx.line(mesh_line, "the file has no faces to render"));
    }

    scene.shapes.reserve_exact(triangles.len());
    for (k, t) in triangles.iter().enumerate() {
        let p = t.map(|i| positions[i as usize]);
        let n = if has_normals {
            let ns = t.map(|i| normals[i as usize]);
            (!ns.contains(&DVec3::ZERO)).then_some(ns)
        } else {
            None
        };
        // Only triangles read before the vertices are left to check here.
        scene.push_shape(
            Shape {
                geometry: Geometry::Triangle { p, n },
                material: 0,
                source: None,
            },
            || {
                (
                    ctx.loc(Pos::Line(mesh_line)),
                    format!("triangle {k} of the mesh"),
                )
            },
        );
    }
    Ok(scene)
}

/// Decide what each property of each element is for, and warn about what will be ignored.
fn assign_roles(
    ctx: Ctx,
    elements: &[Element],
    vertex: usize,
    face: Option<usize>,
    strips: Option<usize>,
    scene: &mut Scene,
) -> Result<Vec<Vec<Role>>, SceneError> {
    let mut roles: Vec<Vec<Role>> = elements
        .iter()
        .map(|e| vec![Role::Ignore; e.props.len()])
        .collect();

    let v = &elements[vertex];
    let scalar = |e: &Element, name: &str| -> Result<Option<usize>, SceneError> {
        match e.prop(name) {
            Some(k) if matches!(e.props[k].ty, Ty::List { .. }) => Err(ctx.line(
                e.line,
                format!(
                    "property `{name}` of element `{}` is a list; expected a number",
                    shorten(&e.name)
                ),
            )),
            other => Ok(other),
        }
    };
    for (k, axis) in ["x", "y", "z"].iter().enumerate() {
        let Some(at) = scalar(v, axis)? else {
            return Err(ctx.line(v.line, format!("element `vertex` has no property `{axis}`")));
        };
        roles[vertex][at] = Role::Position(k);
    }
    let normal: Vec<Option<usize>> = ["nx", "ny", "nz"]
        .iter()
        .map(|a| scalar(v, a))
        .collect::<Result<_, _>>()?;
    match normal[..] {
        [Some(a), Some(b), Some(c)] => {
            roles[vertex][a] = Role::Normal(0);
            roles[vertex][b] = Role::Normal(1);
            roles[vertex][c] = Role::Normal(2);
        }
        [None, None, None] => {}
        _ => scene.warn(
            ctx.loc(Pos::Line(v.line)),
            "element `vertex` has only some of `nx ny nz`; vertex normals are ignored",
        ),
    }

    for (mesh, role) in [(face, Role::Indices), (strips, Role::Strip)] {
        let Some(mesh) = mesh else { continue };
        let f = &elements[mesh];
        let Some(at) = f.prop("vertex_indices").or_else(|| f.prop("vertex_index")) else {
            return Err(ctx.line(
                f.line,
                format!("element `{}` has no `vertex_indices` list", f.name),
            ));
        };
        match f.props[at].ty {
            Ty::List { item, .. } if item.is_int() => roles[mesh][at] = role,
            Ty::List { item, .. } => {
                return Err(ctx.line(
                    f.line,
                    format!(
                        "{} property `{}` holds {}, not integers",
                        f.name,
                        shorten(&f.props[at].name),
                        item.name()
                    ),
                ));
            }
            Ty::Scalar(_) => {
                return Err(ctx.line(
                    f.line,
                    format!(
                        "{} property `{}` is not a list",
                        f.name,
                        shorten(&f.props[at].name)
                    ),
                ));
            }
        }
    }

    for (ei, e) in elements.iter().enumerate() {
        if ei != vertex && Some(ei) != face && Some(ei) != strips {
            if e.count > 0 {
                scene.warn(
                    ctx.loc(Pos::Line(e.line)),
                    format!(
                        "element `{}` ({} items) is not used",
                        shorten(&e.name),
                        e.count
                    ),
                );
            }
            continue;
        }
        let ignored: Vec<String> = e
            .props
            .iter()
            .zip(&roles[ei])
            .filter(|(_, r)| **r == Role::Ignore)
            .map(|(p, _)| format!("`{}`", shorten(&p.name)))
            .collect();
        if !ignored.is_empty() {
            scene.warn(
                ctx.loc(Pos::Line(e.line)),
                format!(
                    "element `{}`: propert{} {} {} ignored",
                    shorten(&e.name),
                    if ignored.len() == 1 { "y" } else { "ies" },
                    ignored.join(", "),
                    if ignored.len() == 1 { "is" } else { "are" },
                ),
            );
        }
    }
    Ok(roles)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse_str(text: &str) -> Result<Scene, String> {
        parse(Path::new("t.ply"), text.as_bytes()).map_err(|e| e.to_string())
    }

    const QUAD: &str = "ply\nformat ascii 1.0\nelement vertex 4\nproperty float x\nproperty float y\nproperty float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n0 0 0\n1 0 0\n1 1 0\n0 1 0\n4 0 1 2 3\n";

    #[test]
    fn quads_are_fan_split() {
        let s = parse_str(QUAD).unwrap();
        assert_eq!(s.shapes.len(), 2);
        let Geometry::Triangle { p, n } = &s.shapes[1].geometry else {
            panic!()
        };
        assert_eq!(p[0], DVec3::ZERO);
        assert_eq!(p[2], DVec3::new(0.0, 1.0, 0.0));
        assert!(n.is_none());
    }

    #[test]
    fn tristrips_alternate_and_restart() {
        let text = QUAD
            .replace("element face 1", "element tristrips 1")
            .replace("list uchar int", "list int int")
            .replace("4 0 1 2 3\n", "8 0 1 3 2 -1 3 2 0\n");
        let s = parse_str(&text).unwrap();
        let tris: Vec<[DVec3; 3]> = s
            .shapes
            .iter()
            .map(|sh| match sh.geometry {
                Geometry::Triangle { p, .. } => p,
                _ => panic!(),
            })
            .collect();
        let v = [DVec3::ZERO, DVec3::X, DVec3::new(1.0, 1.0, 0.0), DVec3::Y];
        // (0 1 3), then (1 3 2) with its first two swapped, (3 1 2); after the restart, (3 2 0).
        assert_eq!(
            tris,
            vec![[v[0], v[1], v[3]], [v[3], v[1], v[2]], [v[3], v[2], v[0]]]
        );
        // The strip's second triangle faces the same way as the first.
        let n = |t: &[DVec3; 3]| (t[1] - t[0]).cross(t[2] - t[0]).z;
        assert!(n(&tris[0]) > 0.0 && n(&tris[1]) > 0.0);
    }

    #[test]
    fn counts_are_bounded_by_the_data() {
        let text = QUAD.replace("element vertex 4", "element vertex 4000000000");
        let e = parse_str(&text).unwrap_err();
        assert!(e.contains("t.ply:3") && e.contains("more than the"), "{e}");
    }

    #[test]
    fn scalar_decoding_respects_byte_order() {
        assert_eq!(Scalar::U16.decode(&[1, 2], false), 513.0);
        assert_eq!(Scalar::U16.decode(&[1, 2], true), 258.0);
        assert_eq!(Scalar::I8.decode(&[0xff], true), -1.0);
        assert_eq!(Scalar::F32.decode(&1.5f32.to_be_bytes(), true), 1.5);
    }
}
