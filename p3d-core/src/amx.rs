//! Float32 matrix products on Intel AMX, by the bf16x3 split.
//!
//! AMX multiplies bfloat16 matrices (8 significant bits) into float32 accumulators, about
//! 16x the float32 FMA rate of a core's AVX-512 units. A float32 `x` is split exactly into
//! three bfloat16 parts, `x = x1 + x2 + x3` (`x1` rounds `x` to 8 bits, `x2` rounds the
//! remainder, `x3` is what is left; 24 bits in all). A product `a * b` is then the sum of
//! the six part products whose size is at least 2^-16 of it,
//!
//! ```text
//! a1 b1 + a1 b2 + a2 b1 + a1 b3 + a2 b2 + a3 b1      (dropped: a2 b3, a3 b2, a3 b3 ~ 2^-24)
//! ```
//!
//! each part product exact in float32, so a row-times-column sum lands as close to the exact
//! one as a float32 dot product does (measured on 256-term products: 1-3e-7 of the largest
//! result, against 5e-7 for the `gemm` crate's float32 kernel). Six AMX products still run
//! at about 2x the float32 rate (`BENCHMARKS.md`). Henry, Tang and Heinecke, "Leveraging the
//! bfloat16 artificial intelligence datatype for higher-precision computations" (ARITH 2019)
//! call this bf16x6.
//!
//! Used where the network's matrix products are (see [`available`]): the Winograd
//! convolutions' 16 products per block and the 1x1 convolutions. Only x86_64 Linux, with
//! AMX-BF16 in the CPU and the kernel's permission for the tile state; everything else, or
//! `P3D_AMX=off`, takes the float32 `gemm` path.
//!
//! Layouts (bfloat16 parts as `u16`, tile rows of 64 bytes, [`Line`]):
//! - the left operand ([`PackedA`], m x k, the weights: packed once, at load time):
//!   `[part][m/16][k/32]` tiles of 16 rows x 32 k;
//! - the right operand ([`PackedB`], k x n, the activations: packed per call):
//!   `[part][n/16][k/32]` tiles of 16 k-pairs x 16 columns x 2 (AMX's "VNNI" pairs).
//!
//! m is padded to a multiple of 16, n and k to multiples of 32, with zeros.
//!
//! Prepared-weights files (`crate::prepared`) hold [`PackedA`] lines as they are: a change
//! to this layout or to the split must change the identity string there, so that old
//! files are not used.

/// One 64-byte tile row: 32 bfloat16 values.
#[repr(C, align(64))]
#[derive(Clone, Copy)]
pub struct Line(pub [u16; 32]);

/// Lines per 16 x 64-byte tile.
const TILE: usize = 16;

fn pad32(x: usize) -> usize {
    x.div_ceil(32) * 32
}

/// Round-to-nearest-even of float32 bits to bfloat16, as float32 bits (low half zero).
/// Finite inputs only (this network's activations and weights).
#[inline(always)]
fn bf16_bits(b: u32) -> u32 {
    b.wrapping_add(0x7fff + ((b >> 16) & 1)) & 0xffff_0000
}

/// The three bfloat16 parts of `x` (as the high halves of float32 bits): `x = x1 + x2 + x3`
/// exactly for normal `x` (each remainder is exact in float32).
#[inline(always)]
fn split3(x: f32) -> [u32; 3] {
    let h1 = bf16_bits(x.to_bits());
    let r1 = x - f32::from_bits(h1);
    let h2 = bf16_bits(r1.to_bits());
    let r2 = r1 - f32::from_bits(h2);
    [h1 >> 16, h2 >> 16, bf16_bits(r2.to_bits()) >> 16]
}

/// Whether AMX products are used: the CPU has AMX-TILE and AMX-BF16 (and AVX-512 with
/// AVX512-BF16 for the packing), the kernel granted this process the tile state (`arch_prctl`
/// `ARCH_REQ_XCOMP_PERM`), and `P3D_AMX` is not `off`. Checked once.
pub fn available() -> bool {
    static ON: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    *ON.get_or_init(|| std::env::var("P3D_AMX").map_or(true, |v| v != "off") && imp::detect())
}

/// Why [`available`] is false, or "on" (for benchmark and test output).
pub fn describe() -> &'static str {
    if available() {
        "on (bf16x3 on AMX)"
    } else if std::env::var("P3D_AMX").is_ok_and(|v| v == "off") {
        "off (P3D_AMX=off)"
    } else {
        "off (no AMX-BF16 on this CPU, or no tile permission)"
    }
}

/// A left operand (m x k, row-major float32) split and packed for [`gemm()`](fn@gemm).
pub struct PackedA {
    m: usize,
    k: usize,
    mp: usize,
    kp: usize,
    lines: Lines,
}

