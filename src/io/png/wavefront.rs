//! PNG unfiltering for 16-bit grayscale (2 bytes per pixel), up to fifteen
//! rows at a time. Row by row, a Paeth or Average row is one long dependency chain: each
//! byte needs the byte two places to its left, finished first, so the CPU
//! waits ~10 cycles per pixel however wide its vectors are. But a pixel also
//! needs only the row above at its own and the previous column, so the rows
//! can run as a wavefront: row k of a band at column x - k while row 0 is at
//! column x. Each of the 16 lanes of an AVX2 vector is one byte of one row
//! (8 rows x 2 bytes), and one step computes a whole anti-diagonal.
//!
//! Lane group 0 is the finished row above the band (zeros above the image),
//! so that the "row above" of every computed row is the previous lane group,
//! one step earlier: a shift of the last step's result. A band of one
//! register therefore adds 7 rows; one of two registers, whose chains run
//! side by side, 15. Every row is copied into a scratch band padded with 16
//! zero pixels on the left, where the lanes that are still left of the image
//! compute exactly the zeros PNG defines there, and 24 on the right, where
//! the lanes past the image compute values nobody reads.

/// Whether this CPU runs the wavefront (otherwise rows go one by one).
pub(super) fn available() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::is_x86_feature_detected!("avx2")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// Unfilters `raw` (each row: a filter byte at most 4, then 2 * width bytes)
/// and hands each finished row's bytes to `emit`, in order. Returns false,
/// having emitted nothing, where the CPU lacks AVX2.
pub(super) fn unfilter(raw: &[u8], width: usize, height: usize, emit: &mut dyn FnMut(&[u8])) -> bool {
    #[cfg(target_arch = "x86_64")]
    if available() {
        // SAFETY: AVX2 is present.
        unsafe { avx2::unfilter(raw, width, height, emit) };
        return true;
    }
    let _ = (raw, width, height, emit);
    false
}

#[cfg(target_arch = "x86_64")]
mod avx2 {
    use crate::io::png::filter::unfilter_row;
    use std::arch::x86_64::*;

    /// Lane groups per register: 8 rows x 2 bytes in 16-bit lanes.
    const GROUPS: usize = 8;
    /// Registers per band at most: their chains are independent within a
    /// step (register j's "row above" comes from register j - 1's previous
    /// step), so two of them run in about the time of one.
    const MAX_REGISTERS: usize = 2;
    /// Rows a band computes at most; the first lane group is the row above.
    const MAX_ROWS: usize = GROUPS * MAX_REGISTERS - 1;
    /// Zero pixels left of each scratch row: a lane starts up to 15 columns
    /// left of the image.
    const LEFT: usize = 16;
    /// Pixels right of each scratch row that the last block may touch.
    const RIGHT: usize = 24;

    /// A band costs about as much as two Paeth rows done one by one, and
    /// nearly the same whatever its rows' filters: it is worth it from two
    /// Paeth or Average rows on. Other rows (None, Sub, Up: no long chain, or
    /// none at all) go one by one.
    const SLOW_ROWS_PER_BAND: usize = 2;

