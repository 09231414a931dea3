//! The MATLAB v5 MAT-file format as far as the dataset needs it (MATLAB's "MAT-File Format", version 5):
//! the 128-byte header, top-level elements (a matrix, or a zlib-compressed one), and inside a matrix its
//! array flags, dimensions, name and numeric data in any storage type. Every size is checked against the
//! bytes there are and against [`crate::limits`] before anything is allocated for it, and a compressed
//! element is inflated at most to the size it claims, itself at most [`MAX_MAT_FILE_BYTES`].

use std::io::Read;

use crate::limits::{MAX_MAT_FILE_BYTES, MAX_MAT_ROWS};

/// Size of the header (text, subsystem offset, version, endian indicator).
pub const HEADER_BYTES: usize = 128;
/// Element types of the v5 format (Table 1-1).
pub const MI_INT8: u32 = 1;
const MI_UINT8: u32 = 2;
const MI_INT16: u32 = 3;
const MI_UINT16: u32 = 4;
pub const MI_INT32: u32 = 5;
pub const MI_UINT32: u32 = 6;
const MI_SINGLE: u32 = 7;
pub const MI_DOUBLE: u32 = 9;
const MI_INT64: u32 = 12;
const MI_UINT64: u32 = 13;
pub const MI_MATRIX: u32 = 14;
const MI_COMPRESSED: u32 = 15;
/// Array class of a double matrix.
pub const MX_DOUBLE_CLASS: u32 = 6;
/// Dimensions a matrix may have at most (the dataset's are 2).
const MAX_DIMENSIONS: usize = 32;

/// A MAT-file's bytes and byte order.
pub struct MatBytes<'a> {
    bytes: &'a [u8],
    big_endian: bool,
}

/// One variable of a file, as read.
pub struct Variable {
    /// Its name.
    pub name: String,
    /// Its array class (`mxDOUBLE_CLASS` = 6, ...).
    pub class: u32,
    /// Whether it has an imaginary part.
    pub complex: bool,
    /// Its dimensions.
    pub dims: Vec<i64>,
    /// Its real part as f64, column-major (numeric classes only).
    pub real: Option<Vec<f64>>,
    /// Why an element whose header cannot be read (a MATLAB string or table object, a damaged element)
    /// is not known: it is listed, and the rest of the file still counts.
    pub unreadable: Option<String>,
}

impl Variable {
    /// What it is, for messages: `a 100 x 6 double matrix`, `a 3 x 1 cell array`, ...
    pub fn describe(&self) -> String {
        if let Some(reason) = &self.unreadable {
            return format!("an element it cannot read ({reason})");
        }
        let dims: Vec<String> = self.dims.iter().map(|d| d.to_string()).collect();
        let kind = match self.class {
            1 => "cell array",
            2 => "struct",
            3 => "object",
            4 => "char array",
            5 => "sparse matrix",
            _ => "matrix",
        };
        let complex = if self.complex { "complex " } else { "" };
        format!("a {} {complex}{} {kind}", dims.join(" x "), class_name(self.class))
    }
}

/// The name of an array class.
pub fn class_name(class: u32) -> &'static str {
    match class {
        1 => "cell",
        2 => "struct",
        3 => "object",
        4 => "char",
        5 => "sparse",
        6 => "double",
        7 => "single",
        8 => "int8",
        9 => "uint8",
        10 => "int16",
        11 => "uint16",
        12 => "int32",
        13 => "uint32",
        14 => "int64",
        15 => "uint64",
        _ => "unknown-class",
    }
}

impl<'a> MatBytes<'a> {
    /// Checks the header: a v5 file (not v4 or HDF5-based v7.3) with a valid endian indicator.
    pub fn new(bytes: &'a [u8]) -> Result<Self, String> {
        if bytes.len() < HEADER_BYTES {
            return Err(format!("{} bytes, shorter than the 128-byte header", bytes.len()));
        }
        if bytes[..4].iter().all(|b| *b == 0) {
            return Err("a version 4 MAT-file or binary data (v5 header text missing)".to_string());
        }
        let big_endian = match &bytes[126..128] {
            b"IM" => false,
            b"MI" => true,
            other => return Err(format!("bad endian indicator {other:?} (expected \"IM\" or \"MI\")")),
        };
        if bytes.get(512..516) == Some(b"\x89HDF") {
            return Err("a v7.3 (HDF5) MAT-file; save it with -v7 or -v6".to_string());
        }
        Ok(Self { bytes, big_endian })
    }

