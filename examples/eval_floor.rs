//! The decode floor of `eval`: decode every (ground truth, prediction) pair of
//! two directories, in parallel as `eval` does, keeping nothing (so that, as in
//! eval, the buffers are reused rather than freshly faulted in); then score 50
//! decoded pairs on one thread, to split eval's time into its two halves.
//!
//!   cargo run --release --example eval_floor -- GT_DIR PRED_DIR [PROTOCOL]
use p3d_tools::eval::pairs::pair_directories;
use p3d_tools::eval::protocol::{protocol, Dataset, EvalConfig, Overrides};
use p3d_tools::eval::score;
use p3d_tools::io::{read_depth, DepthScale};
use rayon::prelude::*;
use std::time::Instant;

/// The allocator the binary uses (it keeps image-sized buffers for reuse).
#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let (gt, pred) = (std::path::Path::new(&args[1]), std::path::Path::new(&args[2]));
    let name = args.get(3).map(String::as_str).unwrap_or("bts");
    let pairing = pair_directories(gt, pred).expect("pairs");
    let scale = DepthScale::png(1000.0);
    let decode = |p: &p3d_tools::eval::pairs::Pair| {
        (
            read_depth(&p.gt, scale).unwrap(),
            read_depth(&p.pred, scale).unwrap(),
        )
    };
    let t = Instant::now();
    let checksum: f64 = pairing
        .pairs
        .par_iter()
        .map(|p| {
            let (g, q) = decode(p);
            (g.data()[1000] + q.data()[1000]) as f64
        })
        .sum();
    let floor = t.elapsed().as_secs_f64();
    let cfg = EvalConfig::resolve(protocol(name).unwrap(), Dataset::Nyu, Overrides::default()).unwrap();
    let held: Vec<_> = pairing.pairs.iter().take(50).map(decode).collect();
    let mut best = f64::MAX;
    let mut sum = 0.0;
    for _ in 0..5 {
        let t = Instant::now();
        for (g, p) in &held {
            sum += score(g, p, &cfg).unwrap().metrics.abs_rel;
        }
        best = best.min(t.elapsed().as_secs_f64() / held.len() as f64);
    }
    let n = pairing.pairs.len();
    println!(
        "{n} pairs: decode floor {floor:.3} s wall ({:.2} ms/pair); scoring ({name}) {:.3} ms/pair on one thread, \
         {:.3} s for {n} pairs (checksum {checksum:.1}, {sum:.3})",
        floor * 1e3 / n as f64,
        best * 1e3,
        best * n as f64,
    );
}
