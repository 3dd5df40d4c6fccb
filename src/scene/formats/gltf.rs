//! glTF 2.0 scenes: `.gltf` (JSON, with external `.bin` files or base64 data URIs) and `.glb`.
//!
//! The `gltf` crate parses and validates the JSON (every index it holds is checked against the
//! arrays it points into). Around it pinhole does what it needs to be safe on hostile files,
//! where the crate's own loaders are not: the GLB container is split here (the crate subtracts
//! the header size from the declared length unchecked, which panics on a short length), buffers
//! are loaded here (its importer `unwrap`s the percent-decoding of a URI and reads any path it is
//! given, a device file included), and accessors are read here with every offset, stride and
//! count checked against the bytes really present, so that a declared count can never drive an
//! allocation the file does not back. Before the crate validates, the primitives' attribute
//! indices are checked here too: gltf-json 1.4.1's POSITION check indexes `accessors` with them
//! unchecked (a panic that the bad-input corpus found).
//!
//! Accessors must be plain: sparse accessors and accessors without a buffer view are refused
//! with a message. POSITION accessors without the `min`/`max` that glTF requires are accepted
//! with a warning (pinhole computes its own bounds, and exporters leave them out often enough).
//!
//! What is read: triangle primitives (other modes are skipped with a warning naming the mesh)
//! with `POSITION`, `NORMAL` when present, and indices of any width; the node hierarchy of the
//! default scene, world = parent × local for matrices and translation-rotation-scale alike; base
//! colour factors as diffuse (ambient = diffuse) and emissive factors; and the first camera met
//! in that hierarchy (its `yfov` is the full vertical angle, as in `.ray`; the aspect ratio
//! follows the image). An orthographic camera is reported and the view framed automatically.
//! Textures, skins, animations, morph targets, lights and extensions are named in warnings.
//!
//! Errors name the file and, where there is one, a line (JSON syntax in a `.gltf`), a byte
//! offset (the GLB container, or a value inside a `.glb` or external `.bin`), or the JSON path
//! of the object at fault (`meshes[0].primitives[1]`), which is what the crate's validation
//! gives.

use super::tokens::shorten;
use super::{Camera, FovSpan, Geometry, Kind, Load, Material, Scene, Shape, ray::MAX_PRIMITIVES};
use crate::error::{FileLoc, SceneError};
use glam::{DAffine3, DMat4, DQuat, DVec3, DVec4};
use gltf::accessor::{DataType, Dimensions};
use gltf::mesh::Mode;
use std::borrow::Cow;
use std::io::Read;
use std::path::{Path, PathBuf};

/// How many triangles a file may expand to per byte of input (JSON and buffers together).
///
/// Node instancing multiplies a mesh without costing bytes; pinhole flattens instances, so a
/// small file could otherwise ask for more triangles than memory holds (each costs about 160
/// bytes in the scene). Real files instance far less: a 100,000-triangle tree placed 100 times
/// is about 4 triangles per byte. [`MAX_PRIMITIVES`] bounds large files as for `.ray`.
pub const TRIANGLES_PER_INPUT_BYTE: usize = 16;

/// Required extensions that change geometry: a file that needs them cannot be read correctly.
const GEOMETRY_EXTENSIONS: [&str; 4] = [
    "KHR_draco_mesh_compression",
    "KHR_mesh_quantization",
    "EXT_meshopt_compression",
    "EXT_mesh_gpu_instancing",
];

const GLB_MAGIC: &[u8; 4] = b"glTF";
const CHUNK_JSON: u32 = 0x4E4F_534A;
const CHUNK_BIN: u32 = 0x004E_4942;

/// Parse a glTF or GLB file's `bytes`, read from `path` (external buffers resolve beside it).
pub fn parse(path: &Path, bytes: &[u8]) -> Result<Scene, SceneError> {
    parse_with(path, bytes, &Load::new(path, &Default::default()))
}

/// [`parse`] within a [`Load`]: its include rule for buffer URIs and its GPU buffer limit.
pub fn parse_with(path: &Path, bytes: &[u8], load: &Load) -> Result<Scene, SceneError> {
    let mut scene = Scene::empty(path);
    let (json, json_at, bin) = if bytes.starts_with(GLB_MAGIC) {
        let glb = split_glb(path, bytes, &mut scene)?;
        (glb.json, Some(glb.json_at), glb.bin)
    } else {
        (bytes, None, None)
    };
    let doc = document(path, json, json_at, &mut scene)?;
    let buffers = load_buffers(path, &doc, bin, load, json, json_at)?;
    let input_bytes = json.len() + buffers.iter().map(|b| b.data.len()).sum::<usize>();
    let budget = MAX_PRIMITIVES.min(input_bytes.saturating_mul(TRIANGLES_PER_INPUT_BYTE));
    Reader {
        path,
        doc: &doc,
        buffers: &buffers,
        scene: &mut scene,
        budget,
        default_material: None,
        load,
    }
    .run()?;
    Ok(scene)
}

