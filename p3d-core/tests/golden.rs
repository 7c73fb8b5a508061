//! Parity with the official PyTorch model on the golden cases (fixtures/model/, golden v2).
//!
//! The reference outputs were computed in float64; the bounds are the last column of the
//! table in `shared/golden/model/README.md` (2-5x the distance of PyTorch's own float32 run
//! from the same answer), for every output, both cases, with and without folded BatchNorm.
//! The measured figures are printed next to PyTorch float32's (the file's `torch_f32_noise`
//! metadata); run with `--nocapture` to see them.

use std::collections::HashMap;
use std::path::PathBuf;
use std::sync::OnceLock;

use p3d_core::weights::{model_from_state_dict_with_options, testweights_from_file};
use p3d_core::{Device, ModelOptions, P3Depth, P3DepthConfig, P3DepthOutput, Tensor};

fn fixture(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../fixtures/model")
        .join(name)
}

fn golden() -> &'static HashMap<String, Tensor> {
    static G: OnceLock<HashMap<String, Tensor>> = OnceLock::new();
    G.get_or_init(|| {
        candle_core::safetensors::load(fixture("p3depth_forward.safetensors"), &Device::Cpu)
            .expect("golden file")
    })
}

/// PyTorch float32's distance from the float64 answer, per `<case>.<output>`:
/// (max, mean, p99), from the golden file's `torch_f32_noise` metadata.
fn torch_noise() -> &'static HashMap<String, (f64, f64, f64)> {
    static N: OnceLock<HashMap<String, (f64, f64, f64)>> = OnceLock::new();
    N.get_or_init(|| {
        let bytes = std::fs::read(fixture("p3depth_forward.safetensors")).expect("golden file");
        let (_, meta) = safetensors::SafeTensors::read_metadata(&bytes).expect("header");
        let text = meta
            .metadata()
            .as_ref()
            .and_then(|m| m.get("torch_f32_noise"))
            .expect("torch_f32_noise metadata (golden v2)")
            .clone();
        let v: serde_json::Value = serde_json::from_str(&text).expect("torch_f32_noise json");
        v.as_object()
            .expect("object")
            .iter()
            .map(|(k, s)| {
                let f = |n: &str| s[n].as_f64().unwrap_or(f64::NAN);
                (k.clone(), (f("max"), f("mean"), f("p99")))
            })
            .collect()
    })
}

fn model(fold: bool) -> &'static P3Depth {
    static UNFOLDED: OnceLock<P3Depth> = OnceLock::new();
    static FOLDED: OnceLock<P3Depth> = OnceLock::new();
    let cell = if fold { &FOLDED } else { &UNFOLDED };
    cell.get_or_init(|| {
        let cfg = P3DepthConfig::nyu();
        let sd = testweights_from_file(fixture("p3depth_forward.safetensors"), &cfg).expect("test weights");
        model_from_state_dict_with_options(sd, &cfg, &Device::Cpu, ModelOptions { fold_batchnorm: fold })
            .expect("model")
    })
}

struct Stats {
    max: f64,
    mean: f64,
    p99: f64,
    max_ref: f64,
}

fn stats(ours: &Tensor, reference: &Tensor) -> Stats {
    assert_eq!(ours.dims(), reference.dims(), "shape");
    let a: Vec<f32> = ours.flatten_all().unwrap().to_vec1().unwrap();
    let b: Vec<f32> = reference.flatten_all().unwrap().to_vec1().unwrap();
    let mut d: Vec<f64> = a
        .iter()
        .zip(&b)
        .map(|(x, y)| (*x as f64 - *y as f64).abs())
        .collect();
    assert!(d.iter().all(|v| v.is_finite()), "non-finite values");
    let mean = d.iter().sum::<f64>() / d.len() as f64;
    d.sort_by(|x, y| x.partial_cmp(y).unwrap());
    let p99 = d[((d.len() as f64 * 0.99).ceil() as usize).min(d.len()) - 1];
    let max = *d.last().unwrap();
    let max_ref = b.iter().map(|v| v.abs() as f64).fold(0.0, f64::max);
    Stats {
        max,
        mean,
        p99,
        max_ref,
    }
}

fn outputs(out: &P3DepthOutput) -> Vec<(&'static str, &Tensor)> {
    vec![
        ("encoder.layer4", &out.encoder_layer4),
        ("depth_feat", &out.depth_feat),
        ("offset_feat", &out.offset_feat),
        ("seed_map", &out.seed_map),
        ("P", &out.p),
        ("Q", &out.q),
        ("R", &out.r),
        ("S", &out.s),
        ("depth_init", &out.depth_init),
        ("offset_refined", &out.offset_refined),
        ("depth_offset", &out.depth_offset),
        ("depth_final", &out.depth_final),
    ]
}

/// A bound on |ours - ref|.
struct Bound {
    /// Maximum, as a multiple of max|ref| (`relative`) or absolute.
    max: f64,
    relative: bool,
    mean: f64,
    p99: f64,
}

