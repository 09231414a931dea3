//! The replayed path's placement in the cell (`sim::process::replay`, step 3) puts the robot where the real
//! one stood: along the real hole-milling path, each real joint torque's two modes (the drive train's
//! friction, one per direction of motion) follow the sign of the twin's rate of the same joint.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic, reason = "tests fail loudly")]

use std::path::Path;

use millpose_core::dataset::load_torques;
use millpose_sim::machining::start_configuration;
use millpose_sim::robot::{RobotModel, kr240};
use millpose_sim::scenario::Scenario;
use millpose_sim::twin::machining_config;

/// Pearson's correlation of two equally long series.
fn correlation(a: &[f64], b: &[f64]) -> f64 {
    let n = a.len() as f64;
    let (ma, mb) = (a.iter().sum::<f64>() / n, b.iter().sum::<f64>() / n);
    let cov: f64 = a.iter().zip(b).map(|(x, y)| (x - ma) * (y - mb)).sum();
    let va: f64 = a.iter().map(|x| (x - ma).powi(2)).sum();
    let vb: f64 = b.iter().map(|y| (y - mb).powi(2)).sum();
    cov / (va * vb).sqrt()
}

#[test]
fn the_real_torques_follow_the_replayed_joints_directions_of_motion() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let torques_file = root.join("../../shared/dataset/Torques_Milling_3.mat");
    if !torques_file.is_file() {
        eprintln!("skipped: the public dataset is not at {}", torques_file.display());
        return;
    }
    let scenario = Scenario::load(&root.join("../scenarios/replay/hole-milling.toml")).unwrap();
    let real = load_torques(&torques_file).unwrap();
    let replay = scenario.replay.clone().unwrap();
    let cell = scenario.cell();
    let config = machining_config(&scenario, scenario.file.duration_s);
    let path = config.path();
    let model = RobotModel::from_urdf(&kr240::urdf()).unwrap();
    let base_from_fb = cell.fb_from_base.inverse();
    let desired = |t: f64| base_from_fb * cell.fb_from_workpiece * path.sample(t).workpiece_from_tool;
    let reach = |t: f64, seed: &[f64; 6]| {
        model.inverse_kinematics(&desired(t), &cell.flange_from_tool, seed, &config.ik).unwrap()
    };

    // The twin's joint rates when each real row was taken (central differences over 0.2 s), beside the
    // real torques of that row.
    let (dt, half) = (0.01, 10);
    let steps = (config.duration_secs / dt) as usize;
    let mut q = vec![start_configuration(&model, &desired(0.0), &cell.flange_from_tool, &config.ik).unwrap()];
    for k in 1..=steps {
        let next = reach(k as f64 * dt, &q[k - 1]);
        q.push(next);
    }
    let (mut signs, mut torques) = (vec![Vec::new(); 6], vec![Vec::new(); 6]);
    let mut row = 0;
    for k in half..=steps - half {
        let passed = replay.rows_by(k as f64 * dt);
        if passed <= row || passed > real.len() {
            continue;
        }
        row = passed;
        for j in 0..6 {
            let rate = (q[k + half][j] - q[k - half][j]) / (2.0 * half as f64 * dt);
            // A joint at rest within 0.02 deg/s counts as neither direction.
            signs[j].push(if rate.abs() < 0.02f64.to_radians() { 0.0 } else { rate.signum() });
            torques[j].push(real[row - 1][j]);
        }
    }
    assert!(torques[0].len() > real.len() * 9 / 10, "{} of {} rows", torques[0].len(), real.len());
    let own: Vec<f64> = (0..6).map(|j| correlation(&signs[j], &torques[j])).collect();
    eprintln!("correlation of each real torque with the sign of the twin's rate of its joint: {own:.2?}");
    // Measured: A1 -0.92, A2 0.95, A3 0.95 (A4 0.05, A5 -0.88, A6 -0.78); with the dataset's x along the
    // robot's reach, as before, 0.05, 0.02, 0.02. A1's sign is the other way round (the dataset's x is
    // mirrored against the robot's axes, or its A1 torque counted the other way): the placement is a
    // rotation, and no rotation matches the signs of all three.
    for j in 0..3 {
        assert!(own[j].abs() > 0.85, "A{}: {:.2}", j + 1, own[j]);
    }
    // The arm's axes are told apart: the tangential A1 does not follow the radial A2's direction.
    let crossed = correlation(&signs[1], &torques[0]);
    assert!(crossed.abs() < 0.3, "A1's torque against A2's direction: {crossed:.2}");
}
