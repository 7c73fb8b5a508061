//! Numeric phase: multifrontal LU without pivoting over the nested-dissection tree, with
//! the forward substitution fused into the factorisation.
//!
//! Each frame has a new matrix and a single right-hand side, so the L factor is never
//! needed after its Schur update: the rhs rides along as one extra column of every front
//! (`m x (m+1)`), which makes the forward solve `L y = b` fall out of the elimination.
//! Only the U rows (`U11`, `U12` and `y`) are kept, for the back substitution, which
//! halves the factor memory.
//!
//! Parallelism: the two halves of a dissection are independent, so large subtrees are
//! forked with `rayon::join`; the few large fronts near the root, where the tree has
//! run out of parallelism, let faer parallelise their GEMM instead. The factor storage
//! and the solution vector are laid out in postorder, so each subtree owns a contiguous
//! range and the recursion hands out disjoint `&mut` slices (no shared mutable state
//! apart from the buffer pool).

use std::sync::Mutex;

use super::dense;
use super::nd::Symbolic;
use faer::Par;

/// Sibling subtrees are factored in parallel when both have at least this many pixels.
const FORK_PIXELS: usize = 2048;
/// Fronts with at least this many rows let faer parallelise their dense kernels.
const PAR_FRONT: usize = 384;

/// Fronts at least this large (f64 entries) come from the pool; smaller ones are cheap
/// to get from the allocator.
const POOL_MIN: usize = 1 << 14;
/// At most this many front buffers are kept.
const POOL_MAX: usize = 64;

/// Work buffers kept across fills. Without it, every fill would map, fault in and zero
/// the ~160 MB of factor storage and the large fronts afresh (measured: ~10% of a
/// frame's time spent in the kernel's page-fault path).
#[derive(Default)]
pub(crate) struct Pool {
    fronts: Mutex<Vec<Vec<f64>>>,
    factors: Mutex<Vec<Vec<f64>>>,
}

impl Pool {
    fn lock(m: &Mutex<Vec<Vec<f64>>>) -> std::sync::MutexGuard<'_, Vec<Vec<f64>>> {
        // A panic elsewhere cannot leave a Vec<Vec<f64>> inconsistent.
        m.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// A zeroed buffer of `len` entries.
    fn take_front(&self, len: usize) -> Vec<f64> {
        if len < POOL_MIN {
            return vec![0.0; len];
        }
        let mut v = {
            let mut g = Self::lock(&self.fronts);
            let best = (0..g.len())
                .filter(|&i| g[i].capacity() >= len)
                .min_by_key(|&i| g[i].capacity());
            match best {
                Some(i) => g.swap_remove(i),
                None => Vec::new(),
            }
        };
        v.clear();
        v.resize(len, 0.0);
        v
    }

    fn give_front(&self, v: Vec<f64>) {
        if v.capacity() >= POOL_MIN {
            let mut g = Self::lock(&self.fronts);
            if g.len() < POOL_MAX {
                g.push(v);
            }
        }
    }

    /// A buffer of `len` entries with arbitrary (stale but initialised) contents: the
    /// factor storage is fully overwritten by every fill.
    fn take_factor(&self, len: usize) -> Vec<f64> {
        let mut v = Self::lock(&self.factors).pop().unwrap_or_default();
        v.resize(len, 0.0);
        v
    }

    fn give_factor(&self, v: Vec<f64>) {
        Self::lock(&self.factors).push(v);
    }

    pub fn clear(&self) {
        Self::lock(&self.fronts).clear();
        Self::lock(&self.factors).clear();
    }

    pub fn bytes(&self) -> usize {
        let sum =
            |m: &Mutex<Vec<Vec<f64>>>| -> usize { Self::lock(m).iter().map(|v| v.capacity() * 8).sum() };
        sum(&self.fronts) + sum(&self.factors)
    }
}

impl std::fmt::Debug for Pool {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Pool").field("bytes", &self.bytes()).finish()
    }
}

/// The Schur complement a node passes to its parent: the trailing `u x (u+1)` block of
/// its front (ring rows, ring columns + the rhs column), left in place in the buffer
/// that holds the front's ring rows.
struct Contribution {
    data: Vec<f64>,
    ld: usize,
    /// Position of the block's (0, 0) entry in `data`'s rows and columns.
    row_off: usize,
    col_off: usize,
    u: usize,
}

impl Contribution {
    #[inline]
    fn col(&self, j: usize) -> &[f64] {
        let start = (self.col_off + j) * self.ld + self.row_off;
        &self.data[start..start + self.u]
    }
}

/// A front being assembled: rows `0..split` in `top` (leading dimension `split`), rows
/// `split..m` in `bottom` (leading dimension `m - split`), `m + 1` columns.
struct FrontMut<'a> {
    top: &'a mut [f64],
    bottom: &'a mut [f64],
    split: usize,
    m: usize,
}

