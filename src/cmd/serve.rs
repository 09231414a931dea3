//! `millpose serve`: the twin as a cell on the wire, in real time.

mod cell;
mod faults;
mod kvp;
mod rsi;
mod tracker;

use std::io::Write;
use std::net::{IpAddr, SocketAddr, TcpListener};
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use rand::RngExt;
use serde::Serialize;

use millpose_core::clock::host_now_ns;
use millpose_core::progress::NoProgress;
use millpose_core::sources::folder::{self, FRAMES_CSV};
use millpose_core::sources::{CameraSource, RobotStream, TrackerStream, nanoseconds};
use millpose_core::wire::rsi::RsiTags;
use millpose_sim::scenario::Scenario;
use millpose_sim::twin::{FedRobot, FedTrackerStream, SampleFeed, Twin};

use cell::Cell;
use faults::Faults;

/// `serve --help`: the devices, the faults and an example (kept out of the doc comment, which rustdoc would
/// read as Markdown).
const LONG_ABOUT: &str = "Serve the twin as a robot cell on the network, in real time, for the live adapters.

The scenario's cell runs on the wall clock (its time 0 when the camera's first frame is
rendered) and its devices speak their protocols:

  --rsi ADDR      a KRC4's RSI: a Rob telegram every cycle to the PC at ADDR (where
                  `record --robot rsi:ADDR` listens) with the twin's axis angles (AIPos)
                  and torques (GearTorque); it waits each cycle for the reply and stops
                  at --rsi-timeout late replies in a row, as the ETHERNET object does
  --kvp ADDR      a KukaVarProxy: $AXIS_ACT, $TORQUE_AXIS_ACT (whole or by axis), PING
  --tracker ADDR  the tracker bridge: tracker CSV rows over TCP, one per measurement
  --frames DIR    the camera: DIR/frame_NNNNNN.png and a row of DIR/frames.csv as each
                  frame is rendered (read it with --camera 'folder:DIR?follow'), and
                  DIR/calibration.toml, the cell's calibration as `run` writes it

Listeners bind to 127.0.0.1 unless --bind says otherwise (ADDR may be a bare port).
Host times are the host's monotonic clock, shared by every process on the machine.
Start the reader first: it waits for the devices.

Faults (--faults, comma-separated): loss=P, late=P, duplicate=P, reorder=P per RSI
telegram; camera_drop=P per frame; malformed@T (an extra telegram that is no XML);
disconnect@T (the KukaVarProxy and tracker connections are dropped); seed=N. The
summary says what was injected; the readers' link reports count it (docs/wire.md).

Example:
  millpose run scenarios/milling-1.toml --duration 32 --method lm --out runs/cal
  millpose record --camera 'folder:/tmp/cell?follow' --robot rsi:127.0.0.1:49152 \\
      --tracker tcp:127.0.0.1:7001 --calibration runs/cal/calibration.toml \\
      --out cell.mcap &
  millpose serve scenarios/milling-1.toml --duration 32 --rsi 127.0.0.1:49152 \\
      --tracker 7001 --frames /tmp/cell --faults loss=0.01,disconnect@10";

