//! The fidelity plots: the LM error's spectrum, the residual's autocorrelation, the error against the
//! tool's velocity, the torques' histograms and their first minute, and the rotation residual over time,
//! the recording and the reference overlaid.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use millpose_core::fidelity::{Series, series};
use millpose_core::recording::Recording;
use plotters::prelude::*;

use crate::report::plots::titled_canvas;

const SIZE: (u32, u32) = (1400, 800);
/// The recording is drawn in LM's colour, the reference in the truth's (as in every plot).
fn recording_colour() -> RGBColor {
    crate::report::plots::color("lm")
}

fn reference_colour() -> RGBColor {
    crate::report::plots::color("truth")
}

/// Writes the plots into `dir`; returns the files written.
pub fn write_all(dir: &Path, recording: &Recording, reference: Option<&Recording>) -> Result<Vec<PathBuf>> {
    crate::report::plots::ensure_font()?;
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let ours_series = series(recording)?;
    let theirs = reference.map(series).transpose()?;
    let names = (recording.name.clone(), reference.map(|r| r.name.clone()).unwrap_or_default());
    let mut sets = vec![(names.0.clone(), recording_colour(), &ours_series, recording)];
    if let (Some(t), Some(r)) = (&theirs, reference) {
        sets.push((format!("{} (reference)", names.1), reference_colour(), t, r));
    }
    let mut written = Vec::new();
    let path = dir.join("error_spectrum.png");
    let lines: Vec<Line> = sets
        .iter()
        .map(|(n, c, s, r)| (n.clone(), *c, spectrum(&s.error_mm, r.sample_period_secs)))
        .collect();
    lines_plot(
        &path,
        "power spectral density of the LM position error (Welch, Hann windows, mean of x, y, z)",
        "frequency (Hz)",
        "PSD (mm^2/Hz)",
        &lines,
        true,
    )
    .with_context(|| format!("writing {}", path.display()))?;
    written.push(path);
    let path = dir.join("autocorrelation.png");
    let lines: Vec<Line> = sets
        .iter()
        .map(|(n, c, s, r)| (n.clone(), *c, acf(&s.residual_mm, 100, r.sample_period_secs)))
        .collect();
    lines_plot(
        &path,
        "autocorrelation of what pose + torques leave of the position error (mean of x, y, z)",
        "lag (s)",
        "autocorrelation",
        &lines,
        false,
    )
    .with_context(|| format!("writing {}", path.display()))?;
    written.push(path);
    let path = dir.join("error_vs_velocity.png");
    scatter(&path, &sets.iter().map(|(n, c, s, _)| (n.clone(), *c, *s)).collect::<Vec<_>>())
        .with_context(|| format!("writing {}", path.display()))?;
    written.push(path);
    let path = dir.join("torques.png");
    let torque_sets: Vec<_> = sets.iter().map(|(n, c, _, r)| (n.clone(), *c, *r)).collect();
    histograms(&path, &torque_sets).with_context(|| format!("writing {}", path.display()))?;
    written.push(path);
    let path = dir.join("torque_series.png");
    torque_series(&path, &torque_sets).with_context(|| format!("writing {}", path.display()))?;
    written.push(path);
    let path = dir.join("rotation_residual.png");
    let lines: Vec<Line> = sets
        .iter()
        .map(|(n, c, s, r)| {
            let axis = ["roll", "pitch", "yaw"][s.rotation_axis.min(2)];
            let shown = (ROTATION_SHOWN_S / r.sample_period_secs) as usize;
            let points = s.rotation_residual_deg.iter().take(shown).enumerate();
            (
                format!("{n} ({axis})"),
                *c,
                points.map(|(i, v)| (i as f64 * r.sample_period_secs, *v)).collect(),
            )
        })
        .collect();
    lines_plot(
        &path,
        "rotation error less its map of the true position and torques, on its widest axis (first 120 s)",
        "time (s)",
        "residual (deg)",
        &lines,
        false,
    )
    .with_context(|| format!("writing {}", path.display()))?;
    written.push(path);
    Ok(written)
}

