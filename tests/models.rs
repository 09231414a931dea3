//! Every trainable method's model written by `model_file::save` and read back by `model_file::load`
//! corrects a stream exactly as the trained one does; a manifest of another layout or format is refused.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic, reason = "tests fail loudly")]

mod common;

use millpose_core::correct::model_file::{self, TrainedOn};
use millpose_core::correct::{MethodName, MethodOptions};
use millpose_core::progress::NoProgress;

#[test]
fn saved_models_correct_as_the_trained_ones() {
    let recording = common::synthetic_recording(2200, 3);
    let (train, test) = recording.samples.split_at(2000);
    let dir = tempfile::tempdir().unwrap();
    let options = MethodOptions { lstm_iterations: 30, ..MethodOptions::default() };
    for name in [MethodName::SnfirPaper, MethodName::Snfir, MethodName::Ekf, MethodName::Lstm] {
        let method = name.build(&options).unwrap();
        let mut trained = method.train(train, &NoProgress).unwrap();
        let path = dir.path().join(format!("{}.model.toml", name.name()));
        let on =
            TrainedOn { dataset: "synthetic".into(), process: "milling-1".into(), rows: 2000, first_row: 0 };
        let files = model_file::save(&path, name, trained.as_ref(), 0.1, on).unwrap();
        assert!(files.len() >= 2, "{name}: {files:?}");
        let (manifest, loaded_name, mut loaded) = model_file::load(&path).unwrap();
        assert_eq!((loaded_name, manifest.sample_period_s), (name, 0.1));
        // The files keep every value to the last bit; the bound allows only for sums taken in another order
        // (a loaded SNFIR model lists its terms per output, the trained one per library column).
        for (k, s) in test.iter().enumerate() {
            let (a, b) = (trained.correct(&s.measurement()), loaded.correct(&s.measurement()));
            let close =
                (a.position_m - b.position_m).norm() < 1e-12 && (a.rpy_rad - b.rpy_rad).norm() < 1e-12;
            assert!(close, "{name} row {k}: {a:?} vs {b:?}");
        }
        let text = std::fs::read_to_string(&path).unwrap();
        let bad = dir.path().join("bad.model.toml");
        std::fs::write(&bad, text.replace("millpose-model/1", "millpose-model/7")).unwrap();
        assert!(model_file::load(&bad).err().unwrap().to_string().contains("expected `millpose-model/1`"));
        std::fs::write(&bad, text.replace("\"tau1\"", "\"q1\"")).unwrap();
        assert!(model_file::load(&bad).err().unwrap().to_string().contains("input layout"));
    }
}
