//! The NYU colorization fill against the golden answers (`fixtures/inpaint`, copies of
//! `shared/golden/inpaint`; see `fixtures/inpaint/PROVENANCE.md`).
//!
//! The answers are float64 metres from a line-by-line port of the toolbox's MATLAB
//! function fed with `depth_mm / 1000` in float64. The project's depth type is f32, and
//! f32 metres carry up to ~4.8e-7 m of rounding at 8-16 m; the fill is an averaging
//! operator (its rows sum to one), so that rounding can move the output by at most the
//! same amount. Hence two checks per frame: the f32 path within the 1e-6 m budget, and
//! the f64 path, which sees exactly the reference input, to 1e-9 m.

use std::path::{Path, PathBuf};

use p3d_tools::prep::inpaint::{fill_depth_colorization, ColorizationSystem, FillOptions, FillSolver};

struct Frame {
    rgb: Vec<u8>,
    depth_mm: Vec<u16>,
    expect: Vec<f64>,
    width: usize,
    height: usize,
}

fn fixtures() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures/inpaint")
}

fn read_rgb(path: &Path) -> (Vec<u8>, usize, usize) {
    let img = image::open(path)
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
        .to_rgb8();
    let (w, h) = (img.width() as usize, img.height() as usize);
    (img.into_raw(), w, h)
}

fn read_depth_mm(path: &Path) -> (Vec<u16>, usize, usize) {
    let img = image::open(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    // Only a true 16-bit gray PNG is a depth map (to_luma16 would rescale 8-bit data).
    let image::DynamicImage::ImageLuma16(d) = img else {
        panic!("{}: not a 16-bit grayscale PNG", path.display());
    };
    let (w, h) = (d.width() as usize, d.height() as usize);
    (d.into_raw(), w, h)
}

/// A 2-D float64 .npy as a row-major vector (the golden files are Fortran-ordered).
fn read_npy_f64(path: &Path, width: usize, height: usize) -> Vec<f64> {
    let f = std::fs::File::open(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let npy = npyz::NpyFile::new(std::io::BufReader::new(f)).expect("npy header");
    assert_eq!(npy.shape(), &[height as u64, width as u64], "{}", path.display());
    let fortran = npy.order() == npyz::Order::Fortran;
    let raw = npy.into_vec::<f64>().expect("float64 npy");
    if fortran {
        (0..width * height)
            .map(|p| raw[(p % width) * height + p / width])
            .collect()
    } else {
        raw
    }
}

fn load(dir: &str, rgb: &str, depth: &str, answer: &str) -> Frame {
    let dir = fixtures().join(dir);
    let (rgb, width, height) = read_rgb(&dir.join(rgb));
    let (depth_mm, dw, dh) = read_depth_mm(&dir.join(depth));
    assert_eq!((dw, dh), (width, height));
    let expect = read_npy_f64(&dir.join(answer), width, height);
    Frame {
        rgb,
        depth_mm,
        expect,
        width,
        height,
    }
}

fn synthetic() -> Frame {
    load("synthetic", "rgb.png", "depth_in_mm.png", "depth_out_m.npy")
}

fn nyu() -> Frame {
    load("nyu", "rgb_00000.png", "raw_depth_00000.png", "filled_00000.npy")
}

fn max_abs_diff(a: &[f64], b: &[f64]) -> f64 {
    assert_eq!(a.len(), b.len());
    a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0.0, f64::max)
}

fn check_frame(name: &str, f: &Frame) {
    let solver = FillSolver::new(f.width, f.height).unwrap();
    let opts = FillOptions::default();

    let d32: Vec<f32> = f.depth_mm.iter().map(|&mm| mm as f32 / 1000.0).collect();
    let out32 = solver.fill(&f.rgb, &d32, &opts).unwrap();
    let diff32 = max_abs_diff(&out32, &f.expect);

    let d64: Vec<f64> = f.depth_mm.iter().map(|&mm| mm as f64 / 1000.0).collect();
    let out64 = solver.fill(&f.rgb, &d64, &opts).unwrap();
    let diff64 = max_abs_diff(&out64, &f.expect);

    let sys = ColorizationSystem::new(&f.rgb, &d64, f.width, f.height, &opts).unwrap();
    let x: Vec<f64> = out64.iter().map(|v| v / sys.scale()).collect();
    let res = sys.relative_residual(&x);
    eprintln!(
        "{name}: max|diff| f32 input {diff32:.3e} m, f64 input {diff64:.3e} m, rel. residual {res:.2e}"
    );
    assert!(diff32 <= 1e-6, "{name}: f32 path max |diff| {diff32:e} m");
    assert!(diff64 <= 1e-9, "{name}: f64 path max |diff| {diff64:e} m");
    assert!(res <= 1e-12, "{name}: relative residual {res:e}");
    // The toolbox does not paste known pixels back, and neither do we by default.
    assert!((0..f.expect.len()).any(|p| f.depth_mm[p] != 0 && out64[p] != d64[p]));
}

#[test]
fn synthetic_frame_matches_golden() {
    check_frame("synthetic", &synthetic());
}

#[test]
fn nyu_frame_matches_golden() {
    check_frame("nyu", &nyu());
}

/// One solver shared by concurrent fills (the batch pattern) gives the same answers as
/// the one-shot function.
#[test]
fn shared_solver_in_parallel_matches_one_shot() {
    use rayon::prelude::*;
    let frames = [synthetic(), nyu()];
    let solver = FillSolver::new(640, 480).unwrap();
    let opts = FillOptions::default();
    let depth = |f: &Frame| -> Vec<f32> { f.depth_mm.iter().map(|&mm| mm as f32 / 1000.0).collect() };
    let outs: Vec<Vec<f64>> = (0..4)
        .into_par_iter()
        .map(|i| {
            let f = &frames[i % 2];
            solver.fill(&f.rgb, &depth(f), &opts).unwrap()
        })
        .collect();
    for (i, out) in outs.iter().enumerate() {
        let f = &frames[i % 2];
        let one = fill_depth_colorization(&f.rgb, &depth(f), f.width, f.height, &opts).unwrap();
        assert!(max_abs_diff(out, &one) <= 1e-12);
        assert!(max_abs_diff(out, &f.expect) <= 1e-6);
    }
}
