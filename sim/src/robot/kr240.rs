//! The KUKA KR 240 R2900 ultra as data, and the URDF millpose writes from it
//! (`assets/kr240_r2900_ultra.urdf`; a test checks that the file is what [`urdf`] writes).
//!
//! Kinematics (modified DH, Craig: `T = RotX(alpha) TransX(a) RotZ(theta) TransZ(d)`) from the facts file
//! `../shared/reference/kr240_r2900_ultra.md`. The joint angle is `theta = offset + sign * A` with KUKA's
//! axis angle `A`: the offsets `(0, 0, -90, 0, 0, 180)` and signs `(-1, 1, 1, 1, 1, 1)` are the ones that
//! satisfy the facts file's checks (all `A = 0`: arm stretched horizontally, wrist centre at (2900, 0, 634)
//! mm, flange at (3140, 0, 634) mm; KUKA home `A2 = -90, A3 = +90`: upper arm vertical, forearm forward;
//! positive A1 clockwise seen from above, so joint 1's axis points down).
//!
//! Masses and principal inertias are KUKA's R2900-2 figures (same payload class); centres of mass are
//! placed near the middle of each link, as the facts file suggests where no better figure is known.

use std::fmt::Write;

use nalgebra::{Rotation3, Vector3};

/// One row of the modified DH table, with the KUKA axis mapping.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DhRow {
    /// Twist `alpha_{i-1}`, degrees.
    pub alpha_deg: f64,
    /// Length `a_{i-1}`, mm.
    pub a_mm: f64,
    /// Offset `d_i`, mm.
    pub d_mm: f64,
    /// `theta_i` at `A_i = 0`, degrees.
    pub offset_deg: f64,
    /// `theta_i = offset + sign * A_i`.
    pub sign: f64,
}

/// The kinematic chain.
pub const DH: [DhRow; 6] = [
    DhRow { alpha_deg: 0.0, a_mm: 0.0, d_mm: 675.0, offset_deg: 0.0, sign: -1.0 },
    DhRow { alpha_deg: -90.0, a_mm: 350.0, d_mm: 0.0, offset_deg: 0.0, sign: 1.0 },
    DhRow { alpha_deg: 0.0, a_mm: 1350.0, d_mm: 0.0, offset_deg: -90.0, sign: 1.0 },
    DhRow { alpha_deg: -90.0, a_mm: -41.0, d_mm: 1200.0, offset_deg: 0.0, sign: 1.0 },
    DhRow { alpha_deg: 90.0, a_mm: 0.0, d_mm: 0.0, offset_deg: 0.0, sign: 1.0 },
    DhRow { alpha_deg: -90.0, a_mm: 0.0, d_mm: 240.0, offset_deg: 180.0, sign: 1.0 },
];

/// Joint limits, degrees (A3's lower limit from the R2900-2).
pub const LIMITS_DEG: [(f64, f64); 6] =
    [(-185.0, 185.0), (-140.0, -5.0), (-120.0, 155.0), (-350.0, 350.0), (-122.5, 122.5), (-350.0, 350.0)];
/// Maximum joint speeds, degrees per second.
pub const MAX_SPEED_DEG_S: [f64; 6] = [105.0, 101.0, 107.0, 136.0, 129.0, 206.0];
/// Maximum joint torques, N m (R2900-2).
pub const EFFORT_NM: [f64; 6] = [7290.0, 9240.0, 7295.0, 2324.0, 2326.0, 1493.0];
/// Joint stiffness, N m / rad (KR240/KR270 class, COROUSSO project).
pub const STIFFNESS_NM_PER_RAD: [f64; 6] = [3.8e6, 6.6e6, 3.9e6, 5.6e5, 6.6e5, 4.7e5];
/// Masses of base, links 1-6, kg.
pub const MASSES_KG: [f64; 7] = [225.96, 367.37, 250.56, 191.53, 47.94, 23.69, 12.25];
/// Principal inertias (Ixx, Iyy, Izz) of base and links 1-6 about their centres of mass, kg m^2.
pub const INERTIAS_KG_M2: [[f64; 3]; 7] = [
    [12.83, 9.01, 14.30],
    [31.79, 13.33, 34.18],
    [6.11, 82.75, 83.26],
    [3.51, 21.24, 22.26],
    [0.201, 1.616, 1.640],
    [0.343, 0.197, 0.348],
    [0.0369, 0.0370, 0.0483],
];
/// Centres of mass in each link's frame, mm (estimates: about the middle of each link).
pub const COM_MM: [[f64; 3]; 7] = [
    [0.0, 0.0, 250.0],    // base: the pedestal below joint 1
    [150.0, 0.0, -250.0], // carousel: between the floor plate and the shoulder, leaning forward
    [675.0, 0.0, 0.0],    // upper arm: half way to the elbow
    [-20.0, 300.0, 0.0],  // elbow housing with the wrist motors
    [0.0, 0.0, -450.0],   // forearm tube, behind the wrist centre
    [0.0, 0.0, 0.0],      // wrist
    [0.0, 0.0, -30.0],    // flange
];

