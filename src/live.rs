//! The live commands' inputs: sources opened from their URIs (`folder:`, `mat:`, `csv:`, `mcap:`,
//! `twin:`), the twin's run wired behind them where a URI names a scenario, the calibration, and pacing.

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use anyhow::{Context, Result, bail};

use millpose_core::io::mcap_recording::SharedRecording;
use millpose_core::io::{calibration, mcap_recording};
use millpose_core::pipeline::Calibration;
use millpose_core::progress::NoProgress;
use millpose_core::sources::dataset_torques::DatasetTorques;
use millpose_core::sources::folder::{FolderCamera, FollowedFolder};
use millpose_core::sources::tracker_csv::CsvTracker;
use millpose_core::sources::uri::{Role, Scheme, SourceUri};
use millpose_core::sources::{CameraSource, RobotStream, TrackerStream};
use millpose_sim::scenario::Scenario;
use millpose_sim::twin::{FedRobot, FedTrackerStream, SampleFeed, Twin};

/// The streams a live command reads.
pub struct Inputs<'a> {
    /// Camera frames.
    pub camera: &'a mut (dyn CameraSource + Send),
    /// Robot messages.
    pub robot: &'a mut dyn RobotStream,
    /// Tracker measurements, where a tracker source was given.
    pub tracker: Option<&'a mut dyn TrackerStream>,
    /// The calibration the twin's pipeline is told (and its calibration.toml text), when a source is the
    /// twin's.
    pub twin_calibration: Option<(Calibration, String)>,
}

/// The URIs given on the command line, parsed.
#[derive(Clone, Debug)]
pub struct Uris {
    /// `--camera`.
    pub camera: SourceUri,
    /// `--robot`.
    pub robot: SourceUri,
    /// `--tracker`.
    pub tracker: Option<SourceUri>,
}

impl Uris {
    /// Parses the URIs (the twin's must all name the same scenario).
    pub fn parse(camera: &str, robot: &str, tracker: Option<&str>) -> Result<Self> {
        let uris = Self {
            camera: SourceUri::parse(camera, Role::Camera)?,
            robot: SourceUri::parse(robot, Role::Robot)?,
            tracker: tracker.map(|t| SourceUri::parse(t, Role::Tracker)).transpose()?,
        };
        // A network source's address is checked before anything is opened.
        for uri in uris.all().filter(|u| u.scheme.is_network()) {
            millpose_core::wire::address(uri)?;
        }
        let twins: Vec<&SourceUri> = uris.all().filter(|u| u.scheme == Scheme::Twin).collect();
        if let Some(first) = twins.first()
            && let Some(other) = twins.iter().find(|u| u.path != first.path)
        {
            bail!("{first} and {other}: the twin's sources must all name the same scenario (one cell runs)");
        }
        Ok(uris)
    }

    /// A GenICam camera's region from the calibration (its image size), unless the URI sets one.
    pub fn size_camera_from(&mut self, calibration: Option<&Path>) -> Result<()> {
        if self.camera.scheme != Scheme::Genicam || self.camera.has("width") {
            return Ok(());
        }
        if let Some(path) = calibration {
            let c = calibration::load(path)?;
            self.camera.options.push(("width".to_string(), c.camera.width.to_string()));
            self.camera.options.push(("height".to_string(), c.camera.height.to_string()));
        }
        Ok(())
    }

    fn all(&self) -> impl Iterator<Item = &SourceUri> {
        [Some(&self.camera), Some(&self.robot), self.tracker.as_ref()].into_iter().flatten()
    }

    /// The scenario the twin's sources name, if any.
    pub fn twin(&self) -> Option<&Path> {
        self.all().find(|u| u.scheme == Scheme::Twin).map(|u| u.path.as_path())
    }
}

