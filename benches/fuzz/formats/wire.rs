//! What the live sources read from outside: RSI telegrams, KukaVarProxy messages and KRL values, tracker
//! rows (a file's or a bridge's), and a folder's `frames.csv`.

use std::path::Path;

use millpose_core::image::GrayImage;
use millpose_core::sources::CameraSource;
use millpose_core::sources::folder::{FRAMES_CSV, FolderCamera};
use millpose_core::sources::tracker_csv::parse_row;
use millpose_core::wire::krl;
use millpose_core::wire::kvp::{Answer, Framer, Request};
use millpose_core::wire::rsi::{RsiTags, format_rob, parse_rob};

use super::{Format, Kind, err, text, write};

fn format(name: &'static str, kind: Kind, seeds: Vec<Vec<u8>>, check: super::Check) -> Format {
    Format { name, kind, seeds, check, generate: None, generated_share: 0.0, structural: None }
}

pub(super) fn rsi_telegram(_dir: &Path) -> Format {
    let seed = br#"<Rob TYPE="KUKA"><RIst X="1200.5" Y="0.0" Z="1500.0" A="0.0" B="90.0" C="0.0"/><AIPos A1="7.45" A2="-72.66" A3="95.1" A4="0.0" A5="60.0" A6="0.0"/><GearTorque A1="-210.4" A2="1893.0" A3="-512" A4="12.5" A5="40.25" A6="-3.0"/><Delay D="2"/><IPOC>4208209</IPOC></Rob>"#;
    let tags = RsiTags::default();
    format(
        "rsi-telegram",
        Kind::Text,
        vec![seed.to_vec()],
        Box::new(move |bytes| {
            let t = parse_rob(bytes, &tags)?;
            // What was read is what the controller would send again.
            let again = parse_rob(format_rob(&t, &tags).as_bytes(), &tags).unwrap_or_else(|e| panic!("{e}"));
            assert_eq!(again.ipoc, t.ipoc);
            for (a, b) in again.torques_nm.iter().flatten().zip(t.torques_nm.iter().flatten()) {
                assert!((a - b).abs() <= 1e-4 * b.abs().max(1.0), "{a} {b}");
            }
            Ok(())
        }),
    )
}

pub(super) fn kvp_stream(_dir: &Path) -> Format {
    let answer = |id: u16, value: &str| Answer { id, mode: 0, value: value.to_string(), ok: true }.encode();
    let mut seed =
        answer(1, &krl::format_axes("E6AXIS", &[7.45, -72.66, 95.1, 0.0, 60.0, 0.0], 6)).unwrap_or_default();
    seed.extend(
        answer(2, "{E6AXIS: A1 -210.4, A2 1893.0, A3 -512, A4 12.5, A5 40.25, A6 -3.0}").unwrap_or_default(),
    );
    seed.extend(Request::read(3, "$TORQUE_AXIS_ACT[2]").encode().unwrap_or_default());
    format(
        "kvp-stream",
        Kind::Binary,
        vec![seed],
        Box::new(|bytes| {
            let mut framer = Framer::default();
            framer.push(bytes);
            let mut whole = 0;
            while let Some(m) = framer.next_message() {
                assert!(m.len() <= millpose_core::wire::kvp::MAX_MESSAGE);
                whole += m.len();
                // A message is an answer or a request; what decodes encodes to a message that decodes the same
                // (an answer's status byte other than 1 reads as a failure, written back as 0).
                match (Answer::decode(&m), Request::decode(&m)) {
                    (Ok(a), _) => {
                        let again = Answer::decode(&a.encode().unwrap_or_else(|e| panic!("{e}")));
                        assert_eq!(again.as_ref(), Ok(&a));
                        if let Ok(v) = krl::parse(&a.value) {
                            let _ = krl::axes(&v);
                        }
                    }
                    (_, Ok(r)) => assert_eq!(r.encode().unwrap_or_else(|e| panic!("{e}")), m),
                    (Err(e), Err(_)) => return Err(e),
                }
            }
            assert_eq!(whole + framer.pending(), bytes.len());
            if framer.pending() > 0 { Err("an incomplete message".to_string()) } else { Ok(()) }
        }),
    )
}

pub(super) fn krl_value(_dir: &Path) -> Format {
    let seeds = [
        krl::format_axes("E6AXIS", &[7.45, -72.66, 95.1, 0.0, 60.0, 0.0], 6),
        "{E6POS: X 1200.5, Y -3.2, Z 1500.0, A 0.0, B 90.0, C 0.0, S 6, T 27, E1 0.0}".to_string(),
        "{FRAME: X 1.0, Y {A1 1.0}, Z TRUE, N \"text\", M #T1}".to_string(),
    ];
    format(
        "krl-value",
        Kind::Text,
        seeds.into_iter().map(String::into_bytes).collect(),
        Box::new(|bytes| {
            let value = krl::parse(text(bytes)?)?;
            if let Ok(axes) = krl::axes(&value) {
                let again =
                    krl::parse(&krl::format_axes("E6AXIS", &axes, 0)).unwrap_or_else(|e| panic!("{e}"));
                let back = krl::axes(&again).unwrap_or_else(|e| panic!("{e}"));
                for (a, b) in back.iter().zip(&axes) {
                    assert!((a - b).abs() <= 1e-6 * b.abs().max(1.0), "{a} {b}");
                }
            }
            Ok(())
        }),
    )
}

