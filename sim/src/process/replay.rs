//! A recorded path replayed: the tool follows the laser tracker's ground truth of a real process (the public
//! dataset's `Ground_Truth_Milling_*.mat`, 10 Hz rows of `[Tx Ty Tz (mm), roll pitch yaw (deg)]` in the real
//! cell's FB), placed into the twin's workpiece frame, so that twin and real cell are compared on the same
//! motion.
//!
//! From rows to a path the robot can follow, in four documented steps:
//! 1. **Time.** The rows are the 10 Hz sampler's, which often lets two or more periods pass between rows:
//!    in steady motion a row's step is then a whole multiple of the others' (on milling-1's contours the
//!    steps go 1.99 and 3.98 mm, about 40 % of them doubled; its rapid moves 8 mm with 16 and 32 mm ones
//!    between). Where most of a row's ten neighbours move whole multiples (within 10 %) of the smallest step
//!    that two of them make (each at least [`STEADY_STEP_M`]), the row stands for the multiple its own step
//!    is (up to [`MAX_HELD_PERIODS`]); elsewhere (a varying speed, as on milling-roll, or at rest) for the
//!    mean of the steady rows (the logger's loop runs at one rate; one period where no row is steady). A step
//!    longer than [`JUMP_PERIODS`] rapid steps (a gap in the recording) is given the time the rapid speed
//!    needs.
//! 2. **Smoothing.** Positions and orientations (as rotation vectors from the mean orientation) are
//!    resampled onto the period's grid and smoothed with a Gaussian of [`SMOOTHING_S`] (the tracker's
//!    +-10 um and the sampler's timing left out of the commanded path; a sharp corner is rounded by about
//!    a millimetre at the feed rate). A path whose smoothed orientation stays within
//!    [`FIXED_ORIENTATION_DEG`] of its mean is a fixed-orientation process: the robot was told one
//!    orientation, and what the tracker shows about it is the arm's deflection and the probe's noise, which
//!    the twin makes itself; its tool is held at the mean orientation. Replayed, those hundredths of a
//!    degree would turn A4 to and fro about rest, flipping its friction's sign at random.
//! 3. **Placement** (the fit into the cell). The dataset's FB has y up: the spindle points along -y (the
//!    layers of milling-1 and the helices of hole-milling descend in y, the retracts climb). The real robot
//!    reached along its z: each real torque has two modes, one per direction of its joint's motion (the
//!    drive train's friction), and on milling-1, milling-2 and hole-milling tau1 follows the sign of the
//!    tool's x velocity (correlation 0.79-0.95: A1 moves the tool across the reach) while tau2 and tau3
//!    follow that of its z velocity (0.72-0.98: A2 and A3 move it along the reach). So its axes go to the
//!    workpiece frame's as x -> y, y -> z, z -> x (the twin's robot reaches along +x). The orientation's
//!    change from its mean turns with them, on top of the twin's vertical tool, its angles read as KUKA's
//!    A, B, C (about z, y, x) of the FB in the tool's frame ([`abc_rotation`]): on milling-roll the real
//!    tau4 and tau6 follow the sign of the orientation's changes (0.91, -0.92) and tau5 does not (-0.01),
//!    as when A4 and A6 turn the tool about the reach, the dataset's z; read as a roll about x, the turn is
//!    A5's. So read, A1, A2, A4 and A6 move with the signs they have on the other recordings (A3's is
//!    reversed; the A, B, C of the tool in the FB reverse A1's and A6's too). The recordings keep their
//!    places: the dataset's FB origin lies at [`DATASET_ORIGIN_XY_M`] on the workpiece's top face, and each
//!    path is lowered so that its highest point cut is one depth of cut below that face.
//! 4. **Cutting.** The recording does not say when the tool cuts: a point is cut when the path moves there
//!    at the process's feed rate ([`FEED_BAND`] of it), so rapid moves, plunges at rest and stops are not.
//!
//! Between grid points the position is a Catmull-Rom cubic (C1) and the orientation a slerp.

use std::path::{Path, PathBuf};

