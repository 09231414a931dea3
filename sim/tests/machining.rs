//! Machining runs of the twin: determinism, tracking, deflection under the cutting forces, torques, the
//! tracker's noise, and the errors a bad configuration gets.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic, reason = "tests fail loudly")]

use millpose_core::dataset::Process;
use millpose_core::progress::NoProgress;
use millpose_sim::Error;
use millpose_sim::cell::Cell;
use millpose_sim::machining::{MachiningConfig, MachiningRun, simulate};
use millpose_sim::process::paths::ProcessSpec;
use nalgebra::Isometry3;

fn run(
    process: Process,
    secs: f64,
    edit: impl FnOnce(&mut MachiningConfig, &mut Cell),
) -> Result<MachiningRun, Error> {
    let mut cell = Cell::default();
    let mut config = MachiningConfig::new(ProcessSpec::of(process), secs);
    edit(&mut config, &mut cell);
    simulate(&cell, &config, &NoProgress)
}

fn deviation_mm(s: &millpose_sim::machining::MachiningSample) -> f64 {
    (s.fb_from_tool.translation.vector - s.fb_from_tool_commanded.translation.vector).norm() * 1000.0
}

/// rapier's regression tests compare raw bits of two runs; so do we: same configuration and seeds, same
/// streams, bit for bit.
#[test]
fn same_configuration_and_seed_give_identical_streams() {
    let a = run(Process::Milling1, 3.0, |_, _| {}).unwrap();
    let b = run(Process::Milling1, 3.0, |_, _| {}).unwrap();
    assert_eq!(a.samples.len(), 30);
    assert_eq!(a.samples, b.samples);
    let c = run(Process::Milling1, 3.0, |config, _| config.seed = 2).unwrap();
    assert_ne!(a.samples[5].torques_nm, c.samples[5].torques_nm, "another seed, other torque noise");
}

/// Without cutting forces the arm follows the path to a few hundredths of a millimetre; cutting deflects
/// the tool by the gearbox compliance, 0.03-0.16 mm per 100 N (facts file).
#[test]
fn follows_the_path_and_deflects_under_the_cutting_forces() {
    let air = run(Process::Milling1, 8.0, |config, _| config.cutting_forces = false).unwrap();
    let cut = run(Process::Milling1, 8.0, |_, _| {}).unwrap();
    let max_air = air.samples.iter().skip(10).map(deviation_mm).fold(0.0, f64::max);
    assert!(max_air < 0.03, "air cutting deviates {max_air:.3} mm");
    let loaded: Vec<_> = cut.samples.iter().skip(10).filter(|s| s.cutting_force_n.norm() > 20.0).collect();
    assert!(loaded.len() > 20, "{} loaded samples", loaded.len());
    for s in loaded {
        let per_100_n = deviation_mm(s) / s.cutting_force_n.norm() * 100.0;
        assert!(
            (0.01..0.25).contains(&per_100_n),
            "deflection {per_100_n:.3} mm per 100 N at t = {}",
            s.time_secs
        );
    }
}

/// Reported torques have the real cell's magnitudes (gravity dominates axes 2 and 3; the dataset has
/// -1474 and -3512 N m at the NAS 979 start, with a counterbalance on axis 2 that a bare machining run
/// leaves out: scenarios put it in through `[drives]`).
#[test]
fn torques_have_realistic_magnitudes() {
    let r = run(Process::Milling1, 2.0, |_, _| {}).unwrap();
    for s in &r.samples {
        let t = s.torques_nm;
        assert!((500.0..4000.0).contains(&t[1].abs()) && (500.0..4000.0).contains(&t[2].abs()), "{t:?}");
        // The wrist's: tau5 holds the payload's first moment (about 300 N m, the real mean 250-286).
        assert!(t[3].abs() < 300.0 && (150.0..600.0).contains(&t[4]) && t[5].abs() < 100.0, "{t:?}");
    }
}

/// The tracker's ground truth differs from the true tool pose by its noise: 5 um per axis in position plus
/// the 0.005 deg orientation noise over the probe-to-tool lever.
#[test]
fn tracker_ground_truth_has_the_configured_noise() {
    let r = run(Process::HoleMilling, 20.0, |_, _| {}).unwrap();
    let errors: Vec<f64> = r
        .samples
        .iter()
        .map(|s| (s.fb_from_tool_tracker.translation.vector - s.fb_from_tool.translation.vector).norm() * 1e6)
        .collect();
    let rms = (errors.iter().map(|e| e * e).sum::<f64>() / errors.len() as f64).sqrt();
    // Lever ~0.2 m x 8.7e-5 rad x sqrt(2 axes) = 25 um and 5 um x sqrt(3): about 25 um RMS; 200 samples.
    assert!((12.0..45.0).contains(&rms), "tracker RMS error {rms:.1} um");
}

/// The wrist's configuration is the cell's (KUKA's Status bit 2), and either reaches the same tool poses;
/// the joints that turn whole revolutions start at their angles nearest 0 (the hole's first pose solved to
/// A6 at 350 deg, 10 deg from its limit, before).
#[test]
fn the_wrist_takes_the_configuration_the_cell_asks_for() {
    let hole = run(Process::HoleMilling, 1.0, |_, _| {}).unwrap();
    let q = hole.samples[0].joints_rad;
    assert!([q[0], q[3], q[5]].iter().all(|v| v.abs() <= std::f64::consts::PI), "{q:?}");
    let below = run(Process::Milling1, 2.0, |_, cell| cell.a5_negative = true).unwrap();
    let above = run(Process::Milling1, 2.0, |_, cell| cell.a5_negative = false).unwrap();
    assert!(below.samples.iter().all(|s| s.joints_rad[4] < 0.0));
    assert!(above.samples.iter().all(|s| s.joints_rad[4] > 0.0));
    let mut widest: f64 = 0.0;
    for (b, a) in below.samples.iter().zip(&above.samples) {
        widest = widest.max((b.fb_from_tool.translation.vector - a.fb_from_tool.translation.vector).norm());
    }
    // Measured 0.024 mm: the two wrists deflect differently under the cut (the arm follows the path within
    // 0.03 mm in air, `follows_the_path_and_deflects_under_the_cutting_forces`).
    assert!(widest < 0.05e-3, "the tools {:.4} mm apart", widest * 1e3);
}

#[test]
fn bad_configurations_say_where() {
    let far =
        run(Process::Milling1, 1.0, |_, cell| cell.fb_from_base = Isometry3::translation(-4.5, 0.0, -0.8))
            .unwrap_err();
    assert!(matches!(far, Error::Unreachable { .. }), "{far}");
    assert!(far.to_string().contains("t = 0.000") && far.to_string().contains("a5_negative"), "{far}");
    let limits = run(Process::MillingYaw, 30.0, |config, _| config.process.orientation_amplitude_deg = 400.0)
        .unwrap_err();
    assert!(matches!(limits, Error::JointLimit { joint: 6, .. } | Error::Singular { .. }), "{limits}");
    let nan = run(Process::Milling1, f64::NAN, |_, _| {}).unwrap_err();
    assert!(matches!(nan, Error::InvalidConfig { .. }), "{nan}");
}
