//! On the wire: the adapters that read a real cell's devices, and the protocols they speak.
//!
//! | URI | role | protocol | module |
//! |---|---|---|---|
//! | `rsi:BIND:PORT` | robot | KUKA RSI: UDP, XML telegrams every 4 or 12 ms, the controller sends first | [`rsi`], [`rsi_link`] |
//! | `kvp:HOST[:PORT]` | robot | KukaVarProxy: TCP, length-framed reads of KRL variables (port 7000) | [`kvp`], [`krl`], [`kvp_link`] |
//! | `tcp:HOST:PORT` | tracker | the tracker CSV rows streamed by a bridge next to the tracker's software | [`tracker_tcp`] |
//!
//! Every link runs on a thread of its own ([`pump`]), so a slow consumer (detection) never delays the
//! device's side of the protocol (the RSI reply); what it receives waits in a bounded queue (messages
//! beyond it are dropped and counted, never queued without bound). Each message is stamped with the host's
//! monotonic clock ([`crate::clock`]) on receipt. What a link counted (lost and late messages, reconnects,
//! malformed input) is its [`crate::sources::LinkReport`].
//!
//! Every parser of outside bytes here is bounded: a telegram, a frame and a line have a largest size, and a
//! message that breaks the protocol is counted (or ends the link with an error naming the source), never a
//! panic.

#[cfg(feature = "genicam")]
pub mod genicam;
pub mod krl;
pub mod kvp;
pub mod kvp_link;
pub mod pump;
pub mod rsi;
pub mod rsi_link;
pub mod tracker_tcp;

use std::net::{SocketAddr, ToSocketAddrs};

use crate::sources::uri::{Scheme, SourceUri};
use crate::sources::{RobotStream, TrackerStream};

/// The address of a network source (`HOST:PORT`; `kvp:` defaults to port 7000).
pub fn address(uri: &SourceUri) -> crate::Result<SocketAddr> {
    let default = (uri.scheme == Scheme::Kvp).then_some(kvp_link::DEFAULT_PORT);
    resolve(&uri.path.to_string_lossy(), default, &uri.text)
}

/// Opens a robot link named by an `rsi:` or `kvp:` URI, with the URI's options.
pub fn open_robot(uri: &SourceUri) -> crate::Result<Box<dyn RobotStream + Send>> {
    let addr = address(uri)?;
    match uri.scheme {
        Scheme::Rsi => {
            let mut o = rsi_link::RsiOptions::default();
            let tag = |name: &str, default: &str| uri.text_option(name).unwrap_or(default).to_string();
            o.tags = rsi::RsiTags {
                torque: tag("torque", &o.tags.torque),
                axes: tag("axes", &o.tags.axes),
                sensor_type: tag("sensor_type", &o.tags.sensor_type),
            };
            if uri.text_option("cycle_ms").is_some() {
                let cycle = uri.number_option("cycle_ms", 4.0)?;
                if cycle.fract() != 0.0 {
                    return Err(crate::Error::source(
                        &uri.text,
                        format!("cycle_ms={cycle}: a whole number of ms"),
                    ));
                }
                o.cycle_ms = Some(cycle as u64);
            }
            o.first_timeout_s = uri.number_option("first_timeout_s", o.first_timeout_s)?;
            o.stopped_after_s = uri.number_option("stopped_after_s", o.stopped_after_s)?;
            Ok(Box::new(rsi_link::RsiRobot::bind(addr, &uri.text, o)?))
        }
        Scheme::Kvp => {
            let d = kvp_link::KvpOptions::default();
            let o = kvp_link::KvpOptions {
                connect_timeout_s: uri.number_option("connect_timeout_s", d.connect_timeout_s)?,
                reconnect_s: uri.number_option("reconnect_s", d.reconnect_s)?,
                answer_timeout_s: uri.number_option("answer_timeout_s", d.answer_timeout_s)?,
                period_s: uri.number_option("period_ms", d.period_s * 1e3)? * 1e-3,
            };
            Ok(Box::new(kvp_link::KvpRobot::connect(addr, &uri.text, o)?))
        }
        other => Err(crate::Error::source(&uri.text, format!("{}: is not a robot link", other.name()))),
    }
}

