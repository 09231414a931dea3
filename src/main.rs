//! millpose: the command line of the millpose digital twin and test harness.
//!
//! Every command that prints a table also takes `--json` (one JSON document on stdout, nothing else there).
//! Long work shows a progress bar on a terminal and stays quiet otherwise.

mod detect;
mod evaluate;
mod methods;
mod output;
mod progress;
mod refine_cmd;
mod render_cmd;
mod report;
mod rerun_log;
mod run_cmd;
mod target_cmd;

use std::process::ExitCode;

use clap::{Parser, Subcommand};

/// Vision-based pose estimation for robotic machining: estimate, correct and evaluate tool poses.
///
/// millpose reproduces and extends Bilal, Unel et al., "Development of a vision based pose estimation
/// system for robotic machining and improving its accuracy using LSTM neural networks and sparse
/// regression" (RCIM 2022): an LM pose from a camera watching an ArUco target is corrected with the joint
/// torques (SNFIR sparse regression, an EKF) and compared with a laser tracker.
///
/// Start with `millpose run SCENARIO.toml` (a scenario of the simulated cell end to end: the table, the
/// streams and a rerun recording), `millpose evaluate --dataset DIR` (the paper's tables on its public dataset), `millpose
/// detect IMAGE...` and `millpose pose --camera C --target T IMAGE...` (markers and target poses),
/// `millpose target` (the paper's five-face target as a file) and `millpose render SCENARIO.toml` (the twin
/// camera's frames of a simulated run, with exact truth).
#[derive(Parser, Debug)]
#[command(name = "millpose", version, propagate_version = true, max_term_width = 110)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    Run(run_cmd::RunArgs),
    RefineTarget(refine_cmd::RefineArgs),
    Evaluate(evaluate::EvaluateArgs),
    Detect(detect::DetectArgs),
    Pose(detect::PoseArgs),
    Target(target_cmd::TargetArgs),
    Render(render_cmd::RenderArgs),
}

/// Keeps candle's kernels on one thread unless the user chose otherwise: millpose parallelises at a
/// coarser grain (the cross-validation splits train side by side, the camera frames render while earlier
/// ones are detected), and the small LSTM's matrix products lose more to splitting than they gain (measured
/// on 2 cores: three trainings side by side take 36 s of CPU with single-threaded kernels, 49 s with
/// per-product threading). `RAYON_NUM_THREADS` set by the user is left as it is.
#[allow(unsafe_code, reason = "setting an environment variable before any thread starts")]
fn single_threaded_kernels() {
    if std::env::var_os("RAYON_NUM_THREADS").is_none() {
        // SAFETY: called first thing in `main`, before any other thread exists, so nothing reads or writes
        // the environment at the same time.
        unsafe { std::env::set_var("RAYON_NUM_THREADS", "1") };
    }
}

fn main() -> ExitCode {
    single_threaded_kernels();
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Run(args) => run_cmd::run(&args),
        Command::RefineTarget(args) => refine_cmd::run(&args),
        Command::Evaluate(args) => evaluate::run(&args),
        Command::Detect(args) => detect::run_detect(&args),
        Command::Pose(args) => detect::run_pose(&args),
        Command::Target(args) => target_cmd::run(&args),
        Command::Render(args) => render_cmd::run(&args),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(error) => {
            // Handle each error once, here: the chain says what failed and why.
            eprintln!("error: {error:#}");
            ExitCode::FAILURE
        }
    }
}
