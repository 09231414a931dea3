//! The rerun recording of a scenario run: the cell in the fixed base frame (FB, metres, z up), on a time
//! line `time` of the sample time in seconds, with its dashboard (the blueprint, [`dashboard`]) inside, so
//! that the viewer opens it laid out.
//!
//! Entities:
//! - `world/robot/link_<i>`: the KR240's links as capsules, moved by their transforms each logged sample;
//! - `world/target`: the camera target (marker outlines) at its true pose;
//! - `world/camera`: the fixed camera (true pose) with `world/camera/image`: its pinhole, the frames' images
//!   the detected corners (`world/camera/image/corners`) and the true ones where the twin knows them
//!   (`world/camera/image/true_corners`);
//! - `world/trajectories/<name>`: the tool's path, ground truth (`truth`), `lm` and each correction method
//!   (validated rows of the largest training split), as 3D lines;
//! - `world/tool/<name>`: the tool's current position from each of them;
//! - `errors/position_mm/<method>` and `errors/rotation_deg/<method>`: per-sample errors against the
//!   tracker, as time series;
//! - `detection/markers` and `detection/reprojection_rms_px`: per frame, the markers detected and the RMS
//!   reprojection error of the LM pose;
//! - `report/table`: the run's table, as text.

use std::path::Path;

use anyhow::{Context, Result};
use nalgebra::{Isometry3, Point3, UnitQuaternion, Vector3};

use millpose_core::aruco::Detection;
use millpose_core::camera::Camera;
use millpose_core::pose::XyzRpy;
use millpose_core::sources::CameraFrame;
use millpose_core::target::Target;
use millpose_sim::robot::{Joints, RobotModel};

/// The colour of a trajectory or a method's lines (the PNG plots' too).
fn colour(name: &str) -> rerun::Color {
    let [r, g, b] = crate::report::colour(name);
    rerun::Color::from_rgb(r, g, b)
}

/// The application id of every recording (the viewer keeps a blueprint per application).
const APPLICATION: &str = "millpose";

mod dashboard;
pub mod track;

pub use dashboard::{DEFAULT_VIEWER_URL, send_dashboard, viewer_url};

fn translation(p: &Isometry3<f64>) -> [f32; 3] {
    let t = p.translation.vector;
    [t.x as f32, t.y as f32, t.z as f32]
}

fn quaternion(q: &UnitQuaternion<f64>) -> rerun::Quaternion {
    rerun::Quaternion::from_xyzw([q.i as f32, q.j as f32, q.k as f32, q.w as f32])
}

fn transform(p: &Isometry3<f64>) -> rerun::Transform3D {
    rerun::Transform3D::from_translation_rotation(translation(p), quaternion(&p.rotation))
}

/// The camera's pinhole, its image plane drawn 0.3 m in front of it.
fn pinhole(camera: &Camera) -> rerun::Pinhole {
    rerun::Pinhole::from_focal_length_and_resolution(
        [camera.fx as f32, camera.fy as f32],
        [camera.width as f32, camera.height as f32],
    )
    .with_principal_point([camera.cx as f32, camera.cy as f32])
    .with_image_plane_distance(0.3)
}

fn point(p: &Point3<f64>) -> [f32; 3] {
    [p.x as f32, p.y as f32, p.z as f32]
}

/// The `time` timeline's column of `times_s`.
fn time_column(times_s: &[f64]) -> rerun::TimeColumn {
    rerun::TimeColumn::new_duration_secs("time", times_s.iter().copied())
}

/// A recording being written.
pub struct RunLog {
    rec: rerun::RecordingStream,
    /// The viewer streamed to, if any.
    viewer: Option<String>,
    /// The file written.
    path: std::path::PathBuf,
    robot: RobotModel,
    fb_from_base: Isometry3<f64>,
}