    #[target_feature(enable = "avx2")]
    pub(super) unsafe fn unfilter(raw: &[u8], width: usize, height: usize, emit: &mut dyn FnMut(&[u8])) {
        let line = 2 * width + 1;
        assert!(raw.len() >= line * height);
        let filter = |r: usize| raw[r * line];
        let slow = |r: usize| matches!(filter(r), 3 | 4);
        let row = |r: usize| &raw[r * line + 1..(r + 1) * line];
        let pitch = 2 * (LEFT + width + RIGHT);
        let mut scratch = vec![0u8; pitch * (MAX_ROWS + 1)];
        let data = |q: usize| 2 * LEFT + q * pitch..2 * LEFT + q * pitch + 2 * width;
        let mut r = 0;
        while r < height {
            // The band from r to the last slow row among the next 15.
            let window = r..height.min(r + MAX_ROWS);
            let rows = window.clone().rfind(|&i| slow(i)).map_or(0, |last| last + 1 - r);
            if slow(r) && (r..r + rows).filter(|&i| slow(i)).count() >= SLOW_ROWS_PER_BAND {
                // Scratch row q (1..=rows) is image row r + q - 1; row 0 is done.
                let mut filters = [0i16; 2 * GROUPS * MAX_REGISTERS];
                for q in 1..=rows {
                    filters[2 * q] = filter(r + q - 1) as i16;
                    filters[2 * q + 1] = filter(r + q - 1) as i16;
                    scratch[data(q)].copy_from_slice(row(r + q - 1));
                }
                if rows < GROUPS {
                    band::<1>(&mut scratch, pitch, width, &filters);
                } else {
                    band::<2>(&mut scratch, pitch, width, &filters);
                }
                for q in 1..=rows {
                    emit(&scratch[data(q)]);
                }
                // The band's last row is the next row's row above.
                scratch.copy_within(data(rows), data(0).start);
                r += rows;
            } else {
                let (above, below) = scratch.split_at_mut(pitch);
                let out = &mut below[data(0)];
                out.copy_from_slice(row(r));
                unfilter_row(filter(r), out, &above[data(0)]);
                emit(out);
                scratch.copy_within(data(1), data(0).start);
                r += 1;
            }
        }
    }

    /// One band of `K` registers: scratch row 0 holds finished values, rows
    /// 1..8K are unfiltered in place. Row q is lane group q % 8 of register
    /// q / 8 and at step t works on column t - q.
    #[target_feature(enable = "avx2")]
    unsafe fn band<const K: usize>(scratch: &mut [u8], pitch: usize, width: usize, filters: &[i16]) {
        let rows = GROUPS * K;
        assert!(scratch.len() >= rows * pitch && filters.len() >= 2 * rows);
        let masks: [Masks; K] = std::array::from_fn(|j| {
            let types = _mm256_loadu_si256(filters[2 * GROUPS * j..].as_ptr() as *const __m256i);
            let is = |t: i16| _mm256_cmpeq_epi16(types, _mm256_set1_epi16(t));
            // Row 0 (finished values) has type 0, None: it computes itself.
            Masks {
                sub: is(1),
                up: is(2),
                avg: is(3),
                paeth: is(4),
            }
        });
        let low_byte = _mm256_set1_epi16(0xff);
        // The previous step's result (`a`, and shifted, `b`) and the step
        // before's shifted (`c`): zeros, as left of the image.
        let mut last = [_mm256_setzero_si256(); K];
        let mut last_above = [_mm256_setzero_si256(); K];
        let base = scratch.as_mut_ptr();
        // The band is done when its last row has passed the last column.
        for block in 0..(width + rows - 1).div_ceil(8) {
            let t0 = block * 8;
            // Row q's next 8 columns start at t0 - q: load them, and turn
            // each register's 8 rows x 8 pixels into 8 steps x (8 rows x 2 bytes).
            let at = |q: usize| base.add(q * pitch + 2 * (LEFT + t0 - q)) as *mut __m128i;
            let steps: [[__m128i; 8]; K] = std::array::from_fn(|j| {
                transpose(std::array::from_fn(|g| _mm_loadu_si128(at(GROUPS * j + g))))
            });
            let mut done = [[_mm_setzero_si128(); 8]; K];
            for s in 0..8 {
                let previous = last;
                for j in 0..K {
                    let f = _mm256_cvtepu8_epi16(steps[j][s]);
                    let a = previous[j];
                    // Lane l <- lane l - 2: each row's "above" is the row
                    // before, one step earlier; the first group's comes from
                    // the register before (zeros for the first register,
                    // whose first group is finished anyway).
                    let carry = if j == 0 {
                        _mm256_permute2x128_si256::<0x08>(a, a)
                    } else {
                        _mm256_permute2x128_si256::<0x21>(previous[j - 1], a)
                    };
                    let b = _mm256_alignr_epi8::<12>(a, carry);
                    let pred = predict(a, b, last_above[j], &masks[j]);
                    last[j] = _mm256_and_si256(_mm256_add_epi16(f, pred), low_byte);
                    last_above[j] = b;
                    done[j][s] = _mm_packus_epi16(
                        _mm256_castsi256_si128(last[j]),
                        _mm256_extracti128_si256::<1>(last[j]),
                    );
                }
            }
            for (j, done) in done.iter().enumerate() {
                for (g, row) in transpose(*done).iter().enumerate() {
                    if GROUPS * j + g > 0 {
                        _mm_storeu_si128(at(GROUPS * j + g), *row);
                    }
                }
            }
        }
    }

