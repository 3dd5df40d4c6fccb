//! Writing a [`BenchReport`]: `report.md` (a table per scene, and Embree's figures where
//! `--embree` ran), `results.csv` (a row per scene and configuration), `results.json`
//! (everything), and `speed_vs_error.svg` / `.png` (throughput against error on log axes, one
//! series per scene, the Pareto front joined).

use super::{BenchReport, EmbreeComparison, Row, SceneReport, ShadowTiming};
use crate::error::Error;
use plotters::coord::Shift;
use plotters::prelude::*;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// Error scores below this are drawn at it (log axes have no 0).
pub const PLOT_FLOOR: f64 = 1e-9;

/// The files [`write_all`] writes into its directory.
pub const FILES: [&str; 5] = [
    "report.md",
    "results.csv",
    "results.json",
    "speed_vs_error.svg",
    "speed_vs_error.png",
];

fn output_error(path: &Path, e: impl std::fmt::Display) -> Error {
    Error::Output {
        path: path.to_path_buf(),
        message: e.to_string(),
    }
}

fn write(path: &Path, text: &str) -> Result<(), Error> {
    std::fs::write(path, text).map_err(|e| output_error(path, e))
}

/// Write every file of [`FILES`] into `dir` (created if need be); returns their paths.
pub fn write_all(report: &BenchReport, dir: &Path) -> Result<Vec<PathBuf>, Error> {
    std::fs::create_dir_all(dir).map_err(|e| output_error(dir, e))?;
    let paths: Vec<PathBuf> = FILES.iter().map(|f| dir.join(f)).collect();
    write(&paths[0], &markdown(report))?;
    write(&paths[1], &csv(report))?;
    let json = serde_json::to_string_pretty(report).map_err(|e| output_error(&paths[2], e))?;
    write(&paths[2], &(json + "\n"))?;
    write(
        &paths[3],
        &svg(report).map_err(|e| output_error(&paths[3], e))?,
    )?;
    let (w, h) = PLOT_SIZE;
    let rgb = png_pixels(report).map_err(|e| output_error(&paths[4], e))?;
    image::save_buffer(&paths[4], &rgb, w, h, image::ExtendedColorType::Rgb8)
        .map_err(|e| output_error(&paths[4], e))?;
    Ok(paths)
}

fn sci(x: f64) -> String {
    if x == 0.0 {
        "0".into()
    } else {
        format!("{x:.1e}")
    }
}

/// The table of one scene, in Markdown (also what `pinhole bench` prints).
pub fn scene_table(s: &SceneReport) -> String {
    let mut t = String::new();
    let kinds: Vec<String> = s.kinds.iter().map(|(k, n)| format!("{n} {k}")).collect();
    let _ = writeln!(
        t,
        "### {}\n\n{} primitives ({}), {}×{}; f64 reference {:.0} ms. ★: on the Pareto front.\n",
        s.label,
        s.primitives,
        kinds.join(", "),
        s.width,
        s.height,
        s.reference_ms
    );
    t.push_str(
        "| configuration | Mrays/s (min–max) | build ms | steps/ray | tests/ray | stack (bound) | overflows | agree % | hit≠ | prim≠ | ties | rel t p50 | p99 | max | normal p99 ° | |\n",
    );
    t.push_str("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|\n");
    for r in &s.rows {
        let _ = writeln!(t, "{}", row_cells(r));
    }
    if let Some(r) = s.rows.first()
        && r.timing.culled_pixels > 0
    {
        let pixels = s.width as u64 * s.height as u64;
        let _ = writeln!(
            t,
            "\n{} of the {pixels} pixels ({:.1} %) are written as misses without a cast: they cannot see the scene's bounds, or they lie in a workgroup whose rays all miss every box of a cut through the BVH (`PINHOLE_CULL=0` casts them); the Mrays/s count them as rays.",
            r.timing.culled_pixels,
            100.0 * r.timing.culled_pixels as f64 / pixels as f64
        );
    }
    if let Some(sh) = s.rows.first().and_then(|r| r.shadows.as_ref()) {
        let _ = writeln!(
            t,
            "\nThe rows time primary rays. With shadow rays ({}): {} per frame, {} blocked, {:.2} Mrays/s of pixels; primary rays {:.2} Mrays/s, shadow rays {:.2} Mrays/s (over the time they add).",
            s.rows[0].label,
            sh.rays,
            sh.blocked,
            sh.with.mrays_per_s,
            sh.primary_mrays_per_s,
            sh.shadow_mrays_per_s
        );
    }
    t
}

