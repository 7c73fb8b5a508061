//! Dense kernels of the multifrontal factorisation: partial LU *without pivoting* of a
//! column-major front.
//!
//! No pivoting is safe here: the fill matrix is a row-diagonally-dominant M-matrix
//! (diagonal 1 or 1 + alpha, off-diagonal weights summing to 1), nonsingular once one
//! pixel is known. Schur complements of a nonsingular M-matrix are nonsingular
//! M-matrices and inherit the row dominance, so every pivot is positive and Gaussian
//! elimination without pivoting has a growth factor of at most 2.
//! Skipping pivoting also keeps the sparsity pattern fixed, which is what lets the whole
//! symbolic analysis be done once per image size.
//!
//! Large blocks go through faer's triangular solves and GEMM; small fronts (most of the
//! tree's nodes, but a small share of the flops) use a plain right-looking loop, where
//! faer's per-call overhead would dominate.

use faer::linalg::matmul::matmul;
use faer::linalg::triangular_solve::{solve_lower_triangular_in_place, solve_unit_lower_triangular_in_place};
use faer::{Accum, MatMut, Par};

/// Fronts with at most this many rows are eliminated by the unblocked kernel.
pub(crate) const SMALL_FRONT: usize = 64;
/// Base-case size of the recursive square LU.
const LU_BASE: usize = 32;

/// Whether a front with `m` rows and `s` pivots is factored by the blocked (faer) path.
/// Those fronts are stored split in two (see [`partial_lu_split`]); the others in one
/// column-major block (see [`partial_lu`]).
pub(crate) fn is_blocked(m: usize, s: usize) -> bool {
    m > SMALL_FRONT && s > 4
}

/// Eliminates the first `s` unknowns of the `m x nc` column-major block `f` (leading
/// dimension `m`): on return `f[..s, ..s]` holds `L11` (unit, strictly lower) and `U11`,
/// `f[..s, s..]` holds `U12 = L11^-1 F12`, `f[s.., ..s]` holds `L21 = F21 U11^-1` and
/// `f[s.., s..]` the Schur complement `F22 - L21 U12`.
pub(crate) fn partial_lu(f: &mut [f64], m: usize, nc: usize, s: usize, par: Par) {
    debug_assert!(s <= m && s <= nc && f.len() >= m * nc);
    if is_blocked(m, s) {
        let a = MatMut::from_column_major_slice_mut(&mut f[..m * nc], m, nc);
        let (a11, a12, a21, a22) = a.split_at_mut(s, s);
        block_step(a11, a12, a21, a22, par);
        clean_upper_state();
    } else {
        unblocked(f, m, m, nc, s);
    }
}

/// [`partial_lu`] of a front stored as two column-major blocks: `top` = its first `s`
/// rows (`s x nc`, leading dimension `s`) and `bottom` = the other `m - s` rows. The top
/// block is then exactly the U rows the back substitution keeps, so a large front can
/// be factored in place in the factor storage instead of being copied there.
pub(crate) fn partial_lu_split(top: &mut [f64], bottom: &mut [f64], m: usize, nc: usize, s: usize, par: Par) {
    let u = m - s;
    let t = MatMut::from_column_major_slice_mut(&mut top[..s * nc], s, nc);
    let b = MatMut::from_column_major_slice_mut(&mut bottom[..u * nc], u, nc);
    let (a11, a12) = t.split_at_col_mut(s);
    let (a21, a22) = b.split_at_col_mut(s);
    block_step(a11, a12, a21, a22, par);
    clean_upper_state();
}

