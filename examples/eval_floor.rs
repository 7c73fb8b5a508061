//! The decode floor of `eval`: decode every (ground truth, prediction) pair of
//! two directories, in parallel as `eval` does, and nothing else; then score
//! the decoded pairs on one thread, to split eval's time into its two halves.
//!
//!   cargo run --release --example eval_floor -- GT_DIR PRED_DIR [PROTOCOL]
use p3d_tools::eval::score;
use p3d_tools::io::{read_depth, DepthScale};
use p3d_tools::pairs::pair_directories;
use p3d_tools::protocol::{protocol, Dataset, EvalConfig, Overrides};
use rayon::prelude::*;
use std::time::Instant;

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let (gt, pred) = (std::path::Path::new(&args[1]), std::path::Path::new(&args[2]));
    let name = args.get(3).map(String::as_str).unwrap_or("bts");
    let pairing = pair_directories(gt, pred).expect("pairs");
    let scale = DepthScale::png(1000.0);
    let t = Instant::now();
    let maps: Vec<_> = pairing
        .pairs
        .par_iter()
        .map(|p| {
            (
                read_depth(&p.gt, scale).unwrap(),
                read_depth(&p.pred, scale).unwrap(),
            )
        })
        .collect();
    let decode = t.elapsed().as_secs_f64();
    let cfg = EvalConfig::resolve(protocol(name).unwrap(), Dataset::Nyu, Overrides::default()).unwrap();
    let t = Instant::now();
    let mut sum = 0.0;
    for (g, p) in &maps {
        sum += score(g, p, &cfg).unwrap().metrics.abs_rel;
    }
    let scoring = t.elapsed().as_secs_f64();
    println!(
        "{} pairs: decode {decode:.3} s wall ({:.2} ms/pair over the pool), score {scoring:.3} s on one thread ({:.2} ms/pair); mean abs_rel {:.6}",
        maps.len(),
        decode * 1e3 / maps.len() as f64,
        scoring * 1e3 / maps.len() as f64,
        sum / maps.len() as f64
    );
}