/// Embree's figures for a scene (`bench --embree`), as `bench` prints them and `report.md`
/// holds them: each mode's rate with pinhole's against it (the median of the rounds' ratios,
/// each of pinhole's base configuration timed between Embree's two modes), Embree as an
/// oracle for the hits, and, with `--embree-occluded`, its any-hit query on the kernel's shadow
/// rays against `shadows`, the kernel's own.
pub fn embree_text(e: &EmbreeComparison, shadows: Option<&ShadowTiming>) -> String {
    let mut t = String::new();
    for r in &e.runs {
        let _ = writeln!(
            t,
            "embree {:<8} {:>8.2} Mrays/s (median of {}, {} threads, build {:.1} ms)   pinhole/embree ×{:.3} (median of the rounds' ×{})",
            r.mode,
            r.median_mrays_per_s,
            r.mrays_per_s.len(),
            r.threads,
            r.build_ms,
            r.median_ratio,
            r.ratios
                .iter()
                .map(|x| format!("{x:.3}"))
                .collect::<Vec<_>>()
                .join(", ×")
        );
    }
    let _ = writeln!(
        t,
        "embree as oracle: hit/miss differ on {} pixels, rel t p50 {:.2e} max {:.2e}",
        e.hit_miss_differ, e.rel_t_p50, e.rel_t_max
    );
    if let Some(o) = &e.occluded {
        let _ = writeln!(
            t,
            "embree occluded: {} shadow rays, {} blocked, {:.2} Mrays/s ({} threads){}",
            o.rays,
            o.blocked,
            o.mrays_per_s,
            o.threads,
            shadows.map_or(String::new(), |sh| format!(
                "; pinhole's kernel: {} rays, {} blocked, {:.2} Mrays/s: pinhole/embree ×{:.3}",
                sh.rays,
                sh.blocked,
                sh.shadow_mrays_per_s,
                sh.shadow_mrays_per_s / o.mrays_per_s
            ))
        );
    }
    t
}

fn row_cells(r: &Row) -> String {
    let (tm, c, e) = (&r.timing, &r.counters, &r.error);
    format!(
        "| {} | {:.2} ({:.2}–{:.2}) | {:.1} | {:.1} | {:.1} | {} ({}) | {} | {:.5} | {} | {} | {} | {} | {} | {} | {:.3} | {} |",
        r.label,
        tm.mrays_per_s,
        tm.mrays_min,
        tm.mrays_max,
        r.build_ms,
        c.steps_mean,
        c.tests_mean,
        c.stack_max,
        c.stack_bound,
        c.stack_overflows,
        e.agree_fraction * 100.0,
        e.hit_mismatches,
        e.prim_mismatches,
        e.ties,
        sci(e.rel_t_p50),
        sci(e.rel_t_p99),
        sci(e.rel_t_max),
        e.normal_p99_deg,
        if r.pareto { "★" } else { "" }
    )
}

/// `report.md`: how it was measured, then a table per scene.
pub fn markdown(r: &BenchReport) -> String {
    let mut t = String::new();
    let runs = r.plan.runs;
    let source = r
        .scenes
        .iter()
        .flat_map(|s| &s.rows)
        .map(|row| format!("{:?}", row.timing.source))
        .next()
        .unwrap_or_default();
    let _ = writeln!(
        t,
        "# pinhole bench\n\nAdapter: {}; {} CPU threads. Each configuration: {} untimed frames, then {} timed ones in each of {} rounds that visit every configuration of the scene in turn; the median over all is reported, with the fastest and slowest frame (GPU time: {source}). \
         Error against the f64 reference: hit≠ where one hits and the other misses, prim≠ where they hit different primitives (ties apart: \
         the same distance within 1e-5), relative t error where both hit the same one. The error score plotted is the larger of the \
         fraction of pixels that disagree and the p99 relative t error.\n",
        r.adapter, r.threads, runs.warmup, runs.repeat, runs.rounds
    );
    for s in &r.scenes {
        t.push_str(&scene_table(s));
        if let Some(e) = &s.embree {
            let shadows = s.rows.first().and_then(|r| r.shadows.as_ref());
            let _ = write!(
                t,
                "\nEmbree 3 on the same rays (`--embree`), pinhole's rate timed again right after it:\n\n```text\n{}```\n",
                embree_text(e, shadows)
            );
        }
        t.push('\n');
    }
    t
}