use nalgebra::{Isometry3, Matrix3, Rotation3, Translation3, UnitQuaternion, Vector3};

use super::toolpath::{PathSample, vertical_tool};
use millpose_core::pose::{MM_PER_M, XyzRpy, mean_rotation};
use millpose_core::recording::DATASET_SAMPLE_PERIOD_SECS;

/// The recording's sample period, s (the dataset's 10 Hz).
pub const PERIOD_S: f64 = DATASET_SAMPLE_PERIOD_SECS;
/// Smallest step a neighbouring row must move to count in telling the motion steady, m (0.5 mm a row:
/// 5 mm/s).
pub const STEADY_STEP_M: f64 = 0.5e-3;
/// Most periods one row may stand for in steady motion.
pub const MAX_HELD_PERIODS: f64 = 4.0;
/// Rows each side whose steps tell whether the motion is steady.
pub const NEIGHBOURS: usize = 5;
/// How far a step may be from a whole multiple of the single-period step, as a share of it.
pub const MULTIPLE_TOLERANCE: f64 = 0.1;
/// Share of the neighbours that must move whole multiples for the motion to count as steady.
pub const STEADY_SHARE: f64 = 0.8;
/// A step longer than this many rapid steps is a gap in the recording.
pub const JUMP_PERIODS: f64 = 3.0;
/// Standard deviation of the smoothing, s.
pub const SMOOTHING_S: f64 = 0.1;
/// A path whose smoothed orientation stays within this of its mean, degrees, is a fixed-orientation
/// process: the tool is held at the mean orientation (step 2). The real milling-1, milling-2 and
/// hole-milling turn within 0.26, 0.23 and 0.18 deg of their mean after the smoothing (0.01-0.03 deg
/// standard deviation about each axis: what the arm's deflection and the probe show), milling-roll up to
/// 6.7 deg.
pub const FIXED_ORIENTATION_DEG: f64 = 1.0;
/// How much longer than a replayed path a run may be, s (one period: the path holds its last pose).
pub const END_TOLERANCE_S: f64 = PERIOD_S;
/// Where the dataset's FB origin lies on the workpiece's top face, workpiece frame, m: milling-1's box
/// around its points cut (step 4) is then centred on the workpiece's z axis (the box of milling-2 and of
/// hole-milling is within 0.41 mm of it: the three cut one part; milling-roll's lies 87 mm farther out from
/// the robot and 15 mm aside).
pub const DATASET_ORIGIN_XY_M: [f64; 2] = [0.0153, -0.0116];
/// Speeds that count as cutting, as fractions of the feed rate.
pub const FEED_BAND: (f64, f64) = (0.25, 1.5);

/// The rate and depth of the process whose recording is replayed.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ReplayCut {
    /// Feed rate, m/s.
    pub feed_m_s: f64,
    /// Speed of the rapid moves, m/s.
    pub rapid_m_s: f64,
    /// Depth of cut, m.
    pub ap_m: f64,
}

/// A recorded path, timed, smoothed and placed in the workpiece frame.
#[derive(Clone, Debug, PartialEq)]
pub struct ReplayedPath {
    /// The file it was read from.
    pub source: PathBuf,
    /// Rows read.
    pub rows: usize,
    /// How many rows stood for more than one period (step 1).
    pub held_rows: usize,
    /// Gaps in the recording, timed at the rapid speed (step 1).
    pub gaps: usize,
    /// The shift of the placement (step 3), workpiece frame, m.
    pub shift_m: Vector3<f64>,
    /// The smoothed orientation's largest turn from its mean, rad (step 2).
    pub widest_turn_rad: f64,
    /// Whether the orientation is held at its mean (a fixed-orientation process, step 2).
    pub fixed_orientation: bool,
    /// The time given to each row (step 1), s.
    row_times: Vec<f64>,
    positions: Vec<Vector3<f64>>,
    rotations: Vec<UnitQuaternion<f64>>,
    cutting: Vec<bool>,
}

