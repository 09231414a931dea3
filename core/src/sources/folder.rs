//! `folder:DIR`: camera frames as image files (PNG or TIFF, 8 or 16 bit, grey or colour) with `frames.csv`:
//!
//! ```text
//! index,device_ts_ns,host_ts_ns,exposure_us[,file]
//! 0,1000000,1090000,2000,frame_000000.png
//! ```
//!
//! One row per delivered frame, in order; an index missing from the rows is a dropped frame. Without the
//! `file` column a frame's file is the image in DIR whose name's last digits are its index
//! (`000017.png`, `frame_17.tiff`). Host times must not go backwards.
//!
//! `folder:DIR?follow` reads a folder that is still being written ([`FollowedFolder`]: a camera bridge,
//! `millpose serve --frames DIR`): it waits for `frames.csv` to appear (`wait_s`, 30 s), reads each row as
//! it is appended (the row must name its `file`, written before the row), and ends when no row has come
//! for `idle_s` (3 s). Its link report counts `frames` and `dropped` (indices skipped).

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use super::{CameraFrame, CameraSource, check_order, seconds};
use crate::image::GrayImage;
use crate::{Error, Result};

/// The name of the index file in the folder.
pub const FRAMES_CSV: &str = "frames.csv";

/// One row of `frames.csv`.
#[derive(Clone, Debug, PartialEq)]
struct Row {
    index: usize,
    device_ts_ns: i64,
    host_ts_ns: i64,
    exposure_us: f64,
    file: PathBuf,
}

/// A camera that replays a folder of frames.
#[derive(Debug)]
pub struct FolderCamera {
    name: String,
    rows: Vec<Row>,
    next: usize,
}

impl FolderCamera {
    /// Reads `dir/frames.csv` and finds every frame's file (the images are read as they are delivered).
    /// `name` is the URI, for messages.
    pub fn open(dir: &Path, name: &str) -> Result<Self> {
        let bad = |reason: String| Error::source(name, reason);
        let csv = dir.join(FRAMES_CSV);
        if !dir.is_dir() {
            return Err(bad(format!("{} is not a folder", dir.display())));
        }
        let text = crate::limits::read_text_capped(&csv, crate::limits::MAX_JSON_FILE_BYTES)
            .map_err(|e| bad(format!("cannot read the frame index: {e}")))?;
        let mut lines = text.lines().enumerate().filter(|(_, l)| !l.trim().is_empty());
        let header: Vec<&str> = match lines.next() {
            Some((_, h)) => h.split(',').map(str::trim).collect(),
            None => return Err(bad(format!("{} is empty", csv.display()))),
        };
        let expected = ["index", "device_ts_ns", "host_ts_ns", "exposure_us"];
        let has_file = match header.as_slice() {
            [a, b, c, d] if [*a, *b, *c, *d] == expected => false,
            [a, b, c, d, "file"] if [*a, *b, *c, *d] == expected => true,
            _ => {
                return Err(bad(format!(
                    "{}: header `{}`, expected `index,device_ts_ns,host_ts_ns,exposure_us` (and optionally `,file`)",
                    csv.display(),
                    crate::limits::shown(&header.join(","))
                )));
            }
        };
        let by_index = if has_file { HashMap::new() } else { images_by_index(dir).map_err(bad)? };
        let mut rows: Vec<Row> = Vec::new();
        let mut previous = None;
        for (n, line) in lines {
            let at = |reason: String| bad(format!("{} line {}: {reason}", csv.display(), n + 1));
            let row = parse_row(line, &header, dir, &by_index, rows.last().map(|r| r.index)).map_err(at)?;
            check_order(name, &format!("frame {}", row.index), &mut previous, seconds(row.host_ts_ns))?;
            rows.push(row);
        }
        if rows.is_empty() {
            return Err(bad(format!("{} lists no frames", csv.display())));
        }
        Ok(Self { name: name.to_string(), rows, next: 0 })
    }
}

