//! Every input format millpose reads, each with its seeds (honest files, made here or taken from the
//! repository), the entry point it goes through (the one the commands use) and what an accepted input must
//! still satisfy: decoded images are within the limits and go through the detector, cameras project and
//! unproject, targets and scenarios write back to files that read the same, models correct a stream.

mod files;
mod images;
mod models;
mod wire;

use std::path::{Path, PathBuf};

use super::Verdict;
use super::mutate::Rng;
use files::{detections, mat, recording, scenario, sweep, target};
use images::{camera, image};
use models::{ekf_model, lstm_model, lstm_weights, model_manifest, snfir_model};
use wire::{calibration_toml, frames_csv, krl_value, kvp_stream, mcap_recording, rsi_telegram, tracker_row};

/// How a format's inputs are mutated.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Kind {
    /// Bytes only.
    Binary,
    /// Mostly by token and line, sometimes by byte.
    Text,
}

/// A check of one input.
pub type Check = Box<dyn Fn(&[u8]) -> Verdict>;
/// A structural mutation in place.
pub type Mutation = fn(&mut Vec<u8>, &mut Rng);
/// Makes a format, its scratch files in the folder given.
type Maker = fn(&Path) -> Format;

/// Every format by name.
const MAKERS: [(&str, Maker); 20] = [
    ("mat", mat),
    ("image", image),
    ("camera", camera),
    ("target", target),
    ("scenario", scenario),
    ("recording", recording),
    ("detections", detections),
    ("snfir-model", snfir_model),
    ("lstm-model", lstm_model),
    ("lstm-weights", lstm_weights),
    ("rsi-telegram", rsi_telegram),
    ("kvp-stream", kvp_stream),
    ("krl-value", krl_value),
    ("tracker-row", tracker_row),
    ("frames-csv", frames_csv),
    ("calibration-toml", calibration_toml),
    ("mcap-recording", mcap_recording),
    ("ekf-model", ekf_model),
    ("sweep-toml", sweep),
    ("model-manifest", model_manifest),
];

/// The names of all formats.
pub fn names() -> Vec<&'static str> {
    MAKERS.iter().map(|(name, _)| *name).collect()
}

/// One input format.
pub struct Format {
    /// Its name in the tally.
    pub name: &'static str,
    /// How it is mutated.
    pub kind: Kind,
    /// Honest inputs, each of which the check accepts.
    pub seeds: Vec<Vec<u8>>,
    /// The entry point and the checks of an accepted input; a broken check panics.
    pub check: Check,
    /// A generator of whole inputs, where random bytes rarely reach the structure.
    pub generate: Option<fn(&mut Rng) -> Vec<u8>>,
    /// The share of inputs generated rather than mutated.
    pub generated_share: f64,
    /// A structural mutation (size fields rewritten with valid checksums).
    pub structural: Option<Mutation>,
}

pub(super) fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

pub(super) fn shared() -> PathBuf {
    root().join("../shared")
}

pub(super) fn err(e: impl std::fmt::Display) -> String {
    e.to_string()
}

pub(super) fn write(path: &Path, bytes: &[u8]) {
    std::fs::write(path, bytes).unwrap_or_else(|e| panic!("writing {}: {e}", path.display()));
}

/// All formats, their scratch files in `work`. `names` keeps only those named (all when empty).
pub fn formats(work: &Path, names: &[String]) -> Vec<Format> {
    let wanted = |n: &str| names.is_empty() || names.iter().any(|w| w == n);
    let mut out = Vec::new();
    for (name, make) in MAKERS {
        if wanted(name) {
            let dir = work.join(name);
            std::fs::create_dir_all(&dir).unwrap_or_else(|e| panic!("{}: {e}", dir.display()));
            out.push(make(&dir));
        }
    }
    out
}

pub(super) fn text(bytes: &[u8]) -> Result<&str, String> {
    std::str::from_utf8(bytes).map_err(|e| format!("not UTF-8: {e}"))
}

/// Checks that every seed of `format` is accepted (a campaign of refused seeds would prove nothing).
pub fn check_seeds(format: &Format) -> Result<(), String> {
    for (k, seed) in format.seeds.iter().enumerate() {
        (format.check)(seed).map_err(|e| format!("{}: seed {k} refused: {e}", format.name))?;
    }
    if format.seeds.is_empty() {
        return Err(format!("{}: no seeds", format.name));
    }
    Ok(())
}
