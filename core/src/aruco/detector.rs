//! The marker detector: adaptive threshold, dark components, their outer contours, quadrilateral fit,
//! bit sampling and decoding, subpixel corners. All buffers live in the [`Detector`] and are reused: after
//! the largest image or region seen, detecting allocates nothing (beyond growing `out` once).

use nalgebra::Point2;

use super::components::{Labeller, trace_outer};
use super::dictionary::{Dictionary, MAX_CORRECTION_BITS};
use super::quad::{QuadConfig, fit_quad};
use super::read::{Reject, read};
use super::refine::{RefineConfig, Refiner};
use super::sample::CELLS;
use super::threshold::{AdaptiveThreshold, TILE};
use crate::camera::Camera;
use crate::image::GrayView;

/// Settings of the detector.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DetectorConfig {
    /// Side of the adaptive threshold's window, pixels (0: about 1/24 of the shorter image side).
    pub window_px: usize,
    /// Grey levels below the local mean for a pixel to be dark.
    pub threshold_offset: u32,
    /// Candidates closer than this to the image border are ignored (their cells cannot all be read).
    pub border_margin_px: u32,
    /// The quadrilateral fit.
    pub quad: QuadConfig,
    /// Black border cells allowed to read white (of 20).
    pub max_border_errors: u32,
    /// Bit errors corrected (at most [`MAX_CORRECTION_BITS`]).
    pub max_correction_bits: u32,
    /// Least difference between the mean light and mean dark cell, grey levels.
    pub min_cell_contrast: f64,
    /// Subpixel refinement (`None`: corners from the pixel contour).
    pub refine: Option<RefineConfig>,
}

impl Default for DetectorConfig {
    fn default() -> Self {
        Self {
            window_px: 0,
            threshold_offset: 7,
            border_margin_px: 2,
            quad: QuadConfig::default(),
            max_border_errors: 2,
            max_correction_bits: MAX_CORRECTION_BITS,
            min_cell_contrast: 25.0,
            refine: Some(RefineConfig::default()),
        }
    }
}

/// A rectangle of an image, pixels: columns `x0..x1`, rows `y0..y1`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Region {
    /// First column.
    pub x0: usize,
    /// First row.
    pub y0: usize,
    /// One past the last column.
    pub x1: usize,
    /// One past the last row.
    pub y1: usize,
}

impl Region {
    /// The whole of a `w x h` image.
    pub fn whole(w: usize, h: usize) -> Self {
        Self { x0: 0, y0: 0, x1: w, y1: h }
    }

    /// Columns.
    pub fn width(&self) -> usize {
        self.x1.saturating_sub(self.x0)
    }

    /// Rows.
    pub fn height(&self) -> usize {
        self.y1.saturating_sub(self.y0)
    }

    /// Whether it is the whole of a `w x h` image.
    pub fn is_whole(&self, w: usize, h: usize) -> bool {
        *self == Self::whole(w, h)
    }

    /// The region within a `w x h` image, its start moved out to a multiple of `tile` and its end to a
    /// multiple of `tile` or the image's end.
    pub fn aligned(&self, tile: usize, w: usize, h: usize) -> Self {
        let down = |v: usize| v / tile * tile;
        let up = |v: usize, limit: usize| v.div_ceil(tile).saturating_mul(tile).min(limit);
        let (x1, y1) = (up(self.x1.min(w), w), up(self.y1.min(h), h));
        Self { x0: down(self.x0.min(x1)), y0: down(self.y0.min(y1)), x1, y1 }
    }
}

/// A detected marker.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Detection {
    /// Dictionary id.
    pub id: u32,
    /// Corners in pixels, OpenCV's order (top-left, top-right, bottom-right, bottom-left of the marker).
    pub corners_px: [Point2<f64>; 4],
    /// Bits corrected while decoding.
    pub bit_errors: u32,
    /// RMS distance of the edge points from the fitted edges, pixels (`None` if not refined).
    pub edge_rms_px: Option<f64>,
}

/// Where the candidates of the last image went (for diagnosing missed markers).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct DetectStats {
    /// Dark components of plausible size.
    pub components: usize,
    /// Components whose contour is not a convex quadrilateral.
    pub not_quad: usize,
    /// Quads whose cells could not all be sampled or lack contrast.
    pub low_contrast: usize,
    /// Quads with too many white border cells.
    pub bad_border: usize,
    /// Quads whose bits match no code.
    pub no_code: usize,
    /// Markers whose subpixel refinement failed (kept with pixel corners).
    pub unrefined: usize,
}

