//! The KUKA KR 240 R2900 ultra: its URDF, kinematics, dynamics, the rapier plant and its controller.

pub mod controller;
pub mod dynamics;
pub mod kinematics;
pub mod kr240;
pub mod model;
pub mod plant;

pub use kinematics::{IkConfig, IkFailure, Joints};
pub use model::RobotModel;

#[cfg(test)]
mod tests {
    use super::*;

    /// The committed URDF is exactly what the generator writes (regenerate with
    /// `cargo test -p millpose-sim -- --ignored write_urdf_asset`).
    #[test]
    fn urdf_asset_is_up_to_date() {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../assets/kr240_r2900_ultra.urdf");
        let committed = std::fs::read_to_string(&path).unwrap();
        assert_eq!(committed, kr240::urdf(), "{} is stale: regenerate it", path.display());
        let model = RobotModel::load(&path).unwrap();
        assert_eq!(model.joints.len(), 6);
        assert_eq!(model.links.len(), 7);
    }

    #[test]
    #[ignore = "writes the asset; run by hand after changing kr240.rs"]
    fn write_urdf_asset() {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../assets/kr240_r2900_ultra.urdf");
        std::fs::write(path, kr240::urdf()).unwrap();
    }

    #[test]
    fn bad_urdfs_say_what_is_wrong() {
        let good = kr240::urdf();
        for (from, to, needle) in [
            ("name=\"a3\"", "name=\"a9\"", "no joint named a3"),
            ("<mass value=\"191.53\"/>", "<mass value=\"0\"/>", "mass 0"),
            ("name=\"a2\" type=\"revolute\"", "name=\"a2\" type=\"prismatic\"", "not revolute"),
            ("<robot", "<rob", "not a readable URDF"),
        ] {
            assert!(good.contains(from), "{from}");
            let err = RobotModel::from_urdf(&good.replacen(from, to, 1)).unwrap_err().to_string();
            assert!(err.contains(needle), "{needle}: {err}");
        }
    }
}