/// Everything a numeric pass reads, shared by all tasks.
struct Ctx<'a> {
    sym: &'a Symbolic,
    pool: &'a Pool,
    coef: &'a [f64],
    rhs: &'a [f64],
    /// Fork subtrees and let faer use threads (off when the caller already runs frames
    /// in parallel: then per-frame forking only adds synchronisation).
    parallel: bool,
}

impl Ctx<'_> {
    /// Whether to process the subtrees of `a` and `b` in parallel.
    fn fork(&self, a: usize, b: usize, min_pixels: usize) -> bool {
        self.parallel && self.sym.nodes[a].sub_pixels.min(self.sym.nodes[b].sub_pixels) >= min_pixels
    }
}

/// Solves `A x = b` for the stencil matrix `coef` (see `system.rs`) and `rhs`, both in
/// row-major pixel order, returning `x` in the same order.
pub(crate) fn solve(sym: &Symbolic, pool: &Pool, coef: &[f64], rhs: &[f64], parallel: bool) -> Vec<f64> {
    let n = sym.width * sym.height;
    debug_assert_eq!(coef.len(), 9 * n);
    debug_assert_eq!(rhs.len(), n);
    let cx = Ctx {
        sym,
        pool,
        coef,
        rhs,
        parallel,
    };
    let root = sym.root();
    let mut ustore = pool.take_factor(sym.u_len);
    let c = factor(&cx, root, &mut ustore);
    pool.give_front(c.data);
    let mut xperm = vec![0.0f64; n];
    back(&cx, root, &ustore, &[], &mut xperm);
    pool.give_factor(ustore);
    let mut x = vec![0.0f64; n];
    for (&p, &v) in sym.perm.iter().zip(&xperm) {
        x[p as usize] = v;
    }
    x
}

/// Factors the subtree of node `id`; `ustore` is the subtree's range of the factor
/// storage. Returns the node's contribution block.
fn factor(cx: &Ctx<'_>, id: usize, ustore: &mut [f64]) -> Contribution {
    let (sym, pool) = (cx.sym, cx.pool);
    let node = &sym.nodes[id];
    let base = node.sub_u_start;
    let (sub, own) = ustore.split_at_mut(node.u_off - base);
    let contribs: Vec<Contribution> = match *node.children.as_slice() {
        [] => Vec::new(),
        [a] => vec![factor(cx, a, sub)],
        [a, b] => {
            let (sa, sb) = sub.split_at_mut(sym.nodes[b].sub_u_start - base);
            if cx.fork(a, b, FORK_PIXELS) {
                let (ca, cb) = rayon::join(|| factor(cx, a, sa), || factor(cx, b, sb));
                vec![ca, cb]
            } else {
                vec![factor(cx, a, sa), factor(cx, b, sb)]
            }
        }
        _ => unreachable!("dissection nodes have at most two children"),
    };

    let (m, s) = (node.m(), node.npiv);
    let (u, nc) = (m - s, m + 1);
    let par = if cx.parallel && m >= PAR_FRONT {
        Par::rayon(0)
    } else {
        Par::Seq
    };
    let own = &mut own[..s * nc];
    if node.split_row == s {
        // Blocked path: the pivot rows are assembled and factored in place in the factor
        // storage; only the ring rows need a separate buffer.
        own.fill(0.0);
        let mut bottom = pool.take_front(u * nc);
        assemble(
            cx,
            id,
            FrontMut {
                top: own,
                bottom: &mut bottom,
                split: s,
                m,
            },
            contribs,
        );
        dense::partial_lu_split(own, &mut bottom, m, nc, s, par);
        Contribution {
            data: bottom,
            ld: u,
            row_off: 0,
            col_off: s,
            u,
        }
    } else {
        // Small front: one block, then the pivot rows are copied to the factor storage.
        let mut f = pool.take_front(m * nc);
        assemble(
            cx,
            id,
            FrontMut {
                top: &mut f,
                bottom: &mut [],
                split: m,
                m,
            },
            contribs,
        );
        dense::partial_lu(&mut f, m, nc, s, par);
        // Keep rows 0..s (U11, U12, y), column-major s x (m+1).
        for j in 0..nc {
            own[j * s..(j + 1) * s].copy_from_slice(&f[j * m..j * m + s]);
        }
        Contribution {
            data: f,
            ld: m,
            row_off: s,
            col_off: s,
            u,
        }
    }
}

/// Assembles node `id`'s front: original entries, the rhs of its pivots (column `m`),
/// and its children's contribution blocks (which go back to the pool).
fn assemble(cx: &Ctx<'_>, id: usize, f: FrontMut<'_>, contribs: Vec<Contribution>) {
    let node = &cx.sym.nodes[id];
    let (top_plan, bottom_plan) = node.plan.split_at(node.plan_top);
    let top_len = f.top.len();
    for &(dst, src) in top_plan {
        f.top[dst as usize] += cx.coef[src as usize];
    }
    for &(dst, src) in bottom_plan {
        f.bottom[dst as usize - top_len] += cx.coef[src as usize];
    }
    let rhs_col = f.m * f.split;
    for (i, &p) in node.front[..node.npiv].iter().enumerate() {
        f.top[rhs_col + i] = cx.rhs[p as usize];
    }
    let mut f = f;
    for (c, (map, runs)) in contribs
        .into_iter()
        .zip(node.child_maps.iter().zip(&node.child_runs))
    {
        extend_add(&mut f, &c, map, runs);
        cx.pool.give_front(c.data);
    }
}