/// The detector with its buffers.
#[derive(Debug)]
pub struct Detector {
    config: DetectorConfig,
    dictionary: Dictionary,
    mask: Vec<u8>,
    threshold: AdaptiveThreshold,
    labeller: Labeller,
    contour: Vec<(u32, u32)>,
    quad_scratch: Vec<nalgebra::Vector2<f64>>,
    refiner: Refiner,
    stats: DetectStats,
}

impl Detector {
    /// A detector for images of `width x height` (other sizes work too: buffers are resized once).
    pub fn new(config: DetectorConfig, width: usize, height: usize) -> Self {
        let mut detector = Self {
            config,
            dictionary: Dictionary::default(),
            mask: Vec::new(),
            threshold: AdaptiveThreshold::default(),
            labeller: Labeller::default(),
            contour: Vec::new(),
            quad_scratch: Vec::new(),
            refiner: Refiner::default(),
            stats: DetectStats::default(),
        };
        detector.resize(width, height);
        detector
    }

    /// The settings.
    pub fn config(&self) -> &DetectorConfig {
        &self.config
    }

    /// What happened to the candidates of the last image.
    pub fn stats(&self) -> &DetectStats {
        &self.stats
    }

    /// Grows the buffers for a `width x height` search (never shrinks them: regions change size from frame
    /// to frame, and nothing is allocated once the largest has been seen).
    fn resize(&mut self, width: usize, height: usize) {
        if self.mask.len() < width * height {
            self.mask.resize(width * height, 0);
        }
        let contour = 4 * (width + height);
        if self.contour.capacity() < contour {
            self.contour.reserve(contour - self.contour.len());
        }
    }

    /// Detects the markers of `image` into `out` (cleared first). With `camera`, corners are refined on
    /// straight edges in undistorted coordinates. Images smaller than a marker give no detections.
    pub fn detect(&mut self, image: &GrayView<'_>, camera: Option<&Camera>, out: &mut Vec<Detection>) {
        self.detect_in(image, None, camera, out);
    }

    /// [`detect`](Self::detect) with the search for candidates kept to `region` of the image (the whole image
    /// for `None`); their bits and corners are read from the whole image.
    ///
    /// The region is widened to the threshold's tiles, and the threshold's window is the whole image's, so
    /// a marker farther than [`Detector::region_guard_px`] inside the region's sides (those not on the
    /// image's border) is found exactly as in the whole image, bit for bit. Candidates touching the
    /// region's sides are left out, as those touching the image's border are.
    pub fn detect_in(
        &mut self,
        image: &GrayView<'_>,
        region: Option<Region>,
        camera: Option<&Camera>,
        out: &mut Vec<Detection>,
    ) {
        out.clear();
        self.stats = DetectStats::default();
        let (full_w, full_h) = (image.width(), image.height());
        let min_side = self.config.quad.min_side_px.max(4.0) as usize;
        if full_w < min_side + 4 || full_h < min_side + 4 {
            return;
        }
        let window = self.window(full_w, full_h);
        let region = region.map_or(Region::whole(full_w, full_h), |r| r.aligned(TILE, full_w, full_h));
        let Some(view) = image.sub(region.x0, region.y0, region.width(), region.height()) else { return };
        let (w, h) = (view.width(), view.height());
        if w < min_side + 4 || h < min_side + 4 {
            return;
        }
        self.resize(w, h);
        self.threshold.apply(&view, window, self.config.threshold_offset, &mut self.mask[..w * h]);
        self.labeller.label(&self.mask[..w * h], w, h);
        // The contours are moved to the image's coordinates before the quad fit: the same integers, so the
        // same quads as in the whole image, bit for bit.
        let origin = (region.x0 as u32, region.y0 as u32);
        let margin = self.config.border_margin_px;
        for index in 0..self.labeller.components.len() {
            let c = self.labeller.components[index];
            let (cw, ch) = (c.max_x - c.min_x + 1, c.max_y - c.min_y + 1);
            // Oblique markers are narrow: only their longer extent must reach the smallest marker size.
            if (cw.max(ch) as usize) < MIN_MARKER_PX || (cw.min(ch) as usize) < min_side {
                continue;
            }
            if c.min_x < margin
                || c.min_y < margin
                || c.max_x + margin >= w as u32
                || c.max_y + margin >= h as u32
            {
                continue;
            }
            self.stats.components += 1;
            let max_points = 4 * (cw + ch) as usize + 16;
            if !trace_outer(&self.mask[..w * h], w, h, c.start, max_points, &mut self.contour) {
                self.stats.not_quad += 1;
                continue;
            }
            for point in &mut self.contour {
                *point = (point.0 + origin.0, point.1 + origin.1);
            }
            let Some(quad) = fit_quad(&self.contour, &self.config.quad, &mut self.quad_scratch) else {
                self.stats.not_quad += 1;
                continue;
            };
            let Some(detection) = self.decode(image, &quad, camera) else { continue };
            merge(out, detection);
        }
    }