/// `results.csv`: one line per scene and configuration.
pub fn csv(r: &BenchReport) -> String {
    let mut t = String::from(
        "scene,configuration,accel,triangle,sphere,precision,generic,bvh_max_leaf,width,height,build_ms,compile_ms,time_source,median_ms,min_ms,max_ms,mrays_median,mrays_min,mrays_max,steps_mean,tests_mean,stack_max,stack_bound,stack_overflows,pixels,agree_fraction,hit_mismatches,prim_mismatches,ties,rel_t_p50,rel_t_p99,rel_t_max,normal_p99_deg,error_score,pareto,shadow_rays,shadow_blocked,frame_with_shadows_mrays,shadow_mrays\n",
    );
    let q = |s: &str| format!("\"{}\"", s.replace('"', "\"\""));
    for s in &r.scenes {
        for row in &s.rows {
            let (c, tm, k, e) = (&row.config, &row.timing, &row.counters, &row.error);
            // Shadow rays are timed for the base configuration only; empty elsewhere.
            let shadows = row.shadows.as_ref().map_or(",,,".to_string(), |s| {
                format!(
                    "{},{},{:.4},{:.4}",
                    s.rays, s.blocked, s.with.mrays_per_s, s.shadow_mrays_per_s
                )
            });
            let _ = writeln!(
                t,
                "{},{},{},{},{},{},{},{},{},{},{:.3},{:.3},{:?},{:.4},{:.4},{:.4},{:.4},{:.4},{:.4},{:.3},{:.3},{},{},{},{},{:.9},{},{},{},{:e},{:e},{:e},{:.4},{:e},{},{shadows}",
                q(&s.label),
                q(&row.label),
                c.accel.name(),
                c.triangle.name(),
                c.sphere.name(),
                c.precision,
                c.generic,
                c.bvh_max_leaf,
                s.width,
                s.height,
                row.build_ms,
                tm.compile_ms,
                tm.source,
                tm.median_ms,
                tm.min_ms,
                tm.max_ms,
                tm.mrays_per_s,
                tm.mrays_min,
                tm.mrays_max,
                k.steps_mean,
                k.tests_mean,
                k.stack_max,
                k.stack_bound,
                k.stack_overflows,
                e.pixels,
                e.agree_fraction,
                e.hit_mismatches,
                e.prim_mismatches,
                e.ties,
                e.rel_t_p50,
                e.rel_t_p99,
                e.rel_t_max,
                e.normal_p99_deg,
                row.error_score,
                row.pareto
            );
        }
    }
    t
}

/// Pixel size of the plot.
pub const PLOT_SIZE: (u32, u32) = (1100, 700);

fn register_font() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        // Text is laid out (both files) and drawn (the PNG) with ab_glyph from this font,
        // egui's (Ubuntu Font Licence), so that no system font is needed.
        let _ = plotters::style::register_font(
            "sans-serif",
            FontStyle::Normal,
            epaint_default_fonts::UBUNTU_LIGHT,
        );
    });
}

fn draw<DB: DrawingBackend>(root: DrawingArea<DB, Shift>, r: &BenchReport) -> Result<(), String> {
    let e = |e: DrawingAreaErrorKind<DB::ErrorType>| e.to_string();
    root.fill(&WHITE).map_err(e)?;
    let points = || {
        r.scenes
            .iter()
            .flat_map(|s| &s.rows)
            .map(|row| (row.error_score.max(PLOT_FLOOR), row.timing.mrays_per_s))
    };
    let (mut x0, mut x1, mut y0, mut y1) = (f64::INFINITY, 0.0f64, f64::INFINITY, 0.0f64);
    for (x, y) in points() {
        x0 = x0.min(x);
        x1 = x1.max(x);
        y0 = y0.min(y);
        y1 = y1.max(y);
    }
    if !(x0.is_finite() && y0.is_finite() && y0 > 0.0) {
        (x0, x1, y0, y1) = (PLOT_FLOOR, 1.0, 0.1, 10.0);
    }
    let x_range = (x0 / 3.0).max(PLOT_FLOOR * 0.5)..(x1 * 3.0).min(2.0);
    let y_range = y0 / 1.5..y1 * 1.5;
    let mut chart = ChartBuilder::on(&root)
        .caption(
            "pinhole: throughput against error (filled: Pareto front)",
            ("sans-serif", 22),
        )
        .margin(14)
        .x_label_area_size(50)
        .y_label_area_size(70)
        .build_cartesian_2d(x_range.log_scale(), y_range.log_scale())
        .map_err(e)?;
    chart
        .configure_mesh()
        .x_desc("error: max(fraction of pixels that disagree, p99 relative t error)")
        .y_desc("Mrays/s (median frame)")
        .x_label_formatter(&|x| format!("{x:.0e}"))
        .y_label_formatter(&|y| format!("{y:.3}"))
        .label_style(("sans-serif", 14))
        .draw()
        .map_err(e)?;
    for (i, s) in r.scenes.iter().enumerate() {
        let color = Palette99::pick(i).to_rgba();
        let at = |row: &Row| (row.error_score.max(PLOT_FLOOR), row.timing.mrays_per_s);
        chart
            .draw_series(s.rows.iter().map(|row| {
                if row.pareto {
                    Circle::new(at(row), 5, color.filled())
                } else {
                    Circle::new(at(row), 4, color.stroke_width(1))
                }
            }))
            .map_err(e)?
            .label(s.label.clone())
            .legend(move |(x, y)| Circle::new((x + 10, y), 5, color.filled()));
        let mut front: Vec<(f64, f64)> = s.rows.iter().filter(|r| r.pareto).map(at).collect();
        front.sort_by(|a, b| a.0.total_cmp(&b.0));
        chart
            .draw_series(LineSeries::new(front, color.stroke_width(2)))
            .map_err(e)?;
        // Name the configurations on the front, so that the plot says what to pick.
        chart
            .draw_series(s.rows.iter().filter(|r| r.pareto).map(|row| {
                Text::new(
                    format!(" {}", row.label),
                    at(row),
                    ("sans-serif", 12).into_font().color(&color),
                )
            }))
            .map_err(e)?;
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::LowerRight)
        .label_font(("sans-serif", 14))
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .draw()
        .map_err(e)?;
    root.present().map_err(e)
}