struct Glb<'a> {
    json: &'a [u8],
    /// File offset of the JSON chunk's first byte.
    json_at: u64,
    bin: Option<Bin<'a>>,
}

/// The GLB binary chunk and where it starts in the file.
struct Bin<'a> {
    data: &'a [u8],
    at: u64,
}

/// Split a GLB file into its JSON and BIN chunks, checking every length against the file.
fn split_glb<'a>(path: &Path, bytes: &'a [u8], scene: &mut Scene) -> Result<Glb<'a>, SceneError> {
    let err = |at: usize, msg: String| SceneError::new(FileLoc::byte(path, at as u64), msg);
    let u32_at = |at: usize| -> Option<u32> {
        let b = bytes.get(at..at.checked_add(4)?)?;
        Some(u32::from_le_bytes(b.try_into().ok()?))
    };
    let (Some(version), Some(length)) = (u32_at(4), u32_at(8)) else {
        return Err(err(
            bytes.len(),
            format!(
                "the GLB header is truncated: {} of its 12 bytes",
                bytes.len()
            ),
        ));
    };
    if version != 2 {
        return Err(err(
            4,
            format!("GLB container version {version}; pinhole reads glTF 2.0"),
        ));
    }
    let length = length as usize;
    if length > bytes.len() {
        return Err(err(
            8,
            format!(
                "the GLB header declares {length} bytes but the file has {} (is it truncated?)",
                bytes.len()
            ),
        ));
    }
    if length < 12 {
        return Err(err(
            8,
            format!("the GLB header declares {length} bytes, less than the header itself"),
        ));
    }
    if length < bytes.len() {
        scene.warn(
            FileLoc::byte(path, length as u64),
            format!(
                "{} byte(s) after the length the GLB header declares are ignored",
                bytes.len() - length
            ),
        );
    }
    let mut at = 12usize;
    let mut json: Option<(usize, usize)> = None;
    let mut bin: Option<(usize, usize)> = None;
    while at < length {
        let (Some(chunk_len), Some(kind)) = (u32_at(at), u32_at(at + 4)) else {
            return Err(err(at, "a GLB chunk header is truncated".into()));
        };
        let start = at + 8;
        let Some(end) = start
            .checked_add(chunk_len as usize)
            .filter(|&e| e <= length)
        else {
            return Err(err(
                at,
                format!(
                    "a GLB chunk declares {chunk_len} bytes but only {} are left (is the file truncated?)",
                    length.saturating_sub(start)
                ),
            ));
        };
        match (kind, json.is_some()) {
            (CHUNK_JSON, false) => json = Some((start, end)),
            (_, false) => {
                return Err(err(
                    at + 4,
                    format!("the first GLB chunk must be JSON, not type {kind:#010x}"),
                ));
            }
            (CHUNK_JSON, true) => return Err(err(at + 4, "a second JSON chunk".into())),
            (CHUNK_BIN, true) if bin.is_none() => bin = Some((start, end)),
            (CHUNK_BIN, true) => return Err(err(at + 4, "a second BIN chunk".into())),
            (_, true) => scene.warn(
                FileLoc::byte(path, (at + 4) as u64),
                format!("GLB chunk of unknown type {kind:#010x} ignored"),
            ),
        }
        at = end;
    }
    let Some((js, je)) = json else {
        return Err(err(12, "the GLB file has no JSON chunk".into()));
    };
    Ok(Glb {
        json: &bytes[js..je],
        json_at: js as u64,
        bin: bin.map(|(s, e)| Bin {
            data: &bytes[s..e],
            at: s as u64,
        }),
    })
}