/// The calibration and its calibration.toml text: `--calibration` if given, else the recording's (an
/// `mcap:` camera) or the twin's (the file `run` would write for it).
pub fn calibration_for(
    given: Option<&Path>,
    uris: &Uris,
    twin: Option<&(Calibration, String)>,
) -> Result<(Calibration, String)> {
    if let Some(path) = given {
        return Ok(calibration::load_with_text(path)?);
    }
    match (uris.camera.scheme, twin) {
        (Scheme::Mcap, _) => Ok(mcap_recording::read_calibration(&uris.camera.path, &uris.camera.text)?),
        (Scheme::Twin, Some(c)) => Ok(c.clone()),
        _ => bail!(
            "--calibration FILE is needed with --camera {} (`run` and `refine-target` write calibration.toml)",
            uris.camera
        ),
    }
}

/// The twin's calibration as `run` uses it: through its calibration.toml (returned with it), so that what a
/// file holds and what the pipeline used are the same bits.
pub fn twin_calibration(twin: &Twin) -> Result<(Calibration, String)> {
    let text = calibration::to_toml(&twin.calibration)?;
    let calibration = calibration::parse(&text, Path::new("."))
        .map_err(|e| anyhow::anyhow!("the twin's calibration: {e}"))?;
    Ok((calibration, text))
}

/// The recordings the `mcap:` URIs name, each opened once for all the streams read from it (one pass over
/// the file, not one per stream).
type Recordings = HashMap<PathBuf, Arc<SharedRecording>>;

fn recordings(uris: &Uris) -> Result<Recordings> {
    let roles = [
        (Some(&uris.camera), mcap_recording::IMAGE_TOPIC),
        (Some(&uris.robot), mcap_recording::ROBOT_TOPIC),
        (uris.tracker.as_ref(), mcap_recording::TRACKER_TOPIC),
    ];
    let mut topics: HashMap<PathBuf, (String, Vec<&'static str>)> = HashMap::new();
    for (uri, topic) in roles {
        if let Some(uri) = uri.filter(|u| u.scheme == Scheme::Mcap) {
            topics.entry(uri.path.clone()).or_insert_with(|| (uri.text.clone(), Vec::new())).1.push(topic);
        }
    }
    topics
        .into_iter()
        .map(|(path, (name, topics))| Ok((path.clone(), SharedRecording::open(&path, &name, &topics)?)))
        .collect()
}

fn shared(recordings: &Recordings, uri: &SourceUri) -> Result<Arc<SharedRecording>> {
    recordings.get(&uri.path).cloned().ok_or_else(|| anyhow::anyhow!("{uri}: the recording was not opened"))
}

fn open_camera(uri: &SourceUri, recordings: &Recordings) -> Result<Box<dyn CameraSource + Send>> {
    Ok(match uri.scheme {
        Scheme::Folder if uri.has("follow") => Box::new(FollowedFolder::open(
            &uri.path,
            &uri.text,
            uri.number_option("wait_s", 30.0)?,
            uri.number_option("idle_s", 3.0)?,
        )),
        Scheme::Folder => Box::new(FolderCamera::open(&uri.path, &uri.text)?),
        Scheme::Genicam => millpose_core::wire::open_camera(uri)?,
        Scheme::Mcap => Box::new(mcap_recording::McapCamera::shared(shared(recordings, uri)?)),
        other => bail!("{uri}: a {} source cannot give camera frames", other.name()),
    })
}

fn open_robot<'a>(
    uri: &SourceUri,
    recordings: &Recordings,
    feed: Option<(&'a SampleFeed, f64)>,
) -> Result<Box<dyn RobotStream + 'a>> {
    Ok(match (uri.scheme, feed) {
        (Scheme::Mat, _) => Box::new(DatasetTorques::open(&uri.path, &uri.text)?),
        (Scheme::Mcap, _) => Box::new(mcap_recording::McapRobot::shared(shared(recordings, uri)?)),
        (Scheme::Twin, Some((feed, end_s))) => Box::new(FedRobot { feed, next: 0, end_s }),
        (Scheme::Rsi | Scheme::Kvp, _) => millpose_core::wire::open_robot(uri)?,
        (other, _) => bail!("{uri}: a {} source cannot give robot messages", other.name()),
    })
}

