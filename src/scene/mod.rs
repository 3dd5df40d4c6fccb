//! The scene model: camera, lights, materials and shapes, in f64 world coordinates.
//!
//! Every reader (`.ray`, NFF, OBJ, ...) produces a [`Scene`]. The shapes keep the order of the file,
//! and that order is the *primitive index* that `--shade id`, the `primitive.exr` AOV and the
//! tests report. Coordinates stay f64 here so that the CPU reference can cast against exactly what
//! the file says; the GPU upload rounds to f32 (conservatively for bounds).

pub mod formats;
pub mod generated;
mod geometry;

pub use formats::{gltf, nff, obj, ply, ray, tokens};

pub use geometry::{
    Geometry, Kind, dominant_axis, is_convex, is_degenerate, project, uniform_scale,
};

use crate::error::{FileLoc, SceneError, Warning};
use crate::geom::Aabb;
use glam::DVec3;
use std::path::{Path, PathBuf};

/// Which two lines of the film a vertical field of view spans.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FovSpan {
    /// From the top edge of the image to the bottom edge (the lecture's 2θ, `.ray`, `--fov`).
    Edges,
    /// From the centre of the top pixel row to the centre of the bottom row (NFF's `angle`).
    PixelCenters,
}

/// A pinhole camera.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Camera {
    /// Eye position P0.
    pub eye: DVec3,
    /// Unit view direction.
    pub towards: DVec3,
    /// Unit up vector, perpendicular to `towards`.
    pub up: DVec3,
    /// Full vertical field of view in radians (2θ of the lecture when `span` is `Edges`).
    pub fov_y: f64,
    /// What `fov_y` spans.
    pub span: FovSpan,
    /// Distance of the near ("hither") plane along `towards`: hits in front of it are clipped.
    /// 0 for no clipping.
    pub near: f64,
}

/// The camera resolved for one image size: everything a ray generator needs.
///
/// The ray through pixel (x, y), row 0 at the top, has direction
/// `towards + right * (2(x+0.5)/W - 1) + up * (1 - 2(y+0.5)/H)`, normalised: the lecture's
/// `P[i] = P1 + ((i+0.5)/height)(P2-P1)` with d = 1, in both image axes.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CameraFrame {
    /// Eye position.
    pub eye: DVec3,
    /// Unit view direction (the film centre at distance 1).
    pub towards: DVec3,
    /// Up, scaled by tan θ: the film's half height at distance 1.
    pub up: DVec3,
    /// Right, scaled by tan θ · aspect: the film's half width at distance 1.
    pub right: DVec3,
    /// Image width in pixels.
    pub width: u32,
    /// Image height in pixels.
    pub height: u32,
    /// Near-plane distance along `towards` (see [`Camera::near`]).
    pub near: f64,
}

impl Camera {
    /// A camera at `eye` looking along `towards` with `up` roughly up; `fov_y` in radians.
    ///
    /// `up` need not be perpendicular to `towards` (NFF and `.ray` files rarely make it so);
    /// it is made so here. Degenerate input is an error, not a NaN image.
    pub fn new(
        eye: DVec3,
        towards: DVec3,
        up: DVec3,
        fov_y: f64,
        span: FovSpan,
    ) -> Result<Camera, String> {
        if !eye.is_finite() || !towards.is_finite() || !up.is_finite() || !fov_y.is_finite() {
            return Err("camera has a non-finite value".into());
        }
        let t = towards
            .try_normalize()
            .ok_or("camera view direction is zero")?;
        let cross = t.cross(up);
        if cross.length().is_nan() || cross.length() <= 1e-9 * up.length() {
            return Err("camera up vector is zero or parallel to the view direction".into());
        }
        let right = cross.normalize();
        let u = right.cross(t);
        if !(fov_y > 0.0 && fov_y < std::f64::consts::PI * 0.999) {
            return Err(format!(
                "camera field of view {:.4}° is not inside (0°, 180°)",
                fov_y.to_degrees()
            ));
        }
        Ok(Camera {
            eye,
            towards: t,
            up: u,
            fov_y,
            span,
            near: 0.0,
        })
    }