/// Where a [`PackedA`]'s lines live: its own buffer, or a read-only mapped file that holds
/// them as [`PackedA::write_to`] wrote them (`crate::prepared`).
enum Lines {
    Owned(Vec<Line>),
    Mapped {
        map: std::sync::Arc<memmap2::Mmap>,
        offset: usize,
        len: usize,
    },
}

impl Lines {
    fn get(&self) -> &[Line] {
        match self {
            Lines::Owned(v) => v,
            // SAFETY: `PackedA::from_mapped` checked that offset..offset + 64 len lies in
            // the map and that offset is 64-byte aligned (the map is page aligned); the
            // map is read-only and lives as long as `self`; any bytes are valid `Line`s.
            Lines::Mapped { map, offset, len } => unsafe {
                std::slice::from_raw_parts(map.as_ptr().add(*offset) as *const Line, *len)
            },
        }
    }

    fn owned(&mut self) -> &mut Vec<Line> {
        if let Lines::Mapped { .. } = self {
            *self = Lines::Owned(Vec::new());
        }
        match self {
            Lines::Owned(v) => v,
            Lines::Mapped { .. } => unreachable!(),
        }
    }
}

impl PackedA {
    /// Packs `a` (m rows of k values, row stride `lda`).
    pub fn new(a: &[f32], m: usize, k: usize, lda: usize) -> Self {
        let mut p = Self {
            m: 0,
            k: 0,
            mp: 0,
            kp: 0,
            lines: Lines::Owned(Vec::new()),
        };
        p.pack(a, m, k, lda, true);
        p
    }

    /// [`Self::new`] into this operand's buffer, on the calling thread: for weights split
    /// as they are used, a block at a time, by code that already runs in parallel.
    pub fn repack(&mut self, a: &[f32], m: usize, k: usize, lda: usize) {
        self.pack(a, m, k, lda, false);
    }

    fn pack(&mut self, a: &[f32], m: usize, k: usize, lda: usize, parallel: bool) {
        assert!(
            m == 0 || a.len() >= (m - 1) * lda + k,
            "PackedA: operand too short"
        );
        // Rows in 16s (a last odd tile runs alone), k in 32s (one tile step).
        let (mp, kp) = (m.div_ceil(16) * 16, pad32(k));
        let (mt, kt) = (mp / 16, kp / 32);
        let part = mt * kt * TILE;
        (self.m, self.k, self.mp, self.kp) = (m, k, mp, kp);
        let lines = self.lines.owned();
        // Every line is written below (zeros beyond m and k), so no clearing.
        lines.resize(3 * part, Line([0; 32]));
        if available() && !parallel {
            let (p0, rest) = lines.split_at_mut(part);
            let (p1, p2) = rest.split_at_mut(part);
            let strip = kt * TILE;
            for (rt, ((l0, l1), l2)) in p0
                .chunks_mut(strip)
                .zip(p1.chunks_mut(strip))
                .zip(p2.chunks_mut(strip))
                .enumerate()
            {
                // SAFETY: as below.
                unsafe { imp::pack_a_strip(a, m, k, lda, rt, kt, [l0, l1, l2]) }
            }
        } else if available() {
            // One strip of 16 rows per task (its lines are contiguous in each part).
            use rayon::prelude::*;
            let (p0, rest) = lines.split_at_mut(part);
            let (p1, p2) = rest.split_at_mut(part);
            let strip = kt * TILE;
            p0.par_chunks_mut(strip)
                .zip(p1.par_chunks_mut(strip))
                .zip(p2.par_chunks_mut(strip))
                .enumerate()
                .for_each(|(rt, ((l0, l1), l2))| {
                    // SAFETY: reads rows rt*16.. < m, columns < k of `a` (length asserted);
                    // AVX-512 is part of `available`.
                    unsafe { imp::pack_a_strip(a, m, k, lda, rt, kt, [l0, l1, l2]) }
                });
        } else {
            lines.fill(Line([0; 32]));
            for r in 0..m {
                for c in 0..k {
                    let s = split3(a[r * lda + c]);
                    let line = ((r / 16) * kt + c / 32) * TILE + r % 16;
                    for (p, v) in s.into_iter().enumerate() {
                        lines[p * part + line].0[c % 32] = v as u16;
                    }
                }
            }
        }
    }

    pub fn rows(&self) -> usize {
        self.m
    }

    pub fn cols(&self) -> usize {
        self.k
    }

    /// Bytes of packed lines held (in memory or mapped).
    pub fn bytes(&self) -> usize {
        self.lines.get().len() * 64
    }

