//! MAT-files, target and scenario TOML, recording.json and detection files.

use std::path::{Path, PathBuf};

use millpose_core::io::detections::{self, DetectionsFile, ImageDetections, MarkerCorners};
use millpose_core::io::posed_images::{self, CALIBRATION_KIND, POSED_IMAGES_FORMAT, PosedImage, PosedImages};
use millpose_core::io::{Header, PoseMm};
use millpose_core::limits::MAX_MAT_ROWS;
use millpose_core::target::Target;
use millpose_core::target::five_face::FiveFaceConfig;
use millpose_sim::scenario::Scenario;
use millpose_sim::twin::Twin;
use nalgebra::{Isometry3, Translation3, UnitQuaternion};

use super::{Format, Kind, err, root, shared, text, write};

pub(super) fn mat(_dir: &Path) -> Format {
    Format {
        name: "mat",
        kind: Kind::Binary,
        seeds: crate::fuzz::mat::seeds(),
        check: Box::new(|bytes| {
            let rows = millpose_core::dataset::decode_n_by_6(
                bytes,
                Path::new("fuzz.mat"),
                crate::fuzz::mat::VARIABLE,
            )
            .map_err(err)?;
            assert!(rows.len() <= MAX_MAT_ROWS, "{} rows accepted", rows.len());
            assert!(rows.iter().flatten().all(|v| v.is_finite()), "a non-finite value accepted");
            Ok(())
        }),
        generate: Some(crate::fuzz::mat::generate),
        generated_share: 0.6,
        structural: None,
    }
}

pub(super) fn target(dir: &Path) -> Format {
    let path = dir.join("target.toml");
    let mut seeds = vec![FiveFaceConfig::default().build().to_toml().into_bytes()];
    if let Ok(asset) = std::fs::read(root().join("assets/five_face_target.toml")) {
        seeds.push(asset);
    }
    Format {
        name: "target",
        kind: Kind::Text,
        seeds,
        check: Box::new(move |bytes| {
            write(&path, bytes);
            let target = Target::load(&path).map_err(err)?;
            let again = Target::parse(&target.to_toml()).unwrap_or_else(|e| panic!("written back: {e}"));
            assert_eq!(again, target, "a target reads back as written");
            Ok(())
        }),
        generate: None,
        generated_share: 0.0,
        structural: None,
    }
}

pub(super) fn scenario(_dir: &Path) -> Format {
    // Relative paths in a scenario resolve beside it: in the repository's scenarios/ folder.
    let path = root().join("scenarios/fuzzed.toml");
    let mut seeds: Vec<Vec<u8>> = std::fs::read_dir(root().join("scenarios"))
        .map(|entries| {
            let mut files: Vec<PathBuf> = entries.flatten().map(|e| e.path()).collect();
            files.sort();
            files
                .iter()
                .filter(|p| p.extension().is_some_and(|e| e == "toml"))
                .flat_map(std::fs::read)
                .collect()
        })
        .unwrap_or_default();
    if let Some(first) = seeds.first()
        && let Ok(s) = Scenario::parse(&String::from_utf8_lossy(first), &path)
        && let Ok(resolved) = s.resolved_toml(None)
    {
        seeds.push(resolved.into_bytes());
    }
    Format {
        name: "scenario",
        kind: Kind::Text,
        seeds,
        check: Box::new(move |bytes| {
            let scenario = Scenario::parse(text(bytes)?, &path).map_err(err)?;
            let resolved = scenario.resolved_toml(None).unwrap_or_else(|e| panic!("resolving: {e}"));
            let again =
                Scenario::parse(&resolved, &path).unwrap_or_else(|e| panic!("the resolved file: {e}"));
            let twice = again.resolved_toml(None).unwrap_or_else(|e| panic!("resolving again: {e}"));
            assert_eq!(twice, resolved, "the resolved file resolves to itself");
            // The camera's registration renders 200 frames of the cell (seconds a scenario); its inputs are
            // the cell's, checked above, and every scenario run exercises it.
            let mut scenario = scenario;
            scenario.file.errors.hand_eye_registration = false;
            let twin = Twin::prepare(scenario, None).map_err(err)?;
            let schedule = twin.schedule();
            assert!(schedule.count >= 1 && schedule.period_s > 0.0);
            Ok(())
        }),
        generate: None,
        generated_share: 0.0,
        structural: None,
    }
}