    /// A camera at `eye` looking at `at`.
    pub fn look_at(eye: DVec3, at: DVec3, up: DVec3, fov_y: f64) -> Result<Camera, String> {
        if (at - eye).length() == 0.0 {
            return Err("camera eye and look-at point coincide".into());
        }
        Camera::new(eye, at - eye, up, fov_y, FovSpan::Edges)
    }

    /// Unit right vector (towards × up).
    pub fn right(&self) -> DVec3 {
        self.towards.cross(self.up)
    }

    /// tan θ, θ the half angle from the film centre to its top edge, for an image `height` rows high.
    pub fn tan_half_fov(&self, height: u32) -> f64 {
        let t = (self.fov_y * 0.5).tan();
        match self.span {
            FovSpan::Edges => t,
            // The angle spans height-1 pixel pitches; the film spans height of them.
            FovSpan::PixelCenters if height > 1 => t * height as f64 / (height as f64 - 1.0),
            FovSpan::PixelCenters => t,
        }
    }

    /// The full vertical angle between the film's top and bottom edges, for `height` rows.
    pub fn edge_fov_y(&self, height: u32) -> f64 {
        2.0 * self.tan_half_fov(height).atan()
    }

    /// Resolve for an image of `width` × `height` pixels.
    pub fn frame(&self, width: u32, height: u32) -> CameraFrame {
        let tan = self.tan_half_fov(height);
        let aspect = width as f64 / height as f64;
        CameraFrame {
            eye: self.eye,
            towards: self.towards,
            up: self.up * tan,
            right: self.right() * tan * aspect,
            width,
            height,
            near: self.near,
        }
    }
}

impl CameraFrame {
    /// The unit direction of the ray through the centre of pixel (x, y), row 0 at the top.
    pub fn direction(&self, x: u32, y: u32) -> DVec3 {
        let u = 2.0 * (x as f64 + 0.5) / self.width as f64 - 1.0;
        let v = 1.0 - 2.0 * (y as f64 + 0.5) / self.height as f64;
        (self.towards + self.right * u + self.up * v).normalize()
    }

    /// Where the ray along unit `dir` crosses the near plane: casting from there finds the
    /// first hit beyond it, and that distance is added back to t.
    pub fn near_distance(&self, dir: DVec3) -> f64 {
        if self.near > 0.0 {
            self.near / dir.dot(self.towards)
        } else {
            0.0
        }
    }
}

/// Surface colours. The first cut of shading uses `emissive`, `ambient` and `diffuse`.
#[derive(Clone, Debug, PartialEq)]
pub struct Material {
    /// Name from the file, for messages and `info`.
    pub name: String,
    /// Light the surface gives off by itself.
    pub emissive: DVec3,
    /// Reflectance for the scene's ambient light.
    pub ambient: DVec3,
    /// Lambertian reflectance for the scene's lights.
    pub diffuse: DVec3,
    /// Phong highlight colour: `specular × (R·V)^shininess` per light (zero: no highlight).
    pub specular: DVec3,
    /// The Phong exponent.
    pub shininess: f64,
}

impl Default for Material {
    fn default() -> Self {
        Material {
            name: "default".into(),
            emissive: DVec3::ZERO,
            ambient: DVec3::splat(0.2),
            diffuse: DVec3::splat(0.8),
            specular: DVec3::ZERO,
            shininess: 0.0,
        }
    }
}

/// A light source.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Light {
    /// Light from a point, fading as `color / (c + l d + q d²)`.
    Point {
        /// Where it is.
        position: DVec3,
        /// Its colour and intensity.
        color: DVec3,
        /// Constant, linear and quadratic attenuation.
        attenuation: DVec3,
    },
    /// Light from infinitely far away.
    Directional {
        /// The unit direction the light travels in.
        direction: DVec3,
        /// Its colour and intensity.
        color: DVec3,
    },
    /// A point light restricted to a cone.
    Spot {
        /// Where it is.
        position: DVec3,
        /// Unit axis of the cone, the direction the light travels in.
        direction: DVec3,
        /// Its colour and intensity.
        color: DVec3,
        /// Constant, linear and quadratic attenuation.
        attenuation: DVec3,
        /// Half angle of the cone, radians.
        cutoff: f64,
        /// Exponent of the cosine fall-off inside the cone.
        dropoff: f64,
    },
}

