//! The mutations: on bytes (flips, interesting integers, cuts, copies, splices), on text by token (numbers
//! to extremes, strings to hostile names, lines deleted, doubled, swapped or borrowed from another seed),
//! and each format's own generator for structure that random bytes rarely reach.

use super::formats::{Format, Kind};

/// A small deterministic generator (xorshift64*), enough to draw mutations reproducibly.
pub struct Rng(u64);

impl Rng {
    /// Seeded (any seed, zero included).
    pub fn new(seed: u64) -> Self {
        Self(seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1)
    }

    /// The next 64 bits.
    pub fn next(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_F491_4F6C_DD1D)
    }

    /// Uniform in `0..n` (`n` > 0).
    pub fn below(&mut self, n: usize) -> usize {
        (self.next() % n.max(1) as u64) as usize
    }

    /// True with probability `p`.
    pub fn chance(&mut self, p: f64) -> bool {
        (self.next() >> 11) as f64 / (1u64 << 53) as f64 <= p
    }

    /// One of `items`.
    pub fn pick<'a, T>(&mut self, items: &'a [T]) -> &'a T {
        &items[self.below(items.len())]
    }
}

/// Integers that break size fields: zero, one, the edges of signed and unsigned widths.
pub const INTERESTING_U32: [u32; 12] =
    [0, 1, 2, 6, 0x7f, 0xff, 0xffff, 0x1_0000, 0x7fff_ffff, 0x8000_0000, 0xffff_fffe, 0xffff_ffff];

/// Numbers that break fields of text files.
pub const INTERESTING_NUMBERS: [&str; 24] = [
    "0",
    "-0",
    "1",
    "-1",
    "2",
    "0.5",
    "-5",
    "1e308",
    "-1e308",
    "1e-320",
    "nan",
    "inf",
    "-inf",
    "1e10",
    "100000",
    "4000000000",
    "2147483647",
    "2147483648",
    "4294967296",
    "18446744073709551616",
    "9223372036854775807",
    "-9223372036854775808",
    "1.0000000000000002",
    "3.4e38",
];

/// Strings that break names and paths.
pub fn interesting_string(rng: &mut Rng) -> String {
    match rng.below(10) {
        0 => String::new(),
        1 => "../../../../tmp/escaped".to_string(),
        2 => "n".repeat(5000),
        3 => "bogus".to_string(),
        4 => "/dev/zero".to_string(),
        5 => "a/b".to_string(),
        6 => ".hidden".to_string(),
        7 => "\\u0000".to_string(),
        8 => "é€𝄞".to_string(),
        _ => "x".repeat(rng.below(200)),
    }
}

/// One input of `format`: a seed with one to four mutations, or (where the format has one) generated.
pub fn input(format: &Format, rng: &mut Rng) -> Vec<u8> {
    if let Some(generate) = &format.generate
        && rng.chance(format.generated_share)
    {
        return generate(rng);
    }
    let mut bytes = rng.pick(&format.seeds).clone();
    if rng.chance(0.02) {
        return bytes; // the seeds themselves, now and then: they must be accepted
    }
    for _ in 0..1 + rng.below(4) {
        let text = format.kind == Kind::Text && rng.chance(0.8);
        if text {
            bytes = text_mutation(&bytes, &format.seeds, rng);
        } else {
            byte_mutation(&mut bytes, &format.seeds, rng);
        }
        if let Some(structural) = &format.structural
            && rng.chance(0.3)
        {
            structural(&mut bytes, rng);
        }
    }
    bytes
}

/// One byte-level mutation in place.
pub fn byte_mutation(bytes: &mut Vec<u8>, seeds: &[Vec<u8>], rng: &mut Rng) {
    if bytes.is_empty() {
        bytes.push(rng.next() as u8);
        return;
    }
    let at = rng.below(bytes.len());
    match rng.below(9) {
        0 => bytes[at] ^= 1 << rng.below(8),
        1 => bytes[at] = *rng.pick(&[0u8, 0xff, 0x7f, 0x80, b'0', b'-', b'"', b'\n']),
        2 => {
            let value = *rng.pick(&INTERESTING_U32);
            let le = rng.chance(0.5);
            let raw = if le { value.to_le_bytes() } else { value.to_be_bytes() };
            for (k, b) in raw.iter().enumerate() {
                if let Some(slot) = bytes.get_mut(at + k) {
                    *slot = *b;
                }
            }
        }
        3 => {
            let len = 1 + rng.below(16.min(bytes.len() - at));
            bytes.drain(at..at + len);
        }
        4 => bytes.truncate(at),
        5 => {
            let len = 1 + rng.below(64.min(bytes.len() - at));
            let copy = bytes[at..at + len].to_vec();
            let to = rng.below(bytes.len());
            bytes.splice(to..to, copy);
        }
        6 => {
            let noise: Vec<u8> = (0..1 + rng.below(8)).map(|_| rng.next() as u8).collect();
            bytes.splice(at..at, noise);
        }
        7 => {
            // Splice the tail of another seed at a random point.
            let other = rng.pick(seeds);
            if !other.is_empty() {
                let from = rng.below(other.len());
                bytes.truncate(at);
                bytes.extend_from_slice(&other[from..]);
            }
        }
        _ => {
            let len = rng.below(8.min(bytes.len() - at)) + 1;
            for b in &mut bytes[at..at + len] {
                *b = rng.next() as u8;
            }
        }
    }
}