    fn u32_at(&self, bytes: &[u8], at: usize) -> Option<u32> {
        let b: [u8; 4] = bytes.get(at..at.checked_add(4)?)?.try_into().ok()?;
        Some(if self.big_endian { u32::from_be_bytes(b) } else { u32::from_le_bytes(b) })
    }

    /// Every top-level variable in order, the numeric data read only for the first one named `wanted` (a
    /// file with copies of it holds one decoded matrix at most).
    pub fn variables(&self, wanted: &str) -> Result<Vec<Variable>, String> {
        let mut out: Vec<Variable> = Vec::new();
        let mut at = HEADER_BYTES;
        while at < self.bytes.len() {
            let (Some(kind), Some(size)) = (self.u32_at(self.bytes, at), self.u32_at(self.bytes, at + 4))
            else {
                return Err(format!("truncated element tag at byte {at}"));
            };
            let start = at + 8;
            let end =
                start.checked_add(size as usize).filter(|&e| e <= self.bytes.len()).ok_or_else(|| {
                    format!("element at byte {at} claims {size} bytes, the file ends at {}", self.bytes.len())
                })?;
            let body = &self.bytes[start..end];
            let wanted = if out.iter().any(|v| v.real.is_some()) { "" } else { wanted };
            // A fault of a matrix whose header can be read is that variable's own (only the one wanted has
            // its data read); an element whose header cannot be read is listed as unreadable.
            let (parsed, what) = match kind {
                MI_MATRIX => {
                    (self.matrix(body, wanted).map_err(|e| (e, self.matrix_header(body).is_ok())), "matrix")
                }
                MI_COMPRESSED => (
                    self.inflate(body, wanted).map_err(|e| (e, self.compressed_header(body).is_ok())),
                    "compressed matrix",
                ),
                other => {
                    return Err(format!("top-level element at byte {at} has type {other}, not a matrix"));
                }
            };
            let variable = match parsed {
                Ok(v) => v,
                Err((e, true)) => return Err(format!("{what} at byte {at}: {e}")),
                Err((e, false)) => Variable {
                    name: String::new(),
                    class: 0,
                    complex: false,
                    dims: Vec::new(),
                    real: None,
                    unreadable: Some(format!("{what} at byte {at}: {e}")),
                },
            };
            out.push(variable);
            // Uncompressed elements are padded to 8 bytes; compressed ones are not.
            at = if kind == MI_MATRIX { end.div_ceil(8) * 8 } else { end };
        }
        if out.is_empty() {
            return Err("no variables after the header".to_string());
        }
        Ok(out)
    }

