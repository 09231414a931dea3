//! Reading and writing N x 6 float64 matrices in MATLAB v5 MAT-files.
//!
//! Reading uses the `matfile` crate after a structural pre-scan of our own: the pre-scan checks the header
//! and that every top-level element is a (possibly compressed) matrix, so that damaged or unusual files
//! give a clear error here instead of reaching code paths of the crate that print to stdout. Writing is a
//! small uncompressed v5 writer (the crate only reads), checked by reading back.

use std::io::{Read, Write};
use std::path::Path;

use crate::{Error, Result};

/// Size of the MAT-file header (text, subsystem offset, version, endian indicator).
const HEADER_BYTES: usize = 128;
/// Element tag types of the v5 format (MATLAB's "MAT-File Format", Table 1-1).
const MI_INT8: u32 = 1;
const MI_INT32: u32 = 5;
const MI_UINT32: u32 = 6;
const MI_DOUBLE: u32 = 9;
const MI_MATRIX: u32 = 14;
const MI_COMPRESSED: u32 = 15;
/// Array class of a double matrix.
const MX_DOUBLE_CLASS: u32 = 6;
/// Columns of every dataset matrix.
const COLUMNS: usize = 6;

fn not_mat(path: &Path, reason: impl Into<String>) -> Error {
    Error::NotMatFile { path: path.to_path_buf(), reason: reason.into() }
}

/// Reads variable `variable` of `path`, which must be a real float64 N x 6 matrix with finite values.
pub fn read_n_by_6(path: &Path, variable: &str) -> Result<Vec<[f64; COLUMNS]>> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    prescan(path, &bytes)?;
    let file = matfile::MatFile::parse(bytes.as_slice()).map_err(|e| not_mat(path, e.to_string()))?;
    let Some(array) = file.find_by_name(variable) else {
        return Err(Error::MissingVariable {
            path: path.to_path_buf(),
            expected: variable.to_string(),
            found: file.arrays().iter().map(|a| a.name().to_string()).collect(),
        });
    };
    let wrong_shape = |actual: String| Error::WrongShape {
        path: path.to_path_buf(),
        variable: variable.to_string(),
        expected: "a real float64 N x 6 matrix".to_string(),
        actual,
    };
    let size = array.size();
    let &[rows, columns] = size.as_slice() else {
        return Err(wrong_shape(format!("an array of {} dimensions {size:?}", size.len())));
    };
    if columns != COLUMNS {
        return Err(wrong_shape(format!("{rows} x {columns}")));
    }
    let real = match array.data() {
        matfile::NumericData::Double { real, imag: None } => real,
        matfile::NumericData::Double { imag: Some(_), .. } => {
            return Err(wrong_shape(format!("a complex {rows} x {columns} matrix")));
        }
        other => return Err(wrong_shape(format!("a {rows} x {columns} matrix of {}", type_name(other)))),
    };
    if real.len() != rows * columns {
        return Err(wrong_shape(format!("{rows} x {columns} dimensions but {} values", real.len())));
    }
    // MATLAB stores column-major.
    let mut out = vec![[0.0; COLUMNS]; rows];
    for (column, values) in real.chunks_exact(rows.max(1)).enumerate().take(COLUMNS) {
        for (row, &value) in values.iter().enumerate() {
            if !value.is_finite() {
                return Err(Error::NonFinite {
                    path: path.to_path_buf(),
                    row: row + 1,
                    column: column + 1,
                    value,
                });
            }
            out[row][column] = value;
        }
    }
    Ok(out)
}

fn type_name(data: &matfile::NumericData) -> &'static str {
    match data {
        matfile::NumericData::Int8 { .. } => "int8",
        matfile::NumericData::UInt8 { .. } => "uint8",
        matfile::NumericData::Int16 { .. } => "int16",
        matfile::NumericData::UInt16 { .. } => "uint16",
        matfile::NumericData::Int32 { .. } => "int32",
        matfile::NumericData::UInt32 { .. } => "uint32",
        matfile::NumericData::Int64 { .. } => "int64",
        matfile::NumericData::UInt64 { .. } => "uint64",
        matfile::NumericData::Single { .. } => "single",
        matfile::NumericData::Double { .. } => "double",
    }
}

