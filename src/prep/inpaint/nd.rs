//! Symbolic analysis: a geometric nested dissection of the pixel grid and the
//! multifrontal assembly tree it induces.
//!
//! Why geometric: the matrix pattern is the 9-point stencil of the image grid and does
//! not depend on the frame, so the ordering can be read off the geometry instead of
//! being searched for (AMD/COLAMD on 300k unknowns costs more than the whole numeric
//! factorisation here, and gives worse fill). A full pixel line disconnects a 9-point
//! stencil (pixels two columns apart are not coupled), so each domain (a rectangle) is
//! split by its middle row or column into two independent halves plus the line, which
//! is eliminated after both halves. Small domains become dense leaf fronts.
//!
//! Every node of the tree owns a set of pivots (a separator line, or a whole leaf
//! rectangle) and its front is `pivots ++ ring`, where `ring` is the 1-pixel frame around
//! the node's rectangle clipped to the image. The ring always lies on separators of
//! ancestors, so it is exactly the set of later unknowns the node's Schur complement
//! couples (its "contribution block"), and a child's ring is contained in its parent's
//! front — which makes the extend-add maps below well defined.
//!
//! Everything here depends on (width, height) only and is computed once per size.

/// Sentinel for "not in the current front".
const NONE: u32 = u32::MAX;

/// Domains with at most this many pixels are eliminated as one dense front. Below ~32
/// the flop count barely changes (the grid is sparse inside a leaf either way), while
/// fewer, larger leaves cut the per-node overhead.
pub(crate) const DEFAULT_LEAF_AREA: usize = 24;

#[derive(Clone, Debug)]
pub(crate) struct Node {
    /// Number of pivots `s` (the first `s` entries of `front`).
    pub npiv: usize,
    /// Pixel indices of the front: pivots first, then the ring. `m = front.len()`.
    pub front: Vec<u32>,
    /// Child node ids (0, 1 or 2), in postorder.
    pub children: Vec<usize>,
    /// For each child: position in this front of each entry of the child's ring.
    pub child_maps: Vec<Vec<u32>>,
    /// The same maps as runs `(start in child ring, start in this front, length)`.
    pub child_runs: Vec<Vec<(u32, u32, u32)>>,
    /// The front is stored as two column-major blocks, rows `0..split_row` (leading
    /// dimension `split_row`) followed by rows `split_row..m`: `split_row = npiv` for
    /// fronts on the blocked path (the top block then *is* the node's factor storage),
    /// `m` (a single block) for the others.
    pub split_row: usize,
    /// Original matrix entries to add into the front: `(dst, src)` with `dst` the index
    /// into the concatenated blocks (see `split_row`) of the `m x (m+1)` front and `src`
    /// the index into the 9-per-pixel stencil coefficients. Sorted by `dst`.
    pub plan: Vec<(u32, u32)>,
    /// Number of `plan` entries that fall in the top block.
    pub plan_top: usize,
    /// Offset of this node's pivots in the elimination order.
    pub piv_start: usize,
    /// Offset of the first pivot of this node's subtree (subtrees are contiguous).
    pub sub_piv_start: usize,
    /// Offset of this node's `s x (m+1)` block of U (and the forward-solved rhs) in the
    /// factor storage, and of its subtree's first block.
    pub u_off: usize,
    pub sub_u_start: usize,
    /// Pixels in the subtree (a measure of its work, for deciding to fork).
    pub sub_pixels: usize,
}

impl Node {
    pub fn m(&self) -> usize {
        self.front.len()
    }
    pub fn ring(&self) -> &[u32] {
        &self.front[self.npiv..]
    }
}

/// The assembly tree for one image size. Nodes are stored in postorder; the root is last.
#[derive(Clone, Debug)]
pub(crate) struct Symbolic {
    pub width: usize,
    pub height: usize,
    pub nodes: Vec<Node>,
    /// Elimination order: `perm[k]` is the pixel eliminated k-th.
    pub perm: Vec<u32>,
    /// Total length of the U factor storage (f64 entries).
    pub u_len: usize,
    /// Floating-point operations of one numeric factorisation (dense fronts).
    pub flops: f64,
}

struct Builder {
    width: usize,
    height: usize,
    leaf_area: usize,
    nodes: Vec<Node>,
    perm: Vec<u32>,
    u_len: usize,
    flops: f64,
    /// Scratch: position of each pixel in the front being built, or NONE.
    pos: Vec<u32>,
}

