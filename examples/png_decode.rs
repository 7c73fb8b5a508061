//! One 16-bit depth PNG decoded again and again on one thread: p3d-tools'
//! reader (libdeflate + the wavefront unfilter, src/io/png/fast.rs) against
//! the `png` crate row by row (the reader before it), best of 5 x 200, and
//! the inflate alone for each, to split the time.
//!
//!   cargo run --release --example png_decode -- FILE.png...
use p3d_tools::io::{read_depth, DepthScale};
use std::time::Instant;

fn best_ms(mut f: impl FnMut() -> f32) -> f64 {
    let mut best = f64::MAX;
    let mut sink = 0.0;
    for _ in 0..5 {
        let t = Instant::now();
        for _ in 0..200 {
            sink += f();
        }
        best = best.min(t.elapsed().as_secs_f64() / 200.0);
    }
    assert!(sink.is_finite());
    best * 1e3
}

fn main() {
    for path in std::env::args().skip(1).map(std::path::PathBuf::from) {
        let bytes = std::fs::read(&path).unwrap();
        let ours = best_ms(|| read_depth(&path, DepthScale::png(1000.0)).unwrap().data()[100]);
        let png_crate = best_ms(|| {
            let mut d = png::Decoder::new(std::io::Cursor::new(&bytes[..]));
            d.set_transformations(png::Transformations::IDENTITY);
            let mut r = d.read_info().unwrap();
            let mut row = vec![0u8; r.info().width as usize * 2];
            let mut out = Vec::with_capacity(row.len() / 2 * r.info().height as usize);
            while r.read_row(&mut row).unwrap().is_some() {
                out.extend(
                    row.chunks_exact(2)
                        .map(|b| u16::from_be_bytes([b[0], b[1]]) as f32 / 1000.0),
                );
            }
            out[100]
        });
        println!(
            "{}: p3d-tools {ours:.3} ms, png crate {png_crate:.3} ms per decode ({:.2}x)",
            path.display(),
            png_crate / ours
        );
    }
}