/// Primitive visual and collision shapes per link: `(kind, size in m, centre in m)`, boxes by their full
/// extents, cylinders by radius and length along the link's z.
const SHAPES: [(&str, [f64; 3], [f64; 3]); 7] = [
    ("cylinder", [0.45, 0.45, 0.0], [0.0, 0.0, 0.225]),
    ("box", [0.9, 0.7, 0.45], [0.15, 0.0, -0.2]),
    ("box", [1.55, 0.32, 0.36], [0.675, 0.0, 0.0]),
    ("box", [0.45, 0.5, 0.4], [-0.02, 0.1, 0.0]),
    ("cylinder", [0.13, 1.0, 0.0], [0.0, 0.0, -0.5]),
    ("box", [0.22, 0.22, 0.26], [0.0, 0.0, 0.0]),
    ("cylinder", [0.08, 0.05, 0.0], [0.0, 0.0, -0.025]),
];

/// The joint origin of joint `i` (0-based) in its parent link's frame: position (m) and rotation,
/// `RotX(alpha) TransX(a) TransZ(d) RotZ(offset)`; the joint then turns about `sign * z`.
pub fn joint_origin(i: usize) -> (Vector3<f64>, Rotation3<f64>) {
    let row = DH[i];
    let alpha = row.alpha_deg.to_radians();
    let position = Vector3::new(row.a_mm, -row.d_mm * alpha.sin(), row.d_mm * alpha.cos()) / 1000.0;
    let rotation = Rotation3::from_axis_angle(&Vector3::x_axis(), alpha)
        * Rotation3::from_axis_angle(&Vector3::z_axis(), row.offset_deg.to_radians());
    (position, rotation)
}

/// Numbers for the URDF: shortest text that reads back to the same f64, with tiny rounding noise
/// (`6.1e-17` for what is 0) cleaned to 0.
fn num(v: f64) -> String {
    let v = if v.abs() < 1e-12 { 0.0 } else { v };
    format!("{v}")
}

fn triple(v: [f64; 3]) -> String {
    v.map(num).join(" ")
}

/// The URDF text.
pub fn urdf() -> String {
    let mut s = String::new();
    s.push_str("<?xml version=\"1.0\"?>\n");
    s.push_str(
        "<!-- KUKA KR 240 R2900 ultra, written by millpose (sim::robot::kr240::urdf) from the facts file:\n     \
         modified DH kinematics, KUKA's R2900-2 masses and inertias, primitive shapes. Joint angles are\n     \
         KUKA's A1..A6 in radians; all zero is the arm stretched horizontally. Do not edit: regenerate. -->\n",
    );
    s.push_str("<robot name=\"kr240_r2900_ultra\">\n");
    let link_names = ["base_link", "link_1", "link_2", "link_3", "link_4", "link_5", "link_6"];
    for (k, name) in link_names.iter().enumerate() {
        let (kind, size, centre) = SHAPES[k];
        let geometry = if kind == "box" {
            format!("<box size=\"{}\"/>", triple(size))
        } else {
            format!("<cylinder radius=\"{}\" length=\"{}\"/>", num(size[0]), num(size[1]))
        };
        let [ixx, iyy, izz] = INERTIAS_KG_M2[k];
        let com = COM_MM[k].map(|v| v / 1000.0);
        let _ = write!(
            s,
            "  <link name=\"{name}\">\n    <inertial>\n      <origin xyz=\"{}\" rpy=\"0 0 0\"/>\n      \
             <mass value=\"{}\"/>\n      <inertia ixx=\"{}\" ixy=\"0\" ixz=\"0\" iyy=\"{}\" iyz=\"0\" izz=\"{}\"/>\n    \
             </inertial>\n    <visual>\n      <origin xyz=\"{}\" rpy=\"0 0 0\"/>\n      <geometry>{geometry}</geometry>\n    \
             </visual>\n    <collision>\n      <origin xyz=\"{}\" rpy=\"0 0 0\"/>\n      <geometry>{geometry}</geometry>\n    \
             </collision>\n  </link>\n",
            triple(com),
            num(MASSES_KG[k]),
            num(ixx),
            num(iyy),
            num(izz),
            triple(centre),
            triple(centre),
        );
    }
    s.push_str("  <link name=\"flange\"/>\n");
    for i in 0..6 {
        let (position, rotation) = joint_origin(i);
        let (roll, pitch, yaw) = rotation.euler_angles();
        let (lower, upper) = LIMITS_DEG[i];
        let _ = write!(
            s,
            "  <joint name=\"a{}\" type=\"revolute\">\n    <parent link=\"{}\"/>\n    <child link=\"{}\"/>\n    \
             <origin xyz=\"{}\" rpy=\"{}\"/>\n    <axis xyz=\"0 0 {}\"/>\n    \
             <limit lower=\"{}\" upper=\"{}\" effort=\"{}\" velocity=\"{}\"/>\n  </joint>\n",
            i + 1,
            link_names[i],
            link_names[i + 1],
            triple(position.into()),
            triple([roll, pitch, yaw]),
            num(DH[i].sign),
            num(lower.to_radians()),
            num(upper.to_radians()),
            num(EFFORT_NM[i]),
            num(MAX_SPEED_DEG_S[i].to_radians()),
        );
    }
    s.push_str(
        "  <joint name=\"flange_fixed\" type=\"fixed\">\n    <parent link=\"link_6\"/>\n    <child link=\"flange\"/>\n    \
         <origin xyz=\"0 0 0\" rpy=\"0 0 0\"/>\n  </joint>\n",
    );
    s.push_str("</robot>\n");
    s
}
