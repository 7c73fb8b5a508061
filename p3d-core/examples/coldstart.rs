//! Cold-start phases of one process: mapping and indexing the weights file, building the
//! network (each tensor copied out of the file as its layer is built), then the first and
//! later forwards, each with its wall, user and system seconds.
//!
//! ```text
//! coldstart WEIGHTS [--size 426x560] [--iters 3] [--fold] [--prepared DIR]
//! ```
//!
//! `--prepared DIR`: the AMX operands from (or, the first time, recorded into) a prepared-
//! weights file in DIR, as `p3d-tools infer` does (`p3d_core::prepared`).

use std::time::Instant;

use p3d_core::weights;
use p3d_core::{Device, ModelOptions, P3DepthConfig, Tensor};

/// (user, system) CPU seconds of this process (from /proc/self/stat, 100 ticks/s).
fn cpu() -> (f64, f64) {
    let s = std::fs::read_to_string("/proc/self/stat").unwrap_or_default();
    let rest = s.rsplit_once(')').map(|(_, r)| r).unwrap_or("");
    let f: Vec<&str> = rest.split_whitespace().collect();
    let tick = |i: usize| f.get(i).and_then(|v| v.parse::<f64>().ok()).unwrap_or(0.0) / 100.0;
    (tick(11), tick(12))
}

struct Phase(Instant, (f64, f64));

impl Phase {
    fn start() -> Self {
        Phase(Instant::now(), cpu())
    }
    fn end(self, name: &str) {
        let (u, s) = cpu();
        eprintln!(
            "{name:<14} wall {:>6.3} s  user {:>6.2} s  sys {:>5.2} s",
            self.0.elapsed().as_secs_f64(),
            u - self.1 .0,
            s - self.1 .1
        );
    }
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let get = |name: &str| {
        args.iter()
            .position(|a| a == name)
            .and_then(|i| args.get(i + 1))
            .cloned()
    };
    let wpath = args.first().ok_or("usage: coldstart WEIGHTS [--size HxW]")?;
    let size = get("--size").unwrap_or_else(|| "426x560".into());
    let (h, w) = size
        .split_once('x')
        .and_then(|(h, w)| Some((h.parse::<usize>().ok()?, w.parse::<usize>().ok()?)))
        .ok_or("--size HxW")?;
    let iters: usize = get("--iters").map(|s| s.parse()).transpose()?.unwrap_or(3);
    let opts = ModelOptions {
        fold_batchnorm: args.iter().any(|a| a == "--fold"),
    };
    let cfg = P3DepthConfig::nyu();
    let t0 = Instant::now();
    let p = Phase::start();
    let file = weights::WeightsFile::open(wpath)?;
    p.end("open");
    let p = Phase::start();
    let prepared = get("--prepared")
        .map(|dir| p3d_core::prepared::Prepared::open(dir.as_ref(), wpath.as_ref(), opts.fold_batchnorm))
        .transpose()?;
    let model = weights::model_from_weights_file_prepared(file, &cfg, &Device::Cpu, opts, prepared.as_ref())?;
    p.end("read + build");
    if let Some(prepared) = prepared {
        let p = Phase::start();
        eprintln!("prepared weights: {:?}", prepared.finish());
        p.end("finish");
    }
    let n = 3 * h * w;
    let data: Vec<f32> = (0..n).map(|i| ((i % 97) as f32 / 97.0 - 0.45) / 0.225).collect();
    let x = Tensor::from_vec(data, (1, 3, h, w), &Device::Cpu)?;
    for i in 0..iters {
        let p = Phase::start();
        let out = model.forward(&x)?;
        let _ = out.depth_final.sum_all()?.to_scalar::<f32>()?;
        p.end(&format!("forward {}", i + 1));
        if i == 0 {
            eprintln!("first depth at {:.3} s", t0.elapsed().as_secs_f64());
        }
    }
    Ok(())
}