/// Clears the upper halves of the vector registers (`vzeroupper`).
///
/// Some of faer's GEMM micro-kernels return with the upper state of the AVX registers
/// dirty. Legacy-SSE code that runs afterwards on the same thread — glibc's `exp` in the
/// system build, or any caller code — then pays a state-transition penalty on every
/// instruction: measured here, building the system went from 0.03 s to 0.6 s per frame.
/// `vzeroupper` costs a cycle, so it is issued after each blocked kernel call and before
/// the libm-heavy loop.
#[inline]
pub(crate) fn clean_upper_state() {
    #[cfg(target_arch = "x86_64")]
    if std::is_x86_feature_detected!("avx") {
        // SAFETY: AVX is available (checked just above); vzeroupper has no other effect
        // on program state.
        unsafe { std::arch::x86_64::_mm256_zeroupper() };
    }
}

/// Block step: factor the leading square block `a11`, then the two triangular solves and
/// one GEMM of rank `a11.nrows()` for the rest (one large GEMM is where the flops run at
/// full speed).
fn block_step(
    mut a11: MatMut<'_, f64>,
    mut a12: MatMut<'_, f64>,
    mut a21: MatMut<'_, f64>,
    a22: MatMut<'_, f64>,
    par: Par,
) {
    lu_square(a11.as_mut(), par);
    solve_unit_lower_triangular_in_place(a11.as_ref(), a12.as_mut(), par);
    // A21 U11^-1 = (U11^-T A21^T)^T, and U11^T is lower triangular.
    solve_lower_triangular_in_place(a11.as_ref().transpose(), a21.as_mut().transpose_mut(), par);
    matmul(a22, Accum::Add, a21.as_ref(), a12.as_ref(), -1.0, par);
}

/// In-place LU without pivoting of a square block (recursive, so that most of the work
/// is GEMM).
fn lu_square(a: MatMut<'_, f64>, par: Par) {
    let n = a.nrows();
    if n <= LU_BASE {
        debug_assert_eq!(a.row_stride(), 1);
        let ld = a.col_stride() as usize;
        // SAFETY: `a` is a column-major view (unit row stride) of n x n entries with
        // column stride `ld`, so the slice below covers exactly the entries the kernel
        // touches, and we hold the unique mutable borrow.
        let f = unsafe { std::slice::from_raw_parts_mut(a.as_ptr_mut(), ld * (n - 1) + n) };
        unblocked(f, ld, n, n, n);
        return;
    }
    let n1 = n / 2;
    let (a11, a12, a21, mut a22) = a.split_at_mut(n1, n1);
    block_step(a11, a12, a21, a22.as_mut(), par);
    lu_square(a22, par);
}