pub(super) fn pose(k: usize) -> PoseMm {
    let rotation = UnitQuaternion::from_euler_angles(0.1 * k as f64, -0.2, 0.3);
    PoseMm::of(&Isometry3::from_parts(Translation3::new(0.01 * k as f64, -0.02, 0.9), rotation))
}

pub(super) fn recording(dir: &Path) -> Format {
    let folder = dir.to_path_buf();
    let file = PosedImages {
        header: Header::new(POSED_IMAGES_FORMAT, CALIBRATION_KIND, "fuzz"),
        images: (0..4)
            .map(|k| PosedImage {
                path: format!("frames/{k:06}.png"),
                time_s: Some(k as f64 * 0.1),
                camera_from_target: (k != 2).then(|| pose(k)),
            })
            .collect(),
    };
    let mut seeds = vec![serde_json::to_vec_pretty(&file).unwrap_or_default()];
    if let Ok(truth) = std::fs::read(shared().join("reference/marker_cases/cube/truth.json")) {
        seeds.push(truth);
    }
    seeds.push(
        br#"{"images": [{"path": "a.png"}, {"path": "b.png", "camera_from_target":
        {"rotation": [[1, 0, 0], [0, 1, 0], [0, 0, 1]], "translation_mm": [0, 0, 900]}}]}"#
            .to_vec(),
    );
    Format {
        name: "recording",
        kind: Kind::Text,
        seeds,
        check: Box::new(move |bytes| {
            write(&folder.join("recording.json"), bytes);
            let (_, file) = posed_images::read_dir(&folder).map_err(err)?;
            for image in &file.images {
                if let Some(p) = &image.camera_from_target {
                    let _ = p.to_isometry();
                }
                let _ = detections::file_name(&image.path);
            }
            Ok(())
        }),
        generate: None,
        generated_share: 0.0,
        structural: None,
    }
}

pub(super) fn detections(dir: &Path) -> Format {
    let path = dir.join("detections.json");
    let marker = |id: u32, x: f64| MarkerCorners {
        id,
        corners_px: [[x, 10.0], [x + 30.0, 11.0], [x + 29.0, 40.0], [x - 1.0, 39.5]],
    };
    let image = |k: usize| ImageDetections {
        path: format!("frames/{k:06}.png"),
        width: Some(240),
        height: Some(180),
        detect_secs: Some(0.001),
        error: None,
        markers: vec![marker(3, 20.0 + k as f64), marker(40, 120.0)],
    };
    let file = DetectionsFile {
        format: Some(detections::DETECTIONS_FORMAT.to_string()),
        images: vec![image(0), image(1), ImageDetections::unreadable("bad.png".into(), "cannot read".into())],
    };
    Format {
        name: "detections",
        kind: Kind::Text,
        seeds: vec![serde_json::to_vec_pretty(&file).unwrap_or_default()],
        check: Box::new(move |bytes| {
            write(&path, bytes);
            let by_name = detections::read_by_name(&path, Some((240, 180))).map_err(err)?;
            let loose =
                detections::read_by_name(&path, None).unwrap_or_else(|e| panic!("without a size: {e}"));
            assert_eq!(by_name.len(), loose.len());
            Ok(())
        }),
        generate: None,
        generated_share: 0.0,
        structural: None,
    }
}

pub(super) fn sweep(dir: &Path) -> Format {
    let path = root().join("scenarios/sweeps/scratch-fuzz.toml");
    let _ = dir;
    let seeds = ["m1-calibration.toml", "m1-grid-ci.toml"]
        .iter()
        .filter_map(|name| std::fs::read(root().join("scenarios/sweeps").join(name)).ok())
        .collect();
    Format {
        name: "sweep-toml",
        kind: Kind::Text,
        seeds,
        check: Box::new(move |bytes| {
            // Parsed as if it lay beside the repository's sweeps (its scenario paths are relative to it).
            let sweep = millpose_sim::sweep::Sweep::parse(text(bytes)?, &path).map_err(err)?;
            let _ = sweep.fixed.len();
            Ok(())
        }),
        generate: None,
        generated_share: 0.0,
        structural: None,
    }
}