impl Light {
    /// Move a positioned light by `by` (directions do not move).
    pub fn translate(&mut self, by: DVec3) {
        match self {
            Light::Point { position, .. } | Light::Spot { position, .. } => *position += by,
            Light::Directional { .. } => {}
        }
    }
}

/// Parse `X,Y,Z`: three finite numbers (the command line's vectors, bench's `PATH@X,Y,Z`).
pub fn parse_xyz(s: &str) -> Result<DVec3, String> {
    let parts: Vec<&str> = s.split(',').collect();
    if parts.len() != 3 {
        return Err(format!("expected X,Y,Z, found `{s}`"));
    }
    let mut v = [0.0; 3];
    for (i, p) in parts.iter().enumerate() {
        v[i] = p
            .trim()
            .parse::<f64>()
            .ok()
            .filter(|x| x.is_finite())
            .ok_or_else(|| format!("`{p}` is not a finite number"))?;
    }
    Ok(DVec3::from_array(v))
}

/// Read a scene or an included file, refusing anything but a regular file (after symlinks):
/// a device such as `/dev/zero`, a pipe or a directory would be read without end or fail
/// obscurely.
pub fn read_file(path: &Path) -> Result<Vec<u8>, SceneError> {
    check_regular(path)?;
    std::fs::read(path).map_err(|e| SceneError::io(path, &e))
}

/// Read a text scene or include: [`read_file`], but a NUL byte (which no text format allows)
/// stops the read where it is found. A sparse file or one padded with zeros is refused after
/// its first megabyte of zeros rather than read whole into memory first.
pub fn read_text_file(path: &Path) -> Result<Vec<u8>, SceneError> {
    use std::io::Read;
    check_regular(path)?;
    let mut file = std::fs::File::open(path).map_err(|e| SceneError::io(path, &e))?;
    let mut out = Vec::new();
    let mut chunk = vec![0u8; 1 << 20];
    loop {
        let n = match file.read(&mut chunk) {
            Ok(0) => return Ok(out),
            Ok(n) => n,
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => continue,
            Err(e) => return Err(SceneError::io(path, &e)),
        };
        if let Some(at) = chunk[..n].iter().position(|&b| b == 0) {
            // Binary garbage usually breaks UTF-8 first: report that, as the readers would.
            out.extend_from_slice(&chunk[..at]);
            let (at, what) = match std::str::from_utf8(&out) {
                Err(e) => (e.valid_up_to(), "not a text file (invalid UTF-8)"),
                Ok(_) => (
                    out.len(),
                    "a NUL byte: not a text file (is it binary, or padded with zeros?)",
                ),
            };
            return Err(SceneError::new(FileLoc::byte(path, at as u64), what));
        }
        out.extend_from_slice(&chunk[..n]);
    }
}

/// Refuse anything but a regular file (after symlinks).
fn check_regular(path: &Path) -> Result<(), SceneError> {
    let meta = std::fs::metadata(path).map_err(|e| SceneError::io(path, &e))?;
    if !meta.is_file() {
        let what = if meta.is_dir() {
            "a directory"
        } else {
            "a device, pipe or socket"
        };
        return Err(SceneError::file(
            path,
            format!("is {what}, not a regular file: pinhole reads scenes only from files"),
        ));
    }
    Ok(())
}

/// What a load may do beyond reading the scene file itself.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct LoadOptions {
    /// Read includes (`#ray_file`, `mtllib`, glTF buffer URIs) outside the folder of the top
    /// scene file (`--allow-outside-includes`). Off, such an include is refused, so that a
    /// scene from elsewhere cannot make pinhole read, and quote back, any file the user can.
    pub allow_outside_includes: bool,
    /// The largest GPU storage buffer a scene may need, in bytes: a scene whose primitives of
    /// one kind would fill more is refused while it is read (see [`check_gpu_fit`]).
    pub max_buffer_bytes: u64,
}

