//! `tcp:HOST:PORT`: tracker measurements streamed over TCP by a bridge next to the tracker's own software
//! (the AT960's SDKs are Windows/.NET): the rows of a tracker CSV file
//! ([`crate::sources::tracker_csv`]), one per line, the header line optional.
//!
//! A row's `host_ts_ns` is the bridge's clock; this host stamps each row with its own receive time
//! (`time_s`) and keeps the tracker's `device_ts_ns`. The client reconnects when the bridge goes away
//! (for [`TrackerTcpOptions::reconnect_s`], then the stream ends).
//!
//! Counters: `rows`, `malformed` (a row that does not parse: skipped, the first few noted), `repeated`
//! (the same `meas_id` as the one before: the tracker sent nothing new; skipped), `invalid` (status not
//! ok), `stale` (a silence of more than [`TrackerTcpOptions::stale_after_s`] between rows: the data went
//! stale), `disconnects`, `reconnects`, `oversize` (a line longer than [`MAX_LINE`]: the connection is
//! dropped and made again).

use std::io::{BufRead, BufReader, Read};
use std::net::{SocketAddr, TcpStream};
use std::time::Instant;

use super::pump::{Link, Pump};
use crate::clock::host_now_s;
use crate::sources::tracker_csv::{HEADER, parse_row};
use crate::sources::{LinkReport, TrackerMeasurement, TrackerStatus, TrackerStream};

/// The longest line read (a row is about 150 bytes).
pub const MAX_LINE: usize = 4096;

/// How the client waits.
#[derive(Clone, Debug)]
pub struct TrackerTcpOptions {
    /// How long the first connection may take, s.
    pub connect_timeout_s: f64,
    /// How long to try again after a disconnect before the stream ends, s.
    pub reconnect_s: f64,
    /// A silence between rows longer than this is counted stale, s (five periods of a 10 Hz tracker).
    pub stale_after_s: f64,
    /// A silence longer than this ends the stream, s (the tracker stopped measuring).
    pub silence_s: f64,
}

impl Default for TrackerTcpOptions {
    fn default() -> Self {
        Self { connect_timeout_s: 10.0, reconnect_s: 5.0, stale_after_s: 0.5, silence_s: 10.0 }
    }
}

/// The tracker's stream.
pub struct TcpTracker {
    pump: Pump<TrackerMeasurement>,
}

impl TcpTracker {
    /// Connects to the bridge at `addr`; `name` is the URI.
    pub fn connect(addr: SocketAddr, name: &str, options: TrackerTcpOptions) -> crate::Result<Self> {
        Ok(Self { pump: Pump::spawn(name, 4096, move |link| run(link, addr, &options))? })
    }
}

impl TrackerStream for TcpTracker {
    fn next_measurement(&mut self) -> crate::Result<Option<TrackerMeasurement>> {
        self.pump.next_message()
    }

    fn link_report(&self) -> Option<LinkReport> {
        Some(self.pump.report())
    }
}

/// What reading a line gave.
enum Got {
    Line,
    Closed,
    Silent,
}

/// Reads one line into `line` (without its newline); `Err` a broken link. A read timeout keeps what came so
/// far and asks again, up to `silence_s`.
fn read_line(
    reader: &mut BufReader<TcpStream>,
    line: &mut Vec<u8>,
    link: &Link<TrackerMeasurement>,
    silence_s: f64,
) -> Result<Got, String> {
    let start = Instant::now();
    loop {
        if link.stopped() {
            return Ok(Got::Closed);
        }
        if start.elapsed().as_secs_f64() > silence_s {
            return Ok(Got::Silent);
        }
        let room = (MAX_LINE + 1).saturating_sub(line.len()) as u64;
        match reader.by_ref().take(room).read_until(b'\n', line) {
            Ok(0) if line.is_empty() => return Ok(Got::Closed),
            Ok(_) if line.ends_with(b"\n") => {
                line.pop();
                if line.ends_with(b"\r") {
                    line.pop();
                }
                return Ok(Got::Line);
            }
            Ok(_) if line.len() > MAX_LINE => {
                link.count("oversize", 1);
                return Err(format!("a line longer than {MAX_LINE} bytes"));
            }
            Ok(0) => return Ok(Got::Closed),
            Ok(_) => {}
            Err(e) if matches!(e.kind(), std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut) => {}
            Err(e) => return Err(e.to_string()),
        }
    }
}

