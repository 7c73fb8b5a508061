//! Scoring one decoded pair many times: best-of timings of the scoring stages.
//!   cargo run --release --example score_micro -- GT.png PRED.png [PROTOCOL]
use p3d_tools::eval::metrics::Metrics;
use p3d_tools::eval::protocol::{protocol, Dataset, EvalConfig, Overrides};
use p3d_tools::eval::score;
use p3d_tools::io::{read_depth, DepthScale};
use std::time::Instant;

#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

fn best(n: usize, mut f: impl FnMut() -> f64) -> (f64, f64) {
    let mut b = f64::MAX;
    let mut x = 0.0;
    for _ in 0..n {
        let t = Instant::now();
        x += f();
        b = b.min(t.elapsed().as_secs_f64());
    }
    (b * 1e3, x)
}

fn main() {
    let a: Vec<String> = std::env::args().collect();
    let scale = DepthScale::png(1000.0);
    let name = a.get(3).map(String::as_str).unwrap_or("bts");
    let (g, p) = (std::path::Path::new(&a[1]), std::path::Path::new(&a[2]));
    let (dg, _) = best(30, || read_depth(g, scale).unwrap().data()[0] as f64);
    let (dp, _) = best(30, || read_depth(p, scale).unwrap().data()[0] as f64);
    let (gt, pred) = (read_depth(g, scale).unwrap(), read_depth(p, scale).unwrap());
    let cfg = EvalConfig::resolve(protocol(name).unwrap(), Dataset::Nyu, Overrides::default()).unwrap();
    let (s, _) = best(100, || score(&gt, &pred, &cfg).unwrap().metrics.abs_rel);
    let (vg, vp): (Vec<f32>, Vec<f32>) = gt
        .data()
        .iter()
        .zip(pred.data())
        .filter(|(g, p)| **g > 1e-3 && **g < 10.0 && **p > 1e-3)
        .map(|(g, p)| (*g, p.min(10.0)))
        .unzip();
    let n = vg.len();
    let (m, _) = best(100, || Metrics::compute_f32(&vg, &vp).abs_rel);
    println!("decode gt {dg:.3} ms, pred {dp:.3} ms; score {s:.3} ms; metrics alone on {n} px {m:.3} ms");
}
