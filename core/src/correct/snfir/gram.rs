//! The normal equations `G = Phi^T Phi`, `B = Phi^T Y` of a polynomial library, built once.
//!
//! Every column of the library is a product of two factors from the extended variables `w = [1, v_0, v_1,
//! ...]` (the constant is `w_0 w_0`, a linear term `w_0 w_i`), so every entry of `G` is a moment
//! `w_i w_j w_k w_l`, and the 52 975 upper-triangle entries of the paper's 325-column library are only
//! 20 475 distinct moments. [`GramPlan`] finds one representative column pair per distinct moment and packs
//! them into tiles of 3 x 4 dot products: for the paper's library the representatives of the moments
//! `(i <= j <= k <= l)` are the pairs `((i, j), (k, l))`, so column `(i, j)` meets every column from
//! `(j, j)` on, and those runs, sorted by where they start, tile as a staircase with 3.7 % padding
//! ([`staircase`]). [`GramSystem::build`] computes the tiles over blocks of rows held column by column (the
//! 12 running sums of a tile stay in registers, each column is loaded once for 3 or 4 dot products), with
//! `Phi^T Y` and `Y^T Y` as further tiles of the same kernel. Where the rows are consecutive samples
//! ([`GramPlan::consecutive`]), the moments of the lag-1 inputs alone are derived from those of the lag-0
//! inputs (one row earlier) instead of summed.
//!
//! Rows are cut into segments of a fixed length; segments are summed independently (on the threads of the
//! current rayon pool) and their sums added in segment order, so results do not depend on the number of
//! threads. Within a segment every sum runs in a fixed order.

use std::collections::HashMap;

use rayon::prelude::*;

use super::library::{Library, VariableKind};

/// Rows per block: each column of a block is 1 kB, the paper library's 332 columns 340 kB (in L2).
const BLOCK_ROWS: usize = 128;
/// Rows per segment, the unit of parallel work (a multiple of [`BLOCK_ROWS`]).
const SEGMENT_ROWS: usize = 32 * BLOCK_ROWS;
/// Partial sums per dot product (one vector of f64).
const LANES: usize = 4;
/// Dot products per tile: `TILE_A` first columns times `TILE_B` second columns. 3 x 4 running sums plus 3
/// loaded columns and one broadcast fill the 16 AVX2 registers.
const TILE_A: usize = 3;
const TILE_B: usize = 4;

/// Which dot products to compute for the normal equations of a library.
#[derive(Clone, Debug)]
pub struct GramPlan {
    columns: usize,
    outputs: usize,
    /// Extended variables (`1` and the library's variables) that the columns are products of.
    factors_len: usize,
    /// The two factors of each column in the extended variables.
    factors: Vec<(u16, u16)>,
    /// Number of distinct moments.
    moments: usize,
    /// The tiles; their destinations index the sums: moments, then `Phi^T Y` row-major, then `Y^T Y`'s
    /// diagonal, then one discarded slot for padding.
    tiles: Vec<Tile>,
    /// For each upper-triangle entry `(a, b)`, `a <= b`, row-major: the index of its moment.
    moment_of_entry: Vec<u32>,
    /// Moments derived from a moment of the rows before instead of summed ([`GramPlan::consecutive`]), in
    /// an order where every source comes first.
    shifts: Vec<Shift>,
    /// The tiles of the shifted moments, summed only where the rows turn out not to be consecutive.
    shift_tiles: Vec<Tile>,
    /// `(variable, predecessor)`: a variable that is, in consecutive rows, its predecessor one row earlier.
    successions: Vec<(u16, u16)>,
}

/// A moment whose factors are all, one row earlier, other factors (the constant stays the constant): over
/// rows `0..n` it is the source moment over rows `-1..n-1`, that is the source's sum less its last row's
/// product plus the first row's product of its own factors.
#[derive(Clone, Copy, Debug)]
struct Shift {
    moment: u32,
    source: u32,
    factors: [u16; 4],
    source_factors: [u16; 4],
}

/// `TILE_A x TILE_B` dot products of block columns, with where each one is added.
#[derive(Clone, Copy, Debug)]
struct Tile {
    a: [u32; TILE_A],
    b: [u32; TILE_B],
    dest: [[u32; TILE_B]; TILE_A],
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

    /// Dot products the tiles compute per row, padding included (for the benchmarks' accounting).
    pub fn products_per_row(&self) -> usize {
        self.tiles.len() * TILE_A * TILE_B
    }

