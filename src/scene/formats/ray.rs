//! The `.ray` course format (Kazhdan; UVA CS 4810, JHU 600.357/457), as summarised in
//! `../shared/scenes/ray/RAY_FORMAT.md`.
//!
//! A command is `#keyword` followed by whitespace-separated arguments, like the course parser's
//! `fscanf`. Group matrices are row-major and act on column vectors. `#ray_file` declares a
//! sub-scene with its own materials and vertices; `#ray_file_instance` places its shapes into the
//! current group. The camera's height angle is the full vertical angle in radians. `//` starts a
//! comment that runs to the end of the line.

use super::Load;
use super::tokens::{Token, Tokens, shorten};
use super::{Camera, FovSpan, Geometry, Light, Material, Scene, Shape, Source};
use crate::error::{FileLoc, SceneError};
use glam::{DAffine3, DMat4, DVec3};
use std::path::{Path, PathBuf};

/// Deepest chain of `#ray_file` includes.
const MAX_INCLUDE_DEPTH: usize = 32;
/// A scene that expands (through instancing) to more primitives than this is refused.
pub const MAX_PRIMITIVES: usize = 50_000_000;

/// Parse a `.ray` scene from `bytes`, read from `path` (includes resolve beside it).
pub fn parse(path: &Path, bytes: &[u8]) -> Result<Scene, SceneError> {
    parse_with(path, bytes, &Load::new(path, &Default::default()))
}

/// [`parse`] within a [`Load`], whose include rule `#ray_file` follows.
pub fn parse_with(path: &Path, bytes: &[u8], load: &Load) -> Result<Scene, SceneError> {
    let mut scene = Scene::empty(path);
    let mut stack = Vec::new();
    let file = parse_text(path, bytes, &mut scene, &mut stack, true, load)?;
    scene.shapes = file.shapes;
    Ok(scene)
}

/// What one file contributes: its shapes in its own coordinates, with materials already offset
/// into the scene's list.
struct RayFile {
    shapes: Vec<Shape>,
}

/// Read and parse an included file.
fn parse_file(
    path: &Path,
    scene: &mut Scene,
    stack: &mut Vec<PathBuf>,
    load: &Load,
) -> Result<RayFile, SceneError> {
    let bytes = super::read_text_file(path)?;
    parse_text(path, super::skip_bom(&bytes), scene, stack, false, load)
}

/// Parse one file. Header values (camera, background, ambient, lights) count only in the top
/// file.
fn parse_text(
    path: &Path,
    bytes: &[u8],
    scene: &mut Scene,
    stack: &mut Vec<PathBuf>,
    top: bool,
    load: &Load,
) -> Result<RayFile, SceneError> {
    let text = std::str::from_utf8(bytes).map_err(|e| {
        SceneError::new(
            FileLoc::byte(path, e.valid_up_to() as u64),
            "not a text file (invalid UTF-8)",
        )
    })?;
    if text.trim().is_empty() {
        return Err(SceneError::file(path, "the file is empty"));
    }
    let canonical = path.canonicalize().unwrap_or_else(|_| path.to_path_buf());
    stack.push(canonical);
    let result = Parser::new(path, text, scene, top, load).run(stack);
    stack.pop();
    result
}

struct Parser<'a, 's> {
    t: Tokens<'a>,
    /// This file, for the shapes' `source` (shared by all of them).
    file: std::sync::Arc<Path>,
    scene: &'s mut Scene,
    top: bool,
    load: &'s Load,
    /// The line of the command being read.
    line: usize,
    /// Scene material index of each of this file's materials.
    materials: Vec<u32>,
    material_num: Option<(usize, usize)>,
    vertices: Vec<(DVec3, DVec3)>,
    vertex_num: Option<(usize, usize)>,
    light_num: Option<(usize, usize)>,
    lights: usize,
    files: Vec<RayFile>,
    file_num: Option<(usize, usize)>,
    /// Open groups: the world matrix inside each and the line that opened it.
    groups: Vec<(DAffine3, usize)>,
    shapes: Vec<Shape>,
    camera_seen: bool,
    background_seen: bool,
    ambient_seen: bool,
}

