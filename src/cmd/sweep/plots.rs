//! The sweep's PNG plots: box plots of each method's errors and gains over the jobs, and each method's
//! E_T against each swept field and against the hand-eye error the seeds drew.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use millpose_core::correct::MethodName;
use plotters::prelude::*;

use super::summary::spread;
use super::table::Table;
use crate::report::plots::titled_canvas;

const SIZE: (u32, u32) = (1400, 800);

/// Writes the plots of `table` into `dir`; returns the files written. Jobs that did not run are left out.
pub fn write_all(dir: &Path, table: &Table) -> Result<Vec<PathBuf>> {
    crate::report::plots::ensure_font()?;
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let mut written = Vec::new();
    let ok: Vec<usize> = {
        let status = table.column("status");
        (0..table.rows.len())
            .filter(|&r| status.is_some_and(|c| table.rows[r][c] == super::table::Cell::Text("ok".into())))
            .collect()
    };
    if ok.is_empty() {
        return Ok(written);
    }
    let column = |name: &str| -> Vec<f64> {
        match table.column(name) {
            Some(c) => ok.iter().map(|&r| table.rows[r][c].number().unwrap_or(f64::NAN)).collect(),
            None => vec![f64::NAN; ok.len()],
        }
    };
    let path = dir.join("errors.png");
    let panels = [("et_mm", "E_T (mm)"), ("er_deg", "E_R (deg)")].map(|(figure, label)| {
        let boxes: Vec<(MethodName, Vec<f64>)> = table
            .methods
            .iter()
            .map(|&m| (m, column(&format!("{m}_{figure}"))))
            .filter(|(_, v)| has_any(v))
            .collect();
        (label, boxes)
    });
    box_plot(&path, &format!("errors over {} cells (box: quartiles; whiskers: 5-95 %)", ok.len()), &panels)
        .with_context(|| format!("writing {}", path.display()))?;
    written.push(path);
    let others: Vec<MethodName> = table.methods.iter().copied().filter(|m| *m != MethodName::Lm).collect();
    if !others.is_empty() && table.methods.contains(&MethodName::Lm) {
        let path = dir.join("gains.png");
        let panels = [("gain_et_pct", "gain in E_T over LM (%)"), ("gain_er_pct", "gain in E_R over LM (%)")]
            .map(|(figure, label)| {
                let boxes =
                    others.iter().map(|&m| (m, column(&format!("{m}_{figure}")))).filter(|(_, v)| has_any(v));
                (label, boxes.collect())
            });
        box_plot(&path, &format!("gains over LM in {} cells", ok.len()), &panels)
            .with_context(|| format!("writing {}", path.display()))?;
        written.push(path);
    }
    let drawn = ["drawn_camera_to_base_mm", "drawn_camera_to_base_deg"];
    for x_name in table.parameters.iter().map(String::as_str).chain(drawn) {
        let x = column(x_name);
        let mut finite: Vec<f64> = x.iter().copied().filter(|v| v.is_finite()).collect();
        finite.sort_by(f64::total_cmp);
        finite.dedup();
        if finite.len() < 2 {
            continue; // one value (a [set] field), or none
        }
        let series: Vec<(MethodName, Vec<(f64, f64)>)> = (table.methods.iter())
            .map(|&m| {
                let y = column(&format!("{m}_et_mm"));
                (
                    m,
                    x.iter()
                        .zip(&y)
                        .filter(|(a, b)| a.is_finite() && b.is_finite())
                        .map(|(a, b)| (*a, *b))
                        .collect::<Vec<_>>(),
                )
            })
            .filter(|(_, p)| !p.is_empty())
            .collect();
        let path = dir.join(format!("et_vs_{x_name}.png"));
        scatter(&path, x_name, &series).with_context(|| format!("writing {}", path.display()))?;
        written.push(path);
    }
    Ok(written)
}

fn has_any(values: &[f64]) -> bool {
    values.iter().any(|v| v.is_finite())
}

