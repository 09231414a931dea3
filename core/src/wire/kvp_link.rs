//! `kvp:HOST[:PORT]`: the robot's joint angles, flange pose and torques read through KukaVarProxy
//! ([`super::kvp`]) in a loop, as fast as the proxy answers.
//!
//! Rounds start at most every [`KvpOptions::period_s`] (4 ms by default: the controller's interpolation
//! cycle, faster than which its values do not change; a real proxy takes longer than that to answer, so the
//! loop runs as fast as it answers). Each round sends its reads at once (pipelined; the answers are matched
//! by id): `$AXIS_ACT` (deg), `$POS_ACT` (the flange's pose: X, Y, Z mm, A, B, C deg; left out where the
//! read fails) and `$TORQUE_AXIS_ACT` (N m; read whole as an axis structure, or, where the controller
//! answers that with an error or a number, as `$TORQUE_AXIS_ACT[1]` .. `[6]`). A round's message is stamped
//! with the host time of the torques' answer (`time_s`); the proxy carries no controller time, so
//! `device_time_s` is the middle of request and answer. A keep-alive read ([`super::kvp::PING`]) goes out
//! with the round once a second.
//!
//! Counters: `rounds`, `failed_reads` (the proxy answered with status 0), `unanswered_rounds` (no torques in the round: none delivered), `timeouts` (no answer within
//! [`KvpOptions::answer_timeout_s`]), `disconnects`, `reconnects`, `malformed` (an answer that breaks the
//! framing or is no KRL value), `pings`; times: `round_trip_*`. The stream ends when the proxy stays away
//! longer than [`KvpOptions::reconnect_s`] after a disconnect.

use std::io::{Read, Write};
use std::net::{SocketAddr, TcpStream};
use std::time::{Duration, Instant};

use super::krl;
use super::kvp::{Answer, Framer, PING, Request};
use super::pump::{Link, Pump};
use crate::clock::host_now_s;
use crate::recording::JOINTS;
use crate::sources::{LinkReport, RobotState, RobotStream};

/// The default KukaVarProxy port.
pub const DEFAULT_PORT: u16 = 7000;

/// How the client waits.
#[derive(Clone, Debug)]
pub struct KvpOptions {
    /// How long the first connection may take, s.
    pub connect_timeout_s: f64,
    /// How long to try again after a disconnect before the stream ends, s.
    pub reconnect_s: f64,
    /// How long a round's answers may take, s.
    pub answer_timeout_s: f64,
    /// The shortest time between the starts of two rounds, s.
    pub period_s: f64,
}

impl Default for KvpOptions {
    fn default() -> Self {
        Self { connect_timeout_s: 10.0, reconnect_s: 5.0, answer_timeout_s: 2.0, period_s: 0.004 }
    }
}

/// The robot read through KukaVarProxy.
pub struct KvpRobot {
    pump: Pump<RobotState>,
}

impl KvpRobot {
    /// Starts reading from the proxy at `addr`; `name` is the URI.
    pub fn connect(addr: SocketAddr, name: &str, options: KvpOptions) -> crate::Result<Self> {
        let pump = Pump::spawn(name, 4096, move |link| run(link, addr, &options))?;
        Ok(Self { pump })
    }
}

impl RobotStream for KvpRobot {
    fn next_state(&mut self) -> crate::Result<Option<RobotState>> {
        self.pump.next_message()
    }

    fn link_report(&self) -> Option<LinkReport> {
        Some(self.pump.report())
    }
}

/// How `$TORQUE_AXIS_ACT` is read.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum TorqueRead {
    Whole,
    ByAxis,
}

struct Session {
    stream: TcpStream,
    framer: Framer,
    next_id: u16,
}

fn connect(addr: SocketAddr, within_s: f64, link: &Link<RobotState>) -> Option<Session> {
    let stream = link.connect_tcp(addr, within_s)?;
    Some(Session { stream, framer: Framer::default(), next_id: 1 })
}