impl RunLog {
    /// Creates `path` (and, given `viewer`'s URL, streams the same to a running viewer) and logs what does
    /// not move: the dashboard, the view's axes, the links' and target's shapes, the camera and its pinhole.
    pub fn create(
        path: &Path,
        viewer: Option<&str>,
        robot: RobotModel,
        fb_from_base: Isometry3<f64>,
        target: &Target,
        camera: &Camera,
        fb_from_camera: &Isometry3<f64>,
    ) -> Result<Self> {
        let creating = || format!("creating the rerun recording {}", path.display());
        let builder = rerun::RecordingStreamBuilder::new(APPLICATION);
        let rec = match viewer {
            None => builder.save(path).with_context(creating)?,
            Some(url) => {
                let uri: rerun::external::re_uri::ProxyUri =
                    url.parse().map_err(|e| anyhow::anyhow!("{url}: {e}"))?;
                let file = rerun::sink::FileSink::new(path).with_context(creating)?;
                builder.set_sinks((file, rerun::sink::GrpcSink::new(uri))).with_context(creating)?
            }
        };
        send_dashboard(&rec).context("writing the recording's dashboard")?;
        rec.log_static("world", &rerun::ViewCoordinates::RIGHT_HAND_Z_UP())?;
        for (i, _) in robot.links.iter().enumerate().take(7) {
            // The link's capsule runs from its frame's origin to the next joint (the flange for the last).
            let next = match robot.joints.get(i) {
                Some(joint) => joint.origin.translation.vector,
                None => robot.link6_from_flange.translation.vector,
            };
            let length = next.norm();
            let rotation = UnitQuaternion::rotation_between(&Vector3::z(), &next)
                .unwrap_or_else(|| UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI));
            let radius = if i < 3 { 0.12 } else { 0.07 };
            rec.log_static(
                format!("world/robot/link_{i}"),
                &rerun::Capsules3D::from_lengths_and_radii([length.max(0.02) as f32], [radius])
                    .with_quaternions([quaternion(&rotation)])
                    .with_colors([rerun::Color::from_rgb(255, 140, 0)]),
            )?;
        }
        let outlines: Vec<Vec<[f32; 3]>> = target
            .markers
            .iter()
            .map(|m| m.corners_m.iter().chain(std::iter::once(&m.corners_m[0])).map(point).collect())
            .collect();
        rec.log_static(
            "world/target",
            &rerun::LineStrips3D::new(outlines)
                .with_radii([0.0008])
                .with_colors([rerun::Color::from_rgb(20, 20, 20)]),
        )?;
        rec.log_static("world/camera", &transform(fb_from_camera))?;
        rec.log_static("world/camera/image", &pinhole(camera))?;
        Ok(Self { rec, viewer: viewer.map(str::to_string), path: path.to_path_buf(), robot, fb_from_base })
    }

    fn at(&self, time_s: f64) {
        self.rec.set_duration_secs("time", time_s);
    }

    /// The robot's links and the target's true pose at each of `times_s` (logged as columns: a fraction
    /// of the size of a row a sample).
    pub fn robot(&self, times_s: &[f64], joints: &[Joints], fb_from_target: &[Isometry3<f64>]) -> Result<()> {
        let links: Vec<_> = joints.iter().map(|q| self.robot.link_poses(q)).collect();
        let count = links.first().map_or(0, |l| l.len());
        for i in 0..count {
            let poses: Vec<Isometry3<f64>> = links.iter().map(|l| self.fb_from_base * l[i]).collect();
            self.transforms(&format!("world/robot/link_{i}"), times_s, &poses)?;
        }
        self.transforms("world/target", times_s, fb_from_target)
    }

    fn transforms(&self, entity: &str, times_s: &[f64], poses: &[Isometry3<f64>]) -> Result<()> {
        let columns = rerun::Transform3D::update_fields()
            .with_many_translation(poses.iter().map(translation))
            .with_many_quaternion(poses.iter().map(|p| quaternion(&p.rotation)))
            .columns_of_unit_batches()?;
        self.rec.send_columns(entity, [time_column(times_s)], columns)?;
        Ok(())
    }

    /// A camera frame (JPEG-encoded, quality 85: the frames are two thirds of a recording) and the corners
    /// detected in it.
    pub fn frame(&self, frame: &CameraFrame, detections: &[Detection]) -> Result<()> {
        self.at(frame.time_s);
        let jpeg = encode_jpeg(&frame.image)?;
        self.rec.log(
            "world/camera/image",
            &rerun::EncodedImage::from_file_contents(jpeg).with_media_type(rerun::MediaType::JPEG),
        )?;
        let corners: Vec<[f32; 2]> =
            detections.iter().flat_map(|d| d.corners_px.iter().map(|c| [c.x as f32, c.y as f32])).collect();
        let labels: Vec<String> = detections
            .iter()
            .flat_map(|d| (0..4).map(move |k| if k == 0 { d.id.to_string() } else { String::new() }))
            .collect();
        self.rec.log(
            "world/camera/image/corners",
            &rerun::Points2D::new(corners)
                .with_radii([2.0])
                .with_colors([rerun::Color::from_rgb(0, 200, 255)])
                .with_labels(labels),
        )?;
        Ok(())
    }

    /// The detection statistics of every frame: its time, the markers detected and the RMS reprojection
    /// error of its LM pose (none without a pose).
    pub fn detection(&self, frames: &[(f64, usize, Option<f64>)]) -> Result<()> {
        let times: Vec<f64> = frames.iter().map(|f| f.0).collect();
        let markers: Vec<f64> = frames.iter().map(|f| f.1 as f64).collect();
        let (olive, cyan) = (rerun::Color::from_rgb(188, 189, 34), rerun::Color::from_rgb(23, 190, 207));
        self.scalars("detection/markers", "markers", olive, &times, &markers)?;
        let (times, rms): (Vec<f64>, Vec<f64>) = frames.iter().filter_map(|f| f.2.map(|r| (f.0, r))).unzip();
        self.scalars("detection/reprojection_rms_px", "reprojection RMS", cyan, &times, &rms)
    }

    /// A named series of `values` at `times_s`, as columns.
    fn scalars(
        &self,
        entity: &str,
        name: &str,
        colour: rerun::Color,
        times_s: &[f64],
        values: &[f64],
    ) -> Result<()> {
        let style = rerun::SeriesLines::new().with_colors([colour]).with_names([name]);
        self.rec.log_static(entity, &style)?;
        let columns = rerun::Scalars::new(values.iter().copied()).columns_of_unit_batches()?;
        self.rec.send_columns(entity, [time_column(times_s)], columns)?;
        Ok(())
    }

    /// The true corners (pixels, OpenCV order, four a marker) of the frame at `time_s`.
    pub fn true_corners(&self, time_s: f64, corners_px: &[[f64; 2]]) -> Result<()> {
        self.at(time_s);
        let points: Vec<[f32; 2]> = corners_px.iter().map(|c| [c[0] as f32, c[1] as f32]).collect();
        self.rec.log(
            "world/camera/image/true_corners",
            &rerun::Points2D::new(points)
                .with_radii([1.0])
                .with_colors([rerun::Color::from_rgb(255, 215, 0)]),
        )?;
        Ok(())
    }

    /// The run's results (Markdown), shown at every time.
    pub fn table(&self, markdown: &str) -> Result<()> {
        self.rec.log_static("report/table", &rerun::TextDocument::from_markdown(markdown))?;
        Ok(())
    }

    /// A whole trajectory (`poses` at `times_s`) as a static line and as a moving point (its style static,
    /// its positions as a column).
    pub fn trajectory(&self, name: &str, times_s: &[f64], poses: &[XyzRpy]) -> Result<()> {
        let path: Vec<[f32; 3]> = poses.iter().map(|p| point(&Point3::from(p.position_m))).collect();
        self.rec.log_static(
            format!("world/trajectories/{name}"),
            &rerun::LineStrips3D::new([path.clone()]).with_radii([0.0004]).with_colors([colour(name)]),
        )?;
        let entity = format!("world/tool/{name}");
        self.rec.log_static(
            entity.as_str(),
            &rerun::Points3D::update_fields().with_radii([0.002]).with_colors([colour(name)]),
        )?;
        let columns = rerun::Points3D::update_fields().with_positions(path).columns_of_unit_batches()?;
        self.rec.send_columns(entity, [time_column(times_s)], columns)?;
        Ok(())
    }

    /// The position (mm) and rotation (deg) errors of `method` against the tracker, as time series.
    pub fn errors(
        &self,
        method: &str,
        times_s: &[f64],
        position_mm: &[f64],
        rotation_deg: &[f64],
    ) -> Result<()> {
        self.scalars(&format!("errors/position_mm/{method}"), method, colour(method), times_s, position_mm)?;
        self.scalars(&format!("errors/rotation_deg/{method}"), method, colour(method), times_s, rotation_deg)
    }

    /// Flushes and closes the file.
    pub fn finish(self) -> Result<()> {
        let Some(url) = &self.viewer else {
            return self.rec.flush_blocking().context("writing the rerun recording");
        };
        // With a viewer the file and the stream flush together: a viewer that went away (or stalls) does
        // not fail the run or hold it, but the file must be whole, so it is read back when either failed.
        if let Err(e) = self.rec.flush_with_timeout(std::time::Duration::from_secs(60)) {
            eprintln!("warning: the viewer at {url} did not take all of the recording ({e})");
            drop(self.rec);
            check_whole(&self.path)?;
        }
        Ok(())
    }
}

/// Reads the recording at `path` back to its end: an error when it is cut short or damaged.
fn check_whole(path: &Path) -> Result<()> {
    use rerun::external::re_log_encoding::DecoderApp;
    let file = std::fs::File::open(path).with_context(|| format!("reading back {}", path.display()))?;
    let messages = DecoderApp::decode_eager(std::io::BufReader::new(file))
        .with_context(|| format!("{} is not a whole recording", path.display()))?;
    for message in messages {
        message.map(drop).with_context(|| format!("{} is not a whole recording", path.display()))?;
    }
    Ok(())
}

fn encode_jpeg(image: &millpose_core::image::GrayImage) -> Result<Vec<u8>> {
    let mut out = Vec::new();
    let encoder = image::codecs::jpeg::JpegEncoder::new_with_quality(&mut out, 85);
    image::ImageEncoder::write_image(
        encoder,
        &image.data,
        image.width as u32,
        image.height as u32,
        image::ExtendedColorType::L8,
    )
    .context("encoding a frame for the recording")?;
    Ok(out)
}