/// Parse and validate the JSON.
fn document(
    path: &Path,
    json: &[u8],
    json_at: Option<u64>,
    scene: &mut Scene,
) -> Result<gltf::Document, SceneError> {
    if json.trim_ascii().is_empty() {
        return Err(SceneError::file(
            path,
            if json_at.is_some() {
                "the GLB JSON chunk is empty"
            } else {
                "the file is empty"
            },
        ));
    }
    let mut root =
        gltf::json::Root::from_slice(json).map_err(|e| json_error(path, json, json_at, &e))?;

    // The crate refuses every required extension it was not built with; pinhole can do without
    // those that only change materials and textures, which it approximates anyway.
    for ext in &root.extensions_required {
        if GEOMETRY_EXTENSIONS.contains(&ext.as_str()) {
            return Err(SceneError::file(
                path,
                format!(
                    "the file requires extension `{}`, which pinhole does not support",
                    shorten(ext)
                ),
            ));
        }
    }
    root.extensions_required.clear();
    for ext in &root.extensions_used {
        scene.warn(
            FileLoc::file(path),
            format!("extension `{}` is not supported; ignored", shorten(ext)),
        );
    }

    // gltf-json's POSITION check indexes `accessors` before its own bounds check has reported
    // anything (a panic on a bad index), so every attribute index is checked here first.
    for (mi, mesh) in root.meshes.iter().enumerate() {
        for (pi, prim) in mesh.primitives.iter().enumerate() {
            let targets = prim
                .targets
                .iter()
                .flatten()
                .flat_map(|t| [t.positions, t.normals, t.tangents].into_iter().flatten());
            for index in prim.attributes.values().copied().chain(targets) {
                if index.value() >= root.accessors.len() {
                    return Err(SceneError::file(
                        path,
                        format!(
                            "invalid glTF: meshes[{mi}].primitives[{pi}]: attribute accessor {} is out of bounds (the file has {} accessors)",
                            index.value(),
                            root.accessors.len()
                        ),
                    ));
                }
            }
        }
    }

    use gltf::json::validation::Validate;
    let mut errors = Vec::new();
    root.validate(&root, gltf::json::Path::new, &mut |p, e| {
        errors.push((p(), e))
    });
    // glTF requires POSITION accessors to state their bounds; pinhole computes its own, and
    // exporters that leave them out are common enough not to refuse their files.
    let before = errors.len();
    errors.retain(|(p, _)| {
        let s = p.as_str();
        !(s.contains(".attributes[\"POSITION\"].") && (s.ends_with(".min") || s.ends_with(".max")))
    });
    if errors.len() < before {
        scene.warn(
            FileLoc::file(path),
            "a POSITION accessor lacks the min/max bounds glTF requires; pinhole does not need them",
        );
    }
    if !errors.is_empty() {
        let mut list: Vec<String> = errors
            .iter()
            .take(3)
            .map(|(p, e)| format!("{}: {}", clip(p.as_str()), e.to_string().to_lowercase()))
            .collect();
        if errors.len() > 3 {
            list.push(format!("and {} more", errors.len() - 3));
        }
        return Err(SceneError::file(
            path,
            format!("invalid glTF: {}", list.join("; ")),
        ));
    }
    Ok(gltf::Document::from_json_without_validation(root))
}

/// A JSON path for a message: whole unless a file made it absurdly long (keys are the file's).
fn clip(s: &str) -> String {
    const MAX: usize = 200;
    match s.char_indices().nth(MAX) {
        Some((i, _)) => format!("{}...", &s[..i]),
        None => s.to_string(),
    }
}

/// A JSON syntax or shape error, placed on its line (`.gltf`) or byte (`.glb`).
fn json_error(path: &Path, json: &[u8], json_at: Option<u64>, e: &serde_json::Error) -> SceneError {
    let full = e.to_string();
    // serde_json appends " at line L column C"; the location goes into the FileLoc instead.
    let message = match full.rfind(" at line ") {
        Some(i) => &full[..i],
        None => &full,
    };
    let what = if e.is_eof() {
        format!("the JSON ends early (is the file truncated?): {message}")
    } else {
        format!("JSON: {message}")
    };
    let (line, column) = (e.line(), e.column());
    match json_at {
        None if line > 0 => SceneError::new(
            FileLoc::line(path, line),
            format!("{what} (column {column})"),
        ),
        None => SceneError::file(path, what),
        Some(at) => {
            // The byte where line `line`, column `column` of the chunk is.
            let line_start = json
                .split_inclusive(|&b| b == b'\n')
                .take(line.saturating_sub(1))
                .map(<[u8]>::len)
                .sum::<usize>();
            let offset = (line_start + column.saturating_sub(1)).min(json.len());
            SceneError::new(FileLoc::byte(path, at + offset as u64), what)
        }
    }
}

/// One buffer's bytes and where they came from, for error locations.
struct Buffer<'a> {
    data: Cow<'a, [u8]>,
    origin: Origin,
}

enum Origin {
    /// In a file, from this offset (the GLB BIN chunk, or an external `.bin` at 0).
    File { path: PathBuf, at: u64 },
    /// Decoded from a data URI.
    DataUri,
}

/// Where `uri` is written in the JSON: its line in a `.gltf`, its byte in a `.glb` (whose JSON
/// chunk starts at `json_at`), or the file as a whole if it cannot be found as written.
fn uri_loc(path: &Path, json: &[u8], json_at: Option<u64>, uri: &str) -> FileLoc {
    let quoted = format!("\"{uri}\"");
    let Some(at) = json
        .windows(quoted.len().max(1))
        .position(|w| w == quoted.as_bytes())
    else {
        return FileLoc::file(path);
    };
    match json_at {
        Some(base) => FileLoc::byte(path, base + at as u64),
        None => FileLoc::line(path, json[..at].iter().filter(|&&b| b == b'\n').count() + 1),
    }
}

