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

    // The exr crate compresses blocks on several threads and, with its default line order
    // ("unspecified"), writes them as they finish: the same image then gives different bytes
    // from run to run. Increasing order sorts them, so that an AOV file is reproducible.
    let encoding = Encoding {
        line_order: LineOrder::Increasing,
        ..Encoding::FAST_LOSSLESS
    };

    let depth = dir.join("depth.exr");
    Image::from_encoded_channels(
        (w, height as usize),
        encoding,
        SpecificChannels::build()
            .with_channel("Z")
            .with_pixel_fn(|p| (aov[at(p)].t,)),
    )
    .write()
    .to_file(&depth)
    .map_err(|e| out_err(&depth, e))?;

    let normal = dir.join("normal.exr");
    Image::from_encoded_channels(
        (w, height as usize),
        encoding,
        SpecificChannels::rgb(|p: Vec2<usize>| {
            let n = aov[at(p)].normal;
            (n[0], n[1], n[2])
        }),
    )
    .write()
    .to_file(&normal)
    .map_err(|e| out_err(&normal, e))?;

    let prim = dir.join("primitive.exr");
    Image::from_encoded_channels(
        (w, height as usize),
        encoding,
        SpecificChannels::build()
            .with_channel("Y")
            .with_pixel_fn(|p| {
                let id = ids[at(p)];
                (if id == u32::MAX { -1.0f32 } else { id as f32 },)
            }),
    )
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

#[cfg(test)]
mod tests {
    use super::*;

    /// The same AOVs give the same files, byte for byte (the exr crate compresses on several
    /// threads), and read back as written.
    #[test]
    fn aov_files_are_reproducible() {
        let (w, h) = (301u32, 203u32);
        let n = (w * h) as usize;
        let aov: Vec<GpuAov> = (0..n)
            .map(|i| GpuAov {
                normal: [(i % 7) as f32 / 7.0, (i % 13) as f32 / 13.0, 1.0],
                t: if i % 5 == 0 {
                    f32::INFINITY
                } else {
                    i as f32 * 0.25
                },
            })
            .collect();
        let ids: Vec<u32> = (0..n as u32).map(|i| i % 1000).collect();
        let dirs = [tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap()];
        for d in &dirs {
            write_aovs(d.path(), w, h, &aov, &ids).unwrap();
        }
        for name in ["depth.exr", "normal.exr", "primitive.exr"] {
            let a = std::fs::read(dirs[0].path().join(name)).unwrap();
            let b = std::fs::read(dirs[1].path().join(name)).unwrap();
            assert!(
                a == b,
                "{name} differs between two writes of the same image"
            );
        }
        let (rw, rh, z) = read_exr_channel(&dirs[0].path().join("depth.exr"), "Z").unwrap();
        assert_eq!((rw, rh), (w as usize, h as usize));
        assert!(
            z.iter()
                .zip(&aov)
                .all(|(z, a)| z.to_bits() == a.t.to_bits())
        );
    }
}