pub(super) fn tracker_row(_dir: &Path) -> Format {
    format(
        "tracker-row",
        Kind::Text,
        vec![b"17,1700000000,1700090000,2101.25,-30.5,1250.0,0.0,1.0,0.0,0.0,ok".to_vec()],
        Box::new(|bytes| {
            let m = parse_row(text(bytes)?)?;
            assert!((m.fb_from_tool.rotation.quaternion().norm() - 1.0).abs() < 1e-9);
            assert!(m.fb_from_tool.translation.vector.iter().all(|v| v.is_finite()));
            Ok(())
        }),
    )
}

pub(super) fn frames_csv(dir: &Path) -> Format {
    let image = GrayImage::new(8, 6);
    for k in 0..3 {
        let _ = image.save_png(&dir.join(format!("frame_{k:06}.png")));
    }
    let seeds = vec![
        b"index,device_ts_ns,host_ts_ns,exposure_us,file\n0,1000,2000,500,frame_000000.png\n2,3000,4000,500,frame_000002.png\n".to_vec(),
        b"index,device_ts_ns,host_ts_ns,exposure_us\n0,1000,2000,500\n1,2000,3000,500\n".to_vec(),
    ];
    let dir = dir.to_path_buf();
    format(
        "frames-csv",
        Kind::Text,
        seeds,
        Box::new(move |bytes| {
            write(&dir.join(FRAMES_CSV), bytes);
            let mut camera = FolderCamera::open(&dir, "folder:fuzz").map_err(err)?;
            let mut previous: Option<(usize, f64)> = None;
            while let Some(frame) = camera.next_frame().map_err(err)? {
                if let Some((index, time)) = previous {
                    assert!(frame.index > index && frame.time_s >= time);
                }
                previous = Some((frame.index, frame.time_s));
            }
            Ok(())
        }),
    )
}

/// The twin's calibration.toml text (what `run` writes), or `None` where the twin cannot be set up.
fn calibration_text() -> Option<String> {
    let scenario =
        millpose_sim::scenario::Scenario::load_with(&super::root().join("scenarios/milling-1.toml"), &[])
            .ok()?;
    let twin = millpose_sim::twin::Twin::prepare(scenario, Some(1.0)).ok()?;
    millpose_core::io::calibration::to_toml(&twin.calibration).ok()
}

pub(super) fn calibration_toml(dir: &Path) -> Format {
    let path = dir.join("calibration.toml");
    let dir = dir.to_path_buf();
    format(
        "calibration-toml",
        Kind::Text,
        calibration_text().map(String::into_bytes).into_iter().collect(),
        Box::new(move |bytes| {
            write(&path, bytes);
            let (calibration, _) = millpose_core::io::calibration::load_with_text(&path).map_err(err)?;
            // What was read writes back to a file that reads the same (the rotations to rounding).
            let again =
                millpose_core::io::calibration::to_toml(&calibration).unwrap_or_else(|e| panic!("{e}"));
            let back = millpose_core::io::calibration::parse(&again, &dir).unwrap_or_else(|e| panic!("{e}"));
            for (a, b) in [
                (calibration.fb_from_camera, back.fb_from_camera),
                (calibration.target_from_tool, back.target_from_tool),
            ] {
                let d = a.inverse() * b;
                let scale = a.translation.vector.norm().max(1.0);
                assert!(d.rotation.angle() < 1e-9 && d.translation.vector.norm() < 1e-9 * scale);
            }
            assert_eq!(calibration.camera, back.camera);
            Ok(())
        }),
    )
}

pub(super) fn mcap_recording(dir: &Path) -> Format {
    use millpose_core::io::mcap_recording::{
        McapCamera, McapRecorder, McapRobot, McapTracker, read_calibration,
    };
    use millpose_core::sources::{
        CameraFrame, RobotState, RobotStream, TrackerMeasurement, TrackerStatus, TrackerStream,
    };
    let seed_path = dir.join("seed.mcap");
    let mut seeds = Vec::new();
    if let Some(text) = calibration_text()
        && let Ok(mut recorder) = McapRecorder::create(&seed_path, &text)
    {
        for k in 0..3 {
            let t = k as f64 * 0.1;
            let state = RobotState {
                seq: k,
                time_s: t,
                device_time_s: t,
                torques_nm: [1.0; 6],
                joints_rad: Some([0.1; 6]),
                flange_mm_deg: None,
            };
            let m = TrackerMeasurement {
                meas_id: k,
                time_s: t,
                device_time_s: t,
                fb_from_tool: nalgebra::Isometry3::translation(1.0, 0.0, 0.5),
                status: TrackerStatus::Ok,
            };
            let frame = CameraFrame {
                index: k as usize,
                time_s: t,
                device_time_s: t,
                exposure_us: 500.0,
                image: GrayImage::new(16, 12),
            };
            let _ = recorder
                .robot(&state)
                .and_then(|()| recorder.tracker(&m))
                .and_then(|()| recorder.frame(&frame));
        }
        if recorder.finish().is_ok() {
            seeds.extend(std::fs::read(&seed_path));
        }
    }
    let path = dir.join("fuzz.mcap");
    format(
        "mcap-recording",
        Kind::Binary,
        seeds,
        Box::new(move |bytes| {
            write(&path, bytes);
            read_calibration(&path, "mcap:fuzz").map_err(err)?;
            let mut camera = McapCamera::open(&path, "mcap:fuzz").map_err(err)?;
            while let Some(frame) = camera.next_frame().map_err(err)? {
                assert_eq!(frame.image.data.len(), frame.image.width * frame.image.height);
            }
            let mut robot = McapRobot::open(&path, "mcap:fuzz").map_err(err)?;
            while robot.next_state().map_err(err)?.is_some() {}
            let mut tracker = McapTracker::open(&path, "mcap:fuzz").map_err(err)?;
            while tracker.next_measurement().map_err(err)?.is_some() {}
            Ok(())
        }),
    )
}
