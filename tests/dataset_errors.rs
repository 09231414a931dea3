//! Bad dataset input gets a clear error that names the file and what was wrong, never a panic.

#![allow(
    clippy::unwrap_used,
    clippy::expect_used,
    clippy::panic,
    reason = "tests and benchmarks fail loudly"
)]

mod common;

use std::path::Path;

use millpose_core::Error;
use millpose_core::dataset::{self, FileKind, Process, write_matrix};
use millpose_core::eval::{self, CrossValidationConfig};
use millpose_core::progress::NoProgress;

fn write_valid(dir: &Path, rows: usize) {
    dataset::write_suffix(dir, "1", &common::synthetic_recording(rows, 7)).unwrap();
}

#[test]
fn a_written_recording_reads_back_unchanged() {
    let dir = tempfile::tempdir().unwrap();
    let recording = common::synthetic_recording(100, 3);
    dataset::write_suffix(dir.path(), "1", &recording).unwrap();
    let back = dataset::load_process(dir.path(), Process::Milling1).unwrap();
    assert_eq!(back.len(), 100);
    for (a, b) in back.samples.iter().zip(&recording.samples) {
        assert_eq!(a.torques_nm, b.torques_nm);
        // mm/deg conversion on the way out and back: a few ulps.
        assert!((a.truth.position_m - b.truth.position_m).norm() < 1e-15);
        assert!((a.camera_lm.rpy_rad - b.camera_lm.rpy_rad).norm() < 1e-15);
    }
}

#[test]
fn missing_file_names_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let err = dataset::load_process(dir.path(), Process::Milling2).unwrap_err();
    assert!(matches!(err, Error::Io { .. }), "{err}");
    assert!(err.to_string().contains("Camera_LM_Milling_2.mat"), "{err}");
}

#[test]
fn a_text_file_is_not_a_mat_file() {
    let dir = tempfile::tempdir().unwrap();
    write_valid(dir.path(), 50);
    std::fs::write(FileKind::GroundTruth.path(dir.path(), "1"), "Tx,Ty,Tz\n1,2,3\n").unwrap();
    let err = dataset::load_process(dir.path(), Process::Milling1).unwrap_err();
    assert!(matches!(err, Error::NotMatFile { .. }), "{err}");
    assert!(err.to_string().contains("Ground_Truth_Milling_1.mat"), "{err}");
}

#[test]
fn wrong_variable_lists_what_is_there() {
    let dir = tempfile::tempdir().unwrap();
    write_valid(dir.path(), 50);
    write_matrix(&FileKind::Torques.path(dir.path(), "1"), "tau", 1, 6, &[0.0; 6]).unwrap();
    let err = dataset::load_process(dir.path(), Process::Milling1).unwrap_err();
    match &err {
        Error::MissingVariable { expected, found, .. } => {
            assert_eq!(expected, "Torques_Milling_1");
            assert_eq!(found, &vec!["tau".to_string()]);
        }
        other => panic!("expected MissingVariable, got {other}"),
    }
}

#[test]
fn wrong_shape_says_what_it_found() {
    let dir = tempfile::tempdir().unwrap();
    write_valid(dir.path(), 50);
    write_matrix(&FileKind::Torques.path(dir.path(), "1"), "Torques_Milling_1", 2, 5, &[0.0; 10]).unwrap();
    let err = dataset::load_process(dir.path(), Process::Milling1).unwrap_err();
    assert!(matches!(err, Error::WrongShape { .. }), "{err}");
    assert!(err.to_string().contains("2 x 5"), "{err}");
}

#[test]
fn non_finite_values_name_row_and_column() {
    let dir = tempfile::tempdir().unwrap();
    write_valid(dir.path(), 50);
    let mut values = vec![1.0; 4 * 6];
    values[2 * 4 + 3] = f64::NAN; // column 3, row 4 (1-based), column-major
    write_matrix(&FileKind::CameraLm.path(dir.path(), "1"), "Camera_LM_Milling_1", 4, 6, &values).unwrap();
    let err = dataset::load_process(dir.path(), Process::Milling1).unwrap_err();
    match err {
        Error::NonFinite { row, column, .. } => assert_eq!((row, column), (4, 3)),
        other => panic!("expected NonFinite, got {other}"),
    }
}

#[test]
fn row_counts_must_agree() {
    let dir = tempfile::tempdir().unwrap();
    write_valid(dir.path(), 50);
    let short = common::synthetic_recording(40, 7);
    let rows: Vec<[f64; 6]> = short.samples.iter().map(|s| s.torques_nm).collect();
    dataset::write_n_by_6(&FileKind::Torques.path(dir.path(), "1"), "Torques_Milling_1", &rows).unwrap();
    let err = dataset::load_process(dir.path(), Process::Milling1).unwrap_err();
    assert!(matches!(err, Error::RowCountMismatch { lm_rows: 50, torque_rows: 40, .. }), "{err}");
}

#[test]
fn too_few_rows_for_the_library_is_an_error() {
    let recording = common::synthetic_recording(600, 1);
    let method =
        millpose_core::correct::snfir::Snfir::new(millpose_core::correct::snfir::SnfirConfig::paper());
    let err =
        eval::evaluate(&recording, &method, &CrossValidationConfig::default(), &NoProgress).unwrap_err();
    match err {
        Error::TooFewRows { required, actual, .. } => {
            assert_eq!(actual, 600);
            assert_eq!(required, 1087); // 326 training rows at 30 %
        }
        other => panic!("expected TooFewRows, got {other}"),
    }
}

#[test]
fn unknown_process_lists_the_known_ones() {
    let err = Process::from_name("milling-4").unwrap_err();
    assert!(err.to_string().contains("milling-roll"), "{err}");
}