/// Serve the twin as a robot cell on the network, in real time (`--help` says how: `LONG_ABOUT`).
#[derive(clap::Args, Debug)]
#[command(about = "Serve the twin as a robot cell on the network, in real time", long_about = LONG_ABOUT)]
pub struct ServeArgs {
    /// The scenario whose cell is served.
    pub scenario: PathBuf,
    /// Serve this many seconds (default: the scenario's duration).
    #[arg(long, value_name = "S", allow_negative_numbers = true)]
    pub duration: Option<f64>,
    /// Send RSI telegrams to the PC at this address (HOST:PORT).
    #[arg(long, value_name = "ADDR")]
    pub rsi: Option<String>,
    /// The RSI cycle: 4 (IPO_FAST) or 12 ms.
    #[arg(long, value_name = "MS", default_value_t = 12, value_parser = clap::value_parser!(u64).range(1..=100))]
    pub rsi_cycle_ms: u64,
    /// Late replies in a row at which RSI stops (the ETHERNET object's Timeout).
    #[arg(long, value_name = "N", default_value_t = 100, value_parser = clap::value_parser!(u32).range(1..))]
    pub rsi_timeout: u32,
    /// The RSI torque element's name (the cell's RSI configuration).
    #[arg(long, value_name = "TAG", default_value = "GearTorque")]
    pub rsi_torque_tag: String,
    /// Serve KukaVarProxy on this port or address.
    #[arg(long, value_name = "ADDR")]
    pub kvp: Option<String>,
    /// Serve the tracker stream on this port or address.
    #[arg(long, value_name = "ADDR")]
    pub tracker: Option<String>,
    /// Write the camera's frames into this folder (new or empty of frames).
    #[arg(long, value_name = "DIR")]
    pub frames: Option<PathBuf>,
    /// The address listeners bind to.
    #[arg(long, value_name = "IP", default_value = "127.0.0.1")]
    pub bind: IpAddr,
    /// Faults to inject (see above).
    #[arg(long, value_name = "SPEC", default_value = "")]
    pub faults: String,
    /// Change one field of the scenario, as `run --set` does.
    #[arg(long = "set", value_name = "SECTION.FIELD=VALUE")]
    pub set: Vec<String>,
    /// Threads that render the camera's frames.
    #[arg(long, value_name = "N", default_value_t = 2, value_parser = clap::value_parser!(u16).range(1..=16))]
    pub render_threads: u16,
    /// Print the summary as JSON.
    #[arg(long)]
    pub json: bool,
}

/// What `serve` says at the end.
#[derive(Debug, Default, Serialize)]
struct ServeSummary {
    format: &'static str,
    scenario: String,
    duration_s: f64,
    rsi: Option<rsi::RsiCounts>,
    kvp: Option<kvp::KvpCounts>,
    tracker: Option<tracker::TrackerCounts>,
    camera: Option<CameraCounts>,
    robot_messages: u64,
    disconnects: u64,
    /// Twin seconds by which the served streams fell behind the wall clock at most (rendering or physics
    /// slower than real time).
    max_behind_s: f64,
    wall_s: f64,
}

/// What the camera wrote.
#[derive(Debug, Default, Serialize)]
struct CameraCounts {
    frames_written: u64,
    /// Injected: frames not written.
    dropped: u64,
    /// Frames the twin's sensor itself dropped (gaps in its indices).
    sensor_dropped: u64,
}

fn address(text: &str, bind: IpAddr, what: &str) -> Result<SocketAddr> {
    if let Ok(port) = text.parse::<u16>() {
        return Ok(SocketAddr::new(bind, port));
    }
    millpose_core::wire::resolve(text, None, what).map_err(Into::into)
}

fn listen(text: &Option<String>, bind: IpAddr, what: &str) -> Result<Option<TcpListener>> {
    text.as_ref()
        .map(|t| {
            let addr = address(t, bind, what)?;
            TcpListener::bind(addr).with_context(|| format!("{what}: cannot listen on {addr}"))
        })
        .transpose()
}