    /// Marker `id` looked for where `quad` says it is (its corners in the marker's order, top-left first, as a
    /// pose projects them), as a tracker looks again for a marker it found before: the edges refined from
    /// there as a marginal candidate's are ([`marginal`]) and the bits read from the refined corners; `None`
    /// unless they read `id` the right way up. The search of [`detect`] finds a marker only where its
    /// thresholded blob is a quadrilateral; an oblique one's narrow border breaks up in some frames, while its
    /// edges and cells can still be read.
    ///
    /// [`detect`]: Self::detect
    pub fn refind(
        &mut self,
        image: &GrayView<'_>,
        quad: &[Point2<f64>; 4],
        id: u32,
        camera: Option<&Camera>,
    ) -> Option<Detection> {
        let refined =
            self.refiner.refine(image, quad, CELLS as f64, camera, &marginal(self.config.refine?))?;
        let decoded = read(image, &self.dictionary, &self.config, &refined.corners).ok()?;
        (decoded.id == id && decoded.rotation == 0).then_some(Detection {
            id,
            corners_px: refined.corners,
            bit_errors: decoded.bit_errors,
            edge_rms_px: Some(refined.edge_rms_px),
        })
    }

    /// The side of the adaptive threshold's window for an image of `w x h`, pixels.
    fn window(&self, w: usize, h: usize) -> usize {
        if self.config.window_px > 0 { self.config.window_px } else { (w.min(h) / 24).max(3) | 1 }
    }

    /// How far inside a region's side a marker must lie to be found by [`detect_in`](Self::detect_in) as in
    /// the whole image, for an image of `w x h`, pixels: the threshold window's reach beyond its tile,
    /// the 3 x 3 mean, and the border margin.
    pub fn region_guard_px(&self, w: usize, h: usize) -> usize {
        let k = (self.window(w, h) / TILE / 2).max(1);
        (k + 1) * TILE + 1 + self.config.border_margin_px as usize
    }

    /// Decodes a candidate and refines its corners. A candidate that does not decode from its pixel-level
    /// corners is refined first and read again where its cells are narrow ([`RETRY_BELOW_CELL_PX`]): on
    /// small or oblique markers, where a cell is one or two pixels, subpixel corners make the difference.
    fn decode(
        &mut self,
        image: &GrayView<'_>,
        quad: &[Point2<f64>; 4],
        camera: Option<&Camera>,
    ) -> Option<Detection> {
        let (decoded, quad, refined) = match read(image, &self.dictionary, &self.config, quad) {
            Ok(decoded) => (decoded, *quad, None),
            Err(first) => {
                let worth_retrying = first != Reject::NotMarker && narrowest_cell(quad) < RETRY_BELOW_CELL_PX;
                let retry = self.config.refine.filter(|_| worth_retrying).and_then(|config| {
                    let r = self.refiner.refine(image, quad, CELLS as f64, camera, &marginal(config))?;
                    let decoded = read(image, &self.dictionary, &self.config, &r.corners).ok()?;
                    Some((decoded, r.corners, Some(r)))
                });
                match retry {
                    Some(found) => found,
                    None => {
                        match first {
                            Reject::Contrast => self.stats.low_contrast += 1,
                            Reject::Border | Reject::NotMarker => self.stats.bad_border += 1,
                            Reject::Code => self.stats.no_code += 1,
                        }
                        return None;
                    }
                }
            }
        };
        // The sampled grid is the canonical marker turned `rotation` quarter turns counter-clockwise, so
        // the marker's top-left corner is the grid's corner `-rotation` (mod 4) clockwise from quad[0].
        let first = (4 - usize::from(decoded.rotation)) % 4;
        let order =
            |q: &[Point2<f64>; 4]| -> [Point2<f64>; 4] { std::array::from_fn(|k| q[(first + k) % 4]) };
        let ordered = order(&quad);
        let (corners_px, edge_rms_px) = match (refined, self.config.refine) {
            (Some(r), _) => (ordered, Some(r.edge_rms_px)),
            (None, Some(config)) => match self.refiner.refine(image, &ordered, CELLS as f64, camera, &config)
            {
                Some(r) => (r.corners, Some(r.edge_rms_px)),
                None => {
                    self.stats.unrefined += 1;
                    (ordered, None)
                }
            },
            (None, None) => (ordered, None),
        };
        Some(Detection { id: decoded.id, corners_px, bit_errors: decoded.bit_errors, edge_rms_px })
    }
}

