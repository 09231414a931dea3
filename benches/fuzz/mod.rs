//! The hostile-input campaign shared by `benches/hostile.rs` (the full run, at least 100 000 inputs a
//! format) and `tests/hostile.rs` (a few thousand a format, in CI): every input format millpose reads is fed
//! mutated and generated inputs through the same entry point the commands use, and each input must end in
//! an answer or a clear error, never a panic, an abort, a hang or a gigabyte.
//!
//! - [`formats`]: the formats, their seeds and what is checked of an input that is accepted;
//! - [`mutate`]: byte-level, token-aware and structural mutations;
//! - [`mat`]: a generator of MAT-files, honest and lying;
//! - here: the counting allocator (a ceiling on any one input), the watchdog (a ceiling on its time), and
//!   the runner that tallies each format.
//!
//! An input that panics is written to the campaign's folder (`panic-<format>-<n>.bin`); the input being
//! tried is always in `current-<format>.bin`, so an abort or a hang leaves it behind to reproduce.

#![allow(unsafe_code, reason = "a GlobalAlloc that measures the peak must implement the unsafe trait")]
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic, reason = "a harness fails loudly")]
#![allow(dead_code, reason = "the test and the bench use different parts")]

pub mod formats;
pub mod mat;
pub mod mutate;

use std::alloc::{GlobalAlloc, Layout, System};
use std::panic::AssertUnwindSafe;
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};
use std::time::{Duration, Instant};

/// The most one input may hold at once beyond what the harness holds; an allocation past it fails (and
/// the process aborts, leaving `current-<format>.bin`).
pub const MEMORY_CEILING_BYTES: usize = 1 << 30;
/// The longest one input may take before the watchdog stops the campaign.
pub const TIME_CEILING: Duration = Duration::from_secs(30);

struct Counting;

static CURRENT: AtomicUsize = AtomicUsize::new(0);
static PEAK: AtomicUsize = AtomicUsize::new(0);
static CEILING: AtomicUsize = AtomicUsize::new(usize::MAX);

// SAFETY: every call forwards to the system allocator unchanged (or refuses, returning null as the trait
// allows); the counters have no effect on memory.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if !reserve(layout.size()) {
            return std::ptr::null_mut();
        }
        // SAFETY: same contract as the caller's.
        let p = unsafe { System.alloc(layout) };
        if p.is_null() {
            CURRENT.fetch_sub(layout.size(), Ordering::Relaxed);
        }
        p
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        CURRENT.fetch_sub(layout.size(), Ordering::Relaxed);
        // SAFETY: same contract as the caller's.
        unsafe { System.dealloc(ptr, layout) }
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        if new_size > layout.size() && !reserve(new_size - layout.size()) {
            return std::ptr::null_mut();
        }
        // SAFETY: same contract as the caller's.
        let p = unsafe { System.realloc(ptr, layout, new_size) };
        if p.is_null() {
            if new_size > layout.size() {
                CURRENT.fetch_sub(new_size - layout.size(), Ordering::Relaxed);
            }
        } else if new_size < layout.size() {
            CURRENT.fetch_sub(layout.size() - new_size, Ordering::Relaxed);
        }
        p
    }
}

/// Counts `bytes` more as held; false (counting nothing) when that passes the ceiling.
fn reserve(bytes: usize) -> bool {
    let now = CURRENT.fetch_add(bytes, Ordering::Relaxed) + bytes;
    if now > CEILING.load(Ordering::Relaxed) {
        CURRENT.fetch_sub(bytes, Ordering::Relaxed);
        return false;
    }
    PEAK.fetch_max(now, Ordering::Relaxed);
    true
}

#[global_allocator]
static GLOBAL: Counting = Counting;

/// What an input came to: `Ok` accepted, `Err` refused with this message.
pub type Verdict = Result<(), String>;

/// What a format's campaign found.
#[derive(Clone, Debug, Default)]
pub struct Tally {
    /// The format's name.
    pub format: &'static str,
    /// Inputs tried.
    pub inputs: u64,
    /// Inputs read without an error.
    pub accepted: u64,
    /// Inputs refused with an error.
    pub refused: u64,
    /// Inputs that panicked (or broke a check of an accepted input), with the first few messages and the
    /// files they were saved to.
    pub panics: Vec<String>,
    /// The most any one input held at once, bytes.
    pub peak_bytes: usize,
    /// The slowest input.
    pub slowest: Duration,
    /// The whole campaign.
    pub elapsed: Duration,
    /// The longest refusal message, characters.
    pub longest_message: usize,
    /// Its first 300 characters.
    pub longest_example: String,
}

static PANIC_MESSAGE: Mutex<Option<String>> = Mutex::new(None);
static STARTED_MS: AtomicU64 = AtomicU64::new(0);
static WATCHDOG: AtomicBool = AtomicBool::new(false);
static CURRENT_FILE: Mutex<Option<PathBuf>> = Mutex::new(None);

fn now_ms(epoch: Instant) -> u64 {
    epoch.elapsed().as_millis() as u64 + 1
}