/// The storage buffer size every WebGPU adapter offers (`max_storage_buffer_binding_size`'s
/// default, 128 MiB), which is lavapipe's limit too: the default of
/// [`LoadOptions::max_buffer_bytes`].
pub const DEFAULT_MAX_BUFFER_BYTES: u64 = 128 << 20;

impl Default for LoadOptions {
    fn default() -> Self {
        LoadOptions {
            allow_outside_includes: false,
            max_buffer_bytes: DEFAULT_MAX_BUFFER_BYTES,
        }
    }
}

/// A load in progress: the options and the folder includes must stay in.
#[derive(Clone, Debug)]
pub struct Load {
    /// The options the load was asked for.
    pub options: LoadOptions,
    /// The top scene file's folder, canonicalised (symlinks resolved), if it exists.
    root: Option<PathBuf>,
}

impl Load {
    /// A load of the scene at `path` with `options`.
    pub fn new(path: &Path, options: &LoadOptions) -> Load {
        let dir = path.parent().filter(|d| !d.as_os_str().is_empty());
        let root = dir.unwrap_or(Path::new(".")).canonicalize().ok();
        Load {
            options: options.clone(),
            root,
        }
    }

    /// Check that `include` (which exists) lies inside the top scene file's folder tree, after
    /// resolving `..` and symlinks; `Err` says why not, for the reader to place at its line.
    pub fn check_include(&self, include: &Path) -> Result<(), String> {
        if self.options.allow_outside_includes {
            return Ok(());
        }
        let Some(root) = &self.root else {
            return Err("the scene's own folder cannot be resolved, so no include is read (pass --allow-outside-includes to read it)".into());
        };
        match include.canonicalize() {
            Ok(c) if c.starts_with(root) => Ok(()),
            Ok(c) => Err(format!(
                "resolves to {}, outside the scene's folder {} (includes must stay inside it; pass --allow-outside-includes to read it)",
                c.display(),
                root.display()
            )),
            Err(e) => Err(format!("cannot be resolved: {e}")),
        }
    }

    /// Refuse `count` primitives of `kind` if their packed GPU array would not fit in one
    /// storage buffer (see [`check_gpu_fit`]); `at` is where the count was learnt.
    pub fn check_gpu_fit(
        &self,
        at: FileLoc,
        what: &str,
        kind: Kind,
        count: u64,
    ) -> Result<(), SceneError> {
        check_gpu_fit(at, what, kind, count, self.options.max_buffer_bytes)
    }
}

impl Default for Load {
    fn default() -> Self {
        Load::new(Path::new("scene"), &LoadOptions::default())
    }
}

/// Refuse `count` primitives of `kind` (`what` names them as the file counted them: "faces",
/// "triangles") when the GPU array of that kind, [`crate::gpu::pack::element_size`] bytes
/// each, would need more than `limit` bytes. Readers call this as soon as they know a count, so
/// that a scene the GPU cannot hold is refused before memory and time are spent on it.
pub fn check_gpu_fit(
    at: FileLoc,
    what: &str,
    kind: Kind,
    count: u64,
    limit: u64,
) -> Result<(), SceneError> {
    let each = crate::gpu::pack::element_size(kind) as u64;
    let need = count.saturating_mul(each);
    if need > limit {
        return Err(SceneError::new(
            at,
            format!(
                "{count} {what} need {need} bytes of GPU {} data ({each} bytes per {}), more than the {limit}-byte storage buffer limit (max_storage_buffer_binding_size; at most {} of them)",
                kind.name(),
                kind.name(),
                limit / each
            ),
        ));
    }
    Ok(())
}

/// Degenerate triangles dropped so far: how many, and the first one's place.
#[derive(Clone, Debug, Default)]
struct Dropped {
    count: u64,
    first: Option<(FileLoc, String)>,
}

/// `bytes` without a leading UTF-8 byte-order mark, which editors on Windows write and which
/// would otherwise glue itself to the first token (an OBJ's first `v` line was dropped, and every
/// index shifted by one). No binary format pinhole reads starts with these bytes.
pub fn skip_bom(bytes: &[u8]) -> &[u8] {
    bytes.strip_prefix(b"\xEF\xBB\xBF").unwrap_or(bytes)
}