fn run(link: &Link<TrackerMeasurement>, addr: SocketAddr, o: &TrackerTcpOptions) -> Result<(), String> {
    let Some(mut stream) = link.connect_tcp(addr, o.connect_timeout_s) else {
        if link.stopped() {
            return Ok(());
        }
        return Err(format!(
            "no tracker bridge accepts a connection at {addr} within {} s: is the bridge running next to the \
             tracker's software, and listening on that port?",
            o.connect_timeout_s
        ));
    };
    let mut last: Option<(u64, f64)> = None;
    loop {
        let mut reader = BufReader::new(stream);
        let mut line = Vec::new();
        let why = loop {
            line.clear();
            match read_line(&mut reader, &mut line, link, o.silence_s) {
                Ok(Got::Line) => {}
                Ok(Got::Closed) if link.stopped() => return Ok(()),
                Ok(Got::Closed) => break "the bridge closed the connection".to_string(),
                Ok(Got::Silent) => {
                    link.note(format!(
                        "no row for {} s though the bridge is connected: the stream ended (has the tracker \
                         stopped measuring?)",
                        o.silence_s
                    ));
                    return Ok(());
                }
                Err(e) => break e,
            }
            let t_in = host_now_s();
            let text = String::from_utf8_lossy(&line);
            let text = text.trim();
            if text.is_empty() || text == HEADER {
                continue;
            }
            link.count("rows", 1);
            let m = match parse_row(text) {
                Ok(m) => m,
                Err(e) => {
                    link.count("malformed", 1);
                    link.note(format!("a malformed row at {t_in:.3} s (skipped): {e}"));
                    continue;
                }
            };
            if let Some((id, t)) = last {
                if m.meas_id == id {
                    link.count("repeated", 1);
                    continue;
                }
                if t_in - t > o.stale_after_s {
                    link.count("stale", 1);
                }
            }
            last = Some((m.meas_id, t_in));
            if m.status != TrackerStatus::Ok {
                link.count("invalid", 1);
            }
            if !link.deliver(TrackerMeasurement { time_s: t_in, ..m }) {
                return Ok(());
            }
        };
        link.count("disconnects", 1);
        link.note(format!("at {:.3} s (host): {why}", host_now_s()));
        match link.connect_tcp(addr, o.reconnect_s) {
            Some(s) => {
                stream = s;
                link.count("reconnects", 1);
            }
            None if link.stopped() => return Ok(()),
            None => {
                link.note(format!("the stream ended: no bridge at {addr} within {} s", o.reconnect_s));
                return Ok(());
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::Write;
    use std::net::TcpListener;

    fn row(id: u64) -> String {
        format!("{id},{},{},1000.0,2.0,3.0,1.0,0.0,0.0,0.0,ok\n", id * 100_000_000, id * 100_000_000 + 5)
    }

    #[test]
    fn reads_rows_skips_bad_and_repeated_ones_and_reconnects() {
        let listener = TcpListener::bind("127.0.0.1:0").unwrap();
        let addr = listener.local_addr().unwrap();
        std::thread::spawn(move || {
            let (mut s, _) = listener.accept().unwrap();
            let mut text = format!("{HEADER}\n{}{}", row(0), row(1));
            text.push_str(&row(1));
            text.push_str("2,0,0,x,0,0,1,0,0,0,ok\n");
            s.write_all(text.as_bytes()).unwrap();
            drop(s);
            let (mut s, _) = listener.accept().unwrap();
            std::thread::sleep(std::time::Duration::from_millis(600));
            s.write_all(format!("{}{}", row(3), "9".repeat(MAX_LINE + 10)).as_bytes()).unwrap();
        });
        let options = TrackerTcpOptions { reconnect_s: 0.5, ..TrackerTcpOptions::default() };
        let mut tracker = TcpTracker::connect(addr, "tcp:test", options).unwrap();
        let mut ids = Vec::new();
        while let Some(m) = tracker.next_measurement().unwrap() {
            assert_eq!(m.device_time_s, m.meas_id as f64 * 0.1);
            assert!((m.fb_from_tool.translation.x - 1.0).abs() < 1e-12);
            ids.push(m.meas_id);
        }
        assert_eq!(ids, [0, 1, 3]);
        let r = tracker.link_report().unwrap();
        let c = |n: &str| r.counts.get(n).copied().unwrap_or(0);
        assert_eq!(
            (c("repeated"), c("malformed"), c("reconnects"), c("stale"), c("oversize")),
            (1, 1, 1, 1, 1),
            "{r:?}"
        );
    }

    #[test]
    fn no_bridge_is_a_clear_error() {
        let free = TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap();
        let options = TrackerTcpOptions { connect_timeout_s: 0.3, ..TrackerTcpOptions::default() };
        let e = TcpTracker::connect(free, "tcp:none", options).unwrap().next_measurement().unwrap_err();
        assert!(e.to_string().contains("no tracker bridge"), "{e}");
    }
}