    /// The matrix a compressed element holds. Its header (flags, dimensions, name) is inflated first and
    /// checked; the data only for the variable `wanted`, and at most to the size its tag claims.
    fn inflate(&self, compressed: &[u8], wanted: &str) -> Result<Variable, String> {
        /// Enough for the flags, the dimensions and the name of any matrix the dataset can hold.
        const HEADER_PREFIX: u64 = 4096;
        let mut decoder = libflate::zlib::Decoder::new(compressed).map_err(|e| e.to_string())?;
        let mut tag = [0u8; 8];
        decoder.read_exact(&mut tag).map_err(|e| e.to_string())?;
        let (Some(inner), Some(size)) = (self.u32_at(&tag, 0), self.u32_at(&tag, 4)) else {
            return Err("no tag inside".to_string());
        };
        if inner != MI_MATRIX {
            return Err(format!("holds type {inner}, not a matrix"));
        }
        if u64::from(size) > MAX_MAT_FILE_BYTES {
            return Err(format!(
                "claims {size} bytes inflated; the most a dataset matrix may have is {MAX_MAT_FILE_BYTES}"
            ));
        }
        let mut body = Vec::new();
        let prefix = u64::from(size).min(HEADER_PREFIX);
        (&mut decoder).take(prefix).read_to_end(&mut body).map_err(|e| e.to_string())?;
        if body.len() as u64 == prefix && prefix < u64::from(size) {
            // Any matrix's header fits the prefix: one that does not parse there is refused before the rest
            // is inflated.
            let (variable, at) = self.matrix_header(&body)?;
            if !Self::is_wanted(&variable, wanted) {
                return Ok(variable); // its data is not needed: not inflated
            }
            // Checked before the data is inflated: the dimensions, and the size they allow (the real and
            // imaginary parts in 8-byte values, each with its tag and padding).
            let count = Self::check_size(&variable)?;
            let parts = if variable.complex { 2 } else { 1 };
            let most = at as u64 + parts * (16 + 8 * count);
            if u64::from(size) > most {
                return Err(format!(
                    "claims {size} bytes inflated; {} needs at most {most}",
                    variable.describe()
                ));
            }
            decoder.take(u64::from(size) - prefix).read_to_end(&mut body).map_err(|e| e.to_string())?;
        }
        if body.len() != size as usize {
            return Err(format!("inflates to {} bytes, its tag claims {size}", body.len()));
        }
        self.matrix(&body, wanted)
    }

    /// The header of a compressed matrix, inflating only its first 4 KB.
    fn compressed_header(&self, compressed: &[u8]) -> Result<Variable, String> {
        let decoder = libflate::zlib::Decoder::new(compressed).map_err(|e| e.to_string())?;
        let mut head = Vec::new();
        decoder.take(8 + 4096).read_to_end(&mut head).map_err(|e| e.to_string())?;
        if self.u32_at(&head, 0) != Some(MI_MATRIX) {
            return Err("not a matrix".to_string());
        }
        self.matrix_header(head.get(8..).unwrap_or_default()).map(|(v, _)| v)
    }

    fn is_wanted(variable: &Variable, wanted: &str) -> bool {
        (6..=15).contains(&variable.class) && variable.name == wanted
    }

