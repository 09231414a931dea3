//! Connected components of the dark pixels (8-connected), found from runs with union-find in one pass, and
//! the outer contour of a component by Moore-neighbour tracing.

/// A horizontal run of dark pixels `[x0, x1)` on row `y`.
#[derive(Clone, Copy, Debug)]
struct Run {
    y: u32,
    x0: u32,
    x1: u32,
    label: u32,
}

/// Statistics of one component.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Component {
    /// Bounding box, inclusive.
    pub min_x: u32,
    /// Bounding box, inclusive.
    pub min_y: u32,
    /// Bounding box, inclusive.
    pub max_x: u32,
    /// Bounding box, inclusive.
    pub max_y: u32,
    /// Dark pixels.
    pub area: u32,
    /// The leftmost pixel of the component's top row: on its outer contour.
    pub start: (u32, u32),
}

/// Reusable buffers of the labelling.
#[derive(Debug, Default)]
pub struct Labeller {
    runs: Vec<Run>,
    /// The current row, one bit per pixel.
    bits: Vec<u64>,
    parent: Vec<u32>,
    root_component: Vec<u32>,
    /// Components found by the last call.
    pub components: Vec<Component>,
}

impl Labeller {
    /// Finds the components of the 1-pixels of `mask` (`width x height`, row-major).
    pub fn label(&mut self, mask: &[u8], width: usize, height: usize) {
        self.runs.clear();
        self.parent.clear();
        self.components.clear();
        let mut previous_row = 0..0;
        for y in 0..height {
            let row = &mask[y * width..(y + 1) * width];
            let row_start = self.runs.len();
            pack_bits(row, &mut self.bits);
            // Runs from the packed row: trailing zeros skip background, trailing ones measure a run.
            let mut x = 0;
            while x < width {
                let Some(start) = next_bit(&self.bits, x, true, width) else { break };
                let end = next_bit(&self.bits, start, false, width).unwrap_or(width);
                let label = self.parent.len() as u32;
                self.parent.push(label);
                self.runs.push(Run { y: y as u32, x0: start as u32, x1: end as u32, label });
                x = end;
            }
            // Merge with runs of the previous row that touch (8-connectivity: diagonal contact counts).
            let mut p = previous_row.start;
            for c in row_start..self.runs.len() {
                let run = self.runs[c];
                while p < previous_row.end && self.runs[p].x1 < run.x0 {
                    p += 1;
                }
                let mut q = p;
                while q < previous_row.end && self.runs[q].x0 <= run.x1 {
                    union(&mut self.parent, self.runs[q].label, run.label);
                    q += 1;
                }
            }
            previous_row = row_start..self.runs.len();
        }
        self.root_component.clear();
        self.root_component.resize(self.parent.len(), u32::MAX);
        for i in 0..self.runs.len() {
            let run = self.runs[i];
            let root = find(&mut self.parent, run.label) as usize;
            let index = self.root_component[root];
            if index == u32::MAX {
                self.root_component[root] = self.components.len() as u32;
                self.components.push(Component {
                    min_x: run.x0,
                    min_y: run.y,
                    max_x: run.x1 - 1,
                    max_y: run.y,
                    area: run.x1 - run.x0,
                    start: (run.x0, run.y),
                });
            } else {
                let c = &mut self.components[index as usize];
                c.min_x = c.min_x.min(run.x0);
                c.max_x = c.max_x.max(run.x1 - 1);
                c.max_y = c.max_y.max(run.y);
                c.area += run.x1 - run.x0;
            }
        }
    }
}

/// Packs a row of 0/1 bytes into bits (pixel x is bit x % 64 of word x / 64), each word built in a
/// register and stored once.
fn pack_bits(row: &[u8], bits: &mut Vec<u64>) {
    bits.clear();
    let words = row.chunks_exact(64);
    let tail = words.remainder();
    bits.extend(words.map(pack_word));
    if !tail.is_empty() {
        bits.push(pack_word(tail));
    }
}

