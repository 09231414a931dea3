//! The LSTM as a differentiable candle graph, for training (and for checking the streaming step).
//!
//! One layer with PyTorch's gate order `i, f, g, o` and one combined gate bias, unrolled over time from a
//! zero state, then the output `y_t = W_o h_t + b_o + W_s x_t` (a linear head on the hidden state plus a
//! bias-free linear skip from the inputs). Inputs are time-major, `(time, batch, features)`, so that each
//! time step is a contiguous block of rows.

use candle_core::{D, DType, Device, Result, Tensor, Var};

use super::model::LstmWeights;
use crate::correct::features::OUTPUTS;

/// The trainable parameters as candle variables.
#[derive(Debug)]
pub struct LstmNet {
    hidden: usize,
    features: usize,
    /// `(4H, F)`.
    input_weights: Var,
    /// `(4H, H)`.
    recurrent_weights: Var,
    /// `(4H)`.
    gate_bias: Var,
    /// `(6, H)`.
    head_weights: Var,
    /// `(6)`.
    head_bias: Var,
    /// `(6, F)`.
    skip_weights: Var,
}

impl LstmNet {
    /// Variables holding `weights` in `dtype` (`F32` to train, `F64` for gradient checks), on the CPU.
    pub fn new(weights: &LstmWeights, dtype: DType) -> Result<Self> {
        let (h, f) = (weights.hidden, weights.features);
        let var = |values: &[f64], shape: (usize, usize)| -> Result<Var> {
            let t = Tensor::from_slice(values, shape, &Device::Cpu)?.to_dtype(dtype)?;
            Var::from_tensor(&t)
        };
        let vector = |values: &[f64]| -> Result<Var> {
            let t = Tensor::from_slice(values, values.len(), &Device::Cpu)?.to_dtype(dtype)?;
            Var::from_tensor(&t)
        };
        Ok(Self {
            hidden: h,
            features: f,
            input_weights: var(&weights.input_weights, (4 * h, f))?,
            recurrent_weights: var(&weights.recurrent_weights, (4 * h, h))?,
            gate_bias: vector(&weights.gate_bias)?,
            head_weights: var(&weights.head_weights, (OUTPUTS, h))?,
            head_bias: vector(&weights.head_bias)?,
            skip_weights: var(&weights.skip_weights, (OUTPUTS, f))?,
        })
    }

    /// Hidden units.
    pub fn hidden(&self) -> usize {
        self.hidden
    }

    /// The variables, in the order of [`LstmWeights`]' fields.
    pub fn vars(&self) -> Vec<Var> {
        vec![
            self.input_weights.clone(),
            self.recurrent_weights.clone(),
            self.gate_bias.clone(),
            self.head_weights.clone(),
            self.head_bias.clone(),
            self.skip_weights.clone(),
        ]
    }

    /// The outputs `(T, B, 6)` for standardised inputs `x` of shape `(T, B, F)`, from a zero state.
    pub fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let (steps, batch, features) = x.dims3()?;
        let h = self.hidden;
        let rows = x.reshape((steps * batch, features))?;
        let input_t = self.input_weights.t()?;
        // [W_ih W_hh]^T, (F + H, 4H): from the second step on, one product of [x_t h_{t-1}] gives the gates
        // (half the products of separate input and recurrent parts; each product has a fixed cost in candle).
        let joint_t =
            Tensor::cat(&[self.input_weights.as_tensor(), self.recurrent_weights.as_tensor()], 1)?.t()?;
        let mut state: Option<(Tensor, Tensor)> = None;
        let mut hidden_states = Vec::with_capacity(steps);
        for t in 0..steps {
            let x_t = rows.narrow(0, t * batch, batch)?;
            let gates = match &state {
                None => x_t.matmul(&input_t)?,
                Some((h_prev, _)) => Tensor::cat(&[&x_t, h_prev], 1)?.matmul(&joint_t)?,
            }
            .broadcast_add(&self.gate_bias)?;
            // One sigmoid over all gates (the g block is unused) costs less than four narrow sigmoids.
            let sig = candle_nn::ops::sigmoid(&gates)?;
            let input_gate = sig.narrow(1, 0, h)?;
            let output_gate = sig.narrow(1, 3 * h, h)?;
            let candidate = gates.narrow(1, 2 * h, h)?.tanh()?;
            let c = match &state {
                None => (input_gate * candidate)?,
                Some((_, c_prev)) => {
                    let forget_gate = sig.narrow(1, h, h)?;
                    ((forget_gate * c_prev)? + (input_gate * candidate)?)?
                }
            };
            let h_new = (output_gate * c.tanh()?)?;
            hidden_states.push(h_new.clone());
            state = Some((h_new, c));
        }
        let hidden_rows = Tensor::cat(&hidden_states, 0)?;
        let head = hidden_rows.matmul(&self.head_weights.t()?)?.broadcast_add(&self.head_bias)?;
        let skip = rows.matmul(&self.skip_weights.t()?)?;
        (head + skip)?.reshape((steps, batch, OUTPUTS))
    }

    /// The training loss of the outputs for `x` against standardised targets `y` `(T, B, 6)`:
    /// [`path_loss`].
    pub fn loss(&self, x: &Tensor, y: &Tensor) -> Result<Tensor> {
        path_loss(&self.forward(x)?, y)
    }

    /// The current parameter values.
    pub fn weights(&self) -> Result<LstmWeights> {
        let values =
            |v: &Var| -> Result<Vec<f64>> { v.as_tensor().flatten_all()?.to_dtype(DType::F64)?.to_vec1() };
        Ok(LstmWeights {
            hidden: self.hidden,
            features: self.features,
            input_weights: values(&self.input_weights)?,
            recurrent_weights: values(&self.recurrent_weights)?,
            gate_bias: values(&self.gate_bias)?,
            head_weights: values(&self.head_weights)?,
            head_bias: values(&self.head_bias)?,
            skip_weights: values(&self.skip_weights)?,
        })
    }
}

/// The paper's loss (its Eq. 20): the mean over batch and time of the Euclidean norm of the 6-d error,
/// `sqrt(sum_j d_j^2 + 1e-8)` (the 1e-8 keeps the gradient finite at zero error).
pub fn path_loss(prediction: &Tensor, target: &Tensor) -> Result<Tensor> {
    let squared = (prediction - target)?.sqr()?.sum_keepdim(D::Minus1)?;
    (squared + 1e-8)?.sqrt()?.mean_all()
}
