//! The figures of one recording ([`FidelityStats`]): the reference script's keys, then this project's
//! rotation and torque figures, and the list by name that the table, the JSON and the bands read.

use serde::{Deserialize, Serialize};

/// The statistics of one recording (the key names are the reference script's).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct FidelityStats {
    /// The paper's E_T of the uncorrected LM pose, mm.
    pub raw_et: f64,
    /// The paper's E_R of the uncorrected LM pose, deg.
    pub raw_er: f64,
    /// E_T after subtracting the training rows' mean error, mm.
    pub bias_et: f64,
    /// E_T after a least-squares map of the 6 LM pose values and a constant (fitted on the training rows).
    pub pose_et: f64,
    /// E_T after a least-squares map of the pose, the 6 torques and a constant.
    pub posetq_et: f64,
    /// E_R after the same map.
    pub posetq_er: f64,
    /// Share of the validation rows' mean-square position error that the bias alone removes.
    pub bias_share: f64,
    /// Lag-1 autocorrelation of the position residual after pose + torques (all rows), mean of x, y, z.
    pub lag1_acf: f64,
    /// Time shift d (s) minimising the variance of LM(t) - truth(t + d) over positions; d < 0: LM late.
    pub offset_s: f64,
    /// Correlation of the position error with the tool's velocity, mean of x, y, z.
    pub corr_ev: f64,
    /// Share of sample-to-sample jumps of the residual beyond 5 robust sigmas, mean of x, y, z.
    pub jump_share: f64,
    /// The rotation error's figures, which the reference script does not compute ([`rotation`]): the largest
    /// per-axis standard deviation of the rotation error less its least-squares map of the true position and
    /// the torques (all rows), deg. The LM rotation is not in that map: it would explain its own error
    /// whenever the true orientation hardly changes.
    #[serde(default)]
    pub rot_resid_sd: f64,
    /// Lag-1 autocorrelation of that residual on the same axis.
    #[serde(default)]
    pub rot_lag1_acf: f64,
    /// Sarle's bimodality coefficient of that residual on the same axis, (skewness^2 + 1) / kurtosis: 1/3 for
    /// a normal distribution, 5/9 for a uniform one, towards 1 for a residual that switches between two
    /// levels (a pose flipping between the two solutions of a nearly planar view).
    #[serde(default)]
    pub rot_bimodality: f64,
    /// Share of the position error's variance (x, y, z summed) that a least-squares map of the rotation error
    /// and a constant explains: how much of the position error a rotation about a point away from the tool
    /// carries (the lever from the target to the tool).
    #[serde(default)]
    pub lever_r2: f64,
    /// Median of the rotation error's steps between consecutive rows (Euclidean norm of the change of the
    /// three angle errors), deg.
    #[serde(default)]
    pub rot_step_median: f64,
    /// Steps of the rotation error beyond [`rotation::JUMP_DEG`] between consecutive rows, per second.
    #[serde(default)]
    pub rot_jump_rate: f64,
    /// How far apart the rotation errors of two visits to one place are, deg: over the rows with a revisit
    /// (the first row at least [`rotation::REVISIT_GAP_S`] later within [`rotation::REVISIT_RADIUS_MM`] of
    /// the true position), `sqrt(mean |e_i - e_j|^2 / 2)` of the angle errors. The part of the error that
    /// does not come back with the place, which no map of the pose can remove.
    #[serde(default)]
    pub rot_revisit_sd: f64,
    /// Rows with a revisit (`rot_revisit_sd` is 0 when none has).
    #[serde(default)]
    pub rot_revisits: usize,
    /// How far the truth's and the pose's times jitter against each other, RMS, s: the slope of the
    /// along-track position residual's variance (after pose + torques) on the speed squared, over 10 mm/s
    /// bins of the speed from 10 to 130 mm/s (`fidelity::timing`). A white jitter of the truth's time, or
    /// the staleness of a device held between slower updates, shows here; a delay that does not vary does
    /// not (`offset_s`). 0 where the variance does not grow with the speed or fewer than two bins have rows.
    #[serde(default)]
    pub timing_sd_s: f64,
    /// The same line's value at no speed: the along-track residual's variance that does not come with the
    /// motion, mm^2 (the pose's own noise and marker-set steps).
    #[serde(default)]
    pub timing_floor_mm2: f64,
    /// Speed bins with at least 200 rows, which the timing fit used.
    #[serde(default)]
    pub timing_bins: usize,
    /// Standard deviation of joint torque 1, N m.
    pub tq_std_1: f64,
    /// The same, joint 2.
    pub tq_std_2: f64,
    /// The same, joint 3.
    pub tq_std_3: f64,
    /// The same, joint 4.
    pub tq_std_4: f64,
    /// The same, joint 5.
    pub tq_std_5: f64,
    /// The same, joint 6.
    pub tq_std_6: f64,
    /// Lag-1 autocorrelation of joint torque 1 (this project's, which the reference script lacks): how
    /// smoothly it changes from row to row. The real torques' are 0.92-0.98 on milling-1, milling-2 and
    /// hole-milling (0.78-0.86 on milling-roll, whose wrist turns back and forth); a drive whose friction
    /// flips with the sign of a joint that hardly moves shows it here, not in its spread.
    #[serde(default)]
    pub tq_lag1_1: f64,
    /// The same, joint 2.
    #[serde(default)]
    pub tq_lag1_2: f64,
    /// The same, joint 3.
    #[serde(default)]
    pub tq_lag1_3: f64,
    /// The same, joint 4.
    #[serde(default)]
    pub tq_lag1_4: f64,
    /// The same, joint 5.
    #[serde(default)]
    pub tq_lag1_5: f64,
    /// The same, joint 6.
    #[serde(default)]
    pub tq_lag1_6: f64,
    /// Mean of joint torque 1, N m (this project's): what the drives hold on average, mostly gravity. The
    /// wrist's (tau4 to tau6) tell the end effector's first moment about the wrist, which the twin's payload
    /// is sized from (docs/fidelity.md, session 13).
    #[serde(default)]
    pub tq_mean_1: f64,
    /// The same, joint 2.
    #[serde(default)]
    pub tq_mean_2: f64,
    /// The same, joint 3.
    #[serde(default)]
    pub tq_mean_3: f64,
    /// The same, joint 4.
    #[serde(default)]
    pub tq_mean_4: f64,
    /// The same, joint 5.
    #[serde(default)]
    pub tq_mean_5: f64,
    /// The same, joint 6.
    #[serde(default)]
    pub tq_mean_6: f64,
    /// Rows of the recording.
    pub rows: usize,
}