    /// Each lane's predictor for its row's filter type (None gives 0). The
    /// result feeds the next step, so the chain from `a` and `b` is kept short:
    /// the other filters' choice is made beside the Paeth comparisons, and one
    /// blend picks between it and Paeth's `b` or `c`.
    #[inline(always)]
    unsafe fn predict(a: __m256i, b: __m256i, c: __m256i, masks: &Masks) -> __m256i {
        // Paeth: pa = |b - c|, pb = |a - c|, pc = |a + b - 2c|; a if pa is
        // smallest, else b if pb <= pc, else c (ties as the specification).
        let (bc, ac) = (_mm256_sub_epi16(b, c), _mm256_sub_epi16(a, c));
        let (pa, pb, pc) = (
            _mm256_abs_epi16(bc),
            _mm256_abs_epi16(ac),
            _mm256_abs_epi16(_mm256_add_epi16(bc, ac)),
        );
        let b_or_c = _mm256_blendv_epi8(b, c, _mm256_cmpgt_epi16(pb, pc));
        let average = _mm256_srli_epi16::<1>(_mm256_add_epi16(a, b));
        let others = _mm256_or_si256(
            _mm256_or_si256(_mm256_and_si256(masks.sub, a), _mm256_and_si256(masks.up, b)),
            _mm256_or_si256(
                _mm256_and_si256(masks.avg, average),
                _mm256_and_si256(masks.paeth, a),
            ),
        );
        let not_a = _mm256_and_si256(masks.paeth, _mm256_cmpgt_epi16(pa, _mm256_min_epi16(pb, pc)));
        _mm256_blendv_epi8(others, b_or_c, not_a)
    }

    /// Lanes by their row's filter type.
    struct Masks {
        sub: __m256i,
        up: __m256i,
        avg: __m256i,
        paeth: __m256i,
    }

    /// An 8 x 8 transpose of 16-bit elements.
    #[inline(always)]
    unsafe fn transpose(v: [__m128i; 8]) -> [__m128i; 8] {
        let t0 = _mm_unpacklo_epi16(v[0], v[1]);
        let t1 = _mm_unpackhi_epi16(v[0], v[1]);
        let t2 = _mm_unpacklo_epi16(v[2], v[3]);
        let t3 = _mm_unpackhi_epi16(v[2], v[3]);
        let t4 = _mm_unpacklo_epi16(v[4], v[5]);
        let t5 = _mm_unpackhi_epi16(v[4], v[5]);
        let t6 = _mm_unpacklo_epi16(v[6], v[7]);
        let t7 = _mm_unpackhi_epi16(v[6], v[7]);
        let u0 = _mm_unpacklo_epi32(t0, t2);
        let u1 = _mm_unpackhi_epi32(t0, t2);
        let u2 = _mm_unpacklo_epi32(t1, t3);
        let u3 = _mm_unpackhi_epi32(t1, t3);
        let u4 = _mm_unpacklo_epi32(t4, t6);
        let u5 = _mm_unpackhi_epi32(t4, t6);
        let u6 = _mm_unpacklo_epi32(t5, t7);
        let u7 = _mm_unpackhi_epi32(t5, t7);
        [
            _mm_unpacklo_epi64(u0, u4),
            _mm_unpackhi_epi64(u0, u4),
            _mm_unpacklo_epi64(u1, u5),
            _mm_unpackhi_epi64(u1, u5),
            _mm_unpacklo_epi64(u2, u6),
            _mm_unpackhi_epi64(u2, u6),
            _mm_unpacklo_epi64(u3, u7),
            _mm_unpackhi_epi64(u3, u7),
        ]
    }
}