impl<'a, 's> Parser<'a, 's> {
    fn new(path: &Path, text: &'a str, scene: &'s mut Scene, top: bool, load: &'s Load) -> Self {
        Parser {
            // `//` comments: the 2016 UVA and 2025 JHU format pages allow them.
            t: Tokens::new(path, text, Some("//")),
            file: std::sync::Arc::from(path),
            scene,
            top,
            load,
            line: 1,
            materials: Vec::new(),
            material_num: None,
            vertices: Vec::new(),
            vertex_num: None,
            light_num: None,
            lights: 0,
            files: Vec::new(),
            file_num: None,
            groups: Vec::new(),
            shapes: Vec::new(),
            camera_seen: false,
            background_seen: false,
            ambient_seen: false,
        }
    }

    fn current(&self) -> DAffine3 {
        self.groups.last().map_or(DAffine3::IDENTITY, |g| g.0)
    }

    fn warn(&mut self, line: usize, msg: impl Into<String>) {
        let loc = self.t.loc(line);
        self.scene.warn(loc, msg);
    }

    /// The most items a declared count may ask for: each needs at least two bytes of input.
    fn max_items(&self) -> usize {
        self.t.remaining_bytes() / 2 + 1
    }

    fn run(mut self, stack: &mut Vec<PathBuf>) -> Result<RayFile, SceneError> {
        while let Some(tok) = self.t.next() {
            let Some(word) = tok.text.strip_prefix('#') else {
                return Err(self.t.error(
                    tok.line,
                    format!("expected a `#` command, found `{}`", shorten(tok.text)),
                ));
            };
            self.command(word, tok, stack)?;
        }
        if let Some(&(_, line)) = self.groups.last() {
            return Err(self.t.error(
                line,
                format!(
                    "#group_begin is never closed ({} group(s) open at the end of the file; is it truncated?)",
                    self.groups.len()
                ),
            ));
        }
        self.check_declared("#material", self.material_num, self.materials.len());
        self.check_declared("#vertex", self.vertex_num, self.vertices.len());
        self.check_declared("#light_*", self.light_num, self.lights);
        self.check_declared("#ray_file", self.file_num, self.files.len());
        Ok(RayFile {
            shapes: self.shapes,
        })
    }

    fn check_declared(&mut self, what: &str, declared: Option<(usize, usize)>, found: usize) {
        if let Some((n, line)) = declared
            && n != found
        {
            self.warn(
                line,
                format!("declares {n} {what} but the file has {found}"),
            );
        }
    }

    /// Count one more item of a declared kind, refusing more than declared.
    fn take_slot(
        &self,
        what: &str,
        declared: Option<(usize, usize)>,
        have: usize,
        line: usize,
    ) -> Result<(), SceneError> {
        match declared {
            Some((n, dline)) if have >= n => Err(self.t.error(
                line,
                format!("more {what} than the {n} declared on line {dline}"),
            )),
            _ => Ok(()),
        }
    }

