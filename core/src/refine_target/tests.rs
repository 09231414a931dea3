#![allow(clippy::unwrap_used, reason = "tests fail loudly")]

use super::sightings::junction_partners;
use super::view_mask::quad_gap;
use super::*;
use crate::aruco::Detection;
use crate::target::JunctionMode;
use crate::target::five_face::FiveFaceConfig;
use nalgebra::{Isometry3, Point2, Point3, Translation3, UnitQuaternion, Vector2, Vector3};

/// A deterministic pseudo-random value in [-1, 1), the `k`-th of the test data's stream.
fn noise(k: usize) -> f64 {
    2.0 * crate::random::splitmix::uniform_at(0x5851_f42d, k as u64) - 1.0
}

/// Settings for [`setup`]'s target, whose prints are distorted (each corner moved on its own, by 0.3
/// mm) and seen where they are, junction corners too, as well at every view angle: only the whole
/// residual with a loose shape prior recovers them, and every view is as good as any.
fn distorted() -> RefineConfig {
    RefineConfig {
        junctions: JunctionMode::Point,
        shape_prior_mm: 0.3,
        view_weight_power: 0.0,
        ..RefineConfig::default()
    }
}

/// The CAD target, a built one with corner errors of about 0.3 mm, a camera and views of the built one
/// turned about three axes, with corner noise of `pixel_noise` px.
fn setup(pixel_noise: f64) -> (Camera, Target, Target, Vec<Observation>) {
    let cad = FiveFaceConfig::default().build();
    let mut built = cad.clone();
    let mut k = 0;
    for m in &mut built.markers {
        for c in &mut m.corners_m {
            *c += Vector3::new(noise(k), noise(k + 1), noise(k + 2)) * 0.3e-3 * 3f64.sqrt();
            k += 3;
        }
    }
    let (camera, observations) = views(&cad, &built, pixel_noise, 0.0, 0.0);
    (camera, cad, built, observations)
}

/// A camera and views of `built` turned about three axes, with corner noise of `pixel_noise` px; each
/// junction corner of `cad` is seen `slide_px` along its side edge towards the marker's other end (as a
/// face in front that cuts the marker moves it), and every corner `grazing_px * (1 / cos - 1)` px
/// outwards, `cos` that of the marker's view angle (a detector's consistent error that grows towards
/// grazing views).
fn views(
    cad: &Target,
    built: &Target,
    pixel_noise: f64,
    slide_px: f64,
    grazing_px: f64,
) -> (Camera, Vec<Observation>) {
    let junctions = cad.junction_corners();
    let mut k = 1 << 20;
    let camera = Camera::pinhole(640, 480, 1250.0, 1250.0, 319.5, 239.5);
    let mut observations = Vec::new();
    for i in 0..90 {
        let axis = [Vector3::x_axis(), Vector3::y_axis(), Vector3::z_axis()][i / 30];
        let angle = 0.5 * (std::f64::consts::TAU * (i % 30) as f64 / 30.0).sin();
        let pose = Isometry3::from_parts(
            Translation3::new(0.0, 0.0, 1.2),
            UnitQuaternion::from_axis_angle(&Vector3::x_axis(), 2.5)
                * UnitQuaternion::from_axis_angle(&axis, angle),
        );
        let camera_in_target = pose.inverse() * Point3::origin();
        let mut detections = Vec::new();
        for (i, m) in built.markers.iter().enumerate() {
            if m.normal().dot(&(camera_in_target - m.centre()))
                <= 0.2 * (camera_in_target - m.centre()).norm()
            {
                continue;
            }
            let projected = m.corners_m.map(|c| camera.project(&(pose * c)).unwrap());
            let middle = projected.iter().map(|p| p.coords).sum::<Vector2<f64>>() / 4.0;
            let to_eye = camera_in_target - m.centre();
            let outwards = grazing_px * (to_eye.norm() / m.normal().dot(&to_eye) - 1.0);
            let mut corners_px = [Point2::origin(); 4];
            for (j, p) in projected.iter().enumerate() {
                let partner = [(j + 3) % 4, (j + 1) % 4].into_iter().find(|&n| !junctions[i][n]);
                let slide = match partner {
                    Some(n) if junctions[i][j] => (projected[n] - p).normalize() * slide_px,
                    _ => Vector2::zeros(),
                };
                let grazing = (p.coords - middle).normalize() * outwards;
                corners_px[j] = p + slide + grazing + Vector2::new(noise(k), noise(k + 1)) * pixel_noise;
                k += 2;
            }
            detections.push(Detection { id: m.id, corners_px, bit_errors: 0, edge_rms_px: None });
        }
        observations.push(Observation { camera_from_target: pose, detections });
    }
    (camera, observations)
}

