//! `--depth-bands`: every metric per ground-truth depth band, on the golden
//! NYU frame, against computations written here, for an unscaled preset (bts)
//! and a scaled one (p3depth, per-image median scaling from the whole image),
//! and two band sets, to 1e-6 relative.
mod common;
use common::*;
use p3d_tools::io::{read_depth, write_depth, DepthScale};
use p3d_tools::DepthMap;
use serde_json::Value;
use std::path::PathBuf;

const REL_TOL: f64 = 1e-6;
const NAMES: [&str; 9] = [
    "abs_rel", "sq_rel", "rmse", "rmse_log", "log10", "silog", "d1", "d2", "d3",
];

fn frame() -> (PathBuf, PathBuf) {
    let nyu = fixtures().join("eval/nyu");
    (
        nyu.join("gt/sync_depth_00000.png"),
        nyu.join("pred/rgb_00000.png"),
    )
}

fn eval(gt: &std::path::Path, pred: &std::path::Path, protocol: &str, bands: Option<&str>) -> Value {
    let mut args = vec![
        "eval",
        "--dataset",
        "nyu",
        "--protocol",
        protocol,
        "--gt",
        gt.to_str().unwrap(),
        "--pred",
        pred.to_str().unwrap(),
        "--json",
        "-",
        "-q",
    ];
    if let Some(b) = bands {
        args.extend(["--depth-bands", b]);
    }
    run_json(&args, 0)
}

fn close(got: f64, want: f64, what: &str) {
    let rel = (got - want).abs() / want.abs().max(1e-12);
    assert!(rel <= REL_TOL, "{what}: got {got}, want {want} ({rel:.2e})");
}

/// The nine metrics of (gt, pred) pairs in float64, written out.
fn metrics(pairs: &[(f64, f64)]) -> [f64; 9] {
    let n = pairs.len() as f64;
    let mean = |f: &dyn Fn(f64, f64) -> f64| pairs.iter().map(|&(g, p)| f(g, p)).sum::<f64>() / n;
    let e_mean = mean(&|g, p| p.ln() - g.ln());
    let e2_mean = mean(&|g, p| (p.ln() - g.ln()).powi(2));
    let ratio = |k: i32| mean(&|g, p| ((g / p).max(p / g) < 1.25f64.powi(k)) as u8 as f64);
    [
        mean(&|g, p| (g - p).abs() / g),
        mean(&|g, p| (g - p).powi(2) / g),
        mean(&|g, p| (g - p).powi(2)).sqrt(),
        mean(&|g, p| (g.ln() - p.ln()).powi(2)).sqrt(),
        mean(&|g, p| (p.log10() - g.log10()).abs()),
        100.0 * (e2_mean - e_mean * e_mean).sqrt(),
        ratio(1),
        ratio(2),
        ratio(3),
    ]
}

/// The unscaled preset: a band's figures are the whole-image figures of the
/// same frame with every ground-truth pixel outside the band removed.
#[test]
fn bts_bands_equal_the_frame_with_the_other_depths_removed() {
    let (gt, pred) = frame();
    for bands in ["0,2,4,10", "1,3"] {
        let doc = eval(&gt, &pred, "bts", Some(bands));
        let got = doc["bands"].as_array().unwrap();
        let edges: Vec<f64> = bands.split(',').map(|e| e.parse().unwrap()).collect();
        assert_eq!(got.len(), edges.len() - 1);
        let map = read_depth(&gt, DepthScale::png(1000.0)).unwrap();
        for (band, w) in got.iter().zip(edges.windows(2)) {
            let (a, b) = (w[0] as f32, w[1] as f32);
            let kept: Vec<f32> = map
                .data()
                .iter()
                .map(|&g| if g >= a && g < b { g } else { 0.0 })
                .collect();
            let dir = tempfile::tempdir().unwrap();
            let masked = dir.path().join("sync_depth_00000.png");
            write_depth(
                &masked,
                &DepthMap::new(map.width(), map.height(), kept).unwrap(),
                DepthScale::png(1000.0),
            )
            .unwrap();
            let want = eval(&masked, &pred, "bts", None);
            assert_eq!(band["range"], serde_json::json!([w[0], w[1]]));
            assert_eq!(band["valid_pixels"], want["valid_pixels"], "{bands} {w:?}");
            assert_eq!(band["images"], 1);
            for m in NAMES {
                close(
                    band["metrics"][m].as_f64().unwrap(),
                    want["metrics"][m].as_f64().unwrap(),
                    &format!("bts {w:?} {m}"),
                );
            }
        }
    }
}

