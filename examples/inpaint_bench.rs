//! Benchmark of the NYU colorization fill on the 640x480 golden frames.
//!
//! `cargo run --release --example inpaint_bench -- [--repeat N] [--batch N] [--faer] [ROOT]`
//!
//! ROOT defaults to the crate's `fixtures/inpaint` (which holds `synthetic/` and `nyu/`).
//! Prints one `key value` line per measurement (seconds), then a JSON summary line:
//! - `symbolic_s`: `FillSolver::new` (ordering + assembly tree, once per image size);
//! - `first_frame_s`: symbolic + the first fill, as a one-shot call pays;
//! - `steady_frame_s`: median of `--repeat` fills with a reused solver, one frame at a
//!   time (the fill itself may use all rayon threads);
//! - `batch_*`: `--batch` frames filled with `par_iter` over the frames, one shared solver,
//!   each fill with `fill_sequential` (and `batch_nested_*`: with `fill`, i.e. parallel
//!   inside each fill too);
//! - `--faer`: also times faer's general sparse LU (COLAMD + partial pivoting) on the
//!   same system, as the off-the-shelf reference.

use std::path::{Path, PathBuf};
use std::time::Instant;

use p3d_tools::prep::inpaint::{ColorizationSystem, FillOptions, FillSolver};
use rayon::prelude::*;

struct Frame {
    name: &'static str,
    rgb: Vec<u8>,
    depth_m: Vec<f32>,
    depth_mm: Vec<u16>,
    expect: Vec<f64>,
    width: usize,
    height: usize,
}