/// The README table's last column ("bound for a float32 port"), golden v2.
fn bound(name: &str) -> Bound {
    let inf = f64::INFINITY;
    let rel = |max| Bound {
        max,
        relative: true,
        mean: inf,
        p99: inf,
    };
    let abs = |max, mean, p99| Bound {
        max,
        relative: false,
        mean,
        p99,
    };
    match name {
        "encoder.layer4" => rel(2e-5),
        "depth_feat" | "offset_feat" | "seed_map" | "S" => rel(3e-5),
        "P" | "Q" | "R" => abs(1e-3, 5e-6, 3e-5),
        "depth_init" => abs(2e-2, 3e-5, 5e-4),
        "offset_refined" => abs(1e-3, 3e-6, 3e-5),
        "depth_offset" => abs(inf, 1.5e-4, 2e-3),
        "depth_final" => abs(inf, 1e-4, 1e-3),
        other => panic!("no bound for {other}"),
    }
}

/// Checks `out` against the golden `case`, prints each output's figures (ours, then
/// PyTorch float32's) and returns the names out of bounds.
fn compare(label: &str, case: &str, out: &P3DepthOutput, skip: usize) -> Vec<&'static str> {
    let g = golden();
    let noise = torch_noise();
    let mut failures = vec![];
    for (name, ours) in outputs(out).into_iter().skip(skip) {
        let s = stats(ours, &g[&format!("{case}.{name}")]);
        let b = bound(name);
        let k = if b.relative { s.max_ref } else { 1.0 };
        let ok = s.max <= b.max * k && s.mean <= b.mean && s.p99 <= b.p99;
        let (tmax, tmean, tp99) =
            noise
                .get(&format!("{case}.{name}"))
                .copied()
                .unwrap_or((f64::NAN, f64::NAN, f64::NAN));
        eprintln!(
            "{label} {case}.{name:<15} ours: max {:.2e} (rel {:.2e}) mean {:.2e} p99 {:.2e} | \
             torch f32: max {:.2e} (rel {:.2e}) mean {:.2e} p99 {:.2e} | {}",
            s.max,
            s.max / s.max_ref.max(1e-30),
            s.mean,
            s.p99,
            tmax,
            tmax / s.max_ref.max(1e-30),
            tmean,
            tp99,
            if ok { "ok" } else { "OUT OF BOUNDS" }
        );
        if !ok {
            failures.push(name);
        }
    }
    failures
}

fn check_case(case: &str, fold: bool) {
    eprintln!("matrix products: AMX {}", p3d_core::amx::describe());
    let input = &golden()[&format!("{case}.input")];
    let out = model(fold).forward(input).expect("forward");
    let label = if fold { "folded" } else { "unfolded" };
    let failures = compare(label, case, &out, 0);
    assert!(failures.is_empty(), "{label} {case}: out of bounds: {failures:?}");
}

/// The plane/offset head alone, fed the reference's own layer4, depth_feat and offset_feat:
/// the geometry (normalisation, get_coords, seeds, refinement, resampling, fusion) against
/// the same bounds, without the encoder's and decoder's rounding.
fn check_head(case: &str) {
    let g = golden();
    let out = P3DepthOutput::from_features(
        &P3DepthConfig::nyu(),
        g[&format!("{case}.encoder.layer4")].clone(),
        g[&format!("{case}.depth_feat")].clone(),
        g[&format!("{case}.offset_feat")].clone(),
    )
    .expect("head");
    let failures = compare("head", case, &out, 3);
    assert!(failures.is_empty(), "head {case}: out of bounds: {failures:?}");
}

#[test]
fn head_clean() {
    check_head("clean");
}

#[test]
fn head_odd() {
    check_head("odd");
}

#[test]
fn golden_clean() {
    check_case("clean", false);
}

#[test]
fn golden_odd() {
    check_case("odd", false);
}

#[test]
fn golden_clean_folded_batchnorm() {
    check_case("clean", true);
}

#[test]
fn golden_odd_folded_batchnorm() {
    check_case("odd", true);
}

/// Where the CPU has AMX, the tests above run the AMX products; this runs them again in a
/// child process with `P3D_AMX=off` (the choice is made once per process), so that the
/// float32 `gemm` path meets the same bounds too. (Without AMX, the tests above are that
/// path.)
#[test]
fn golden_float32_path_too() {
    if std::env::var_os("P3D_AMX").is_some() {
        // The child itself, or a run with the path chosen by hand.
        return;
    }
    if !p3d_core::amx::available() {
        eprintln!("no AMX here: the golden tests above ran the float32 path");
        return;
    }
    let out = std::process::Command::new(std::env::current_exe().expect("test binary"))
        .args(["golden_", "--nocapture"])
        .env("P3D_AMX", "off")
        .output()
        .expect("run the golden tests with P3D_AMX=off");
    let (stdout, stderr) = (
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr),
    );
    eprintln!("--- P3D_AMX=off ---\n{stderr}{stdout}--- end P3D_AMX=off ---");
    assert!(out.status.success(), "the golden tests failed with P3D_AMX=off");
    assert!(
        stderr.contains("AMX off (P3D_AMX=off)"),
        "the child did not run the float32 path"
    );
    assert!(
        stdout.contains("test golden_odd_folded_batchnorm ... ok"),
        "the child did not run the golden cases"
    );
}

#[test]
fn output_size_matches_the_official_model() {
    assert_eq!(P3Depth::output_size(120, 160), (120, 160));
    assert_eq!(P3Depth::output_size(106, 140), (108, 140));
    assert_eq!(P3Depth::output_size(480, 640), (480, 640));
    assert_eq!(P3Depth::output_size(352, 1216), (352, 1216));
}