fn load_buffers<'a>(
    path: &Path,
    doc: &gltf::Document,
    bin: Option<Bin<'a>>,
    load: &Load,
    json: &[u8],
    json_at: Option<u64>,
) -> Result<Vec<Buffer<'a>>, SceneError> {
    let dir = path.parent().unwrap_or(Path::new(""));
    let mut out = Vec::new();
    for b in doc.buffers() {
        let i = b.index();
        let declared = b.length() as u64;
        let err = |msg: String| SceneError::file(path, format!("buffers[{i}]: {msg}"));
        let mut buffer = match b.source() {
            gltf::buffer::Source::Bin => {
                let Some(bin) = bin.as_ref().filter(|_| i == 0) else {
                    return Err(err(if i == 0 {
                        "has no uri and the file has no GLB binary chunk".into()
                    } else {
                        "has no uri (only buffer 0 may use the GLB binary chunk)".into()
                    }));
                };
                Buffer {
                    data: Cow::Borrowed(bin.data),
                    origin: Origin::File {
                        path: path.to_path_buf(),
                        at: bin.at,
                    },
                }
            }
            gltf::buffer::Source::Uri(uri) => {
                if let Some(rest) = uri.strip_prefix("data:") {
                    Buffer {
                        data: Cow::Owned(decode_data_uri(rest).map_err(err)?),
                        origin: Origin::DataUri,
                    }
                } else if !uri.starts_with("file:")
                    && uri
                        .split(['/', '?', '#'])
                        .next()
                        .is_some_and(|s| s.contains(':'))
                {
                    return Err(err(format!(
                        "URI `{}` has a scheme; pinhole reads relative paths and data URIs only",
                        shorten(uri)
                    )));
                } else {
                    // `file:///abs/path` and `file:rel` (RFC 8089) are local paths too; they
                    // follow the same include rule as relative ones.
                    let local = match uri.strip_prefix("file:") {
                        None => uri,
                        Some(rest) => match rest.strip_prefix("//") {
                            None => rest,
                            Some(r) if r.starts_with('/') => r,
                            Some(r) => r
                                .strip_prefix("localhost")
                                .filter(|r| r.starts_with('/'))
                                .ok_or_else(|| {
                                err(format!(
                                    "URI `{}` names another host; pinhole reads local files only",
                                    shorten(uri)
                                ))
                            })?,
                        },
                    };
                    let rel = percent_encoding::percent_decode_str(local)
                        .decode_utf8()
                        .map_err(|_| {
                            err(format!("URI `{}` does not decode to UTF-8", shorten(uri)))
                        })?;
                    let file = dir.join(&*rel);
                    if file.exists() {
                        load.check_include(&file).map_err(|m| {
                            SceneError::new(
                                uri_loc(path, json, json_at, uri),
                                format!("buffers[{i}]: URI `{}` {m}", shorten(uri)),
                            )
                        })?;
                    }
                    let data = read_limited(&file, declared).map_err(|m| {
                        err(format!("`{}` ({}): {m}", shorten(&rel), file.display()))
                    })?;
                    Buffer {
                        data: Cow::Owned(data),
                        origin: Origin::File { path: file, at: 0 },
                    }
                }
            }
        };
        if (buffer.data.len() as u64) < declared {
            return Err(err(format!(
                "declares byteLength {declared} but holds only {} bytes (is it truncated?)",
                buffer.data.len()
            )));
        }
        // GLB chunks are padded to 4 bytes; what lies past byteLength is not the buffer's.
        if let Cow::Borrowed(d) = &mut buffer.data {
            *d = &d[..declared as usize];
        } else if let Cow::Owned(d) = &mut buffer.data {
            d.truncate(declared as usize);
        }
        out.push(buffer);
    }
    Ok(out)
}

/// The payload of a `data:` URI (after the scheme), which glTF writes as base64.
fn decode_data_uri(rest: &str) -> Result<Vec<u8>, String> {
    use base64::Engine;
    let Some((header, payload)) = rest.split_once(',') else {
        return Err("the data URI has no `,`".into());
    };
    if !header.ends_with(";base64") {
        return Err("the data URI is not base64".into());
    }
    let engine = base64::engine::GeneralPurpose::new(
        &base64::alphabet::STANDARD,
        base64::engine::GeneralPurposeConfig::new()
            .with_decode_padding_mode(base64::engine::DecodePaddingMode::Indifferent),
    );
    engine
        .decode(payload)
        .map_err(|e| format!("the data URI is not valid base64: {e}"))
}