impl Symbolic {
    pub fn new(width: usize, height: usize, leaf_area: usize) -> Self {
        let n = width * height;
        let mut b = Builder {
            width,
            height,
            leaf_area: leaf_area.max(1),
            nodes: Vec::new(),
            perm: Vec::with_capacity(n),
            u_len: 0,
            flops: 0.0,
            pos: vec![NONE; n],
        };
        b.build(0, height, 0, width);
        debug_assert_eq!(b.perm.len(), n);
        Symbolic {
            width,
            height,
            nodes: b.nodes,
            perm: b.perm,
            u_len: b.u_len,
            flops: b.flops,
        }
    }

    pub fn root(&self) -> usize {
        self.nodes.len() - 1
    }

    /// Bytes held by this analysis (for diagnostics).
    pub fn memory_bytes(&self) -> usize {
        let mut b = self.perm.len() * 4;
        for nd in &self.nodes {
            b += std::mem::size_of::<Node>()
                + nd.front.len() * 4
                + nd.plan.len() * 8
                + nd.child_maps.iter().map(|m| m.len() * 4).sum::<usize>();
        }
        b
    }
}

impl Builder {
    /// Builds the subtree of the rectangle rows `r0..r1`, cols `c0..c1` (non-empty) and
    /// returns its root's node id.
    fn build(&mut self, r0: usize, r1: usize, c0: usize, c1: usize) -> usize {
        let (h, w) = (r1 - r0, c1 - c0);
        let sub_piv_start = self.perm.len();
        let sub_u_start = self.u_len;
        let mut children = Vec::new();
        let mut pivots: Vec<u32> = Vec::new();
        if h * w <= self.leaf_area {
            for r in r0..r1 {
                for c in c0..c1 {
                    pivots.push((r * self.width + c) as u32);
                }
            }
        } else if w >= h {
            // Split by the middle column: it is the shorter of the two possible lines.
            let mid = c0 + w / 2;
            if mid > c0 {
                children.push(self.build(r0, r1, c0, mid));
            }
            if mid + 1 < c1 {
                children.push(self.build(r0, r1, mid + 1, c1));
            }
            pivots.extend((r0..r1).map(|r| (r * self.width + mid) as u32));
        } else {
            let mid = r0 + h / 2;
            if mid > r0 {
                children.push(self.build(r0, mid, c0, c1));
            }
            if mid + 1 < r1 {
                children.push(self.build(mid + 1, r1, c0, c1));
            }
            pivots.extend((c0..c1).map(|c| (mid * self.width + c) as u32));
        }

        // Front = pivots ++ ring (the clipped 1-pixel frame around the rectangle). The
        // ring is listed side by side (top row, bottom row, left column, right column),
        // and separators along their line, so that each side of a child's ring is a
        // contiguous run of its parent's front: extend-add then works on a few long runs
        // instead of scattering entry by entry.
        let npiv = pivots.len();
        let mut front = pivots;
        let (ec0, ec1) = (c0.saturating_sub(1), (c1 + 1).min(self.width));
        let px = |r: usize, c: usize| (r * self.width + c) as u32;
        if r0 > 0 {
            front.extend((ec0..ec1).map(|c| px(r0 - 1, c)));
        }
        if r1 < self.height {
            front.extend((ec0..ec1).map(|c| px(r1, c)));
        }
        if c0 > 0 {
            front.extend((r0..r1).map(|r| px(r, c0 - 1)));
        }
        if c1 < self.width {
            front.extend((r0..r1).map(|r| px(r, c1)));
        }
        let m = front.len();
        for (i, &p) in front.iter().enumerate() {
            self.pos[p as usize] = i as u32;
        }

        let child_maps: Vec<Vec<u32>> = children
            .iter()
            .map(|&ch| {
                self.nodes[ch]
                    .ring()
                    .iter()
                    .map(|&q| {
                        let i = self.pos[q as usize];
                        debug_assert_ne!(i, NONE, "child ring not inside parent front");
                        i
                    })
                    .collect()
            })
            .collect();

        let split_row = if super::dense::is_blocked(m, npiv) {
            npiv
        } else {
            m
        };
        let child_runs = child_maps
            .iter()
            .map(|map| runs_of(map, split_row as u32))
            .collect();
        let top_len = split_row * (m + 1);
        let enc = |i: u32, j: u32| -> u32 {
            let (i, j) = (i as usize, j as usize);
            let d = if i < split_row {
                i + j * split_row
            } else {
                top_len + (i - split_row) + j * (m - split_row)
            };
            d as u32
        };

        // Original entries. Row p (a pivot) goes in whole, restricted to the front (its
        // other neighbours belong to child domains, whose fronts carried those entries).
        // Column p's entries in ring rows are added here too; those in pivot rows are
        // covered by the row loop.
        let mut plan = Vec::with_capacity(npiv * 9);
        for (i, &p) in front[..npiv].iter().enumerate() {
            let p = p as usize;
            let (r, c) = ((p / self.width) as isize, (p % self.width) as isize);
            let i = i as u32;
            plan.push((enc(i, i), (9 * p + super::system::DIAG) as u32));
            for (k, &(dr, dc)) in super::system::NEIGHBOURS.iter().enumerate() {
                let (rr, cc) = (r + dr, c + dc);
                if rr < 0 || cc < 0 || rr as usize >= self.height || cc as usize >= self.width {
                    continue;
                }
                let q = rr as usize * self.width + cc as usize;
                let j = self.pos[q];
                if j == NONE {
                    continue;
                }
                plan.push((enc(i, j), (9 * p + k) as u32));
                if (j as usize) >= npiv {
                    plan.push((enc(j, i), (9 * q + 7 - k) as u32));
                }
            }
        }
        // Sequential access to the front while assembling.
        plan.sort_unstable_by_key(|&(d, _)| d);
        let plan_top = plan.partition_point(|&(d, _)| (d as usize) < top_len);

        for &p in &front {
            self.pos[p as usize] = NONE;
        }

        let (s, u) = (npiv as f64, (m - npiv) as f64);
        self.flops += 2.0 / 3.0 * s * s * s + 2.0 * s * s * (u + 1.0) + 2.0 * s * u * (u + 1.0);
        let piv_start = self.perm.len();
        self.perm.extend_from_slice(&front[..npiv]);
        let u_off = self.u_len;
        self.u_len += npiv * (m + 1);
        self.nodes.push(Node {
            npiv,
            front,
            children,
            child_maps,
            child_runs,
            split_row,
            plan,
            plan_top,
            piv_start,
            sub_piv_start,
            u_off,
            sub_u_start,
            sub_pixels: h * w,
        });
        self.nodes.len() - 1
    }
}