/// The refinement of a marginal marker, whatever `config` says: the mid-level crossings only (the area
/// estimate's window can reach the next cell there), refined twice (the coarse quad can be a pixel off a
/// border that is hardly wider).
fn marginal(config: RefineConfig) -> RefineConfig {
    RefineConfig { area_estimate: false, repeat: true, ..config }
}

/// Candidates whose narrowest cell is below this that fail to decode are refined and read again, pixels.
/// The pixel-level corners are within about a pixel of the edges, so on wider cells the sampled centre
/// half of each cell still lies inside it, and refining cannot change the reading: the twin's failures
/// there are two touching markers read as one (their narrowest cells 4.5-5.5 px), while every candidate
/// that refining made readable, in the twin and the shared marker cases, had cells under 3.5 px.
const RETRY_BELOW_CELL_PX: f64 = 4.0;

/// The narrowest cell of a quad, pixels: across each side, the mean of the two neighbouring sides over the
/// cells, as the refinement sizes its profiles.
fn narrowest_cell(quad: &[Point2<f64>; 4]) -> f64 {
    let lengths: [f64; 4] = std::array::from_fn(|k| (quad[(k + 1) % 4] - quad[k]).norm());
    (0..4)
        .map(|k| 0.5 * (lengths[(k + 3) % 4] + lengths[(k + 1) % 4]) / CELLS as f64)
        .fold(f64::INFINITY, f64::min)
}

/// Smallest marker extent considered, pixels (six cells of under two pixels cannot be read).
const MIN_MARKER_PX: usize = 12;

fn centre(corners: &[Point2<f64>; 4]) -> Point2<f64> {
    Point2::from(corners.iter().fold(nalgebra::Vector2::zeros(), |acc, p| acc + p.coords) / 4.0)
}

/// Adds `detection` unless the same marker was already found at the same place (then the better one stays).
fn merge(out: &mut Vec<Detection>, detection: Detection) {
    let side = (detection.corners_px[1] - detection.corners_px[0]).norm();
    let here = centre(&detection.corners_px);
    if let Some(existing) =
        out.iter_mut().find(|d| d.id == detection.id && (centre(&d.corners_px) - here).norm() < 0.5 * side)
    {
        let score = |d: &Detection| (d.bit_errors, d.edge_rms_px.is_none());
        if score(&detection) < score(existing) {
            *existing = detection;
        }
        return;
    }
    out.push(detection);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_narrowest_cell_is_across_the_longer_sides() {
        // A 60 x 24 px rectangle: across its long sides a cell is 24 / 6 = 4 px, across the short ones 10.
        let quad = [
            Point2::new(10.0, 10.0),
            Point2::new(70.0, 10.0),
            Point2::new(70.0, 34.0),
            Point2::new(10.0, 34.0),
        ];
        assert!((narrowest_cell(&quad) - 4.0).abs() < 1e-12);
        // Two touching markers of the twin read as one (sides 34, 60, 27, 57 px): not worth a retry.
        let pair = [
            Point2::new(225.0, 261.0),
            Point2::new(228.0, 295.0),
            Point2::new(171.0, 275.0),
            Point2::new(169.0, 248.0),
        ];
        assert!(narrowest_cell(&pair) > RETRY_BELOW_CELL_PX);
    }
}
