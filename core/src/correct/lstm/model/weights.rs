//! The LSTM's parameters and its streaming step: plain f64, no candle (what a corrector runs per sample).

use crate::correct::features::OUTPUTS;
use crate::random::SplitMix64;

/// The parameters of one LSTM layer with its output head, row-major.
#[derive(Clone, Debug, PartialEq)]
pub struct LstmWeights {
    /// Hidden units H.
    pub hidden: usize,
    /// Inputs per time step F.
    pub features: usize,
    /// `(4H, F)`: gate blocks i, f, g, o.
    pub input_weights: Vec<f64>,
    /// `(4H, H)`.
    pub recurrent_weights: Vec<f64>,
    /// `(4H)`: the one bias of the gates.
    pub gate_bias: Vec<f64>,
    /// `(6, H)`: the head on the hidden state.
    pub head_weights: Vec<f64>,
    /// `(6)`.
    pub head_bias: Vec<f64>,
    /// `(6, F)`: the bias-free skip from the inputs.
    pub skip_weights: Vec<f64>,
}

/// The recurrent state (hidden and cell) of a stream.
#[derive(Clone, Debug, PartialEq)]
pub struct LstmState {
    /// Hidden state h (H).
    pub hidden: Vec<f64>,
    /// Cell state c (H).
    pub cell: Vec<f64>,
}

impl LstmState {
    /// The zero state of `hidden` units.
    pub fn zeros(hidden: usize) -> Self {
        Self { hidden: vec![0.0; hidden], cell: vec![0.0; hidden] }
    }

    /// Back to zero.
    pub fn clear(&mut self) {
        self.hidden.fill(0.0);
        self.cell.fill(0.0);
    }
}

fn sigmoid(x: f64) -> f64 {
    1.0 / (1.0 + (-x).exp())
}

impl LstmWeights {
    /// PyTorch's initialisation, drawn from `rng`: every LSTM weight uniform in +-1/sqrt(H) (the gate bias
    /// the sum of two such draws, as `b_ih + b_hh`), the head uniform in +-1/sqrt(H), the skip in
    /// +-1/sqrt(F).
    pub fn initial(hidden: usize, features: usize, rng: &mut SplitMix64) -> Self {
        let lstm_bound = 1.0 / (hidden.max(1) as f64).sqrt();
        let skip_bound = 1.0 / (features.max(1) as f64).sqrt();
        let mut draw = |n: usize, bound: f64| -> Vec<f64> { (0..n).map(|_| rng.symmetric(bound)).collect() };
        let input_weights = draw(4 * hidden * features, lstm_bound);
        let recurrent_weights = draw(4 * hidden * hidden, lstm_bound);
        let bias_ih = draw(4 * hidden, lstm_bound);
        let bias_hh = draw(4 * hidden, lstm_bound);
        let head_weights = draw(OUTPUTS * hidden, lstm_bound);
        let head_bias = draw(OUTPUTS, lstm_bound);
        let skip_weights = draw(OUTPUTS * features, skip_bound);
        Self {
            hidden,
            features,
            input_weights,
            recurrent_weights,
            gate_bias: bias_ih.iter().zip(&bias_hh).map(|(a, b)| a + b).collect(),
            head_weights,
            head_bias,
            skip_weights,
        }
    }

    /// The name, values and shape of every tensor, in file order.
    pub fn tensors(&self) -> [(&'static str, &[f64], Vec<usize>); 6] {
        let (h, f) = (self.hidden, self.features);
        [
            ("lstm.input_weights", self.input_weights.as_slice(), vec![4 * h, f]),
            ("lstm.recurrent_weights", self.recurrent_weights.as_slice(), vec![4 * h, h]),
            ("lstm.gate_bias", self.gate_bias.as_slice(), vec![4 * h]),
            ("head.weights", self.head_weights.as_slice(), vec![OUTPUTS, h]),
            ("head.bias", self.head_bias.as_slice(), vec![OUTPUTS]),
            ("skip.weights", self.skip_weights.as_slice(), vec![OUTPUTS, f]),
        ]
    }

    /// Checks that every tensor has its size and only finite values.
    pub fn check(&self) -> Result<(), String> {
        if self.hidden == 0 || self.features == 0 {
            return Err(format!("hidden {} and features {} must be positive", self.hidden, self.features));
        }
        for (name, values, shape) in self.tensors() {
            let expected: usize = shape.iter().product();
            if values.len() != expected {
                return Err(format!("{name} has {} values, expected {expected} ({shape:?})", values.len()));
            }
            if let Some(v) = values.iter().find(|v| !v.is_finite()) {
                return Err(format!("{name} holds {v}"));
            }
        }
        Ok(())
    }

    /// One time step on standardised inputs `x` (F): updates `state` and returns the standardised output.
    /// `gates` is scratch space of 4H values.
    pub fn step(&self, x: &[f64], state: &mut LstmState, gates: &mut [f64]) -> [f64; OUTPUTS] {
        let (h, f) = (self.hidden, self.features);
        for (r, gate) in gates.iter_mut().enumerate().take(4 * h) {
            let wi = &self.input_weights[r * f..(r + 1) * f];
            let wh = &self.recurrent_weights[r * h..(r + 1) * h];
            let input: f64 = wi.iter().zip(x).map(|(w, v)| w * v).sum();
            let recurrent: f64 = wh.iter().zip(&state.hidden).map(|(w, v)| w * v).sum();
            *gate = self.gate_bias[r] + input + recurrent;
        }
        for k in 0..h {
            let input_gate = sigmoid(gates[k]);
            let forget_gate = sigmoid(gates[h + k]);
            let candidate = gates[2 * h + k].tanh();
            let output_gate = sigmoid(gates[3 * h + k]);
            state.cell[k] = forget_gate * state.cell[k] + input_gate * candidate;
            state.hidden[k] = output_gate * state.cell[k].tanh();
        }
        std::array::from_fn(|o| {
            let head: f64 =
                self.head_weights[o * h..(o + 1) * h].iter().zip(&state.hidden).map(|(w, v)| w * v).sum();
            let skip: f64 = self.skip_weights[o * f..(o + 1) * f].iter().zip(x).map(|(w, v)| w * v).sum();
            self.head_bias[o] + head + skip
        })
    }
}
