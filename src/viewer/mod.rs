//! The fly-through viewer (`pinhole view`), behind the `viewer` feature.

pub mod camera;
pub mod path;
