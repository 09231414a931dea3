//! The robot as the simulator uses it: a serial chain of six revolute joints read from a URDF (urdf-rs),
//! in f64 and nalgebra types. Frames: link 0 is `base_link` (the floor plate), link i is the child of joint
//! `a{i}`; `base_from_link_i = prod_k origin_k * Rot(axis_k, q_k)`.

use std::path::Path;

use nalgebra::{Isometry3, Matrix3, Translation3, Unit, UnitQuaternion, Vector3};

use crate::error::{Error, Result};

/// One revolute joint.
#[derive(Clone, Debug, PartialEq)]
pub struct Joint {
    /// Name in the URDF (`a1` .. `a6`).
    pub name: String,
    /// Pose of the joint frame in the parent link's frame (the child's frame at q = 0).
    pub origin: Isometry3<f64>,
    /// Rotation axis in the joint frame (unit).
    pub axis: Unit<Vector3<f64>>,
    /// Lower limit, rad.
    pub lower_rad: f64,
    /// Upper limit, rad.
    pub upper_rad: f64,
    /// Speed limit, rad/s.
    pub max_speed_rad_s: f64,
    /// Torque limit, N m.
    pub effort_nm: f64,
}

/// Mass properties of a link, in its frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Inertial {
    /// Mass, kg.
    pub mass_kg: f64,
    /// Centre of mass, m.
    pub com_m: Vector3<f64>,
    /// Inertia tensor about the centre of mass, link frame axes, kg m^2.
    pub inertia: Matrix3<f64>,
}

/// A primitive shape of a link, for drawing and collisions.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum ShapeKind {
    /// A box with full extents (m).
    Cuboid([f64; 3]),
    /// A cylinder along z: radius, length (m).
    Cylinder(f64, f64),
    /// A sphere: radius (m).
    Sphere(f64),
}

/// A shape placed in its link's frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Shape {
    /// The shape.
    pub kind: ShapeKind,
    /// Its pose in the link frame.
    pub origin: Isometry3<f64>,
}

/// A link.
#[derive(Clone, Debug, PartialEq)]
pub struct Link {
    /// Name in the URDF.
    pub name: String,
    /// Mass properties.
    pub inertial: Inertial,
    /// Visual shapes.
    pub shapes: Vec<Shape>,
}

/// The serial robot.
#[derive(Clone, Debug, PartialEq)]
pub struct RobotModel {
    /// Name.
    pub name: String,
    /// `base_link` and the six moving links.
    pub links: Vec<Link>,
    /// The six joints, base to flange.
    pub joints: Vec<Joint>,
    /// The flange's pose in the last link's frame.
    pub link6_from_flange: Isometry3<f64>,
}

fn pose(p: &urdf_rs::Pose) -> Isometry3<f64> {
    let [x, y, z] = p.xyz.0;
    let [r, pi, ya] = p.rpy.0;
    Isometry3::from_parts(Translation3::new(x, y, z), UnitQuaternion::from_euler_angles(r, pi, ya))
}

impl RobotModel {
    /// Reads a URDF file.
    pub fn load(path: &Path) -> Result<Self> {
        let text = millpose_core::limits::read_text_capped(path, millpose_core::limits::MAX_TEXT_FILE_BYTES)?;
        Self::from_urdf(&text).map_err(|e| match e {
            Error::BadRobot { reason, .. } => Error::BadRobot { path: Some(path.to_path_buf()), reason },
            other => other,
        })
    }