pub fn run(args: &ServeArgs) -> Result<()> {
    if args.rsi.is_none() && args.kvp.is_none() && args.tracker.is_none() && args.frames.is_none() {
        bail!("nothing to serve: give at least one of --rsi, --kvp, --tracker, --frames");
    }
    let faults = Faults::parse(&args.faults)?;
    let scenario = Scenario::load_with(&args.scenario, &args.set)
        .with_context(|| format!("reading {}", args.scenario.display()))?;
    if let Some(d) = args.duration
        && !(d.is_finite() && d > 0.0 && d <= scenario.file.duration_s)
    {
        bail!("--duration {d}: must be positive and at most the scenario's {} s", scenario.file.duration_s);
    }
    let end_s = args.duration.unwrap_or(scenario.file.duration_s);
    let seed = scenario.file.seed;
    let rsi_target = args.rsi.as_deref().map(|t| address(t, args.bind, "--rsi")).transpose()?;
    let kvp_listener = listen(&args.kvp, args.bind, "--kvp")?;
    let tracker_listener = listen(&args.tracker, args.bind, "--tracker")?;
    if let Some(dir) = &args.frames {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        if dir.join(FRAMES_CSV).exists() {
            bail!("--frames {}: already holds {FRAMES_CSV}; give a new or empty folder", dir.display());
        }
    }
    let name = scenario.file.name.clone();
    let twin = Twin::prepare(scenario, Some(end_s)).context("setting up the twin's cell")?;
    if let Some(dir) = &args.frames {
        let (_, text) = crate::live::twin_calibration(&twin)?;
        std::fs::write(dir.join("calibration.toml"), text).context("writing calibration.toml")?;
    }
    let mut said = vec![format!("serving {name} for {end_s} s")];
    if let Some(t) = rsi_target {
        said.push(format!("RSI telegrams to {t} every {} ms", args.rsi_cycle_ms));
    }
    for (what, l) in [("KukaVarProxy", &kvp_listener), ("tracker rows", &tracker_listener)] {
        if let Some(addr) = l.as_ref().and_then(|l| l.local_addr().ok()) {
            said.push(format!("{what} on {addr}"));
        }
    }
    if let Some(dir) = &args.frames {
        said.push(format!("frames in {}", dir.display()));
    }
    eprintln!("{}", said.join("; "));

    let clock = std::time::Instant::now();
    let feed = SampleFeed::default();
    let bridge = tracker::Bridge::default();
    let mut summary = ServeSummary {
        format: "millpose-serve-summary/1",
        scenario: args.scenario.display().to_string(),
        duration_s: end_s,
        ..ServeSummary::default()
    };
    let behind = std::sync::Mutex::new(0.0f64);
    let note_behind = |due_s: f64, cell: &Cell| {
        let late = cell.now_s() - due_s;
        let mut b = behind.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
        *b = b.max(late);
    };
    let cell = Cell::new(end_s);
    let (cell, feed, twin, faults, bridge, note_behind) =
        (&cell, &feed, &twin, &faults, &bridge, &note_behind);
    let outcome = std::thread::scope(|scope| -> Result<()> {
        let physics = scope.spawn(move || feed.simulate(twin, &NoProgress));
        // The listeners move into their threads: they close when the cell stops, so no client connects
        // to a cell that is gone.
        let serves_tracker = tracker_listener.is_some();
        let kvp = kvp_listener.map(|l| scope.spawn(move || kvp::serve(l, cell)));
        let accept = tracker_listener.map(|l| scope.spawn(move || bridge.accept(l, cell)));
        let disconnects = scope.spawn(move || cell.disconnects(&faults.disconnect_at));
        let controller = rsi_target.map(|target| {
            let c = rsi::RsiController {
                target,
                bind: args.bind,
                cycle_ms: args.rsi_cycle_ms,
                timeout: args.rsi_timeout,
                tags: RsiTags { torque: args.rsi_torque_tag.clone(), ..RsiTags::default() },
            };
            scope.spawn(move || c.run(cell, faults, seed))
        });
        let robot = scope.spawn(move || -> Result<u64> {
            let mut robot = FedRobot { feed, next: 0, end_s };
            let mut n = 0;
            while let Some(state) = robot.next_state()? {
                if !cell.sleep_until(state.time_s) {
                    break;
                }
                note_behind(state.time_s, cell);
                cell.set_robot(state);
                n += 1;
            }
            Ok(n)
        });
        let measurements = serves_tracker.then(|| {
            scope.spawn(move || -> Result<()> {
                let mut tracker = FedTrackerStream { feed, next: 0, end_s };
                while let Some(m) = tracker.next_measurement()? {
                    if !cell.sleep_until(m.time_s) {
                        break;
                    }
                    note_behind(m.time_s, cell);
                    let stamped = millpose_core::sources::TrackerMeasurement {
                        time_s: millpose_core::clock::host_now_s(),
                        ..m
                    };
                    bridge.send(&stamped, cell);
                }
                Ok(())
            })
        });
        if args.frames.is_none() {
            cell.start();
        }
        let camera = args.frames.as_ref().map(|dir| {
            scope.spawn(move || -> Result<CameraCounts> {
                let written = twin
                    .with_pipelined_camera(feed, true, usize::from(args.render_threads), |camera| {
                        write_frames(camera, dir, cell, faults, seed, note_behind)
                    })
                    .context("starting the twin camera's renderers")
                    .and_then(|r| r);
                if written.is_err() || !cell.started() {
                    // The other devices wait for the camera's first frame: a camera that failed, or ended
                    // before its first frame, ends the run.
                    cell.stop();
                }
                written
            })
        });
        // The run ends when the robot's stream does (at the end time); the devices stop with it.
        let robot = robot.join().map_err(|_| anyhow::anyhow!("the robot's thread panicked"));
        let camera = camera.map(|c| c.join().map_err(|_| anyhow::anyhow!("the camera's thread panicked")));
        let measurements =
            measurements.map(|m| m.join().map_err(|_| anyhow::anyhow!("the tracker's thread panicked")));
        cell.stop();
        feed.cancel();
        let controller = controller.map(|c| c.join().map_err(|_| anyhow::anyhow!("the RSI thread panicked")));
        summary.kvp = kvp.and_then(|k| k.join().ok());
        if let Some(a) = accept {
            let _ = a.join();
        }
        summary.disconnects = disconnects.join().unwrap_or(0);
        let physics = physics.join().map_err(|_| anyhow::anyhow!("the twin's physics thread panicked"))?;
        if let Err(p) = physics
            && !p.to_string().contains("stopped by its consumer")
        {
            return Err(anyhow::anyhow!("the twin's run: {p}"));
        }
        summary.robot_messages = robot??;
        if let Some(c) = camera {
            summary.camera = Some(c??);
        }
        if let Some(m) = measurements {
            m??;
        }
        if let Some(c) = controller {
            summary.rsi = Some(c??);
        }
        Ok(())
    });
    outcome?;
    if args.tracker.is_some() {
        summary.tracker = Some(bridge.counts());
    }
    summary.max_behind_s = *behind.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
    summary.wall_s = clock.elapsed().as_secs_f64();
    if args.json {
        crate::output::line(&serde_json::to_string(&summary)?)
    } else {
        crate::output::stdout(&format!("{}\n", serde_json::to_string_pretty(&summary)?))
    }
}