    fn sums_len(&self) -> usize {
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
    // The long side in the outer loop: the short side's columns stay in L1 while the long side's pass once.
    let starts = |n: usize, step: usize| (0..n).step_by(step).collect::<Vec<_>>();
    let (x_starts, y_starts) = (starts(xs.len(), TILE_A), starts(ys.len(), TILE_B));
    let pairs: Vec<(usize, usize)> = if xs.len() >= ys.len() {
        x_starts.iter().flat_map(|&x0| y_starts.iter().map(move |&y0| (x0, y0))).collect()
    } else {
        y_starts.iter().flat_map(|&y0| x_starts.iter().map(move |&x0| (x0, y0))).collect()
    };
    for (x0, y0) in pairs {
        {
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

/// The normal equations of a linear least-squares problem with several outputs (its Gram matrix and right-hand
/// sides; the nonlinear solvers' are [`crate::lsq::NormalEquations`]).
#[derive(Clone, Debug, PartialEq)]
pub struct GramSystem {
    /// Columns (unknowns per output).
    pub columns: usize,
    /// Outputs (right-hand sides).
    pub outputs: usize,
    /// Rows that went in.
    pub rows: usize,
    /// `Phi^T Phi`, full symmetric, row-major `columns x columns`.
    pub gram: Vec<f64>,
    /// `Phi^T Y`, row-major `columns x outputs`.
    pub rhs: Vec<f64>,
    /// `Y^T Y` diagonal: the sum of squares of each output.
    pub output_sum_sq: Vec<f64>,
}

impl GramSystem {
    /// Builds the normal equations over `rows` rows; `fill(row, v, y)` writes the library variables of row
    /// `row` (`v` has `plan.variables()` entries; the library's columns are formed from them) and its
    /// targets (`y` has the plan's outputs).
    pub fn build(
        plan: &GramPlan,
        rows: usize,
        fill: &(impl Fn(usize, &mut [f64], &mut [f64]) + Sync),
    ) -> Self {
        let segments: Vec<usize> = (0..rows).step_by(SEGMENT_ROWS).collect();
        let sum_segments = |tiles: &[Tile], sums: &mut [f64]| {
            let partial: Vec<(Vec<f64>, bool)> = segments
                .par_iter()
                .map_init(
                    || Workspace::new(plan),
                    |workspace, &start| {
                        segment_sums(plan, tiles, start, SEGMENT_ROWS.min(rows - start), fill, workspace)
                    },
                )
                .collect();
            for (segment, _) in &partial {
                for (sum, value) in sums.iter_mut().zip(segment) {
                    *sum += value;
                }
            }
            partial.iter().all(|(_, consecutive)| *consecutive)
        };
        let mut sums = vec![0.0; plan.sums_len()];
        let consecutive = sum_segments(&plan.tiles, &mut sums);
        if !plan.shifts.is_empty() && rows > 0 {
            if consecutive {
                let (first, last) = (extended_row(plan, fill, 0), extended_row(plan, fill, rows - 1));
                let product = |w: &[f64], f: [u16; 4]| {
                    (w[usize::from(f[0])] * w[usize::from(f[1])])
                        * (w[usize::from(f[2])] * w[usize::from(f[3])])
                };
                for s in &plan.shifts {
                    sums[s.moment as usize] = sums[s.source as usize] - product(&last, s.source_factors)
                        + product(&first, s.factors);
                }
            } else {
                // A variable is not its predecessor one row earlier somewhere: sum those moments too.
                sum_segments(&plan.shift_tiles, &mut sums);
            }
        }
        let (p, m) = (plan.columns, plan.outputs);
        let mut gram = vec![0.0; p * p];
        let mut entry = plan.moment_of_entry.iter();
        for a in 0..p {
            for b in a..p {
                let value = entry.next().map_or(0.0, |&m| sums[m as usize]);
                gram[a * p + b] = value;
                gram[b * p + a] = value;
            }
        }
        let rhs = sums[plan.moments..plan.moments + p * m].to_vec();
        let output_sum_sq = sums[plan.moments + p * m..plan.moments + p * m + m].to_vec();
        Self { columns: p, outputs: m, rows, gram, rhs, output_sum_sq }
    }

    /// The normal equations of the rows of `self` and `other` together (both from the same library).
    pub fn combined(&self, other: &Self) -> Self {
        let add = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(x, y)| x + y).collect::<Vec<_>>();
        Self {
            columns: self.columns,
            outputs: self.outputs,
            rows: self.rows + other.rows,
            gram: add(&self.gram, &other.gram),
            rhs: add(&self.rhs, &other.rhs),
            output_sum_sq: add(&self.output_sum_sq, &other.output_sum_sq),
        }
    }
}

/// A segment's buffers, reused from one segment to the next on a thread.
struct Workspace {
    /// Column-major: `block[c * BLOCK_ROWS + r]` is column c of row r; columns are the library's, the targets
    /// and one zero column.
    block: Vec<f64>,
    /// The extended variables, column-major likewise.
    w: Vec<f64>,
    /// One row's variables and targets.
    v: Vec<f64>,
    y: Vec<f64>,
}

impl Workspace {
    fn new(plan: &GramPlan) -> Self {
        Self {
            block: vec![0.0; (plan.columns + plan.outputs + 1) * BLOCK_ROWS],
            w: vec![0.0; plan.factors_len * BLOCK_ROWS],
            v: vec![0.0; plan.factors_len - 1],
            y: vec![0.0; plan.outputs],
        }
    }
}

/// The extended variables `[1, v...]` of row `r`.
fn extended_row(
    plan: &GramPlan,
    fill: &(impl Fn(usize, &mut [f64], &mut [f64]) + Sync),
    r: usize,
) -> Vec<f64> {
    let mut w = vec![0.0; plan.factors_len];
    let mut y = vec![0.0; plan.outputs];
    w[0] = 1.0;
    fill(r, &mut w[1..], &mut y);
    w
}

/// The sums of `tiles` over one segment of rows `start..start + count`, and whether every row's variables
/// follow from the row before as the plan's successions say (the segment's first row is compared with the
/// row before it).
fn segment_sums(
    plan: &GramPlan,
    tiles: &[Tile],
    start: usize,
    count: usize,
    fill: &(impl Fn(usize, &mut [f64], &mut [f64]) + Sync),
    workspace: &mut Workspace,
) -> (Vec<f64>, bool) {
    let (p, nw) = (plan.columns, plan.factors_len);
    let mut sums = vec![0.0; plan.sums_len()];
    let Workspace { block, w, v, y } = workspace;
    let mut consecutive = true;
    let mut previous = if start > 0 && !plan.successions.is_empty() {
        let mut before = vec![0.0; nw - 1];
        fill(start - 1, &mut before, y);
        Some(before)
    } else {
        None
    };
    let mut done = 0;
    while done < count {
        let n = BLOCK_ROWS.min(count - done);
        if n < BLOCK_ROWS {
            // Zero rows add nothing to any sum: every variable (the constant too) and target is 0 there.
            w.fill(0.0);
            block[p * BLOCK_ROWS..].fill(0.0);
        }
        for r in 0..n {
            fill(start + done + r, v, y);
            if !plan.successions.is_empty() {
                if let Some(before) = &mut previous {
                    consecutive &= plan.successions.iter().all(|&(var, pred)| {
                        v[usize::from(var)].to_bits() == before[usize::from(pred)].to_bits()
                    });
                    before.copy_from_slice(v);
                } else {
                    previous = Some(v.clone());
                }
            }
            w[r] = 1.0;
            for (i, &value) in v.iter().enumerate() {
                w[(i + 1) * BLOCK_ROWS + r] = value;
            }
            for (o, &value) in y.iter().enumerate() {
                block[(p + o) * BLOCK_ROWS + r] = value;
            }
        }
        form_columns(w, &plan.factors, &mut block[..p * BLOCK_ROWS]);
        accumulate_tiles(block, tiles, &mut sums);
        done += n;
    }
    (sums, consecutive)
}

fn column(block: &[f64], c: usize) -> &[f64; BLOCK_ROWS] {
    let start = c * BLOCK_ROWS;
    // The slice is exactly BLOCK_ROWS long by construction of the blocks.
    <&[f64; BLOCK_ROWS]>::try_from(&block[start..start + BLOCK_ROWS]).unwrap_or(&[0.0; BLOCK_ROWS])
}

/// Each library column of the block as the product of its two factor columns.
#[multiversion::multiversion(targets("x86_64+avx512f+avx512vl+fma", "x86_64+avx2+fma"))]
fn form_columns(w: &[f64], factors: &[(u16, u16)], out: &mut [f64]) {
    for (column_out, &(f, g)) in out.chunks_exact_mut(BLOCK_ROWS).zip(factors) {
        let (wf, wg) = (column(w, usize::from(f)), column(w, usize::from(g)));
        for r in 0..BLOCK_ROWS {
            column_out[r] = wf[r] * wg[r];
        }
    }
}

/// Adds this block's dot products of every tile's pairs to their sums: with AVX2 and FMA where the CPU has
/// them ([`x86::accumulate_tiles`]), else in portable code with the same partial sums. With FMA each product
/// is rounded once, so the last bits of the sums differ between machines with and without it (results are
/// the same on every run of a machine, whatever the number of threads).
fn accumulate_tiles(block: &[f64], tiles: &[Tile], sums: &mut [f64]) {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma") {
        #[allow(unsafe_code, reason = "calling a function compiled for AVX2 and FMA after detecting them")]
        // SAFETY: the function's only requirement is that the CPU has AVX2 and FMA, checked just above.
        unsafe {
            x86::accumulate_tiles(block, tiles, sums);
        }
        return;
    }
    accumulate_tiles_portable(block, tiles, sums);
}

/// [`accumulate_tiles`] without SIMD intrinsics: partial sum `l` of a dot product takes the rows
/// `r = l mod LANES`, and the partial sums are added as `(s0 + s1) + (s2 + s3)`, as in the AVX2 kernel.
fn accumulate_tiles_portable(block: &[f64], tiles: &[Tile], sums: &mut [f64]) {
    for tile in tiles {
        let ca: [&[f64; BLOCK_ROWS]; TILE_A] = std::array::from_fn(|i| column(block, tile.a[i] as usize));
        let cb: [&[f64; BLOCK_ROWS]; TILE_B] = std::array::from_fn(|k| column(block, tile.b[k] as usize));
        for i in 0..TILE_A {
            for k in 0..TILE_B {
                let mut s = [0.0f64; LANES];
                for r in (0..BLOCK_ROWS).step_by(LANES) {
                    for l in 0..LANES {
                        s[l] += ca[i][r + l] * cb[k][r + l];
                    }
                }
                sums[tile.dest[i][k] as usize] += (s[0] + s[1]) + (s[2] + s[3]);
            }
        }
    }
}

/// The AVX2 + FMA kernel.
#[cfg(target_arch = "x86_64")]
pub(super) mod x86 {
    use std::arch::x86_64::{
        __m256d, _mm_cvtsd_f64, _mm_hadd_pd, _mm256_castpd256_pd128, _mm256_extractf128_pd, _mm256_fmadd_pd,
        _mm256_set_pd, _mm256_setzero_pd,
    };

    use super::{BLOCK_ROWS, LANES, TILE_A, TILE_B, Tile};

    const QUADS: usize = BLOCK_ROWS / LANES;

    /// Column `c` of a block in groups of four rows.
    #[inline]
    fn quads(block: &[f64], c: usize) -> &[[f64; LANES]; QUADS] {
        let start = c * BLOCK_ROWS;
        let (groups, _) = block[start..start + BLOCK_ROWS].as_chunks::<LANES>();
        // Exactly QUADS groups by construction of the blocks.
        <&[[f64; LANES]; QUADS]>::try_from(groups).unwrap_or(&[[0.0; LANES]; QUADS])
    }

    /// Four consecutive values (the compiler makes one unaligned vector load of them).
    #[inline]
    #[target_feature(enable = "avx2,fma")]
    pub(in crate::correct::snfir) fn load(x: &[f64; LANES]) -> __m256d {
        _mm256_set_pd(x[3], x[2], x[1], x[0])
    }

    /// `(s0 + s1) + (s2 + s3)` of a vector of partial sums.
    #[inline]
    #[target_feature(enable = "avx2,fma")]
    pub(in crate::correct::snfir) fn sum(v: __m256d) -> f64 {
        let pairs = _mm_hadd_pd(_mm256_castpd256_pd128(v), _mm256_extractf128_pd::<1>(v));
        _mm_cvtsd_f64(_mm_hadd_pd(pairs, pairs))
    }

    /// Each tile's 12 dot products as 12 vector accumulators (partial sum `l` over the rows `r = l mod
    /// 4`): per four rows its 3 + 4 columns are loaded once each for 12 fused multiply-adds.
    #[target_feature(enable = "avx2,fma")]
    pub(super) fn accumulate_tiles(block: &[f64], tiles: &[Tile], sums: &mut [f64]) {
        for tile in tiles {
            let (a0, a1, a2) = (
                quads(block, tile.a[0] as usize),
                quads(block, tile.a[1] as usize),
                quads(block, tile.a[2] as usize),
            );
            let cb = [
                quads(block, tile.b[0] as usize),
                quads(block, tile.b[1] as usize),
                quads(block, tile.b[2] as usize),
                quads(block, tile.b[3] as usize),
            ];
            let mut acc = [[_mm256_setzero_pd(); TILE_B]; TILE_A];
            for q in 0..QUADS {
                let a = [load(&a0[q]), load(&a1[q]), load(&a2[q])];
                for k in 0..TILE_B {
                    let b = load(&cb[k][q]);
                    for i in 0..TILE_A {
                        acc[i][k] = _mm256_fmadd_pd(a[i], b, acc[i][k]);
                    }
                }
            }
            for i in 0..TILE_A {
                for k in 0..TILE_B {
                    sums[tile.dest[i][k] as usize] += sum(acc[i][k]);
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::super::library::{Library, Term};
    use super::*;

    #[test]
    fn paper_library_needs_20475_moments() {
        // Moments of degree <= 4 of 24 variables: C(28, 4).
        let plan = GramPlan::new(&Library::paper(1), 6);
        assert_eq!(plan.moments(), 20475);
        // The tiles cover them with little padding (and Phi^T Y, Y^T Y besides).
        let useful = 20475 + 325 * 6 + 6;
        assert!(plan.products_per_row() < useful * 105 / 100, "{}", plan.products_per_row());
        assert_eq!(plan.shifted_moments(), 0);
    }

    #[test]
    fn consecutive_rows_derive_the_lag_one_moments_and_broken_ones_sum_them() {
        let library = Library::paper(1);
        let plan = GramPlan::consecutive(&library, 6);
        // The constant and the 12 inputs at lag 1 alone: C(16, 4) - 1 moments.
        assert_eq!(plan.shifted_moments(), 1819);
        let x = |t: usize| -> Vec<f64> {
            (0..12).map(|i| (((t * 37 + i * 101) % 89) as f64 / 44.0 - 1.0) * (1.0 + i as f64)).collect()
        };
        // Row r holds x(r + 1) at lag 0 and x(r) at lag 1 ...
        let consecutive = |r: usize| -> Vec<f64> { x(r + 1).into_iter().chain(x(r)).collect() };
        // ... or, once every 1000 rows, a lag-1 sample from elsewhere.
        let broken = |r: usize| -> Vec<f64> {
            x(r + 1).into_iter().chain(x(if r % 1000 == 999 { r + 5 } else { r })).collect()
        };
        let y = |r: usize| -> Vec<f64> { (0..6).map(|o| ((r * 13 + o * 7) % 17) as f64 - 8.0).collect() };
        let rows = SEGMENT_ROWS + 300;
        let series: [&(dyn Fn(usize) -> Vec<f64> + Sync); 2] = [&consecutive, &broken];
        for v in series {
            let ne = GramSystem::build(&plan, rows, &|r, vr: &mut [f64], yr: &mut [f64]| {
                vr.copy_from_slice(&v(r));
                yr.copy_from_slice(&y(r));
            });
            let (gram, rhs, sum_sq) = direct(&library, rows, v, &y);
            let (sg, sr, ss) = scales(&gram, &sum_sq);
            assert_close(&ne.gram, &gram, &sg);
            assert_close(&ne.rhs, &rhs, &sr);
            assert_close(&ne.output_sum_sq, &sum_sq, &ss);
        }
    }

    /// The normal equations of `rows` rows of `library`, summed directly in the obvious order.
    fn direct(
        library: &Library,
        rows: usize,
        v: &dyn Fn(usize) -> Vec<f64>,
        y: &dyn Fn(usize) -> Vec<f64>,
    ) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
        let p = library.columns();
        let m = y(0).len();
        let mut gram = vec![0.0; p * p];
        let mut rhs = vec![0.0; p * m];
        let mut sum_sq = vec![0.0; m];
        let mut phi = vec![0.0; p];
        for r in 0..rows {
            library.fill_row(&v(r), &mut phi);
            let yr = y(r);
            for a in 0..p {
                for b in 0..p {
                    gram[a * p + b] += phi[a] * phi[b];
                }
                for o in 0..m {
                    rhs[a * m + o] += phi[a] * yr[o];
                }
            }
            for o in 0..m {
                sum_sq[o] += yr[o] * yr[o];
            }
        }
        (gram, rhs, sum_sq)
    }

    /// Entry `i` of `got` and `want` agree to a few ulps of `scale[i]`, a bound on the sum of |terms| (by
    /// Cauchy-Schwarz, `sqrt(G_aa G_bb)` for a Gram entry): summation orders (and FMA) differ.
    fn assert_close(got: &[f64], want: &[f64], scale: &[f64]) {
        assert_eq!(got.len(), want.len());
        for ((g, w), s) in got.iter().zip(want).zip(scale) {
            assert!((g - w).abs() <= 1e-12 * s.max(1.0), "{g} vs {w} (scale {s})");
        }
    }

    /// The scales of [`assert_close`] for the Gram matrix, `Phi^T Y` and `Y^T Y`.
    fn scales(gram: &[f64], sum_sq: &[f64]) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
        let p = (gram.len() as f64).sqrt() as usize;
        let g: Vec<f64> =
            (0..p * p).map(|e| (gram[(e / p) * (p + 1)] * gram[(e % p) * (p + 1)]).sqrt()).collect();
        let m = sum_sq.len();
        let r: Vec<f64> = (0..p * m).map(|e| (gram[(e / m) * (p + 1)] * sum_sq[e % m]).sqrt()).collect();
        (g, r, sum_sq.to_vec())
    }

    #[test]
    fn gram_equals_the_direct_product() {
        // A small library: constant, 3 linear, all 6 products of the 3 variables.
        let terms: Vec<Term> = std::iter::once(Term::Constant)
            .chain((0..3).map(Term::Linear))
            .chain((0..3).flat_map(|i| (i..3).map(move |j| Term::Quadratic(i, j))))
            .collect();
        let library = Library { variables: Vec::new(), terms };
        let plan = GramPlan::new(&library, 2);
        let v =
            |r: usize| -> Vec<f64> { (0..3).map(|i| ((r * 31 + i * 17) % 13) as f64 * 0.3 - 1.7).collect() };
        let y = |r: usize| -> Vec<f64> { vec![r as f64 * 0.01, ((r * 7) % 5) as f64] };
        // Not a multiple of the block size; more than one segment.
        for rows in [1, 150, SEGMENT_ROWS + 77] {
            let ne = GramSystem::build(&plan, rows, &|r, vr: &mut [f64], yr: &mut [f64]| {
                vr.copy_from_slice(&v(r));
                yr.copy_from_slice(&y(r));
            });
            let (gram, rhs, sum_sq) = direct(&library, rows, &v, &y);
            let (sg, sr, ss) = scales(&gram, &sum_sq);
            assert_close(&ne.gram, &gram, &sg);
            assert_close(&ne.rhs, &rhs, &sr);
            assert_close(&ne.output_sum_sq, &sum_sq, &ss);
        }
    }

    #[test]
    fn paper_library_gram_equals_the_direct_product_whatever_the_threads() {
        let library = Library::paper(1);
        let plan = GramPlan::new(&library, 6);
        let v = |r: usize| -> Vec<f64> {
            (0..24).map(|i| (((r * 37 + i * 101) % 89) as f64 / 44.0 - 1.0) * (1.0 + i as f64)).collect()
        };
        let y = |r: usize| -> Vec<f64> { (0..6).map(|o| ((r * 13 + o * 7) % 17) as f64 - 8.0).collect() };
        let fill = |r: usize, vr: &mut [f64], yr: &mut [f64]| {
            vr.copy_from_slice(&v(r));
            yr.copy_from_slice(&y(r));
        };
        let rows = 2 * SEGMENT_ROWS + 300;
        let build_with = |threads: usize| {
            let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().expect("a pool");
            pool.install(|| GramSystem::build(&plan, rows, &fill))
        };
        let one = build_with(1);
        let (gram, rhs, sum_sq) = direct(&library, rows, &v, &y);
        let (sg, sr, ss) = scales(&gram, &sum_sq);
        assert_close(&one.gram, &gram, &sg);
        assert_close(&one.rhs, &rhs, &sr);
        assert_close(&one.output_sum_sq, &sum_sq, &ss);
        // Bit for bit the same on any number of threads.
        assert_eq!(build_with(3), one);
    }
}
