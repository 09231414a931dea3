//! Reading a candidate quad as a marker: the mean grey of its cells (`sample`), a black border, nothing
//! inside darker than that border (and a light quiet zone outside where something inside is notably
//! darker), and the dictionary's match of the bits.

use nalgebra::Point2;

use super::detector::DetectorConfig;
use super::dictionary::{BITS, Decoded, Dictionary, MAX_CORRECTION_BITS};
use super::sample::{CELLS, cell_means, map, square_to_quad, two_level_threshold};
use crate::image::GrayView;

/// Reads the bits of a quad and matches them against the dictionary, with `config`'s contrast, border and
/// correction limits.
pub(super) fn read(
    image: &GrayView<'_>,
    dictionary: &Dictionary,
    config: &DetectorConfig,
    quad: &[Point2<f64>; 4],
) -> Result<Decoded, Reject> {
    let means = cell_means(image, quad).ok_or(Reject::Contrast)?;
    let (threshold, dark, light) = two_level_threshold(&means);
    if light - dark < config.min_cell_contrast {
        return Err(Reject::Contrast);
    }
    let mut border_errors = 0;
    let mut code = 0u16;
    for r in 0..CELLS {
        for c in 0..CELLS {
            let white = means[r * CELLS + c] > threshold;
            if is_border(r, c) {
                border_errors += u32::from(white);
            } else if white {
                code |= 1 << (15 - (BITS * (r - 1) + (c - 1)));
            }
        }
    }
    if border_errors > config.max_border_errors {
        return Err(Reject::Border);
    }
    // Nothing inside a marker is darker than its black border: a candidate whose "border" is grey
    // background around a white margin (the ring of a marker's quiet zone) fails here.
    let border_mean =
        (0..CELLS * CELLS).filter(|&i| is_border(i / CELLS, i % CELLS)).map(|i| means[i]).sum::<f64>()
            / (4 * (CELLS - 1)) as f64;
    let darkest = means.iter().copied().fold(f64::INFINITY, f64::min);
    let darker = (border_mean - darkest) / (light - dark);
    // A real marker sits in a light quiet zone: half a cell outside its border must be light. Checked
    // when something inside is notably darker than the border (the blur of small, oblique markers can
    // lighten their border cells, so that alone does not reject them).
    let suspicious = darker > DARKER_THAN_BORDER_IF_DARK_OUTSIDE
        && outside_mean(image, quad).is_none_or(|m| m < border_mean + LIGHT_OUTSIDE * (light - dark));
    if darker > DARKER_THAN_BORDER || suspicious {
        return Err(Reject::NotMarker);
    }
    dictionary.decode(code, config.max_correction_bits.min(MAX_CORRECTION_BITS)).ok_or(Reject::Code)
}

/// Why a candidate is not a marker.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) enum Reject {
    /// Cells off the image or too little contrast.
    Contrast,
    /// The black border is not black.
    Border,
    /// The bits match no code.
    Code,
    /// Something inside is darker than the "border": not a marker however well its corners are known.
    NotMarker,
}

/// A cell darker than the border's mean by more than this fraction of the contrast rejects a candidate...
const DARKER_THAN_BORDER: f64 = 0.6;
/// ... and by more than this one, unless the quiet zone outside is lighter than the border by...
const DARKER_THAN_BORDER_IF_DARK_OUTSIDE: f64 = 0.3;
/// ... this fraction of the contrast.
const LIGHT_OUTSIDE: f64 = 0.4;

/// The mean grey half a cell outside the quad's sides (4 points per side); `None` off the image.
fn outside_mean(image: &GrayView<'_>, quad: &[Point2<f64>; 4]) -> Option<f64> {
    let h = square_to_quad(quad)?;
    let offset = -0.5 / CELLS as f64;
    let mut sum = 0.0;
    for i in 0..4 {
        let t = (i as f64 + 0.5) / 4.0;
        for (u, v) in [(t, offset), (1.0 - offset, t), (t, 1.0 - offset), (offset, t)] {
            let p = map(&h, u, v)?;
            sum += image.sample(p.x, p.y)?;
        }
    }
    Some(sum / 16.0)
}

fn is_border(r: usize, c: usize) -> bool {
    r == 0 || c == 0 || r == CELLS - 1 || c == CELLS - 1
}