fn run(link: &Link<RobotState>, addr: SocketAddr, options: &KvpOptions) -> Result<(), String> {
    let Some(mut session) = connect(addr, options.connect_timeout_s, link) else {
        if link.stopped() {
            return Ok(());
        }
        return Err(format!(
            "no KukaVarProxy answers at {addr} within {} s: is KukaVarProxy running on the controller, and \
             its port ({DEFAULT_PORT} unless changed) open in the controller's firewall?",
            options.connect_timeout_s
        ));
    };
    let mut mode = TorqueRead::Whole;
    let mut seq = 0u64;
    let mut last_ping = Instant::now();
    let period = Duration::from_secs_f64(options.period_s);
    let mut last_state = Instant::now();
    let mut round_start = Instant::now();
    while !link.stopped() {
        let next = round_start + period;
        if let Some(wait) = next.checked_duration_since(Instant::now()) {
            std::thread::sleep(wait);
        }
        round_start = Instant::now();
        let ping = last_ping.elapsed() >= Duration::from_secs(1);
        match round(&mut session, mode, ping, options, link) {
            Ok(Round::State { torques, joints_deg, flange_mm_deg, t_request, t_answer }) => {
                if ping {
                    last_ping = Instant::now();
                    link.count("pings", 1);
                }
                link.time("round_trip", t_answer - t_request);
                link.count("rounds", 1);
                let joints_rad = joints_deg.map(|j| j.map(f64::to_radians));
                let state = RobotState {
                    seq,
                    time_s: t_answer,
                    device_time_s: 0.5 * (t_request + t_answer),
                    torques_nm: torques,
                    joints_rad,
                    flange_mm_deg,
                };
                seq += 1;
                last_state = Instant::now();
                if !link.deliver(state) {
                    return Ok(());
                }
            }
            Ok(Round::Unanswered) => {
                link.count("unanswered_rounds", 1);
                // A proxy that answers but never with torques would leave the reader waiting for ever.
                if last_state.elapsed().as_secs_f64() > options.connect_timeout_s {
                    return Err(format!(
                        "the proxy at {addr} answers, but not $TORQUE_AXIS_ACT, for {} s: is the robot's \
                         controller running, and is the variable readable on this KSS?",
                        options.connect_timeout_s
                    ));
                }
                std::thread::sleep(Duration::from_millis(10));
            }
            Ok(Round::SwitchToAxes(why)) => {
                link.note(format!("$TORQUE_AXIS_ACT read whole {why}: reading $TORQUE_AXIS_ACT[1]..[6]"));
                mode = TorqueRead::ByAxis;
            }
            Err(Broken::Failed(why)) => return Err(why),
            Err(Broken::Link(why)) => {
                link.count("disconnects", 1);
                link.note(format!("at {:.3} s (host): {why}", host_now_s()));
                match connect(addr, options.reconnect_s, link) {
                    Some(s) => {
                        session = s;
                        link.count("reconnects", 1);
                    }
                    None if link.stopped() => return Ok(()),
                    None => {
                        link.note(format!(
                            "the stream ended: no proxy at {addr} within {} s of the disconnect",
                            options.reconnect_s
                        ));
                        return Ok(());
                    }
                }
            }
        }
    }
    Ok(())
}

enum Round {
    State {
        torques: [f64; JOINTS],
        joints_deg: Option<[f64; JOINTS]>,
        flange_mm_deg: Option<[f64; 6]>,
        t_request: f64,
        t_answer: f64,
    },
    SwitchToAxes(String),
    /// The proxy failed the reads (the controller has no value yet): nothing this round.
    Unanswered,
}

enum Broken {
    /// The connection is unusable: reconnect.
    Link(String),
    /// The proxy answers, but not with what a KRC4 would: the stream fails.
    Failed(String),
}

