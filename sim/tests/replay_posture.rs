//! The replayed path's placement in the cell (`sim::process::replay`, step 3) puts the robot where the real
//! one stood and turns the tool as it did, and the cell's wrist (A5 below 0, the spindle tilted from A6)
//! moves as the real one: each real joint torque's two modes (the drive train's friction, one per direction
//! of motion) follow the sign of the twin's rate of the same joint along the replayed path. How far apart
//! those modes lie, split so, sizes the drives' default Coulomb friction (`DrivesSection::default`).

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic, reason = "tests fail loudly")]

use std::path::Path;

use millpose_core::dataset::load_torques;
use millpose_core::stats::{median_midpoint, pearson};
use millpose_sim::machining::start_configuration;
use millpose_sim::robot::{RobotModel, kr240};
use millpose_sim::scenario::{DrivesSection, Scenario};
use millpose_sim::twin::machining_config;

/// Per joint, one value per real row.
type PerJoint = Vec<Vec<f64>>;

/// Per joint, the twin's joint rates (rad/s) along the replay of `process` when each real row was taken
/// (central differences over 0.2 s of the inverse kinematics every 10 ms), beside that row's real torques;
/// `None` without the public dataset.
fn replayed(process: &str, torques: &str) -> Option<(PerJoint, PerJoint)> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let torques_file = root.join("../../shared/dataset").join(torques);
    if !torques_file.is_file() {
        eprintln!("skipped: the public dataset is not at {}", torques_file.display());
        return None;
    }
    let scenario = Scenario::load(&root.join(format!("../scenarios/replay/{process}.toml"))).unwrap();
    let real = load_torques(&torques_file).unwrap();
    let replay = scenario.replay.clone().unwrap();
    let cell = scenario.cell();
    let config = machining_config(&scenario, scenario.file.duration_s);
    let path = config.path();
    let model = RobotModel::from_urdf(&kr240::urdf()).unwrap();
    let base_from_fb = cell.fb_from_base.inverse();
    let desired = |t: f64| base_from_fb * cell.fb_from_workpiece * path.sample(t).workpiece_from_tool;
    let (dt, half) = (0.01, 10);
    let steps = (config.duration_secs / dt) as usize;
    let mut q = vec![
        start_configuration(&model, &desired(0.0), &cell.flange_from_tool, cell.a5_negative, &config.ik)
            .unwrap(),
    ];
    for k in 1..=steps {
        let next =
            model.inverse_kinematics(&desired(k as f64 * dt), &cell.flange_from_tool, &q[k - 1], &config.ik);
        q.push(next.unwrap());
    }
    let (mut rates, mut torques) = (vec![Vec::new(); 6], vec![Vec::new(); 6]);
    let mut row = 0;
    for k in half..=steps - half {
        let passed = replay.rows_by(k as f64 * dt);
        if passed <= row || passed > real.len() {
            continue;
        }
        row = passed;
        for j in 0..6 {
            rates[j].push((q[k + half][j] - q[k - half][j]) / (2.0 * half as f64 * dt));
            torques[j].push(real[row - 1][j]);
        }
    }
    assert!(torques[0].len() > real.len() * 9 / 10, "{} of {} rows", torques[0].len(), real.len());
    Some((rates, torques))
}

/// A rate's direction: a joint within 0.02 deg/s of rest counts as neither.
fn signs(rates: &[f64]) -> Vec<f64> {
    rates.iter().map(|r| if r.abs() < 0.02f64.to_radians() { 0.0 } else { r.signum() }).collect()
}

fn mean_abs_deg_s(rates: &[f64]) -> f64 {
    rates.iter().map(|r| r.abs()).sum::<f64>() / rates.len() as f64 * 180.0 / std::f64::consts::PI
}

#[test]
fn the_real_arm_torques_follow_the_replayed_joints_directions() {
    let Some((rates, torques)) = replayed("hole-milling", "Torques_Milling_3.mat") else { return };
    let own: Vec<f64> = (0..6).map(|j| pearson(&signs(&rates[j]), &torques[j])).collect();
    eprintln!("hole-milling: each real torque against the sign of the twin's rate of its joint: {own:.2?}");
    // Measured: A1 -0.92, A2 0.96, A3 0.96, A4 -0.91, A5 0.79, A6 -0.75; with the dataset's x along the
    // robot's reach, as before, A1-A3 0.07, 0.01, 0.01. The joints whose axes lie in the vertical plane of
    // the reach (A1, and A4 and A6, which undo A1's turn of the tool) come out reversed and those across it
    // (A2, A3, A5) do not: what a mirror across that plane does to turns, so the dataset's x is mirrored
    // against the robot's axes (the placement is a rotation, and no rotation matches all six). The wrist's
    // pair needs the cell's A5 below 0 (with A5 above 0, A5 comes out reversed too: -0.82) and the
    // spindle's tilt (upright, A4 does not move: 0.00).
    let mirrored = [true, false, false, true, false, true];
    for j in 0..6 {
        let agreement = if mirrored[j] { -own[j] } else { own[j] };
        assert!(agreement > 0.7, "A{}: {:.2}", j + 1, own[j]);
    }
    // The arm's axes are told apart: the tangential A1 does not follow the radial A2's direction (measured
    // 0.05).
    let crossed = pearson(&signs(&rates[1]), &torques[0]);
    eprintln!("A1's torque against A2's direction: {crossed:.2}");
    assert!(crossed.abs() < 0.3, "A1's torque against A2's direction: {crossed:.2}");
}