    /// Lines a packed m x k operand has.
    pub fn lines_for(m: usize, k: usize) -> usize {
        3 * m.div_ceil(16) * (pad32(k) / 32) * TILE
    }

    /// The packed lines as bytes, for a prepared-weights file.
    pub fn as_bytes(&self) -> &[u8] {
        let l = self.lines.get();
        // SAFETY: `Line` is 64 plain bytes (repr(C), u16s).
        unsafe { std::slice::from_raw_parts(l.as_ptr() as *const u8, l.len() * 64) }
    }

    /// An m x k operand whose lines are `map[offset..]`, as [`Self::as_bytes`] gave them
    /// (same m and k). None if they do not fit in the map or are not 64-byte aligned.
    pub fn from_mapped(
        map: std::sync::Arc<memmap2::Mmap>,
        offset: usize,
        m: usize,
        k: usize,
    ) -> Option<Self> {
        let len = Self::lines_for(m, k);
        let end = offset.checked_add(len.checked_mul(64)?)?;
        if end > map.len() || !offset.is_multiple_of(64) || !(map.as_ptr() as usize).is_multiple_of(64) {
            return None;
        }
        Some(Self {
            m,
            k,
            mp: m.div_ceil(16) * 16,
            kp: pad32(k),
            lines: Lines::Mapped { map, offset, len },
        })
    }
}

/// A right operand (k x n) split and packed for [`gemm()`](fn@gemm); the buffer is reused from call
/// to call.
#[derive(Default)]
pub struct PackedB {
    k: usize,
    n: usize,
    lines: Vec<Line>,
}

impl PackedB {
    pub fn new() -> Self {
        Self::default()
    }

    /// Sizes the buffer for a k x n operand. Its contents are then unspecified until every
    /// row pair `0..k.div_ceil(32) * 16` is set ([`Self::set_pair`]) or [`Self::pack`] runs.
    pub fn reshape(&mut self, k: usize, n: usize) {
        let len = 3 * (pad32(n) / 16) * (pad32(k) / 32) * TILE;
        self.lines.resize(len, Line([0; 32]));
        (self.k, self.n) = (k, n);
    }

    /// Row pairs to set: k rounded up to 32, halved.
    pub fn pairs(&self) -> usize {
        pad32(self.k) / 2
    }

    /// Sets rows `2 * pair` and `2 * pair + 1` from `r0` and `r1` (n values each; `None`:
    /// zeros, for the padding beyond k).
    ///
    /// # Safety
    /// `r0`/`r1` must be valid for reads of n floats; [`available`] must be true.
    pub unsafe fn set_pair(&mut self, pair: usize, r0: Option<*const f32>, r1: Option<*const f32>) {
        assert!(
            pair < self.pairs(),
            "PackedB::set_pair: pair {pair} of {}",
            self.pairs()
        );
        let (nt, kt) = (pad32(self.n) / 16, pad32(self.k) / 32);
        // SAFETY: forwarded from the caller; the lines written lie in the buffer.
        unsafe { imp::set_pair(&mut self.lines, self.n, nt, kt, pair, r0, r1) }
    }

    /// Packs all of `b` (k rows of n values, row stride `ldb`) after [`Self::reshape`].
    ///
    /// # Safety
    /// `b` must be valid for reads of `(k-1)*ldb + n` floats; [`available`] must be true.
    pub unsafe fn pack(&mut self, b: *const f32, ldb: usize) {
        let k = self.k;
        let row = |i: usize| (i < k).then(|| b.wrapping_add(i * ldb));
        for pair in 0..self.pairs() {
            // SAFETY: forwarded from the caller.
            unsafe { self.set_pair(pair, row(2 * pair), row(2 * pair + 1)) };
        }
    }
}

/// `c = a * b` for the valid m x n block (`c` row stride `ldc`). Nothing outside the m x n
/// block is written.
///
/// # Safety
/// `c` must be valid for writes of rows `0..m`, columns `0..n` at stride `ldc`; every row
/// pair of `b` must have been set; [`available`] must be true.
pub unsafe fn gemm(a: &PackedA, b: &PackedB, c: *mut f32, ldc: usize) {
    assert_eq!(a.k, b.k, "amx::gemm: inner dimensions");
    // SAFETY: forwarded from the caller.
    unsafe { imp::gemm(a, &b.lines, b.n, pad32(b.n), c, ldc, false) }
}

/// `c += a * b`, as [`gemm()`](fn@gemm) otherwise (the accumulators start from `c`): a
/// product over k in chunks, each chunk's operands cache-sized.
///
/// # Safety
/// As [`gemm()`](fn@gemm), and `c`'s m x n block must be readable (initialised).
pub unsafe fn gemm_acc(a: &PackedA, b: &PackedB, c: *mut f32, ldc: usize) {
    assert_eq!(a.k, b.k, "amx::gemm_acc: inner dimensions");
    // SAFETY: forwarded from the caller.
    unsafe { imp::gemm(a, &b.lines, b.n, pad32(b.n), c, ldc, true) }
}