/// A reader: parses a file's bytes into a scene (before [`Scene::finish`]'s defaults).
type Reader = fn(&Path, &[u8], &Load) -> Result<Scene, SceneError>;

/// Whether the format at `path` is text, in which a NUL byte cannot occur.
fn is_text(path: &Path) -> bool {
    let ext = path
        .extension()
        .and_then(|e| e.to_str())
        .map(|e| e.to_ascii_lowercase())
        .unwrap_or_default();
    // Not `.gltf`: its JSON parser places a NUL better, and its buffers are read within their
    // declared byteLength anyway.
    matches!(ext.as_str(), "ray" | "obj" | "nff")
}

/// The reader for `path`'s extension.
fn reader_for(path: &Path) -> Result<Reader, SceneError> {
    let ext = path
        .extension()
        .and_then(|e| e.to_str())
        .map(|e| e.to_ascii_lowercase())
        .unwrap_or_default();
    match ext.as_str() {
        "ray" => Ok(ray::parse_with),
        "obj" => Ok(obj::parse_with),
        "nff" => Ok(|path, bytes, _| nff::parse(path, bytes)),
        "ply" => Ok(ply::parse_with),
        // `.ply.gz`, or a bare `.gz`: the PLY reader inflates gzip itself.
        "gz" if matches!(inner_extension(path).as_deref(), None | Some("ply")) => {
            Ok(ply::parse_with)
        }
        "gltf" | "glb" => Ok(gltf::parse_with),
        _ => Err(SceneError::file(
            path,
            format!(
                "unknown scene format `.{ext}` (pinhole reads .ray, .nff, .obj, .ply, .ply.gz, .gltf and .glb)"
            ),
        )),
    }
}

/// The extension under a compression suffix: `ply` for `dragon.ply.gz`.
fn inner_extension(path: &Path) -> Option<String> {
    Path::new(path.file_stem()?)
        .extension()
        .and_then(|e| e.to_str())
        .map(|e| e.to_ascii_lowercase())
}

/// One primitive: its shape and its material.
#[derive(Clone, Debug, PartialEq)]
pub struct Shape {
    /// The shape.
    pub geometry: Geometry,
    /// Index into [`Scene::materials`].
    pub material: u32,
    /// Where the scene's text defines it (`.ray`, NFF, OBJ); `None` for binary formats, glTF and
    /// generated scenes. The viewer's pick shows it.
    pub source: Option<Source>,
}

/// The file and line that define a primitive.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Source {
    /// The file: the scene's own, or the `.ray` file it includes the primitive from.
    pub file: std::sync::Arc<Path>,
    /// 1-based line of the statement (for OBJ, of the face a triangle comes from).
    pub line: u32,
}

impl std::fmt::Display for Source {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}:{}", self.file.display(), self.line)
    }
}

/// A whole scene, ready to be cast against.
#[derive(Clone, Debug)]
pub struct Scene {
    /// The file it was read from.
    pub path: PathBuf,
    /// The file's camera, or one that frames the scene's bounds.
    pub camera: Camera,
    /// Whether the camera came from the file (false: framed automatically).
    pub camera_from_file: bool,
    /// Colour of rays that hit nothing.
    pub background: DVec3,
    /// Global ambient light.
    pub ambient: DVec3,
    /// Light sources.
    pub lights: Vec<Light>,
    /// Materials; shapes refer to them by index. Never empty.
    pub materials: Vec<Material>,
    /// The primitives, in file order (that order is the primitive index).
    pub shapes: Vec<Shape>,
    /// What the reader ignored or repaired, with where.
    pub warnings: Vec<Warning>,
    /// The image size the file asks for (NFF's `resolution`), if it does.
    pub resolution: Option<(u32, u32)>,
    /// Degenerate triangles the readers dropped, reported once when loading finishes.
    dropped: Dropped,
}

impl Scene {
    /// Read a scene, choosing the reader by the file extension; `gen:NAME` is a scene made by
    /// code ([`generated`]).
    pub fn load(path: &Path) -> Result<Scene, SceneError> {
        Self::load_with(path, &LoadOptions::default())
    }