/// Read at most `limit` bytes of a regular file (never a device or a FIFO, which may not end).
fn read_limited(file: &Path, limit: u64) -> Result<Vec<u8>, String> {
    let meta = std::fs::metadata(file).map_err(|e| e.to_string())?;
    if !meta.is_file() {
        return Err("not a regular file".into());
    }
    let f = std::fs::File::open(file).map_err(|e| e.to_string())?;
    let mut data = Vec::new();
    f.take(limit)
        .read_to_end(&mut data)
        .map_err(|e| e.to_string())?;
    Ok(data)
}

/// An accessor whose bytes have been checked to lie inside its buffer.
struct Elements<'b> {
    bytes: &'b [u8],
    /// Offset of element 0 in `bytes`.
    start: usize,
    /// Offset of `bytes` (the buffer view) in its buffer.
    view_at: usize,
    stride: usize,
    count: usize,
    component: DataType,
    origin: &'b Origin,
}

impl Elements<'_> {
    /// The bytes of element `i` (`i < count`, checked on construction).
    fn get(&self, i: usize, len: usize) -> &[u8] {
        let s = self.start + i * self.stride;
        &self.bytes[s..s + len]
    }

    /// Where element `i` lies, for messages.
    fn loc(&self, path: &Path, i: usize) -> (FileLoc, String) {
        let in_buffer = self.view_at + self.start + i * self.stride;
        match self.origin {
            Origin::File { path, at } => {
                (FileLoc::byte(path, at + in_buffer as u64), String::new())
            }
            Origin::DataUri => (
                FileLoc::file(path),
                format!(" (byte {in_buffer} of a data URI buffer)"),
            ),
        }
    }
}

struct Reader<'d, 'b, 's> {
    path: &'d Path,
    doc: &'d gltf::Document,
    buffers: &'b [Buffer<'b>],
    scene: &'s mut Scene,
    /// How many more triangles the scene may grow by.
    budget: usize,
    default_material: Option<u32>,
    load: &'d Load,
}

impl<'b> Reader<'_, 'b, '_> {
    fn err(&self, msg: String) -> SceneError {
        SceneError::file(self.path, msg)
    }

    fn warn(&mut self, msg: String) {
        self.scene.warn(FileLoc::file(self.path), msg);
    }

    fn run(mut self) -> Result<(), SceneError> {
        self.materials()?;
        let doc = self.doc;
        if doc.animations().len() > 0 {
            self.warn(format!(
                "{} animation(s) ignored: the scene is shown as posed in the file",
                doc.animations().len()
            ));
        }
        if doc.skins().len() > 0 {
            self.warn(format!(
                "{} skin(s) ignored: skinned meshes are shown unskinned",
                doc.skins().len()
            ));
        }

        let roots: Vec<gltf::Node> = match doc.default_scene().or_else(|| doc.scenes().next()) {
            Some(s) => s.nodes().collect(),
            None => {
                let mut is_child = vec![false; doc.nodes().len()];
                for n in doc.nodes() {
                    for c in n.children() {
                        is_child[c.index()] = true;
                    }
                }
                let roots: Vec<gltf::Node> = doc.nodes().filter(|n| !is_child[n.index()]).collect();
                if !roots.is_empty() {
                    self.warn("the file defines no scene; showing every root node".into());
                }
                roots
            }
        };

        // Local-space triangles of each mesh, built on first use and shared by its instances.
        let mut meshes: Vec<Option<Vec<Shape>>> = vec![None; doc.meshes().len()];
        let mut visited = vec![false; doc.nodes().len()];
        let mut camera_found = false;
        // Depth first in file order, without recursion: a deep hierarchy cannot exhaust the stack.
        let mut stack: Vec<(gltf::Node, DMat4)> = roots
            .into_iter()
            .rev()
            .map(|n| (n, DMat4::IDENTITY))
            .collect();
        while let Some((node, parent)) = stack.pop() {
            let ni = node.index();
            if std::mem::replace(&mut visited[ni], true) {
                return Err(self.err(format!(
                    "nodes[{ni}] is reached twice: the node hierarchy must be a tree (a node has two parents, or the children form a cycle)"
                )));
            }
            let world = parent * self.local_matrix(&node)?;
            if let Some(cam) = node.camera() {
                if camera_found {
                    // Only the first camera is used; later ones are silent by design (glTF files
                    // often carry several views).
                } else {
                    camera_found = true;
                    self.camera(&cam, ni, &world)?;
                }
            }
            if let Some(mesh) = node.mesh() {
                let mi = mesh.index();
                if meshes[mi].is_none() {
                    meshes[mi] = Some(self.mesh(&mesh)?);
                }
                let local = meshes[mi].as_deref().unwrap_or_default();
                self.place(local, &world, ni, &mesh)?;
            }
            let first = stack.len();
            stack.extend(node.children().map(|c| (c, world)));
            // Popped last-in first-out: reversed, the first child is visited first.
            stack[first..].reverse();
        }
        if !camera_found && doc.cameras().len() > 0 {
            self.warn(format!(
                "{} camera(s) defined but none is placed by a node of the scene; the view is framed automatically",
                doc.cameras().len()
            ));
        }
        Ok(())
    }