/// Checks the header and the top-level element tags.
fn prescan(path: &Path, bytes: &[u8]) -> Result<()> {
    if bytes.len() < HEADER_BYTES {
        return Err(not_mat(path, format!("{} bytes, shorter than the 128-byte header", bytes.len())));
    }
    if bytes[..4].iter().all(|b| *b == 0) {
        return Err(not_mat(path, "a version 4 MAT-file or binary data (v5 header text missing)"));
    }
    let big_endian = match &bytes[126..128] {
        b"IM" => false,
        b"MI" => true,
        other => {
            return Err(not_mat(path, format!("bad endian indicator {other:?} (expected \"IM\" or \"MI\")")));
        }
    };
    if bytes.get(512..516) == Some(b"\x89HDF") {
        return Err(not_mat(path, "a v7.3 (HDF5) MAT-file; save it with -v7 or -v6"));
    }
    let u32_at = |at: usize| -> Option<u32> {
        let b: [u8; 4] = bytes.get(at..at.checked_add(4)?)?.try_into().ok()?;
        Some(if big_endian { u32::from_be_bytes(b) } else { u32::from_le_bytes(b) })
    };
    let mut at = HEADER_BYTES;
    let mut elements = 0usize;
    while at < bytes.len() {
        let (Some(kind), Some(size)) = (u32_at(at), u32_at(at + 4)) else {
            return Err(not_mat(path, format!("truncated element tag at byte {at}")));
        };
        let size = size as usize;
        let start = at + 8;
        let end = start.checked_add(size).filter(|&e| e <= bytes.len()).ok_or_else(|| {
            not_mat(
                path,
                format!("element at byte {at} claims {size} bytes, the file ends at {}", bytes.len()),
            )
        })?;
        match kind {
            MI_MATRIX => {}
            MI_COMPRESSED => {
                let mut head = [0u8; 8];
                libflate::zlib::Decoder::new(&bytes[start..end])
                    .and_then(|mut d| d.read_exact(&mut head))
                    .map_err(|e| not_mat(path, format!("compressed element at byte {at}: {e}")))?;
                let tag = [head[0], head[1], head[2], head[3]];
                let inner = if big_endian { u32::from_be_bytes(tag) } else { u32::from_le_bytes(tag) };
                if inner != MI_MATRIX {
                    return Err(not_mat(
                        path,
                        format!("compressed element at byte {at} holds type {inner}, not a matrix"),
                    ));
                }
            }
            other => {
                return Err(not_mat(
                    path,
                    format!("top-level element at byte {at} has type {other}, not a matrix"),
                ));
            }
        }
        elements += 1;
        // Uncompressed elements are padded to 8 bytes; compressed ones are not.
        at = if kind == MI_MATRIX { end.div_ceil(8) * 8 } else { end };
    }
    if elements == 0 {
        return Err(not_mat(path, "no variables after the header"));
    }
    Ok(())
}

/// Writes `rows` as the float64 N x 6 matrix `variable` in a new uncompressed MATLAB v5 MAT-file.
///
/// The file is written beside the target and renamed into place, so a crash never leaves half a file.
pub fn write_n_by_6(path: &Path, variable: &str, rows: &[[f64; COLUMNS]]) -> Result<()> {
    let mut column_major = Vec::with_capacity(rows.len() * COLUMNS);
    for column in 0..COLUMNS {
        column_major.extend(rows.iter().map(|row| row[column]));
    }
    write_matrix(path, variable, rows.len(), COLUMNS, &column_major)
}