fn round(
    s: &mut Session,
    mode: TorqueRead,
    ping: bool,
    options: &KvpOptions,
    link: &Link<RobotState>,
) -> Result<Round, Broken> {
    // $AXIS_ACT, $POS_ACT, then the torques (whole or by axis), then the keep-alive.
    const TORQUES_AT: usize = 2;
    const WHOLE: [&str; 4] = ["$AXIS_ACT", "$POS_ACT", "$TORQUE_AXIS_ACT", PING];
    const BY_AXIS: [&str; 9] = [
        "$AXIS_ACT",
        "$POS_ACT",
        "$TORQUE_AXIS_ACT[1]",
        "$TORQUE_AXIS_ACT[2]",
        "$TORQUE_AXIS_ACT[3]",
        "$TORQUE_AXIS_ACT[4]",
        "$TORQUE_AXIS_ACT[5]",
        "$TORQUE_AXIS_ACT[6]",
        PING,
    ];
    let all: &[&str] = match mode {
        TorqueRead::Whole => &WHOLE,
        TorqueRead::ByAxis => &BY_AXIS,
    };
    let names = &all[..all.len() - usize::from(!ping)];
    let mut ids = Vec::with_capacity(names.len());
    let mut bytes = Vec::new();
    for name in names {
        let request = Request::read(s.next_id, name);
        ids.push(s.next_id);
        s.next_id = s.next_id.wrapping_add(1);
        bytes.extend(request.encode().map_err(Broken::Failed)?);
    }
    let t_request = host_now_s();
    s.stream.write_all(&bytes).map_err(|e| Broken::Link(format!("sending the reads: {e}")))?;
    let mut answers: Vec<Option<(Answer, f64)>> = vec![None; names.len()];
    let deadline = Instant::now() + Duration::from_secs_f64(options.answer_timeout_s);
    let mut buffer = [0u8; 4096];
    while answers.iter().any(Option::is_none) {
        while let Some(message) = s.framer.next_message() {
            let answer = Answer::decode(&message).map_err(|e| {
                link.count("malformed", 1);
                Broken::Link(format!("an answer that is not KukaVarProxy's: {e}"))
            })?;
            let slot = ids.iter().position(|&id| id == answer.id);
            match slot.and_then(|i| answers.get_mut(i)) {
                Some(a @ None) => *a = Some((answer, host_now_s())),
                _ => link.count("unexpected_answers", 1),
            }
        }
        if answers.iter().all(Option::is_some) {
            break;
        }
        if Instant::now() > deadline {
            link.count("timeouts", 1);
            return Err(Broken::Link(format!("no answer within {} s", options.answer_timeout_s)));
        }
        match s.stream.read(&mut buffer) {
            Ok(0) => return Err(Broken::Link("the proxy closed the connection".to_string())),
            Ok(n) => s.framer.push(&buffer[..n]),
            Err(e) if matches!(e.kind(), std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut) => {}
            Err(e) => return Err(Broken::Link(format!("reading the answers: {e}"))),
        }
    }
    let answers: Vec<(Answer, f64)> = answers.into_iter().flatten().collect();
    let value = |i: usize| -> Result<Option<krl::KrlValue>, Broken> {
        let (answer, _) = &answers[i];
        if !answer.ok {
            link.count("failed_reads", 1);
            return Ok(None);
        }
        krl::parse(&answer.value).map(Some).map_err(|e| {
            link.count("malformed", 1);
            Broken::Failed(format!("{} answered {}: {e}", names[i], crate::limits::shown(&answer.value)))
        })
    };
    let joints = value(0)?;
    let joints_deg = joints
        .as_ref()
        .map(|v| krl::axes(v).map_err(|e| Broken::Failed(format!("$AXIS_ACT: {e}"))))
        .transpose()?;
    // $POS_ACT: X, Y, Z, A, B, C of the E6POS structure (a controller that fails the read leaves it out).
    let flange_mm_deg = match value(1)? {
        Some(v) => {
            let mut out = [0.0; 6];
            for (x, name) in out.iter_mut().zip(["X", "Y", "Z", "A", "B", "C"]) {
                *x = v.field(name).and_then(krl::KrlValue::number).filter(|x| x.is_finite()).ok_or_else(
                    || {
                        Broken::Failed(format!(
                            "$POS_ACT has no number {name} (expected {{E6POS: X .., C ..}})"
                        ))
                    },
                )?;
            }
            Some(out)
        }
        None => None,
    };
    let (torques, t_answer) = match mode {
        TorqueRead::Whole => {
            let t = answers[TORQUES_AT].1;
            match value(TORQUES_AT)? {
                Some(v @ krl::KrlValue::Struct { .. }) => {
                    (krl::axes(&v).map_err(|e| Broken::Failed(format!("$TORQUE_AXIS_ACT: {e}")))?, t)
                }
                Some(_) => return Ok(Round::SwitchToAxes("gave a number, not a structure".to_string())),
                // The proxy answers $AXIS_ACT but not the whole torque variable: read it by axis.
                None if joints.is_some() => return Ok(Round::SwitchToAxes("failed".to_string())),
                None => return Ok(Round::Unanswered),
            }
        }
        TorqueRead::ByAxis => {
            let mut torques = [0.0; JOINTS];
            for (j, t) in torques.iter_mut().enumerate() {
                match value(TORQUES_AT + j)? {
                    Some(v) => {
                        *t = v.number().ok_or_else(|| {
                            Broken::Failed(format!("$TORQUE_AXIS_ACT[{}] is not a number", j + 1))
                        })?;
                    }
                    None => return Ok(Round::Unanswered),
                }
            }
            (torques, answers[TORQUES_AT + JOINTS - 1].1)
        }
    };
    Ok(Round::State { torques, joints_deg, flange_mm_deg, t_request, t_answer })
}