#[test]
fn junction_partners_are_the_wedges_low_corners_neighbours() {
    let cad = FiveFaceConfig::default().build();
    let partners = junction_partners(&cad, true);
    assert_eq!(partners.iter().flatten().count(), 40);
    assert_eq!((partners[4 * 4 + 2], partners[4 * 4 + 3]), (Some(4 * 4 + 1), Some(4 * 4)));
    assert!(junction_partners(&cad, false).iter().all(Option::is_none));
}

#[test]
fn junction_corners_seen_cut_are_recovered_from_across_their_side_edges() {
    // Built as the twin builds it: each face moved rigidly (0.3 mm, 0.3 deg), the wedges with it.
    let cad = FiveFaceConfig::default().build();
    let mut built = cad.clone();
    for (g, members) in cad.plane_groups().iter().enumerate() {
        let centre = members.iter().map(|&i| cad.markers[i].centre().coords).sum::<Vector3<f64>>()
            / members.len() as f64;
        let n = |a: usize| noise(7 * g + a);
        let turn = UnitQuaternion::from_scaled_axis(Vector3::new(n(0), n(1), n(2)) * 0.3f64.to_radians());
        let shift = Vector3::new(n(3), n(4), n(5)) * 0.3e-3;
        for &i in members {
            for c in &mut built.markers[i].corners_m {
                *c = Point3::from(centre + turn * (c.coords - centre) + shift);
            }
        }
    }
    // The detector puts every junction corner 0.4 px along its side edge, the same way in every view.
    let (camera, observations) = views(&cad, &built, 0.05, 0.4, 0.0);
    let error = |junctions: JunctionMode| {
        let config = RefineConfig {
            junctions,
            shape_prior_mm: 0.02,
            view_weight_power: 0.0,
            ..RefineConfig::default()
        };
        let (refined, _) = refine_target(&camera, &cad, &observations, &config).unwrap();
        corner_rms_m(&seen(&refined, &observations), &built).unwrap()
    };
    let before = corner_rms_m(&seen(&cad, &observations), &built).unwrap();
    let (across, point) = (error(JunctionMode::Across), error(JunctionMode::Point));
    assert!(before > 0.2e-3, "{before}");
    assert!(across < 0.03e-3, "across: {before} -> {across} m");
    assert!(point > 2.0 * across, "point: {before} -> {point} m, across {across} m");
}

#[test]
fn views_nearer_face_on_fix_the_corners_when_grazing_ones_are_worse() {
    // Square prints placed with 0.3 mm errors, every corner seen 0.1 px outwards at 60 deg and 0.19 px at
    // 70 deg (none face-on), the same in every view.
    let (_, cad, built, _) = setup(0.0);
    let mut built_square = cad.clone();
    for (m, b) in built_square.markers.iter_mut().zip(&built.markers) {
        let shift = b.centre() - m.centre();
        for c in &mut m.corners_m {
            *c += shift;
        }
    }
    let (camera, observations) = views(&cad, &built_square, 0.02, 0.0, 0.1);
    // The priors barely count (a tight shape, a loose placement) for either: the weights do not win by
    // leaning on them.
    let error = |view_weight_power: f64| {
        let config = RefineConfig {
            view_weight_power,
            shape_prior_mm: 1e-3,
            prior_mm: 5.0,
            ..RefineConfig::default()
        };
        let (refined, _) = refine_target(&camera, &cad, &observations, &config).unwrap();
        corner_rms_m(&seen(&refined, &observations), &built_square).unwrap()
    };
    let (alike, weighted) = (error(0.0), error(RefineConfig::default().view_weight_power));
    assert!(weighted < 0.7 * alike, "weighted {weighted} m, alike {alike} m");
    let bad = RefineConfig { view_weight_power: -1.0, ..RefineConfig::default() };
    assert!(refine_target(&camera, &cad, &observations, &bad).is_err());
}

/// `target` with only the markers seen in at least a third of the observations (the others' depth is
/// hardly fixed by the images, and the prior keeps them near the design).
fn seen(target: &Target, observations: &[Observation]) -> Target {
    let mut t = target.clone();
    t.markers.retain(|m| {
        3 * observations.iter().filter(|o| o.detections.iter().any(|d| d.id == m.id)).count()
            >= observations.len()
    });
    t
}

