//! Reading and writing N x 6 float64 matrices in MATLAB v5 MAT-files.
//!
//! Reading parses the format itself ([`parse`]), bounded by [`crate::limits`] before anything is allocated
//! or inflated, and says what a file holds where it is not what the dataset needs. Writing is a small
//! uncompressed v5 writer, checked by reading back.

mod parse;

use std::io::Write;
use std::path::Path;

use crate::limits::{MAX_MAT_FILE_BYTES, MAX_MAT_ROWS, read_capped};
use crate::{Error, Result};
use parse::{HEADER_BYTES, MI_DOUBLE, MI_INT8, MI_INT32, MI_MATRIX, MI_UINT32, MX_DOUBLE_CLASS, MatBytes};

/// Columns of every dataset matrix.
const COLUMNS: usize = 6;

fn not_mat(path: &Path, reason: impl Into<String>) -> Error {
    Error::NotMatFile { path: path.to_path_buf(), reason: reason.into() }
}

/// Reads variable `variable` of `path`, which must be a real double N x 6 matrix of finite values.
pub fn read_n_by_6(path: &Path, variable: &str) -> Result<Vec<[f64; COLUMNS]>> {
    let bytes = read_capped(path, MAX_MAT_FILE_BYTES)?;
    decode_n_by_6(&bytes, path, variable)
}

