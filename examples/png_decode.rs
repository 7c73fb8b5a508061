//! One 16-bit depth PNG decoded again and again from memory on one thread: p3d-tools'
//! reader (libdeflate + the wavefront unfilter, src/io/png/fast.rs) against the `png`
//! crate row by row (the reader before it, still the fallback), best of 5 x 200.
//!
//!   cargo run --release --example png_decode -- FILE.png...
use p3d_tools::io::{decode_png16, decode_png16_with_png_crate};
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
    for path in std::env::args().skip(1) {
        let bytes = std::fs::read(&path).unwrap();
        let ours = best_ms(|| decode_png16(&bytes, 1000.0).unwrap().2[100]);
        let png_crate = best_ms(|| decode_png16_with_png_crate(&bytes, 1000.0).unwrap().2[100]);
        println!(
            "{path}: p3d-tools {ours:.3} ms, png crate {png_crate:.3} ms per decode ({:.2}x)",
            png_crate / ours
        );
    }
}