fn open_tracker<'a>(
    uri: &SourceUri,
    recordings: &Recordings,
    feed: Option<(&'a SampleFeed, f64)>,
) -> Result<Box<dyn TrackerStream + 'a>> {
    Ok(match (uri.scheme, feed) {
        (Scheme::Csv, _) => Box::new(CsvTracker::open(&uri.path, &uri.text)?),
        (Scheme::Mcap, _) => Box::new(mcap_recording::McapTracker::shared(shared(recordings, uri)?)),
        (Scheme::Twin, Some((feed, end_s))) => Box::new(FedTrackerStream { feed, next: 0, end_s }),
        (Scheme::Tcp, _) => millpose_core::wire::open_tracker(uri)?,
        (other, _) => bail!("{uri}: a {} source cannot give tracker measurements", other.name()),
    })
}

/// Opens the sources and runs `f` on them; where a URI names a scenario its cell is simulated alongside
/// (for `duration_s`, or the scenario's), its camera rendered on `render_threads` threads.
pub fn with_inputs<T>(
    uris: &Uris,
    duration_s: Option<f64>,
    render_threads: usize,
    f: impl FnOnce(Inputs<'_>) -> Result<T>,
) -> Result<T> {
    let Some(scenario_path) = uris.twin() else {
        let recordings = recordings(uris)?;
        let mut camera = open_camera(&uris.camera, &recordings)?;
        let mut robot = open_robot(&uris.robot, &recordings, None)?;
        let mut tracker = uris.tracker.as_ref().map(|t| open_tracker(t, &recordings, None)).transpose()?;
        return f(Inputs {
            camera: camera.as_mut(),
            robot: robot.as_mut(),
            tracker: tracker.as_mut().map(|t| t.as_mut() as &mut dyn TrackerStream),
            twin_calibration: None,
        });
    };
    let scenario = Scenario::load_with(scenario_path, &[])
        .with_context(|| format!("reading the twin's scenario {}", scenario_path.display()))?;
    if let Some(d) = duration_s
        && !(d.is_finite() && d > 0.0 && d <= scenario.file.duration_s)
    {
        bail!("--duration {d}: must be positive and at most the scenario's {} s", scenario.file.duration_s);
    }
    let end_s = duration_s.unwrap_or(scenario.file.duration_s);
    let twin = Twin::prepare(scenario, Some(end_s)).context("setting up the twin's cell")?;
    let calibration = twin_calibration(&twin)?;
    let feed = SampleFeed::default();
    std::thread::scope(|scope| {
        let physics = scope.spawn(|| feed.simulate(&twin, &NoProgress));
        let result = (|| {
            let fed = Some((&feed, end_s));
            let recordings = recordings(uris)?;
            let mut robot = open_robot(&uris.robot, &recordings, fed)?;
            let mut tracker = uris.tracker.as_ref().map(|t| open_tracker(t, &recordings, fed)).transpose()?;
            if uris.camera.scheme == Scheme::Twin {
                twin.with_pipelined_camera(&feed, true, render_threads, |camera| {
                    let tracker = tracker.as_mut().map(|t| t.as_mut() as &mut dyn TrackerStream);
                    let result = f(Inputs {
                        camera,
                        robot: robot.as_mut(),
                        tracker,
                        twin_calibration: Some(calibration.clone()),
                    });
                    // Done or failed: the renderers still waiting for the physics are released as soon as
                    // it stops (not when the whole scenario is simulated).
                    feed.cancel();
                    result
                })
                .context("starting the twin camera's renderers")?
            } else {
                let mut camera = open_camera(&uris.camera, &recordings)?;
                let tracker = tracker.as_mut().map(|t| t.as_mut() as &mut dyn TrackerStream);
                f(Inputs {
                    camera: camera.as_mut(),
                    robot: robot.as_mut(),
                    tracker,
                    twin_calibration: Some(calibration.clone()),
                })
            }
        })();
        // Done (or failed): the physics need not run on.
        feed.cancel();
        let physics = physics.join().map_err(|_| anyhow::anyhow!("the twin's physics thread panicked"))?;
        match (result, physics) {
            (Ok(value), _) => Ok(value),
            (Err(e), Err(p)) if !p.to_string().contains("stopped by its consumer") => {
                Err(e.context(format!("the twin's run: {p}")))
            }
            (Err(e), _) => Err(e),
        }
    })
}

/// The links' reports in words, one source a line with its counters, times and notes (empty without links).
pub fn links_text(links: &[millpose_core::sources::LinkReport]) -> String {
    let mut out = String::new();
    for link in links {
        let counts: Vec<String> = link.counts.iter().map(|(k, v)| format!("{k} {v}")).collect();
        let times: Vec<String> = link.times_ms.iter().map(|(k, v)| format!("{k} {v:.3}")).collect();
        out.push_str(&format!("  {}: {}\n", link.source, [counts, times].concat().join(", ")));
        for note in &link.notes {
            out.push_str(&format!("    {note}\n"));
        }
    }
    out
}

/// Frames a paced replay reads ahead at most (16 frames of 640 x 480: 5 MB).
const READ_AHEAD_FRAMES: usize = 16;

/// Reads `camera`'s frames and hands each to `deliver` (which returns false to stop), paced by their
/// timestamps with `realtime`, as they come otherwise.
///
/// Paced, the frames are read on a second thread up to [`READ_AHEAD_FRAMES`] ahead. A replay decodes a whole
/// compressed chunk of frames at once: read in turn, the frames of a chunk would wait behind its decoding
/// and then arrive together, late; read ahead, each is delivered when it is due, as from a camera.
pub fn deliver_frames(
    camera: &mut (dyn CameraSource + Send),
    realtime: bool,
    mut deliver: impl FnMut(millpose_core::sources::CameraFrame) -> bool,
) -> millpose_core::Result<()> {
    if !realtime {
        while let Some(frame) = camera.next_frame()? {
            if !deliver(frame) {
                break;
            }
        }
        return Ok(());
    }
    let mut pacer = Pacer::new(true);
    let (send, receive) = std::sync::mpsc::sync_channel(READ_AHEAD_FRAMES);
    std::thread::scope(|scope| {
        let reader = scope.spawn(move || -> millpose_core::Result<()> {
            while let Some(frame) = camera.next_frame()? {
                if send.send(frame).is_err() {
                    break; // the consumer stopped
                }
            }
            Ok(())
        });
        while let Ok(frame) = receive.recv() {
            pacer.wait(frame.time_s);
            if !deliver(frame) {
                break;
            }
        }
        drop(receive);
        reader
            .join()
            .unwrap_or_else(|_| Err(millpose_core::Error::source("camera", "its reading thread panicked")))
    })
}

/// Paces a replay by its timestamps: [`Pacer::wait`] sleeps until a message's host time, counted from the
/// first, has come on the wall clock.
#[derive(Debug)]
pub struct Pacer {
    start: Option<(std::time::Instant, f64)>,
    enabled: bool,
}

impl Pacer {
    /// A pacer; a disabled one never waits.
    pub fn new(enabled: bool) -> Self {
        Self { start: None, enabled }
    }

    /// Waits until `time_s` is due.
    pub fn wait(&mut self, time_s: f64) {
        if !self.enabled {
            return;
        }
        let (start, t0) = *self.start.get_or_insert((std::time::Instant::now(), time_s));
        let due = start + std::time::Duration::from_secs_f64((time_s - t0).max(0.0));
        let now = std::time::Instant::now();
        if due > now {
            std::thread::sleep(due - now);
        }
    }
}