/// Up to 64 bytes of 0/1 as the low bits of a word, eight bytes at a time: the low bits of eight bytes
/// gathered into one byte by a multiplication.
fn pack_word(bytes: &[u8]) -> u64 {
    let chunks = bytes.chunks_exact(8);
    let tail = chunks.remainder();
    let mut word = 0u64;
    for (k, c) in chunks.enumerate() {
        let eight = u64::from_le_bytes([c[0], c[1], c[2], c[3], c[4], c[5], c[6], c[7]]);
        let byte = ((eight & 0x0101_0101_0101_0101).wrapping_mul(0x0102_0408_1020_4080)) >> 56;
        word |= byte << (8 * k);
    }
    let base = bytes.len() - tail.len();
    for (k, &v) in tail.iter().enumerate() {
        word |= u64::from(v != 0) << (base + k);
    }
    word
}

/// The first x >= `from` (below `width`) whose bit is `set`.
fn next_bit(bits: &[u64], from: usize, set: bool, width: usize) -> Option<usize> {
    let mut word = from / 64;
    if word >= bits.len() {
        return None;
    }
    let flip = |w: u64| if set { w } else { !w };
    let mut current = flip(bits[word]) & (u64::MAX << (from % 64));
    loop {
        if current != 0 {
            let x = word * 64 + current.trailing_zeros() as usize;
            return (x < width).then_some(x);
        }
        word += 1;
        if word >= bits.len() {
            return None;
        }
        current = flip(bits[word]);
    }
}

fn find(parent: &mut [u32], mut a: u32) -> u32 {
    while parent[a as usize] != a {
        let grand = parent[parent[a as usize] as usize];
        parent[a as usize] = grand;
        a = grand;
    }
    a
}

fn union(parent: &mut [u32], a: u32, b: u32) {
    let (ra, rb) = (find(parent, a), find(parent, b));
    if ra != rb {
        // The smaller label wins, so roots are the first run of each component in raster order.
        let (lo, hi) = if ra < rb { (ra, rb) } else { (rb, ra) };
        parent[hi as usize] = lo;
    }
}

/// The eight neighbours clockwise (in image coordinates, y down) starting from the left.
const NEIGHBOURS: [(i32, i32); 8] = [(-1, 0), (-1, -1), (0, -1), (1, -1), (1, 0), (1, 1), (0, 1), (-1, 1)];

/// After a move in direction `d`, the last background neighbour examined (`d - 1` from the pixel left) seen
/// from the pixel reached: `NEIGHBOURS[(d + 7) % 8] - NEIGHBOURS[d]`, as an index into [`NEIGHBOURS`].
const BACKTRACK_AFTER: [usize; 8] = [6, 6, 0, 0, 2, 2, 4, 4];

