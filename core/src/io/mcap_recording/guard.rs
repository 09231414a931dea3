//! A check of a recording's records outside its chunks before the mcap crate parses them: the crate
//! allocates what a string's or a map's length field says, so a broken length in a header, schema or
//! channel record would take the process down instead of being an error. Each record's length fields must
//! fit inside the record. Records inside chunks are protected by the chunk's CRC, checked before any of
//! them is parsed: a chunk without one is refused.

use std::io::{Read, Seek, SeekFrom};
use std::path::Path;

/// The file's magic.
const MAGIC: &[u8; 8] = b"\x89MCAP0\r\n";

/// Checks the records outside the chunks of the file at `path`, up to the first whole-file problem a
/// reader reports itself (a cut end, a bad magic): `Err` says which record is broken.
pub fn check_records(path: &Path) -> Result<(), String> {
    let mut file = std::fs::File::open(path).map_err(|e| e.to_string())?;
    let mut magic = [0u8; 8];
    if file.read_exact(&mut magic).is_err() || &magic != MAGIC {
        return Ok(());
    }
    let mut at = 8u64;
    loop {
        let mut head = [0u8; 9];
        if file.read_exact(&mut head).is_err() {
            return Ok(());
        }
        let opcode = head[0];
        let length =
            u64::from_le_bytes([head[1], head[2], head[3], head[4], head[5], head[6], head[7], head[8]]);
        let body_at = at + 9;
        // A chunk must carry its CRC (the reader checks it before parsing the chunk's records; a chunk with
        // none would reach the parser unchecked). millpose writes one for every chunk.
        if opcode == 0x06 && length >= 28 {
            let mut start = [0u8; 28];
            if file.read_exact(&mut start).is_err() {
                return Ok(());
            }
            if start[24..28] == [0, 0, 0, 0] {
                return Err(format!("the chunk at byte {at} has no CRC: its records cannot be checked"));
            }
            if file.seek(SeekFrom::Current(i64::try_from(length - 28).unwrap_or(i64::MAX))).is_err() {
                return Ok(());
            }
        } else if matches!(opcode, 0x05..=0x07) || length > crate::limits::MAX_MCAP_RECORD_BYTES as u64 {
            // Messages and message indexes (no strings) are skipped over, as is what is too long to parse.
            if file.seek(SeekFrom::Current(i64::try_from(length).unwrap_or(i64::MAX))).is_err() {
                return Ok(());
            }
        } else {
            let mut body = vec![0u8; length as usize];
            if file.read_exact(&mut body).is_err() {
                return Ok(());
            }
            check(opcode, &body)
                .map_err(|e| format!("the record at byte {at} (opcode 0x{opcode:02x}): {e}"))?;
            if opcode == 0x02 {
                return Ok(());
            }
        }
        at = body_at.saturating_add(length);
    }
}

/// A record's fields in order, each length checked against what remains.
struct Fields<'a> {
    rest: &'a [u8],
}

impl Fields<'_> {
    fn skip(&mut self, n: usize, what: &str) -> Result<(), String> {
        if self.rest.len() < n {
            return Err(format!("{what} needs {n} bytes, {} remain", self.rest.len()));
        }
        self.rest = &self.rest[n..];
        Ok(())
    }

    fn counted(&mut self, what: &str) -> Result<(), String> {
        let [a, b, c, d, ..] = *self.rest else { return Err(format!("{what}'s length is missing")) };
        self.rest = &self.rest[4..];
        let n = u32::from_le_bytes([a, b, c, d]) as usize;
        self.skip(n, what)
    }

    /// A map of strings to strings: its byte length, then pairs, each string's length inside the map.
    fn string_map(&mut self, what: &str) -> Result<(), String> {
        let [a, b, c, d, ..] = *self.rest else { return Err(format!("{what}'s length is missing")) };
        let n = u32::from_le_bytes([a, b, c, d]) as usize;
        self.rest = &self.rest[4..];
        if self.rest.len() < n {
            return Err(format!("{what} needs {n} bytes, {} remain", self.rest.len()));
        }
        let mut inner = Fields { rest: &self.rest[..n] };
        while !inner.rest.is_empty() {
            inner.counted(&format!("a key of {what}"))?;
            inner.counted(&format!("a value of {what}"))?;
        }
        self.rest = &self.rest[n..];
        Ok(())
    }

    fn counted64(&mut self, what: &str) -> Result<(), String> {
        let [a, b, c, d, e, f, g, h, ..] = *self.rest else {
            return Err(format!("{what}'s length is missing"));
        };
        self.rest = &self.rest[8..];
        let n = u64::from_le_bytes([a, b, c, d, e, f, g, h]);
        self.skip(usize::try_from(n).unwrap_or(usize::MAX), what)
    }
}

fn check(opcode: u8, body: &[u8]) -> Result<(), String> {
    let mut f = Fields { rest: body };
    match opcode {
        // Header: profile, library.
        0x01 => {
            f.counted("the profile")?;
            f.counted("the library")
        }
        // Schema: id, name, encoding, data.
        0x03 => {
            f.skip(2, "the id")?;
            f.counted("the name")?;
            f.counted("the encoding")?;
            f.counted("the data")
        }
        // Channel: id, schema id, topic, encoding, metadata (a map, its byte length first).
        0x04 => {
            f.skip(4, "the ids")?;
            f.counted("the topic")?;
            f.counted("the encoding")?;
            f.string_map("the metadata")
        }
        // Attachment: times, name, media type, data.
        0x09 => {
            f.skip(16, "the times")?;
            f.counted("the name")?;
            f.counted("the media type")?;
            f.counted64("the data")
        }
        // Attachment index: offset, length, times, data size, name, media type.
        0x0A => {
            f.skip(40, "the offsets")?;
            f.counted("the name")?;
            f.counted("the media type")
        }
        // Statistics: counts and times, then the per-channel counts (a map).
        0x0B => {
            f.skip(8 + 2 + 4 + 4 + 4 + 4 + 8 + 8, "the counts")?;
            f.counted("the channel counts")
        }
        // Metadata: name, map.
        0x0C => {
            f.counted("the name")?;
            f.string_map("the metadata")
        }
        // Metadata index: offset, length, name.
        0x0D => {
            f.skip(16, "the offsets")?;
            f.counted("the name")
        }
        // Chunk index: times, offset, length, the message index offsets (a map), then sizes and the
        // compression.
        0x08 => {
            f.skip(32, "the times and offsets")?;
            f.counted("the message index offsets")?;
            f.skip(8, "the index length")?;
            f.counted("the compression")
        }
        _ => Ok(()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_string_longer_than_its_record_is_refused() {
        let mut channel = vec![0, 0, 1, 0];
        channel.extend(5u32.to_le_bytes());
        channel.extend(b"/pose");
        channel.extend(4u32.to_le_bytes());
        channel.extend(b"json");
        channel.extend(0u32.to_le_bytes());
        assert!(check(0x04, &channel).is_ok());
        channel[4] = 0xff;
        channel[7] = 0xff;
        assert!(check(0x04, &channel).unwrap_err().contains("the topic"));
        assert!(check(0x01, &[1, 0]).unwrap_err().contains("length is missing"));
    }
}