#[cfg(all(target_arch = "x86_64", target_os = "linux", target_env = "gnu"))]
mod imp {
    use super::{Line, PackedA, TILE};
    use std::arch::asm;
    use std::arch::x86_64::*;

    pub(super) fn detect() -> bool {
        // CPUID.(7,0):EDX bit 22 AMX-BF16, bit 24 AMX-TILE.
        let edx = std::arch::x86_64::__cpuid_count(7, 0).edx;
        let amx = edx & (1 << 22) != 0 && edx & (1 << 24) != 0;
        let avx512 = is_x86_feature_detected!("avx512f")
            && is_x86_feature_detected!("avx512bw")
            && is_x86_feature_detected!("avx512bf16");
        if !(amx && avx512) {
            return false;
        }
        // Linux keeps the 8 KiB tile state off until a process asks for it (5.16+).
        const ARCH_REQ_XCOMP_PERM: libc::c_long = 0x1023;
        const XFEATURE_XTILEDATA: libc::c_long = 18;
        // SAFETY: a plain syscall with integer arguments.
        let r = unsafe { libc::syscall(libc::SYS_arch_prctl, ARCH_REQ_XCOMP_PERM, XFEATURE_XTILEDATA) };
        r == 0
    }

    /// The tile configuration: palette 1, 8 tiles of 16 rows x 64 bytes.
    #[repr(C, align(64))]
    struct TileConfig([u8; 64]);

    const CONFIG: TileConfig = {
        let mut c = [0u8; 64];
        c[0] = 1;
        let mut t = 0;
        while t < 8 {
            c[16 + 2 * t] = 64; // bytes per row
            c[48 + t] = 16; // rows
            t += 1;
        }
        TileConfig(c)
    };

    /// [`super::split3`] on 16 lanes, each part as float32 bits with the low half zero.
    #[target_feature(enable = "avx512f")]
    fn split3x16(x: __m512) -> [__m512i; 3] {
        let hi = _mm512_set1_epi32(0xffff_0000u32 as i32);
        let bias = _mm512_set1_epi32(0x7fff);
        let one = _mm512_set1_epi32(1);
        let round = |b: __m512i| {
            let lsb = _mm512_and_si512(_mm512_srli_epi32::<16>(b), one);
            _mm512_and_si512(_mm512_add_epi32(_mm512_add_epi32(b, bias), lsb), hi)
        };
        let h1 = round(_mm512_castps_si512(x));
        let r1 = _mm512_sub_ps(x, _mm512_castsi512_ps(h1));
        let h2 = round(_mm512_castps_si512(r1));
        let r2 = _mm512_sub_ps(r1, _mm512_castsi512_ps(h2));
        [h1, h2, round(_mm512_castps_si512(r2))]
    }

    /// Rows `16*rt ..` of `a` into their lines, `parts[p]` holding the strip's `kt * 16`
    /// lines of part p (rows beyond m and columns beyond k as zeros).
    #[target_feature(enable = "avx512f,avx512bw")]
    pub(super) unsafe fn pack_a_strip(
        a: &[f32],
        m: usize,
        k: usize,
        lda: usize,
        rt: usize,
        kt: usize,
        parts: [&mut [Line]; 3],
    ) {
        for rr in 0..TILE {
            let r = rt * TILE + rr;
            for kc in 0..kt {
                for half in 0..2 {
                    let j0 = kc * 32 + half * 16;
                    let cols = if r < m { k.saturating_sub(j0).min(16) } else { 0 };
                    let mask: __mmask16 = if cols == 16 { 0xffff } else { (1u16 << cols) - 1 };
                    // SAFETY: the masked load reads row r < m, columns j0.. < k only.
                    let x = unsafe { _mm512_maskz_loadu_ps(mask, a.as_ptr().wrapping_add(r * lda + j0)) };
                    for (p, v) in split3x16(x).into_iter().enumerate() {
                        let h = _mm512_cvtepi32_epi16(_mm512_srli_epi32::<16>(v));
                        let dst = parts[p][kc * TILE + rr].0[half * 16..].as_mut_ptr();
                        // SAFETY: 16 u16 inside the line.
                        unsafe { _mm256_storeu_si256(dst as *mut __m256i, h) };
                    }
                }
            }
        }
    }

