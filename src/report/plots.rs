//! PNG plots like the paper's Figs. 12-26: position trajectories against ground truth, and the orientation
//! and position errors over time, for the validation part of the split with the most training data.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use anyhow::{Context, Result, anyhow, bail};
use millpose_core::eval::MethodResult;
use millpose_core::eval::metric::axis_errors;
use millpose_core::pose::{MM_PER_M, XyzRpy};
use plotters::prelude::*;

use super::ProcessResults;

const SIZE: (u32, u32) = (1400, 1000);
/// Font files tried for the labels, after `$MILLPOSE_FONT`.
const FONT_CANDIDATES: [&str; 4] = [
    "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/TTF/DejaVuSans.ttf",
    "/usr/share/fonts/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/truetype/liberation/LiberationSans-Regular.ttf",
];

/// Writes the plots of every process into `dir`; returns the files written.
pub fn write_all(dir: &Path, reports: &[ProcessResults]) -> Result<Vec<PathBuf>> {
    ensure_font()?;
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let mut written = Vec::new();
    for report in reports {
        let path = dir.join(format!("{}_position.png", report.process));
        position_plot(&path, report).with_context(|| format!("writing {}", path.display()))?;
        written.push(path);
        let path = dir.join(format!("{}_orientation_error.png", report.process));
        axis_error_plot(&path, report, 3, ["roll", "pitch", "yaw"], "deg")
            .with_context(|| format!("writing {}", path.display()))?;
        written.push(path);
        let path = dir.join(format!("{}_position_error.png", report.process));
        axis_error_plot(&path, report, 0, ["x", "y", "z"], "mm")
            .with_context(|| format!("writing {}", path.display()))?;
        written.push(path);
    }
    Ok(written)
}

/// Registers a system font for the labels once per process.
pub fn ensure_font() -> Result<()> {
    static FONT: OnceLock<Result<(), String>> = OnceLock::new();
    FONT.get_or_init(|| {
        let from_env = std::env::var("MILLPOSE_FONT").ok();
        let candidates = from_env.iter().map(String::as_str).chain(FONT_CANDIDATES);
        for candidate in candidates {
            if let Ok(bytes) = std::fs::read(candidate) {
                // The font lives as long as the process; plotters needs 'static bytes.
                let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
                if plotters::style::register_font("sans-serif", FontStyle::Normal, bytes).is_ok() {
                    return Ok(());
                }
            }
        }
        Err("no TrueType font found for the plot labels: install fonts-dejavu-core (Debian, Ubuntu) or \
             set MILLPOSE_FONT=/path/to/font.ttf"
            .to_string())
    })
    .clone()
    .map_err(|e| anyhow!(e))
}

/// The split the plots show: the one trained on the most rows.
fn plotted_split(m: &MethodResult) -> Option<&millpose_core::eval::SplitResult> {
    m.splits.iter().max_by_key(|s| s.train_rows)
}

/// A drawing area of a PNG plot.
pub type Canvas<'a> = DrawingArea<BitMapBackend<'a>, plotters::coord::Shift>;

/// A white canvas of `size` pixels for `path` with `title` across its top in `font_px` type; returns the
/// whole canvas (to present once drawn) and the area below the title.
pub fn titled_canvas<'a>(
    path: &'a Path,
    size: (u32, u32),
    title: &str,
    font_px: u32,
) -> Result<(Canvas<'a>, Canvas<'a>)> {
    let root = BitMapBackend::new(path, size).into_drawing_area();
    root.fill(&WHITE)?;
    let (top, body) = root.split_vertically(40);
    top.draw_text(title, &("sans-serif", font_px).into_text_style(&top), (20, 10))?;
    Ok((root, body))
}

/// The colour of `name` (a method, or `truth`) as everywhere else.
pub fn color(name: &str) -> RGBColor {
    let [r, g, b] = super::colour(name);
    RGBColor(r, g, b)
}

fn bounds(series: &[Vec<(f64, f64)>]) -> (f64, f64) {
    let (lo, hi) = series
        .iter()
        .flatten()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), &(_, y)| (lo.min(y), hi.max(y)));
    if !(lo.is_finite() && hi.is_finite()) {
        return (-1.0, 1.0);
    }
    let pad = ((hi - lo) * 0.05).max(1e-6);
    (lo - pad, hi + pad)
}

