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
            let fields: Vec<&str> = line.split(',').map(str::trim).collect();
            if fields.len() != header.len() {
                return Err(at(format!("{} fields, expected {}", fields.len(), header.len())));
            }
            let int = |i: usize| -> Result<i64> {
                fields[i].parse::<i64>().map_err(|_| {
                    at(format!("{} `{}` is not an integer", header[i], crate::limits::shown(fields[i])))
                })
            };
            let index =
                usize::try_from(int(0)?).map_err(|_| at(format!("index {} is negative", fields[0])))?;
            let exposure_us =
                fields[3].parse::<f64>().ok().filter(|e| e.is_finite() && *e >= 0.0).ok_or_else(|| {
                    at(format!("exposure_us `{}` is not a duration", crate::limits::shown(fields[3])))
                })?;
            if let Some(last) = rows.last()
                && index <= last.index
            {
                return Err(at(format!("frame index {index} does not follow {}", last.index)));
            }
            let (device_ts_ns, host_ts_ns) = (int(1)?, int(2)?);
            check_order(name, &format!("frame {index}"), &mut previous, seconds(host_ts_ns))?;
            let file = if has_file {
                dir.join(fields[4])
            } else {
                by_index.get(&index).cloned().ok_or_else(|| {
                    at(format!(
                        "no image file for frame {index} in {} (name it with the index, e.g. {index:06}.png)",
                        dir.display()
                    ))
                })?
            };
            rows.push(Row { index, device_ts_ns, host_ts_ns, exposure_us, file });
        }
        if rows.is_empty() {
            return Err(bad(format!("{} lists no frames", csv.display())));
        }
        Ok(Self { name: name.to_string(), rows, next: 0 })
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

/// Writes `frames.csv` rows for frames saved as `frame_{index:06}.png` (what `record`'s tests and users'
/// converters write): the header, then one line per frame.
pub fn frames_csv(frames: &[(usize, i64, i64, f64)]) -> String {
    let mut out = String::from("index,device_ts_ns,host_ts_ns,exposure_us,file\n");
    for (index, device, host, exposure) in frames {
        out.push_str(&format!("{index},{device},{host},{exposure},frame_{index:06}.png\n"));
    }
    out
}