/// Traces the outer contour of the component containing `start` (its leftmost top pixel) clockwise on the
/// screen, writing pixel coordinates into `out`; stops after `max_points` (returns false then).
pub fn trace_outer(
    mask: &[u8],
    width: usize,
    height: usize,
    start: (u32, u32),
    max_points: usize,
    out: &mut Vec<(u32, u32)>,
) -> bool {
    out.clear();
    // Negative coordinates wrap to values beyond any width or height.
    let inside = |x: i32, y: i32| {
        let (x, y) = (x as u32 as usize, y as u32 as usize);
        x < width && y < height && mask[y * width + x] != 0
    };
    let (sx, sy) = (start.0 as i32, start.1 as i32);
    out.push(start);
    // We arrived at the start from the pixel to its left (background, since it is the leftmost top pixel).
    let mut current = (sx, sy);
    let mut backtrack = 0usize; // index into NEIGHBOURS of the background pixel we came from
    let mut first_move: Option<((i32, i32), usize)> = None;
    loop {
        // Scan clockwise from the backtrack neighbour for the next dark pixel.
        let mut found = None;
        for k in 1..=8 {
            let dir = (backtrack + k) % 8;
            let (dx, dy) = NEIGHBOURS[dir];
            if inside(current.0 + dx, current.1 + dy) {
                found = Some(dir);
                break;
            }
        }
        let Some(dir) = found else {
            return true; // an isolated pixel
        };
        let (dx, dy) = NEIGHBOURS[dir];
        let next = (current.0 + dx, current.1 + dy);
        // The new backtrack: the last background pixel examined, seen from `next`.
        let new_backtrack = BACKTRACK_AFTER[dir];
        // Jacob's stopping criterion: back at the start, entering it the way we first left it.
        if let Some(first) = first_move
            && current == (sx, sy)
            && first == (next, new_backtrack)
        {
            out.pop(); // the start was pushed twice
            return true;
        }
        if first_move.is_none() {
            first_move = Some((next, new_backtrack));
        }
        out.push((next.0 as u32, next.1 as u32));
        if out.len() > max_points {
            return false;
        }
        current = next;
        backtrack = new_backtrack;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn mask(rows: &[&str]) -> (Vec<u8>, usize, usize) {
        let h = rows.len();
        let w = rows[0].len();
        let data = rows.iter().flat_map(|r| r.bytes().map(|b| u8::from(b == b'#'))).collect();
        (data, w, h)
    }

    #[test]
    fn labels_separate_and_diagonal_components() {
        let (m, w, h) = mask(&["##....#", "##...#.", ".......", "...##..", "...##.."]);
        let mut l = Labeller::default();
        l.label(&m, w, h);
        assert_eq!(l.components.len(), 3);
        let areas: Vec<u32> = l.components.iter().map(|c| c.area).collect();
        assert_eq!(areas, vec![4, 2, 4]); // the diagonal pair at the top right is one component
        assert_eq!(l.components[1].start, (6, 0));
    }

    #[test]
    fn packing_and_bit_search_agree_with_bytes() {
        let row: Vec<u8> = (0..150).map(|i| u8::from((i * 37 % 11) < 4 || (70..140).contains(&i))).collect();
        let mut bits = Vec::new();
        pack_bits(&row, &mut bits);
        for x in 0..150 {
            assert_eq!((bits[x / 64] >> (x % 64)) & 1, u64::from(row[x]), "{x}");
            let expected_set = (x..150).find(|&i| row[i] != 0);
            let expected_clear = (x..150).find(|&i| row[i] == 0);
            assert_eq!(next_bit(&bits, x, true, 150), expected_set, "{x}");
            assert_eq!(next_bit(&bits, x, false, 150), expected_clear, "{x}");
        }
    }

    #[test]
    fn u_shape_is_one_component() {
        let (m, w, h) = mask(&["#...#", "#...#", "#####"]);
        let mut l = Labeller::default();
        l.label(&m, w, h);
        assert_eq!(l.components.len(), 1);
        assert_eq!(l.components[0].area, 9);
    }

    #[test]
    fn the_backtrack_table_is_the_neighbour_difference() {
        for (d, &back) in BACKTRACK_AFTER.iter().enumerate() {
            let (from, to) = (NEIGHBOURS[d], NEIGHBOURS[(d + 7) % 8]);
            assert_eq!(NEIGHBOURS[back], (to.0 - from.0, to.1 - from.1), "{d}");
        }
    }

    #[test]
    fn traces_a_square_ring_clockwise() {
        let (m, w, h) = mask(&[".....", ".###.", ".#.#.", ".###.", "....."]);
        let mut contour = Vec::new();
        assert!(trace_outer(&m, w, h, (1, 1), 100, &mut contour));
        assert_eq!(contour, vec![(1, 1), (2, 1), (3, 1), (3, 2), (3, 3), (2, 3), (1, 3), (1, 2)]);
    }

    #[test]
    fn traces_thin_shapes_and_single_pixels() {
        let (m, w, h) = mask(&["#..", ".#.", "..#"]);
        let mut contour = Vec::new();
        assert!(trace_outer(&m, w, h, (0, 0), 100, &mut contour));
        assert_eq!(contour, vec![(0, 0), (1, 1), (2, 2), (1, 1)]);
        let (m, w, h) = mask(&["#"]);
        assert!(trace_outer(&m, w, h, (0, 0), 100, &mut contour));
        assert_eq!(contour, vec![(0, 0)]);
    }
}
