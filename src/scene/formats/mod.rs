//! The scene readers, one module per file format, and the tokenizer the text formats share.
//!
//! Each reader turns a file's bytes into a [`Scene`]; what they have in common (reading regular
//! files only, skipping a byte-order mark, the limits on counts) lives in [`super`], so that
//! `src/scene/` shows the model and this folder the formats.

pub mod gltf;
pub mod nff;
pub mod obj;
pub mod ply;
pub mod ray;
pub mod tokens;

// The readers name the model as `super::…`, as they did when they sat beside it.
use super::{
    Camera, FovSpan, Geometry, Kind, Light, Load, Material, Scene, Shape, Source,
    is_degenerate as is_degenerate_polygon, read_text_file, skip_bom,
};