/// How much of the rotation residual its plot shows, s: enough to see how long it dwells at a level.
const ROTATION_SHOWN_S: f64 = 120.0;

/// How much of the torques their series plot shows, s: enough to see whether each follows the motion's
/// direction or flips from row to row (`tq_lag1_*`).
const TORQUES_SHOWN_S: f64 = 60.0;

type Line = (String, RGBColor, Vec<(f64, f64)>);

/// Welch's estimate of the power spectral density, averaged over the three axes (one-sided, mm^2/Hz).
fn spectrum(e: &[[f64; 3]], period: f64) -> Vec<(f64, f64)> {
    // 256-row windows (25.6 s at 10 Hz), or 64 for a recording shorter than one.
    let n_window = if e.len() >= 256 { 256 } else { 64 };
    let window: Vec<f64> = (0..n_window)
        .map(|i| 0.5 - 0.5 * (2.0 * std::f64::consts::PI * i as f64 / n_window as f64).cos())
        .collect();
    let power: f64 = window.iter().map(|w| w * w).sum();
    let mut psd = vec![0.0; n_window / 2 + 1];
    let mut segments = 0usize;
    let mut start = 0;
    while start + n_window <= e.len() {
        for j in 0..3 {
            let seg: Vec<f64> = e[start..start + n_window].iter().map(|r| r[j]).collect();
            let m = seg.iter().sum::<f64>() / n_window as f64;
            for (k, p) in psd.iter_mut().enumerate() {
                let (mut re, mut im) = (0.0, 0.0);
                for (i, x) in seg.iter().enumerate() {
                    let a = 2.0 * std::f64::consts::PI * (k * i) as f64 / n_window as f64;
                    let v = (x - m) * window[i];
                    re += v * a.cos();
                    im -= v * a.sin();
                }
                let one_sided = if k == 0 || k == n_window / 2 { 1.0 } else { 2.0 };
                *p += one_sided * (re * re + im * im) * period / power;
            }
        }
        segments += 3;
        start += n_window / 2;
    }
    (1..psd.len())
        .map(|k| (k as f64 / (n_window as f64 * period), psd[k] / segments.max(1) as f64))
        .filter(|(_, p)| *p > 0.0)
        .collect()
}

/// The autocorrelation for lags 0..=max_lag (in seconds), mean of the three axes.
fn acf(r: &[[f64; 3]], max_lag: usize, period: f64) -> Vec<(f64, f64)> {
    let n = r.len();
    let mut out = vec![0.0; max_lag + 1];
    for j in 0..3 {
        let m = r.iter().map(|v| v[j]).sum::<f64>() / n as f64;
        let c: Vec<f64> = r.iter().map(|v| v[j] - m).collect();
        let den: f64 = c.iter().map(|v| v * v).sum();
        for (lag, o) in out.iter_mut().enumerate().take(n) {
            let num: f64 = c[lag..].iter().zip(&c).map(|(a, b)| a * b).sum();
            *o += if den > 0.0 { num / den / 3.0 } else { 0.0 };
        }
    }
    out.iter().enumerate().map(|(lag, v)| (lag as f64 * period, *v)).collect()
}

fn lines_plot(
    path: &Path,
    title: &str,
    x_label: &str,
    y_label: &str,
    lines: &[Line],
    log: bool,
) -> Result<()> {
    let (root, body) = titled_canvas(path, SIZE, title, 22)?;
    let points = lines.iter().flat_map(|(_, _, l)| l.iter());
    let (x0, x1, y0, y1) = points.fold(
        (f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY, f64::NEG_INFINITY),
        |(a, b, c, d), &(x, y)| (a.min(x), b.max(x), c.min(y), d.max(y)),
    );
    if !(x0.is_finite() && x1 > x0 && y0.is_finite() && y1 >= y0) {
        root.present()?;
        return Ok(());
    }
    macro_rules! draw {
        ($chart:expr) => {{
            let mut chart = $chart;
            chart.configure_mesh().x_desc(x_label).y_desc(y_label).label_style(("sans-serif", 16)).draw()?;
            for (name, colour, line) in lines {
                let c = *colour;
                chart
                    .draw_series(LineSeries::new(line.iter().copied(), c.stroke_width(2)))?
                    .label(name.as_str())
                    .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(2)));
            }
            chart
                .configure_series_labels()
                .background_style(WHITE.mix(0.8))
                .border_style(BLACK)
                .label_font(("sans-serif", 16))
                .position(SeriesLabelPosition::UpperRight)
                .draw()?;
        }};
    }
    let builder = || {
        let mut b = ChartBuilder::on(&body);
        b.margin(12).x_label_area_size(45).y_label_area_size(80);
        b
    };
    if log {
        draw!(builder().build_cartesian_2d((x0..x1).log_scale(), (y0 / 1.5..y1 * 1.5).log_scale())?);
    } else {
        let pad = (y1 - y0).max(1e-9) * 0.05;
        draw!(builder().build_cartesian_2d(x0..x1, (y0 - pad)..(y1 + pad))?);
    }
    root.present()?;
    Ok(())
}

