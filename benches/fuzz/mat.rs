//! MAT-files (MATLAB v5) written from scratch, honest or lying: any class, any dimensions (negative,
//! 2^31 - 1, 65536 x 65536), any numeric type, sizes in the tags that disagree with the data, small-element
//! tags, complex flags, several variables, zlib-compressed elements, broken streams and decompression
//! bombs.

use std::io::Write;
use std::sync::OnceLock;

use super::mutate::{INTERESTING_U32, Rng};

/// The variable the campaign asks for.
pub const VARIABLE: &str = "Camera_LM_Milling_1";

const MI_INT8: u32 = 1;
const MI_INT32: u32 = 5;
const MI_UINT32: u32 = 6;
const MI_DOUBLE: u32 = 9;
const MI_MATRIX: u32 = 14;
const MI_COMPRESSED: u32 = 15;

/// The 128-byte header of a little-endian v5 file.
pub fn header() -> Vec<u8> {
    let mut h = b"MATLAB 5.0 MAT-file, written by the millpose hostile-input campaign".to_vec();
    h.resize(116, b' ');
    h.extend_from_slice(&[0; 8]);
    h.extend_from_slice(&0x0100u16.to_le_bytes());
    h.extend_from_slice(b"IM");
    h
}

fn pad8(out: &mut Vec<u8>) {
    while !out.len().is_multiple_of(8) {
        out.push(0);
    }
}

fn element(out: &mut Vec<u8>, kind: u32, declared: u32, data: &[u8]) {
    out.extend_from_slice(&kind.to_le_bytes());
    out.extend_from_slice(&declared.to_le_bytes());
    out.extend_from_slice(data);
    pad8(out);
}

/// An honest real double `rows x 6` matrix element named `name` (column-major `values`).
pub fn double_matrix(name: &str, rows: usize, values: &[f64]) -> Vec<u8> {
    let mut body = Vec::new();
    element(&mut body, MI_UINT32, 8, &[6, 0, 0, 0, 0, 0, 0, 0]);
    let dims: Vec<u8> = [rows as i32, 6].iter().flat_map(|d| d.to_le_bytes()).collect();
    element(&mut body, MI_INT32, 8, &dims);
    element(&mut body, MI_INT8, name.len() as u32, name.as_bytes());
    let data: Vec<u8> = values.iter().flat_map(|v| v.to_le_bytes()).collect();
    element(&mut body, MI_DOUBLE, data.len() as u32, &data);
    let mut out = Vec::new();
    element(&mut out, MI_MATRIX, body.len() as u32, &body);
    out
}

/// `element` inside a zlib-compressed element.
pub fn compressed(element_bytes: &[u8]) -> Vec<u8> {
    let mut encoder = libflate::zlib::Encoder::new(Vec::new()).expect("an in-memory encoder");
    encoder.write_all(element_bytes).expect("writing to memory");
    let stream = encoder.finish().into_result().expect("finishing in memory");
    let mut out = Vec::new();
    out.extend_from_slice(&MI_COMPRESSED.to_le_bytes());
    out.extend_from_slice(&(stream.len() as u32).to_le_bytes());
    out.extend_from_slice(&stream);
    out
}

/// Seeds: small honest files, plain and compressed, with the dataset's variable.
pub fn seeds() -> Vec<Vec<u8>> {
    let mut out = Vec::new();
    for rows in [0usize, 1, 7, 40] {
        let values: Vec<f64> = (0..rows * 6).map(|k| (k as f64 * 0.37).sin() * 500.0).collect();
        let m = double_matrix(VARIABLE, rows, &values);
        let mut plain = header();
        plain.extend_from_slice(&m);
        out.push(plain);
        let mut packed = header();
        packed.extend_from_slice(&compressed(&m));
        out.push(packed);
    }
    out
}

/// Bombs, built once: a compressed 3 000 000 x 6 matrix of zeros (144 MB inflated, 140 KB on disk) and a
/// compressed element whose stream inflates to 400 MB of zeros.
fn bombs() -> &'static [Vec<u8>; 2] {
    static BOMBS: OnceLock<[Vec<u8>; 2]> = OnceLock::new();
    BOMBS.get_or_init(|| {
        let rows = 3_000_000;
        let mut big = header();
        big.extend_from_slice(&compressed(&double_matrix(VARIABLE, rows, &vec![0.0; rows * 6])));
        let mut endless = header();
        let mut inner = Vec::new();
        element(&mut inner, MI_MATRIX, 400 << 20, &[]);
        inner.resize(400 << 20, 0);
        endless.extend_from_slice(&compressed(&inner));
        [big, endless]
    })
}