/// The dataset's FB axes in the workpiece frame (x -> y, y -> z, z -> x: the real robot reaches along the
/// dataset's z, see the module's step 3).
pub fn workpiece_from_dataset() -> Rotation3<f64> {
    Rotation3::from_matrix_unchecked(Matrix3::new(0.0, 0.0, 1.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0))
}

/// A row's orientation (the tool's in the dataset's FB), its three angles (`angles_rad`, in the columns'
/// order) read as KUKA's A, B, C of the FB in the tool's frame: the turns about z, y and x, composed as
/// `Rz(A) Ry(B) Rx(C)`, then inverted (step 3 tells why).
pub fn abc_rotation(angles_rad: &Vector3<f64>) -> Rotation3<f64> {
    Rotation3::from_euler_angles(angles_rad.z, angles_rad.y, angles_rad.x).inverse()
}

impl ReplayedPath {
    /// Reads a ground-truth file of the dataset's layout and makes the path of `cut` from it.
    pub fn load(path: &Path, cut: &ReplayCut) -> Result<Self, String> {
        let rows = millpose_core::dataset::load_poses(path).map_err(|e| e.to_string())?;
        Self::from_rows(&rows, cut, path).map_err(|e| format!("{}: {e}", path.display()))
    }

    /// The path of `rows` (dataset rows, in order), `source` naming them.
    pub fn from_rows(rows: &[[f64; 6]], cut: &ReplayCut, source: &Path) -> Result<Self, String> {
        if rows.len() < 2 {
            return Err(format!("{} rows: a path needs at least 2", rows.len()));
        }
        let speeds_ok = [cut.feed_m_s, cut.rapid_m_s].iter().all(|v| v.is_finite() && *v > 0.0);
        if !(speeds_ok && cut.ap_m.is_finite() && cut.ap_m >= 0.0) {
            return Err(format!("the cut's rates and depth must be positive numbers: {cut:?}"));
        }
        let poses: Vec<XyzRpy> = rows.iter().map(XyzRpy::from_dataset_row).collect();
        let points: Vec<Vector3<f64>> = poses.iter().map(|p| p.position_m).collect();
        let (times, held_rows, gaps) = row_times(&points, cut.rapid_m_s);
        // Orientations as rotation vectors from their mean.
        let rotations: Vec<UnitQuaternion<f64>> =
            poses.iter().map(|p| UnitQuaternion::from_rotation_matrix(&abc_rotation(&p.rpy_rad))).collect();
        let mean = mean_rotation(&rotations, 2).unwrap_or_else(UnitQuaternion::identity);
        let turns: Vec<Vector3<f64>> = rotations.iter().map(|r| (r * mean.inverse()).scaled_axis()).collect();

        let grid = resample(&times, &points);
        if grid.len() < 2 {
            return Err("the rows span less than one period".to_string());
        }
        let turn_grid = resample(&times, &turns);
        let sigma = SMOOTHING_S / PERIOD_S;
        let axes = workpiece_from_dataset();
        let placed: Vec<Vector3<f64>> = smooth(&grid, sigma).iter().map(|p| axes * p).collect();
        let mut turn_grid = smooth(&turn_grid, sigma);
        let widest = turn_grid.iter().map(|w| w.norm()).fold(0.0, f64::max);
        let fixed_orientation = widest <= FIXED_ORIENTATION_DEG.to_radians();
        if fixed_orientation {
            turn_grid.iter_mut().for_each(|w| *w = Vector3::zeros());
        }
        let turned: Vec<UnitQuaternion<f64>> = turn_grid
            .iter()
            .map(|w| UnitQuaternion::from_scaled_axis(axes * w) * vertical_tool(0.0))
            .collect();

        let speeds: Vec<f64> = (0..placed.len()).map(|k| grid_velocity(&placed, k).norm()).collect();
        let (low, high) = (FEED_BAND.0 * cut.feed_m_s, FEED_BAND.1 * cut.feed_m_s);
        let cutting: Vec<bool> = speeds.iter().map(|s| (low..=high).contains(s)).collect();
        let top = placed
            .iter()
            .zip(&cutting)
            .filter(|(_, c)| **c)
            .map(|(p, _)| p.z)
            .fold(f64::NEG_INFINITY, f64::max);
        if !top.is_finite() {
            return Err(format!(
                "the path never moves at the process's feed rate ({:.1} to {:.1} mm/s), so no point of it is cut",
                low * MM_PER_M,
                high * MM_PER_M
            ));
        }
        let [x, y] = DATASET_ORIGIN_XY_M;
        let shift_m = Vector3::new(x, y, -cut.ap_m - top);
        let positions = placed.iter().map(|p| p + shift_m).collect();
        Ok(Self {
            source: source.to_path_buf(),
            rows: rows.len(),
            held_rows,
            gaps,
            shift_m,
            widest_turn_rad: widest,
            fixed_orientation,
            row_times: times,
            positions,
            rotations: turned,
            cutting,
        })
    }