/// The scaled preset: the median scale comes from the whole image's valid
/// pixels, then the clip, then each band's metrics on its own pixels.
#[test]
fn p3depth_bands_are_scaled_by_the_whole_image() {
    let (gt_path, pred_path) = frame();
    let gt = read_depth(&gt_path, DepthScale::png(1000.0)).unwrap();
    let pred = read_depth(&pred_path, DepthScale::png(1000.0)).unwrap();
    for bands in ["0,2,4,10", "1,3"] {
        let doc = eval(&gt_path, &pred_path, "p3depth", Some(bands));
        assert_eq!(doc["crop"], "eigen-nyu");
        let (gt_min, gt_max) = (
            doc["min_depth"].as_f64().unwrap() as f32,
            doc["gt_cap"].as_f64().unwrap() as f32,
        );
        let (lo, hi) = (
            doc["pred_clip"][0].as_f64().unwrap(),
            doc["pred_clip"][1].as_f64().unwrap(),
        );
        // The Eigen crop of 480x640: rows 45..471, columns 41..601.
        let mut valid: Vec<(f32, f32)> = Vec::new();
        for r in 45..471 {
            for c in 41..601 {
                let (g, p) = (gt.row(r)[c], pred.row(r)[c]);
                if g > gt_min && g < gt_max {
                    valid.push((g, p));
                }
            }
        }
        let median = |mut v: Vec<f64>| {
            v.sort_by(f64::total_cmp);
            let n = v.len();
            if n % 2 == 1 {
                v[n / 2]
            } else {
                (v[n / 2 - 1] + v[n / 2]) / 2.0
            }
        };
        let scale = median(valid.iter().map(|v| v.0 as f64).collect())
            / median(valid.iter().map(|v| v.1 as f64).collect());
        let edges: Vec<f64> = bands.split(',').map(|e| e.parse().unwrap()).collect();
        for (band, w) in doc["bands"].as_array().unwrap().iter().zip(edges.windows(2)) {
            let pairs: Vec<(f64, f64)> = valid
                .iter()
                .filter(|(g, _)| *g >= w[0] as f32 && *g < w[1] as f32)
                .map(|&(g, p)| (g as f64, (p as f64 * scale).clamp(lo, hi)))
                .collect();
            assert_eq!(band["valid_pixels"], pairs.len(), "{w:?}");
            if pairs.is_empty() {
                assert_eq!(band["images"], 0);
                assert!(band["metrics"].is_null());
                continue;
            }
            let want = metrics(&pairs);
            for (m, w_m) in NAMES.iter().zip(want) {
                close(
                    band["metrics"][m].as_f64().unwrap(),
                    w_m,
                    &format!("p3depth {w:?} {m}"),
                );
            }
        }
        // The whole image is unchanged by asking for bands.
        let plain = eval(&gt_path, &pred_path, "p3depth", None);
        assert_eq!(plain["metrics"], doc["metrics"]);
        assert!(plain.get("bands").is_none());
    }
}

#[test]
fn bands_reach_the_table_csv_paper_table_bootstrap_and_compare() {
    let (gt, pred) = frame();
    let (gt, pred) = (gt.to_str().unwrap(), pred.to_str().unwrap());
    let dir = tempfile::tempdir().unwrap();
    let csv = dir.path().join("images.csv");
    let o = run(&[
        "eval",
        "--dataset",
        "nyu",
        "--gt",
        gt,
        "--pred",
        pred,
        "--depth-bands",
        "0,3,10",
        "--per-image",
        csv.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let table = stdout(&o);
    assert!(
        table.contains("gt in [0, 3) m") && table.contains("gt in [3, 10) m"),
        "{table}"
    );
    let text = std::fs::read_to_string(&csv).unwrap();
    let header = text.lines().next().unwrap();
    assert!(
        header.contains("abs_rel@0-3") && header.contains("valid_pixels@3-10") && header.contains("d3@3-10"),
        "{header}"
    );
    let md = stdout(&run(&[
        "eval",
        "--dataset",
        "nyu",
        "--gt",
        gt,
        "--pred",
        pred,
        "--depth-bands",
        "0,3,10",
        "--format",
        "markdown",
    ]));
    assert!(
        md.contains("p3depth [0, 3) m") && md.contains("p3depth [3, 10) m"),
        "{md}"
    );
    let doc = run_json(
        &[
            "eval",
            "--dataset",
            "nyu",
            "--gt",
            gt,
            "--pred",
            pred,
            "--depth-bands",
            "0,3,10",
            "--bootstrap",
            "50",
            "--json",
            "-",
            "-q",
        ],
        0,
    );
    assert_eq!(doc["bands"][0]["metrics_ci"].as_object().unwrap().len(), 9);
    let cmp = run_json(
        &[
            "compare",
            "--dataset",
            "nyu",
            "--gt",
            gt,
            "--pred",
            pred,
            "--pred",
            pred,
            "--depth-bands",
            "0,3,10",
            "--json",
            "-",
            "-q",
        ],
        0,
    );
    let bands = cmp["bands"].as_array().unwrap();
    assert_eq!(bands.len(), 2);
    assert_eq!(bands[0]["metrics"]["abs_rel"]["diff"], 0.0);
    assert_eq!(
        bands[0]["metrics"]["abs_rel"]["a"],
        doc["bands"][0]["metrics"]["abs_rel"]
    );
    for (bad, needle) in [
        ("5", "two edges"),
        ("0,5,5", "increase"),
        ("0,x", "not a number"),
        ("-1,2", "negative"),
    ] {
        let o = run(&[
            "eval",
            "--dataset",
            "nyu",
            "--gt",
            gt,
            "--pred",
            pred,
            "--depth-bands",
            bad,
        ]);
        assert_eq!(o.status.code(), Some(2), "{bad}");
        assert!(stderr(&o).contains(needle), "{bad}: {}", stderr(&o));
    }
    let o = run(&[
        "eval",
        "--dataset",
        "kitti",
        "--protocol",
        "kitti-devkit",
        "--gt",
        gt,
        "--pred",
        pred,
        "--depth-bands",
        "0,20",
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("kitti-devkit"), "{}", stderr(&o));
}
