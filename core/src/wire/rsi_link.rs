//! `rsi:BIND:PORT`: the PC side of KUKA RSI. The controller's ETHERNET object sends a telegram
//! ([`super::rsi`]) every cycle to this address; each is answered at once, on the link's own thread, with
//! zero corrections and its IPOC echoed, so detection never delays a reply.
//!
//! Counters: `telegrams`; `lost` (IPOCs skipped, less those that came late); `out_of_order` (an IPOC older
//! than the last, answered but not delivered); `duplicates` (the same IPOC again); `late_telegrams` (the
//! next IPOC arriving more than two cycles after the last); `malformed` (not a `<Rob>` telegram: no reply
//! goes out); `without_torques` (no torque element: answered, not delivered); `late_replies` (a reply that
//! left more than a cycle after its telegram came); `foreign_telegrams` (from another sender than the
//! controller's: not answered); `restarts` (the IPOC jumped far back: counting starts again). Times:
//! `reply_*` (telegram in to reply out). The cycle is learned from the IPOCs (the smallest step between
//! two) unless `cycle_ms` says it.
//!
//! What the controller does with this: a telegram not answered within the cycle is counted by the ETHERNET
//! object (its `Delay`), and when the count of late replies in a row reaches the object's `Timeout`, RSI
//! stops the motion with an error. The stream ends when no telegram has come for
//! [`RsiOptions::stopped_after_s`] (RSI stopped, or the program ended).

use std::collections::VecDeque;
use std::net::{SocketAddr, UdpSocket};
use std::time::Instant;

use super::pump::{Link, POLL, Pump};
use super::rsi::{MAX_TELEGRAM, RsiTags, format_sen, parse_rob};
use crate::clock::host_now_s;
use crate::sources::{LinkReport, RobotState, RobotStream};

/// How the PC side listens.
#[derive(Clone, Debug)]
pub struct RsiOptions {
    /// The configured element names.
    pub tags: RsiTags,
    /// The RSI cycle, ms (4 in IPO_FAST mode, 12 otherwise): the step of the IPOC and the reply's budget;
    /// `None` learns it from the telegrams (the smallest step between two IPOCs).
    pub cycle_ms: Option<u64>,
    /// How long to wait for the first telegram, s.
    pub first_timeout_s: f64,
    /// The silence after which the controller is taken to have stopped, s.
    pub stopped_after_s: f64,
}

impl Default for RsiOptions {
    fn default() -> Self {
        Self { tags: RsiTags::default(), cycle_ms: None, first_timeout_s: 30.0, stopped_after_s: 1.0 }
    }
}

/// The robot's telegrams over RSI.
pub struct RsiRobot {
    pump: Pump<RobotState>,
    local: SocketAddr,
}

impl RsiRobot {
    /// Binds `addr` (the address the controller's ETHERNET object sends to) and starts answering.
    pub fn bind(addr: SocketAddr, name: &str, options: RsiOptions) -> crate::Result<Self> {
        let socket = UdpSocket::bind(addr).map_err(|e| {
            crate::Error::source(name, format!("cannot listen for RSI telegrams on {addr}: {e}"))
        })?;
        let local = socket.local_addr().map_err(|e| crate::Error::source(name, e.to_string()))?;
        socket.set_read_timeout(Some(POLL)).map_err(|e| crate::Error::source(name, e.to_string()))?;
        let pump = Pump::spawn(name, 1 << 16, move |link| serve(link, &socket, &options))?;
        Ok(Self { pump, local })
    }

    /// The address it listens on.
    pub fn local_addr(&self) -> SocketAddr {
        self.local
    }
}

impl RobotStream for RsiRobot {
    fn next_state(&mut self) -> crate::Result<Option<RobotState>> {
        self.pump.next_message()
    }

    fn link_report(&self) -> Option<LinkReport> {
        Some(self.pump.report())
    }
}

