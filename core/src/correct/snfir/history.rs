//! The input history of a stream and the library variables computed from it, shared by training and
//! live correction so that both see exactly the same numbers.

use std::collections::VecDeque;

use super::library::Variable;
use crate::correct::features::INPUTS;

/// Affine scaling of the inputs: `u = (x - offset) / scale`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct InputScaling {
    /// Subtracted first (training mean, or 0).
    pub offset: [f64; INPUTS],
    /// Divided by next (training standard deviation, or 1).
    pub scale: [f64; INPUTS],
}

impl InputScaling {
    /// No scaling: the paper's raw units.
    pub fn identity() -> Self {
        Self { offset: [0.0; INPUTS], scale: [1.0; INPUTS] }
    }

    /// Training mean and population standard deviation of each input (a constant input keeps scale 1).
    pub fn standardise(inputs: &[[f64; INPUTS]]) -> Self {
        let n = inputs.len().max(1) as f64;
        let offset: [f64; INPUTS] = std::array::from_fn(|i| inputs.iter().map(|x| x[i]).sum::<f64>() / n);
        let scale = std::array::from_fn(|i| {
            let var = inputs.iter().map(|x| (x[i] - offset[i]).powi(2)).sum::<f64>() / n;
            if var > 0.0 { var.sqrt() } else { 1.0 }
        });
        Self { offset, scale }
    }

    /// The scaled inputs.
    pub fn apply(&self, x: &[f64; INPUTS]) -> [f64; INPUTS] {
        // An input with offset 0 and scale 1 is passed as it is (the same value, without the division).
        std::array::from_fn(|i| {
            if self.offset[i] == 0.0 && self.scale[i] == 1.0 {
                x[i]
            } else {
                (x[i] - self.offset[i]) / self.scale[i]
            }
        })
    }
}

/// The recent scaled inputs of a stream, newest first, split into segments at jumps of the LM position.
///
/// A jump (the LM position moving more than `jump_threshold_mm` between two samples, as at a fast move
/// between cuts) starts a new segment: lagged values never reach back across it. Before a segment has
/// `lag` samples, lagged values are those of its first sample.
#[derive(Clone, Debug)]
pub struct InputHistory {
    scaling: InputScaling,
    jump_threshold_mm: f64,
    capacity: usize,
    scaled: VecDeque<[f64; INPUTS]>,
    last_position_mm: Option<[f64; 3]>,
}

impl InputHistory {
    /// An empty history keeping `max_lag` past samples (`jump_threshold_mm` infinite: no segments).
    pub fn new(scaling: InputScaling, jump_threshold_mm: f64, max_lag: usize) -> Self {
        Self {
            scaling,
            jump_threshold_mm,
            capacity: max_lag + 1,
            scaled: VecDeque::with_capacity(max_lag + 1),
            last_position_mm: None,
        }
    }

    /// Adds the raw inputs (paper units: the LM position comes first, in mm) of the next sample.
    pub fn push(&mut self, x: &[f64; INPUTS]) {
        let position = [x[0], x[1], x[2]];
        if let Some(last) = self.last_position_mm {
            let step = position.iter().zip(&last).map(|(a, b)| (a - b).powi(2)).sum::<f64>().sqrt();
            if step > self.jump_threshold_mm {
                self.scaled.clear();
            }
        }
        self.last_position_mm = Some(position);
        self.scaled.push_front(self.scaling.apply(x));
        self.scaled.truncate(self.capacity);
    }

    /// The scaled inputs `lag` samples ago within the current segment (clamped to its first sample).
    pub fn past(&self, lag: usize) -> [f64; INPUTS] {
        *self.past_ref(lag)
    }

    /// [`Self::past`] without the copy.
    fn past_ref(&self, lag: usize) -> &[f64; INPUTS] {
        self.scaled.get(lag).or(self.scaled.back()).unwrap_or(&[0.0; INPUTS])
    }

    /// The raw values of `variables` (before each one's scale and clip) into `out`.
    pub fn raw_variables(&self, variables: &[Variable], out: &mut [f64]) {
        for (value, variable) in out.iter_mut().zip(variables) {
            *value = variable.raw(|lag| self.past_ref(lag));
        }
    }

    /// The values of `variables` into `out`.
    pub fn variables(&self, variables: &[Variable], out: &mut [f64]) {
        for (value, variable) in out.iter_mut().zip(variables) {
            *value = variable.finish(variable.raw(|lag| self.past_ref(lag)));
        }
    }

    /// Forgets the stream.
    pub fn clear(&mut self) {
        self.scaled.clear();
        self.last_position_mm = None;
    }

    /// The scaling in use.
    pub fn scaling(&self) -> &InputScaling {
        &self.scaling
    }

    /// The jump threshold in use (mm; infinite for none).
    pub fn jump_threshold_mm(&self) -> f64 {
        self.jump_threshold_mm
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn x(position: f64, rest: f64) -> [f64; INPUTS] {
        let mut x = [rest; INPUTS];
        x[..3].fill(position);
        x
    }

    #[test]
    fn lags_clamp_to_the_first_sample_and_jumps_cut_the_history() {
        let mut h = InputHistory::new(InputScaling::identity(), 10.0, 2);
        h.push(&x(0.0, 1.0));
        assert_eq!(h.past(2), x(0.0, 1.0));
        h.push(&x(1.0, 2.0));
        h.push(&x(2.0, 3.0));
        assert_eq!(h.past(1), x(1.0, 2.0));
        assert_eq!(h.past(2), x(0.0, 1.0));
        // A 100 mm * sqrt(3) step: a new segment.
        h.push(&x(102.0, 4.0));
        assert_eq!(h.past(1), x(102.0, 4.0));
        assert_eq!(h.past(2), x(102.0, 4.0));
    }

    #[test]
    fn standardise_gives_zero_mean_unit_variance() {
        let inputs: Vec<[f64; INPUTS]> = (0..10).map(|i| [i as f64; INPUTS]).collect();
        let s = InputScaling::standardise(&inputs);
        let u: Vec<[f64; INPUTS]> = inputs.iter().map(|x| s.apply(x)).collect();
        let mean = u.iter().map(|v| v[0]).sum::<f64>() / 10.0;
        let var = u.iter().map(|v| v[0] * v[0]).sum::<f64>() / 10.0;
        assert!(mean.abs() < 1e-15 && (var - 1.0).abs() < 1e-12);
    }
}
