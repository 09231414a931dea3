//! Reports of evaluations, a model the commands depend on: the results of every method on a recording
//! ([`ProcessResults`], from [`evaluate_recording`]), and what is made of them: the JSON document
//! ([`document`], the type of which is `millpose_core::io::report`), the text table ([`table`]) and PNG
//! plots ([`plots`]). It knows no command.

pub mod plots;
pub mod table;

use std::path::Path;

use anyhow::{Context, Result};
use millpose_core::correct::{Corrector, Method};
use millpose_core::eval::{self, CrossValidationConfig, MethodResult};
use millpose_core::io::report::{ProcessReport, ReportDocument};
use millpose_core::recording::Recording;

use crate::progress::TerminalProgress;

/// The results of one process (or scenario).
pub struct ProcessResults {
    /// Process name.
    pub process: String,
    /// The recording (for plots).
    pub recording: Recording,
    /// One result per method, in the order asked.
    pub methods: Vec<MethodResult>,
}

/// The colour of a trajectory or a method's lines, the same in the PNG plots and the rerun recording:
/// ground truth near black, LM red, each method its own (RGB).
pub fn colour(name: &str) -> [u8; 3] {
    match name {
        "truth" => [40, 40, 40],
        "lm" => [214, 39, 40],
        "ekf" => [148, 103, 189],
        "snfir-paper" => [255, 127, 14],
        "snfir" => [44, 160, 44],
        "lstm" => [31, 119, 180],
        _ => [23, 190, 207],
    }
}

/// The report document of `results` (without a run's sections).
pub fn document(results: &[ProcessResults]) -> ReportDocument {
    ReportDocument::new(
        results.iter().map(|r| ProcessReport::of(&r.process, r.recording.len(), &r.methods)).collect(),
    )
}

/// Trains and validates every method on one recording (saving each trained model into `save_models` if
/// given, naming the files on stderr when `announce`).
pub fn evaluate_recording(
    name: &str,
    recording: Recording,
    methods: &[Box<dyn Method>],
    cv: &CrossValidationConfig,
    progress: &TerminalProgress,
    save_models: Option<&Path>,
    announce: bool,
) -> Result<ProcessResults> {
    let mut results = Vec::with_capacity(methods.len());
    for method in methods {
        progress.job(format!("{name} {}", method.name()));
        let mut save = |fraction: f64, corrector: &dyn Corrector| -> millpose_core::Result<()> {
            if let Some(dir) = save_models {
                let stem = format!("{name}_{}_train{:02.0}", method.name(), fraction * 100.0);
                for path in corrector.save(dir, &stem)? {
                    if announce {
                        eprintln!("wrote {}", path.display());
                    }
                }
            }
            Ok(())
        };
        let result = eval::evaluate_with(&recording, method.as_ref(), cv, progress, &mut save)
            .with_context(|| format!("evaluating {} on {name}", method.name()))?;
        progress.job_done();
        results.push(result);
    }
    Ok(ProcessResults { process: name.to_string(), recording, methods: results })
}
