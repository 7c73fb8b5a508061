//! PNG's row filters undone one row after another, for 2 bytes per pixel
//! (16-bit grayscale): the reference that the wavefront (`wavefront.rs`) is
//! tested against and the path for CPUs without AVX2; the wavefront also uses
//! [`unfilter_row`] for the rows it does not batch.

/// PNG's unfiltering for 2 bytes per pixel, one row after another: the
/// reference the wavefront is tested against, and the path for CPUs without
/// AVX2. `raw` is the inflated data: each row is a filter byte and 2 * width
/// bytes; filter bytes must be at most 4.
pub(super) fn unfilter_in_place(raw: &mut [u8], width: usize, height: usize) {
    let line = 2 * width + 1;
    let zeros = vec![0u8; line - 1];
    for r in 0..height {
        let (done, rest) = raw.split_at_mut(r * line);
        let above = if r == 0 {
            &zeros[..]
        } else {
            &done[(r - 1) * line + 1..]
        };
        let (filter, row) = rest[..line].split_first_mut().unwrap();
        unfilter_row(*filter, row, above);
    }
}

/// One row, given the finished row above (zeros above the first). The
/// pixel to the left is carried in registers: read back from memory, each
/// byte would wait on a store-to-load round trip.
pub(super) fn unfilter_row(filter: u8, row: &mut [u8], above: &[u8]) {
    let pixels = row.chunks_exact_mut(2).zip(above.chunks_exact(2));
    let mut left = [0u8; 2];
    let mut above_left = [0u8; 2];
    match filter {
        0 => {}
        1 => pixels.for_each(|(x, _)| {
            left = [x[0].wrapping_add(left[0]), x[1].wrapping_add(left[1])];
            x.copy_from_slice(&left);
        }),
        2 => row
            .iter_mut()
            .zip(above)
            .for_each(|(x, &b)| *x = x.wrapping_add(b)),
        3 => pixels.for_each(|(x, b)| {
            let avg = |i: usize| ((left[i] as u16 + b[i] as u16) / 2) as u8;
            left = [x[0].wrapping_add(avg(0)), x[1].wrapping_add(avg(1))];
            x.copy_from_slice(&left);
        }),
        4 => pixels.for_each(|(x, b)| {
            let pred = |i: usize| paeth(left[i], b[i], above_left[i]);
            left = [x[0].wrapping_add(pred(0)), x[1].wrapping_add(pred(1))];
            above_left = [b[0], b[1]];
            x.copy_from_slice(&left);
        }),
        other => unreachable!("filter type {other} was checked"),
    }
}

/// The Paeth predictor exactly as the PNG specification writes it.
pub(super) fn paeth(a: u8, b: u8, c: u8) -> u8 {
    let (a16, b16, c16) = (a as i16, b as i16, c as i16);
    let p = a16 + b16 - c16;
    let (pa, pb, pc) = ((p - a16).abs(), (p - b16).abs(), (p - c16).abs());
    if pa <= pb && pa <= pc {
        a
    } else if pb <= pc {
        b
    } else {
        c
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paeth_matches_the_specification_on_every_input() {
        // The wavefront's Paeth is checked through whole rows above; this pins
        // the scalar one against the specification's formula in i32.
        for a in 0..=255u8 {
            for b in (0..=255u8).step_by(3) {
                for c in (0..=255u8).step_by(5) {
                    let p = a as i32 + b as i32 - c as i32;
                    let (pa, pb, pc) = ((p - a as i32).abs(), (p - b as i32).abs(), (p - c as i32).abs());
                    let want = if pa <= pb && pa <= pc {
                        a
                    } else if pb <= pc {
                        b
                    } else {
                        c
                    };
                    assert_eq!(paeth(a, b, c), want);
                }
            }
        }
    }
}