    /// [`Scene::load`] with options (includes outside the scene's folder, the GPU buffer limit).
    pub fn load_with(path: &Path, options: &LoadOptions) -> Result<Scene, SceneError> {
        if let Some(generated) = generated::scene(path) {
            return generated;
        }
        let reader = reader_for(path)?;
        let bytes = if is_text(path) {
            read_text_file(path)?
        } else {
            read_file(path)?
        };
        let mut scene = reader(path, skip_bom(&bytes), &Load::new(path, options))?;
        scene.check_gpu_fit(options)?;
        scene.finish()?;
        Ok(scene)
    }

    /// Parse a scene from bytes already in memory, as if read from `path` (whose extension picks
    /// the reader and whose folder is where includes and MTL files are looked for). This is what
    /// the fuzz targets call.
    pub fn from_bytes(path: &Path, bytes: &[u8]) -> Result<Scene, SceneError> {
        Self::from_bytes_with(path, bytes, &LoadOptions::default())
    }

    /// [`Scene::from_bytes`] with options.
    pub fn from_bytes_with(
        path: &Path,
        bytes: &[u8],
        options: &LoadOptions,
    ) -> Result<Scene, SceneError> {
        let load = Load::new(path, options);
        let mut scene = reader_for(path)?(path, skip_bom(bytes), &load)?;
        scene.check_gpu_fit(options)?;
        scene.finish()?;
        Ok(scene)
    }

    /// An empty scene with the format-neutral defaults, for readers to fill in.
    pub fn empty(path: &Path) -> Scene {
        Scene {
            path: path.to_path_buf(),
            camera: Camera::new(
                DVec3::new(0.0, 0.0, 5.0),
                DVec3::NEG_Z,
                DVec3::Y,
                40f64.to_radians(),
                FovSpan::Edges,
            )
            .expect("constant camera is valid"),
            camera_from_file: false,
            background: DVec3::ZERO,
            ambient: DVec3::ZERO,
            lights: Vec::new(),
            materials: Vec::new(),
            shapes: Vec::new(),
            warnings: Vec::new(),
            resolution: None,
            dropped: Dropped::default(),
        }
    }

    /// Note a degenerate triangle or polygon (see [`Geometry::is_degenerate`]) that a reader
    /// dropped, at `loc` (`item` names it further where the location cannot, as in glTF).
    /// Loading reports them all in one warning with the first one's place.
    pub fn drop_degenerate(&mut self, loc: impl FnOnce() -> (FileLoc, String)) {
        if self.dropped.first.is_none() {
            self.dropped.first = Some(loc());
        }
        self.dropped.count += 1;
    }

    /// How many degenerate shapes the readers dropped.
    pub fn dropped_degenerate(&self) -> u64 {
        self.dropped.count
    }

    /// Push `shape`, or drop it with [`Scene::drop_degenerate`] if it is degenerate.
    pub fn push_shape(&mut self, shape: Shape, loc: impl FnOnce() -> (FileLoc, String)) {
        if shape.geometry.is_degenerate() {
            self.drop_degenerate(loc);
        } else {
            self.shapes.push(shape);
        }
    }

    /// Every kind's GPU array fits in one storage buffer: a backstop for what the readers do not
    /// check while they read (instanced `.ray` and glTF scenes; meshes are checked earlier).
    fn check_gpu_fit(&self, options: &LoadOptions) -> Result<(), SceneError> {
        for (kind, n) in self.kind_counts() {
            let what = format!("{}s", kind.name());
            check_gpu_fit(
                FileLoc::file(&self.path),
                &what,
                kind,
                n as u64,
                options.max_buffer_bytes,
            )?;
        }
        Ok(())
    }