/// Opens a GenICam camera named by a `genicam:` URI (`genicam:NAME?fps=375&format=Mono8&width=640&height=480`).
pub fn open_camera(uri: &SourceUri) -> crate::Result<Box<dyn crate::sources::CameraSource + Send>> {
    let bad = |reason: String| crate::Error::source(&uri.text, reason);
    let whole = |name: &str| -> crate::Result<Option<usize>> {
        uri.text_option(name)
            .map(|v| {
                v.parse::<usize>().map_err(|_| bad(format!("option {name}={v}: a whole number of pixels")))
            })
            .transpose()
    };
    let size = match (whole("width")?, whole("height")?) {
        (Some(w), Some(h)) => Some((w, h)),
        (None, None) => None,
        _ => return Err(bad("width and height go together".to_string())),
    };
    let offset = match (whole("x")?, whole("y")?) {
        (Some(x), Some(y)) => Some((x, y)),
        (None, None) => None,
        _ => return Err(bad("x and y go together".to_string())),
    };
    let mono12 = match uri.text_option("format") {
        None | Some("Mono8") => false,
        Some("Mono12") => true,
        Some(other) => return Err(bad(format!("format={}: Mono8 or Mono12", crate::limits::shown(other)))),
    };
    let fps = uri.text_option("fps").map(|_| uri.number_option("fps", 1.0)).transpose()?;
    let exposure_us =
        uri.text_option("exposure_us").map(|_| uri.number_option("exposure_us", 1.0)).transpose()?;
    let timeout_s = uri.number_option("timeout_s", 5.0)?;
    let name = uri.path.to_string_lossy().to_string();
    let name = (name != "first").then_some(name);
    genicam_camera(GenicamOptions { name, size, offset, mono12, fps, exposure_us, timeout_s }, uri)
}

/// How a GenICam camera is set up (`genicam:`'s options, checked with or without the feature).
#[derive(Clone, Debug, Default)]
pub struct GenicamOptions {
    /// The device id, or `None` for the first camera.
    pub name: Option<String>,
    /// The region's size, pixels, where set.
    pub size: Option<(usize, usize)>,
    /// The region's corner, pixels (centred on the sensor when absent).
    pub offset: Option<(usize, usize)>,
    /// Mono12 instead of Mono8.
    pub mono12: bool,
    /// The frame rate, Hz, where set.
    pub fps: Option<f64>,
    /// The exposure, us, where set.
    pub exposure_us: Option<f64>,
    /// The silence after which the stream ends, s.
    pub timeout_s: f64,
}

#[cfg(feature = "genicam")]
fn genicam_camera(
    options: GenicamOptions,
    uri: &SourceUri,
) -> crate::Result<Box<dyn crate::sources::CameraSource + Send>> {
    Ok(Box::new(genicam::GenicamCamera::open(options, &uri.text)?))
}

#[cfg(not(feature = "genicam"))]
fn genicam_camera(
    _: GenicamOptions,
    uri: &SourceUri,
) -> crate::Result<Box<dyn crate::sources::CameraSource + Send>> {
    Err(crate::Error::source(
        &uri.text,
        "this millpose was built without GenICam cameras: install libaravis-dev and build with --features genicam",
    ))
}

/// Opens a tracker link named by a `tcp:` URI, with the URI's options.
pub fn open_tracker(uri: &SourceUri) -> crate::Result<Box<dyn TrackerStream + Send>> {
    if uri.scheme != Scheme::Tcp {
        return Err(crate::Error::source(&uri.text, format!("{}: is not a tracker link", uri.scheme.name())));
    }
    let d = tracker_tcp::TrackerTcpOptions::default();
    let o = tracker_tcp::TrackerTcpOptions {
        connect_timeout_s: uri.number_option("connect_timeout_s", d.connect_timeout_s)?,
        reconnect_s: uri.number_option("reconnect_s", d.reconnect_s)?,
        stale_after_s: uri.number_option("stale_after_s", d.stale_after_s)?,
        silence_s: uri.number_option("silence_s", d.silence_s)?,
    };
    Ok(Box::new(tracker_tcp::TcpTracker::connect(address(uri)?, &uri.text, o)?))
}

