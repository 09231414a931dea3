//! The RSI controller emulator: what a KRC4's ETHERNET object does. Every cycle it sends a `<Rob>`
//! telegram with the twin's joint angles and torques to the PC, then waits the cycle for the `<Sen>` reply
//! that echoes its IPOC. A reply that misses its cycle is late (the telegram's `Delay` counts them); after
//! `timeout` late replies in a row RSI stops, as the controller does at its ETHERNET object's Timeout.

use std::net::{IpAddr, SocketAddr, UdpSocket};
use std::time::{Duration, Instant};

use anyhow::{Context, Result};
use serde::Serialize;

use millpose_core::wire::rsi::{RobTelegram, RsiTags, format_rob, parse_sen};

use super::cell::Cell;
use super::faults::{Faults, TelegramFault};

/// The controller's settings.
#[derive(Clone, Debug)]
pub struct RsiController {
    /// The PC's address (the ETHERNET object's configured IP and port).
    pub target: SocketAddr,
    /// The address the controller sends from.
    pub bind: IpAddr,
    /// The cycle, ms.
    pub cycle_ms: u64,
    /// Late replies in a row at which RSI stops.
    pub timeout: u32,
    /// The element names.
    pub tags: RsiTags,
}

/// What the controller counted.
#[derive(Clone, Debug, Default, Serialize)]
pub struct RsiCounts {
    /// Telegrams sent (each cycle's once, duplicates again).
    pub telegrams: u64,
    /// Injected: telegrams not sent.
    pub lost: u64,
    /// Injected: telegrams sent three cycles late.
    pub late: u64,
    /// Injected: telegrams sent twice.
    pub duplicated: u64,
    /// Injected: telegrams sent after the next.
    pub reordered: u64,
    /// Injected: malformed telegrams (extra ones).
    pub malformed: u64,
    /// Replies received in time.
    pub replies: u64,
    /// Telegrams whose reply did not come within the cycle (the controller's Delay count).
    pub late_replies: u64,
    /// The most late replies in a row.
    pub late_in_a_row_max: u32,
    /// Replies that answer no telegram awaiting one (a duplicate's second reply, a late one).
    pub extra_replies: u64,
    /// Why RSI stopped early, the controller's way, if it did.
    pub stopped: Option<String>,
}

impl RsiController {
    /// Runs until the cell stops or RSI times out.
    pub fn run(&self, cell: &Cell, faults: &Faults, seed: u64) -> Result<RsiCounts> {
        let socket = UdpSocket::bind((self.bind, 0)).context("binding the RSI controller's socket")?;
        let mut rng = faults.rng(seed, 1);
        let mut clean = 0;
        let mut c = RsiCounts::default();
        let cycle = Duration::from_millis(self.cycle_ms);
        let mut malformed_at = faults.malformed_at.clone();
        malformed_at.sort_by(f64::total_cmp);
        let mut malformed_at = malformed_at.into_iter().peekable();
        let mut held: Option<(u64, Vec<u8>)> = None;
        let mut in_a_row = 0u32;
        let mut buffer = [0u8; 4096];
        // The interpolation clock: ms since the controller started, in steps of the cycle.
        let ipoc0 = 1_000_000u64;
        for k in 0u64.. {
            let t = k as f64 * self.cycle_ms as f64 * 1e-3;
            if t > cell.end_s || !cell.sleep_until(t) {
                break;
            }
            let Some(t0) = cell.t0() else { break };
            let due = t0 + cycle * u32::try_from(k).unwrap_or(u32::MAX);
            let Some(state) = cell.robot() else { continue };
            let ipoc = ipoc0 + k * self.cycle_ms;
            let telegram = RobTelegram {
                ipoc,
                axes_deg: state.joints_rad.map(|j| j.map(f64::to_degrees)),
                setpoint_axes_deg: state.joints_rad.map(|j| j.map(f64::to_degrees)),
                torques_nm: Some(state.torques_nm),
                cartesian: None,
                delay: Some(c.late_replies),
            };
            let bytes = format_rob(&telegram, &self.tags).into_bytes();
            if malformed_at.next_if(|m| *m <= t).is_some() {
                let _ = socket.send_to(b"<Rob TYPE=\"KUKA\"><AIPos A1=\"1.0\" A2=<IPOC>", self.target);
                c.malformed += 1;
            }
            let mut awaiting: Vec<u64> = Vec::new();
            let send = |ipoc: u64, bytes: &[u8], awaiting: &mut Vec<u64>, c: &mut RsiCounts| {
                // An unreachable PC is a reply that does not come, as on the real wire.
                let _ = socket.send_to(bytes, self.target);
                c.telegrams += 1;
                awaiting.push(ipoc);
            };
            match faults.telegram(&mut rng, &mut clean) {
                TelegramFault::None => send(ipoc, &bytes, &mut awaiting, &mut c),
                TelegramFault::Lost => {
                    c.lost += 1;
                    awaiting.push(ipoc);
                }
                TelegramFault::Late => {
                    c.late += 1;
                    std::thread::sleep(cycle * 3);
                    send(ipoc, &bytes, &mut awaiting, &mut c);
                }
                TelegramFault::Duplicated => {
                    c.duplicated += 1;
                    send(ipoc, &bytes, &mut awaiting, &mut c);
                    send(ipoc, &bytes, &mut awaiting, &mut c);
                    awaiting.pop();
                }
                TelegramFault::Reordered => {
                    c.reordered += 1;
                    held = Some((ipoc, bytes));
                    continue;
                }
            }
            if let Some((held_ipoc, held_bytes)) = held.take() {
                send(held_ipoc, &held_bytes, &mut awaiting, &mut c);
            }
            // Wait out the cycle for the replies (a late telegram's cycle starts when it was sent).
            let deadline = (due + cycle).max(Instant::now() + cycle / 2);
            while !awaiting.is_empty() {
                let now = Instant::now();
                if now >= deadline {
                    break;
                }
                let _ = socket.set_read_timeout(Some((deadline - now).max(Duration::from_micros(100))));
                if let Ok(n) = socket.recv(&mut buffer) {
                    match parse_sen(&buffer[..n]).map(|reply| awaiting.iter().position(|&a| a == reply)) {
                        Ok(Some(i)) => {
                            awaiting.remove(i);
                            c.replies += 1;
                        }
                        Ok(None) | Err(_) => c.extra_replies += 1,
                    }
                }
            }
            if awaiting.is_empty() {
                in_a_row = 0;
            } else {
                c.late_replies += awaiting.len() as u64;
                in_a_row += awaiting.len() as u32;
                c.late_in_a_row_max = c.late_in_a_row_max.max(in_a_row);
                if in_a_row >= self.timeout {
                    c.stopped = Some(format!(
                        "RSI stopped at IPOC {ipoc} ({t:.3} s): {in_a_row} telegrams in a row got no reply within \
                         the {} ms cycle, the ETHERNET object's Timeout of {}; a KRC4 stops the robot with an \
                         RSI error here",
                        self.cycle_ms, self.timeout
                    ));
                    break;
                }
            }
        }
        // A telegram held back for reordering when the run ended still goes out.
        if let Some((_, held_bytes)) = held.take() {
            let _ = socket.send_to(&held_bytes, self.target);
            c.telegrams += 1;
        }
        Ok(c)
    }
}