    /// The three parts of 16 values of row `2*pair` and 16 of row `2*pair+1`, interleaved
    /// in pairs (`vcvtne2ps2bf16` rounds to nearest even, as [`super::split3`] does).
    #[target_feature(enable = "avx512f,avx512bw,avx512bf16")]
    fn split_pairs(x0: __m512, x1: __m512) -> [__m512i; 3] {
        // Lane 2j <- x0's j (lanes 0-15 of the conversion), 2j+1 <- x1's j (16-31).
        let idx = _mm512_set_epi16(
            31, 15, 30, 14, 29, 13, 28, 12, 27, 11, 26, 10, 25, 9, 24, 8, 23, 7, 22, 6, 21, 5, 20, 4, 19, 3,
            18, 2, 17, 1, 16, 0,
        );
        let widen = |h: __m256i| _mm512_castsi512_ps(_mm512_slli_epi32::<16>(_mm512_cvtepu16_epi32(h)));
        let (mut r0, mut r1) = (x0, x1);
        let mut out = [_mm512_setzero_si512(); 3];
        for (p, o) in out.iter_mut().enumerate() {
            let h: __m512i = unsafe { std::mem::transmute(_mm512_cvtne2ps_pbh(r1, r0)) };
            *o = _mm512_permutexvar_epi16(idx, h);
            if p < 2 {
                r0 = _mm512_sub_ps(r0, widen(_mm512_castsi512_si256(h)));
                r1 = _mm512_sub_ps(r1, widen(_mm512_extracti64x4_epi64::<1>(h)));
            }
        }
        out
    }

    #[target_feature(enable = "avx512f,avx512bw,avx512bf16")]
    pub(super) unsafe fn set_pair(
        dst: &mut [Line],
        n: usize,
        nt: usize,
        kt: usize,
        pair: usize,
        r0: Option<*const f32>,
        r1: Option<*const f32>,
    ) {
        let part = nt * kt * TILE;
        assert!(dst.len() >= 3 * part);
        let out = dst.as_mut_ptr();
        for ct in 0..nt {
            let j0 = ct * 16;
            let cols = n.saturating_sub(j0).min(16);
            let mask: __mmask16 = if cols == 16 { 0xffff } else { (1u16 << cols) - 1 };
            // SAFETY: the masked loads read only columns < n of the given rows.
            let load = |r: Option<*const f32>| match r {
                Some(r) => unsafe { _mm512_maskz_loadu_ps(mask, r.wrapping_add(j0)) },
                None => _mm512_setzero_ps(),
            };
            let parts = split_pairs(load(r0), load(r1));
            let line = (ct * kt + pair / 16) * TILE + pair % 16;
            for (p, v) in parts.into_iter().enumerate() {
                // SAFETY: the line lies in `dst` (asserted) and is 64-byte aligned.
                unsafe { _mm512_store_si512(out.add(p * part + line) as *mut __m512i, v) };
            }
        }
    }