fn load_frame(dir: &Path, name: &'static str, rgb: &str, depth: &str, answer: &str) -> Frame {
    let img = image::open(dir.join(rgb)).expect("rgb png").to_rgb8();
    let (width, height) = (img.width() as usize, img.height() as usize);
    let depth_img = image::open(dir.join(depth)).expect("depth png");
    let image::DynamicImage::ImageLuma16(d) = depth_img else {
        panic!("{}: not a 16-bit gray PNG", dir.join(depth).display());
    };
    let depth_mm = d.into_raw();
    let depth_m = depth_mm.iter().map(|&mm| mm as f32 / 1000.0).collect();
    let f = std::fs::File::open(dir.join(answer)).expect("answer npy");
    let npy = npyz::NpyFile::new(std::io::BufReader::new(f)).expect("npy header");
    let fortran = npy.order() == npyz::Order::Fortran;
    let raw = npy.into_vec::<f64>().expect("npy f64");
    assert_eq!(raw.len(), width * height);
    // The golden arrays are stored column-major (`fortran_order: True`).
    let expect = if fortran {
        (0..width * height)
            .map(|p| raw[(p % width) * height + p / width])
            .collect()
    } else {
        raw
    };
    Frame {
        name,
        rgb: img.into_raw(),
        depth_m,
        depth_mm,
        expect,
        width,
        height,
    }
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn main() {
    let mut repeat = 5usize;
    let mut batch = 8usize;
    let mut faer_ref = false;
    let mut root = PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/fixtures/inpaint"));
    let mut args = std::env::args().skip(1);
    while let Some(a) = args.next() {
        match a.as_str() {
            "--repeat" => repeat = args.next().and_then(|v| v.parse().ok()).expect("--repeat N"),
            "--batch" => batch = args.next().and_then(|v| v.parse().ok()).expect("--batch N"),
            "--faer" => faer_ref = true,
            _ => root = PathBuf::from(a),
        }
    }
    let frames = [
        load_frame(
            &root.join("synthetic"),
            "synthetic",
            "rgb.png",
            "depth_in_mm.png",
            "depth_out_m.npy",
        ),
        load_frame(
            &root.join("nyu"),
            "nyu",
            "rgb_00000.png",
            "raw_depth_00000.png",
            "filled_00000.npy",
        ),
    ];
    let (w, h) = (frames[0].width, frames[0].height);
    let opts = FillOptions::default();
    println!("threads {}", rayon::current_num_threads());

    let t = Instant::now();
    let solver = FillSolver::new(w, h).unwrap();
    let symbolic_s = t.elapsed().as_secs_f64();
    let out = solver.fill(&frames[0].rgb, &frames[0].depth_m, &opts).unwrap();
    let first_frame_s = t.elapsed().as_secs_f64();
    println!("symbolic_s {symbolic_s:.4}");
    println!("first_frame_s {first_frame_s:.4}");
    println!(
        "factor_gflop {:.2}  factor_mib {:.0}  analysis_mib {:.0}",
        solver.factor_flops() * 1e-9,
        solver.factor_bytes() as f64 / (1 << 20) as f64,
        solver.analysis_bytes() as f64 / (1 << 20) as f64
    );

    // f32 metres (the project's depth type) and f64 metres (exactly what the reference
    // was fed); the f32 rounding of the input bounds the first at ~4.8e-7 m.
    let mut max_diff = Vec::new();
    let mut max_diff64 = Vec::new();
    for f in &frames {
        let maxd = |out: &[f64]| {
            out.iter()
                .zip(&f.expect)
                .map(|(a, b)| (a - b).abs())
                .fold(0.0, f64::max)
        };
        let d = maxd(&solver.fill(&f.rgb, &f.depth_m, &opts).unwrap());
        let d64: Vec<f64> = f.depth_mm.iter().map(|&mm| mm as f64 / 1000.0).collect();
        let out64 = solver.fill(&f.rgb, &d64, &opts).unwrap();
        let sys = ColorizationSystem::new(&f.rgb, &d64, w, h, &opts).unwrap();
        let x: Vec<f64> = out64.iter().map(|v| v / sys.scale()).collect();
        println!(
            "{}_max_abs_diff_m f32-input {d:.3e}  f64-input {:.3e}  rel_residual {:.2e}",
            f.name,
            maxd(&out64),
            sys.relative_residual(&x)
        );
        max_diff.push(d);
        max_diff64.push(maxd(&out64));
    }
    drop(out);

    let mut times = Vec::new();
    for i in 0..repeat {
        let f = &frames[i % 2];
        let t = Instant::now();
        let out = solver.fill(&f.rgb, &f.depth_m, &opts).unwrap();
        times.push(t.elapsed().as_secs_f64());
        std::hint::black_box(out);
    }
    let steady_frame_s = median(times.clone());
    println!(
        "steady_frame_s {steady_frame_s:.4}  (min {:.4})",
        times.iter().cloned().fold(f64::MAX, f64::min)
    );

    // Time the system construction alone (part of every fill).
    let t = Instant::now();
    let sys = ColorizationSystem::new(&frames[0].rgb, &frames[0].depth_m, w, h, &opts).unwrap();
    println!("build_system_s {:.4}", t.elapsed().as_secs_f64());

    // Batch: frames in parallel, each fill single-threaded (the intended batch use),
    // then the same with nested parallelism inside each fill, for comparison.
    let batch_run = |parallel: bool| -> f64 {
        let t = Instant::now();
        let outs: Vec<Vec<f64>> = (0..batch)
            .into_par_iter()
            .map(|i| {
                let f = &frames[i % 2];
                if parallel {
                    solver.fill(&f.rgb, &f.depth_m, &opts).unwrap()
                } else {
                    solver.fill_sequential(&f.rgb, &f.depth_m, &opts).unwrap()
                }
            })
            .collect();
        let s = t.elapsed().as_secs_f64();
        drop(outs);
        s
    };
    let batch_s = batch_run(false);
    println!(
        "batch_frames {batch}  batch_s {batch_s:.4}  batch_per_frame_s {:.4}  batch_fps {:.2}",
        batch_s / batch as f64,
        batch as f64 / batch_s
    );
    let nested_s = batch_run(true);
    println!(
        "batch_nested_s {nested_s:.4}  batch_nested_per_frame_s {:.4}  (parallel fills inside parallel frames)",
        nested_s / batch as f64
    );
    println!(
        "solver_cached_mib {:.0}",
        solver.cached_bytes() as f64 / (1 << 20) as f64
    );

    let mut faer_s = f64::NAN;
    if faer_ref {
        use faer::linalg::solvers::Solve;
        use faer::sparse::{SparseColMat, Triplet};
        let n = w * h;
        let trips: Vec<_> = sys
            .triplets()
            .into_iter()
            .map(|(r, c, v)| Triplet::new(r, c, v))
            .collect();
        let t = Instant::now();
        let a = SparseColMat::<usize, f64>::try_new_from_triplets(n, n, &trips).unwrap();
        let lu = a.sp_lu().unwrap();
        let b = faer::Mat::from_fn(n, 1, |i, _| sys.rhs()[i]);
        let x = lu.solve(b.as_ref());
        faer_s = t.elapsed().as_secs_f64();
        let xv: Vec<f64> = (0..n).map(|i| x[(i, 0)]).collect();
        println!(
            "faer_sparse_lu_s {faer_s:.4}  rel_residual {:.2e}",
            sys.relative_residual(&xv)
        );
    }

    println!(
        "{{\"threads\":{},\"symbolic_s\":{symbolic_s},\"first_frame_s\":{first_frame_s},\"steady_frame_s\":{steady_frame_s},\"batch_frames\":{batch},\"batch_s\":{batch_s},\"max_abs_diff_synthetic_m\":{},\"max_abs_diff_nyu_m\":{},\"max_abs_diff_synthetic_f64_input_m\":{},\"max_abs_diff_nyu_f64_input_m\":{},\"faer_sparse_lu_s\":{}}}",
        rayon::current_num_threads(),
        max_diff[0],
        max_diff[1],
        max_diff64[0],
        max_diff64[1],
        if faer_s.is_nan() { "null".to_string() } else { faer_s.to_string() }
    );
}
