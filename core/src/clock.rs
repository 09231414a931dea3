//! The host's clock: the monotonic clock every process on the host shares (`CLOCK_MONOTONIC` on Linux), so
//! that a frame stamped by one process (a camera bridge writing `frames.csv`, `millpose serve`) and a robot
//! telegram received by another (`millpose record`) are on one time axis. It never jumps with NTP or the
//! wall clock; its zero is the host's boot.

/// The host's monotonic time, s.
pub fn host_now_s() -> f64 {
    let t = rustix::time::clock_gettime(rustix::time::ClockId::Monotonic);
    t.tv_sec as f64 + t.tv_nsec as f64 * 1e-9
}

/// The host's monotonic time, integer ns (as files carry it).
pub fn host_now_ns() -> i64 {
    let t = rustix::time::clock_gettime(rustix::time::ClockId::Monotonic);
    t.tv_sec.saturating_mul(1_000_000_000).saturating_add(t.tv_nsec)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_host_clock_moves_forward_and_its_two_forms_agree() {
        let (a, b) = (host_now_ns(), host_now_s());
        let c = host_now_ns();
        assert!(a <= c && a > 0);
        assert!((b - a as f64 * 1e-9).abs() < 0.1, "{a} {b}");
    }
}