/// The IPOCs seen, for what was lost, late or out of order.
#[derive(Debug, Default)]
struct Sequence {
    last: Option<(u64, f64)>,
    /// The IPOC's step, ms: configured, or the smallest seen.
    step: Option<u64>,
    /// IPOCs skipped recently (a late one that still comes is then not lost).
    missing: VecDeque<u64>,
}

enum Verdict {
    New,
    Old,
}

fn serve(link: &Link<RobotState>, socket: &UdpSocket, o: &RsiOptions) -> Result<(), String> {
    let start = Instant::now();
    let mut buffer = vec![0u8; MAX_TELEGRAM + 1];
    let mut seq = Sequence { step: o.cycle_ms, ..Sequence::default() };
    let mut last_seen: Option<Instant> = None;
    let mut last_delivered = Instant::now();
    let mut controller: Option<SocketAddr> = None;
    loop {
        if link.stopped() {
            return Ok(());
        }
        let (n, from) = match socket.recv_from(&mut buffer) {
            Ok(got) => got,
            Err(e) if matches!(e.kind(), std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut) => {
                match last_seen {
                    None if start.elapsed().as_secs_f64() > o.first_timeout_s => {
                        return Err(format!(
                            "no RSI telegram within {} s: is the RSI context running on the controller \
                             (RSI_MOVECORR), and does its ETHERNET object's configuration send to this \
                             address and port?",
                            o.first_timeout_s
                        ));
                    }
                    Some(t) if t.elapsed().as_secs_f64() > o.stopped_after_s => {
                        let last = seq.last.map_or(0, |l| l.0);
                        link.note(format!(
                            "the controller sent no telegram for {} s after IPOC {last}: RSI stopped (the \
                             program ended, or the ETHERNET object's Timeout of late replies was reached)",
                            o.stopped_after_s
                        ));
                        return Ok(());
                    }
                    _ => continue,
                }
            }
            // Linux reports an ICMP error of an earlier reply here; the next telegram is what matters.
            Err(e) if e.kind() == std::io::ErrorKind::ConnectionRefused => continue,
            Err(e) => return Err(format!("receiving RSI telegrams: {e}")),
        };
        let t_in = host_now_s();
        last_seen = Some(Instant::now());
        link.count("telegrams", 1);
        if n > MAX_TELEGRAM {
            link.count("malformed", 1);
            link.note(format!("a telegram of more than {MAX_TELEGRAM} bytes (not answered)"));
            continue;
        }
        // One controller: telegrams from elsewhere (a second sender on the port) are counted, not answered.
        match controller {
            Some(c) if c != from => {
                link.count("foreign_telegrams", 1);
                if link.report().counts.get("foreign_telegrams") == Some(&1) {
                    link.note(format!("telegrams from {from} besides the controller at {c}: not answered"));
                }
                continue;
            }
            _ => {}
        }
        let telegram = match parse_rob(&buffer[..n], &o.tags) {
            Ok(t) => t,
            Err(e) => {
                link.count("malformed", 1);
                link.note(format!("a malformed telegram (not answered) at {t_in:.3} s: {e}"));
                continue;
            }
        };
        controller = Some(from);
        let reply = format_sen(&o.tags.sensor_type, telegram.ipoc);
        if let Err(e) = socket.send_to(reply.as_bytes(), from) {
            link.count("reply_errors", 1);
            link.note(format!("the reply to IPOC {} could not be sent: {e}", telegram.ipoc));
        }
        let reply_s = host_now_s() - t_in;
        link.time("reply", reply_s);
        if reply_s > seq.step.unwrap_or(4) as f64 * 1e-3 {
            link.count("late_replies", 1);
        }
        let verdict = judge(&mut seq, telegram.ipoc, t_in, o, link);
        if let Some(d) = telegram.delay {
            link.set("controller_delay", d);
        }
        if matches!(verdict, Verdict::Old) {
            continue;
        }
        let Some(torques_nm) = telegram.torques_nm else {
            link.count("without_torques", 1);
            if last_delivered.elapsed().as_secs_f64() > o.first_timeout_s {
                return Err(format!(
                    "{} s of telegrams without a <{}> element: set the torques' tag (rsi:ADDR?torque=NAME) to \
                     the element the cell's RSI configuration sends",
                    o.first_timeout_s, o.tags.torque
                ));
            }
            if link.report().counts.get("without_torques") == Some(&1) {
                link.note(format!(
                    "telegrams carry no <{}> element: set the torques' tag (rsi:ADDR?torque=NAME) to the \
                     element the cell's RSI configuration sends",
                    o.tags.torque
                ));
            }
            continue;
        };
        let state = RobotState {
            seq: telegram.ipoc,
            time_s: t_in,
            device_time_s: telegram.ipoc as f64 * 1e-3,
            torques_nm,
            joints_rad: telegram.axes_deg.map(|a| a.map(f64::to_radians)),
            flange_mm_deg: telegram.cartesian,
        };
        last_delivered = Instant::now();
        if !link.deliver(state) {
            return Ok(());
        }
    }
}