/// One row of `frames.csv` (`header` its column names): its frame's file from the `file` column or else
/// from `by_index`; the index must follow `last`.
fn parse_row(
    line: &str,
    header: &[&str],
    dir: &Path,
    by_index: &HashMap<usize, PathBuf>,
    last: Option<usize>,
) -> std::result::Result<Row, String> {
    let fields: Vec<&str> = line.split(',').map(str::trim).collect();
    if fields.len() != header.len() {
        return Err(format!("{} fields, expected {}", fields.len(), header.len()));
    }
    let int = |i: usize| -> std::result::Result<i64, String> {
        fields[i]
            .parse::<i64>()
            .map_err(|_| format!("{} {} is not an integer", header[i], crate::limits::shown(fields[i])))
    };
    let index = usize::try_from(int(0)?).map_err(|_| format!("index {} is negative", fields[0]))?;
    let exposure_us = fields[3]
        .parse::<f64>()
        .ok()
        .filter(|e| e.is_finite() && *e >= 0.0)
        .ok_or_else(|| format!("exposure_us {} is not a duration", crate::limits::shown(fields[3])))?;
    if let Some(last) = last
        && index <= last
    {
        return Err(format!("frame index {index} does not follow {last}"));
    }
    let (device_ts_ns, host_ts_ns) = (int(1)?, int(2)?);
    let file = match fields.get(4) {
        Some(file) => dir.join(file),
        None => by_index.get(&index).cloned().ok_or_else(|| {
            format!(
                "no image file for frame {index} in {} (name it with the index, e.g. {index:06}.png)",
                dir.display()
            )
        })?,
    };
    Ok(Row { index, device_ts_ns, host_ts_ns, exposure_us, file })
}

/// A folder still being written: rows are read as they are appended (`folder:DIR?follow`).
#[derive(Debug)]
pub struct FollowedFolder {
    name: String,
    dir: PathBuf,
    wait_s: f64,
    idle_s: f64,
    started: std::time::Instant,
    last_row: Option<std::time::Instant>,
    offset: u64,
    partial: Vec<u8>,
    lines: std::collections::VecDeque<String>,
    header: Option<Vec<String>>,
    last_index: Option<usize>,
    previous: Option<f64>,
    frames: u64,
    dropped: u64,
}

impl FollowedFolder {
    /// Follows `dir`: waits up to `wait_s` for its frames.csv, ends after `idle_s` without a new row.
    pub fn open(dir: &Path, name: &str, wait_s: f64, idle_s: f64) -> Self {
        Self {
            name: name.to_string(),
            dir: dir.to_path_buf(),
            wait_s,
            idle_s,
            started: std::time::Instant::now(),
            last_row: None,
            offset: 0,
            partial: Vec::new(),
            lines: std::collections::VecDeque::new(),
            header: None,
            last_index: None,
            previous: None,
            frames: 0,
            dropped: 0,
        }
    }

    /// Reads what was appended since the last call; false when nothing was.
    fn read_more(&mut self) -> Result<bool> {
        use std::io::{Read, Seek};
        let csv = self.dir.join(FRAMES_CSV);
        let Ok(mut file) = std::fs::File::open(&csv) else { return Ok(false) };
        file.seek(std::io::SeekFrom::Start(self.offset))
            .map_err(|e| Error::source(&self.name, e.to_string()))?;
        let mut bytes = Vec::new();
        file.take(1 << 20).read_to_end(&mut bytes).map_err(|e| Error::source(&self.name, e.to_string()))?;
        if bytes.is_empty() {
            return Ok(false);
        }
        self.offset += bytes.len() as u64;
        self.partial.extend(bytes);
        while let Some(end) = self.partial.iter().position(|&b| b == b'\n') {
            let line: Vec<u8> = self.partial.drain(..=end).collect();
            self.lines.push_back(String::from_utf8_lossy(&line).trim().to_string());
        }
        if self.partial.len() > 4096 {
            return Err(Error::source(
                &self.name,
                format!("{}: a line longer than 4096 bytes", csv.display()),
            ));
        }
        Ok(true)
    }
}