type Panel = (&'static str, Vec<(MethodName, Vec<f64>)>);

fn colour(m: MethodName) -> RGBColor {
    crate::report::plots::color(m.name())
}

fn box_plot(path: &Path, title: &str, panels: &[Panel; 2]) -> Result<()> {
    let (root, body) = titled_canvas(path, SIZE, title, 24)?;
    for ((label, boxes), area) in panels.iter().zip(body.split_evenly((1, 2)).iter()) {
        let quartiles: Vec<Option<[f64; 5]>> = boxes
            .iter()
            .map(|(_, v)| {
                let mut s: Vec<f64> = v.iter().copied().filter(|x| x.is_finite()).collect();
                s.sort_by(f64::total_cmp);
                let q = |p: f64| millpose_core::stats::quantile_linear(&s, p);
                (!s.is_empty()).then(|| [q(0.05), q(0.25), q(0.5), q(0.75), q(0.95)])
            })
            .collect();
        // Every cell in sight, not only the whiskers' range.
        let (lo, hi) = (boxes.iter().flat_map(|(_, v)| v.iter()).filter(|x| x.is_finite()))
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), x| (lo.min(*x), hi.max(*x)));
        let (lo, hi) =
            if lo.is_finite() && hi > lo { (lo, hi) } else { (lo.min(0.0) - 1.0, hi.max(0.0) + 1.0) };
        let pad = (hi - lo) * 0.08;
        let n = boxes.len();
        let names: Vec<String> = boxes.iter().map(|(m, _)| m.to_string()).collect();
        let mut chart = ChartBuilder::on(area)
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(70)
            .build_cartesian_2d(-0.5..(n as f64 - 0.5), (lo - pad)..(hi + pad))?;
        chart
            .configure_mesh()
            .disable_x_mesh()
            .x_labels(n)
            .x_label_formatter(&|x| {
                let k = x.round();
                if (x - k).abs() < 1e-6 && k >= 0.0 {
                    names.get(k as usize).cloned().unwrap_or_default()
                } else {
                    String::new()
                }
            })
            .y_desc(*label)
            .label_style(("sans-serif", 16))
            .draw()?;
        for (k, ((m, _), q)) in boxes.iter().zip(&quartiles).enumerate() {
            let Some([p5, q1, med, q3, p95]) = *q else { continue };
            let x = k as f64;
            let c = colour(*m);
            chart.draw_series(std::iter::once(Rectangle::new(
                [(x - 0.3, q1), (x + 0.3, q3)],
                c.mix(0.35).filled(),
            )))?;
            chart.draw_series(std::iter::once(Rectangle::new(
                [(x - 0.3, q1), (x + 0.3, q3)],
                c.stroke_width(2),
            )))?;
            chart.draw_series(std::iter::once(PathElement::new(
                vec![(x - 0.3, med), (x + 0.3, med)],
                BLACK.stroke_width(3),
            )))?;
            for (a, b) in [(p5, q1), (q3, p95)] {
                chart.draw_series(std::iter::once(PathElement::new(
                    vec![(x, a), (x, b)],
                    c.stroke_width(2),
                )))?;
            }
            for w in [p5, p95] {
                chart.draw_series(std::iter::once(PathElement::new(
                    vec![(x - 0.12, w), (x + 0.12, w)],
                    c.stroke_width(2),
                )))?;
            }
        }
        let values = boxes.iter().enumerate().flat_map(|(k, (m, v))| {
            v.iter().filter(|y| y.is_finite()).enumerate().map(move |(i, y)| {
                // The cells themselves, spread a little sideways so that equal values stay visible.
                let dx = ((i * 37) % 17) as f64 / 17.0 * 0.4 - 0.2;
                Circle::new((k as f64 + dx, *y), 3, colour(*m).mix(0.8).filled())
            })
        });
        chart.draw_series(values)?;
    }
    root.present()?;
    Ok(())
}

fn scatter(path: &Path, x_name: &str, series: &[(MethodName, Vec<(f64, f64)>)]) -> Result<()> {
    let (root, body) = titled_canvas(path, SIZE, &format!("E_T of each method against {x_name}"), 24)?;
    // A log scale: LM's error and the corrected ones lie orders of magnitude apart.
    let series: Vec<(MethodName, Vec<(f64, f64)>)> =
        series.iter().map(|(m, p)| (*m, p.iter().copied().filter(|(_, y)| *y > 0.0).collect())).collect();
    let points = series.iter().flat_map(|(_, p)| p.iter());
    let (x0, x1, y0, y1) = points.fold(
        (f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY, f64::NEG_INFINITY),
        |(a, b, c, d), &(x, y)| (a.min(x), b.max(x), c.min(y), d.max(y)),
    );
    let (x0, x1) =
        if x1 > x0 { (x0 - 0.04 * (x1 - x0), x1 + 0.04 * (x1 - x0)) } else { (x0 - 1.0, x0 + 1.0) };
    let (y0, y1) = if y1 >= y0 && y0 > 0.0 { (y0 / 1.3, y1 * 1.3) } else { (0.01, 100.0) };
    let mut chart = ChartBuilder::on(&body)
        .margin(12)
        .x_label_area_size(45)
        .y_label_area_size(70)
        .build_cartesian_2d(x0..x1, (y0..y1).log_scale())?;
    chart
        .configure_mesh()
        .x_desc(x_name)
        .y_desc("E_T (mm, log scale)")
        .label_style(("sans-serif", 16))
        .draw()?;
    for (m, p) in &series {
        let c = colour(*m);
        chart
            .draw_series(p.iter().map(|&xy| Circle::new(xy, 5, c.filled())))?
            .label(m.name())
            .legend(move |(x, y)| Circle::new((x + 10, y), 5, c.filled()));
        // The median at each distinct x, joined, where the x values repeat (a list or a grid).
        let mut xs: Vec<f64> = p.iter().map(|(x, _)| *x).collect();
        xs.sort_by(f64::total_cmp);
        xs.dedup();
        if xs.len() >= 2 && xs.len() * 2 <= p.len() {
            let medians: Vec<(f64, f64)> = (xs.iter())
                .filter_map(|&x| {
                    let ys: Vec<f64> = p.iter().filter(|(a, _)| *a == x).map(|(_, y)| *y).collect();
                    spread(&ys).map(|s| (x, s.median))
                })
                .collect();
            chart.draw_series(LineSeries::new(medians, c.stroke_width(2)))?;
        }
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .label_font(("sans-serif", 16))
        .position(SeriesLabelPosition::UpperLeft)
        .draw()?;
    root.present()?;
    Ok(())
}
