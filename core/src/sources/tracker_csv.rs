//! `csv:FILE`: laser tracker measurements of the tool in the fixed base frame, one per line:
//!
//! ```text
//! meas_id,device_ts_ns,host_ts_ns,x_mm,y_mm,z_mm,qw,qx,qy,qz,status
//! 0,0,1500000,2101.25,-30.5,1250.0,0.0,1.0,0.0,0.0,ok
//! ```
//!
//! `status` is `ok` or `invalid` (or the tracker's integer code: 0 is ok, anything else invalid). The
//! quaternion must be of unit length to 1e-3 (it is normalised); host times must not go backwards.

use std::path::Path;

use super::{
    TrackerMeasurement, TrackerStatus, TrackerStream, check_order, mm_quaternion, nanoseconds,
    pose_from_mm_quaternion, seconds,
};
use crate::{Error, Result};

/// The header line.
pub const HEADER: &str = "meas_id,device_ts_ns,host_ts_ns,x_mm,y_mm,z_mm,qw,qx,qy,qz,status";

/// Tracker measurements read from a CSV file.
#[derive(Debug)]
pub struct CsvTracker {
    measurements: std::vec::IntoIter<TrackerMeasurement>,
}

impl CsvTracker {
    /// Reads and checks the whole file; `name` is the URI, for messages.
    pub fn open(path: &Path, name: &str) -> Result<Self> {
        let bad = |reason: String| Error::source(name, reason);
        let text = crate::limits::read_text_capped(path, crate::limits::MAX_JSON_FILE_BYTES)
            .map_err(|e| bad(format!("cannot read: {e}")))?;
        let mut lines = text.lines().enumerate().filter(|(_, l)| !l.trim().is_empty());
        match lines.next() {
            Some((_, h)) if h.split(',').map(str::trim).eq(HEADER.split(',')) => {}
            Some((_, h)) => {
                return Err(bad(format!("header {}, expected `{HEADER}`", crate::limits::shown(h))));
            }
            None => return Err(bad("empty file".to_string())),
        }
        let mut out = Vec::new();
        let mut previous = None;
        for (n, line) in lines {
            let m = parse_row(line).map_err(|reason| bad(format!("line {}: {reason}", n + 1)))?;
            check_order(name, &format!("line {}", n + 1), &mut previous, m.time_s)?;
            out.push(m);
        }
        if out.is_empty() {
            return Err(bad("no measurements".to_string()));
        }
        Ok(Self { measurements: out.into_iter() })
    }
}

/// One row (without its newline): the measurement, its `time_s` the row's `host_ts_ns`.
pub fn parse_row(line: &str) -> std::result::Result<TrackerMeasurement, String> {
    let fields: Vec<&str> = line.split(',').map(str::trim).collect();
    if fields.len() != 11 {
        return Err(format!("{} fields, expected 11 ({HEADER})", fields.len()));
    }
    let names: Vec<&str> = HEADER.split(',').collect();
    let int = |i: usize| -> std::result::Result<i64, String> {
        fields[i]
            .parse::<i64>()
            .map_err(|_| format!("{} {} is not an integer", names[i], crate::limits::shown(fields[i])))
    };
    let num =
        |i: usize| -> std::result::Result<f64, String> {
            fields[i].parse::<f64>().ok().filter(|v| v.is_finite()).ok_or_else(|| {
                format!("{} {} is not a finite number", names[i], crate::limits::shown(fields[i]))
            })
        };
    let meas_id = u64::try_from(int(0)?).map_err(|_| "meas_id is negative".to_string())?;
    let (device_ts_ns, host_ts_ns) = (int(1)?, int(2)?);
    let fb_from_tool =
        pose_from_mm_quaternion([num(3)?, num(4)?, num(5)?], [num(6)?, num(7)?, num(8)?, num(9)?])?;
    let status = match fields[10] {
        "ok" | "OK" | "0" => TrackerStatus::Ok,
        "invalid" | "INVALID" => TrackerStatus::Invalid,
        s if s.parse::<i64>().is_ok() => TrackerStatus::Invalid,
        s => {
            return Err(format!(
                "status {}, expected ok, invalid or an integer code",
                crate::limits::shown(s)
            ));
        }
    };
    Ok(TrackerMeasurement {
        meas_id,
        time_s: seconds(host_ts_ns),
        device_time_s: seconds(device_ts_ns),
        fb_from_tool,
        status,
    })
}

impl TrackerStream for CsvTracker {
    fn next_measurement(&mut self) -> Result<Option<TrackerMeasurement>> {
        Ok(self.measurements.next())
    }
}

/// One CSV line for `m` (without the newline), the way [`CsvTracker`] reads it.
pub fn line(m: &TrackerMeasurement) -> String {
    let (p, q) = mm_quaternion(&m.fb_from_tool);
    format!(
        "{},{},{},{:?},{:?},{:?},{:?},{:?},{:?},{:?},{}",
        m.meas_id,
        nanoseconds(m.device_time_s),
        nanoseconds(m.time_s),
        p[0],
        p[1],
        p[2],
        q[0],
        q[1],
        q[2],
        q[3],
        m.status.name()
    )
}