/// A generated file.
pub fn generate(rng: &mut Rng) -> Vec<u8> {
    if rng.chance(0.003) {
        return rng.pick(bombs()).clone();
    }
    let mut out = header();
    if rng.chance(0.05) {
        out[126..128].copy_from_slice(if rng.chance(0.5) { b"MI" } else { b"XX" });
    }
    for _ in 0..1 + usize::from(rng.chance(0.2)) * rng.below(3) {
        let m = matrix(rng);
        if rng.chance(0.4) {
            let mut c = compressed(&m);
            if rng.chance(0.3) && c.len() > 12 {
                let at = 8 + rng.below(c.len() - 8);
                c[at] ^= 1 << rng.below(8);
            }
            if rng.chance(0.1) {
                let lie = *rng.pick(&INTERESTING_U32);
                c[4..8].copy_from_slice(&lie.to_le_bytes());
            }
            out.extend_from_slice(&c);
        } else {
            out.extend_from_slice(&m);
        }
    }
    if rng.chance(0.05) {
        let cut = rng.below(out.len());
        out.truncate(cut);
    }
    out
}

/// One matrix element, honest or not.
fn matrix(rng: &mut Rng) -> Vec<u8> {
    let class = if rng.chance(0.7) { 6 } else { *rng.pick(&[1u32, 2, 3, 4, 5, 7, 8, 10, 12, 13, 14, 0, 99]) };
    let complex = rng.chance(0.05);
    let flags = class | if complex { 0x0800 } else { 0 } | if rng.chance(0.03) { 0x0200 } else { 0 };
    let dims: Vec<i32> = if rng.chance(0.85) {
        let rows = *rng.pick(&[0i32, 1, 2, 10, 100, 1000, 83_153, 2_000_001, i32::MAX, -1, 65_536]);
        let rows = if rng.chance(0.5) { rng.below(300) as i32 } else { rows };
        let columns = if rng.chance(0.85) { 6 } else { *rng.pick(&[0i32, 1, 5, 7, -6, 65_536]) };
        vec![rows, columns]
    } else {
        (0..*rng.pick(&[0usize, 1, 3, 4, 40])).map(|_| rng.below(8) as i32).collect()
    };
    let product: i64 = dims.iter().map(|d| i64::from(*d).max(0)).product();
    let values = if rng.chance(0.8) { product.clamp(0, 4096) as usize } else { rng.below(64) };
    let numeric =
        if rng.chance(0.8) { MI_DOUBLE } else { *rng.pick(&[1u32, 2, 3, 4, 5, 6, 7, 12, 13, 0, 8, 16]) };
    let width = match numeric {
        1 | 2 => 1,
        3 | 4 => 2,
        5..=7 => 4,
        _ => 8,
    };
    let mut data = Vec::with_capacity(values * width);
    for _ in 0..values {
        let v: f64 = if rng.chance(0.01) {
            *rng.pick(&[f64::NAN, f64::INFINITY, f64::NEG_INFINITY, 1e300])
        } else {
            (rng.below(2_000_000) as f64 - 1e6) / 1e3
        };
        match width {
            8 if numeric == MI_DOUBLE => data.extend_from_slice(&v.to_le_bytes()),
            8 => data.extend_from_slice(&(v as i64).to_le_bytes()),
            4 if numeric == 7 => data.extend_from_slice(&(v as f32).to_le_bytes()),
            4 => data.extend_from_slice(&(v as i32).to_le_bytes()),
            2 => data.extend_from_slice(&(v as i16).to_le_bytes()),
            _ => data.push(v as i8 as u8),
        }
    }
    let lie = |rng: &mut Rng, honest: usize| -> u32 {
        if rng.chance(0.9) { honest as u32 } else { *rng.pick(&INTERESTING_U32) }
    };
    let mut body = Vec::new();
    let mut flag_bytes = flags.to_le_bytes().to_vec();
    flag_bytes.extend_from_slice(&0u32.to_le_bytes());
    let declared = lie(rng, 8);
    element(&mut body, MI_UINT32, declared, &flag_bytes);
    let dim_bytes: Vec<u8> = dims.iter().flat_map(|d| d.to_le_bytes()).collect();
    let declared = lie(rng, dim_bytes.len());
    element(&mut body, MI_INT32, declared, &dim_bytes);
    let name = if rng.chance(0.75) {
        VARIABLE.to_string()
    } else {
        super::mutate::interesting_string(rng).chars().take(300).collect()
    };
    if name.len() <= 4 && rng.chance(0.5) {
        // The small-element form: size and type in one word, the data in the next four bytes.
        body.extend_from_slice(&((name.len() as u32) << 16 | MI_INT8).to_le_bytes());
        let mut four = name.as_bytes().to_vec();
        four.resize(4, 0);
        body.extend_from_slice(&four);
    } else {
        let declared = lie(rng, name.len());
        element(&mut body, MI_INT8, declared, name.as_bytes());
    }
    let declared = lie(rng, data.len());
    element(&mut body, numeric, declared, &data);
    if complex && rng.chance(0.7) {
        let declared = lie(rng, data.len());
        element(&mut body, numeric, declared, &data);
    }
    let mut out = Vec::new();
    let declared = lie(rng, body.len());
    element(&mut out, MI_MATRIX, declared, &body);
    out
}
