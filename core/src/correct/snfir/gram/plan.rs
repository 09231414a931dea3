//! Which dot products build the normal equations of a library: the distinct moments, their representative
//! column pairs packed into tiles, and the moments derived from others where rows are consecutive.

use std::collections::HashMap;

use super::super::library::{Library, VariableKind};
use super::{TILE_A, TILE_B};

/// Which dot products to compute for the normal equations of a library.
#[derive(Clone, Debug)]
pub struct GramPlan {
    pub(super) columns: usize,
    pub(super) outputs: usize,
    /// Extended variables (`1` and the library's variables) that the columns are products of.
    pub(super) factors_len: usize,
    /// The two factors of each column in the extended variables.
    pub(super) factors: Vec<(u16, u16)>,
    /// Number of distinct moments.
    pub(super) moments: usize,
    /// The tiles; their destinations index the sums: moments, then `Phi^T Y` row-major, then `Y^T Y`'s
    /// diagonal, then one discarded slot for padding.
    pub(super) tiles: Vec<Tile>,
    /// For each upper-triangle entry `(a, b)`, `a <= b`, row-major: the index of its moment.
    pub(super) moment_of_entry: Vec<u32>,
    /// Moments derived from a moment of the rows before instead of summed ([`GramPlan::consecutive`]), in
    /// an order where every source comes first.
    pub(super) shifts: Vec<Shift>,
    /// The tiles of the shifted moments, summed only where the rows turn out not to be consecutive.
    pub(super) shift_tiles: Vec<Tile>,
    /// `(variable, predecessor)`: a variable that is, in consecutive rows, its predecessor one row earlier.
    pub(super) successions: Vec<(u16, u16)>,
}

/// A moment whose factors are all, one row earlier, other factors (the constant stays the constant): over
/// rows `0..n` it is the source moment over rows `-1..n-1`, that is the source's sum less its last row's
/// product plus the first row's product of its own factors.
#[derive(Clone, Copy, Debug)]
pub(super) struct Shift {
    pub(super) moment: u32,
    pub(super) source: u32,
    pub(super) factors: [u16; 4],
    pub(super) source_factors: [u16; 4],
}

/// `TILE_A x TILE_B` dot products of block columns, with where each one is added.
#[derive(Clone, Copy, Debug)]
pub(super) struct Tile {
    pub(super) a: [u32; TILE_A],
    pub(super) b: [u32; TILE_B],
    pub(super) dest: [[u32; TILE_B]; TILE_A],
}

impl GramPlan {
    /// The plan for `library`'s columns and `outputs` right-hand sides.
    pub fn new(library: &Library, outputs: usize) -> Self {
        Self::plan(library, outputs, false)
    }

    /// [`Self::new`] for rows that are consecutive samples of one series, where a lagged variable is, one row
    /// earlier, the same input at one lag less. The moments whose factors all have such a predecessor
    /// (for the paper's library the 1 819 of the constant and lag-1 inputs alone, 9 %) are then derived
    /// from the sums of the others instead of summed. [`GramSystem::build`] checks that the rows are
    /// consecutive and sums those moments after all where they are not.
    pub fn consecutive(library: &Library, outputs: usize) -> Self {
        Self::plan(library, outputs, true)
    }