/// Writes each frame when it is due: the PNG first (under a temporary name, then renamed), then its row.
fn write_frames(
    camera: &mut dyn CameraSource,
    dir: &Path,
    cell: &Cell,
    faults: &Faults,
    seed: u64,
    note_behind: &(dyn Fn(f64, &Cell) + Sync),
) -> Result<CameraCounts> {
    let mut rng = faults.rng(seed, 2);
    let mut counts = CameraCounts::default();
    let csv_path = dir.join(FRAMES_CSV);
    let mut csv = std::fs::OpenOptions::new()
        .create_new(true)
        .append(true)
        .open(&csv_path)
        .with_context(|| format!("creating {}", csv_path.display()))?;
    csv.write_all(format!("{}\n", folder::HEADER_WITH_FILE).as_bytes())?;
    csv.flush()?;
    let mut last_index: Option<usize> = None;
    let mut first = true;
    while let Some(frame) = camera.next_frame()? {
        if std::mem::take(&mut first) {
            // The cell's clock starts with the first frame rendered: from here the camera keeps up.
            cell.start();
        }
        if let Some(l) = last_index {
            counts.sensor_dropped += (frame.index - l - 1) as u64;
        }
        last_index = Some(frame.index);
        if !cell.sleep_until(frame.time_s) {
            break;
        }
        // The frame reaches the host now (a bridge stamps it on arrival, then writes it).
        let host_ts_ns = host_now_ns();
        note_behind(frame.time_s, cell);
        if faults.camera_drop > 0.0 && rng.random::<f64>() < faults.camera_drop {
            counts.dropped += 1;
            continue;
        }
        let file = folder::frame_file(frame.index);
        let partial = dir.join(format!(".{file}.partial"));
        frame.image.save_png(&partial).with_context(|| format!("writing {}", partial.display()))?;
        std::fs::rename(&partial, dir.join(&file)).with_context(|| format!("writing {file}"))?;
        let row = folder::frames_csv_row(
            frame.index,
            nanoseconds(frame.device_time_s),
            host_ts_ns,
            frame.exposure_us,
        );
        csv.write_all(row.as_bytes())?;
        csv.flush()?;
        counts.frames_written += 1;
    }
    Ok(counts)
}
