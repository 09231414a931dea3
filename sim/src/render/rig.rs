//! The fixed camera of the cell: where it is, what it sees of the target on the moving end effector, and the
//! frames it delivers (timestamps, drops, exposure with motion blur, sensor defects) together with their
//! exact truth (every visible marker's projected corners and the target's pose).

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use rand::RngExt;
use rand::rngs::ChaCha8Rng;

use millpose_core::camera::Camera;
use millpose_core::io::truth::MarkerTruth;
use millpose_core::random::{FrameStream, Stream, standard_normal};
use millpose_core::target::Target;

use super::geometry::{Background, BodyConfig, Cylinder, SceneGeometry};
use super::gpu::{FrameScene, RenderSettings, Renderer};
use super::sensor::{Sensor, SensorConfig, SensorImage};
use crate::cell::{Cell, FlangeCylinder};
use crate::machining::MachiningSample;
use crate::{Error, Result};

/// The camera's pose in the cell from a viewing direction: `distance_m` from `look_at` along `direction`
/// (from the target towards the camera, FB), image rows running down along FB's -z as far as possible.
pub fn look_at(look_at: &Point3<f64>, direction: &Vector3<f64>, distance_m: f64) -> Result<Isometry3<f64>> {
    let back = direction
        .try_normalize(1e-12)
        .ok_or_else(|| Error::config("camera.direction", "the direction is zero"))?;
    if !(distance_m.is_finite() && distance_m > 0.0) {
        return Err(Error::config("camera.distance_mm", format!("{} m must be positive", distance_m)));
    }
    let eye = look_at + back * distance_m;
    let z = -back; // optical axis towards the target
    let down = -Vector3::z();
    let x = down.cross(&z);
    let x = if x.norm() < 1e-6 { Vector3::x() } else { x.normalize() };
    let y = z.cross(&x);
    let rotation =
        UnitQuaternion::from_rotation_matrix(&nalgebra::Rotation3::from_basis_unchecked(&[x, y, z]));
    Ok(Isometry3::from_parts(Translation3::from(eye.coords), rotation))
}

/// Pose at `time_s` between the samples (linear in translation, spherical in rotation), clamped to the
/// run's span.
pub fn pose_at(
    samples: &[MachiningSample],
    time_s: f64,
    pose: impl Fn(&MachiningSample) -> Isometry3<f64>,
) -> Option<Isometry3<f64>> {
    let first = samples.first()?;
    let last = samples.last()?;
    if time_s <= first.time_secs {
        return Some(pose(first));
    }
    if time_s >= last.time_secs {
        return Some(pose(last));
    }
    let i = samples.partition_point(|s| s.time_secs <= time_s);
    let (a, b) = (&samples[i - 1], &samples[i]);
    let t = (time_s - a.time_secs) / (b.time_secs - a.time_secs);
    let (pa, pb) = (pose(a), pose(b));
    let translation = pa.translation.vector.lerp(&pb.translation.vector, t);
    let rotation = pa.rotation.slerp(&pb.rotation, t);
    Some(Isometry3::from_parts(Translation3::from(translation), rotation))
}

/// A delivered frame.
#[derive(Clone, Debug)]
pub struct CapturedFrame {
    /// Frame number of the camera's clock (dropped frames leave gaps).
    pub index: usize,
    /// Timestamp: the middle of the exposure, s (with trigger jitter).
    pub time_s: f64,
    /// The image.
    pub image: SensorImage,
    /// The target's pose at mid-exposure.
    pub camera_from_target: Isometry3<f64>,
    /// The visible markers.
    pub markers: Vec<MarkerTruth>,
}

/// The fixed camera: its model and pose in the cell, the renderer and the sensor.
#[derive(Debug)]
pub struct CameraRig {
    /// The calibrated camera (what the renderer projects with).
    pub camera: Camera,
    /// The camera's pose in FB.
    pub fb_from_camera: Isometry3<f64>,
    /// The target.
    pub target: Target,
    renderer: Renderer,
    sensor: Sensor,
    face_gain: Vec<f64>,
    seed: u64,
    radiance: Vec<f32>,
}

