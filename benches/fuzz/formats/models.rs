//! Model files: SNFIR's TOML, LSTM's TOML description and its safetensors weights.

use std::path::{Path, PathBuf};

use millpose_core::correct::Corrector;
use millpose_core::correct::lstm::{Lstm, LstmConfig, LstmModel};
use millpose_core::correct::snfir::model::SnfirModel;
use millpose_core::correct::snfir::{Snfir, SnfirConfig};
use millpose_core::pose::XyzRpy;
use millpose_core::progress::NoProgress;
use millpose_core::recording::{Measurement, Sample};
use nalgebra::Vector3;

use super::{Check, Format, Kind, err, write};

/// A smooth synthetic recording for training the model seeds.
pub(super) fn samples(n: usize) -> Vec<Sample> {
    (0..n)
        .map(|k| {
            let t = k as f64 * 0.1;
            let position = Vector3::new(1.5 + 0.1 * (0.3 * t).sin(), 0.2 * (0.2 * t).cos(), 1.2);
            let torques = std::array::from_fn(|j| 100.0 * ((j + 1) as f64 * 0.05 * t).sin());
            let truth = XyzRpy::new(position, Vector3::new(0.01, -0.02, 0.03));
            let lm =
                XyzRpy::new(position + Vector3::new(2e-4 * torques[1] / 100.0, 1e-4, 0.0), truth.rpy_rad);
            Sample { camera_lm: lm, truth, torques_nm: torques }
        })
        .collect()
}

pub(super) fn stream(model_corrector: &mut dyn Corrector) {
    for (k, s) in samples(30).iter().enumerate() {
        let mut m: Measurement = s.measurement();
        if k == 12 {
            m.camera_lm.position_m.x += 0.5; // a jump
        }
        let _ = model_corrector.correct(&m);
    }
}

pub(super) fn snfir_model(dir: &Path) -> Format {
    let path = dir.join("m.snfir.toml");
    let model =
        Snfir::new(SnfirConfig::improved()).train_model(&samples(2000)).unwrap_or_else(|e| panic!("{e}"));
    model.save(&path).unwrap_or_else(|e| panic!("{e}"));
    let seed = std::fs::read(&path).unwrap_or_default();
    Format {
        name: "snfir-model",
        kind: Kind::Text,
        seeds: vec![seed],
        check: Box::new(move |bytes| {
            write(&path, bytes);
            let model = SnfirModel::load(&path).map_err(err)?;
            stream(&mut model.corrector());
            Ok(())
        }),
        generate: None,
        generated_share: 0.0,
        structural: None,
    }
}

pub(super) fn small_lstm(dir: &Path) -> Vec<PathBuf> {
    let config = LstmConfig { hidden: 4, window: 8, batch: 8, steps: 3, ..LstmConfig::default() };
    let model = Lstm::new(config).train_model(&samples(200), &NoProgress).unwrap_or_else(|e| panic!("{e}"));
    model.save(dir, "m").unwrap_or_else(|e| panic!("{e}"))
}

pub(super) fn lstm_check(path: PathBuf, mutated: PathBuf) -> Check {
    Box::new(move |bytes| {
        write(&mutated, bytes);
        let model = LstmModel::load(&path).map_err(err)?;
        stream(&mut model.corrector());
        Ok(())
    })
}

/// An LSTM model of its own in `dir` (the description is file 0, the weights file 1), of which file
/// `mutated` is fed the inputs.
fn lstm_format(dir: &Path, name: &'static str, kind: Kind, mutated: usize) -> Format {
    let files = small_lstm(dir);
    Format {
        name,
        kind,
        seeds: vec![std::fs::read(&files[mutated]).unwrap_or_default()],
        check: lstm_check(files[0].clone(), files[mutated].clone()),
        generate: None,
        generated_share: 0.0,
        structural: None,
    }
}

pub(super) fn lstm_model(dir: &Path) -> Format {
    lstm_format(dir, "lstm-model", Kind::Text, 0)
}

pub(super) fn lstm_weights(dir: &Path) -> Format {
    lstm_format(dir, "lstm-weights", Kind::Binary, 1)
}

pub(super) fn ekf_model(dir: &Path) -> Format {
    use millpose_core::correct::ekf::filter::EkfCorrector;
    use millpose_core::correct::ekf::fit::EkfModel;
    let path = dir.join("m.ekf.toml");
    let model = EkfModel::fit(&samples(600), &millpose_core::correct::ekf::EkfConfig::default())
        .unwrap_or_else(|e| panic!("{e}"));
    model.save(&path).unwrap_or_else(|e| panic!("{e}"));
    let seed = std::fs::read(&path).unwrap_or_default();
    Format {
        name: "ekf-model",
        kind: Kind::Text,
        seeds: vec![seed],
        check: Box::new(move |bytes| {
            write(&path, bytes);
            let model = EkfModel::load(&path).map_err(err)?;
            stream(&mut EkfCorrector::new(model));
            Ok(())
        }),
        generate: None,
        generated_share: 0.0,
        structural: None,
    }
}

pub(super) fn model_manifest(dir: &Path) -> Format {
    use millpose_core::correct::MethodName;
    use millpose_core::correct::ekf::filter::EkfCorrector;
    use millpose_core::correct::ekf::fit::EkfModel;
    use millpose_core::correct::model_file::{self, TrainedOn};
    let path = dir.join("m.model.toml");
    let model = EkfModel::fit(&samples(600), &millpose_core::correct::ekf::EkfConfig::default())
        .unwrap_or_else(|e| panic!("{e}"));
    let trained_on =
        TrainedOn { dataset: "fuzz".to_string(), process: "milling-1".to_string(), rows: 600, first_row: 0 };
    model_file::save(&path, MethodName::Ekf, &EkfCorrector::new(model), 0.1, trained_on)
        .unwrap_or_else(|e| panic!("{e}"));
    let seed = std::fs::read(&path).unwrap_or_default();
    Format {
        name: "model-manifest",
        kind: Kind::Text,
        seeds: vec![seed],
        check: Box::new(move |bytes| {
            write(&path, bytes);
            let (manifest, _, mut corrector) = model_file::load(&path).map_err(err)?;
            assert!(manifest.sample_period_s.is_finite() && manifest.sample_period_s > 0.0);
            stream(corrector.as_mut());
            Ok(())
        }),
        generate: None,
        generated_share: 0.0,
        structural: None,
    }
}