/// A token of a text file.
#[derive(Clone, Copy, PartialEq)]
enum Token {
    Number,
    Quoted,
    Other,
}

/// Splits text into numbers, quoted strings and everything else (byte ranges).
fn tokens(text: &[u8]) -> Vec<(Token, usize, usize)> {
    let mut out = Vec::new();
    let mut i = 0;
    while i < text.len() {
        let c = text[i];
        let start = i;
        let kind = if c == b'"' {
            i += 1;
            while i < text.len() && text[i] != b'"' && text[i] != b'\n' {
                i += 1;
            }
            i = (i + 1).min(text.len());
            Token::Quoted
        } else if c.is_ascii_digit() || (c == b'-' && text.get(i + 1).is_some_and(u8::is_ascii_digit)) {
            i += 1;
            while i < text.len() && (text[i].is_ascii_alphanumeric() || b".+-_".contains(&text[i])) {
                i += 1;
            }
            Token::Number
        } else {
            i += 1;
            while i < text.len() && !text[i].is_ascii_digit() && text[i] != b'"' && text[i] != b'-' {
                i += 1;
            }
            Token::Other
        };
        out.push((kind, start, i));
    }
    out
}

/// One token- or line-level mutation.
pub fn text_mutation(text: &[u8], seeds: &[Vec<u8>], rng: &mut Rng) -> Vec<u8> {
    let splice = |start: usize, end: usize, with: &[u8]| {
        let mut out = text[..start].to_vec();
        out.extend_from_slice(with);
        out.extend_from_slice(&text[end..]);
        out
    };
    let lines: Vec<&[u8]> = text.split_inclusive(|b| *b == b'\n').collect();
    match rng.below(8) {
        0..=2 => {
            let numbers: Vec<_> = tokens(text).into_iter().filter(|t| t.0 == Token::Number).collect();
            if numbers.is_empty() {
                return text.to_vec();
            }
            let (_, s, e) = *rng.pick(&numbers);
            splice(s, e, rng.pick(&INTERESTING_NUMBERS).as_bytes())
        }
        3 => {
            let strings: Vec<_> = tokens(text).into_iter().filter(|t| t.0 == Token::Quoted).collect();
            if strings.is_empty() {
                return text.to_vec();
            }
            let (_, s, e) = *rng.pick(&strings);
            splice(s, e, format!("\"{}\"", interesting_string(rng)).as_bytes())
        }
        4 if !lines.is_empty() => {
            let drop = rng.below(lines.len());
            lines
                .iter()
                .enumerate()
                .filter(|(k, _)| *k != drop)
                .flat_map(|(_, l)| l.iter().copied())
                .collect()
        }
        5 if !lines.is_empty() => {
            let twice = rng.below(lines.len());
            let mut out = Vec::with_capacity(text.len() + lines[twice].len());
            for (k, l) in lines.iter().enumerate() {
                out.extend_from_slice(l);
                if k == twice {
                    out.extend_from_slice(l);
                }
            }
            out
        }
        6 if lines.len() > 1 => {
            let (a, b) = (rng.below(lines.len()), rng.below(lines.len()));
            let mut order: Vec<&[u8]> = lines.clone();
            order.swap(a, b);
            order.concat()
        }
        _ => {
            // A line of another seed (a key of another section, a duplicate key) at a random line.
            let other = rng.pick(seeds);
            let theirs: Vec<&[u8]> = other.split_inclusive(|b| *b == b'\n').collect();
            if theirs.is_empty() || lines.is_empty() {
                return text.to_vec();
            }
            let line = rng.pick(&theirs).to_vec();
            let at = rng.below(lines.len());
            let mut out = lines[..at].concat();
            out.extend_from_slice(&line);
            if !line.ends_with(b"\n") {
                out.push(b'\n');
            }
            out.extend_from_slice(&lines[at..].concat());
            out
        }
    }
}
