//! The grey profiles across a marker's edges: where each edge's rise lies, and the dark and light levels
//! it rises between.

use nalgebra::{Point2, Vector2};

use super::lines::median;
use super::{EdgePoint, MAX_PROFILE, PLATEAU_TOLERANCE, RefineConfig, Refiner};
use crate::image::GrayView;
use crate::stats::quantile_nearest_rank;

impl Refiner {
    /// First pass over an edge: `n` profiles across it, each with its steepest dark-to-light rise and the
    /// extent of that rise (the profile climbs from the trough to the peak, dips of less than
    /// [`PLATEAU_TOLERANCE`] aside). A neighbouring marker's print just beyond the white margin, or a white
    /// data cell just inside a narrow border, ends the rise early instead of pulling a level window.
    pub(super) fn scan_edge(
        &mut self,
        image: &GrayView<'_>,
        (a, b): (Point2<f64>, Point2<f64>),
        normal: Vector2<f64>,
        half_width: f64,
        n: usize,
        config: &RefineConfig,
    ) {
        let step = config.step_px;
        let samples = ((2.0 * half_width / step) as usize + 1).min(MAX_PROFILE);
        'points: for i in 0..n {
            let t = config.end_margin + (1.0 - 2.0 * config.end_margin) * (i as f64 + 0.5) / n as f64;
            let base = a + (b - a) * t;
            let offset = self.profiles.len();
            let along = (step, -half_width);
            if !image.sample_line((base.x, base.y), (normal.x, normal.y), along, samples, &mut self.profiles)
            {
                continue 'points;
            }
            let profile = &self.profiles[offset..];
            // The steepest rise, in the inner part of the profile (the coarse quad is within a pixel or so
            // of the edge; farther out lie other edges).
            let reach = ((0.75 * half_width / step) as usize).max(1);
            let centre = samples / 2;
            let (lo, hi) = (centre.saturating_sub(reach), (centre + reach).min(samples - 1));
            // The steepest step so far and the peak's and trough's values are kept rather than read again.
            let (mut rise, mut steepest) = (lo, profile[lo + 1] - profile[lo]);
            for (j, pair) in profile.windows(2).enumerate().take(hi).skip(lo + 1) {
                let step = pair[1] - pair[0];
                if step > steepest {
                    (rise, steepest) = (j, step);
                }
            }
            if profile[rise + 1] <= profile[rise] {
                continue;
            }
            let mut peak = rise + 1;
            let mut top = profile[peak];
            let mut j = peak;
            while j + 1 < samples && profile[j + 1] >= top - PLATEAU_TOLERANCE {
                j += 1;
                if profile[j] > top {
                    (peak, top) = (j, profile[j]);
                }
            }
            let open_light = j + 1 == samples;
            let mut trough = rise;
            let mut bottom = profile[trough];
            let mut j = trough;
            while j > 0 && profile[j - 1] <= bottom + PLATEAU_TOLERANCE {
                j -= 1;
                if profile[j] < bottom {
                    (trough, bottom) = (j, profile[j]);
                }
            }
            let open_dark = j == 0;
            if profile[peak] - profile[trough] < config.min_contrast {
                continue;
            }
            self.edge_points.push(EdgePoint { base, offset, rise, trough, peak, open_dark, open_light });
        }
    }

    /// Each edge's dark and light levels. A level is read where the profile shows it: from the points whose
    /// profile stays at its trough (peak) to the profile's end, the median of this edge's if it has a few,
    /// else of the marker's (where one edge is crowded all along, e.g. a wedge meeting the next face, or a
    /// narrow border has white cells behind it); with no such points, the lower (upper) quartile of the
    /// marker's troughs (peaks).
    pub(super) fn levels(&mut self) -> Option<[(f64, f64); 4]> {
        if self.edge_points.is_empty() {
            return None;
        }
        let mut levels = [(0.0, 0.0); 4];
        for (dark_side, quantile) in [(true, 0.25), (false, 0.75)] {
            let value = |p: &EdgePoint| self.profiles[p.offset + if dark_side { p.trough } else { p.peak }];
            let open = |p: &EdgePoint| if dark_side { p.open_dark } else { p.open_light };
            // The marker's levels, computed only if an edge lacks its own (most markers have them on every
            // edge).
            let mut marker: Option<Option<f64>> = None;
            for (k, level) in levels.iter_mut().enumerate() {
                self.residuals.clear();
                let edge = &self.edge_points[self.edge_starts[k]..self.edge_starts[k + 1]];
                self.residuals.extend(edge.iter().filter(|p| open(p)).map(value));
                let edge_open = median(&mut self.residuals);
                let chosen = match edge_open {
                    Some(v) => v,
                    None => {
                        (*marker.get_or_insert_with(|| {
                            self.residuals.clear();
                            self.residuals.extend(self.edge_points.iter().filter(|p| open(p)).map(value));
                            let marker_open = median(&mut self.residuals);
                            marker_open.or_else(|| {
                                self.residuals.clear();
                                self.residuals.extend(self.edge_points.iter().map(value));
                                quantile_nearest_rank(&mut self.residuals, quantile)
                            })
                        }))?
                    }
                };
                if dark_side {
                    level.0 = chosen;
                } else {
                    level.1 = chosen;
                }
            }
        }
        Some(levels)
    }

    /// Offset along the normal of an edge point: the crossing of the edge's mid-level within the point's
    /// rise, refined by the area under the profile on a window symmetric about it that stays within the
    /// rise (for a step blurred by any symmetric kernel the edge lies at b minus the integral over [a, b] of
    /// (I - dark) / (light - dark), whatever the edge's phase between pixels).
    pub(super) fn edge_offset(
        &self,
        point: &EdgePoint,
        half_width: f64,
        dark: f64,
        light: f64,
        config: &RefineConfig,
    ) -> Option<f64> {
        let step = config.step_px;
        let start = -half_width;
        let samples = ((2.0 * half_width / step) as usize + 1).min(MAX_PROFILE);
        let profile = &self.profiles[point.offset..point.offset + samples];
        let mid = 0.5 * (dark + light);
        // The upward crossing within the rise closest to its steepest part.
        let mut best: Option<f64> = None;
        for j in point.trough..point.peak {
            let (v0, v1) = (profile[j], profile[j + 1]);
            if v0 < mid && v1 >= mid {
                let s = j as f64 + (mid - v0) / (v1 - v0);
                if best.is_none_or(|b| (s - point.rise as f64).abs() < (b - point.rise as f64).abs()) {
                    best = Some(s);
                }
            }
        }
        let crossing = best?;
        let centre = start + crossing * step;
        if !config.area_estimate {
            return Some(centre);
        }
        let w = (crossing - point.trough as f64).min(point.peak as f64 - crossing);
        // (x + 0.5) truncated rounds the non-negative index without a libm call on baseline x86-64.
        let (a, b) = ((crossing - w + 0.5) as usize, ((crossing + w + 0.5) as usize).min(samples - 1));
        if b < a + 2 {
            return Some(centre);
        }
        let level = |v: f64| ((v - dark) / (light - dark)).clamp(0.0, 1.0);
        // The trapezoids' sum, each sample's level computed once.
        let mut area = 0.0;
        let mut left = level(profile[a]);
        for &v in &profile[a + 1..=b] {
            let right = level(v);
            area += 0.5 * (left + right) * step;
            left = right;
        }
        let estimate = start + b as f64 * step - area;
        Some(if (estimate - centre).abs() <= 0.25 { estimate } else { centre })
    }
}