/// Silences panics (their message is kept for the tally) and starts the watchdog that ends the process
/// when one input runs past [`TIME_CEILING`], naming the file it left.
pub fn install() {
    std::panic::set_hook(Box::new(|info| {
        let location = info.location().map(|l| format!("{}:{}", l.file(), l.line())).unwrap_or_default();
        let payload = info
            .payload()
            .downcast_ref::<&str>()
            .map(|s| s.to_string())
            .or_else(|| info.payload().downcast_ref::<String>().cloned())
            .unwrap_or_default();
        if let Ok(mut slot) = PANIC_MESSAGE.lock() {
            *slot = Some(format!("{location}: {payload}"));
        }
    }));
    if WATCHDOG.swap(true, Ordering::SeqCst) {
        return;
    }
    let epoch = Instant::now();
    EPOCH.get_or_init(|| epoch);
    std::thread::spawn(move || {
        loop {
            std::thread::sleep(Duration::from_millis(200));
            let started = STARTED_MS.load(Ordering::Relaxed);
            if started != 0 && now_ms(epoch).saturating_sub(started) > TIME_CEILING.as_millis() as u64 {
                let file = CURRENT_FILE.lock().ok().and_then(|f| f.clone());
                eprintln!(
                    "an input ran past {} s: it is in {}",
                    TIME_CEILING.as_secs(),
                    file.map_or("?".to_string(), |f| f.display().to_string())
                );
                std::process::exit(3);
            }
        }
    });
}

static EPOCH: std::sync::OnceLock<Instant> = std::sync::OnceLock::new();

/// Feeds `count` inputs of `format` (drawn from `seed`) through its check, keeping files in `work`.
pub fn campaign(format: &formats::Format, count: u64, seed: u64, work: &Path) -> Tally {
    install();
    let epoch = *EPOCH.get().expect("install sets the epoch");
    let current = work.join(format!("current-{}.bin", format.name));
    if let Ok(mut f) = CURRENT_FILE.lock() {
        *f = Some(current.clone());
    }
    let mut rng = mutate::Rng::new(seed ^ fnv(format.name));
    let mut tally = Tally { format: format.name, ..Tally::default() };
    let start = Instant::now();
    for n in 0..count {
        let input = mutate::input(format, &mut rng);
        std::fs::write(&current, &input).expect("the campaign's folder is writable");
        let baseline = CURRENT.load(Ordering::Relaxed);
        PEAK.store(baseline, Ordering::Relaxed);
        CEILING.store(baseline.saturating_add(MEMORY_CEILING_BYTES), Ordering::Relaxed);
        STARTED_MS.store(now_ms(epoch), Ordering::Relaxed);
        let t = Instant::now();
        let outcome = std::panic::catch_unwind(AssertUnwindSafe(|| (format.check)(&input)));
        let took = t.elapsed();
        STARTED_MS.store(0, Ordering::Relaxed);
        CEILING.store(usize::MAX, Ordering::Relaxed);
        let peak = PEAK.load(Ordering::Relaxed).saturating_sub(baseline);
        if peak > tally.peak_bytes {
            tally.peak_bytes = peak;
            if peak > 64 << 20 {
                // The input that held the most, kept to look at.
                let _ = std::fs::write(work.join(format!("peak-{}.bin", format.name)), &input);
            }
        }
        tally.slowest = tally.slowest.max(took);
        tally.inputs += 1;
        match outcome {
            Ok(Ok(())) => tally.accepted += 1,
            Ok(Err(message)) => {
                tally.refused += 1;
                let chars = message.chars().count();
                if chars > tally.longest_message {
                    tally.longest_message = chars;
                    tally.longest_example = message.chars().take(300).collect();
                }
            }
            Err(_) => {
                let message = PANIC_MESSAGE.lock().ok().and_then(|mut m| m.take()).unwrap_or_default();
                let saved = work.join(format!("panic-{}-{n}.bin", format.name));
                let _ = std::fs::write(&saved, &input);
                if tally.panics.len() < 20 {
                    tally.panics.push(format!("{message} (input saved to {})", saved.display()));
                } else {
                    tally.panics.push(String::new());
                }
            }
        }
    }
    tally.elapsed = start.elapsed();
    let _ = std::fs::remove_file(&current);
    tally
}

/// A stable hash of a name (the format's share of the seed).
fn fnv(name: &str) -> u64 {
    name.bytes().fold(0xcbf2_9ce4_8422_2325u64, |h, b| (h ^ u64::from(b)).wrapping_mul(0x100_0000_01b3))
}

/// The tallies as a Markdown table.
pub fn table(tallies: &[Tally]) -> String {
    let mut out = String::from(
        "| format | inputs | accepted | refused | panics | peak MB | slowest ms | inputs/s | longest error |\n\
         |---|---:|---:|---:|---:|---:|---:|---:|---:|\n",
    );
    for t in tallies {
        out.push_str(&format!(
            "| {} | {} | {} | {} | {} | {:.1} | {:.1} | {:.0} | {} |\n",
            t.format,
            t.inputs,
            t.accepted,
            t.refused,
            t.panics.len(),
            t.peak_bytes as f64 / 1e6,
            t.slowest.as_secs_f64() * 1e3,
            t.inputs as f64 / t.elapsed.as_secs_f64().max(1e-9),
            t.longest_message,
        ));
    }
    out
}
