//! Source URIs: one syntax for every command's `--camera`, `--robot` and `--tracker`.
//!
//! | scheme | camera | robot | tracker | what |
//! |---|---|---|---|---|
//! | `folder:DIR` | yes | | | PNG/TIFF frames with `frames.csv` ([`super::folder`]) |
//! | `mat:PATH` | | yes | | the dataset's torques at 10 Hz ([`super::dataset_torques`]) |
//! | `csv:FILE` | | | yes | tracker measurements ([`super::tracker_csv`]) |
//! | `mcap:FILE` | yes | yes | yes | a recording of `millpose record` |
//! | `twin:SCENARIO.toml` | yes | yes | yes | the simulated cell, in process |

use std::path::PathBuf;

use crate::{Error, Result};

/// What a source delivers.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Role {
    /// Camera frames.
    Camera,
    /// Robot states (joint torques and angles).
    Robot,
    /// Tracker measurements.
    Tracker,
}

impl Role {
    /// The name on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Self::Camera => "camera",
            Self::Robot => "robot",
            Self::Tracker => "tracker",
        }
    }

    /// The schemes that can deliver this role.
    pub fn schemes(self) -> &'static [Scheme] {
        match self {
            Self::Camera => &[Scheme::Folder, Scheme::Mcap, Scheme::Twin],
            Self::Robot => &[Scheme::Mat, Scheme::Mcap, Scheme::Twin],
            Self::Tracker => &[Scheme::Csv, Scheme::Mcap, Scheme::Twin],
        }
    }
}

/// A URI scheme.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Scheme {
    /// A folder of frames.
    Folder,
    /// The dataset's torque file.
    Mat,
    /// A CSV file of tracker measurements.
    Csv,
    /// A recording.
    Mcap,
    /// The twin.
    Twin,
}

impl Scheme {
    /// Every scheme.
    pub const ALL: [Self; 5] = [Self::Folder, Self::Mat, Self::Csv, Self::Mcap, Self::Twin];

    /// The scheme's name, before the colon.
    pub fn name(self) -> &'static str {
        match self {
            Self::Folder => "folder",
            Self::Mat => "mat",
            Self::Csv => "csv",
            Self::Mcap => "mcap",
            Self::Twin => "twin",
        }
    }
}

/// A parsed source URI: a scheme and a path.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct SourceUri {
    /// The scheme.
    pub scheme: Scheme,
    /// The path after the colon.
    pub path: PathBuf,
    /// The URI as written (for messages).
    pub text: String,
}

impl SourceUri {
    /// Parses `text` as the source of `role`: an unknown scheme, a scheme that cannot deliver the role or
    /// an empty path is an error that lists what would do.
    pub fn parse(text: &str, role: Role) -> Result<Self> {
        let allowed =
            || role.schemes().iter().map(|s| format!("{}:", s.name())).collect::<Vec<_>>().join(", ");
        let bad = |reason: String| Error::source(format!("--{} {text}", role.name()), reason);
        let Some((scheme, path)) = text.split_once(':') else {
            return Err(bad(format!(
                "not a source URI (SCHEME:PATH); a {} source is one of {}",
                role.name(),
                allowed()
            )));
        };
        let Some(scheme) = Scheme::ALL.into_iter().find(|s| s.name() == scheme) else {
            return Err(bad(format!(
                "unknown scheme {}; a {} source is one of {}",
                crate::limits::shown(scheme),
                role.name(),
                allowed()
            )));
        };
        if !role.schemes().contains(&scheme) {
            return Err(bad(format!(
                "a {}: source cannot deliver {} data; use one of {}",
                scheme.name(),
                role.name(),
                allowed()
            )));
        }
        if path.is_empty() {
            return Err(bad("no path after the scheme".to_string()));
        }
        Ok(Self { scheme, path: PathBuf::from(path), text: text.to_string() })
    }
}

impl std::fmt::Display for SourceUri {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.text)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_each_scheme_for_its_roles_and_refuses_the_rest() {
        let uri = SourceUri::parse("folder:/data/frames", Role::Camera).unwrap();
        assert_eq!((uri.scheme, uri.path), (Scheme::Folder, PathBuf::from("/data/frames")));
        assert_eq!(SourceUri::parse("mcap:r.mcap", Role::Tracker).unwrap().scheme, Scheme::Mcap);
        assert_eq!(SourceUri::parse("twin:s.toml", Role::Robot).unwrap().scheme, Scheme::Twin);
        let e = SourceUri::parse("csv:t.csv", Role::Camera).unwrap_err().to_string();
        assert!(e.contains("--camera csv:t.csv") && e.contains("folder:, mcap:, twin:"), "{e}");
        let e = SourceUri::parse("rtsp://cam", Role::Camera).unwrap_err().to_string();
        assert!(e.contains("unknown scheme `rtsp`"), "{e}");
        let e = SourceUri::parse("frames", Role::Camera).unwrap_err().to_string();
        assert!(e.contains("not a source URI"), "{e}");
        assert!(SourceUri::parse("mat:", Role::Robot).unwrap_err().to_string().contains("no path"));
    }
}