    fn plan(library: &Library, outputs: usize, shift: bool) -> Self {
        let columns = library.terms.len();
        let factors: Vec<(u16, u16)> = library.terms.iter().map(|t| t.factors()).collect();
        let used = factors.iter().map(|&(f, g)| usize::from(f.max(g)) + 1).max().unwrap_or(1);
        let factors_len = used.max(library.variables.len() + 1);
        // Distinct moments by their sorted factors, each with the first (row-major) entry that has it.
        let mut index_of: HashMap<u64, u32, KeyHasher> =
            HashMap::with_capacity_and_hasher(columns * 8, KeyHasher);
        let mut keys: Vec<[u16; 4]> = Vec::new();
        let mut representatives: Vec<(u32, u32)> = Vec::new();
        let mut moment_of_entry = Vec::with_capacity(columns * (columns + 1) / 2);
        for a in 0..columns {
            let fa = factors[a];
            for (b, &fb) in factors.iter().enumerate().skip(a) {
                let mut key = [fa.0, fa.1, fb.0, fb.1];
                key.sort_unstable();
                let next = keys.len() as u32;
                let moment = *index_of.entry(pack(key)).or_insert_with(|| {
                    keys.push(key);
                    representatives.push((a as u32, b as u32));
                    next
                });
                moment_of_entry.push(moment);
            }
        }
        let moments = keys.len();

        // Predecessors of the extended variables (the constant is its own) and the moments they derive.
        let kinds: Vec<Option<(u8, u8)>> = (0..factors_len)
            .map(|f| match library.variables.get(f.wrapping_sub(1)).map(|v| v.kind) {
                Some(VariableKind::Lagged { input, lag }) => Some((input, lag)),
                _ => None,
            })
            .collect();
        let predecessor: Vec<Option<u16>> = (0..factors_len)
            .map(|f| {
                if f == 0 {
                    return Some(0);
                }
                let (input, lag) = kinds[f]?;
                let earlier = lag.checked_sub(1)?;
                kinds.iter().position(|k| *k == Some((input, earlier))).map(|g| g as u16)
            })
            .collect();
        let total_lag = |key: &[u16; 4]| {
            key.iter().map(|&f| kinds[usize::from(f)].map_or(0, |k| u32::from(k.1))).sum::<u32>()
        };
        let mut shifts = Vec::new();
        let mut derived = vec![false; moments];
        if shift {
            for (m, key) in keys.iter().enumerate() {
                if *key == [0; 4] {
                    continue;
                }
                let Some(mut source_key) =
                    key.iter().map(|&f| predecessor[usize::from(f)]).collect::<Option<Vec<u16>>>()
                else {
                    continue;
                };
                source_key.sort_unstable();
                let source_factors = [source_key[0], source_key[1], source_key[2], source_key[3]];
                if let Some(&source) = index_of.get(&pack(source_factors)) {
                    shifts.push(Shift { moment: m as u32, source, factors: *key, source_factors });
                    derived[m] = true;
                }
            }
            // A source has less total lag than the moment derived from it.
            shifts.sort_by_key(|s| total_lag(&s.factors));
        }
        let successions: Vec<(u16, u16)> = (1..factors_len)
            .filter_map(|f| predecessor[f].filter(|_| shift).map(|g| ((f - 1) as u16, g - 1)))
            .collect();

        // Each first column's second columns, of the summed and of the derived moments.
        let mut summed: Vec<Vec<u32>> = vec![Vec::new(); columns];
        let mut shifted: Vec<Vec<u32>> = vec![Vec::new(); columns];
        for (m, &(a, b)) in representatives.iter().enumerate() {
            let lists = if derived[m] { &mut shifted } else { &mut summed };
            lists[a as usize].push(b);
        }
        // The moment of each representative pair, to address the tiles' results.
        let entry_index = |a: usize, b: usize| a * columns - a * (a.saturating_sub(1)) / 2 + (b - a);
        let moment_of = |a: u32, b: u32| moment_of_entry[entry_index(a as usize, b as usize)];

        // Columns of a block: the library's, the targets, then one zero column for padding.
        let zero = (columns + outputs) as u32;
        let rhs_base = moments as u32;
        let sum_sq_base = rhs_base + (columns * outputs) as u32;
        let discard = sum_sq_base + outputs as u32;
        let mut tiles = staircase(&summed, (zero, discard), moment_of);
        let shift_tiles = staircase(&shifted, (zero, discard), moment_of);
        // Phi^T Y: every column against every target.
        let all: Vec<u32> = (0..columns as u32).collect();
        let targets: Vec<u32> = (columns as u32..(columns + outputs) as u32).collect();
        tile_block(&all, &targets, (zero, discard), &mut tiles, |a, t| {
            rhs_base + a * outputs as u32 + (t - columns as u32)
        });
        // Y^T Y: only the diagonal is kept.
        tile_block(&targets, &targets, (zero, discard), &mut tiles, |s, t| {
            if s == t { sum_sq_base + (t - columns as u32) } else { discard }
        });
        Self {
            columns,
            outputs,
            factors_len,
            factors,
            moments,
            tiles,
            moment_of_entry,
            shifts,
            shift_tiles,
            successions,
        }
    }

    /// Distinct moments of the Gram matrix.
    pub fn moments(&self) -> usize {
        self.moments
    }

    /// Moments derived from others instead of summed.
    pub fn shifted_moments(&self) -> usize {
        self.shifts.len()
    }

    /// Columns of the library.
    pub fn columns(&self) -> usize {
        self.columns
    }

    /// Library variables a row is given as (the extended variables less the constant).
    pub fn variables(&self) -> usize {
        self.factors_len - 1
    }

    /// Dot products the tiles compute per row, padding included.
    #[cfg(test)]
    pub(super) fn products_per_row(&self) -> usize {
        self.tiles.len() * TILE_A * TILE_B
    }

    pub(super) fn sums_len(&self) -> usize {
        self.moments + self.columns * self.outputs + self.outputs + 1
    }
}

