//! The camera of the twin as a pool of renderer threads ahead of the pipeline: frames rendered, exposed
//! and judged on worker threads, delivered in order, the same bits whatever the number of workers.

use nalgebra::Isometry3;

use millpose_core::image::GrayImage;
use millpose_core::io::truth::MarkerTruth;
use millpose_core::sources::{CameraFrame, CameraSource};

use super::Twin;
use super::feed::SampleFeed;
use crate::Result;

impl Twin {
    /// The camera's frames rendered on `workers` threads (at least one) ahead of their consumer, from the
    /// machining samples of `feed` (which may still be arriving): `consume` runs on this thread with a
    /// camera that delivers the frames of the camera's clock in order, the same bits whatever the number
    /// of workers and however far the run has got (each frame's randomness depends on its index only, and
    /// a frame waits for the samples its exposure needs), while the workers render, expose and judge the
    /// next ones. Each worker has its own renderer and keeps at most two frames waiting. `consume`'s value
    /// is returned; the workers stop when it returns.
    pub fn with_pipelined_camera<T>(
        &self,
        feed: &SampleFeed,
        noise: bool,
        workers: usize,
        consume: impl FnOnce(&mut PipelinedCamera) -> T,
    ) -> Result<T> {
        let workers = workers.max(1);
        let rigs = (0..workers).map(|_| self.rig()).collect::<Result<Vec<_>>>()?;
        let adapter = rigs[0].adapter().to_string();
        Ok(std::thread::scope(|scope| {
            let mut receivers = Vec::with_capacity(workers);
            for (first, mut rig) in rigs.into_iter().enumerate() {
                let (sender, receiver) = std::sync::mpsc::sync_channel(2);
                receivers.push(receiver);
                scope.spawn(move || {
                    let exposure = rig.sensor().exposure_s;
                    let latency = rig.sensor().pipeline_latency_s;
                    for index in (first..).step_by(workers) {
                        let (time_s, delivered) = rig.clock(index, 0.0);
                        let mid = time_s.max(exposure / 2.0);
                        let message = match feed.window(mid - exposure, mid + exposure) {
                            Err(e) => Slot::Failed(e),
                            Ok(window)
                                if window.end_s.is_none_or(|end| time_s + exposure / 2.0 > end + 1e-9) =>
                            {
                                Slot::End
                            }
                            Ok(_) if !delivered => Slot::Dropped,
                            Ok(window) => match rig.capture(&window.samples, index, mid, noise) {
                                Ok(frame) => {
                                    let image: GrayImage = frame.image.to_gray8();
                                    let truth = FrameTruth {
                                        index,
                                        time_s: frame.time_s,
                                        camera_from_target: frame.camera_from_target,
                                        markers: frame.markers,
                                    };
                                    // Stamped on arrival at the sampler, the pipeline's latency after its
                                    // exposure (the truth keeps the exposure's time).
                                    let delivered = CameraFrame {
                                        index,
                                        time_s: frame.time_s + latency,
                                        device_time_s: frame.time_s,
                                        exposure_us: exposure * 1e6,
                                        image,
                                    };
                                    Slot::Frame(Box::new((delivered, truth)))
                                }
                                Err(e) => Slot::Failed(e.to_string()),
                            },
                        };
                        let last = matches!(message, Slot::End | Slot::Failed(_));
                        // A closed channel: the consumer is done.
                        if sender.send(message).is_err() || last {
                            break;
                        }
                    }
                });
            }
            let mut camera =
                PipelinedCamera { receivers, next: 0, finished: false, adapter, truth: Vec::new() };
            consume(&mut camera)
        }))
    }
}

/// The truth of one delivered frame.
#[derive(Clone, Debug, PartialEq)]
pub struct FrameTruth {
    /// Frame counter.
    pub index: usize,
    /// Timestamp, s.
    pub time_s: f64,
    /// The target's true pose.
    pub camera_from_target: Isometry3<f64>,
    /// The visible markers.
    pub markers: Vec<MarkerTruth>,
}

/// What a worker of [`Twin::with_pipelined_camera`] says about one frame index.
enum Slot {
    Frame(Box<(CameraFrame, FrameTruth)>),
    Dropped,
    End,
    Failed(String),
}

/// The camera of [`Twin::with_pipelined_camera`]: frames rendered on worker threads, delivered in order.
#[derive(Debug)]
pub struct PipelinedCamera {
    receivers: Vec<std::sync::mpsc::Receiver<Slot>>,
    next: usize,
    finished: bool,
    adapter: String,
    truth: Vec<FrameTruth>,
}

impl std::fmt::Debug for Slot {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Frame(frame) => write!(f, "Frame({})", frame.0.index),
            Self::Dropped => write!(f, "Dropped"),
            Self::End => write!(f, "End"),
            Self::Failed(e) => write!(f, "Failed({e})"),
        }
    }
}

impl PipelinedCamera {
    /// The renderer's adapter.
    pub fn adapter(&self) -> &str {
        &self.adapter
    }

    /// Takes the truth of the frames delivered so far (leaving none).
    pub fn take_truth(&mut self) -> Vec<FrameTruth> {
        std::mem::take(&mut self.truth)
    }
}

impl CameraSource for PipelinedCamera {
    fn next_frame(&mut self) -> millpose_core::Result<Option<CameraFrame>> {
        while !self.finished {
            let index = self.next;
            let slot = self.receivers[index % self.receivers.len()].recv().unwrap_or_else(|_| {
                Slot::Failed(format!("the renderer of frame {index} stopped without an answer"))
            });
            self.next += 1;
            match slot {
                Slot::Dropped => continue,
                Slot::End => self.finished = true,
                Slot::Failed(e) => {
                    self.finished = true;
                    return Err(millpose_core::Error::config("simulated camera", e));
                }
                Slot::Frame(frame) => {
                    let (delivered, truth) = *frame;
                    self.truth.push(truth);
                    return Ok(Some(delivered));
                }
            }
        }
        Ok(None)
    }
}