    fn materials(&mut self) -> Result<(), SceneError> {
        for m in self.doc.materials() {
            let i = m.index().unwrap_or(0);
            let name = m
                .name()
                .map_or_else(|| format!("material {i}"), str::to_string);
            let pbr = m.pbr_metallic_roughness();
            let base = pbr.base_color_factor();
            let emissive = m.emissive_factor();
            if !base.iter().chain(&emissive).all(|c| c.is_finite()) {
                return Err(self.err(format!(
                    "materials[{i}] (`{}`) has a colour factor that is not a finite number",
                    shorten(&name)
                )));
            }
            if pbr.base_color_texture().is_some() {
                self.warn(format!(
                    "materials[{i}] (`{}`): textures are not supported; using its base colour factor",
                    shorten(&name)
                ));
            }
            let diffuse = DVec3::new(base[0] as f64, base[1] as f64, base[2] as f64);
            self.scene.materials.push(Material {
                name,
                emissive: DVec3::from_array(emissive.map(f64::from)),
                ambient: diffuse,
                diffuse,
                ..Material::default()
            });
        }
        Ok(())
    }

    /// glTF's default material (base colour factor 1), added the first time a primitive needs it.
    fn default_material(&mut self) -> u32 {
        *self.default_material.get_or_insert_with(|| {
            self.scene.materials.push(Material {
                name: "glTF default".into(),
                emissive: DVec3::ZERO,
                ambient: DVec3::ONE,
                diffuse: DVec3::ONE,
                ..Material::default()
            });
            self.scene.materials.len() as u32 - 1
        })
    }

    fn local_matrix(&self, node: &gltf::Node) -> Result<DMat4, SceneError> {
        let ni = node.index();
        let m = match node.transform() {
            gltf::scene::Transform::Matrix { matrix } => {
                DMat4::from_cols_array_2d(&matrix.map(|c| c.map(f64::from)))
            }
            gltf::scene::Transform::Decomposed {
                translation,
                rotation,
                scale,
            } => {
                let q = DQuat::from_array(rotation.map(f64::from));
                let len = q.length();
                if !(len.is_finite() && len > 0.0) {
                    return Err(self.err(format!(
                        "nodes[{ni}] has a rotation quaternion of length {len}"
                    )));
                }
                DMat4::from_scale_rotation_translation(
                    DVec3::from_array(scale.map(f64::from)),
                    q / len,
                    DVec3::from_array(translation.map(f64::from)),
                )
            }
        };
        if !m.is_finite() {
            return Err(self.err(format!(
                "nodes[{ni}] has a transform with a value that is not a finite number"
            )));
        }
        if m.row(3) != DVec4::W {
            return Err(self.err(format!(
                "nodes[{ni}] has a projective matrix (its last row must be 0 0 0 1)"
            )));
        }
        Ok(m)
    }

    fn camera(&mut self, cam: &gltf::Camera, node: usize, world: &DMat4) -> Result<(), SceneError> {
        let label = match cam.name() {
            Some(n) => format!("cameras[{}] (`{}`)", cam.index(), shorten(n)),
            None => format!("cameras[{}]", cam.index()),
        };
        match cam.projection() {
            gltf::camera::Projection::Perspective(p) => {
                let w = DAffine3::from_mat4(*world);
                let c = Camera::new(
                    w.transform_point3(DVec3::ZERO),
                    w.transform_vector3(DVec3::NEG_Z),
                    w.transform_vector3(DVec3::Y),
                    p.yfov() as f64,
                    FovSpan::Edges,
                )
                .map_err(|m| self.err(format!("{label}, placed by nodes[{node}]: {m}")))?;
                self.scene.camera = c;
                self.scene.camera_from_file = true;
            }
            gltf::camera::Projection::Orthographic(_) => self.warn(format!(
                "{label} is orthographic; pinhole casts perspective rays, so the view is framed automatically"
            )),
        }
        Ok(())
    }

    fn mesh_label(mesh: &gltf::Mesh) -> String {
        match mesh.name() {
            Some(n) => format!("meshes[{}] (`{}`)", mesh.index(), shorten(n)),
            None => format!("meshes[{}]", mesh.index()),
        }
    }

    /// `meshes[0].primitives[1] (mesh `tri`)`: the JSON path first, then the name.
    fn primitive_label(mesh: &gltf::Mesh, prim: usize) -> String {
        let name = mesh
            .name()
            .map(|n| format!(" (mesh `{}`)", shorten(n)))
            .unwrap_or_default();
        format!("meshes[{}].primitives[{prim}]{name}", mesh.index())
    }

