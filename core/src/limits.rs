//! The limits on what millpose reads, in one place: every file is read through [`read_capped`] with the
//! largest size its format can sensibly have, and every size inside a file is checked against these
//! before anything is allocated for it, so a damaged, hostile or endless input (`/dev/zero`, a
//! decompression bomb, a header claiming 2^31 rows) gets an error naming the file and the limit instead of
//! exhausting memory.
//!
//! | what | limit |
//! |---|---|
//! | an image file | [`MAX_IMAGE_FILE_BYTES`]; decoded at most [`MAX_IMAGE_SIDE_PX`] a side and [`MAX_DECODED_IMAGE_BYTES`] |
//! | a camera's image | [`MIN_IMAGE_SIDE_PX`] to [`MAX_IMAGE_SIDE_PX`] a side, at most [`MAX_IMAGE_PIXELS`] |
//! | a TOML file (camera, target, scenario, model description) | [`MAX_TEXT_FILE_BYTES`] |
//! | a JSON file (recordings, detections, reports) | [`MAX_JSON_FILE_BYTES`] |
//! | a MAT-file | [`MAX_MAT_FILE_BYTES`], a matrix at most [`MAX_MAT_ROWS`] rows, inflated at most [`MAX_MAT_FILE_BYTES`] |
//! | a model's weights | [`MAX_WEIGHTS_FILE_BYTES`] |
//! | a simulated run | [`MAX_DURATION_S`] of machining |
//! | a name that becomes a file name | [`MAX_NAME_CHARS`] characters of `A-Z a-z 0-9 . _ -`, not starting with `.` |
//! | a target's corners | within [`MAX_TARGET_EXTENT_M`] of its origin |

use std::io::Read;
use std::path::Path;

use crate::{Error, Result};

/// Largest image file read, bytes.
pub const MAX_IMAGE_FILE_BYTES: u64 = 512 << 20;
/// Largest decoded image, bytes (a guard against decompression bombs).
pub const MAX_DECODED_IMAGE_BYTES: u64 = 512 << 20;
/// Largest image side, pixels (files and cameras).
pub const MAX_IMAGE_SIDE_PX: u32 = 16384;
/// Smallest image side of a camera, pixels: a marker needs a few dozen pixels to be read.
pub const MIN_IMAGE_SIDE_PX: u32 = 16;
/// Most pixels of a camera's image (a 50-megapixel sensor; the renderer's and detector's buffers are a few
/// bytes a pixel).
pub const MAX_IMAGE_PIXELS: u64 = 50_000_000;
/// Largest TOML file read, bytes (a 40-marker target is 10 KB).
pub const MAX_TEXT_FILE_BYTES: u64 = 16 << 20;
/// Largest JSON file read, bytes (the detections of 100 000 images with ten markers each are 150 MB).
pub const MAX_JSON_FILE_BYTES: u64 = 256 << 20;
/// Largest MAT-file read, and the most bytes a compressed matrix may inflate to.
pub const MAX_MAT_FILE_BYTES: u64 = 256 << 20;
/// Most rows of a dataset matrix: 55 hours at 10 Hz, 5.5 hours at 100 Hz (the paper's longest is 83 153).
pub const MAX_MAT_ROWS: usize = 2_000_000;
/// The largest record read from an MCAP recording: a message holding the largest image
/// ([`MAX_IMAGE_PIXELS`] mono8, 67 MB in base64) with its JSON fields. A length field beyond it is a
/// broken file, refused before anything is allocated for it.
pub const MAX_MCAP_RECORD_BYTES: usize = 96 << 20;
/// Largest model weights file read, bytes.
pub const MAX_WEIGHTS_FILE_BYTES: u64 = 256 << 20;
/// Longest simulated run, s (the paper's longest recording is 8 315 s).
pub const MAX_DURATION_S: f64 = 10_000.0;
/// Longest name that becomes part of a file name (a scenario's).
pub const MAX_NAME_CHARS: usize = 100;
/// How far a target's corners may lie from its origin, m.
pub const MAX_TARGET_EXTENT_M: f64 = 10.0;
/// Most characters of a value read from a file that an error message quotes.
pub const SHOWN_CHARS: usize = 60;
/// Most characters of a parser's message (which may quote the input) that an error carries.
pub const MAX_MESSAGE_CHARS: usize = 400;

/// A value read from a file as an error message quotes it: in backticks, control characters escaped, cut
/// at [`SHOWN_CHARS`] characters with its length said, so that a hostile file's 5 000-character name or a
/// binary blob does not fill the screen.
pub fn shown(value: &str) -> String {
    let n = value.chars().count();
    let mut out = String::from("`");
    for c in value.chars().take(SHOWN_CHARS) {
        if c.is_control() {
            out.extend(c.escape_default());
        } else {
            out.push(c);
        }
    }
    if n > SHOWN_CHARS {
        out.push_str(&format!("...` ({n} characters)"));
    } else {
        out.push('`');
    }
    out
}

/// How a list of names read from a file differs from the `expected` one: the first name that differs, or
/// the counts.
pub fn shown_names(found: &[String], expected: &[&str]) -> String {
    match found.iter().zip(expected).position(|(f, e)| f != e) {
        Some(k) => format!("name {} is {} where `{}` was expected", k + 1, shown(&found[k]), expected[k]),
        None => {
            format!("{} names where {} were expected ({})", found.len(), expected.len(), expected.join(", "))
        }
    }
}

