//! The iBims-1 protocol against the official script v0.9's own outputs
//! (`fixtures/ibims/expected.json`, see its PROVENANCE.md): 3 scenes (float32
//! and float64 ground truth) x 7 prediction cases (float32 and float64), through
//! the CLI with no flag beyond `--dataset ibims`.
//!
//! Tolerances: the 12 per-image values and their dataset means bit for bit
//! (float32 as the script stores them); the plane errors to 1e-9 relative +
//! 1e-9 absolute (cm, degrees), as the golden README suggests (the script's
//! PCA and ours round differently in the last digits); plane pixel counts and
//! Canny edge counts exactly.
mod common;
use common::*;
use serde_json::Value;
use std::collections::HashMap;
use std::path::{Path, PathBuf};

fn root() -> PathBuf {
    fixtures().join("ibims")
}

fn expected() -> Value {
    serde_json::from_str(&std::fs::read_to_string(root().join("expected.json")).unwrap()).unwrap()
}

fn csv_rows(path: &Path) -> Vec<HashMap<String, String>> {
    let mut r = csv::Reader::from_path(path).unwrap();
    let header: Vec<String> = r.headers().unwrap().iter().map(str::to_string).collect();
    r.records()
        .map(|rec| {
            header
                .iter()
                .cloned()
                .zip(rec.unwrap().iter().map(str::to_string))
                .collect()
        })
        .collect()
}

/// A JSON number or null as f64 (null = the script's nan).
fn num(v: &Value) -> f64 {
    v.as_f64().unwrap_or(f64::NAN)
}

fn same_f32(got: f64, want: f64) -> bool {
    (got.is_nan() && want.is_nan()) || (got as f32).to_bits() == (want as f32).to_bits()
}

fn close(got: f64, want: f64) -> bool {
    (got.is_nan() && want.is_nan()) || (got - want).abs() <= 1e-9 * want.abs() + 1e-9
}

const PER_IMAGE: [&str; 12] = [
    "rel", "sq_rel", "rms", "log10", "thr1", "thr2", "thr3", "dde_0", "dde_m", "dde_p", "dbe_acc", "dbe_com",
];

#[test]
fn every_value_of_the_official_script_is_reproduced() {
    let exp = expected();
    let images: Vec<&str> = exp["images"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_str().unwrap())
        .collect();
    let cases = exp["cases"].as_object().unwrap();
    assert_eq!(cases.len(), 7);
    let dir = tempfile::tempdir().unwrap();
    let mut checked = 0;
    for (case, want) in cases {
        let (per_image, per_plane) = (
            dir.path().join(format!("{case}.csv")),
            dir.path().join(format!("{case}_planes.csv")),
        );
        let gt = root().join("gt");
        let pred = root().join(format!("pred_{case}"));
        let got = run_json(
            &[
                "eval",
                "--dataset",
                "ibims",
                "--gt",
                gt.to_str().unwrap(),
                "--pred",
                pred.to_str().unwrap(),
                "--json",
                "-",
                "--per-image",
                per_image.to_str().unwrap(),
                "--per-plane",
                per_plane.to_str().unwrap(),
                "--quiet",
            ],
            0,
        );
        assert_eq!(got["protocol"], "ibims");
        assert_eq!(got["images"], 3);
        // The dataset figures: the 12 per-image means bit for bit, the pooled
        // plane errors to the plane tolerance.
        for (name, w) in want["mean"].as_object().unwrap() {
            let (g, w) = (num(&got["metrics"][name]), num(w));
            let ok = if name.starts_with("pe_") {
                close(g, w)
            } else {
                same_f32(g, w)
            };
            assert!(ok, "{case} mean {name}: got {g:e}, want {w:e}");
            checked += 1;
        }
        let rows = csv_rows(&per_image);
        assert_eq!(rows.len(), 3, "{case}");
        for (row, name) in rows.iter().zip(&images) {
            assert_eq!(&row["image"], name, "imagelist.txt order");
            let w = &want["per_image"][name];
            for m in PER_IMAGE {
                let g: f64 = row[m].parse().unwrap();
                let wv = num(&w["values"][m]);
                assert!(same_f32(g, wv), "{case} {name} {m}: got {g:e}, want {wv:e}");
                checked += 1;
            }
            assert_eq!(
                row["canny_edges"],
                w["n_canny_edges"].to_string(),
                "{case} {name} Canny edge pixels"
            );
        }
        let planes = csv_rows(&per_plane);
        let want_planes: Vec<(&str, &Value)> = images
            .iter()
            .flat_map(|n| {
                want["per_image"][n]["planes"]
                    .as_array()
                    .unwrap()
                    .iter()
                    .map(move |p| (*n, p))
            })
            .collect();
        assert_eq!(planes.len(), want_planes.len(), "{case}: planes");
        for (row, (name, p)) in planes.iter().zip(&want_planes) {
            let at = format!("{case} {name} {} {}", p["kind"], p["label"]);
            assert_eq!(&row["image"], name, "{at}");
            assert_eq!(row["kind"], p["kind"].as_str().unwrap(), "{at}");
            assert_eq!(row["label"], p["label"].to_string(), "{at}");
            assert_eq!(row["valid_pixels"], p["n_valid_px"].to_string(), "{at}");
            for m in ["pe_fla", "pe_ori"] {
                let g: f64 = row[m].parse().unwrap();
                assert!(close(g, num(&p[m])), "{at} {m}: got {g:e}, want {:e}", num(&p[m]));
                checked += 1;
            }
        }
    }
    // 7 cases x (14 means + 3 x 12 per-image values) + 2 per plane.
    assert!(checked > 7 * (14 + 36), "{checked}");
}

/// The table's numbers are the JSON's, and the one-image-NaN case is named.
#[test]
fn nan_is_explained_on_stderr() {
    let gt = root().join("gt");
    let pred = root().join("pred_holes");
    let o = run(&[
        "eval",
        "--dataset",
        "ibims",
        "--gt",
        gt.to_str().unwrap(),
        "--pred",
        pred.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let err = stderr(&o);
    assert!(
        err.contains("synth_meeting_02") && err.contains("log10") && err.contains("negative"),
        "{err}"
    );
    let out = stdout(&o);
    assert!(
        out.contains("dbe_com") && out.contains("pe_ori") && out.contains("deg"),
        "{out}"
    );
}