fn scatter(path: &Path, sets: &[(String, RGBColor, &Series)]) -> Result<()> {
    let title = "LM position error against the tool's velocity, each axis (at most 3000 rows each)";
    let (root, body) = titled_canvas(path, SIZE, title, 22)?;
    for (j, area) in body.split_evenly((1, 3)).iter().enumerate() {
        let pts: Vec<Vec<(f64, f64)>> = sets
            .iter()
            .map(|(_, _, s)| {
                let m = s.error_mm.iter().map(|e| e[j]).sum::<f64>() / s.error_mm.len() as f64;
                let every = (s.error_mm.len() / 3000).max(1);
                s.velocity_mm_s
                    .iter()
                    .zip(&s.error_mm)
                    .step_by(every)
                    .map(|(v, e)| (v[j], e[j] - m))
                    .collect()
            })
            .collect();
        let all = pts.iter().flatten();
        let (x0, x1, y0, y1) = all.fold(
            (f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY, f64::NEG_INFINITY),
            |(a, b, c, d), &(x, y)| (a.min(x), b.max(x), c.min(y), d.max(y)),
        );
        if !(x1 > x0 && y1 > y0) {
            continue;
        }
        let mut chart = ChartBuilder::on(area)
            .margin(10)
            .x_label_area_size(45)
            .y_label_area_size(60)
            .build_cartesian_2d(x0..x1, y0..y1)?;
        let axis = ["x", "y", "z"][j];
        chart
            .configure_mesh()
            .x_desc(format!("v_{axis} (mm/s)"))
            .y_desc(format!("e_{axis} - mean (mm)"))
            .label_style(("sans-serif", 14))
            .draw()?;
        for ((name, colour, _), p) in sets.iter().zip(&pts) {
            let c = *colour;
            chart
                .draw_series(p.iter().map(|&xy| Circle::new(xy, 2, c.mix(0.4).filled())))?
                .label(name.as_str())
                .legend(move |(x, y)| Circle::new((x + 10, y), 4, c.filled()));
        }
        if j == 0 {
            panel_legend(&mut chart, 14)?;
        }
    }
    root.present()?;
    Ok(())
}

fn histograms(path: &Path, sets: &[(String, RGBColor, &Recording)]) -> Result<()> {
    let (root, body) = titled_canvas(path, SIZE, "joint torques: share of rows per bin (40 bins)", 22)?;
    for (j, area) in body.split_evenly((2, 3)).iter().enumerate() {
        let values: Vec<Vec<f64>> =
            sets.iter().map(|(_, _, r)| r.samples.iter().map(|s| s.torques_nm[j]).collect()).collect();
        let (lo, hi) = values
            .iter()
            .flatten()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| (a.min(*v), b.max(*v)));
        if hi.partial_cmp(&lo) != Some(std::cmp::Ordering::Greater) {
            continue;
        }
        const BINS: usize = 40;
        let width = (hi - lo) / BINS as f64;
        let shares: Vec<Vec<f64>> = values
            .iter()
            .map(|v| {
                let mut h = vec![0.0; BINS];
                for x in v {
                    h[(((x - lo) / width) as usize).min(BINS - 1)] += 1.0 / v.len() as f64;
                }
                h
            })
            .collect();
        let top_share = shares.iter().flatten().fold(0.0f64, |a, b| a.max(*b)) * 1.1;
        let mut chart = ChartBuilder::on(area)
            .margin(10)
            .x_label_area_size(40)
            .y_label_area_size(55)
            .build_cartesian_2d(lo..hi, 0.0..top_share.max(1e-6))?;
        chart
            .configure_mesh()
            .x_desc(format!("tau{} (N m)", j + 1))
            .label_style(("sans-serif", 13))
            .draw()?;
        let steps = sets.iter().zip(&shares).map(|((name, colour, _), h)| {
            let steps = h
                .iter()
                .enumerate()
                .flat_map(|(k, s)| [(lo + k as f64 * width, *s), (lo + (k + 1) as f64 * width, *s)]);
            (name.as_str(), *colour, steps.collect())
        });
        panel_lines(&mut chart, steps, 2, j == 0)?;
    }
    root.present()?;
    Ok(())
}