    fn command(
        &mut self,
        word: &str,
        tok: Token<'a>,
        stack: &mut Vec<PathBuf>,
    ) -> Result<(), SceneError> {
        let line = tok.line;
        self.line = line;
        match word {
            "camera" => {
                let eye = self.t.vec3("camera position")?;
                let dir = self.t.vec3("camera direction")?;
                let up = self.t.vec3("camera up vector")?;
                let ha = self.t.f64("camera height angle")?;
                if !self.top {
                    self.warn(line, "#camera in an included file is ignored");
                } else if self.camera_seen {
                    self.warn(line, "a second #camera is ignored (the first one is used)");
                } else {
                    let cam = Camera::new(eye, dir, up, ha, FovSpan::Edges)
                        .map_err(|m| self.t.error(line, m))?;
                    self.scene.camera = cam;
                    self.scene.camera_from_file = true;
                    self.camera_seen = true;
                }
            }
            "background" | "ambient" => {
                let c = self.t.vec3("colour")?;
                let seen = if word == "background" {
                    &mut self.background_seen
                } else {
                    &mut self.ambient_seen
                };
                if !self.top || *seen {
                    self.warn(
                        line,
                        format!("#{word} is ignored (only the top file's first one counts)"),
                    );
                } else {
                    *seen = true;
                    if word == "background" {
                        self.scene.background = c;
                    } else {
                        self.scene.ambient = c;
                    }
                }
            }
            "light_num" => self.light_num = Some(self.t.count("light count", self.max_items())?),
            "light_point" | "light_dir" | "light_spot" => {
                self.take_slot("lights", self.light_num, self.lights, line)?;
                let color = self.t.vec3("light colour")?;
                let light = match word {
                    "light_point" => Light::Point {
                        position: self.t.vec3("light position")?,
                        color,
                        attenuation: self.t.vec3("light attenuation")?,
                    },
                    "light_dir" => {
                        let d = self.t.vec3("light direction")?;
                        Light::Directional {
                            direction: d.try_normalize().ok_or_else(|| {
                                self.t.error(line, "directional light has a zero direction")
                            })?,
                            color,
                        }
                    }
                    _ => {
                        let position = self.t.vec3("light position")?;
                        let d = self.t.vec3("spot direction")?;
                        let attenuation = self.t.vec3("light attenuation")?;
                        let cutoff = self.t.f64("spot cutoff angle")?;
                        let dropoff = self.t.f64("spot drop-off")?;
                        Light::Spot {
                            position,
                            direction: d.try_normalize().ok_or_else(|| {
                                self.t.error(line, "spot light has a zero direction")
                            })?,
                            color,
                            attenuation,
                            cutoff,
                            dropoff,
                        }
                    }
                };
                if let Light::Point { attenuation, .. } | Light::Spot { attenuation, .. } = light
                    && (attenuation.min_element() < 0.0 || attenuation == DVec3::ZERO)
                {
                    return Err(self.t.error(
                        line,
                        "light attenuation must be non-negative and not all zero",
                    ));
                }
                self.lights += 1;
                if self.top {
                    self.scene.lights.push(light);
                } else {
                    self.warn(line, format!("#{word} in an included file is ignored"));
                }
            }
            "texture_num" => {
                self.t.count("texture count", self.max_items())?;
            }
            "texture" => {
                let f = self.t.expect("texture file name")?;
                self.warn(
                    line,
                    format!(
                        "#texture `{}` ignored: textures are not supported yet",
                        shorten(f.text)
                    ),
                );
            }
            "material_num" => {
                self.material_num = Some(self.t.count("material count", self.max_items())?)
            }
            "material" => {
                self.take_slot("materials", self.material_num, self.materials.len(), line)?;
                let emissive = self.t.vec3("emissive colour")?;
                let ambient = self.t.vec3("ambient colour")?;
                let diffuse = self.t.vec3("diffuse colour")?;
                let specular = self.t.vec3("specular colour")?;
                let shininess = self.t.f64("specular fall-off")?;
                let transparent = self.t.vec3("transparency")?;
                let _ior = self.t.f64("index of refraction")?;
                let tex = self.t.int("texture index")?;
                let name = self.bang_string()?;
                let mut ignored = Vec::new();
                if specular != DVec3::ZERO {
                    ignored.push(
                        "recursive reflection (its specular colour gives Phong highlights only)",
                    );
                }
                if transparent != DVec3::ZERO {
                    ignored.push("transparency");
                }
                if tex >= 0 {
                    ignored.push("its texture");
                }
                if !ignored.is_empty() {
                    self.warn(
                        line,
                        format!(
                            "material {}: {} not modelled (pinhole casts primary and shadow rays, no reflection or refraction rays)",
                            self.materials.len(),
                            ignored.join(", ")
                        ),
                    );
                }
                self.scene.materials.push(Material {
                    name: if name.is_empty() {
                        format!("{}#{}", self.t.path().display(), self.materials.len())
                    } else {
                        name
                    },
                    emissive,
                    ambient,
                    diffuse,
                    specular,
                    shininess,
                });
                self.materials.push(self.scene.materials.len() as u32 - 1);
            }
            "vertex_num" => {
                let n = self.t.count("vertex count", self.max_items())?;
                self.vertices.reserve(n.0);
                self.vertex_num = Some(n);
            }
            "vertex" => {
                self.take_slot("vertices", self.vertex_num, self.vertices.len(), line)?;
                let p = self.t.vec3("vertex position")?;
                let n = self.t.vec3("vertex normal")?;
                self.t.f64("texture coordinate")?;
                self.t.f64("texture coordinate")?;
                let n = match n.try_normalize() {
                    Some(n) => n,
                    None => {
                        self.warn(
                            line,
                            format!(
                                "vertex {} has a zero normal; its triangles are shaded flat",
                                self.vertices.len()
                            ),
                        );
                        DVec3::ZERO
                    }
                };
                self.vertices.push((p, n));
            }
            "ray_file_num" => {
                self.file_num = Some(self.t.count("ray file count", self.max_items())?)
            }
            "ray_file" => {
                self.take_slot("ray files", self.file_num, self.files.len(), line)?;
                let name = self.t.expect("ray file name")?;
                let path = self
                    .t
                    .path()
                    .parent()
                    .unwrap_or(Path::new(""))
                    .join(name.text);
                let canonical = path.canonicalize().unwrap_or_else(|_| path.clone());
                if stack.contains(&canonical) {
                    let chain: Vec<String> = stack
                        .iter()
                        .chain(std::iter::once(&canonical))
                        .map(|p| {
                            p.file_name()
                                .unwrap_or_default()
                                .to_string_lossy()
                                .into_owned()
                        })
                        .collect();
                    return Err(self.t.error(
                        line,
                        format!("#ray_file include cycle: {}", chain.join(" -> ")),
                    ));
                }
                if stack.len() >= MAX_INCLUDE_DEPTH {
                    return Err(self.t.error(
                        line,
                        format!("#ray_file includes nest deeper than {MAX_INCLUDE_DEPTH} files"),
                    ));
                }
                if !path.is_file() {
                    let why = if !path.exists() {
                        "no such file"
                    } else if path.is_dir() {
                        "a directory, not a file"
                    } else {
                        "a device, pipe or socket, not a regular file"
                    };
                    return Err(self.t.error(
                        line,
                        format!(
                            "#ray_file `{}`: {why} ({})",
                            shorten(name.text),
                            path.display()
                        ),
                    ));
                }
                self.load.check_include(&path).map_err(|m| {
                    self.t
                        .error(line, format!("#ray_file `{}` {m}", shorten(name.text)))
                })?;
                let file = parse_file(&path, self.scene, stack, self.load)?;
                self.files.push(file);
            }
            "ray_file_instance" => {
                let i = self.t.int("ray file index")?;
                let file = usize::try_from(i)
                    .ok()
                    .and_then(|i| self.files.get(i))
                    .ok_or_else(|| {
                        self.t.error(
                            line,
                            format!(
                                "#ray_file_instance {i}: only {} #ray_file declared so far",
                                self.files.len()
                            ),
                        )
                    })?;
                if self.shapes.len() + file.shapes.len() > MAX_PRIMITIVES {
                    return Err(self.t.error(
                        line,
                        format!("the scene expands to more than {MAX_PRIMITIVES} primitives"),
                    ));
                }
                let m = self.current();
                let placed: Vec<Shape> = file
                    .shapes
                    .iter()
                    .map(|s| Shape {
                        geometry: s.geometry.transformed(&m),
                        material: s.material,
                        // Where the included file defines it.
                        source: s.source.clone(),
                    })
                    .collect();
                self.shapes.extend(placed);
            }
            "group_begin" => {
                let mut a = [0.0; 16];
                for v in a.iter_mut() {
                    *v = self.t.f64("group matrix entry")?;
                }
                // Written row by row; glam's constructor takes columns.
                let m = DMat4::from_cols_array(&a).transpose();
                if m.row(3) != glam::DVec4::new(0.0, 0.0, 0.0, 1.0) {
                    return Err(self.t.error(
                        line,
                        format!(
                            "group matrix has a projective last row {:?} (must be 0 0 0 1)",
                            m.row(3).to_array()
                        ),
                    ));
                }
                let affine = DAffine3::from_mat4(m);
                let det = affine.matrix3.determinant();
                if det.abs() < 1e-300 || !det.is_finite() {
                    return Err(self
                        .t
                        .error(line, "group matrix is singular (it flattens its shapes)"));
                }
                let world = self.current() * affine;
                self.groups.push((world, line));
            }
            "group_end" => {
                if self.groups.pop().is_none() {
                    return Err(self
                        .t
                        .error(line, "#group_end without a matching #group_begin"));
                }
            }
            "shape_sphere" => {
                let m = self.material()?;
                let center = self.t.vec3("sphere centre")?;
                let radius = self.t.f64("sphere radius")?;
                if radius <= 0.0 {
                    return Err(self
                        .t
                        .error(line, format!("sphere radius {radius} is not positive")));
                }
                self.push(Geometry::Sphere { center, radius }, m)?;
            }
            "shape_triangle" => {
                let m = self.material()?;
                let mut idx = [0usize; 3];
                for k in &mut idx {
                    let l = self.t.line();
                    let i = self.t.int("vertex index")?;
                    *k = usize::try_from(i)
                        .ok()
                        .filter(|&i| i < self.vertices.len())
                        .ok_or_else(|| {
                            self.t.error(
                                l,
                                format!(
                                    "vertex index {i} out of range (0..{} declared so far)",
                                    self.vertices.len()
                                ),
                            )
                        })?;
                }
                let p = idx.map(|i| self.vertices[i].0);
                let ns = idx.map(|i| self.vertices[i].1);
                let n = (!ns.contains(&DVec3::ZERO)).then_some(ns);
                self.push(Geometry::Triangle { p, n }, m)?;
            }
            "shape_box" => {
                let m = self.material()?;
                let c = self.t.vec3("box centre")?;
                let l = self.t.vec3("box side lengths")?;
                let g =
                    Geometry::aabb(c - l * 0.5, c + l * 0.5).map_err(|e| self.t.error(line, e))?;
                self.push(g, m)?;
            }
            "shape_cylinder" | "shape_cone" => {
                let m = self.material()?;
                let c = self.t.vec3("centre")?;
                let r = self.t.f64("radius")?;
                let h = self.t.f64("height")?;
                if r <= 0.0 || h <= 0.0 {
                    return Err(self.t.error(
                        line,
                        format!("#{word} radius {r} and height {h} must be positive"),
                    ));
                }
                // Axis along y, centred at c; the cone's apex is at the top. Both are closed.
                let half = DVec3::new(0.0, h * 0.5, 0.0);
                let top = if word == "shape_cone" { 0.0 } else { r };
                let g = Geometry::cone_between(c - half, r, c + half, top, true)
                    .map_err(|e| self.t.error(line, e))?;
                self.push(g, m)?;
            }
            "shape_plane" => {
                // A pinhole extension: a point on the plane and its normal.
                let m = self.material()?;
                let p = self.t.vec3("plane point")?;
                let n = self.t.vec3("plane normal")?;
                let normal = n
                    .try_normalize()
                    .ok_or_else(|| self.t.error(line, "plane normal is zero"))?;
                self.push(
                    Geometry::Plane {
                        normal,
                        offset: normal.dot(p),
                    },
                    m,
                )?;
            }
            "shape_torus" => {
                self.warn(line, "#shape_torus is not supported; skipped");
                self.skip_arguments();
            }
            "joint_begin" | "joint_end" | "key_file_num" | "key_file" => {
                self.warn(
                    line,
                    format!("#{word} (animation) is not supported; skipped"),
                );
                self.skip_arguments();
            }
            _ => {
                self.warn(
                    line,
                    format!("unknown directive `#{}` skipped", shorten(word)),
                );
                self.skip_arguments();
            }
        }
        Ok(())
    }