/// Right-looking elimination of `np` pivots of an `nr x nc` column-major block with
/// leading dimension `ld`.
fn unblocked(f: &mut [f64], ld: usize, nr: usize, nc: usize, np: usize) {
    #[cfg(target_arch = "x86_64")]
    {
        if std::is_x86_feature_detected!("avx512f") {
            // SAFETY: the CPU supports AVX-512F (checked just above).
            unsafe { unblocked_avx512(f, ld, nr, nc, np) };
            return;
        }
        if std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma") {
            // SAFETY: the CPU supports AVX2 and FMA (checked just above).
            unsafe { unblocked_avx2(f, ld, nr, nc, np) };
            return;
        }
    }
    unblocked_generic::<false>(f, ld, nr, nc, np);
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn unblocked_avx2(f: &mut [f64], ld: usize, nr: usize, nc: usize, np: usize) {
    unblocked_generic::<true>(f, ld, nr, nc, np)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,fma")]
unsafe fn unblocked_avx512(f: &mut [f64], ld: usize, nr: usize, nc: usize, np: usize) {
    unblocked_generic::<true>(f, ld, nr, nc, np)
}

/// `a - l * u`, fused where the CPU has FMA (without it `mul_add` is a slow libm call).
#[inline(always)]
fn nmadd<const FMA: bool>(a: f64, l: f64, u: f64) -> f64 {
    if FMA {
        (-l).mul_add(u, a)
    } else {
        a - l * u
    }
}

/// Pivots are taken four at a time: the 4-column panel is factored on its own, then
/// every trailing column gets one rank-4 update, which reads and writes each entry once
/// per four pivots instead of once per pivot (the rank-1 form is load/store bound).
#[inline(always)]
fn unblocked_generic<const FMA: bool>(f: &mut [f64], ld: usize, nr: usize, nc: usize, np: usize) {
    let mut j = 0;
    while j + 4 <= np {
        let (head, tail) = f.split_at_mut(((j + 4) * ld).min(f.len()));
        // Panel: columns j..j+4, rank-1 steps confined to the panel.
        for jj in j..j + 4 {
            let (ph, pt) = head.split_at_mut(((jj + 1) * ld).min(head.len()));
            let colj = &mut ph[jj * ld..jj * ld + nr];
            let inv = 1.0 / colj[jj];
            for v in &mut colj[jj + 1..nr] {
                *v *= inv;
            }
            let l = &colj[jj + 1..nr];
            for c in jj + 1..j + 4 {
                let col = &mut pt[(c - jj - 1) * ld..(c - jj - 1) * ld + nr];
                let t = col[jj];
                for (d, &li) in col[jj + 1..nr].iter_mut().zip(l) {
                    *d = nmadd::<FMA>(*d, li, t);
                }
            }
        }
        let l0 = &head[j * ld..j * ld + nr];
        let l1 = &head[(j + 1) * ld..(j + 1) * ld + nr];
        let l2 = &head[(j + 2) * ld..(j + 2) * ld + nr];
        let l3 = &head[(j + 3) * ld..(j + 3) * ld + nr];
        let (a10, a20, a21) = (l0[j + 1], l0[j + 2], l1[j + 2]);
        let (a30, a31, a32) = (l0[j + 3], l1[j + 3], l2[j + 3]);
        let (l0, l1, l2, l3) = (&l0[j + 4..], &l1[j + 4..], &l2[j + 4..], &l3[j + 4..]);
        for c in j + 4..nc {
            let col = &mut tail[(c - j - 4) * ld..(c - j - 4) * ld + nr];
            // U rows of the four pivots: forward substitution with the unit 4x4 L block.
            let u0 = col[j];
            let u1 = nmadd::<FMA>(col[j + 1], a10, u0);
            let u2 = nmadd::<FMA>(nmadd::<FMA>(col[j + 2], a20, u0), a21, u1);
            let u3 = nmadd::<FMA>(nmadd::<FMA>(nmadd::<FMA>(col[j + 3], a30, u0), a31, u1), a32, u2);
            col[j + 1] = u1;
            col[j + 2] = u2;
            col[j + 3] = u3;
            if u0 == 0.0 && u1 == 0.0 && u2 == 0.0 && u3 == 0.0 {
                continue; // structurally zero column (common in small fronts)
            }
            let rest = &mut col[j + 4..nr];
            for ((((d, &x0), &x1), &x2), &x3) in rest.iter_mut().zip(l0).zip(l1).zip(l2).zip(l3) {
                *d = nmadd::<FMA>(
                    nmadd::<FMA>(nmadd::<FMA>(nmadd::<FMA>(*d, x0, u0), x1, u1), x2, u2),
                    x3,
                    u3,
                );
            }
        }
        j += 4;
    }
    // Remaining 0-3 pivots: rank-1 steps.
    for j in j..np {
        let (head, tail) = f.split_at_mut(((j + 1) * ld).min(f.len()));
        let colj = &mut head[j * ld..j * ld + nr];
        let inv = 1.0 / colj[j];
        for v in &mut colj[j + 1..nr] {
            *v *= inv;
        }
        let l = &colj[j + 1..nr];
        for c in j + 1..nc {
            let col = &mut tail[(c - j - 1) * ld..(c - j - 1) * ld + nr];
            let t = col[j];
            if t != 0.0 {
                for (d, &li) in col[j + 1..nr].iter_mut().zip(l) {
                    *d = nmadd::<FMA>(*d, li, t);
                }
            }
        }
    }
}