fn judge(seq: &mut Sequence, ipoc: u64, t_in: f64, o: &RsiOptions, link: &Link<RobotState>) -> Verdict {
    let Some((last, last_t)) = seq.last else {
        seq.last = Some((ipoc, t_in));
        return Verdict::New;
    };
    if ipoc == last {
        link.count("duplicates", 1);
        return Verdict::Old;
    }
    let step = match (o.cycle_ms, seq.step) {
        (Some(c), _) => c.max(1),
        (None, Some(s)) if ipoc > last => s.min(ipoc - last),
        (None, Some(s)) => s,
        (None, None) => ipoc.saturating_sub(last).max(1),
    };
    seq.step = Some(step);
    // An IPOC far behind the last one: the controller started again.
    if ipoc + 1000 * step < last {
        link.count("restarts", 1);
        link.note(format!("the IPOC went from {last} back to {ipoc}: the controller's RSI started again"));
        *seq = Sequence { last: Some((ipoc, t_in)), step: o.cycle_ms, missing: VecDeque::new() };
        return Verdict::New;
    }
    if ipoc < last {
        if let Some(i) = seq.missing.iter().position(|&m| m == ipoc) {
            seq.missing.remove(i);
            let mut report = link.report();
            if let Some(lost) = report.counts.get_mut("lost") {
                *lost = lost.saturating_sub(1);
            }
        }
        link.count("out_of_order", 1);
        return Verdict::Old;
    }
    let gap = (ipoc - last) / step;
    if gap > 1 {
        link.count("lost", gap - 1);
        for k in 1..gap.min(64) {
            seq.missing.push_back(last + k * step);
        }
        while seq.missing.len() > 64 {
            seq.missing.pop_front();
        }
    } else if t_in - last_t > 2.0 * step as f64 * 1e-3 {
        link.count("late_telegrams", 1);
    }
    seq.last = Some((ipoc, t_in));
    Verdict::New
}

#[cfg(test)]
mod tests {
    use super::super::rsi::{RobTelegram, format_rob, parse_sen};
    use super::*;

    fn telegram(ipoc: u64) -> Vec<u8> {
        let t = RobTelegram {
            ipoc,
            axes_deg: Some([1.0, -90.0, 90.0, 0.0, 45.0, ipoc as f64]),
            setpoint_axes_deg: None,
            torques_nm: Some([10.0, 2000.0, -300.0, 5.0, 20.0, 1.0]),
            cartesian: None,
            delay: Some(0),
        };
        format_rob(&t, &RsiTags::default()).into_bytes()
    }