    /// Checks and defaults that every reader needs: a material, a camera, some light.
    fn finish(&mut self) -> Result<(), SceneError> {
        const WHAT: &str = "zero area: collinear or repeated corners, or a non-finite coordinate";
        if self.shapes.is_empty() {
            let why = match &self.dropped.first {
                Some((loc, item)) => format!(
                    ": all {} of its triangles and polygons are degenerate ({WHAT}); the first at {loc}{}",
                    self.dropped.count,
                    if item.is_empty() {
                        String::new()
                    } else {
                        format!(", {item}")
                    }
                ),
                None => String::new(),
            };
            return Err(SceneError::file(
                &self.path,
                format!("the scene has no shapes to render{why}"),
            ));
        }
        if let Some((loc, item)) = self.dropped.first.clone() {
            let n = self.dropped.count;
            self.warn(
                loc,
                format!(
                    "{n} degenerate triangle{s} or polygon{s} ({WHAT}) dropped; this is the first{}",
                    if item.is_empty() { String::new() } else { format!(", {item}") },
                    s = if n == 1 { "" } else { "s" },
                ),
            );
        }
        // Transforms can overflow what each number in the file kept finite (a scale of 1e200
        // on a vertex at 1e200), and the GPU computes in f32: refuse what cannot be framed or
        // uploaded rather than render NaN.
        let b = self.bounds();
        let reach = b.min.abs().max(b.max.abs()).max_element();
        // Empty bounds (only planes, which are unbounded and left out) have nothing to check.
        if !b.is_empty() && (reach.is_nan() || reach > f32::MAX as f64) {
            return Err(SceneError::file(
                &self.path,
                format!(
                    "the scene reaches coordinate {reach:e} (after its transforms), beyond the f32 range (±{:e}) the GPU computes in",
                    f32::MAX
                ),
            ));
        }
        if self.materials.is_empty() {
            self.materials.push(Material::default());
        }
        if let Some(bad) = self
            .shapes
            .iter()
            .position(|s| s.material as usize >= self.materials.len())
        {
            return Err(SceneError::file(
                &self.path,
                format!(
                    "shape {bad} refers to material {} of {}",
                    self.shapes[bad].material,
                    self.materials.len()
                ),
            ));
        }
        if !self.camera_from_file {
            self.camera = self.framing_camera();
        }
        if self.lights.is_empty() {
            // A key light over the default camera's left shoulder, so unlit formats (OBJ) show shape.
            let c = self.framing_camera();
            let direction = (c.towards - 0.6 * c.up + 0.5 * c.right()).normalize();
            self.lights.push(Light::Directional {
                direction,
                color: DVec3::splat(0.9),
            });
            if self.ambient == DVec3::ZERO {
                self.ambient = DVec3::splat(0.25);
            }
            log::info!(
                "{}: no lights in the scene; added a directional key light and ambient {}",
                self.path.display(),
                self.ambient.x
            );
        }
        Ok(())
    }

    /// The scene moved by `by` in f64: shapes, lights and the camera, so that every image is
    /// the same (`--offset`; the precision strategies rebase with it).
    pub fn translate(&mut self, by: DVec3) {
        let m = glam::DAffine3::from_translation(by);
        for s in &mut self.shapes {
            s.geometry = s.geometry.transformed(&m);
        }
        for l in &mut self.lights {
            l.translate(by);
        }
        self.camera.eye += by;
    }

    /// Scale the scene about the origin by `factor`: shapes, lights (their attenuation so
    /// that they light as before) and the camera's eye. For a power of two, exact in f64.
    pub fn scale(&mut self, factor: f64) {
        let m = glam::DAffine3::from_scale(DVec3::splat(factor));
        for s in &mut self.shapes {
            s.geometry = s.geometry.transformed(&m);
        }
        for l in &mut self.lights {
            if let Light::Point {
                position,
                attenuation,
                ..
            }
            | Light::Spot {
                position,
                attenuation,
                ..
            } = l
            {
                *position *= factor;
                // a + b·d + c·d² at the scaled distance d·factor gives what it gave at d.
                *attenuation = DVec3::new(
                    attenuation.x,
                    attenuation.y / factor,
                    attenuation.z / (factor * factor),
                );
            }
        }
        self.camera.eye *= factor;
    }

    /// A copy moved by `by` (see [`Scene::translate`]).
    pub fn translated(&self, by: DVec3) -> Scene {
        let mut s = self.clone();
        s.translate(by);
        s
    }

