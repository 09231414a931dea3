//! Source URIs: one syntax for every command's `--camera`, `--robot` and `--tracker`.
//!
//! | scheme | camera | robot | tracker | what |
//! |---|---|---|---|---|
//! | `folder:DIR` | yes | | | PNG/TIFF frames with `frames.csv` ([`super::folder`]) |
//! | `mat:PATH` | | yes | | the dataset's torques at 10 Hz ([`super::dataset_torques`]) |
//! | `csv:FILE` | | | yes | tracker measurements ([`super::tracker_csv`]) |
//! | `mcap:FILE` | yes | yes | yes | a recording of `millpose record` |
//! | `twin:SCENARIO.toml` | yes | yes | yes | the simulated cell, in process |
//! | `rsi:BIND:PORT` | | yes | | KUKA RSI: the controller's telegrams, answered ([`crate::wire::rsi_link`]) |
//! | `kvp:HOST[:PORT]` | | yes | | KukaVarProxy reads ([`crate::wire::kvp_link`]) |
//! | `tcp:HOST:PORT` | | | yes | tracker rows from a bridge ([`crate::wire::tracker_tcp`]) |
//! | `genicam:NAME` | yes | | | a GenICam camera through libaravis (the `genicam` feature) |
//!
//! Options follow a `?`, `&`-separated: `folder:DIR?follow&idle_s=5`, `rsi:0.0.0.0:49152?torque=GearTorque`.
//! Each scheme takes its own ([`Scheme::options`]); another is an error that lists them.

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
            Self::Camera => &[Scheme::Folder, Scheme::Mcap, Scheme::Twin, Scheme::Genicam],
            Self::Robot => &[Scheme::Mat, Scheme::Mcap, Scheme::Twin, Scheme::Rsi, Scheme::Kvp],
            Self::Tracker => &[Scheme::Csv, Scheme::Mcap, Scheme::Twin, Scheme::Tcp],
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
    /// KUKA RSI (UDP): the address to listen on.
    Rsi,
    /// KukaVarProxy (TCP): the proxy's address.
    Kvp,
    /// A tracker bridge (TCP): its address.
    Tcp,
    /// A GenICam camera through libaravis: its device id.
    Genicam,
}

impl Scheme {
    /// Every scheme.
    pub const ALL: [Self; 9] = [
        Self::Folder,
        Self::Mat,
        Self::Csv,
        Self::Mcap,
        Self::Twin,
        Self::Rsi,
        Self::Kvp,
        Self::Tcp,
        Self::Genicam,
    ];

    /// The scheme's name, before the colon.
    pub fn name(self) -> &'static str {
        match self {
            Self::Folder => "folder",
            Self::Mat => "mat",
            Self::Csv => "csv",
            Self::Mcap => "mcap",
            Self::Twin => "twin",
            Self::Rsi => "rsi",
            Self::Kvp => "kvp",
            Self::Tcp => "tcp",
            Self::Genicam => "genicam",
        }
    }

    /// The options the scheme takes after `?` (each `name=value`, or a bare flag).
    pub fn options(self) -> &'static [&'static str] {
        match self {
            Self::Folder => &["follow", "idle_s", "wait_s"],
            Self::Rsi => &["torque", "axes", "sensor_type", "cycle_ms", "first_timeout_s", "stopped_after_s"],
            Self::Kvp => &["connect_timeout_s", "reconnect_s", "answer_timeout_s", "period_ms"],
            Self::Tcp => &["connect_timeout_s", "reconnect_s", "stale_after_s", "silence_s"],
            Self::Genicam => &["width", "height", "x", "y", "format", "fps", "exposure_us", "timeout_s"],
            Self::Mat | Self::Csv | Self::Mcap | Self::Twin => &[],
        }
    }

    /// Whether the path is a network address (not a file).
    pub fn is_network(self) -> bool {
        matches!(self, Self::Rsi | Self::Kvp | Self::Tcp)
    }
}

/// A parsed source URI: a scheme and a path.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct SourceUri {
    /// The scheme.
    pub scheme: Scheme,
    /// The path after the colon (the address, for a network scheme), without its options.
    pub path: PathBuf,
    /// The options after `?`, in order (a bare flag has an empty value).
    pub options: Vec<(String, String)>,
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
        let (path, query) = match path.split_once('?') {
            Some((p, q)) if !scheme.options().is_empty() => (p, Some(q)),
            _ => (path, None),
        };
        if path.is_empty() {
            return Err(bad("no path after the scheme".to_string()));
        }
        let mut options = Vec::new();
        for item in query.into_iter().flat_map(|q| q.split('&')).filter(|i| !i.is_empty()) {
            let (name, value) = item.split_once('=').unwrap_or((item, ""));
            if !scheme.options().contains(&name) {
                return Err(bad(format!(
                    "unknown option {} for {}:; it takes {}",
                    crate::limits::shown(name),
                    scheme.name(),
                    scheme.options().join(", ")
                )));
            }
            options.push((name.to_string(), value.to_string()));
        }
        Ok(Self { scheme, path: PathBuf::from(path), options, text: text.to_string() })
    }

    /// Whether the flag or option `name` was given.
    pub fn has(&self, name: &str) -> bool {
        self.options.iter().any(|(n, _)| n == name)
    }

    /// The option `name` as text.
    pub fn text_option(&self, name: &str) -> Option<&str> {
        self.options.iter().rev().find(|(n, _)| n == name).map(|(_, v)| v.as_str())
    }

    /// The option `name` as a positive number (seconds, ms, Hz: at most 1e6), `default` when absent.
    pub fn number_option(&self, name: &str, default: f64) -> Result<f64> {
        match self.text_option(name) {
            None => Ok(default),
            Some(v) => {
                v.parse::<f64>().ok().filter(|v| v.is_finite() && *v > 0.0 && *v <= 1e6).ok_or_else(|| {
                    Error::source(
                        &self.text,
                        format!("option {name}={}: not a positive number up to 1e6", crate::limits::shown(v)),
                    )
                })
            }
        }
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
        let rsi = SourceUri::parse("rsi:127.0.0.1:49152?torque=Torque&cycle_ms=12", Role::Robot).unwrap();
        assert_eq!(
            (rsi.path.to_str().unwrap(), rsi.text_option("torque")),
            ("127.0.0.1:49152", Some("Torque"))
        );
        assert_eq!(rsi.number_option("cycle_ms", 4.0).unwrap(), 12.0);
        let e = SourceUri::parse("tcp:h:1?speed=3", Role::Tracker).unwrap_err().to_string();
        assert!(e.contains("unknown option `speed`") && e.contains("stale_after_s"), "{e}");
        let folder = SourceUri::parse("folder:frames?follow&idle_s=x", Role::Camera).unwrap();
        assert!(folder.has("follow") && folder.number_option("idle_s", 1.0).is_err());
        // A file name with a `?` in a scheme without options stays whole.
        assert_eq!(SourceUri::parse("csv:a?b.csv", Role::Tracker).unwrap().path, PathBuf::from("a?b.csv"));
        assert!(SourceUri::parse("rsi:127.0.0.1:49152", Role::Tracker).is_err());
    }
}