    /// The triangles of a mesh in its own coordinates.
    fn mesh(&mut self, mesh: &gltf::Mesh) -> Result<Vec<Shape>, SceneError> {
        let mut shapes = Vec::new();
        for prim in mesh.primitives() {
            let what = Self::primitive_label(mesh, prim.index());
            let mode = prim.mode();
            if mode != Mode::Triangles {
                self.warn(format!(
                    "{what}: mode {mode:?} is not supported (only triangles); skipped"
                ));
                continue;
            }
            if prim.morph_targets().len() > 0 {
                self.warn(format!(
                    "{what}: morph targets ignored; the base shape is shown"
                ));
            }
            let Some(pos_acc) = prim.get(&gltf::Semantic::Positions) else {
                self.warn(format!("{what} has no POSITION attribute; skipped"));
                continue;
            };
            let positions = self.vec3s(&pos_acc, &format!("{what} POSITION"))?;
            let normals = match prim.get(&gltf::Semantic::Normals) {
                Some(acc) => {
                    let n = self.vec3s(&acc, &format!("{what} NORMAL"))?;
                    if n.len() == positions.len() {
                        Some(n)
                    } else {
                        self.warn(format!(
                            "{what}: NORMAL has {} entries for {} positions; normals ignored",
                            n.len(),
                            positions.len()
                        ));
                        None
                    }
                }
                None => None,
            };
            let indices: Vec<u32> = match prim.indices() {
                Some(acc) => self.indices(&acc, positions.len(), &what)?,
                None => (0..positions.len() as u32).collect(),
            };
            if !indices.len().is_multiple_of(3) {
                self.warn(format!(
                    "{what}: {} indices is not a multiple of 3; the last {} are ignored",
                    indices.len(),
                    indices.len() % 3
                ));
            }
            let material = match prim.material().index() {
                Some(m) => m as u32,
                None => self.default_material(),
            };
            // Cumulative: every primitive of a mesh may reuse one large index accessor.
            if shapes.len() + indices.len() / 3 > self.budget {
                return Err(self.too_many());
            }
            self.load.check_gpu_fit(
                FileLoc::file(self.path),
                &format!("triangles (in {what} and those before it)"),
                Kind::Triangle,
                (self.scene.shapes.len() + shapes.len() + indices.len() / 3) as u64,
            )?;
            shapes.reserve(indices.len() / 3);
            for (k, t) in indices.chunks_exact(3).enumerate() {
                let idx = [t[0] as usize, t[1] as usize, t[2] as usize];
                let p = idx.map(|i| positions[i]);
                let n = normals.as_ref().and_then(|ns| {
                    let n = idx.map(|i| ns[i].normalize_or_zero());
                    (!n.contains(&DVec3::ZERO)).then_some(n)
                });
                if super::is_degenerate_polygon(&p) {
                    let path = self.path;
                    self.scene
                        .drop_degenerate(|| (FileLoc::file(path), format!("{what} triangle {k}")));
                    continue;
                }
                shapes.push(Shape {
                    geometry: Geometry::Triangle { p, n },
                    material,
                    source: None,
                });
            }
        }
        Ok(shapes)
    }

    fn too_many(&self) -> SceneError {
        self.err(format!(
            "the scene expands to more triangles than pinhole accepts from a file this size ({} per byte of input, at most {MAX_PRIMITIVES}); node instancing is flattened",
            TRIANGLES_PER_INPUT_BYTE
        ))
    }

    /// Put a mesh's triangles into the scene under `world`.
    fn place(
        &mut self,
        local: &[Shape],
        world: &DMat4,
        node: usize,
        mesh: &gltf::Mesh,
    ) -> Result<(), SceneError> {
        if local.is_empty() {
            return Ok(());
        }
        let m = DAffine3::from_mat4(*world);
        let det = m.matrix3.determinant();
        if !(det.is_finite() && det != 0.0) {
            self.warn(format!(
                "nodes[{node}] places {} with a singular transform (a zero scale hides it); skipped",
                Self::mesh_label(mesh)
            ));
            return Ok(());
        }
        if local.len() > self.budget {
            return Err(self.too_many());
        }
        self.budget -= local.len();
        // A mirroring transform turns counter-clockwise into clockwise; glTF says to flip it back.
        let flip = det < 0.0;
        self.scene.shapes.extend(local.iter().map(|s| {
            let mut g = s.geometry.transformed(&m);
            if flip && let Geometry::Triangle { p, n } = &mut g {
                p.swap(1, 2);
                if let Some(n) = n {
                    n.swap(1, 2);
                }
            }
            Shape {
                geometry: g,
                material: s.material,
                source: None,
            }
        }));
        Ok(())
    }