    /// Skip to the next word that starts a command.
    fn skip_arguments(&mut self) {
        while let Some(t) = self.t.peek() {
            if t.text.starts_with('#') {
                break;
            }
            self.t.next();
        }
    }

    /// A material index of this file, as a scene material index.
    fn material(&mut self) -> Result<u32, SceneError> {
        let line = self.t.line();
        let m = self.t.int("material index")?;
        usize::try_from(m)
            .ok()
            .and_then(|m| self.materials.get(m).copied())
            .ok_or_else(|| {
                self.t.error(
                    line,
                    format!(
                        "material index {m} out of range (this file declares {} so far)",
                        self.materials.len()
                    ),
                )
            })
    }

    fn push(&mut self, geometry: Geometry, material: u32) -> Result<(), SceneError> {
        if self.shapes.len() >= MAX_PRIMITIVES {
            let line = self.t.line();
            return Err(self
                .t
                .error(line, format!("more than {MAX_PRIMITIVES} primitives")));
        }
        let m = self.current();
        let geometry = geometry.transformed(&m);
        // After the transform, which can flatten (a zero scale) or overflow what was fine.
        if geometry.is_degenerate() {
            let loc = self.t.loc(self.line);
            self.scene.drop_degenerate(|| (loc, String::new()));
            return Ok(());
        }
        self.shapes.push(Shape {
            geometry,
            material,
            source: Some(Source {
                file: self.file.clone(),
                line: self.line as u32,
            }),
        });
        Ok(())
    }

    /// The `!free-form string!` that ends a `#material`; it may contain spaces.
    fn bang_string(&mut self) -> Result<String, SceneError> {
        let first = self.t.expect("material string `!...!`")?;
        if !first.text.starts_with('!') {
            return Err(self.t.error(
                first.line,
                format!(
                    "expected the material string `!...!`, found `{}`",
                    shorten(first.text)
                ),
            ));
        }
        let mut s = first.text.to_string();
        while s.len() < 2 || !s.ends_with('!') {
            let next = self.t.expect("the closing `!` of the material string")?;
            s.push(' ');
            s.push_str(next.text);
        }
        Ok(s[1..s.len() - 1].to_string())
    }
}