/// The plot as SVG text.
pub fn svg(r: &BenchReport) -> Result<String, String> {
    register_font();
    let mut out = String::new();
    {
        let root = SVGBackend::with_string(&mut out, PLOT_SIZE).into_drawing_area();
        draw(root, r)?;
    }
    Ok(out)
}

/// The plot as RGB8 pixels of [`PLOT_SIZE`].
pub fn png_pixels(r: &BenchReport) -> Result<Vec<u8>, String> {
    register_font();
    let (w, h) = PLOT_SIZE;
    let mut buf = vec![255u8; (w * h * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        draw(root, r)?;
    }
    Ok(buf)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bench::{EmbreeRun, KernelTiming};
    use crate::gpu::renderer::TimeSource;

    /// The ratio is the median of the rounds' ratios, each pinhole's rate in that round over
    /// the mode's run beside it (not one median over the other), a line a mode, as `report.md`
    /// and `bench`'s output both carry it.
    #[test]
    fn embree_text_gives_each_mode_its_ratio() {
        let rounds = |rates: &[f64]| rates.iter().map(|&r| (r, 80.0)).collect::<Vec<_>>();
        // pinhole at 40, 30 and 60 Mrays/s in its three rounds.
        let pin = [40.0, 30.0, 60.0];
        let single = EmbreeRun::from_rounds("single", &rounds(&[40.0, 50.0, 60.0]), &pin, 2);
        // Ratios 1.0, 0.6, 1.0: the median 1.0, where the medians' ratio would say 0.8.
        assert_eq!(single.ratios, vec![1.0, 0.6, 1.0]);
        assert_eq!(single.median_mrays_per_s, 50.0);
        let packet = EmbreeRun::from_rounds("packet8", &rounds(&[80.0, 60.0, 120.0]), &pin, 2);
        let e = EmbreeComparison {
            runs: vec![single, packet],
            pinhole_again: KernelTiming {
                kernel: "k".into(),
                compile_ms: 0.0,
                source: TimeSource::Timestamps,
                frames_ms: vec![50.0],
                median_ms: 50.0,
                min_ms: 50.0,
                max_ms: 50.0,
                mrays_per_s: 40.0,
                mrays_min: 40.0,
                mrays_max: 40.0,
                culled_pixels: 0,
            },
            hit_miss_differ: 3,
            rel_t_p50: 8.3e-8,
            rel_t_max: 0.2,
            occluded: None,
        };
        let t = embree_text(&e, None);
        let lines: Vec<&str> = t.lines().collect();
        assert_eq!(lines.len(), 3, "{t}");
        assert!(
            lines[0].starts_with("embree single      50.00 Mrays/s (median of 3, 2 threads")
                && lines[0].ends_with(
                    "pinhole/embree ×1.000 (median of the rounds' ×1.000, ×0.600, ×1.000)"
                ),
            "{t}"
        );
        assert!(
            lines[1]
                .ends_with("pinhole/embree ×0.500 (median of the rounds' ×0.500, ×0.500, ×0.500)"),
            "{t}"
        );
        assert!(lines[2].contains("hit/miss differ on 3 pixels"), "{t}");
    }
}