    /// How many of the recording's rows the replay has passed by `t` s (the rows timed at or before it).
    pub fn rows_by(&self, t: f64) -> usize {
        self.row_times.partition_point(|&r| r <= t + 1e-9)
    }

    /// Length of the replay, s.
    pub fn duration_secs(&self) -> f64 {
        (self.positions.len() - 1) as f64 * PERIOD_S
    }

    /// The path at time `t` (clamped to its span).
    pub fn sample(&self, t: f64) -> PathSample {
        let last = self.positions.len() - 1;
        let u = (t / PERIOD_S).clamp(0.0, last as f64);
        let k = (u.floor() as usize).min(last - 1);
        let f = u - k as f64;
        let (p0, p1) = (self.positions[k], self.positions[k + 1]);
        let (m0, m1) = (grid_velocity(&self.positions, k), grid_velocity(&self.positions, k + 1));
        // Cubic Hermite with the grid's central-difference tangents (m/s, so times the period).
        let (f2, f3) = (f * f, f * f * f);
        let position = p0 * (2.0 * f3 - 3.0 * f2 + 1.0)
            + m0 * (PERIOD_S * (f3 - 2.0 * f2 + f))
            + p1 * (-2.0 * f3 + 3.0 * f2)
            + m1 * (PERIOD_S * (f3 - f2));
        let inside = (0.0..=self.duration_secs()).contains(&t);
        let velocity = if inside {
            p0 * (6.0 * f2 - 6.0 * f) / PERIOD_S
                + m0 * (3.0 * f2 - 4.0 * f + 1.0)
                + p1 * (-6.0 * f2 + 6.0 * f) / PERIOD_S
                + m1 * (3.0 * f2 - 2.0 * f)
        } else {
            Vector3::zeros()
        };
        let rotation = self.rotations[k].slerp(&self.rotations[k + 1], f);
        let speed = velocity.norm();
        PathSample {
            workpiece_from_tool: Isometry3::from_parts(Translation3::from(position), rotation),
            cutting: self.cutting[if f < 0.5 { k } else { k + 1 }],
            direction: velocity.try_normalize(1e-9).unwrap_or_else(Vector3::zeros),
            speed_m_s: speed,
        }
    }
}

/// The time of each row (step 1), with the count of rows that stood for more than one period and of gaps.
fn row_times(points: &[Vector3<f64>], rapid_m_s: f64) -> (Vec<f64>, usize, usize) {
    let steps: Vec<f64> = points.windows(2).map(|w| (w[1] - w[0]).norm()).collect();
    let rapid_step = rapid_m_s * PERIOD_S;
    let periods: Vec<Option<f64>> = (0..steps.len())
        .map(|i| if steps[i] > JUMP_PERIODS * rapid_step { None } else { held_periods(&steps, i) })
        .collect();
    // Where the motion does not show it, a row stands for the steady rows' mean (the logger's loop runs at
    // one rate).
    let steady: Vec<f64> = periods.iter().flatten().copied().collect();
    let mean = if steady.is_empty() { 1.0 } else { steady.iter().sum::<f64>() / steady.len() as f64 };
    let (mut held, mut gaps) = (0, 0);
    let mut times = Vec::with_capacity(points.len());
    times.push(0.0);
    for (i, &step) in steps.iter().enumerate() {
        let n = if step > JUMP_PERIODS * rapid_step {
            gaps += 1;
            (step / rapid_step).ceil()
        } else {
            periods[i].unwrap_or(mean)
        };
        if periods[i].is_some_and(|n| n > 1.0) {
            held += 1;
        }
        times.push(times[i] + n * PERIOD_S);
    }
    (times, held, gaps)
}