#[test]
fn on_milling_roll_the_wrist_turns_the_tool_as_the_real_torques_show() {
    let Some((rates, torques)) = replayed("milling-roll", "Torques_Milling_Roll.mat") else { return };
    let speed: Vec<f64> = rates.iter().map(|r| mean_abs_deg_s(r)).collect();
    let own: Vec<f64> = (0..6).map(|j| pearson(&signs(&rates[j]), &torques[j])).collect();
    eprintln!("milling-roll: mean joint speeds {speed:.2?} deg/s; torque against direction {own:.2?}");
    // Measured: A4 18.5, A5 2.4, A6 15.0 deg/s (the spindle upright: 12.3, 2.0, 10.5); the real tau4 and
    // tau6 against their joints' directions -0.91 and -0.92, tau5 0.00 (the real tau5 has no modes on
    // milling-roll). Read as a roll about x, the turn would be A5's (9.8 deg/s, A4 and A6 under 1.4 with the
    // spindle upright). The bound on A5, a quarter of the slower of A4 and A6 (3.8 deg/s), sits between the
    // two readings.
    assert!(speed[4] < 0.25 * speed[3].min(speed[5]), "{speed:.2?}");
    assert!(own[3].abs() > 0.85 && own[5].abs() > 0.85, "{own:.2?}");
}

/// Each joint's friction as the real torques show it: half the distance between the median torque while
/// the twin's joint moves one way and while it moves the other (faster than 0.3 deg/s either way; `None`
/// with fewer than 50 rows in either).
fn modes(rates: &PerJoint, torques: &PerJoint) -> Vec<Option<f64>> {
    let moving = 0.3f64.to_radians();
    (0..6)
        .map(|j| {
            let (mut up, mut down) = (Vec::new(), Vec::new());
            for (r, t) in rates[j].iter().zip(&torques[j]) {
                if *r > moving {
                    up.push(*t);
                } else if *r < -moving {
                    down.push(*t);
                }
            }
            (up.len() >= 50 && down.len() >= 50)
                .then(|| (median_midpoint(&mut up) - median_midpoint(&mut down)).abs() / 2.0)
        })
        .collect()
}

#[test]
fn the_arms_default_friction_is_the_mean_of_the_four_recordings_modes() {
    let recordings = [
        ("milling-1", "Torques_Milling_1.mat"),
        ("milling-2", "Torques_Milling_2.mat"),
        ("hole-milling", "Torques_Milling_3.mat"),
        ("milling-roll", "Torques_Milling_Roll.mat"),
    ];
    let mut measured = Vec::new();
    for (process, torques) in recordings {
        let Some((rates, real)) = replayed(process, torques) else { return };
        let m = modes(&rates, &real);
        eprintln!("{process}: each real torque's modes, half apart: {m:.0?} N m");
        measured.push(m);
    }
    // Measured (N m): A2 642, 634, 947, 991 and A3 301, 295, 599, 715 on milling-1, milling-2, hole-milling
    // and milling-roll. The two recordings that reverse A2 and A3 all the time (the helix, the roll) show
    // 1.5-2.4 times the contours' friction; hole-milling's A3 falls from 776 to 538 over its 761 s, as a
    // gearbox warming does (in eighths of it), milling-roll's holds about 710 over 4 600 s. One cell cannot
    // give both, so the default is their mean, 804 and 478, rounded to 800 and 480; the 5 % bound leaves
    // room for the rounding and for paths replayed a little differently, not for another sizing.
    let default = DrivesSection::default().coulomb_friction_nm;
    for j in [1, 2] {
        let each: Vec<f64> = measured.iter().map(|m| m[j].unwrap()).collect();
        let mean = each.iter().sum::<f64>() / each.len() as f64;
        eprintln!("A{}: mean {mean:.0}, default {}", j + 1, default[j]);
        assert!((default[j] - mean).abs() < 0.05 * mean, "A{}: {each:.0?} against {}", j + 1, default[j]);
        // The contours' and the reversing processes' differ by far more than the 5 % above (milling-1's
        // is 0.80 and 0.63 of the mean, milling-roll's 1.23 and 1.50), so the bound tells a default sized
        // on milling-1 alone (680 and 330 before) from their mean.
        assert!(each[0] < 0.85 * mean && each[3] > 1.15 * mean, "A{}: {each:.0?}", j + 1);
    }
}