/// Resolves `HOST:PORT` (or `HOST` with `default_port`), for the source named `name`.
pub fn resolve(text: &str, default_port: Option<u16>, name: &str) -> crate::Result<SocketAddr> {
    let bad = |reason: String| crate::Error::source(name, reason);
    let with_port = match (text.rsplit_once(':'), default_port) {
        (Some((host, port)), _) if !host.is_empty() && !host.ends_with(':') => {
            port.parse::<u16>()
                .map_err(|_| bad(format!("port {} is not a number 0-65535", crate::limits::shown(port))))?;
            text.to_string()
        }
        (_, Some(port)) => format!("{text}:{port}"),
        _ => return Err(bad(format!("{} is not HOST:PORT", crate::limits::shown(text)))),
    };
    with_port
        .to_socket_addrs()
        .map_err(|e| bad(format!("cannot resolve {}: {e}", crate::limits::shown(&with_port))))?
        .next()
        .ok_or_else(|| bad(format!("{} resolves to no address", crate::limits::shown(&with_port))))
}

/// Reply or round-trip times, for their percentiles: a histogram of 1 us bins up to 100 ms (and one bin
/// beyond), so an hour at 250 Hz costs no more memory than a second.
#[derive(Clone, Debug)]
pub struct Latencies {
    bins: Vec<u64>,
    count: u64,
    max_s: f64,
}

impl Default for Latencies {
    fn default() -> Self {
        Self { bins: vec![0; Self::BINS + 1], count: 0, max_s: 0.0 }
    }
}

impl Latencies {
    const BINS: usize = 100_000;

    /// Adds one time, s.
    pub fn add(&mut self, seconds: f64) {
        let us = (seconds.max(0.0) * 1e6) as usize;
        self.bins[us.min(Self::BINS)] += 1;
        self.count += 1;
        self.max_s = self.max_s.max(seconds);
    }

    /// How many were added.
    pub fn count(&self) -> u64 {
        self.count
    }

    /// The `q` quantile (0-1), ms: the upper edge of its 1 us bin; `None` when empty.
    pub fn quantile_ms(&self, q: f64) -> Option<f64> {
        if self.count == 0 {
            return None;
        }
        let rank = ((q.clamp(0.0, 1.0) * self.count as f64).ceil() as u64).max(1);
        let mut seen = 0;
        for (us, n) in self.bins.iter().enumerate() {
            seen += n;
            if seen >= rank {
                return Some(if us == Self::BINS { self.max_s * 1e3 } else { (us + 1) as f64 * 1e-3 });
            }
        }
        Some(self.max_s * 1e3)
    }

    /// The largest, ms.
    pub fn max_ms(&self) -> f64 {
        self.max_s * 1e3
    }

    /// `prefix_p50_ms`, `prefix_p99_ms`, `prefix_p999_ms`, `prefix_max_ms` into `out`.
    pub fn report_into(&self, prefix: &str, out: &mut std::collections::BTreeMap<String, f64>) {
        for (name, q) in [("p50", 0.5), ("p99", 0.99), ("p999", 0.999)] {
            if let Some(v) = self.quantile_ms(q) {
                out.insert(format!("{prefix}_{name}_ms"), v);
            }
        }
        if self.count > 0 {
            out.insert(format!("{prefix}_max_ms"), self.max_ms());
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn addresses_resolve_with_their_port_or_the_default_and_bad_ones_say_why() {
        assert_eq!(resolve("127.0.0.1:7000", None, "t").unwrap().port(), 7000);
        assert_eq!(resolve("127.0.0.1", Some(7000), "t").unwrap().port(), 7000);
        assert_eq!(resolve("localhost:49152", None, "t").unwrap().port(), 49152);
        let e = resolve("127.0.0.1:http", None, "kvp:x").unwrap_err().to_string();
        assert!(e.contains("kvp:x") && e.contains("port `http`"), "{e}");
        assert!(resolve("127.0.0.1", None, "t").unwrap_err().to_string().contains("HOST:PORT"));
        let kvp = SourceUri::parse("kvp:127.0.0.1", crate::sources::uri::Role::Robot).unwrap();
        assert_eq!(address(&kvp).unwrap().port(), 7000);
    }

    #[test]
    fn latency_quantiles_come_from_the_bins() {
        let mut l = Latencies::default();
        assert_eq!(l.quantile_ms(0.5), None);
        for us in 1..=1000 {
            l.add(us as f64 * 1e-6);
        }
        l.add(0.5);
        assert!((l.quantile_ms(0.5).unwrap() - 0.501).abs() < 0.0015);
        assert!((l.quantile_ms(0.99).unwrap() - 0.991).abs() < 0.0015);
        assert_eq!(l.quantile_ms(1.0).unwrap(), 500.0);
        assert_eq!(l.count(), 1001);
    }
}
