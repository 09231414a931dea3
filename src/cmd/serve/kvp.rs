//! The KukaVarProxy emulator: a TCP server that answers reads of the twin's variables with the proxy's
//! framing ([`millpose_core::wire::kvp`]): `$AXIS_ACT` (deg), `$TORQUE_AXIS_ACT` whole and
//! `$TORQUE_AXIS_ACT[1]`..`[6]` (N m), `$POS_ACT` where the robot's messages carry the flange's pose (the
//! twin's do not: it fails), `PING`; anything else, and every write, fails (status 0), as an unknown
//! variable does on the proxy. Each connection is served on its own thread.

use std::io::{Read, Write};
use std::net::{TcpListener, TcpStream};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::Duration;

use serde::Serialize;

use millpose_core::wire::krl::format_axes;
use millpose_core::wire::kvp::{Answer, Framer, PING, Request};

use super::cell::Cell;

/// What the proxy counted.
#[derive(Debug, Default, Serialize)]
pub struct KvpCounts {
    /// Connections accepted.
    pub connections: u64,
    /// Requests answered.
    pub requests: u64,
    /// Requests answered with status 0 (unknown variables, writes, no state yet).
    pub failed: u64,
    /// Connections closed by a `disconnect@T` fault.
    pub disconnected: u64,
    /// Connections dropped for a request that breaks the framing.
    pub malformed: u64,
}

#[derive(Default)]
struct Counters {
    connections: AtomicU64,
    requests: AtomicU64,
    failed: AtomicU64,
    disconnected: AtomicU64,
    malformed: AtomicU64,
}

/// Serves `listener` until the cell stops.
pub fn serve(listener: TcpListener, cell: &Cell) -> KvpCounts {
    let counters = Counters::default();
    let closed = AtomicBool::new(false);
    let _ = listener.set_nonblocking(true);
    std::thread::scope(|scope| {
        while !cell.stopped() {
            match listener.accept() {
                Ok((stream, _)) => {
                    counters.connections.fetch_add(1, Ordering::Relaxed);
                    let (counters, closed) = (&counters, &closed);
                    scope.spawn(move || connection(stream, cell, counters, closed));
                }
                Err(_) => std::thread::sleep(Duration::from_millis(20)),
            }
        }
        // The listener closes before the connections do: a client that sees its connection close finds
        // nothing to reconnect to.
        drop(listener);
        closed.store(true, Ordering::SeqCst);
    });
    let get = |a: &AtomicU64| a.load(Ordering::Relaxed);
    KvpCounts {
        connections: get(&counters.connections),
        requests: get(&counters.requests),
        failed: get(&counters.failed),
        disconnected: get(&counters.disconnected),
        malformed: get(&counters.malformed),
    }
}

fn connection(mut stream: TcpStream, cell: &Cell, counters: &Counters, closed: &AtomicBool) {
    let generation = cell.generation.load(Ordering::SeqCst);
    let _ = stream.set_nonblocking(false);
    let _ = stream.set_nodelay(true);
    let _ = stream.set_read_timeout(Some(Duration::from_millis(50)));
    // A client that stops reading does not hold the proxy up.
    let _ = stream.set_write_timeout(Some(Duration::from_secs(1)));
    let mut framer = Framer::default();
    let mut buffer = [0u8; 4096];
    while !closed.load(Ordering::SeqCst) {
        if cell.generation.load(Ordering::SeqCst) != generation {
            counters.disconnected.fetch_add(1, Ordering::Relaxed);
            return;
        }
        match stream.read(&mut buffer) {
            Ok(0) => return,
            Ok(n) => framer.push(&buffer[..n]),
            Err(e) if matches!(e.kind(), std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut) => {
                continue;
            }
            Err(_) => return,
        }
        let mut out = Vec::new();
        while let Some(message) = framer.next_message() {
            let Ok(request) = Request::decode(&message) else {
                counters.malformed.fetch_add(1, Ordering::Relaxed);
                return;
            };
            let value = if request.value.is_some() { None } else { value(&request.name, cell) };
            counters.requests.fetch_add(1, Ordering::Relaxed);
            if value.is_none() {
                counters.failed.fetch_add(1, Ordering::Relaxed);
            }
            let mode = u8::from(request.value.is_some());
            let ok = value.is_some();
            let answer = Answer { id: request.id, mode, value: value.unwrap_or_default(), ok };
            match answer.encode() {
                Ok(bytes) => out.extend(bytes),
                Err(_) => return,
            }
        }
        if !out.is_empty() && stream.write_all(&out).is_err() {
            return;
        }
    }
}

/// A variable's KRL text, `None` where the proxy would fail.
fn value(name: &str, cell: &Cell) -> Option<String> {
    if name == PING {
        return Some("PONG".to_string());
    }
    let state = cell.robot()?;
    match name.to_ascii_uppercase().as_str() {
        "$AXIS_ACT" => Some(format_axes("E6AXIS", &state.joints_rad?.map(f64::to_degrees), 6)),
        "$TORQUE_AXIS_ACT" => Some(format_axes("E6AXIS", &state.torques_nm, 6)),
        "$POS_ACT" => state.flange_mm_deg.map(|f| {
            format!(
                "{{E6POS: X {}, Y {}, Z {}, A {}, B {}, C {}, S 6, T 27}}",
                f[0], f[1], f[2], f[3], f[4], f[5]
            )
        }),
        other => {
            let index: usize = other.strip_prefix("$TORQUE_AXIS_ACT[")?.strip_suffix(']')?.parse().ok()?;
            let torque = state.torques_nm.get(index.checked_sub(1)?)?;
            Some(format!("{torque:.6}"))
        }
    }
}