    /// One sub-element of a matrix at `at` of `body`: its type, its data, and where the next one starts.
    fn sub_element<'b>(&self, body: &'b [u8], at: usize) -> Result<(u32, &'b [u8], usize), String> {
        let first = self.u32_at(body, at).ok_or_else(|| format!("truncated at byte {at}"))?;
        if first >> 16 != 0 {
            // Small data element: type in the low half, size in the high half, data in the next 4 bytes.
            let (kind, size) = (first & 0xffff, (first >> 16) as usize);
            if size > 4 {
                return Err(format!("small element at byte {at} claims {size} bytes"));
            }
            let data = body.get(at + 4..at + 4 + size).ok_or_else(|| format!("truncated at byte {at}"))?;
            return Ok((kind, data, at + 8));
        }
        let size = self.u32_at(body, at + 4).ok_or_else(|| format!("truncated at byte {at}"))? as usize;
        let start = at + 8;
        let data = start.checked_add(size).and_then(|end| body.get(start..end)).ok_or_else(|| {
            format!(
                "element at byte {at} claims {size} bytes, {} are left",
                body.len() - start.min(body.len())
            )
        })?;
        Ok((first, data, (start + size).div_ceil(8) * 8))
    }

    /// A matrix element's body: flags, dimensions, name, then (numeric classes, and only for `wanted`) the
    /// real part converted to f64.
    fn matrix(&self, body: &[u8], wanted: &str) -> Result<Variable, String> {
        let (mut variable, at) = self.matrix_header(body)?;
        if Self::is_wanted(&variable, wanted) {
            let count = Self::check_size(&variable)?;
            let (kind, data, _) = self.sub_element(body, at)?;
            variable.real = Some(self.numbers(kind, data, count)?);
        }
        Ok(variable)
    }

    /// A matrix's flags, dimensions and name, and where its data starts.
    fn matrix_header(&self, body: &[u8]) -> Result<(Variable, usize), String> {
        let (kind, flags, at) = self.sub_element(body, 0)?;
        if kind != MI_UINT32 || flags.len() < 4 {
            return Err(format!("array flags of type {kind} and {} bytes", flags.len()));
        }
        let flags = self.u32_at(flags, 0).unwrap_or(0);
        let (class, complex) = (flags & 0xff, flags & 0x800 != 0);
        let (kind, dims_bytes, at) = self.sub_element(body, at)?;
        if kind != MI_INT32 || !dims_bytes.len().is_multiple_of(4) || dims_bytes.len() / 4 < 2 {
            return Err(format!("dimensions of type {kind} and {} bytes", dims_bytes.len()));
        }
        if dims_bytes.len() / 4 > MAX_DIMENSIONS {
            return Err(format!("{} dimensions", dims_bytes.len() / 4));
        }
        let dims: Vec<i64> = (0..dims_bytes.len() / 4)
            .map(|k| i64::from(self.u32_at(dims_bytes, 4 * k).unwrap_or(0) as i32))
            .collect();
        let (kind, name, at) = self.sub_element(body, at)?;
        if kind != MI_INT8 {
            return Err(format!("name of type {kind}"));
        }
        let name = String::from_utf8_lossy(name).into_owned();
        Ok((Variable { name, class, complex, dims, real: None, unreadable: None }, at))
    }

    /// The number of values `variable`'s dimensions give; an error when they cannot be a dataset matrix's
    /// (checked before its data is read).
    fn check_size(variable: &Variable) -> Result<u64, String> {
        {
            if let Some(bad) = variable.dims.iter().find(|d| **d < 0) {
                return Err(format!("{} has dimension {bad}", crate::limits::shown(&variable.name)));
            }
            let count =
                variable.dims.iter().try_fold(1u64, |n, d| n.checked_mul(*d as u64)).unwrap_or(u64::MAX);
            if count > (MAX_MAT_ROWS as u64) * 6 {
                return Err(format!(
                    "{} is {}: more values than the {MAX_MAT_ROWS} x 6 a dataset matrix may have",
                    crate::limits::shown(&variable.name),
                    variable.describe()
                ));
            }
            Ok(count)
        }
    }

    /// The values of a numeric data element as f64 (MATLAB stores a double array in a smaller type when
    /// its values fit one).
    fn numbers(&self, kind: u32, data: &[u8], count: u64) -> Result<Vec<f64>, String> {
        let size = match kind {
            MI_INT8 | MI_UINT8 => 1,
            MI_INT16 | MI_UINT16 => 2,
            MI_INT32 | MI_UINT32 | MI_SINGLE => 4,
            MI_DOUBLE | MI_INT64 | MI_UINT64 => 8,
            other => return Err(format!("numeric data of element type {other}")),
        };
        if !data.len().is_multiple_of(size) {
            return Err(format!("{} bytes of {size}-byte values", data.len()));
        }
        // Before anything is converted: the values its dimensions give, no more, no fewer.
        if (data.len() / size) as u64 != count {
            return Err(format!("{} values where its dimensions give {count}", data.len() / size));
        }
        let be = self.big_endian;
        let value = |c: &[u8]| -> f64 {
            let mut b = [0u8; 8];
            b[..size].copy_from_slice(c);
            if be {
                b[..size].reverse();
            }
            match kind {
                MI_INT8 => f64::from(b[0] as i8),
                MI_UINT8 => f64::from(b[0]),
                MI_INT16 => f64::from(i16::from_le_bytes([b[0], b[1]])),
                MI_UINT16 => f64::from(u16::from_le_bytes([b[0], b[1]])),
                MI_INT32 => f64::from(i32::from_le_bytes([b[0], b[1], b[2], b[3]])),
                MI_UINT32 => f64::from(u32::from_le_bytes([b[0], b[1], b[2], b[3]])),
                MI_SINGLE => f64::from(f32::from_le_bytes([b[0], b[1], b[2], b[3]])),
                MI_INT64 => i64::from_le_bytes(b) as f64,
                MI_UINT64 => u64::from_le_bytes(b) as f64,
                _ => f64::from_le_bytes(b),
            }
        };
        Ok(data.chunks_exact(size).map(value).collect())
    }
}
