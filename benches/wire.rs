//! The RSI reply time under the tracking load: the PC side of RSI (`rsi:`, `core::wire::rsi_link`) answers an
//! emulated controller's telegrams every 4 ms (IPO_FAST) on loopback while the detection, LM and calibrated
//! chain run flat out on the twin's 640 x 480 frames on every core. It reports the reply time on the PC
//! (telegram in to reply out) and the controller's round trip (telegram out to reply in), p50/p99/p99.9/max,
//! the late replies (beyond the 4 ms cycle), and the frames/s the load ran at.
//!
//! Run: `cargo bench --bench wire` (about 40 s: 5 s of the twin recorded for its frames, then 30 s of RSI).

use std::net::UdpSocket;
use std::process::Command;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::{Duration, Instant};

use millpose_core::io::mcap_recording::{McapCamera, read_calibration};
use millpose_core::pipeline::{PipelineConfig, PosePipeline};
use millpose_core::sources::{CameraSource, RobotStream};
use millpose_core::wire::Latencies;
use millpose_core::wire::rsi::{RobTelegram, RsiTags, format_rob, parse_sen};
use millpose_core::wire::rsi_link::{RsiOptions, RsiRobot};

const CYCLE_MS: u64 = 4;
const SECONDS: f64 = 15.0;

fn fail(message: &str) -> ! {
    eprintln!("{message}");
    std::process::exit(1);
}

fn main() {
    let root = env!("CARGO_MANIFEST_DIR");
    let dir = std::env::temp_dir().join("millpose-bench-wire");
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap_or_else(|e| fail(&format!("{}: {e}", dir.display())));
    let rec = dir.join("twin.mcap");
    let twin = format!("twin:{root}/scenarios/milling-1.toml");
    let out = Command::new(env!("CARGO_BIN_EXE_millpose"))
        .args(["record", "--camera", &twin, "--robot", &twin, "--duration", "5", "--out"])
        .arg(&rec)
        .output()
        .unwrap_or_else(|e| fail(&format!("cannot start millpose: {e}")));
    if !out.status.success() {
        fail(&format!("record failed: {}", String::from_utf8_lossy(&out.stderr)));
    }
    let (calibration, _) = read_calibration(&rec, "bench").unwrap_or_else(|e| fail(&e.to_string()));
    let mut camera = McapCamera::open(&rec, "bench").unwrap_or_else(|e| fail(&e.to_string()));
    let mut frames = Vec::new();
    while let Ok(Some(f)) = camera.next_frame() {
        frames.push(f);
    }

    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    println!(
        "{} frames of the twin; {cores} cores; RSI cycle {CYCLE_MS} ms, {SECONDS} s per load",
        frames.len()
    );
    for (name, threads) in
        [("track's load (one pipeline thread flat out)", 1), ("every core flat out", cores)]
    {
        println!("{name}:");
        phase(&frames, &calibration, threads);
    }
}

/// One load: `threads` pipelines flat out while the controller sends for [`SECONDS`].
fn phase(
    frames: &[millpose_core::sources::CameraFrame],
    calibration: &millpose_core::pipeline::Calibration,
    threads: usize,
) {
    let options = RsiOptions { cycle_ms: Some(CYCLE_MS), stopped_after_s: 0.5, ..RsiOptions::default() };
    let mut robot =
        RsiRobot::bind("127.0.0.1:0".parse().unwrap_or_else(|_| fail("address")), "rsi:bench", options)
            .unwrap_or_else(|e| fail(&e.to_string()));
    let target = robot.local_addr();
    let done = AtomicBool::new(false);
    let processed = AtomicU64::new(0);
    let (round_trips, late) = std::thread::scope(|scope| {
        for _ in 0..threads {
            let (done, processed) = (&done, &processed);
            scope.spawn(move || {
                let mut pipeline = PosePipeline::new(calibration.clone(), &PipelineConfig::default());
                let mut i = 0;
                while !done.load(Ordering::Relaxed) {
                    let _ = pipeline.process(&frames[i % frames.len()]);
                    processed.fetch_add(1, Ordering::Relaxed);
                    i += 1;
                }
            });
        }
        // The consumer of the robot's states, as record and track are.
        let consumer = scope.spawn(move || {
            let mut n = 0u64;
            while let Ok(Some(_)) = robot.next_state() {
                n += 1;
            }
            (n, robot.link_report())
        });
        let controller = scope.spawn(|| {
            let socket = UdpSocket::bind("127.0.0.1:0").unwrap_or_else(|e| fail(&e.to_string()));
            let mut times = Latencies::default();
            let mut late = 0u64;
            let mut buffer = [0u8; 2048];
            let start = Instant::now();
            let cycle = Duration::from_millis(CYCLE_MS);
            let n = (SECONDS * 1e3 / CYCLE_MS as f64) as u32;
            for k in 0..n {
                let due = start + cycle * k;
                if let Some(wait) = due.checked_duration_since(Instant::now()) {
                    std::thread::sleep(wait);
                }
                let t = RobTelegram {
                    ipoc: u64::from(k) * CYCLE_MS,
                    axes_deg: Some([10.0, -80.0, 100.0, 0.0, 50.0, f64::from(k % 360)]),
                    setpoint_axes_deg: Some([10.0, -80.0, 100.0, 0.0, 50.0, f64::from(k % 360)]),
                    torques_nm: Some([100.0, 2000.0, -400.0, 20.0, 40.0, 5.0]),
                    cartesian: Some([1500.0, 0.0, 1200.0, 0.0, 90.0, 0.0]),
                    delay: Some(late),
                };
                let sent = Instant::now();
                let _ = socket.send_to(format_rob(&t, &RsiTags::default()).as_bytes(), target);
                let _ = socket.set_read_timeout(Some(cycle));
                match socket.recv(&mut buffer) {
                    Ok(len) if parse_sen(&buffer[..len]).ok() == Some(t.ipoc) => {
                        let rt = sent.elapsed();
                        times.add(rt.as_secs_f64());
                        late += u64::from(rt > cycle);
                    }
                    _ => late += 1,
                }
            }
            done.store(true, Ordering::Relaxed);
            (times, late)
        });
        let result = controller.join().unwrap_or_else(|_| fail("the controller panicked"));
        let (states, report) = consumer.join().unwrap_or_else(|_| fail("the consumer panicked"));
        let report = report.unwrap_or_default();
        println!(
            "  PC side: {states} telegrams delivered; reply time (telegram in to reply out) ms: p50 {:.3}, p99 {:.3}, p99.9 {:.3}, max {:.3}",
            report.times_ms.get("reply_p50_ms").copied().unwrap_or(f64::NAN),
            report.times_ms.get("reply_p99_ms").copied().unwrap_or(f64::NAN),
            report.times_ms.get("reply_p999_ms").copied().unwrap_or(f64::NAN),
            report.times_ms.get("reply_max_ms").copied().unwrap_or(f64::NAN),
        );
        result
    });
    let q = |p: f64| round_trips.quantile_ms(p).unwrap_or(f64::NAN);
    println!(
        "  controller side: {} replies, round trip ms: p50 {:.3}, p99 {:.3}, p99.9 {:.3}, max {:.3}; late or missing (> {CYCLE_MS} ms): {late}",
        round_trips.count(),
        q(0.5),
        q(0.99),
        q(0.999),
        round_trips.max_ms()
    );
    println!(
        "  the load: {:.0} frames/s of detection + LM meanwhile",
        processed.load(Ordering::Relaxed) as f64 / SECONDS
    );
}
