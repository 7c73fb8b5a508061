//! Forward-pass benchmark of the candle port (used by `bench/bench_infer.sh`).
//!
//! ```text
//! bench_infer --write-weights OUT.safetensors        # p3d-testweights-v1, official keys
//! bench_infer --weights W.safetensors --size 426x560 [--iters 3] [--warmup 1] [--fold]
//! ```
//!
//! Prints one JSON object per run: median/min seconds per forward, resident memory after
//! loading and the peak resident memory during the forward passes (VmHWM, reset after
//! loading through /proc/self/clear_refs where the kernel allows it). `impl` is `candle`
//! with AMX matrix products, `candle-f32` without (no AMX, or `P3D_AMX=off`). With `P3D_PROFILE=1`,
//! also the wall time per forward of each stage (p3d_core::profile) on stderr.

use std::time::Instant;

use p3d_core::weights::{self, testweights_from_file};
use p3d_core::{Device, ModelOptions, P3DepthConfig, Tensor};

fn status_kib(field: &str) -> Option<u64> {
    let s = std::fs::read_to_string("/proc/self/status").ok()?;
    s.lines()
        .find(|l| l.starts_with(field))?
        .split_whitespace()
        .nth(1)?
        .parse()
        .ok()
}

/// User + system CPU seconds of this process (from /proc/self/stat, 100 ticks/s).
fn cpu_seconds() -> f64 {
    let s = std::fs::read_to_string("/proc/self/stat").unwrap_or_default();
    // Fields after the ")" that closes the command name: state is field 3, utime 14, stime 15.
    let rest = s.rsplit_once(')').map(|(_, r)| r).unwrap_or("");
    let f: Vec<&str> = rest.split_whitespace().collect();
    let tick = |i: usize| f.get(i).and_then(|v| v.parse::<f64>().ok()).unwrap_or(0.0);
    (tick(11) + tick(12)) / 100.0
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let get = |name: &str| {
        args.iter()
            .position(|a| a == name)
            .and_then(|i| args.get(i + 1))
            .cloned()
    };
    let cfg = P3DepthConfig::nyu();
    if let Some(out) = get("--write-weights") {
        let golden = concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../fixtures/model/p3depth_forward.safetensors"
        );
        let sd = testweights_from_file(golden, &cfg)?;
        let sd = sd.into_iter().map(|(k, v)| (format!("net.{k}"), v)).collect();
        weights::save_safetensors(&sd, &out)?;
        eprintln!("wrote {out}");
        return Ok(());
    }
    let wpath = get("--weights").ok_or("--weights FILE is required")?;
    let size = get("--size").unwrap_or_else(|| "426x560".into());
    let (h, w) = size
        .split_once('x')
        .and_then(|(h, w)| Some((h.parse::<usize>().ok()?, w.parse::<usize>().ok()?)))
        .ok_or("--size HxW")?;
    let iters: usize = get("--iters").map(|s| s.parse()).transpose()?.unwrap_or(3);
    let warmup: usize = get("--warmup").map(|s| s.parse()).transpose()?.unwrap_or(1);
    let opts = ModelOptions {
        fold_batchnorm: args.iter().any(|a| a == "--fold"),
    };

    let t0 = Instant::now();
    let model =
        weights::model_from_weights_file(weights::WeightsFile::open(&wpath)?, &cfg, &Device::Cpu, opts)?;
    let load_s = t0.elapsed().as_secs_f64();
    let rss_loaded = status_kib("VmRSS:").unwrap_or(0);
    let hwm_reset = std::fs::write("/proc/self/clear_refs", "5").is_ok();

    // A deterministic, image-like input.
    let n = 3 * h * w;
    let data: Vec<f32> = (0..n).map(|i| ((i % 97) as f32 / 97.0 - 0.45) / 0.225).collect();
    let x = Tensor::from_vec(data, (1, 3, h, w), &Device::Cpu)?;

    for _ in 0..warmup {
        model.forward(&x)?;
    }
    p3d_core::profile::take();
    let mut times = Vec::with_capacity(iters);
    let cpu0 = cpu_seconds();
    for _ in 0..iters {
        let t = Instant::now();
        let out = model.forward(&x)?;
        // Make sure the result is materialised.
        let _ = out.depth_final.sum_all()?.to_scalar::<f32>()?;
        times.push(t.elapsed().as_secs_f64());
    }
    let cpu_per_iter = (cpu_seconds() - cpu0) / iters as f64;
    if p3d_core::profile::enabled() {
        // Per-stage wall seconds per forward (P3D_PROFILE=1), on stderr.
        for (name, (secs, calls)) in p3d_core::profile::take() {
            eprintln!(
                "profile {size} {name:<55} {:>7.3} s  ({} calls)",
                secs / iters as f64,
                calls / iters as u64
            );
        }
    }
    times.sort_by(|a, b| a.partial_cmp(b).unwrap());
    let median = times[times.len() / 2];
    let peak = status_kib("VmHWM:").unwrap_or(0);
    let threads = std::env::var("RAYON_NUM_THREADS").unwrap_or_else(|_| "all".into());
    println!(
        "{{\"impl\":\"{}\",\"size\":\"{size}\",\"threads\":\"{threads}\",\"fold_bn\":{},\
         \"iters\":{iters},\"median_s\":{median:.4},\"min_s\":{:.4},\"cpu_s\":{cpu_per_iter:.3},\"load_s\":{load_s:.3},\
         \"rss_after_load_mib\":{:.1},\"peak_rss_mib\":{:.1},\"peak_reset_after_load\":{hwm_reset}}}",
        if p3d_core::amx::available() { "candle" } else { "candle-f32" },
        opts.fold_batchnorm,
        times[0],
        rss_loaded as f64 / 1024.0,
        peak as f64 / 1024.0
    );
    Ok(())
}