impl CameraSource for FollowedFolder {
    fn next_frame(&mut self) -> Result<Option<CameraFrame>> {
        loop {
            while let Some(line) = self.lines.pop_front() {
                if line.is_empty() {
                    continue;
                }
                let bad = |reason: String| Error::source(&self.name, format!("{FRAMES_CSV}: {reason}"));
                let Some(header) = &self.header else {
                    let h: Vec<String> = line.split(',').map(|s| s.trim().to_string()).collect();
                    if !h.iter().map(String::as_str).eq(HEADER_WITH_FILE.split(',')) {
                        return Err(bad(format!(
                            "header {}: a followed folder's rows must name their file ({HEADER_WITH_FILE})",
                            crate::limits::shown(&line)
                        )));
                    }
                    self.header = Some(h);
                    continue;
                };
                let header: Vec<&str> = header.iter().map(String::as_str).collect();
                let row =
                    parse_row(&line, &header, &self.dir, &HashMap::new(), self.last_index).map_err(bad)?;
                check_order(
                    &self.name,
                    &format!("frame {}", row.index),
                    &mut self.previous,
                    seconds(row.host_ts_ns),
                )?;
                self.dropped += self.last_index.map_or(0, |l| (row.index - l - 1) as u64);
                self.last_index = Some(row.index);
                self.last_row = Some(std::time::Instant::now());
                self.frames += 1;
                let image = GrayImage::load(&row.file)
                    .map_err(|e| Error::source(&self.name, format!("frame {}: {e}", row.index)))?;
                return Ok(Some(CameraFrame {
                    index: row.index,
                    time_s: seconds(row.host_ts_ns),
                    device_time_s: seconds(row.device_ts_ns),
                    exposure_us: row.exposure_us,
                    image,
                }));
            }
            if self.read_more()? {
                continue;
            }
            match self.last_row {
                None if self.started.elapsed().as_secs_f64() > self.wait_s => {
                    return Err(Error::source(
                        &self.name,
                        format!(
                            "no frame listed in {} within {} s",
                            self.dir.join(FRAMES_CSV).display(),
                            self.wait_s
                        ),
                    ));
                }
                Some(t) if t.elapsed().as_secs_f64() > self.idle_s => return Ok(None),
                _ => std::thread::sleep(std::time::Duration::from_millis(10)),
            }
        }
    }

    fn link_report(&self) -> Option<super::LinkReport> {
        let mut report = super::LinkReport { source: self.name.clone(), ..super::LinkReport::default() };
        report.counts.insert("frames".to_string(), self.frames);
        report.counts.insert("dropped".to_string(), self.dropped);
        Some(report)
    }
}

/// The images in `dir` by the number their file name ends with.
fn images_by_index(dir: &Path) -> std::result::Result<HashMap<usize, PathBuf>, String> {
    let mut out = HashMap::new();
    let entries = std::fs::read_dir(dir).map_err(|e| format!("cannot list {}: {e}", dir.display()))?;
    for entry in entries.flatten() {
        let path = entry.path();
        let ext = path.extension().and_then(|e| e.to_str()).map(str::to_ascii_lowercase);
        if !matches!(ext.as_deref(), Some("png" | "tif" | "tiff")) {
            continue;
        }
        let Some(stem) = path.file_stem().and_then(|s| s.to_str()) else { continue };
        let digits: String = stem.chars().rev().take_while(char::is_ascii_digit).collect();
        let digits: String = digits.chars().rev().collect();
        if let Ok(index) = digits.parse::<usize>()
            && let Some(other) = out.insert(index, path.clone())
        {
            return Err(format!("{} and {} both end with index {index}", other.display(), path.display()));
        }
    }
    Ok(out)
}

impl CameraSource for FolderCamera {
    fn next_frame(&mut self) -> Result<Option<CameraFrame>> {
        let Some(row) = self.rows.get(self.next) else { return Ok(None) };
        self.next += 1;
        let image = GrayImage::load(&row.file)
            .map_err(|e| Error::source(&self.name, format!("frame {}: {e}", row.index)))?;
        Ok(Some(CameraFrame {
            index: row.index,
            time_s: seconds(row.host_ts_ns),
            device_time_s: seconds(row.device_ts_ns),
            exposure_us: row.exposure_us,
            image,
        }))
    }
}

/// The header of a `frames.csv` whose rows name their files (without its newline).
pub const HEADER_WITH_FILE: &str = "index,device_ts_ns,host_ts_ns,exposure_us,file";

/// The file name a frame of `index` is saved as by `frames_csv`'s writers (`serve`, tests, converters).
pub fn frame_file(index: usize) -> String {
    format!("frame_{index:06}.png")
}

/// One row of a `frames.csv` with the file column, for the frame saved as [`frame_file`] (with its newline).
pub fn frames_csv_row(index: usize, device_ts_ns: i64, host_ts_ns: i64, exposure_us: f64) -> String {
    format!("{index},{device_ts_ns},{host_ts_ns},{exposure_us},{}\n", frame_file(index))
}

/// Writes `frames.csv` rows for frames saved as `frame_{index:06}.png` (what `record`'s tests and users'
/// converters write): the header, then one line per frame.
pub fn frames_csv(frames: &[(usize, i64, i64, f64)]) -> String {
    let mut out = format!("{HEADER_WITH_FILE}\n");
    for (index, device, host, exposure) in frames {
        out.push_str(&frames_csv_row(*index, *device, *host, *exposure));
    }
    out
}