/// A parser's message cut at [`MAX_MESSAGE_CHARS`] characters.
pub fn capped(message: &str) -> String {
    let n = message.chars().count();
    if n <= MAX_MESSAGE_CHARS {
        return message.to_string();
    }
    let head: String = message.chars().take(MAX_MESSAGE_CHARS).collect();
    format!("{head}... ({n} characters)")
}

/// The bytes of `path`, at most `max_bytes` of them (an error naming the file and the limit beyond).
pub fn read_capped(path: &Path, max_bytes: u64) -> Result<Vec<u8>> {
    let file = std::fs::File::open(path).map_err(|e| Error::io(path, e))?;
    let mut bytes = Vec::new();
    file.take(max_bytes + 1).read_to_end(&mut bytes).map_err(|e| Error::io(path, e))?;
    if bytes.len() as u64 > max_bytes {
        return Err(Error::TooLarge { path: path.to_path_buf(), limit_bytes: max_bytes });
    }
    Ok(bytes)
}

/// The text of `path` (UTF-8), at most `max_bytes` of it.
pub fn read_text_capped(path: &Path, max_bytes: u64) -> Result<String> {
    let bytes = read_capped(path, max_bytes)?;
    String::from_utf8(bytes).map_err(|e| {
        Error::config(
            path.display().to_string(),
            format!("not UTF-8 text (byte {})", e.utf8_error().valid_up_to()),
        )
    })
}

/// A TOML error without the echo of the offending line (which can be a whole file on one line): its
/// message and where, `line L, column C`.
pub fn toml_error(error: &toml::de::Error, text: &str) -> String {
    let message = capped(error.message().trim());
    match error.span() {
        Some(span) => {
            let before = &text[..span.start.min(text.len())];
            let line = before.matches('\n').count() + 1;
            let column = before.rsplit('\n').next().map_or(0, |l| l.chars().count()) + 1;
            format!("line {line}, column {column}: {message}")
        }
        None => message,
    }
}

/// Checks that `name` can become part of a file name: 1 to [`MAX_NAME_CHARS`] characters of `A-Z a-z 0-9
/// . _ -`, not starting with `.` (so no path separators, no `..`, nothing hidden).
pub fn check_file_name(name: &str) -> std::result::Result<(), String> {
    let chars = name.chars().count();
    if chars == 0 || chars > MAX_NAME_CHARS {
        return Err(format!("is {chars} characters; a name has 1 to {MAX_NAME_CHARS}"));
    }
    if name.starts_with('.') || !name.chars().all(|c| c.is_ascii_alphanumeric() || "._-".contains(c)) {
        let shown: String = name.chars().take(40).collect();
        return Err(format!(
            "`{shown}` can not be part of a file name: use letters, digits, `.`, `_` and `-`, not starting with `.`"
        ));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, reason = "tests fail loudly")]
    use super::*;

    #[test]
    fn endless_files_are_refused_at_the_limit() {
        let error = read_capped(Path::new("/dev/zero"), 1 << 20).unwrap_err().to_string();
        assert!(error.contains("/dev/zero") && error.contains("1048576"), "{error}");
        let dir = tempfile::tempdir().unwrap();
        let small = dir.path().join("a.txt");
        std::fs::write(&small, "hello").unwrap();
        assert_eq!(read_text_capped(&small, 5).unwrap(), "hello");
        assert!(read_capped(&small, 4).is_err());
    }

    #[test]
    fn toml_errors_say_where_without_echoing_the_line() {
        let long = format!("name = \"{}\"\nx = [1, 2", "a".repeat(300_000));
        let error = toml::from_str::<toml::Table>(&long).unwrap_err();
        let message = toml_error(&error, &long);
        assert!(
            message.len() < 300 && message.starts_with("line 2"),
            "{}",
            &message[..message.len().min(300)]
        );
    }

    #[test]
    fn values_from_files_are_quoted_short_and_escaped() {
        assert_eq!(shown("tau1"), "`tau1`");
        assert_eq!(shown("a\u{0}b\n"), "`a\\u{0}b\\n`");
        let long = shown(&"n".repeat(5000));
        assert!(long.len() < 100 && long.ends_with("(5000 characters)"), "{long}");
        let names = ["Tx".to_string(), "n".repeat(5000)];
        let message = shown_names(&names, &["Tx", "Ty"]);
        assert!(message.starts_with("name 2 is `nnn") && message.len() < 150, "{message}");
        assert!(shown_names(&names[..1], &["Tx", "Ty"]).starts_with("1 names where 2"));
        assert!(capped(&"x".repeat(10_000)).len() < 450);
    }

    #[test]
    fn names_that_would_leave_a_folder_are_refused() {
        assert!(check_file_name("milling-1").is_ok());
        assert!(check_file_name("m_2.v3").is_ok());
        for bad in ["../../tmp/x", "a/b", ".hidden", "", "a b", "x\\y", &"n".repeat(101)] {
            assert!(check_file_name(bad).is_err(), "{bad}");
        }
    }
}