#[test]
fn lm_recovers_the_built_corners_and_adam_improves() {
    let (camera, cad, built, observations) = setup(0.1);
    let before = corner_rms_m(&seen(&cad, &observations), &built).unwrap();
    let point = distorted();
    let (refined, report) = refine_target(&camera, &cad, &observations, &point).unwrap();
    let after = corner_rms_m(&seen(&refined, &observations), &built).unwrap();
    assert!(before > 0.25e-3, "{before}");
    assert!(after < 0.03e-3, "LM: {before} -> {after} m, {} corners refined", report.corners_refined);
    assert!(report.after.mean < 0.5 * report.before.mean, "{report:?}");
    assert_eq!(report.samples_used, 90);

    let config = RefineConfig { method: RefineMethod::Adam, ..point };
    let (adam, adam_report) = refine_target(&camera, &cad, &observations, &config).unwrap();
    let adam_after = corner_rms_m(&seen(&adam, &observations), &built).unwrap();
    assert!(adam_after < 0.8 * before, "Adam: {before} -> {adam_after} m");
    assert!(adam_report.after.mean < adam_report.before.mean);
    assert!(after < adam_after, "LM {after} should beat Adam {adam_after}");
}

#[test]
fn view_masks_leave_out_grazing_and_crowded_detections() {
    let square = |x: f64, y: f64, s: f64| {
        [Vector2::new(x, y), Vector2::new(x + s, y), Vector2::new(x + s, y + s), Vector2::new(x, y + s)]
    };
    assert_eq!(quad_gap(&square(0.0, 0.0, 10.0), &square(5.0, 5.0, 10.0)), 0.0);
    assert!((quad_gap(&square(0.0, 0.0, 10.0), &square(13.0, 0.0, 10.0)) - 3.0).abs() < 1e-12);
    assert!((quad_gap(&square(0.0, 0.0, 10.0), &square(13.0, 14.0, 10.0)) - 5.0).abs() < 1e-12);

    let (camera, cad, built, observations) = setup(0.1);
    let plain = refine_target(&camera, &cad, &observations, &distorted()).unwrap().1;
    assert_eq!(plain.masked_detections, 0);
    let config = RefineConfig { max_view_angle_deg: 60.0, min_gap_cells: 1.0, ..distorted() };
    let (refined, masked) = refine_target(&camera, &cad, &observations, &config).unwrap();
    assert!(masked.masked_detections > 0, "{masked:?}");
    assert!(masked.corners_refined < plain.corners_refined);
    // The markers still refined come nearer the truth (those seen in few views only partly).
    let only = |t: &Target| {
        let mut t = t.clone();
        t.markers.retain(|m| masked.refined_markers.contains(&m.id));
        t
    };
    let before = corner_rms_m(&only(&cad), &only(&built)).unwrap();
    let after = corner_rms_m(&only(&refined), &only(&built)).unwrap();
    assert!(after < 0.5 * before, "{before} -> {after} m");
    // Each refined marker says how well it is fixed.
    assert_eq!(masked.markers.len() * 4, masked.corners_refined);
    assert!(
        masked.markers.iter().all(|f| f.views >= 3 && f.sigma_mm > 0.0 && f.sigma_mm < 1.0),
        "{masked:?}"
    );
    let fewest = masked.markers.iter().min_by_key(|f| f.views).unwrap();
    let most = masked.markers.iter().max_by_key(|f| f.views).unwrap();
    assert!(fewest.sigma_mm > 2.0 * most.sigma_mm, "{fewest:?} vs {most:?}");
    // Markers seen cleanly too seldom keep all their detections with min_clean_views: every marker of
    // the plain run is refined again, and only the well-seen ones' crowded views are left out.
    let fallback = RefineConfig { min_clean_views: 20, ..config };
    let (_, mixed) = refine_target(&camera, &cad, &observations, &fallback).unwrap();
    assert_eq!(mixed.corners_refined, plain.corners_refined, "{mixed:?}");
    assert!(mixed.masked_detections > 0 && mixed.masked_detections < masked.masked_detections, "{mixed:?}");
    let everyone = RefineConfig { min_clean_views: usize::MAX, ..config };
    let (_, all) = refine_target(&camera, &cad, &observations, &everyone).unwrap();
    assert_eq!((all.masked_detections, all.corners_refined), (0, plain.corners_refined));
    // A mask that leaves nothing is an error that says why.
    let config = RefineConfig { min_gap_cells: 1e6, ..RefineConfig::default() };
    let error = refine_target(&camera, &cad, &observations, &config).unwrap_err().to_string();
    assert!(error.contains("left out for the view"), "{error}");
}

#[test]
fn unusable_recordings_are_errors_and_thin_samples_are_counted() {
    let (camera, cad, _, mut observations) = setup(0.1);
    for o in observations.iter_mut().skip(1) {
        o.detections.truncate(1);
    }
    let (_, report) = refine_target(&camera, &cad, &observations, &RefineConfig::default()).unwrap();
    assert_eq!(report.samples_skipped_few_corners, 89);
    observations[0].detections.truncate(1);
    let error = refine_target(&camera, &cad, &observations, &RefineConfig::default()).unwrap_err();
    assert!(error.to_string().contains("no usable sample"), "{error}");
}