/// How the rig is set up, beyond the camera and target.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RigConfig {
    /// Renderer settings.
    pub render: RenderSettings,
    /// Sensor and clock.
    pub sensor: SensorConfig,
    /// The printed body.
    pub body: BodyConfig,
    /// Relative spread (standard deviation) of the faces' lighting, drawn once per rig from the seed.
    pub face_gain_spread: f64,
    /// The background behind the cell.
    pub background: Background,
    /// Seed of every random draw (lighting, noise, clock).
    pub seed: u64,
}

impl FlangeCylinder {
    /// The shape as a scene cylinder in the frame that `frame_from_flange` maps the flange's into.
    pub fn cylinder(&self, frame_from_flange: &Isometry3<f64>) -> Cylinder {
        let c = Cylinder {
            base: Point3::from(self.start_m),
            axis: self.axis,
            length_m: self.length_m,
            radius_m: self.radius_m,
            albedo: self.albedo,
        };
        c.transformed(frame_from_flange)
    }
}

impl CameraRig {
    /// The rig for `camera` at `fb_from_camera`, seeing `target` with the end effector of `cell`.
    pub fn new(
        camera: &Camera,
        fb_from_camera: Isometry3<f64>,
        target: &Target,
        cell: &Cell,
        config: &RigConfig,
    ) -> Result<Self> {
        Self::as_built(camera, fb_from_camera, target, target, cell, config)
    }

    /// The rig seeing `target`, built from `design` face by face (each face moved rigidly, its print
    /// outline that of the design: [`SceneGeometry::from_built`]).
    pub fn as_built(
        camera: &Camera,
        fb_from_camera: Isometry3<f64>,
        design: &Target,
        target: &Target,
        cell: &Cell,
        config: &RigConfig,
    ) -> Result<Self> {
        let mut scene = SceneGeometry::from_built(design, target, &config.body)?;
        scene.background = config.background;
        let target_from_flange = cell.flange_from_target.inverse();
        scene.cylinders.extend(cell.flange_shapes.iter().map(|s| s.cylinder(&target_from_flange)));
        if !(config.face_gain_spread.is_finite() && (0.0..0.5).contains(&config.face_gain_spread)) {
            return Err(Error::config(
                "render.face_gain_spread",
                format!("{} is outside [0, 0.5)", config.face_gain_spread),
            ));
        }
        let mut rng = Stream::Lights.rng(config.seed);
        let face_gain = scene
            .faces
            .iter()
            .map(|_| (1.0 + config.face_gain_spread * standard_normal(&mut rng)).max(0.05))
            .collect();
        let renderer = Renderer::new(camera, &scene, &config.render)?;
        let sensor = Sensor::new(camera, &config.sensor)?;
        Ok(Self {
            camera: *camera,
            fb_from_camera,
            target: target.clone(),
            renderer,
            sensor,
            face_gain,
            seed: config.seed,
            radiance: Vec::new(),
        })
    }

    /// The renderer's adapter.
    pub fn adapter(&self) -> &str {
        self.renderer.adapter()
    }

    /// The sensor's configuration.
    pub fn sensor(&self) -> &SensorConfig {
        self.sensor.config()
    }

    /// The scene in the target frame.
    pub fn scene(&self) -> &SceneGeometry {
        self.renderer.scene()
    }

    /// The frame clock: timestamp of frame `index` (starting at `t0_s`) and whether it is delivered.
    pub fn clock(&self, index: usize, t0_s: f64) -> (f64, bool) {
        let c = self.sensor.config();
        let mut rng = self.frame_rng(index, FrameStream::Clock);
        let jitter = c.timestamp_jitter_s * standard_normal(&mut rng);
        let dropped = c.drop_rate > 0.0 && rng.random::<f64>() < c.drop_rate;
        (t0_s + index as f64 / c.frame_rate_hz + jitter, !dropped)
    }

    /// Each frame and purpose has its own generator, so frames do not depend on which others were made.
    fn frame_rng(&self, index: usize, stream: FrameStream) -> ChaCha8Rng {
        stream.rng(self.seed, index)
    }

