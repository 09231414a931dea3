//! The DICT_4X4_100 dictionary: 100 markers of 4 x 4 bits inside a one-cell black border.
//!
//! Bit convention (OpenCV's): `bits[r][c]`, row 0 at the top of the marker image, 1 = white, 0 = black; a code
//! packs the 16 bits MSB first, row-major, so bit `15 - (4 r + c)` is cell (r, c). The dictionary's minimum
//! Hamming distance, rotations included, is 3, so one wrong bit can be corrected without ambiguity.

/// The dictionary's name in target files.
pub const DICTIONARY_NAME: &str = "DICT_4X4_100";
/// Markers in the dictionary.
pub const MARKERS: usize = 100;
/// Bits per side.
pub const BITS: usize = 4;
/// Bit errors corrected: below half the minimum distance (3), so a correction is never ambiguous.
pub const MAX_CORRECTION_BITS: u32 = 1;

/// The codes of ids 0..100 in their canonical rotation.
pub const CODES: [u16; MARKERS] = [
    0xb532, 0x0f9a, 0x332d, 0x9946, 0x549e, 0x79cd, 0x9e2e, 0xc4f2, 0xfeda, 0xcf56, 0xf991, 0x11a7, 0x0eb7,
    0x2a0f, 0x24b1, 0x263e, 0x4665, 0x6600, 0x6c5e, 0x76af, 0x868b, 0xb02b, 0xccd5, 0xdd82, 0xfe47, 0x9471,
    0xace4, 0xa554, 0x2123, 0x346f, 0x4415, 0x57b2, 0x9ecf, 0xf0cb, 0x08ae, 0x0929, 0x1875, 0x04ff, 0x0df6,
    0x1c5a, 0x1718, 0x2a28, 0x328c, 0x38b2, 0x24e8, 0x2eeb, 0x2d3f, 0x4b64, 0x502e, 0x5013, 0x5194, 0x5568,
    0x5d41, 0x5f97, 0x6801, 0x6867, 0x6124, 0x61e9, 0x6b12, 0x6fe5, 0x67df, 0x7e1b, 0x80a0, 0x8344, 0x8ba2,
    0x937a, 0x846c, 0x852a, 0x859c, 0x9c89, 0x9fa1, 0xbb7c, 0xbc04, 0xb65b, 0xbfc8, 0xb7ab, 0xca1f, 0xc962,
    0xd958, 0xd3d5, 0xcc98, 0xc7a0, 0xc537, 0xe95d, 0xf925, 0xfbbb, 0xee2a, 0xf74d, 0x3575, 0x8aad, 0x7617,
    0x0acf, 0x064b, 0x2dc1, 0x49d8, 0x43f4, 0x4f36, 0x4fd3, 0x69e4, 0x70c7,
];

/// `code` rotated by 90 degrees counter-clockwise in the marker image (numpy's `rot90`):
/// `new[r][c] = old[c][3 - r]`.
pub const fn rotate_ccw(code: u16) -> u16 {
    let mut out = 0u16;
    let mut r = 0;
    while r < BITS {
        let mut c = 0;
        while c < BITS {
            let bit = (code >> (15 - (4 * c + (BITS - 1 - r)))) & 1;
            out |= bit << (15 - (4 * r + c));
            c += 1;
        }
        r += 1;
    }
    out
}

/// The result of matching sampled bits against the dictionary.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Decoded {
    /// Marker id.
    pub id: u32,
    /// Counter-clockwise quarter turns from the canonical marker image to the sampled one.
    pub rotation: u8,
    /// Bits that differed (corrected).
    pub bit_errors: u32,
}

/// The dictionary with all four rotations of every code, for matching.
#[derive(Clone, Debug)]
pub struct Dictionary {
    rotated: [[u16; 4]; MARKERS],
}

impl Default for Dictionary {
    fn default() -> Self {
        let mut rotated = [[0u16; 4]; MARKERS];
        for (codes, &code) in rotated.iter_mut().zip(&CODES) {
            codes[0] = code;
            for k in 1..4 {
                codes[k] = rotate_ccw(codes[k - 1]);
            }
        }
        Self { rotated }
    }
}

impl Dictionary {
    /// The closest code to `sampled` (in any rotation) within `max_errors` bits; ties (impossible within
    /// the correction radius) resolve to the lowest id.
    pub fn decode(&self, sampled: u16, max_errors: u32) -> Option<Decoded> {
        let mut best: Option<Decoded> = None;
        for (id, codes) in self.rotated.iter().enumerate() {
            for (rotation, &code) in codes.iter().enumerate() {
                let errors = (code ^ sampled).count_ones();
                if errors <= max_errors && best.is_none_or(|b| errors < b.bit_errors) {
                    best = Some(Decoded { id: id as u32, rotation: rotation as u8, bit_errors: errors });
                }
            }
        }
        best
    }

    /// The canonical 4 x 4 bits of `id` (1 = white), row 0 at the top.
    pub fn bits(&self, id: u32) -> Option<[[u8; BITS]; BITS]> {
        let code = *CODES.get(id as usize)?;
        Some(std::array::from_fn(|r| std::array::from_fn(|c| ((code >> (15 - (4 * r + c))) & 1) as u8)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn four_rotations_return_to_the_start() {
        for &code in &CODES {
            assert_eq!(rotate_ccw(rotate_ccw(rotate_ccw(rotate_ccw(code)))), code);
        }
    }

    #[test]
    fn minimum_distance_with_rotations_is_three() {
        let d = Dictionary::default();
        let mut min = u32::MAX;
        for (i, a) in d.rotated.iter().enumerate() {
            for (k, &code) in a.iter().enumerate() {
                // Against the other rotations of itself and every rotation of the others.
                for (j, b) in d.rotated.iter().enumerate() {
                    for (l, &other) in b.iter().enumerate() {
                        if (i, k) != (j, l) && !(i == j && code == other) {
                            min = min.min((code ^ other).count_ones());
                        }
                    }
                }
            }
        }
        assert_eq!(min, 3);
    }

    #[test]
    fn decodes_rotations_and_corrects_one_bit() {
        let d = Dictionary::default();
        let code = rotate_ccw(CODES[42]);
        assert_eq!(d.decode(code, 1), Some(Decoded { id: 42, rotation: 1, bit_errors: 0 }));
        assert_eq!(d.decode(code ^ 0x0100, 1), Some(Decoded { id: 42, rotation: 1, bit_errors: 1 }));
        // Two errors are not corrected.
        assert!(d.decode(CODES[7] ^ 0x0011, 1).is_none_or(|r| r.id != 7));
    }

    /// The codes must be the dictionary's (the shared reference file, where present).
    #[test]
    fn codes_match_the_shared_reference() {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../../shared/reference/aruco_dict_4x4_100.json");
        let Ok(text) = std::fs::read_to_string(&path) else {
            eprintln!("skipped: {} not present", path.display());
            return;
        };
        let doc: serde_json::Value = serde_json::from_str(&text).unwrap();
        let d = Dictionary::default();
        for m in doc["markers"].as_array().unwrap() {
            let id = m["id"].as_u64().unwrap() as u32;
            let bits = d.bits(id).unwrap();
            for (r, row) in m["bits"].as_array().unwrap().iter().enumerate() {
                for (c, bit) in row.as_array().unwrap().iter().enumerate() {
                    assert_eq!(u64::from(bits[r][c]), bit.as_u64().unwrap(), "id {id} ({r}, {c})");
                }
            }
        }
    }
}
