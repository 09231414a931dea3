//! Progress bars on a terminal: drawn on stderr, and only when both stdout and stderr are terminals, so
//! that `--json > file`, pipes and CI logs stay clean.

use std::io::IsTerminal;
use std::sync::Mutex;

use indicatif::{MultiProgress, ProgressBar, ProgressDrawTarget, ProgressStyle};
use millpose_core::progress::Progress;

/// An overall bar of jobs, and a bar per long stage inside a job (reported by the core).
pub struct TerminalProgress {
    multi: MultiProgress,
    overall: ProgressBar,
    stage: Mutex<Option<ProgressBar>>,
}

impl TerminalProgress {
    /// A progress display for `jobs` jobs; hidden unless stdout and stderr are terminals.
    pub fn new(jobs: u64) -> Self {
        let visible = std::io::stdout().is_terminal() && std::io::stderr().is_terminal();
        let target = if visible { ProgressDrawTarget::stderr() } else { ProgressDrawTarget::hidden() };
        let multi = MultiProgress::with_draw_target(target);
        let overall = multi.add(ProgressBar::new(jobs));
        overall.set_style(style("{elapsed_precise} [{bar:30}] {pos}/{len} {msg}"));
        Self { multi, overall, stage: Mutex::new(None) }
    }

    /// Names the job now running.
    pub fn job(&self, message: String) {
        self.overall.set_message(message);
    }

    /// One job is done.
    pub fn job_done(&self) {
        self.overall.inc(1);
        if let Ok(mut stage) = self.stage.lock()
            && let Some(bar) = stage.take()
        {
            bar.finish_and_clear();
        }
    }

    /// Removes the bars.
    pub fn finish(&self) {
        self.overall.finish_and_clear();
    }
}

fn style(template: &str) -> ProgressStyle {
    ProgressStyle::with_template(template)
        .unwrap_or_else(|_| ProgressStyle::default_bar())
        .progress_chars("=> ")
}

impl Progress for TerminalProgress {
    fn start(&self, stage: &str, total: u64) {
        let bar = self.multi.add(ProgressBar::new(total));
        bar.set_style(style("  {msg} [{bar:30}] {pos}/{len} ({eta} left)"));
        bar.set_message(stage.to_string());
        if let Ok(mut current) = self.stage.lock()
            && let Some(old) = current.replace(bar)
        {
            old.finish_and_clear();
        }
    }

    fn advance(&self, steps: u64) {
        if let Ok(current) = self.stage.lock()
            && let Some(bar) = current.as_ref()
        {
            bar.inc(steps);
        }
    }
}