    /// The bounds of all bounded shapes (planes are infinite and left out).
    pub fn bounds(&self) -> Aabb {
        self.shapes
            .iter()
            .filter(|s| s.geometry.kind().bounded())
            .fold(Aabb::EMPTY, |b, s| b.union(&s.geometry.bounds()))
    }

    /// A camera that looks at the whole scene from the front (+z), slightly above and to the right.
    pub fn framing_camera(&self) -> Camera {
        let b = self.bounds();
        let (center, half_diagonal) = if !b.is_empty() && b.min.is_finite() && b.max.is_finite() {
            (b.center(), b.diagonal().length() * 0.5)
        } else {
            // Only unbounded shapes (or overflowing ones, which `finish` refuses): frame the box
            // from -1 to 1.
            (DVec3::ZERO, 3f64.sqrt())
        };
        // The floor is relative to where the scene is, so that a speck far from the origin still
        // leaves the eye a representable distance away from what it looks at (an absolute floor
        // vanished into the rounding of a point at 1e37, and the view direction with it).
        let radius = half_diagonal
            .max(1e-6)
            .max(center.abs().max_element() * 1e-6);
        let fov = 40f64.to_radians();
        let dist = radius / (fov * 0.5).sin() * 1.05;
        let dir = DVec3::new(0.35, 0.3, 1.0).normalize();
        Camera::look_at(center + dir * dist, center, DVec3::Y, fov).unwrap_or_else(|_| {
            // Only bounds beyond anything `finish` accepts get here.
            Camera::look_at(dir * 4.0, DVec3::ZERO, DVec3::Y, fov)
                .expect("constant camera is valid")
        })
    }

    /// [`Scene::kind_counts`] by kind name, for reports.
    pub fn kinds_by_name(&self) -> std::collections::BTreeMap<String, usize> {
        self.kind_counts()
            .iter()
            .map(|(k, n)| (k.name().to_string(), *n))
            .collect()
    }

    /// How many primitives of each kind, in [`Kind::ALL`] order (kinds with none left out).
    pub fn kind_counts(&self) -> Vec<(Kind, usize)> {
        Kind::ALL
            .iter()
            .map(|&k| {
                (
                    k,
                    self.shapes
                        .iter()
                        .filter(|s| s.geometry.kind() == k)
                        .count(),
                )
            })
            .filter(|&(_, n)| n > 0)
            .collect()
    }

    /// Record a warning and log it.
    pub fn warn(&mut self, loc: FileLoc, message: impl Into<String>) {
        let w = Warning {
            loc,
            message: message.into(),
        };
        log::warn!("{w}");
        self.warnings.push(w);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn camera_rays_follow_the_lecture() {
        let c = Camera::look_at(DVec3::ZERO, DVec3::NEG_Z, DVec3::Y, 90f64.to_radians()).unwrap();
        let f = c.frame(2, 2);
        // With 2 rows and θ = 45°, pixel centres sit at ±0.5 on a film of half height 1.
        let d = f.direction(1, 0);
        let e = DVec3::new(0.5, 0.5, -1.0).normalize();
        assert!((d - e).length() < 1e-15, "{d} {e}");
    }

    #[test]
    fn nff_angle_spans_pixel_centres() {
        let c = Camera::new(
            DVec3::ZERO,
            DVec3::NEG_Z,
            DVec3::Y,
            90f64.to_radians(),
            FovSpan::PixelCenters,
        )
        .unwrap();
        let f = c.frame(3, 3);
        // The top row's centre is exactly 45° up.
        let d = f.direction(1, 0);
        assert!((d.y / -d.z - 1.0).abs() < 1e-14);
    }

    #[test]
    fn degenerate_cameras_are_errors() {
        assert!(Camera::look_at(DVec3::ZERO, DVec3::ZERO, DVec3::Y, 1.0).is_err());
        assert!(Camera::look_at(DVec3::ZERO, DVec3::Y, DVec3::Y, 1.0).is_err());
        assert!(Camera::look_at(DVec3::ZERO, DVec3::X, DVec3::Y, 0.0).is_err());
        assert!(Camera::look_at(DVec3::ZERO, DVec3::X, DVec3::Y, f64::NAN).is_err());
    }
}