    /// 32 x 32 blocks of `c`, four accumulator tiles each; per 32-wide step of k the six
    /// part products, the large ones last.
    pub(super) unsafe fn gemm(
        a: &PackedA,
        b: &[Line],
        n: usize,
        np: usize,
        c: *mut f32,
        ldc: usize,
        acc: bool,
    ) {
        let (mt, kt, nt) = (a.mp / 16, a.kp / 32, np / 16);
        let (apart, bpart) = (mt * kt * TILE, nt * kt * TILE);
        let ap = a.lines.get().as_ptr();
        let bp = b.as_ptr();
        let at = |p: usize, rt: usize, ks: usize| unsafe { ap.add(p * apart + (rt * kt + ks) * TILE) };
        let bt = |p: usize, ct: usize, ks: usize| unsafe { bp.add(p * bpart + (ct * kt + ks) * TILE) };
        let mut edge = Edge([[0f32; 32]; 32]);
        // SAFETY: every tile address lies in the packed operands (sizes checked by the
        // caller); stores go to `c` within rows < m, columns < n, or to `edge`.
        unsafe {
            asm!("ldtilecfg [{}]", in(reg) CONFIG.0.as_ptr(), options(nostack));
            for rt in (0..mt).step_by(2) {
                // Two row tiles (32 rows), or the last one alone (16 rows).
                let pair_rows = rt + 1 < mt;
                let rows = if pair_rows { 32 } else { 16 };
                for ct in (0..nt).step_by(2) {
                    // The next block's rows of `c`, fetched for writing while this one
                    // computes: its stores would otherwise wait on each line (~15% of
                    // the time, measured).
                    let (nr, nc) = if ct + 2 < nt {
                        (rt * 16, ct * 16 + 32)
                    } else {
                        (rt * 16 + 32, 0)
                    };
                    if nr + 32 <= a.m && nc + 32 <= n {
                        for r in 0..32 {
                            let line = c.add((nr + r) * ldc + nc);
                            asm!("prefetchw [{}]", "prefetchw [{} + 64]", in(reg) line, in(reg) line, options(nostack, readonly));
                        }
                    }
                    let (r0, c0) = (rt * 16, ct * 16);
                    let full = r0 + rows <= a.m && c0 + 32 <= n;
                    if !acc {
                        asm!(
                            "tilezero tmm0",
                            "tilezero tmm1",
                            "tilezero tmm2",
                            "tilezero tmm3",
                            options(nostack)
                        );
                    } else if full {
                        load(c.add(r0 * ldc + c0), ldc, pair_rows);
                    } else {
                        // The valid part of the block, zeros around it.
                        edge.0 = [[0f32; 32]; 32];
                        for r in 0..(a.m.saturating_sub(r0)).min(rows) {
                            let cols = n.saturating_sub(c0).min(32);
                            std::ptr::copy_nonoverlapping(
                                c.add((r0 + r) * ldc + c0),
                                edge.0[r].as_mut_ptr(),
                                cols,
                            );
                        }
                        load(edge.0.as_ptr() as *const f32, 32, pair_rows);
                    }
                    if pair_rows {
                        for ks in 0..kt {
                            block_step::<true>(&at, &bt, rt, ct, ks);
                        }
                    } else {
                        for ks in 0..kt {
                            block_step::<false>(&at, &bt, rt, ct, ks);
                        }
                    }
                    if full {
                        store(c.add(r0 * ldc + c0), ldc, pair_rows);
                    } else {
                        store(edge.0.as_mut_ptr() as *mut f32, 32, pair_rows);
                        for r in 0..(a.m.saturating_sub(r0)).min(rows) {
                            let cols = n.saturating_sub(c0).min(32);
                            std::ptr::copy_nonoverlapping(
                                edge.0[r].as_ptr(),
                                c.add((r0 + r) * ldc + c0),
                                cols,
                            );
                        }
                    }
                }
            }
            asm!("tilerelease", options(nostack, nomem));
        }
    }

    #[repr(C, align(64))]
    struct Edge([[f32; 32]; 32]);

    /// One 32-wide step of k for a block of two column tiles and `TWO` row tiles (else
    /// one): the six part products in an order where each step reloads one operand pair
    /// only (14 tile loads per 24 products, not 18), the small products first:
    /// a1b3, a1b2, a2b2, a2b1, a3b1, a1b1. Accumulators tmm0-3 (tmm0-1 for one row tile).
    #[inline(always)]
    unsafe fn block_step<const TWO: bool>(
        at: &impl Fn(usize, usize, usize) -> *const Line,
        bt: &impl Fn(usize, usize, usize) -> *const Line,
        rt: usize,
        ct: usize,
        ks: usize,
    ) {
        let s64 = 64usize;
        let load_a = |p: usize| unsafe {
            if TWO {
                asm!(
                    "tileloadd tmm4, [{a0} + {s}*1]",
                    "tileloadd tmm5, [{a1} + {s}*1]",
                    a0 = in(reg) at(p, rt, ks),
                    a1 = in(reg) at(p, rt + 1, ks),
                    s = in(reg) s64,
                    options(nostack, readonly),
                )
            } else {
                asm!(
                    "tileloadd tmm4, [{a0} + {s}*1]",
                    a0 = in(reg) at(p, rt, ks),
                    s = in(reg) s64,
                    options(nostack, readonly),
                )
            }
        };
        let load_b = |p: usize| unsafe {
            asm!(
                "tileloadd tmm6, [{b0} + {s}*1]",
                "tileloadd tmm7, [{b1} + {s}*1]",
                b0 = in(reg) bt(p, ct, ks),
                b1 = in(reg) bt(p, ct + 1, ks),
                s = in(reg) s64,
                options(nostack, readonly),
            )
        };
        let multiply = || unsafe {
            if TWO {
                asm!(
                    "tdpbf16ps tmm0, tmm4, tmm6",
                    "tdpbf16ps tmm1, tmm4, tmm7",
                    "tdpbf16ps tmm2, tmm5, tmm6",
                    "tdpbf16ps tmm3, tmm5, tmm7",
                    options(nostack, nomem),
                )
            } else {
                asm!(
                    "tdpbf16ps tmm0, tmm4, tmm6",
                    "tdpbf16ps tmm1, tmm4, tmm7",
                    options(nostack, nomem)
                )
            }
        };
        load_a(0);
        load_b(2);
        multiply(); // a1 b3
        load_b(1);
        multiply(); // a1 b2
        load_a(1);
        multiply(); // a2 b2
        load_b(0);
        multiply(); // a2 b1
        load_a(2);
        multiply(); // a3 b1
        load_a(0);
        multiply(); // a1 b1
    }