/// How many periods row `i + 1` stands for (`steps[i]` from row `i`) where the motion shows it: in steady
/// motion, where most of its [`NEIGHBOURS`] each side move whole multiples (within [`MULTIPLE_TOLERANCE`])
/// of the smallest step that two of them make, the multiple its own step is (up to [`MAX_HELD_PERIODS`]);
/// else `None`.
fn held_periods(steps: &[f64], i: usize) -> Option<f64> {
    let around: Vec<f64> = (i.saturating_sub(NEIGHBOURS)..(i + NEIGHBOURS + 1).min(steps.len()))
        .filter(|&j| j != i && steps[j] >= STEADY_STEP_M)
        .map(|j| steps[j])
        .collect();
    if around.len() < NEIGHBOURS {
        return None;
    }
    // The single-period step: the smallest that another neighbour matches (one slowed step alone is not).
    let mut sorted = around.clone();
    sorted.sort_by(f64::total_cmp);
    let matched = |b: f64| around.iter().filter(|s| (**s / b - 1.0).abs() <= MULTIPLE_TOLERANCE).count() >= 2;
    let base = sorted.iter().copied().find(|b| matched(*b))?;
    let multiple = |s: f64| {
        let n = (s / base).round();
        ((1.0..=MAX_HELD_PERIODS).contains(&n) && (s / base - n).abs() <= MULTIPLE_TOLERANCE).then_some(n)
    };
    let steady = around.iter().filter(|s| multiple(**s).is_some()).count();
    if (steady as f64) < STEADY_SHARE * around.len() as f64 {
        return None;
    }
    multiple(steps[i])
}

/// `values` at `times` (growing) linearly interpolated onto the grid `0, PERIOD_S, ...` up to the last time.
fn resample(times: &[f64], values: &[Vector3<f64>]) -> Vec<Vector3<f64>> {
    let end = times.last().copied().unwrap_or(0.0);
    // The grid reaches the last row (its last point at or after it, held there).
    let count = (end / PERIOD_S - 1e-9).ceil().max(0.0) as usize + 1;
    let mut out = Vec::with_capacity(count);
    let mut i = 0;
    for g in 0..count {
        let t = g as f64 * PERIOD_S;
        while i + 2 < times.len() && times[i + 1] <= t {
            i += 1;
        }
        let (t0, t1) = (times[i], times[(i + 1).min(times.len() - 1)]);
        let f = if t1 > t0 { ((t - t0) / (t1 - t0)).clamp(0.0, 1.0) } else { 0.0 };
        out.push(values[i].lerp(&values[(i + 1).min(values.len() - 1)], f));
    }
    out
}

/// A Gaussian smoothing of `values` with `sigma` grid steps (cut at 3 sigma, renormalised at the ends).
fn smooth(values: &[Vector3<f64>], sigma: f64) -> Vec<Vector3<f64>> {
    let reach = (3.0 * sigma).ceil() as isize;
    let weights: Vec<f64> = (-reach..=reach).map(|d| (-0.5 * (d as f64 / sigma).powi(2)).exp()).collect();
    let n = values.len() as isize;
    (0..n)
        .map(|k| {
            let (mut sum, mut total) = (Vector3::zeros(), 0.0);
            for (d, w) in (-reach..=reach).zip(&weights) {
                let j = k + d;
                if (0..n).contains(&j) {
                    sum += values[j as usize] * *w;
                    total += w;
                }
            }
            sum / total
        })
        .collect()
}