/// A panel's chart of a grid of panels.
type PanelChart<'a, 'b> = ChartContext<
    'a,
    BitMapBackend<'b>,
    Cartesian2d<plotters::coord::types::RangedCoordf64, plotters::coord::types::RangedCoordf64>,
>;

/// Draws each `(name, colour, points)` line on `chart`, `width` pixels wide, with the legend where `legend`
/// (on the grid's first panel).
fn panel_lines<'a, 'n>(
    chart: &mut PanelChart<'a, 'a>,
    lines: impl Iterator<Item = (&'n str, RGBColor, Vec<(f64, f64)>)>,
    width: u32,
    legend: bool,
) -> Result<()> {
    for (name, c, points) in lines {
        chart
            .draw_series(LineSeries::new(points, c.stroke_width(width)))?
            .label(name)
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(2)));
    }
    if legend {
        panel_legend(chart, 13)?;
    }
    Ok(())
}

/// The legend of the lines drawn on `chart`, in `font_px` type.
fn panel_legend<'a>(chart: &mut PanelChart<'a, 'a>, font_px: u32) -> Result<()> {
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .label_font(("sans-serif", font_px))
        .draw()?;
    Ok(())
}

/// Each torque over the first [`TORQUES_SHOWN_S`] seconds, less its mean over them (the recordings' postures
/// differ, so their levels do; their changes are what compare).
fn torque_series(path: &Path, sets: &[(String, RGBColor, &Recording)]) -> Result<()> {
    let title = format!("joint torques over the first {TORQUES_SHOWN_S:.0} s, each less its mean");
    let (root, body) = titled_canvas(path, SIZE, &title, 22)?;
    for (j, area) in body.split_evenly((2, 3)).iter().enumerate() {
        let lines: Vec<Vec<(f64, f64)>> = sets
            .iter()
            .map(|(_, _, r)| {
                let shown = ((TORQUES_SHOWN_S / r.sample_period_secs) as usize).min(r.samples.len());
                let values: Vec<f64> = r.samples[..shown].iter().map(|s| s.torques_nm[j]).collect();
                let mean = values.iter().sum::<f64>() / values.len().max(1) as f64;
                values.iter().enumerate().map(|(i, v)| (i as f64 * r.sample_period_secs, v - mean)).collect()
            })
            .collect();
        let reach = lines.iter().flatten().fold(0.0f64, |a, (_, v)| a.max(v.abs())) * 1.1;
        let mut chart = ChartBuilder::on(area)
            .margin(10)
            .x_label_area_size(40)
            .y_label_area_size(55)
            .build_cartesian_2d(0.0..TORQUES_SHOWN_S, -reach.max(1e-6)..reach.max(1e-6))?;
        chart
            .configure_mesh()
            .x_desc("time (s)")
            .y_desc(format!("tau{} (N m)", j + 1))
            .label_style(("sans-serif", 13))
            .draw()?;
        let named = sets.iter().zip(lines).map(|((name, colour, _), line)| (name.as_str(), *colour, line));
        panel_lines(&mut chart, named, 1, j == 0)?;
    }
    root.present()?;
    Ok(())
}