    #[test]
    fn answers_every_telegram_and_counts_lost_reordered_duplicated_and_malformed_ones() {
        let options = RsiOptions { stopped_after_s: 0.3, ..RsiOptions::default() };
        let mut robot = RsiRobot::bind("127.0.0.1:0".parse().unwrap(), "rsi:test", options).unwrap();
        let controller = UdpSocket::bind("127.0.0.1:0").unwrap();
        controller.set_read_timeout(Some(std::time::Duration::from_secs(2))).unwrap();
        let mut reply = [0u8; 1024];
        // IPOC 100, 104, [108 lost], 116 before 112 (reordered), 116 again, a malformed one, 120.
        let mut replies = Vec::new();
        for ipoc in [100, 104, 116, 112, 116] {
            controller.send_to(&telegram(ipoc), robot.local_addr()).unwrap();
            let n = controller.recv(&mut reply).unwrap();
            replies.push(parse_sen(&reply[..n]).unwrap());
        }
        controller.send_to(b"<Rob><IPOC>12", robot.local_addr()).unwrap();
        controller.send_to(&telegram(120), robot.local_addr()).unwrap();
        let n = controller.recv(&mut reply).unwrap();
        replies.push(parse_sen(&reply[..n]).unwrap());
        assert_eq!(replies, [100, 104, 116, 112, 116, 120]);
        let mut seen = Vec::new();
        while let Some(state) = robot.next_state().unwrap() {
            seen.push(state.seq);
            assert_eq!(state.torques_nm[1], 2000.0);
            assert!((state.joints_rad.unwrap()[1] + std::f64::consts::FRAC_PI_2).abs() < 1e-12);
        }
        assert_eq!(seen, [100, 104, 116, 120]);
        let report = robot.link_report().unwrap();
        let count = |name: &str| report.counts.get(name).copied().unwrap_or(0);
        assert_eq!(
            (
                count("telegrams"),
                count("lost"),
                count("out_of_order"),
                count("duplicates"),
                count("malformed")
            ),
            (7, 1, 1, 1, 1),
            "{report:?}"
        );
        assert!(report.times_ms["reply_p50_ms"] < 4.0, "{report:?}");
        assert!(report.notes.iter().any(|n| n.contains("RSI stopped")), "{report:?}");
    }

    #[test]
    fn the_cycle_is_learned_from_the_ipocs_and_a_second_sender_is_not_answered() {
        let options = RsiOptions { stopped_after_s: 0.3, ..RsiOptions::default() };
        let mut robot = RsiRobot::bind("127.0.0.1:0".parse().unwrap(), "rsi:learn", options).unwrap();
        let (controller, stray) =
            (UdpSocket::bind("127.0.0.1:0").unwrap(), UdpSocket::bind("127.0.0.1:0").unwrap());
        controller.set_read_timeout(Some(std::time::Duration::from_secs(2))).unwrap();
        let mut reply = [0u8; 1024];
        // A 12 ms controller: 1036 after 1012 is one lost; 1060 after it none; the stray sender's IPOC is not
        // taken.
        for ipoc in [1000, 1012, 1036, 1048] {
            controller.send_to(&telegram(ipoc), robot.local_addr()).unwrap();
            controller.recv(&mut reply).unwrap();
            if ipoc == 1012 {
                stray.send_to(&telegram(99_999), robot.local_addr()).unwrap();
            }
        }
        let mut seen = Vec::new();
        while let Some(state) = robot.next_state().unwrap() {
            seen.push(state.seq);
        }
        assert_eq!(seen, [1000, 1012, 1036, 1048]);
        let report = robot.link_report().unwrap();
        assert_eq!(
            (report.counts.get("lost"), report.counts.get("foreign_telegrams")),
            (Some(&1), Some(&1)),
            "{report:?}"
        );
    }

    #[test]
    fn no_controller_is_a_clear_error_and_a_port_in_use_too() {
        let options = RsiOptions { first_timeout_s: 0.2, ..RsiOptions::default() };
        let mut robot = RsiRobot::bind("127.0.0.1:0".parse().unwrap(), "rsi:quiet", options.clone()).unwrap();
        let e = robot.next_state().unwrap_err().to_string();
        assert!(e.contains("rsi:quiet") && e.contains("no RSI telegram"), "{e}");
        let taken = UdpSocket::bind("127.0.0.1:0").unwrap();
        let e = RsiRobot::bind(taken.local_addr().unwrap(), "rsi:taken", options).err().unwrap().to_string();
        assert!(e.contains("cannot listen"), "{e}");
    }
}