fn position_plot(path: &Path, report: &ProcessResults) -> Result<()> {
    let Some(first) = report.methods.first().and_then(plotted_split) else { bail!("no split to plot") };
    let start = first.train_rows;
    let period = report.recording.sample_period_secs;
    let time = |i: usize| (start + i) as f64 * period;
    let truth: Vec<XyzRpy> = report.recording.samples[start..].iter().map(|s| s.truth).collect();
    let title = format!(
        "{}: position against ground truth, validation after {:.0} % training",
        report.process,
        first.train_fraction * 100.0
    );
    let (root, body) = titled_canvas(path, SIZE, &title, 24)?;
    for (axis, area) in body.split_evenly((3, 1)).iter().enumerate() {
        let truth_line: Vec<(f64, f64)> =
            truth.iter().enumerate().map(|(i, p)| (time(i), p.position_m[axis] * MM_PER_M)).collect();
        let mut lines = vec![("truth".to_string(), color("truth"), truth_line)];
        for m in &report.methods {
            if let Some(split) = plotted_split(m) {
                let line = split
                    .estimates
                    .iter()
                    .enumerate()
                    .map(|(i, p)| (time(i), p.position_m[axis] * MM_PER_M))
                    .collect();
                lines.push((m.method.to_string(), color(m.method.name()), line));
            }
        }
        let axis_name = ["X", "Y", "Z"][axis];
        draw_panel(area, &format!("{axis_name} (mm)"), &lines)?;
    }
    root.present()?;
    Ok(())
}

fn axis_error_plot(
    path: &Path,
    report: &ProcessResults,
    first_axis: usize,
    names: [&str; 3],
    unit: &str,
) -> Result<()> {
    let kind = if first_axis == 0 { "position" } else { "orientation" };
    let title = format!("{}: {kind} errors (estimate - truth) on the validation part", report.process);
    let (root, body) = titled_canvas(path, SIZE, &title, 24)?;
    let period = report.recording.sample_period_secs;
    for (k, area) in body.split_evenly((3, 1)).iter().enumerate() {
        let mut lines = Vec::new();
        for m in &report.methods {
            let Some(split) = plotted_split(m) else { continue };
            let truth = &report.recording.samples[split.train_rows..];
            let line = split
                .estimates
                .iter()
                .zip(truth)
                .enumerate()
                .map(|(i, (e, t))| {
                    ((split.train_rows + i) as f64 * period, axis_errors(e, &t.truth)[first_axis + k])
                })
                .collect();
            lines.push((m.method.to_string(), color(m.method.name()), line));
        }
        draw_panel(area, &format!("{} error ({unit})", names[k]), &lines)?;
    }
    root.present()?;
    Ok(())
}

type Area<'a> = DrawingArea<BitMapBackend<'a>, plotters::coord::Shift>;
/// A named, coloured line of (time s, value) points.
type Line = (String, RGBColor, Vec<(f64, f64)>);

fn draw_panel(area: &Area<'_>, y_label: &str, lines: &[Line]) -> Result<()> {
    let series: Vec<Vec<(f64, f64)>> = lines.iter().map(|(_, _, l)| l.clone()).collect();
    let (y0, y1) = bounds(&series);
    let (x0, x1) = series
        .iter()
        .flatten()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), &(x, _)| (lo.min(x), hi.max(x)));
    let (x0, x1) = if x0 < x1 { (x0, x1) } else { (0.0, 1.0) };
    let mut chart = ChartBuilder::on(area)
        .margin(8)
        .x_label_area_size(35)
        .y_label_area_size(70)
        .build_cartesian_2d(x0..x1, y0..y1)?;
    chart.configure_mesh().x_desc("time (s)").y_desc(y_label).label_style(("sans-serif", 14)).draw()?;
    for (name, color, line) in lines {
        let color = *color;
        chart
            .draw_series(LineSeries::new(line.iter().copied(), color.stroke_width(1)))?
            .label(name.as_str())
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(2)));
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .label_font(("sans-serif", 14))
        .position(SeriesLabelPosition::UpperRight)
        .draw()?;
    Ok(())
}