/// Writes a float64 `rows x columns` matrix (values column-major, as MATLAB stores them) as variable
/// `variable` of a new uncompressed MATLAB v5 MAT-file.
pub fn write_matrix(
    path: &Path,
    variable: &str,
    rows: usize,
    columns: usize,
    column_major: &[f64],
) -> Result<()> {
    let valid_name = variable.len() <= 63
        && variable.chars().next().is_some_and(|c| c.is_ascii_alphabetic())
        && variable.chars().all(|c| c.is_ascii_alphanumeric() || c == '_');
    if !valid_name {
        return Err(Error::config(
            "MAT-file variable name",
            format!("`{variable}` is not a valid MATLAB name"),
        ));
    }
    if column_major.len() != rows * columns {
        return Err(Error::config(
            "MAT-file matrix",
            format!("{} values for a {rows} x {columns} matrix", column_major.len()),
        ));
    }
    let too_big = || {
        Error::config("MAT-file size", format!("{rows} x {columns} exceeds the v5 format's 2 GiB element"))
    };
    let rows_i32 = i32::try_from(rows).map_err(|_| too_big())?;
    let columns_i32 = i32::try_from(columns).map_err(|_| too_big())?;
    let mut payload = Vec::with_capacity(64 + column_major.len() * 8);
    // Array flags: class double, no complex/global/logical bits.
    push_element(&mut payload, MI_UINT32, &[MX_DOUBLE_CLASS.to_le_bytes(), 0u32.to_le_bytes()].concat());
    push_element(&mut payload, MI_INT32, &[rows_i32.to_le_bytes(), columns_i32.to_le_bytes()].concat());
    push_element(&mut payload, MI_INT8, variable.as_bytes());
    let data: Vec<u8> = column_major.iter().flat_map(|v| v.to_le_bytes()).collect();
    push_element(&mut payload, MI_DOUBLE, &data);
    let size = u32::try_from(payload.len()).map_err(|_| too_big())?;

    let mut file = Vec::with_capacity(HEADER_BYTES + 8 + payload.len());
    let mut text = format!(
        "MATLAB 5.0 MAT-file, Platform: millpose, Created by: millpose {}",
        env!("CARGO_PKG_VERSION")
    )
    .into_bytes();
    text.resize(116, b' ');
    file.extend_from_slice(&text);
    file.extend_from_slice(&[0u8; 8]); // no subsystem data
    file.extend_from_slice(&0x0100u16.to_le_bytes());
    file.extend_from_slice(b"IM");
    file.extend_from_slice(&MI_MATRIX.to_le_bytes());
    file.extend_from_slice(&size.to_le_bytes());
    file.extend_from_slice(&payload);

    let tmp = path.with_extension("mat.partial");
    let write = || -> std::io::Result<()> {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(&file)?;
        f.sync_all()?;
        std::fs::rename(&tmp, path)
    };
    write().map_err(|e| Error::io(path, e))
}

/// Appends one tagged element, padded to 8 bytes. Sizes are bounded by the caller's u32 check.
fn push_element(out: &mut Vec<u8>, kind: u32, data: &[u8]) {
    out.extend_from_slice(&kind.to_le_bytes());
    out.extend_from_slice(&(data.len() as u32).to_le_bytes());
    out.extend_from_slice(data);
    out.resize(out.len().div_ceil(8) * 8, 0);
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample_rows(n: usize) -> Vec<[f64; 6]> {
        (0..n).map(|i| std::array::from_fn(|j| (i * 7 + j) as f64 * 0.25 - 3.0)).collect()
    }

    #[test]
    fn write_then_read_round_trips_bitwise() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("Torques_Milling_X.mat");
        let rows = sample_rows(37);
        write_n_by_6(&path, "Torques_Milling_X", &rows).unwrap();
        assert_eq!(read_n_by_6(&path, "Torques_Milling_X").unwrap(), rows);
    }

    #[test]
    fn empty_matrix_round_trips() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("a.mat");
        write_n_by_6(&path, "a", &[]).unwrap();
        assert!(read_n_by_6(&path, "a").unwrap().is_empty());
    }

    #[test]
    fn invalid_variable_names_are_refused() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("a.mat");
        for name in ["", "1abc", "milling-1", "a b"] {
            assert!(matches!(write_n_by_6(&path, name, &[]), Err(Error::InvalidConfig { .. })), "{name}");
        }
    }

    #[test]
    fn corrupted_files_give_errors_not_panics() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("a.mat");
        write_n_by_6(&path, "a", &sample_rows(50)).unwrap();
        let good = std::fs::read(&path).unwrap();
        // Truncations and byte flips all over the file, from a deterministic stream.
        let mut rng = crate::random::SplitMix64::new(17);
        let mut next = || rng.next_u64();
        let bad = dir.path().join("bad.mat");
        let mut errors = 0;
        for i in 0..400 {
            let mut bytes = good.clone();
            if i % 2 == 0 {
                bytes.truncate(next() as usize % bytes.len());
            } else {
                for _ in 0..3 {
                    let at = next() as usize % bytes.len();
                    bytes[at] = next() as u8;
                }
            }
            std::fs::write(&bad, &bytes).unwrap();
            // Either a clean error or (a flip inside the numbers) a successful read; never a panic.
            errors += usize::from(read_n_by_6(&bad, "a").is_err());
        }
        // Every truncation must be an error (the element size no longer fits).
        assert!(errors >= 200, "only {errors} of 400 damaged files were refused");
    }
}