    /// Renders frame `index` at `time_s` (mid-exposure) from the run's target poses; `noise` false gives a
    /// noise-free image (the optics still apply).
    pub fn capture(
        &mut self,
        samples: &[MachiningSample],
        index: usize,
        time_s: f64,
        noise: bool,
    ) -> Result<CapturedFrame> {
        let camera_from_fb = self.fb_from_camera.inverse();
        let times = self.sensor.config().exposure_times(time_s);
        let mut poses = Vec::with_capacity(times.len());
        for &t in &times {
            let fb_from_target = pose_at(samples, t, |s| s.fb_from_target)
                .ok_or_else(|| Error::config("run", "the machining run has no samples"))?;
            poses.push(camera_from_fb * fb_from_target);
        }
        let mid = pose_at(samples, time_s, |s| s.fb_from_target)
            .map(|p| camera_from_fb * p)
            .ok_or_else(|| Error::config("run", "the machining run has no samples"))?;
        self.capture_poses(index, time_s, &poses, &mid, noise)
    }

    /// Renders frame `index` of the target held at `camera_from_target` (no motion during the exposure).
    pub fn capture_still(
        &mut self,
        index: usize,
        time_s: f64,
        camera_from_target: &Isometry3<f64>,
        noise: bool,
    ) -> Result<CapturedFrame> {
        self.capture_poses(index, time_s, std::slice::from_ref(camera_from_target), camera_from_target, noise)
    }

    fn capture_poses(
        &mut self,
        index: usize,
        time_s: f64,
        poses: &[Isometry3<f64>],
        mid: &Isometry3<f64>,
        noise: bool,
    ) -> Result<CapturedFrame> {
        self.renderer.render(
            &FrameScene { camera_from_target: poses, face_gain: &self.face_gain },
            &mut self.radiance,
        )?;
        let mut rng = self.frame_rng(index, FrameStream::Sensor);
        let distance = (mid * self.scene().bounding_sphere().0).coords.norm();
        let region =
            self.renderer.last_region().map(|r| (r.x0 as usize, r.y0 as usize, r.x1 as usize, r.y1 as usize));
        let image = self.sensor.expose_in_region(
            &self.radiance,
            self.renderer.background(),
            region,
            distance,
            noise,
            &mut rng,
        )?;
        let markers = self.truth(mid);
        Ok(CapturedFrame { index, time_s, image, camera_from_target: *mid, markers })
    }

    /// The markers seen from `camera_from_target`: facing the camera, the centre in sight, all corners
    /// inside the image.
    pub fn truth(&self, camera_from_target: &Isometry3<f64>) -> Vec<MarkerTruth> {
        let camera_in_target = camera_from_target.inverse() * Point3::origin();
        let scene = self.scene();
        let (w, h) = (f64::from(self.camera.width), f64::from(self.camera.height));
        let mut out = Vec::new();
        for (i, m) in self.target.markers.iter().enumerate() {
            let Some(whole) = scene.marker_visibility(&self.target, i, &camera_in_target) else {
                continue;
            };
            let mut corners = [[0.0; 2]; 4];
            let mut inside = true;
            for (k, c) in m.corners_m.iter().enumerate() {
                match self.camera.project(&(camera_from_target * c)) {
                    Some(p) if p.x >= 0.0 && p.y >= 0.0 && p.x <= w - 1.0 && p.y <= h - 1.0 => {
                        corners[k] = [p.x, p.y]
                    }
                    _ => inside = false,
                }
            }
            if !inside {
                continue;
            }
            let to_camera = (camera_in_target - m.centre()).normalize();
            let view_angle_deg = m.normal().dot(&to_camera).clamp(-1.0, 1.0).acos().to_degrees();
            let side_px = (0..4)
                .map(|k| {
                    let (a, b) = (corners[k], corners[(k + 1) % 4]);
                    (a[0] - b[0]).hypot(a[1] - b[1])
                })
                .fold(f64::INFINITY, f64::min);
            let clear = whole && scene.marker_clear(&self.target, i, &camera_in_target);
            out.push(MarkerTruth {
                id: m.id,
                corners_px: corners,
                view_angle_deg,
                side_px,
                occluded: !whole,
                clear,
            });
        }
        out
    }
}
