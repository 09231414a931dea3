//! `millpose fidelity`: the statistics of a recording's LM error that tell the real cell from the twin,
//! side by side with a reference.

mod plots;

use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use millpose_core::dataset::{self, Process};
use millpose_core::fidelity::{self, FidelityStats};
use millpose_core::io::fidelity::{FIDELITY_FORMAT, FidelityDocument, FidelityInputs, FigureComparison};

/// The statistics of a recording's LM pose error that tell a real cell's recording from the twin's.
///
/// Reads DIR's three .mat files of the process (the public dataset's layout, which `millpose run` also
/// writes) and prints, for the LM error e = LM - truth: the paper's E_T / E_R raw (`raw_et`, `raw_er`),
/// after a bias (`bias_et`), after a linear map of the LM pose (`pose_et`) and of the pose and the torques
/// (`posetq_et`, `posetq_er`), each fitted on the first 30 / 50 / 70 % and validated on the rest; the share
/// of the error a bias removes (`bias_share`); the lag-1 autocorrelation of what pose + torques leave
/// (`lag1_acf`); the time shift of LM against truth (`offset_s`, negative: LM late); the correlation of the
/// error with the tool's velocity (`corr_ev`); the share of jumps beyond 5 robust sigmas (`jump_share`);
/// the torques' standard deviations (`tq_std_1..6`). The definitions are `../shared/checks/
/// fidelity_stats.py`'s, which this agrees with (tested). Four more, which the script lacks, describe the
/// rotation error once its map of the true position and the torques is taken out: its spread on the widest
/// axis (`rot_resid_sd`, deg), how slow it is (`rot_lag1_acf`), whether it switches between two levels
/// (`rot_bimodality`, 1/3 for normal noise, towards 1 for a pose flipping between the two solutions of a
/// nearly planar view), and how much of the position error a linear map of it explains (`lever_r2`); and of
/// the rotation error itself, the median step between rows (`rot_step_median`, deg), how often it jumps by
/// more than 0.3 deg (`rot_jump_rate`, per second), and how far apart the errors of two visits to one place
/// are (`rot_revisit_sd`, deg: within 2 mm, at least 30 s apart, over `rot_revisits` rows), the part no map of
/// the pose can remove. How far the truth's and the pose's times jitter against each other (`timing_sd_s`,
/// s RMS: the slope of the along-track residual's variance on the speed squared over 10 mm/s bins, 10 to 130
/// mm/s, `timing_bins` of them; `timing_floor_mm2`, what does not grow with the speed). And how smoothly each
/// torque changes from row to row (`tq_lag1_1..6`, its lag-1 autocorrelation), and what it holds on average
/// (`tq_mean_1..6`, N m: the wrist's tell where the end effector's weight hangs).
///
/// With `--against DATASET`, the same figures of a reference (the real process of the same name, unless
/// `--against-process` names another) beside them, with the ratio, the band a faithful twin must meet
/// and whether it does.
///
/// Example: millpose fidelity runs/milling-1 --process milling-1 --against ../shared/dataset --plots fid
#[derive(clap::Args, Debug)]
pub struct FidelityArgs {
    /// The recording's folder (a run's output folder, or a dataset).
    #[arg(value_name = "RUN_OR_DATASET")]
    input: PathBuf,

    /// The process (milling-1, milling-2, hole-milling, milling-roll, milling-yaw, milling-pitch).
    #[arg(long, value_name = "NAME", value_parser = crate::cmd::named::<Process>())]
    process: Process,

    /// A reference recording's folder (the real cell: the public dataset).
    #[arg(long, value_name = "DATASET")]
    against: Option<PathBuf>,

    /// The reference's process (default: --process).
    #[arg(long, value_name = "NAME", value_parser = crate::cmd::named::<Process>(), requires = "against")]
    against_process: Option<Process>,

    /// Print one JSON document on stdout instead of the table.
    #[arg(long)]
    json: bool,

    /// Write PNG plots (error spectra, autocorrelations, error against velocity, torque histograms and
    /// their first minute, the rotation residual over time; the reference overlaid) into this folder.
    #[arg(long, value_name = "DIR")]
    plots: Option<PathBuf>,
}

