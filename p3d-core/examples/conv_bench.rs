//! One convolution layer, timed: the float32 and the AMX paths of the stride-1 3x3
//! Winograd convolution and of the 1x1 convolution, best of N, same run.
//!
//! ```text
//! conv_bench [C O H W] [--reps N] [--amx-only] [--winograd-only] [--1x1-only]   # default: 256 256 107 140 (a decoder layer at 426x560)
//! ```
use std::time::Instant;

use p3d_core::ops::{
    channel_affine_owned, conv1x1_amx, conv1x1_f32, conv2d, conv2d_amx, conv3x3_winograd,
    conv3x3_winograd_amx, winograd4_filter, winograd_filter, Act, Epilogue, WinogradAmxFilter,
};
use p3d_core::{Device, Tensor};

fn best<F: FnMut() -> Tensor>(reps: usize, mut f: F) -> (f64, Tensor) {
    let mut t_best = f64::INFINITY;
    let mut out = f();
    for _ in 0..reps {
        let t = Instant::now();
        out = f();
        t_best = t_best.min(t.elapsed().as_secs_f64());
    }
    (t_best, out)
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let reps = args
        .iter()
        .position(|a| a == "--reps")
        .and_then(|i| args.get(i + 1))
        .map_or(Ok(10), |v| v.parse())?;
    let dims: Vec<usize> = args
        .iter()
        .take_while(|a| !a.starts_with("--"))
        .map(|a| a.parse())
        .collect::<Result<_, _>>()?;
    let [c, o, h, w] = match dims[..] {
        [] => [256, 256, 107, 140],
        [c, o, h, w] => [c, o, h, w],
        _ => return Err("expected C O H W".into()),
    };
    let dev = Device::Cpu;
    let x = Tensor::randn(0f32, 1.0, (1, c, h, w), &dev)?.relu()?;
    let w3 = (Tensor::randn(0f32, 1.0, (o, c, 3, 3), &dev)? * (1.0 / (9.0 * c as f64).sqrt()))?;
    let w1 = (Tensor::randn(0f32, 1.0, (o, c, 1, 1), &dev)? * (1.0 / (c as f64).sqrt()))?;
    // --1x1-only: the float32 1x1 convolution + bias/BN/ReLU, as candle's matrix product
    // then a second pass (before) and as `conv1x1_f32` with the epilogue per block, the two
    // alternating.
    if args.iter().any(|a| a == "--1x1-only") {
        let ch = |seed: f32| Tensor::randn(seed, 1f32, (1, o, 1, 1), &dev);
        let (bias, scale, shift) = (ch(0.0)?.flatten_all()?, ch(1.0)?, ch(-1.0)?);
        let epi = Epilogue::new(Some(&bias), Some(&scale), Some(&shift), Act::Relu)?;
        let flat: Vec<f32> = w1.flatten_all()?.to_vec1()?;
        let (mut t_old, mut t_new) = (f64::INFINITY, f64::INFINITY);
        for _ in 0..reps.max(1) {
            t_old = t_old.min(
                best(1, || {
                    let y = conv2d(&x, &w1, 1, 0).unwrap();
                    channel_affine_owned(y, Some(&bias), Some(&scale), Some(&shift), Act::Relu).unwrap()
                })
                .0,
            );
            t_new = t_new.min(best(1, || conv1x1_f32(&x, &flat, o, Some(&epi)).unwrap()).0);
        }
        println!(
            "{c}->{o} at {h}x{w}: 1x1 f32 + bias/BN/ReLU: matmul then a pass {:.2} ms, per block {:.2} ms ({:.2}x)",
            t_old * 1e3,
            t_new * 1e3,
            t_old / t_new
        );
        return Ok(());
    }
    let u = winograd_filter(&w3)?;
    // --amx-only: one timing of the float32 paths (for the reference outputs), for profiling.
    let reps32 = if args.iter().any(|a| a == "--amx-only") {
        0
    } else {
        reps
    };
    let (t32, y32) = best(reps32, || conv3x3_winograd(&x, &u, 1, None).unwrap());
    let u4 = winograd4_filter(&w3)?;
    let (t4, _) = best(reps32, || conv3x3_winograd(&x, &u4, 1, None).unwrap());
    // --winograd-only: just the float32 Winograd layers (for profiling them alone).
    if args.iter().any(|a| a == "--winograd-only") {
        println!(
            "{c}->{o} at {h}x{w}: 3x3 Winograd f32 F(2x2) {:.2} ms, F(4x4) {:.2} ms",
            t32 * 1e3,
            t4 * 1e3
        );
        return Ok(());
    }
    let (t1_32, z32) = best(reps32, || conv2d(&x, &w1, 1, 0).unwrap());
    let (t3_direct, _) = best(reps32, || conv2d(&x, &w3, 1, 1).unwrap());
    // Bias + BatchNorm + ELU: applied as the rows are written, and as a second pass.
    let ch = |seed: f32| Tensor::randn(seed, 1f32, (1, o, 1, 1), &dev);
    let (bias, scale, shift) = (ch(0.0)?.flatten_all()?, ch(1.0)?, ch(-1.0)?);
    let epi = Epilogue::new(Some(&bias), Some(&scale), Some(&shift), Act::Elu)?;
    let (t_fused, _) = best(reps32, || conv3x3_winograd(&x, &u, 1, Some(&epi)).unwrap());
    let (t_apart, _) = best(reps32, || {
        let y = conv3x3_winograd(&x, &u, 1, None).unwrap();
        channel_affine_owned(y, Some(&bias), Some(&scale), Some(&shift), Act::Elu).unwrap()
    });
    let macs3 = (o * c * 9 * h * w) as f64;
    let macs1 = (o * c * h * w) as f64;
    println!(
        "{c}->{o} at {h}x{w}, {} threads, best of {reps}",
        rayon::current_num_threads()
    );
    println!(
        "  3x3 Winograd f32 : {:8.2} ms ({:.0} direct-equivalent GFLOP/s)",
        t32 * 1e3,
        2.0 * macs3 / t32 / 1e9
    );
    println!(
        "  3x3 direct f32   : {:8.2} ms ({:.0} GFLOP/s; im2col by row chunks + gemm)",
        t3_direct * 1e3,
        2.0 * macs3 / t3_direct / 1e9
    );
    println!(
        "  3x3 Winograd f32 + bias/BN/ELU: {:8.2} ms as rows are written, {:8.2} ms as a second pass",
        t_fused * 1e3,
        t_apart * 1e3
    );
    println!(
        "  1x1 f32 (gemm)   : {:8.2} ms ({:.0} GFLOP/s)",
        t1_32 * 1e3,
        2.0 * macs1 / t1_32 / 1e9
    );
    if !p3d_core::amx::available() {
        println!("  AMX: {}", p3d_core::amx::describe());
        return Ok(());
    }
    let fa = WinogradAmxFilter::new(&u)?;
    let flat: Vec<f32> = w1.flatten_all()?.to_vec1()?;
    let pa = p3d_core::amx::PackedA::new(&flat, o, c, c);
    let (tamx, yamx) = best(reps, || conv3x3_winograd_amx(&x, &fa, 1, None).unwrap());
    let (t1_amx, zamx) = best(reps, || conv1x1_amx(&x, &pa, None).unwrap());
    let (tim2col, yim2col) = best(reps, || conv2d_amx(&x, &w3, 1, 1, None).unwrap());
    let rel = |a: &Tensor, b: &Tensor| -> f32 {
        let d = (a - b)
            .unwrap()
            .abs()
            .unwrap()
            .max_all()
            .unwrap()
            .to_scalar::<f32>()
            .unwrap();
        d / b.abs().unwrap().max_all().unwrap().to_scalar::<f32>().unwrap()
    };
    let report = |name: &str, t: f64, macs: f64, t_f32: f64, y: &Tensor, y_f32: &Tensor, more: &str| {
        println!(
            "  {name:<16} : {:8.2} ms ({:.0} GFLOP/s), {:.2}x, max diff {:.1e} rel{more}",
            t * 1e3,
            2.0 * macs / t / 1e9,
            t_f32 / t,
            rel(y, y_f32)
        )
    };
    report("3x3 Winograd AMX", tamx, macs3, t32, &yamx, &y32, "");
    report(
        "3x3 im2col AMX",
        tim2col,
        macs3,
        t32,
        &yim2col,
        &y32,
        " (weights split per block)",
    );
    report("1x1 AMX", t1_amx, macs1, t1_32, &zamx, &z32, "");
    Ok(())
}