/// Decodes variable `variable` of the MAT-file `bytes` (named `path` in errors) as [`read_n_by_6`] does.
pub fn decode_n_by_6(bytes: &[u8], path: &Path, variable: &str) -> Result<Vec<[f64; COLUMNS]>> {
    let file = MatBytes::new(bytes).map_err(|e| not_mat(path, e))?;
    let variables = file.variables(variable).map_err(|e| not_mat(path, e))?;
    let Some(found) = variables.iter().find(|v| v.name == variable) else {
        return Err(Error::MissingVariable {
            path: path.to_path_buf(),
            expected: variable.to_string(),
            found: variables.iter().map(|v| v.name.clone()).collect(),
            holds: variables
                .iter()
                .map(|v| match v.unreadable {
                    Some(_) => v.describe(),
                    None => format!("{}: {}", crate::limits::shown(&v.name), v.describe()),
                })
                .collect(),
        });
    };
    let wrong_shape = |actual: String| Error::WrongShape {
        path: path.to_path_buf(),
        variable: variable.to_string(),
        expected: format!("a real double N x {COLUMNS} matrix (N up to {MAX_MAT_ROWS})"),
        actual,
    };
    let (&[rows, columns], MX_DOUBLE_CLASS, false) = (found.dims.as_slice(), found.class, found.complex)
    else {
        return Err(wrong_shape(found.describe()));
    };
    if columns != COLUMNS as i64 || rows < 0 || rows as usize > MAX_MAT_ROWS {
        return Err(wrong_shape(found.describe()));
    }
    let rows = rows as usize;
    let real = found.real.as_deref().unwrap_or_default();
    if real.len() != rows * COLUMNS {
        return Err(wrong_shape(format!("{} with {} values", found.describe(), real.len())));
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

    /// A file of one matrix element built by hand: `class`, `dims`, name `a`, and `data` as element type
    /// `data_type`; compressed when `compress`.
    fn hand_made(class: u32, dims: &[i32], data_type: u32, data: &[u8], compress: bool) -> Vec<u8> {
        let mut payload = Vec::new();
        push_element(&mut payload, MI_UINT32, &[class.to_le_bytes(), 0u32.to_le_bytes()].concat());
        let dims: Vec<u8> = dims.iter().flat_map(|d| d.to_le_bytes()).collect();
        push_element(&mut payload, MI_INT32, &dims);
        push_element(&mut payload, MI_INT8, b"a");
        push_element(&mut payload, data_type, data);
        let mut element = MI_MATRIX.to_le_bytes().to_vec();
        element.extend_from_slice(&(payload.len() as u32).to_le_bytes());
        element.extend_from_slice(&payload);
        let mut file = vec![b' '; 116];
        file[..6].copy_from_slice(b"MATLAB");
        file.extend_from_slice(&[0u8; 8]);
        file.extend_from_slice(&0x0100u16.to_le_bytes());
        file.extend_from_slice(b"IM");
        if compress {
            let mut encoder = libflate::zlib::Encoder::new(Vec::new()).unwrap();
            encoder.write_all(&element).unwrap();
            let compressed = encoder.finish().into_result().unwrap();
            file.extend_from_slice(&15u32.to_le_bytes());
            file.extend_from_slice(&(compressed.len() as u32).to_le_bytes());
            file.extend_from_slice(&compressed);
        } else {
            file.extend_from_slice(&element);
        }
        file
    }

    fn read_bytes(bytes: &[u8]) -> std::result::Result<Vec<[f64; 6]>, String> {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("h.mat");
        std::fs::write(&path, bytes).unwrap();
        read_n_by_6(&path, "a").map_err(|e| e.to_string())
    }

    #[test]
    fn hostile_and_unusual_files_say_what_they_hold() {
        // Doubles stored as int16 values (as MATLAB saves integer-valued arrays) and compressed read fine.
        let values: Vec<u8> = (0..12i16).flat_map(|v| v.to_le_bytes()).collect();
        let rows = read_bytes(&hand_made(MX_DOUBLE_CLASS, &[2, 6], 3, &values, true)).unwrap();
        assert_eq!(rows[1], [1.0, 3.0, 5.0, 7.0, 9.0, 11.0]);
        let cases: [(Vec<u8>, &str); 6] = [
            (hand_made(12, &[2, 6], MI_INT32, &[0u8; 48], false), "2 x 6 int32 matrix"),
            (hand_made(1, &[3, 1], MI_INT32, &[], false), "3 x 1 cell cell array"),
            (hand_made(MX_DOUBLE_CLASS, &[-1, 6], MI_DOUBLE, &[], false), "dimension -1"),
            (hand_made(MX_DOUBLE_CLASS, &[i32::MAX, 6], MI_DOUBLE, &[0u8; 48], false), "more values than"),
            (hand_made(MX_DOUBLE_CLASS, &[65536, 65536], MI_DOUBLE, &[0u8; 48], false), "more values than"),
            (
                hand_made(MX_DOUBLE_CLASS, &[3, 6], MI_DOUBLE, &[0u8; 48], false),
                "6 values where its dimensions give 18",
            ),
        ];
        for (bytes, needle) in cases {
            let error = read_bytes(&bytes).unwrap_err();
            assert!(error.contains(needle), "{needle}: {error}");
        }
    }

    #[test]
    fn an_element_that_cannot_be_read_does_not_hide_the_matrix() {
        // An object (a MATLAB string or table: no dimensions where a matrix has them) before the matrix.
        let mut object = Vec::new();
        push_element(&mut object, MI_UINT32, &[17u32.to_le_bytes(), 0u32.to_le_bytes()].concat());
        push_element(&mut object, MI_INT8, b"s");
        let mut file = hand_made(MX_DOUBLE_CLASS, &[1, 6], MI_DOUBLE, &[0u8; 48], false);
        let matrix = file.split_off(128);
        file.extend_from_slice(&MI_MATRIX.to_le_bytes());
        file.extend_from_slice(&(object.len() as u32).to_le_bytes());
        file.extend_from_slice(&object);
        file.extend_from_slice(&matrix);
        assert_eq!(read_bytes(&file).unwrap(), vec![[0.0; 6]]);
        // Alone, it is said what the file holds.
        let error = read_bytes(&file[..file.len() - matrix.len()]).unwrap_err();
        assert!(
            error.contains("an element it cannot read (matrix at byte 128: dimensions of type 1"),
            "{error}"
        );
    }

    #[test]
    fn a_compressed_bomb_is_refused_before_it_inflates() {
        // 40 000 000 x 6 zeros compress to about 1.8 MB; the matrix's own header already says it is too big.
        let bomb = hand_made(MX_DOUBLE_CLASS, &[40_000_000, 6], MI_DOUBLE, &vec![0u8; 1 << 24], true);
        let error = read_bytes(&bomb).unwrap_err();
        assert!(error.contains("claims") || error.contains("more values than"), "{error}");
    }
}