/// The velocity at grid point `k` (central differences, one-sided at the ends), m/s.
fn grid_velocity(points: &[Vector3<f64>], k: usize) -> Vector3<f64> {
    let last = points.len() - 1;
    let (a, b) = (k.saturating_sub(1), (k + 1).min(last));
    if b == a { Vector3::zeros() } else { (points[b] - points[a]) / ((b - a) as f64 * PERIOD_S) }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, reason = "tests fail loudly")]
    use super::*;

    const CUT: ReplayCut = ReplayCut { feed_m_s: 0.02, rapid_m_s: 0.08, ap_m: 0.001 };

    /// A square in the dataset's x-z plane at height y = -115 mm, cut at 20 mm/s, with a retract above.
    fn square_rows() -> Vec<[f64; 6]> {
        let mut rows = Vec::new();
        let corners = [(-50.0, -50.0), (50.0, -50.0), (50.0, 50.0), (-50.0, 50.0), (-50.0, -50.0)];
        for w in corners.windows(2) {
            let ((x0, z0), (x1, z1)) = (w[0], w[1]);
            for k in 0..50 {
                let f = f64::from(k) / 50.0;
                rows.push([x0 + (x1 - x0) * f, -115.0, z0 + (z1 - z0) * f, 0.1, -0.05, 0.2]);
            }
        }
        for k in 0..20 {
            // 7 mm a row: a speed whole multiples of the cut's 2 mm would read as held rows.
            rows.push([-50.0, -115.0 + 7.0 * f64::from(k), -50.0, 0.1, -0.05, 0.2]);
        }
        rows
    }

    /// A tool that turns by hundredths of a degree (the arm's deflection, the probe's noise) is held at its
    /// mean orientation; one that rolls by degrees is followed.
    #[test]
    fn a_fixed_orientation_is_held_and_a_roll_followed() {
        let mut wobbly = square_rows();
        for (k, row) in wobbly.iter_mut().enumerate() {
            row[3] += 0.03 * (k as f64 * 0.7).sin();
            row[5] -= 0.02 * (k as f64 * 1.3).cos();
        }
        let held = ReplayedPath::from_rows(&wobbly, &CUT, Path::new("wobbly")).unwrap();
        assert!(
            held.fixed_orientation && held.widest_turn_rad > 0.0,
            "{}",
            held.widest_turn_rad.to_degrees()
        );
        let first = held.sample(0.0).workpiece_from_tool.rotation;
        for t in [3.3, 7.1, 12.8, 20.0] {
            assert!(held.sample(t).workpiece_from_tool.rotation.angle_to(&first) < 1e-12, "at {t} s");
        }
        let mut rolling = square_rows();
        for (k, row) in rolling.iter_mut().enumerate() {
            row[5] += 5.0 * (k as f64 * 0.05).sin();
        }
        let followed = ReplayedPath::from_rows(&rolling, &CUT, Path::new("rolling")).unwrap();
        assert!(!followed.fixed_orientation, "{}", followed.widest_turn_rad.to_degrees());
        let turned = followed
            .sample(3.0)
            .workpiece_from_tool
            .rotation
            .angle_to(&followed.sample(0.0).workpiece_from_tool.rotation);
        // The roll's 5 deg sine has turned by 4.85 deg at 3 s (30 rows; the 0.1-s smoothing takes a little);
        // held, it would be 0.
        assert!(turned.to_degrees() > 2.0, "{} deg", turned.to_degrees());
    }

    #[test]
    fn a_square_lands_on_the_workpiece_and_is_cut_at_the_feed_rate() {
        let path = ReplayedPath::from_rows(&square_rows(), &CUT, Path::new("square")).unwrap();
        assert_eq!((path.held_rows, path.gaps), (0, 0));
        // 219 rows of 0.1 s.
        assert!((path.duration_secs() - 21.9).abs() < 1e-9, "{}", path.duration_secs());
        // The middle of the first side: dataset (0, -115, -50) mm -> workpiece (-50, 0, about -1) mm from the
        // dataset's origin, which lies at (15.3, -11.6) mm on the top face (the retract's smoothed start,
        // passing through the feed rate at most 0.6 mm higher, is the top cut).
        let mid = path.sample(2.5);
        let p = mid.workpiece_from_tool.translation.vector * MM_PER_M;
        assert!((p.x + 34.7).abs() < 1e-6 && (p.y + 11.6).abs() < 1e-6 && p.z < -1.0 && p.z > -1.6, "{p:?}");
        assert!(mid.cutting && (mid.speed_m_s - 0.02).abs() < 1e-6, "{mid:?}");
        assert!((mid.direction - Vector3::y()).norm() < 1e-6);
        // The tool points down; the retract is not cut.
        let down = mid.workpiece_from_tool.rotation * Vector3::z();
        assert!((down + Vector3::z()).norm() < 1e-9, "{down:?}");
        assert!(!path.sample(21.0).cutting);
        // C1 across the grid points at the first corner (smoothed: the velocity turns over a few rows), and
        // the velocity is the position's derivative between them.
        let velocity = |t: f64| {
            let s = path.sample(t);
            s.direction * s.speed_m_s
        };
        let position = |t: f64| path.sample(t).workpiece_from_tool.translation.vector;
        for g in [4.9, 5.0, 5.1] {
            assert!((velocity(g - 1e-7) - velocity(g + 1e-7)).norm() < 1e-6, "a kink at {g} s");
        }
        for t in [4.93, 5.02, 5.17] {
            let h = 1e-5;
            let numeric = (position(t + h) - position(t - h)) / (2.0 * h);
            assert!((numeric - velocity(t)).norm() < 1e-6, "{t} s: {numeric:?} against {:?}", velocity(t));
        }
        // Along y (the dataset's x), turning towards +x (the dataset's +z) at the corner.
        assert!(
            velocity(5.0).y > 0.001 && velocity(5.0).x > 0.001,
            "turning at the corner: {:?}",
            velocity(5.0)
        );
    }

    #[test]
    fn held_rows_and_gaps_get_their_time() {
        let mut rows = square_rows();
        // Row 30 missing (a double step) and two rows after 60 (a triple one): the time is the same, but for
        // the rows where the motion does not show it (at the retract), which take the steady rows' mean.
        rows.remove(30);
        rows.drain(60..62);
        let path = ReplayedPath::from_rows(&rows, &CUT, Path::new("square")).unwrap();
        let whole = ReplayedPath::from_rows(&square_rows(), &CUT, Path::new("square")).unwrap();
        assert_eq!((path.held_rows, path.gaps), (2, 0));
        assert!((path.duration_secs() - whole.duration_secs()).abs() < 0.15, "{}", path.duration_secs());
        let mut jumped = square_rows();
        for row in &mut jumped[100..] {
            row[0] += 150.0;
        }
        let path = ReplayedPath::from_rows(&jumped, &CUT, Path::new("jumped")).unwrap();
        assert_eq!(path.gaps, 1);
        assert!(path.duration_secs() > 21.9 + 1.5, "150 mm at 80 mm/s takes 1.9 s");
    }

    #[test]
    fn one_slowed_step_does_not_make_its_neighbours_held() {
        let mut rows = square_rows();
        // Row 30 of the first side moved back by 1 mm: a 1 mm step, then a 3 mm one.
        rows[30][0] -= 1.0;
        let path = ReplayedPath::from_rows(&rows, &CUT, Path::new("square")).unwrap();
        assert_eq!(path.held_rows, 0);
        assert!((path.duration_secs() - 21.9).abs() < 1e-9, "{}", path.duration_secs());
        let bad = ReplayCut { rapid_m_s: 0.0, ..CUT };
        assert!(ReplayedPath::from_rows(&rows, &bad, Path::new("square")).unwrap_err().contains("positive"));
    }

    #[test]
    fn a_path_that_never_cuts_is_refused() {
        let still = vec![[0.0, 0.0, 0.0, 0.0, 0.0, 0.0]; 10];
        let e = ReplayedPath::from_rows(&still, &CUT, Path::new("still")).unwrap_err();
        assert!(e.contains("never moves at the process's feed rate"), "{e}");
        assert!(ReplayedPath::from_rows(&still[..1], &CUT, Path::new("one")).is_err());
    }
}