    /// Check an accessor's bytes against its view and buffer, and its type against `ok`.
    fn elements(
        &self,
        acc: &gltf::Accessor,
        what: &str,
        expected: &str,
        ok: impl Fn(DataType, Dimensions) -> bool,
    ) -> Result<Elements<'b>, SceneError> {
        let ai = acc.index();
        let label = format!("{what} (accessors[{ai}])");
        if !ok(acc.data_type(), acc.dimensions()) {
            return Err(self.err(format!(
                "{label} holds {:?} {:?}; expected {expected}",
                acc.data_type(),
                acc.dimensions()
            )));
        }
        if acc.sparse().is_some() {
            return Err(self.err(format!(
                "{label} is sparse; pinhole does not read sparse accessors"
            )));
        }
        let Some(view) = acc.view() else {
            return Err(self.err(format!(
                "{label} has no bufferView (all zeros); pinhole does not read such accessors"
            )));
        };
        let vi = view.index();
        let buffer = &self.buffers[view.buffer().index()];
        let (v_off, v_len) = (view.offset() as u64, view.length() as u64);
        if v_off
            .checked_add(v_len)
            .is_none_or(|e| e > buffer.data.len() as u64)
        {
            return Err(self.err(format!(
                "bufferViews[{vi}] (bytes {v_off}..{}) runs past the end of buffers[{}] ({} bytes)",
                v_off.saturating_add(v_len),
                view.buffer().index(),
                buffer.data.len()
            )));
        }
        let elem = acc.size() as u64;
        let stride = view.stride().map_or(elem, |s| s as u64);
        if stride < elem {
            return Err(self.err(format!(
                "{label}: bufferViews[{vi}] has byteStride {stride}, less than the {elem}-byte element"
            )));
        }
        let count = acc.count() as u64;
        let a_off = acc.offset() as u64;
        let end = match count {
            0 => Some(a_off),
            n => (n - 1)
                .checked_mul(stride)
                .and_then(|x| x.checked_add(a_off))
                .and_then(|x| x.checked_add(elem)),
        };
        if end.is_none_or(|e| e > v_len) {
            return Err(self.err(format!(
                "{label} declares {count} elements, more than bufferViews[{vi}] ({v_len} bytes, stride {stride}) holds"
            )));
        }
        Ok(Elements {
            bytes: &buffer.data[(v_off as usize)..((v_off + v_len) as usize)],
            start: a_off as usize,
            view_at: v_off as usize,
            stride: stride as usize,
            count: count as usize,
            component: acc.data_type(),
            origin: &buffer.origin,
        })
    }

    /// A float VEC3 accessor, every component finite.
    fn vec3s(&self, acc: &gltf::Accessor, what: &str) -> Result<Vec<DVec3>, SceneError> {
        let e = self.elements(acc, what, "F32 Vec3", |t, d| {
            t == DataType::F32 && d == Dimensions::Vec3
        })?;
        let mut out = Vec::with_capacity(e.count);
        for i in 0..e.count {
            let b = e.get(i, 12);
            let mut v = [0.0f64; 3];
            for (k, c) in v.iter_mut().enumerate() {
                let x = f32::from_le_bytes([b[4 * k], b[4 * k + 1], b[4 * k + 2], b[4 * k + 3]]);
                if !x.is_finite() {
                    let (loc, note) = e.loc(self.path, i);
                    return Err(SceneError::new(
                        loc,
                        format!(
                            "{what} (accessors[{}]) element {i} has a component that is not a finite number ({x}){note}",
                            acc.index()
                        ),
                    ));
                }
                *c = x as f64;
            }
            out.push(DVec3::from_array(v));
        }
        Ok(out)
    }

    /// An index accessor of any unsigned width, every index below `vertices`.
    fn indices(
        &self,
        acc: &gltf::Accessor,
        vertices: usize,
        what: &str,
    ) -> Result<Vec<u32>, SceneError> {
        let what = format!("{what} indices");
        let e = self.elements(acc, &what, "U8, U16 or U32 Scalar", |t, d| {
            matches!(t, DataType::U8 | DataType::U16 | DataType::U32) && d == Dimensions::Scalar
        })?;
        let mut out = Vec::with_capacity(e.count);
        for i in 0..e.count {
            let v = match e.component {
                DataType::U8 => e.get(i, 1)[0] as u32,
                DataType::U16 => {
                    let b = e.get(i, 2);
                    u16::from_le_bytes([b[0], b[1]]) as u32
                }
                _ => {
                    let b = e.get(i, 4);
                    u32::from_le_bytes([b[0], b[1], b[2], b[3]])
                }
            };
            if v as usize >= vertices {
                let (loc, note) = e.loc(self.path, i);
                return Err(SceneError::new(
                    loc,
                    format!(
                        "{what} (accessors[{}]) element {i} is {v}, out of range for {vertices} vertices{note}",
                        acc.index()
                    ),
                ));
            }
            out.push(v);
        }
        Ok(out)
    }
}