#[cfg(test)]
mod tests {
    use super::super::kvp::{Answer, Framer, Request};
    use super::*;
    use std::net::TcpListener;

    /// A proxy that answers `$AXIS_ACT` and the torques by axis only (the whole read fails), closes the
    /// first connection after `close_after` answers, and serves a second one.
    fn proxy(close_after: usize) -> SocketAddr {
        let listener = TcpListener::bind("127.0.0.1:0").unwrap();
        let addr = listener.local_addr().unwrap();
        std::thread::spawn(move || {
            for (connection, limit) in [close_after, 40].into_iter().enumerate() {
                let Ok((mut s, _)) = listener.accept() else { return };
                let mut framer = Framer::default();
                let mut answered = 0;
                let mut buffer = [0u8; 512];
                while answered < limit {
                    let Ok(n) = s.read(&mut buffer) else { return };
                    if n == 0 {
                        return;
                    }
                    framer.push(&buffer[..n]);
                    while let Some(m) = framer.next_message() {
                        let r = Request::decode(&m).unwrap();
                        let (value, ok) = match r.name.as_str() {
                            "$AXIS_ACT" => {
                                (krl::format_axes("E6AXIS", &[0.0, -90.0, 90.0, 0.0, 0.0, 0.0], 6), true)
                            }
                            "$TORQUE_AXIS_ACT" => (String::new(), false),
                            "$POS_ACT" => (
                                "{E6POS: X 1200.5, Y -3.0, Z 1500.0, A 0.0, B 90.0, C 0.0, S 6, T 27}"
                                    .to_string(),
                                true,
                            ),
                            "PING" => ("PONG".to_string(), true),
                            n => (format!("{}.5", connection * 100 + n.as_bytes()[17] as usize - 48), true),
                        };
                        let a = Answer { id: r.id, mode: 0, value, ok }.encode().unwrap();
                        s.write_all(&a).unwrap();
                        answered += 1;
                    }
                }
            }
        });
        addr
    }

    #[test]
    fn reads_in_rounds_falls_back_to_axis_reads_and_reconnects() {
        let addr = proxy(30);
        let options = KvpOptions { reconnect_s: 0.5, ..KvpOptions::default() };
        let mut robot = KvpRobot::connect(addr, "kvp:test", options).unwrap();
        let mut states = Vec::new();
        while let Some(s) = robot.next_state().unwrap() {
            states.push(s);
        }
        // The first connection's 30 answers make at least 3 rounds, the second's 40 at least 4.
        assert!(states.len() >= 6, "{}", states.len());
        assert_eq!(states[0].torques_nm, [1.5, 2.5, 3.5, 4.5, 5.5, 6.5]);
        assert!((states[0].joints_rad.unwrap()[1] + std::f64::consts::FRAC_PI_2).abs() < 1e-9);
        assert_eq!(states[0].flange_mm_deg, Some([1200.5, -3.0, 1500.0, 0.0, 90.0, 0.0]));
        assert!(states.iter().any(|s| s.torques_nm[0] == 101.5), "the second connection's values");
        assert!(states.windows(2).all(|w| w[1].time_s >= w[0].time_s && w[1].seq == w[0].seq + 1));
        assert!(states.iter().all(|s| s.device_time_s <= s.time_s));
        let report = robot.link_report().unwrap();
        assert_eq!(report.counts["reconnects"], 1, "{report:?}");
        assert!(report.counts["disconnects"] >= 2, "{report:?}");
        assert!(report.notes.iter().any(|n| n.contains("[1]..[6]")), "{report:?}");
        assert!(report.times_ms.contains_key("round_trip_p99_ms"));
    }

    #[test]
    fn no_proxy_is_a_clear_error() {
        let free = TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap();
        let options = KvpOptions { connect_timeout_s: 0.3, ..KvpOptions::default() };
        let mut robot = KvpRobot::connect(free, "kvp:none", options).unwrap();
        let e = robot.next_state().unwrap_err().to_string();
        assert!(e.contains("kvp:none") && e.contains("no KukaVarProxy answers"), "{e}");
    }
}
