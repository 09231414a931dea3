//! The rerun recording of a scenario run: the cell in the fixed base frame (FB, metres, z up), on a time
//! line `time` of the sample time in seconds.
//!
//! Entities:
//! - `world/robot/link_<i>`: the KR240's links as capsules, moved by their transforms each logged sample;
//! - `world/target`: the camera target (marker outlines) at its true pose;
//! - `world/camera`: the fixed camera (true pose) with `world/camera/image`: its pinhole, the frames' images
//!   and the detected corners (`world/camera/image/corners`);
//! - `world/trajectories/<name>`: the tool's path, ground truth (`truth`), `lm` and each correction method
//!   (validated rows of the largest training split), as 3D lines;
//! - `world/tool/<name>`: the tool's current position from each of them;
//! - `errors/position_mm/<method>` and `errors/rotation_deg/<method>`: per-sample errors against the
//!   tracker, as time series.

use std::path::Path;

use anyhow::{Context, Result};
use nalgebra::{Isometry3, Point3, UnitQuaternion, Vector3};

use millpose_core::aruco::Detection;
use millpose_core::camera::Camera;
use millpose_core::pose::XyzRpy;
use millpose_core::sources::CameraFrame;
use millpose_core::target::Target;
use millpose_sim::robot::{Joints, RobotModel};

/// Colours of the trajectories, by name.
fn colour(name: &str) -> rerun::Color {
    match name {
        "truth" => rerun::Color::from_rgb(40, 40, 40),
        "lm" => rerun::Color::from_rgb(214, 39, 40),
        "ekf" => rerun::Color::from_rgb(148, 103, 189),
        "snfir-paper" => rerun::Color::from_rgb(255, 127, 14),
        "snfir" => rerun::Color::from_rgb(44, 160, 44),
        "lstm" => rerun::Color::from_rgb(31, 119, 180),
        _ => rerun::Color::from_rgb(140, 86, 75),
    }
}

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

fn point(p: &Point3<f64>) -> [f32; 3] {
    [p.x as f32, p.y as f32, p.z as f32]
}

/// A recording being written.
pub struct RunLog {
    rec: rerun::RecordingStream,
    robot: RobotModel,
    fb_from_base: Isometry3<f64>,
}

impl RunLog {
    /// Creates `path` and logs what does not move: the view's axes, the links' and target's shapes, the
    /// camera and its pinhole.
    pub fn create(
        path: &Path,
        robot: RobotModel,
        fb_from_base: Isometry3<f64>,
        target: &Target,
        camera: &Camera,
        fb_from_camera: &Isometry3<f64>,
    ) -> Result<Self> {
        let rec = rerun::RecordingStreamBuilder::new("millpose")
            .save(path)
            .with_context(|| format!("creating the rerun recording {}", path.display()))?;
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
        rec.log_static(
            "world/camera/image",
            &rerun::Pinhole::from_focal_length_and_resolution(
                [camera.fx as f32, camera.fy as f32],
                [camera.width as f32, camera.height as f32],
            )
            .with_principal_point([camera.cx as f32, camera.cy as f32])
            .with_image_plane_distance(0.3),
        )?;
        Ok(Self { rec, robot, fb_from_base })
    }

    fn at(&self, time_s: f64) {
        self.rec.set_duration_secs("time", time_s);
    }

    /// The robot's links and the target's true pose at `time_s`.
    pub fn robot(&self, time_s: f64, joints: &Joints, fb_from_target: &Isometry3<f64>) -> Result<()> {
        self.at(time_s);
        for (i, pose) in self.robot.link_poses(joints).iter().enumerate() {
            self.rec.log(format!("world/robot/link_{i}"), &transform(&(self.fb_from_base * pose)))?;
        }
        self.rec.log("world/target", &transform(fb_from_target))?;
        Ok(())
    }

    /// A camera frame (JPEG-encoded, quality 90: a tenth of a PNG's size for a noisy frame) and the corners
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

    /// A whole trajectory (`poses` at `times_s`) as a static line and as a moving point.
    pub fn trajectory(&self, name: &str, times_s: &[f64], poses: &[XyzRpy]) -> Result<()> {
        let path: Vec<[f32; 3]> = poses.iter().map(|p| point(&Point3::from(p.position_m))).collect();
        self.rec.log_static(
            format!("world/trajectories/{name}"),
            &rerun::LineStrips3D::new([path.clone()]).with_radii([0.0004]).with_colors([colour(name)]),
        )?;
        let entity = format!("world/tool/{name}");
        for (t, p) in times_s.iter().zip(&path) {
            self.at(*t);
            self.rec.log(
                entity.as_str(),
                &rerun::Points3D::new([*p]).with_radii([0.002]).with_colors([colour(name)]),
            )?;
        }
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
        let (pe, re) = (format!("errors/position_mm/{method}"), format!("errors/rotation_deg/{method}"));
        let style = rerun::SeriesLines::new().with_colors([colour(method)]).with_names([method]);
        self.rec.log_static(pe.as_str(), &style)?;
        self.rec.log_static(re.as_str(), &style)?;
        for ((t, p), r) in times_s.iter().zip(position_mm).zip(rotation_deg) {
            self.at(*t);
            self.rec.log(pe.as_str(), &rerun::Scalars::single(*p))?;
            self.rec.log(re.as_str(), &rerun::Scalars::single(*r))?;
        }
        Ok(())
    }

    /// Flushes and closes the file.
    pub fn finish(self) -> Result<()> {
        self.rec.flush_blocking().context("writing the rerun recording")?;
        Ok(())
    }
}

fn encode_jpeg(image: &millpose_core::image::GrayImage) -> Result<Vec<u8>> {
    let mut out = Vec::new();
    let encoder = image::codecs::jpeg::JpegEncoder::new_with_quality(&mut out, 90);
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
