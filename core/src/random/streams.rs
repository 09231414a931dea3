//! The named streams. A stream's salt or number is part of every run's bits: changing one changes what
//! every scenario of every seed draws, so they are fixed here and nowhere else.

use rand::SeedableRng;
use rand::rngs::ChaCha8Rng;

use super::splitmix::{GOLDEN_GAMMA, SplitMix64, mix64};

/// The twin's streams that run through a scenario: ChaCha8 generators seeded with the scenario's seed
/// mixed with the stream's salt, drawn in sequence.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Stream {
    /// The cell's construction and calibration errors, drawn once per scenario.
    CellErrors,
    /// The laser tracker's measurement noise, each measurement in turn (the machining run's and the
    /// calibration motion's alike: one instrument).
    Tracker,
    /// The drives' torque-report noise, each report in turn.
    Torques,
    /// The lighting of the target's faces, drawn once per camera.
    Lights,
    /// The faults `millpose serve --faults` injects on the wire, each telegram and frame in turn.
    WireFaults,
}

impl Stream {
    /// Mixed into the seed: the stream's name in ASCII (the torques have the seed itself).
    const fn salt(self) -> u64 {
        match self {
            Self::CellErrors => 0x6572_726f_7273,   // "errors"
            Self::Tracker => 0x0074_7261_636b_6572, // "tracker"
            Self::Torques => 0,
            Self::Lights => 0x6c69_6768_7473,     // "lights"
            Self::WireFaults => 0x6661_756c_7473, // "faults"
        }
    }

    /// The stream's generator for `seed`.
    pub fn rng(self, seed: u64) -> ChaCha8Rng {
        ChaCha8Rng::seed_from_u64(seed ^ self.salt())
    }
}

/// Streams of one camera frame, keyed by the seed and the frame's index: a frame's draws do not depend on
/// which other frames were made, in which order or on which thread.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FrameStream {
    /// The frame clock: trigger jitter, then whether the frame is dropped.
    Clock,
    /// The sensor: the key of the frame's pixel noise ([`super::counter`]).
    Sensor,
}

/// Mixed into a frame's noise key for the Poisson draws of its dark pixels ("dark pix").
const DARK_PIXEL_SALT: u64 = 0x6461_726b_2070_6978;

impl FrameStream {
    const fn number(self) -> u64 {
        match self {
            Self::Clock => 1,
            Self::Sensor => 2,
        }
    }

    /// The stream's generator for frame `index` of `seed`.
    pub fn rng(self, seed: u64, index: usize) -> ChaCha8Rng {
        let z = seed
            ^ (index as u64).wrapping_mul(GOLDEN_GAMMA)
            ^ self.number().wrapping_mul(0xbf58_476d_1ce4_e5b9);
        ChaCha8Rng::seed_from_u64(mix64(z))
    }

    /// The uniforms of pixel `pixel`'s exact Poisson draw in the frame whose noise key is `key` (the rare
    /// dark pixels that need several uniforms).
    pub fn dark_pixel(key: u64, pixel: u32) -> SplitMix64 {
        SplitMix64::new(mix64(key ^ DARK_PIXEL_SALT) ^ u64::from(pixel))
    }
}

/// Streams of training a correction method, keyed by the method's seed.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum TrainingStream {
    /// The LSTM's initial weights.
    LstmInit,
    /// The LSTM's mini-batch windows.
    LstmWindows,
    /// The LSTM's input noise.
    LstmNoise,
}

impl TrainingStream {
    const fn number(self) -> u64 {
        match self {
            Self::LstmInit => 1,
            Self::LstmWindows => 2,
            Self::LstmNoise => 3,
        }
    }

    /// The stream's generator for `seed`.
    pub fn rng(self, seed: u64) -> SplitMix64 {
        SplitMix64::stream(seed, self.number())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::RngExt;

    #[test]
    fn streams_of_one_seed_differ_and_repeat() {
        let first = |mut rng: ChaCha8Rng| rng.random::<u64>();
        let draws = [
            first(Stream::CellErrors.rng(1)),
            first(Stream::Tracker.rng(1)),
            first(Stream::Torques.rng(1)),
            first(Stream::Lights.rng(1)),
            first(FrameStream::Clock.rng(1, 0)),
            first(FrameStream::Sensor.rng(1, 0)),
            first(FrameStream::Sensor.rng(1, 1)),
        ];
        for i in 0..draws.len() {
            for j in 0..i {
                assert_ne!(draws[i], draws[j], "streams {i} and {j}");
            }
        }
        assert_eq!(first(Stream::Tracker.rng(5)), first(Stream::Tracker.rng(5)));
        assert_ne!(TrainingStream::LstmInit.rng(3).next_u64(), TrainingStream::LstmNoise.rng(3).next_u64());
    }
}