/// Four sorted factors as one key.
fn pack(key: [u16; 4]) -> u64 {
    key.iter().fold(0u64, |acc, &f| (acc << 16) | u64::from(f))
}

/// The tiles of the dot products of each first column `a` with its second columns `seconds[a]` (ascending),
/// as a staircase: the runs of consecutive second columns, sorted by where they start, three at a time over
/// the columns any of the three needs; products outside a run go to the discarded slot. For the paper's
/// library every run ends at the last column, and the padding is 3.7 % (the improved library's 2.9 %).
fn staircase(
    seconds: &[Vec<u32>],
    (zero, discard): (u32, u32),
    moment_of: impl Fn(u32, u32) -> u32,
) -> Vec<Tile> {
    let mut runs: Vec<(u32, u32, u32)> = Vec::new();
    for (a, list) in seconds.iter().enumerate() {
        let mut i = 0;
        while i < list.len() {
            let mut j = i + 1;
            while j < list.len() && list[j] == list[j - 1] + 1 {
                j += 1;
            }
            runs.push((list[i], list[j - 1] + 1, a as u32));
            i = j;
        }
    }
    runs.sort_unstable();
    let mut tiles = Vec::new();
    for group in runs.chunks(TILE_A) {
        let start = group.iter().map(|r| r.0).min().unwrap_or(0);
        let end = group.iter().map(|r| r.1).max().unwrap_or(0);
        let a: [u32; TILE_A] = std::array::from_fn(|i| group.get(i).map_or(zero, |r| r.2));
        for b0 in (start..end).step_by(TILE_B) {
            let b: [u32; TILE_B] =
                std::array::from_fn(|k| if b0 + (k as u32) < end { b0 + k as u32 } else { zero });
            let dest = std::array::from_fn(|i| {
                std::array::from_fn(|k| match group.get(i) {
                    Some(&(s, e, first)) if (s..e).contains(&b[k]) => moment_of(first, b[k]),
                    _ => discard,
                })
            });
            tiles.push(Tile { a, b, dest });
        }
    }
    tiles
}

/// Appends the tiles of the dense block `firsts x seconds`, in whichever orientation needs less padding;
/// `dest(first, second)` is where a product is added. Tiles are padded with the zero column, whose
/// products go to the discarded slot: `(zero, discard)`.
fn tile_block(
    firsts: &[u32],
    seconds: &[u32],
    (zero, discard): (u32, u32),
    tiles: &mut Vec<Tile>,
    dest: impl Fn(u32, u32) -> u32,
) {
    let padded = |n: usize, m: usize| n.div_ceil(TILE_A) * TILE_A * m.div_ceil(TILE_B) * TILE_B;
    let swap = padded(seconds.len(), firsts.len()) < padded(firsts.len(), seconds.len());
    let (xs, ys) = if swap { (seconds, firsts) } else { (firsts, seconds) };
    let pick = |list: &[u32], i: usize| list.get(i).copied().unwrap_or(zero);
    for x0 in (0..xs.len()).step_by(TILE_A) {
        for y0 in (0..ys.len()).step_by(TILE_B) {
            let a: [u32; TILE_A] = std::array::from_fn(|i| pick(xs, x0 + i));
            let b: [u32; TILE_B] = std::array::from_fn(|k| pick(ys, y0 + k));
            let dest = std::array::from_fn(|i| {
                std::array::from_fn(|k| {
                    if a[i] == zero || b[k] == zero {
                        discard
                    } else if swap {
                        dest(b[k], a[i])
                    } else {
                        dest(a[i], b[k])
                    }
                })
            });
            tiles.push(Tile { a, b, dest });
        }
    }
}

/// A multiplicative hash for the packed moment keys (std's SipHash costs more than the rest of the plan).
#[derive(Clone, Copy, Debug, Default)]
struct KeyHasher;

impl std::hash::BuildHasher for KeyHasher {
    type Hasher = KeyHash;
    fn build_hasher(&self) -> KeyHash {
        KeyHash(0)
    }
}

/// The hasher of [`KeyHasher`].
#[derive(Clone, Copy, Debug)]
struct KeyHash(u64);

impl std::hash::Hasher for KeyHash {
    fn finish(&self) -> u64 {
        self.0
    }
    fn write(&mut self, bytes: &[u8]) {
        for &byte in bytes {
            self.0 = (self.0.rotate_left(8) ^ u64::from(byte)).wrapping_mul(0x9E37_79B9_7F4A_7C15);
        }
    }
    fn write_u64(&mut self, value: u64) {
        self.0 = (self.0 ^ value).wrapping_mul(0x9E37_79B9_7F4A_7C15).rotate_left(29);
    }
}
