//! millpose: the command line of the millpose digital twin and test harness.
//!
//! Every command that prints a table also takes `--json` (one JSON document on stdout, nothing else there).
//! Long work shows a progress bar on a terminal and stays quiet otherwise.

mod cmd;
mod live;
mod output;
mod progress;
mod report;
mod rerun_log;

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
/// camera's frames of a simulated run, with exact truth). On a cell (real, or the twin through `twin:`
/// sources): `record` a run with the tracker, `export` it as the dataset's files, `train` a correction and
/// `track` the tool with it.
#[derive(Parser, Debug)]
#[command(name = "millpose", version, propagate_version = true, max_term_width = 110)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    Run(cmd::run::RunArgs),
    RefineTarget(cmd::refine_target::RefineArgs),
    Evaluate(cmd::evaluate::EvaluateArgs),
    Fidelity(cmd::fidelity::FidelityArgs),
    Detect(cmd::detect::DetectArgs),
    Pose(cmd::pose::PoseArgs),
    Target(cmd::target::TargetArgs),
    Render(cmd::render::RenderArgs),
    Sweep(cmd::sweep::SweepArgs),
    Record(cmd::record::RecordArgs),
    Serve(cmd::serve::ServeArgs),
    Export(cmd::export::ExportArgs),
    Train(cmd::train::TrainArgs),
    Track(cmd::track::TrackArgs),
}

/// Keeps candle's kernels on one thread unless the user chose otherwise: millpose parallelises at a
/// coarser grain (the cross-validation splits train side by side, the camera frames render while earlier
/// ones are detected), and the small LSTM's matrix products lose more to splitting than they gain (measured
/// in `docs/correction.md`). `RAYON_NUM_THREADS` set by the user is left as it is.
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
        Command::Run(args) => cmd::run::run(&args),
        Command::RefineTarget(args) => cmd::refine_target::run(&args),
        Command::Evaluate(args) => cmd::evaluate::run(&args),
        Command::Fidelity(args) => cmd::fidelity::run(&args),
        Command::Detect(args) => cmd::detect::run(&args),
        Command::Pose(args) => cmd::pose::run(&args),
        Command::Target(args) => cmd::target::run(&args),
        Command::Render(args) => cmd::render::run(&args),
        Command::Sweep(args) => cmd::sweep::run(&args),
        Command::Record(args) => cmd::record::run(&args),
        Command::Serve(args) => cmd::serve::run(&args),
        Command::Export(args) => cmd::export::run(&args),
        Command::Train(args) => cmd::train::run(&args),
        Command::Track(args) => cmd::track::run(&args),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(error) => {
            // Handle each error once, here: the chain says what failed and why.
            eprintln!("error: {error:#}");
            match error.downcast_ref::<cmd::Exit>() {
                Some(exit) => ExitCode::from(exit.code),
                None => ExitCode::FAILURE,
            }
        }
    }
}
