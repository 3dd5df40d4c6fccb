//! Writing images: PNG colour, and the AOVs as 32-bit float OpenEXR.

use crate::error::Error;
use crate::gpu::layout::GpuAov;
use std::path::Path;

fn out_err(path: &Path, e: impl std::fmt::Display) -> Error {
    Error::Output {
        path: path.to_path_buf(),
        message: e.to_string(),
    }
}

/// Write rgba8 pixels as a PNG.
pub fn write_png(path: &Path, width: u32, height: u32, rgba: &[u8]) -> Result<(), Error> {
    image::save_buffer(path, rgba, width, height, image::ExtendedColorType::Rgba8)
        .map_err(|e| out_err(path, e))
}

/// Write `DIR/depth.exr` (channel Z: t along the unit ray, +∞ for misses), `DIR/normal.exr`
/// (R, G, B = normal x, y, z) and `DIR/primitive.exr` (channel Y: the scene primitive index as a
/// float, −1 for misses).
pub fn write_aovs(
    dir: &Path,
    width: u32,
    height: u32,
    aov: &[GpuAov],
    ids: &[u32],
) -> Result<(), Error> {
    use exr::prelude::*;
    std::fs::create_dir_all(dir).map_err(|e| out_err(dir, e))?;
    let w = width as usize;
    let at = |p: Vec2<usize>| p.1 * w + p.0;

    let depth = dir.join("depth.exr");
    let image = Image::from_channels(
        (width as usize, height as usize),
        SpecificChannels::build()
            .with_channel("Z")
            .with_pixel_fn(|p| (aov[at(p)].t,)),
    );
    image
        .write()
        .to_file(&depth)
        .map_err(|e| out_err(&depth, e))?;

    let normal = dir.join("normal.exr");
    write_rgb_file(&normal, w, height as usize, |x, y| {
        let n = aov[y * w + x].normal;
        (n[0], n[1], n[2])
    })
    .map_err(|e| out_err(&normal, e))?;

    let prim = dir.join("primitive.exr");
    let image = Image::from_channels(
        (width as usize, height as usize),
        SpecificChannels::build()
            .with_channel("Y")
            .with_pixel_fn(|p| {
                let id = ids[at(p)];
                (if id == u32::MAX { -1.0f32 } else { id as f32 },)
            }),
    );
    image
        .write()
        .to_file(&prim)
        .map_err(|e| out_err(&prim, e))?;
    Ok(())
}

/// Read a one-channel float EXR written by [`write_aovs`]: (width, height, values).
pub fn read_exr_channel(path: &Path, channel: &str) -> Result<(usize, usize, Vec<f32>), Error> {
    use exr::prelude::*;
    let image = read()
        .no_deep_data()
        .largest_resolution_level()
        .all_channels()
        .first_valid_layer()
        .all_attributes()
        .from_file(path)
        .map_err(|e| out_err(path, e))?;
    let layer = &image.layer_data;
    let size = layer.size;
    let ch = layer
        .channel_data
        .list
        .iter()
        .find(|c| c.name == *channel)
        .ok_or_else(|| out_err(path, format!("no channel {channel}")))?;
    let values: Vec<f32> = ch.sample_data.values_as_f32().collect();
    Ok((size.0, size.1, values))
}
