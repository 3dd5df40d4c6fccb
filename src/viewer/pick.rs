//! Picking: a left click in the 3D area casts one probe ray through the clicked pixel of the
//! image on screen, with the probe kernel ([`Renderer::probe`](crate::gpu::renderer::Renderer::probe))
//! and the ray the render kernel casts through that pixel ([`pixel_ray`]), and the panel shows
//! what it hit. The primitive index is the one `pinhole render --aov-dir`'s `primitive.exr`
//! holds for that pixel.

use super::*;
use crate::reference::pixel_ray;

/// What the probe ray through one pixel of the image on screen hit.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Pick {
    /// The pixel, in the cast image (column, row from the top left).
    pub pixel: [u32; 2],
    /// The cast image's size, which the pixel is in.
    pub image_size: [u32; 2],
    /// The hit, or `None` for a miss.
    pub hit: Option<PickHit>,
    /// The ray's traversal cost, as `render --stats` counts it per pixel.
    pub cost: PickCost,
}

/// What the pick ray cost the traversal (the render kernel's counters, for this one ray).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize)]
pub struct PickCost {
    /// Structure nodes (or cells) visited.
    pub steps: u32,
    /// Primitive intersection tests.
    pub tests: u32,
    /// Deepest traversal stack.
    pub stack: u32,
}

/// A picked surface point.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct PickHit {
    /// The scene primitive's index (as in `primitive.exr`).
    pub index: u32,
    /// Its kind ("triangle", "sphere", …).
    pub kind: &'static str,
    /// Distance from the eye along the unit ray.
    pub t: f64,
    /// The hit point, in world coordinates.
    pub point: [f64; 3],
    /// The unit surface normal, not turned towards the eye.
    pub normal: [f32; 3],
    /// `file:line` of the statement that defines it, where the scene's reader knows it (text
    /// formats).
    pub source: Option<String>,
}

impl Pick {
    /// One line for the panel.
    pub fn describe(&self) -> String {
        let [x, y] = self.pixel;
        let c = self.cost;
        let cost = format!(
            "cost {} nodes, {} tests, stack {}",
            c.steps, c.tests, c.stack
        );
        match &self.hit {
            None => format!("pixel ({x}, {y}): nothing (background)\n{cost}"),
            Some(h) => format!(
                "pixel ({x}, {y}): {} #{}{}\nt {:.6}\npoint ({:.5}, {:.5}, {:.5})\nnormal ({:.4}, {:.4}, {:.4})\n{cost}",
                h.kind,
                h.index,
                h.source.as_deref().map_or(String::new(), short_source),
                h.t,
                h.point[0],
                h.point[1],
                h.point[2],
                h.normal[0],
                h.normal[1],
                h.normal[2],
            ),
        }
    }
}

/// `file:line` as the panel shows it: the file's name (the scene's path is shown above it) and
/// the line, on a line of their own.
fn short_source(source: &str) -> String {
    let (file, line) = source.rsplit_once(':').unwrap_or((source, ""));
    let name = Path::new(file)
        .file_name()
        .map_or(file.into(), |n| n.to_string_lossy());
    format!("\n{name}, line {line}")
}

/// The pixel of a `width` × `height` image shown over `area` (physical pixels) under the point
/// `pos` (in points), or `None` outside it.
pub(super) fn pixel_under(
    pos: egui::Pos2,
    ppp: f32,
    area: PixelRect,
    width: u32,
    height: u32,
) -> Option<(u32, u32)> {
    let fx = (f64::from(pos.x * ppp) - f64::from(area.x)) / f64::from(area.width.max(1));
    let fy = (f64::from(pos.y * ppp) - f64::from(area.y)) / f64::from(area.height.max(1));
    if !((0.0..1.0).contains(&fx) && (0.0..1.0).contains(&fy)) {
        return None;
    }
    let x = ((fx * f64::from(width)) as u32).min(width - 1);
    let y = ((fy * f64::from(height)) as u32).min(height - 1);
    Some((x, y))
}

impl Viewer {
    /// Cast the probe ray through pixel (`x`, `y`) of the image `key` describes.
    pub(super) fn pick(&mut self, key: &CastKey, x: u32, y: u32) -> Result<Pick, GpuError> {
        let (x, y) = (x.min(key.width - 1), y.min(key.height - 1));
        let frame = key.camera.frame(key.width, key.height);
        let (ray, t0) = pixel_ray(&frame, (y * key.width + x) as usize);
        let caster = &mut self.loaded.caster;
        let gpu_ray = caster
            .scene
            .prepared
            .gpu_ray(ray.origin, ray.dir, f64::INFINITY, false);
        let (aov, ids, costs) = caster.renderer.probe_with_cost(
            &self.rs.device,
            &self.rs.queue,
            &caster.scene,
            &[gpu_ray],
            key.methods,
        )?;
        self.gpu.errors.check("casting the pick ray")?;
        let hit = match (aov.first(), ids.first()) {
            (Some(a), Some(&index)) if index != u32::MAX && a.t.is_finite() => {
                let t = t0 + f64::from(a.t);
                let shape = self.loaded.scene.shapes.get(index as usize);
                let kind = shape.map_or("?", |s| s.geometry.kind().name());
                let source = shape.and_then(|s| s.source.as_ref()).map(|s| s.to_string());
                Some(PickHit {
                    index,
                    kind,
                    source,
                    t,
                    point: (frame.eye + ray.dir * t).to_array(),
                    normal: a.normal,
                })
            }
            _ => None,
        };
        let cost = costs.first().map_or(PickCost::default(), |c| PickCost {
            steps: c[0],
            tests: c[1],
            stack: c[2],
        });
        Ok(Pick {
            pixel: [x, y],
            image_size: [key.width, key.height],
            hit,
            cost,
        })
    }

    /// Pick at (`x`, `y`) of the image on screen and keep the answer for the panel (and the
    /// layout file).
    pub(super) fn pick_shown(&mut self, ctx: &egui::Context, x: u32, y: u32) {
        let Some(key) = self.shown else {
            return;
        };
        match self.pick(&key, x, y) {
            Ok(p) => {
                log::info!("pick: {}", p.describe().replace('\n', ", "));
                self.picked = Some(p);
            }
            Err(e @ GpuError::DeviceLost(_)) => self.device_lost(ctx, e.to_string()),
            Err(e) => self.cast_error = Some(format!("pick failed: {e}")),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pixels_under_the_pointer() {
        let area = PixelRect {
            x: 330,
            y: 0,
            width: 950,
            height: 720,
        };
        // At full scale, one pixel per pixel.
        assert_eq!(
            pixel_under(pos2(330.0, 0.0), 1.0, area, 950, 720),
            Some((0, 0))
        );
        assert_eq!(
            pixel_under(pos2(1279.9, 719.9), 1.0, area, 950, 720),
            Some((949, 719))
        );
        // At half scale, two screen pixels per image pixel.
        assert_eq!(
            pixel_under(pos2(330.0 + 101.0, 51.0), 1.0, area, 475, 360),
            Some((50, 25))
        );
        assert_eq!(pixel_under(pos2(10.0, 10.0), 1.0, area, 950, 720), None);
        assert_eq!(pixel_under(pos2(1280.0, 10.0), 1.0, area, 950, 720), None);
    }
}
