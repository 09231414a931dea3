//! `millpose target`: writes the paper's five-face camera target as a target.toml.

use std::path::PathBuf;

use anyhow::{Context, Result};
use millpose_core::target::five_face::FiveFaceConfig;

/// Write the paper's five-face camera target (40 DICT_4X4_100 markers) as a target.toml.
///
/// The target is generated from its parametric description: a 250 x 234 x 250 mm body with five marker
/// faces (the sixth mounts on the flange), on each face four markers in the face plane and four on wedges
/// tilted 60 degrees towards the face's edges. Corners are in mm in the target frame (origin at the centre
/// of the mounting plane, z away from the flange), in OpenCV's corner order.
///
/// Example: millpose target --out target.toml
#[derive(clap::Args, Debug)]
pub struct TargetArgs {
    /// Output file (stdout when absent).
    #[arg(long, value_name = "FILE")]
    out: Option<PathBuf>,

    /// Marker side, mm.
    #[arg(long, default_value_t = 40.0, value_name = "MM", allow_negative_numbers = true)]
    marker_mm: f64,

    /// Tilt of the wedge markers to their face, degrees.
    #[arg(long, default_value_t = 60.0, value_name = "DEG", allow_negative_numbers = true)]
    tilt_deg: f64,
}

pub fn run(args: &TargetArgs) -> Result<()> {
    if !(args.marker_mm > 0.0 && args.marker_mm <= 60.0) {
        anyhow::bail!("--marker-mm {} must be in (0, 60] to fit the 250 mm faces", args.marker_mm);
    }
    if !(args.tilt_deg > 0.0 && args.tilt_deg < 90.0) {
        anyhow::bail!("--tilt-deg {} must be in (0, 90)", args.tilt_deg);
    }
    let config =
        FiveFaceConfig { marker_mm: args.marker_mm, tilt_deg: args.tilt_deg, ..FiveFaceConfig::default() };
    let target = config.build();
    match &args.out {
        Some(path) => {
            target.save(path).with_context(|| format!("writing {}", path.display()))?;
            eprintln!("wrote {} ({} markers)", path.display(), target.markers.len());
        }
        None => crate::output::stdout(&target.to_toml())?,
    }
    Ok(())
}
