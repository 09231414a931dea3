//! One source of randomness. Every random draw of millpose comes from a stream named here ([`streams`]),
//! keyed by a seed (the scenario's, or a method's) and, for the per-frame streams, the frame's index, so a
//! draw depends only on its seed, its stream and its key: never on what else was drawn before, on which
//! thread, or in which order.
//!
//! Three generators, each where it fits: ChaCha8 (the `rand` crate) for the twin's draws, SplitMix64
//! ([`splitmix`]) where a stream must be cheap to start per key (LSTM training, a dark pixel's Poisson
//! draw), and a counter-based hash of a key and a counter ([`counter`]) for per-pixel sensor noise, which
//! needs no sequence at all. Distributions over any of them are in [`normal`].

pub mod counter;
pub mod normal;
pub mod splitmix;
pub mod streams;

pub use normal::standard_normal;
pub use splitmix::{SplitMix64, mix64};
pub use streams::{FrameStream, Stream, TrainingStream};