pub fn run(args: &FidelityArgs) -> Result<()> {
    let load = |dir: &PathBuf, process: Process| {
        if !dir.is_dir() {
            bail!("{}: no such folder", dir.display());
        }
        dataset::load_process(dir, process)
            .with_context(|| format!("reading {} of {}", process, dir.display()))
    };
    check_rate(&args.input)?;
    if let Some(dir) = &args.against {
        check_rate(dir)?;
    }
    let recording = load(&args.input, args.process)?;
    let stats = fidelity::stats(&recording).with_context(|| format!("{}", args.input.display()))?;
    let reference_process = args.against_process.unwrap_or(args.process);
    let reference = match &args.against {
        Some(dir) => {
            let r = load(dir, reference_process)?;
            let s = fidelity::stats(&r).with_context(|| format!("{}", dir.display()))?;
            Some((r, s))
        }
        None => None,
    };
    let document = document(args, &stats, reference.as_ref().map(|(_, s)| s), reference_process);
    if let Some(dir) = &args.plots {
        let written = plots::write_all(dir, &recording, reference.as_ref().map(|(r, _)| r))?;
        if !args.json {
            eprintln!(
                "plots: {}",
                written.iter().map(|p| p.display().to_string()).collect::<Vec<_>>().join(", ")
            );
        }
    }
    if args.json {
        return crate::output::line(&millpose_core::io::to_json(&document)?);
    }
    crate::output::stdout(&text(&document))
}

/// The figures are defined on the dataset's 10 Hz rows: a run sampled at another rate (its report.json
/// says so) is refused rather than judged on a wrong clock.
fn check_rate(dir: &std::path::Path) -> Result<()> {
    let report = dir.join("report.json");
    if !report.is_file() {
        return Ok(());
    }
    let document: millpose_core::io::report::ReportDocument = millpose_core::io::read_json(&report)?;
    if let Some(scenario) = document.scenario
        && scenario.sample_rate_hz != 10.0
    {
        bail!(
            "{}: sampled at {} Hz (its report.json says so); the fidelity figures are defined on the dataset's \
             10 Hz rows: run the scenario with sample_rate_hz = 10",
            dir.display(),
            scenario.sample_rate_hz
        );
    }
    Ok(())
}

fn document(
    args: &FidelityArgs,
    stats: &FidelityStats,
    reference: Option<&FidelityStats>,
    reference_process: Process,
) -> FidelityDocument {
    let bands = fidelity::bands();
    let theirs = reference.map(FidelityStats::figures);
    let comparison: Vec<FigureComparison> = (stats.figures().into_iter().enumerate())
        .map(|(k, (figure, value))| {
            let r = theirs.as_ref().map(|t| t[k].1);
            let band = bands.iter().find(|(name, _)| *name == figure).map(|(_, b)| *b);
            let inside = band.zip(r).and_then(|(b, r)| b.inside(value, r));
            FigureComparison {
                figure: figure.to_string(),
                value,
                reference: r,
                ratio: r.filter(|r| *r != 0.0).map(|r| value / r),
                band: band.filter(|_| r.is_some()).map(|b| b.describe()),
                inside,
            }
        })
        .collect();
    FidelityDocument {
        format: millpose_core::io::format_tag(FIDELITY_FORMAT),
        recording: *stats,
        reference: reference.copied(),
        inside: comparison.iter().filter(|c| c.inside == Some(true)).count(),
        judged: comparison.iter().filter(|c| c.inside.is_some()).count(),
        comparison,
        inputs: FidelityInputs {
            recording: args.input.display().to_string(),
            process: args.process.to_string(),
            reference: args.against.as_ref().map(|p| p.display().to_string()),
            reference_process: args.against.as_ref().map(|_| reference_process.to_string()),
        },
    }
}

/// The figures that are counts, printed without decimals.
const COUNTS: [&str; 2] = ["rot_revisits", "rows"];

fn text(d: &FidelityDocument) -> String {
    let mut t = format!("fidelity of {} ({})", d.inputs.recording, d.inputs.process);
    if let (Some(r), Some(p)) = (&d.inputs.reference, &d.inputs.reference_process) {
        t.push_str(&format!(" against {r} ({p})"));
    }
    t.push_str("\n\n");
    let with_reference = d.reference.is_some();
    t.push_str(&format!("{:<15} {:>11}", "figure", "value"));
    if with_reference {
        t.push_str(&format!(" {:>11} {:>8}  {:<28} {}", "reference", "ratio", "band", "inside"));
    }
    t.push('\n');
    for c in &d.comparison {
        let count = COUNTS.contains(&c.figure.as_str());
        if count {
            t.push_str(&format!("{:<15} {:>11}", c.figure, c.value));
        } else {
            t.push_str(&format!("{:<15} {:>11.4}", c.figure, c.value));
        }
        if with_reference {
            let r = match c.reference {
                None => "-".to_string(),
                Some(r) if count => format!("{r}"),
                Some(r) => format!("{r:.4}"),
            };
            let ratio = c.ratio.map_or("-".to_string(), |r| format!("{r:.3}"));
            let inside = match c.inside {
                Some(true) => "yes",
                Some(false) => "NO",
                None => "",
            };
            t.push_str(&format!(" {r:>11} {ratio:>8}  {:<28} {inside}", c.band.as_deref().unwrap_or("")));
        }
        t.push('\n');
    }
    if with_reference {
        t.push_str(&format!("\n{} of {} judged figures inside their bands\n", d.inside, d.judged));
    }
    t
}