    /// The accumulators from a 32 x 32 block at `c` (row stride `ldc` floats), or with
    /// `two` false tmm0-1 from a 16 x 32 block.
    #[inline(always)]
    unsafe fn load(c: *const f32, ldc: usize, two: bool) {
        let s = ldc * 4;
        // SAFETY: the caller's block is 32 (or 16) x 32 at stride ldc.
        unsafe {
            asm!(
                "tileloadd tmm0, [{c0} + {s}*1]",
                "tileloadd tmm1, [{c1} + {s}*1]",
                c0 = in(reg) c,
                c1 = in(reg) c.add(16),
                s = in(reg) s,
                options(nostack, readonly),
            );
            if two {
                asm!(
                    "tileloadd tmm2, [{c2} + {s}*1]",
                    "tileloadd tmm3, [{c3} + {s}*1]",
                    c2 = in(reg) c.add(16 * ldc),
                    c3 = in(reg) c.add(16 * ldc + 16),
                    s = in(reg) s,
                    options(nostack, readonly),
                );
            }
        }
    }

    /// The accumulators as a 32 x 32 block at `c` (row stride `ldc` floats), or with
    /// `two` false tmm0-1 as a 16 x 32 block.
    #[inline(always)]
    unsafe fn store(c: *mut f32, ldc: usize, two: bool) {
        let s = ldc * 4;
        // SAFETY: the caller's block is 32 (or 16) x 32 at stride ldc.
        unsafe {
            asm!(
                "tilestored [{c0} + {s}*1], tmm0",
                "tilestored [{c1} + {s}*1], tmm1",
                c0 = in(reg) c,
                c1 = in(reg) c.add(16),
                s = in(reg) s,
                options(nostack),
            );
            if two {
                asm!(
                    "tilestored [{c2} + {s}*1], tmm2",
                    "tilestored [{c3} + {s}*1], tmm3",
                    c2 = in(reg) c.add(16 * ldc),
                    c3 = in(reg) c.add(16 * ldc + 16),
                    s = in(reg) s,
                    options(nostack),
                );
            }
        }
    }
}

#[cfg(not(all(target_arch = "x86_64", target_os = "linux", target_env = "gnu")))]
mod imp {
    use super::{Line, PackedA};

    pub(super) fn detect() -> bool {
        false
    }

    pub(super) unsafe fn pack_a_strip(
        _: &[f32],
        _: usize,
        _: usize,
        _: usize,
        _: usize,
        _: usize,
        _: [&mut [Line]; 3],
    ) {
        unreachable!("amx::PackedA without AMX")
    }

    pub(super) unsafe fn set_pair(
        _: &mut [Line],
        _: usize,
        _: usize,
        _: usize,
        _: usize,
        _: Option<*const f32>,
        _: Option<*const f32>,
    ) {
        unreachable!("amx::PackedB::set_pair without AMX")
    }