impl FidelityStats {
    /// The figures by name, in the reference script's order, the rotation and timing figures (which it
    /// lacks) after `jump_share`, and the torques' lag-1 autocorrelations and means (which it lacks too)
    /// after their spreads.
    pub fn figures(&self) -> Vec<(&'static str, f64)> {
        vec![
            ("raw_et", self.raw_et),
            ("raw_er", self.raw_er),
            ("bias_et", self.bias_et),
            ("pose_et", self.pose_et),
            ("posetq_et", self.posetq_et),
            ("posetq_er", self.posetq_er),
            ("bias_share", self.bias_share),
            ("lag1_acf", self.lag1_acf),
            ("offset_s", self.offset_s),
            ("corr_ev", self.corr_ev),
            ("jump_share", self.jump_share),
            ("rot_resid_sd", self.rot_resid_sd),
            ("rot_lag1_acf", self.rot_lag1_acf),
            ("rot_bimodality", self.rot_bimodality),
            ("lever_r2", self.lever_r2),
            ("rot_step_median", self.rot_step_median),
            ("rot_jump_rate", self.rot_jump_rate),
            ("rot_revisit_sd", self.rot_revisit_sd),
            ("rot_revisits", self.rot_revisits as f64),
            ("timing_sd_s", self.timing_sd_s),
            ("timing_floor_mm2", self.timing_floor_mm2),
            ("timing_bins", self.timing_bins as f64),
            ("tq_std_1", self.tq_std_1),
            ("tq_std_2", self.tq_std_2),
            ("tq_std_3", self.tq_std_3),
            ("tq_std_4", self.tq_std_4),
            ("tq_std_5", self.tq_std_5),
            ("tq_std_6", self.tq_std_6),
            ("tq_lag1_1", self.tq_lag1_1),
            ("tq_lag1_2", self.tq_lag1_2),
            ("tq_lag1_3", self.tq_lag1_3),
            ("tq_lag1_4", self.tq_lag1_4),
            ("tq_lag1_5", self.tq_lag1_5),
            ("tq_lag1_6", self.tq_lag1_6),
            ("tq_mean_1", self.tq_mean_1),
            ("tq_mean_2", self.tq_mean_2),
            ("tq_mean_3", self.tq_mean_3),
            ("tq_mean_4", self.tq_mean_4),
            ("tq_mean_5", self.tq_mean_5),
            ("tq_mean_6", self.tq_mean_6),
            ("rows", self.rows as f64),
        ]
    }
}