    /// Parses URDF text: a chain `base_link -a1-> ... -a6-> link_6` of revolute joints, then an optional
    /// fixed joint to `flange`.
    pub fn from_urdf(text: &str) -> Result<Self> {
        let bad = |reason: String| Error::BadRobot { path: None, reason };
        let robot = urdf_rs::read_from_string(text).map_err(|e| bad(format!("not a readable URDF: {e}")))?;
        let find_link = |name: &str| robot.links.iter().find(|l| l.name == name);
        let base = find_link("base_link").ok_or_else(|| bad("no link named base_link".to_string()))?;
        let mut links = vec![link(base).map_err(bad)?];
        let mut joints = Vec::with_capacity(6);
        let mut parent = base.name.clone();
        for i in 1..=6 {
            let name = format!("a{i}");
            let joint = robot
                .joints
                .iter()
                .find(|j| j.name == name)
                .ok_or_else(|| bad(format!("no joint named {name} (the chain needs a1 .. a6)")))?;
            if !matches!(joint.joint_type, urdf_rs::JointType::Revolute) {
                return Err(bad(format!("joint {name} is {:?}, not revolute", joint.joint_type)));
            }
            if joint.parent.link != parent {
                return Err(bad(format!("joint {name} hangs from {}, expected {parent}", joint.parent.link)));
            }
            let axis = Vector3::from(joint.axis.xyz.0);
            let axis =
                Unit::try_new(axis, 1e-9).ok_or_else(|| bad(format!("joint {name} has a zero axis")))?;
            let origin = pose(&joint.origin);
            let limit = &joint.limit;
            let values = [limit.lower, limit.upper, limit.velocity, limit.effort];
            if origin.translation.vector.iter().chain(values.iter()).any(|v| !v.is_finite()) {
                return Err(bad(format!("joint {name} has a non-finite origin or limit")));
            }
            if !(limit.lower < limit.upper && limit.velocity > 0.0 && limit.effort > 0.0) {
                return Err(bad(format!(
                    "joint {name}: limits [{}, {}], velocity {}, effort {} are not usable",
                    limit.lower, limit.upper, limit.velocity, limit.effort
                )));
            }
            joints.push(Joint {
                name: name.clone(),
                origin,
                axis,
                lower_rad: limit.lower,
                upper_rad: limit.upper,
                max_speed_rad_s: limit.velocity,
                effort_nm: limit.effort,
            });
            let child = find_link(&joint.child.link)
                .ok_or_else(|| bad(format!("joint {name}'s child link {} is missing", joint.child.link)))?;
            links.push(link(child).map_err(bad)?);
            parent = child.name.clone();
        }
        let link6_from_flange = robot
            .joints
            .iter()
            .find(|j| j.parent.link == parent && matches!(j.joint_type, urdf_rs::JointType::Fixed))
            .map_or_else(Isometry3::identity, |j| pose(&j.origin));
        Ok(Self { name: robot.name, links, joints, link6_from_flange })
    }
}

fn link(l: &urdf_rs::Link) -> std::result::Result<Link, String> {
    let i = &l.inertial;
    let inertia = Matrix3::new(
        i.inertia.ixx,
        i.inertia.ixy,
        i.inertia.ixz,
        i.inertia.ixy,
        i.inertia.iyy,
        i.inertia.iyz,
        i.inertia.ixz,
        i.inertia.iyz,
        i.inertia.izz,
    );
    let origin = pose(&i.origin);
    if !(i.mass.value > 0.0 && i.mass.value.is_finite()) {
        return Err(format!(
            "link {} has mass {} (a dynamic link needs a positive mass)",
            l.name, i.mass.value
        ));
    }
    if inertia.iter().any(|v| !v.is_finite()) || inertia.symmetric_eigenvalues().min() <= 0.0 {
        return Err(format!("link {}'s inertia is not positive definite", l.name));
    }
    // Rotate the inertia into the link frame (URDF allows a rotated inertial frame).
    let r = origin.rotation.to_rotation_matrix();
    let inertial = Inertial {
        mass_kg: i.mass.value,
        com_m: origin.translation.vector,
        inertia: r * inertia * r.transpose(),
    };
    let shapes = l
        .visual
        .iter()
        .filter_map(|v| {
            let kind = match &v.geometry {
                urdf_rs::Geometry::Box { size } => ShapeKind::Cuboid(size.0),
                urdf_rs::Geometry::Cylinder { radius, length } => ShapeKind::Cylinder(*radius, *length),
                urdf_rs::Geometry::Sphere { radius } => ShapeKind::Sphere(*radius),
                _ => return None,
            };
            Some(Shape { kind, origin: pose(&v.origin) })
        })
        .collect();
    Ok(Link { name: l.name.clone(), inertial, shapes })
}