    pub(super) unsafe fn gemm(_: &PackedA, _: &[Line], _: usize, _: usize, _: *mut f32, _: usize, _: bool) {
        unreachable!("amx::gemm without AMX")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn lcg(seed: &mut u64) -> f32 {
        *seed = seed
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((*seed >> 40) as f32 / (1u64 << 24) as f32) * 2.0 - 1.0
    }

    #[test]
    fn split_is_exact() {
        let mut s = 7;
        for _ in 0..100_000 {
            let x = lcg(&mut s) * 10f32.powi((lcg(&mut s) * 20.0) as i32);
            let p = split3(x).map(|h| f32::from_bits(h << 16));
            assert_eq!((p[0] as f64) + (p[1] as f64) + (p[2] as f64), x as f64, "{x}");
        }
    }

    /// The packed weights hold each element's three parts at its place, zeros in the padding.
    #[test]
    fn packed_a_layout() {
        let (m, k) = (37, 70);
        let mut s = 3;
        let a: Vec<f32> = (0..m * k).map(|_| lcg(&mut s)).collect();
        let pa = PackedA::new(&a, m, k, k);
        let (kt, part) = (pa.kp / 32, pa.mp / 16 * (pa.kp / 32) * TILE);
        for r in 0..pa.mp {
            for c in 0..pa.kp {
                let want = if r < m && c < k {
                    split3(a[r * k + c])
                } else {
                    [0; 3]
                };
                let line = ((r / 16) * kt + c / 32) * TILE + r % 16;
                for (p, &w) in want.iter().enumerate() {
                    assert_eq!(
                        pa.lines.get()[p * part + line].0[c % 32] as u32,
                        w,
                        "({r}, {c}) part {p}"
                    );
                }
            }
        }
    }

    /// The worst error of `c` (m x n at row stride `ldc`) against the float64 product of `a`
    /// (m x k) and `b` (k x n), relative to each element's sum of |terms|; asserts that the
    /// columns beyond n (NaN when `c` was made) were not written.
    fn worst_error(a: &[f32], b: &[f32], c: &[f32], (m, n, k): (usize, usize, usize), ldc: usize) -> f64 {
        let mut worst = 0f64;
        for i in 0..m {
            for j in 0..n {
                let terms = (0..k).map(|t| a[i * k + t] as f64 * b[t * n + j] as f64);
                let (r, abs) = terms.fold((0f64, 0f64), |(r, abs), v| (r + v, abs + v.abs()));
                worst = worst.max((c[i * ldc + j] as f64 - r).abs() / abs.max(1e-30));
            }
            assert!(
                c[i * ldc + n..(i + 1) * ldc].iter().all(|v| v.is_nan()),
                "row {i}: wrote outside the block"
            );
        }
        worst
    }

    /// A product over k in two chunks, the second accumulated onto the first (`gemm_acc`,
    /// weights repacked into one buffer), is as close to the float64 product as one call;
    /// nothing outside the block is read or written.
    #[test]
    fn gemm_acc_accumulates_chunks() {
        if !available() {
            eprintln!("amx::gemm_acc not exercised: {}", describe());
            return;
        }
        let mut s = 5;
        for &(m, n, k, k1) in &[
            (32, 32, 64, 32),
            (130, 77, 300, 96),
            (40, 45, 70, 37),
            (17, 200, 512, 256),
        ] {
            let a: Vec<f32> = (0..m * k).map(|_| lcg(&mut s)).collect();
            let b: Vec<f32> = (0..k * n).map(|_| lcg(&mut s)).collect();
            let ldc = n + 3;
            let mut c = vec![f32::NAN; m * ldc];
            let (mut pa, mut pb) = (PackedA::new(&a, m, k1, k), PackedB::new());
            unsafe {
                pb.reshape(k1, n);
                pb.pack(b.as_ptr(), n);
                gemm(&pa, &pb, c.as_mut_ptr(), ldc);
                pa.repack(&a[k1..], m, k - k1, k);
                pb.reshape(k - k1, n);
                pb.pack(b[k1 * n..].as_ptr(), n);
                gemm_acc(&pa, &pb, c.as_mut_ptr(), ldc);
            }
            let worst = worst_error(&a, &b, &c, (m, n, k), ldc);
            eprintln!("amx::gemm_acc {m}x{n}x{k} in chunks of {k1}: worst error {worst:.2e} of sum |terms|");
            assert!(worst <= 4.0 * 2f64.powi(-24), "{m}x{n}x{k}: {worst:e}");
        }
    }

    /// Against a float64 product, at sizes with every kind of edge (m, n, k not multiples of
    /// 16 or 32), and as accurate as a float32 dot product.
    #[test]
    fn gemm_matches_f64() {
        if !available() {
            eprintln!("amx::gemm not exercised: {}", describe());
            return;
        }
        let mut s = 11;
        for &(m, n, k, ldc_extra) in &[
            (32, 32, 32, 0),
            (130, 77, 260, 3),
            (256, 210, 256, 0),
            (40, 500, 64, 5),
            (33, 1, 17, 0),
        ] {
            let a: Vec<f32> = (0..m * k).map(|_| lcg(&mut s)).collect();
            let b: Vec<f32> = (0..k * n).map(|_| lcg(&mut s).max(0.0)).collect();
            let pa = PackedA::new(&a, m, k, k);
            let mut pb = PackedB::new();
            // A buffer left over from a larger operand must not leak into this one.
            pb.reshape(300, 600);
            unsafe { pb.pack(vec![1e3f32; 300 * 600].as_ptr(), 600) };
            pb.reshape(k, n);
            let ldc = n + ldc_extra;
            let mut c = vec![f32::NAN; m * ldc];
            unsafe {
                pb.pack(b.as_ptr(), n);
                gemm(&pa, &pb, c.as_mut_ptr(), ldc);
            }
            let worst = worst_error(&a, &b, &c, (m, n, k), ldc);
            // Relative to the sum of |terms|: measured 0.6-1.3e-7 at these sizes (a float32
            // dot product's rounding); one of the six part products left out gives 1e-6.
            let bound = 4.0 * 2f64.powi(-24);
            eprintln!("amx::gemm {m}x{n}x{k}: worst error {worst:.2e} of sum |terms| (bound {bound:.1e})");
            assert!(
                worst <= bound,
                "{m}x{n}x{k}: relative error {worst:e} > {bound:e}"
            );
        }
    }
}