/// Adds a child's contribution block into the parent front. `map` sends child ring
/// positions to front positions; `runs` is the same map as contiguous runs (none
/// crossing the front's block split), used for the rows: the inner, vectorisable loop.
fn extend_add(f: &mut FrontMut<'_>, c: &Contribution, map: &[u32], runs: &[(u32, u32, u32)]) {
    #[cfg(target_arch = "x86_64")]
    if std::is_x86_feature_detected!("avx2") {
        // SAFETY: the CPU supports AVX2 (checked just above).
        unsafe { extend_add_avx2(f, c, map, runs) };
        return;
    }
    extend_add_generic(f, c, map, runs)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn extend_add_avx2(f: &mut FrontMut<'_>, c: &Contribution, map: &[u32], runs: &[(u32, u32, u32)]) {
    extend_add_generic(f, c, map, runs)
}

#[inline(always)]
fn extend_add_generic(f: &mut FrontMut<'_>, c: &Contribution, map: &[u32], runs: &[(u32, u32, u32)]) {
    debug_assert_eq!(map.len(), c.u);
    let (split, m) = (f.split, f.m);
    let bld = m - split;
    // Column u of the contribution is its rhs column, which maps to column m.
    let dst_cols = map.iter().map(|&q| q as usize).chain(std::iter::once(m));
    for (j, col) in dst_cols.enumerate() {
        let tcol = &mut f.top[col * split..(col + 1) * split];
        let bcol = &mut f.bottom[col * bld..(col + 1) * bld];
        let scol = c.col(j);
        for &(s0, d0, len) in runs {
            let (s0, d0, len) = (s0 as usize, d0 as usize, len as usize);
            let dst = if d0 < split {
                &mut tcol[d0..d0 + len]
            } else {
                &mut bcol[d0 - split..d0 - split + len]
            };
            for (d, &v) in dst.iter_mut().zip(&scol[s0..s0 + len]) {
                *d += v;
            }
        }
    }
}

/// Back substitution `U x = y` over the subtree of `id`, top-down. `xring` holds the
/// solution at the node's ring; `xsub` is the subtree's range of the solution in
/// elimination order.
fn back(cx: &Ctx<'_>, id: usize, ustore: &[f64], xring: &[f64], xsub: &mut [f64]) {
    let node = &cx.sym.nodes[id];
    let (m, s) = (node.m(), node.npiv);
    let u = m - s;
    let blk = &ustore[node.u_off..node.u_off + s * (m + 1)];
    // Solution on the whole front: pivots (computed here) then ring (given).
    let mut xf = vec![0.0f64; m];
    xf[s..].copy_from_slice(xring);
    {
        let t = &mut xf[..s];
        t.copy_from_slice(&blk[m * s..m * s + s]);
        for (j, &xj) in xring.iter().enumerate() {
            if xj != 0.0 {
                let col = &blk[(s + j) * s..(s + j + 1) * s];
                for (ti, &cij) in t.iter_mut().zip(col) {
                    *ti -= cij * xj;
                }
            }
        }
        for i in (0..s).rev() {
            let col = &blk[i * s..i * s + i + 1];
            let xi = t[i] / col[i];
            t[i] = xi;
            for (tk, &ck) in t[..i].iter_mut().zip(&col[..i]) {
                *tk -= ck * xi;
            }
        }
    }
    debug_assert_eq!(xring.len(), u);
    let (sub, own) = xsub.split_at_mut(node.piv_start - node.sub_piv_start);
    own.copy_from_slice(&xf[..s]);

    let ring_of = |k: usize| -> Vec<f64> { node.child_maps[k].iter().map(|&i| xf[i as usize]).collect() };
    match *node.children.as_slice() {
        [] => {}
        [a] => back(cx, a, ustore, &ring_of(0), sub),
        [a, b] => {
            let split = cx.sym.nodes[b].sub_piv_start - node.sub_piv_start;
            let (sa, sb) = sub.split_at_mut(split);
            let (ra, rb) = (ring_of(0), ring_of(1));
            if cx.fork(a, b, 4 * FORK_PIXELS) {
                rayon::join(|| back(cx, a, ustore, &ra, sa), || back(cx, b, ustore, &rb, sb));
            } else {
                back(cx, a, ustore, &ra, sa);
                back(cx, b, ustore, &rb, sb);
            }
        }
        _ => unreachable!(),
    }
}
