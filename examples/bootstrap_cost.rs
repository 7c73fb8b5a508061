//! The cost of `eval --bootstrap N` on its own: N resamples of 654 images x 9
//! metrics, timed (best of 5).
//!   cargo run --release --example bootstrap_cost -- [N] [IMAGES]
use std::time::Instant;

fn main() {
    let a: Vec<usize> = std::env::args().skip(1).map(|s| s.parse().unwrap()).collect();
    let (n, images) = (
        a.first().copied().unwrap_or(1000),
        a.get(1).copied().unwrap_or(654),
    );
    let rows: Vec<[f64; 9]> = (0..images).map(|i| [(i % 17) as f64 * 0.01; 9]).collect();
    let mut best = f64::MAX;
    for _ in 0..5 {
        let t = Instant::now();
        let ci =
            p3d_tools::eval::stats::bootstrap_mean_ci(&rows, n, 95.0, p3d_tools::eval::stats::DEFAULT_SEED);
        best = best.min(t.elapsed().as_secs_f64());
        assert!(ci[0].0 <= ci[0].1);
    }
    println!("--bootstrap {n} over {images} images: {:.1} ms", best * 1e3);
}