/// Splits a position map into maximal runs of consecutive positions that do not cross
/// `split` (the boundary between the two storage blocks of the front).
fn runs_of(map: &[u32], split: u32) -> Vec<(u32, u32, u32)> {
    let mut runs: Vec<(u32, u32, u32)> = Vec::new();
    for (i, &d) in map.iter().enumerate() {
        match runs.last_mut() {
            Some((s, d0, len)) if *s + *len == i as u32 && *d0 + *len == d && d != split => *len += 1,
            _ => runs.push((i as u32, d, 1)),
        }
    }
    runs
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Each pixel is eliminated once; every neighbour of a pivot is either in the same
    /// front or was eliminated in the node's subtree; rings are inside parent fronts.
    #[test]
    fn tree_is_a_valid_elimination() {
        for &(w, h, leaf) in &[(7, 5, 4), (13, 11, 1), (64, 48, 24), (1, 9, 2), (10, 1, 3)] {
            let s = Symbolic::new(w, h, leaf);
            let mut seen = vec![false; w * h];
            for &p in &s.perm {
                assert!(!seen[p as usize]);
                seen[p as usize] = true;
            }
            assert!(seen.iter().all(|&b| b));
            let mut order = vec![0usize; w * h];
            for (k, &p) in s.perm.iter().enumerate() {
                order[p as usize] = k;
            }
            for nd in &s.nodes {
                // ring pixels are eliminated after this node
                for &q in nd.ring() {
                    assert!(order[q as usize] >= nd.piv_start + nd.npiv);
                }
                // neighbours of a pivot: in the front, or eliminated earlier in the subtree
                for &p in &nd.front[..nd.npiv] {
                    let (r, c) = ((p as usize / w) as isize, (p as usize % w) as isize);
                    for &(dr, dc) in &crate::prep::inpaint::system::NEIGHBOURS {
                        let (rr, cc) = (r + dr, c + dc);
                        if rr < 0 || cc < 0 || rr >= h as isize || cc >= w as isize {
                            continue;
                        }
                        let q = (rr * w as isize + cc) as u32;
                        if !nd.front.contains(&q) {
                            let o = order[q as usize];
                            assert!(o >= nd.sub_piv_start && o < nd.piv_start);
                        }
                    }
                }
            }
            assert!(s.nodes[s.root()].ring().is_empty());
            // the runs reproduce the maps, and are few
            for nd in &s.nodes {
                for (map, runs) in nd.child_maps.iter().zip(&nd.child_runs) {
                    let mut again = Vec::new();
                    for &(_, d, len) in runs {
                        again.extend(d..d + len);
                    }
                    assert_eq!(&again, map);
                    let split = nd.split_row as u32;
                    assert!(runs.iter().all(|&(_, d, len)| d >= split || d + len <= split));
                    assert!(runs.len() <= 10, "{} runs", runs.len());
                }
            }
        }
    }
}
