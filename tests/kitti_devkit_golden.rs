//! Golden parity with the official KITTI depth-prediction devkit: `eval --dataset
//! kitti --protocol kitti-devkit`, with no other flag, reproduces every mean and
//! per-image value of fixtures/kitti_devkit/expected.json (the devkit's own float32
//! results, a copy of shared/golden/kitti_devkit), NaN where the devkit gives nan.
mod common;
use common::*;
use serde_json::Value;

/// The devkit's results are float32 (printed with `%.9g`, which identifies a
/// float32); the issue allows 1e-6 relative, and every value is in fact the same
/// float32, which is what this test asserts.
const REL_TOL: f64 = 1e-6;

fn expected() -> Value {
    let text = std::fs::read_to_string(fixtures().join("kitti_devkit/expected.json")).unwrap();
    serde_json::from_str(&text).unwrap()
}

fn close(what: &str, got: Option<f64>, want: &Value) {
    match (got, want.as_f64()) {
        (None, None) => {}
        (Some(g), Some(w)) => {
            let rel = (g - w).abs() / w.abs().max(1e-30);
            assert!(
                rel <= REL_TOL,
                "{what}: got {g}, want {w} (relative error {rel:.2e})"
            );
            assert_eq!(g as f32, w as f32, "{what}: not the devkit's float32");
        }
        (g, _) => panic!("{what}: got {g:?}, want {want} (null: the devkit's nan)"),
    }
}

#[test]
fn every_case_matches_the_devkit_per_image_and_mean() {
    let exp = expected();
    let names: Vec<&str> = exp["metrics"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_str().unwrap())
        .collect();
    assert_eq!(names.len(), 9);
    let cases = exp["cases"].as_object().unwrap();
    assert_eq!(cases.len(), 6);
    let root = fixtures().join("kitti_devkit");
    let dir = tempfile::tempdir().unwrap();
    for (case, want) in cases {
        let csv = dir.path().join(format!("{case}.csv"));
        let gt = root.join("gt");
        let pred = root.join(format!("pred_{case}"));
        let o = run(&[
            "eval",
            "--dataset",
            "kitti",
            "--protocol",
            "kitti-devkit",
            "--gt",
            gt.to_str().unwrap(),
            "--pred",
            pred.to_str().unwrap(),
            "--json",
            "-",
            "--per-image",
            csv.to_str().unwrap(),
        ]);
        assert_eq!(o.status.code(), Some(0), "{case}: {}", stderr(&o));
        let got: Value = serde_json::from_str(&stdout(&o)).unwrap();
        assert_eq!(got["images"], 4, "{case}");
        for m in &names {
            close(
                &format!("{case} mean {m}"),
                got["metrics"][m].as_f64(),
                &want["mean"][m],
            );
        }
        // The server's columns are the devkit's values scaled.
        let server = &got["server"];
        close(
            &format!("{case} SILog"),
            server["SILog"].as_f64(),
            &want["mean"]["scale_invariant_log"]
                .as_f64()
                .map_or(Value::Null, |v| (v * 100.0).into()),
        );
        close(
            &format!("{case} iRMSE"),
            server["iRMSE"].as_f64(),
            &(want["mean"]["inverse_rmse"].as_f64().unwrap() * 1000.0).into(),
        );
        // Per image, from the CSV (NaN where the devkit gives nan).
        let text = std::fs::read_to_string(&csv).unwrap();
        let mut lines = text.lines();
        let header: Vec<&str> = lines.next().unwrap().split(',').collect();
        assert_eq!(
            &header[3..],
            &names[..],
            "{case}: the CSV's columns are the devkit's names"
        );
        let per_image = want["per_image"].as_object().unwrap();
        let mut seen = 0;
        for line in lines {
            let cells: Vec<&str> = line.split(',').collect();
            let file = format!("{}.png", cells[0]);
            let w = &per_image[&file];
            assert_eq!(
                cells[2],
                w["n_gt_valid"].to_string(),
                "{case} {file}: valid pixels"
            );
            for (k, m) in names.iter().enumerate() {
                let v: f64 = cells[3 + k].parse().unwrap();
                close(
                    &format!("{case} {file} {m}"),
                    v.is_finite().then_some(v),
                    &w["values"][m],
                );
            }
            seen += 1;
        }
        assert_eq!(seen, per_image.len(), "{case}");
        // A NaN is explained on stderr, naming the image and the reason.
        let any_nan = per_image
            .values()
            .any(|w| w["values"].as_object().unwrap().values().any(Value::is_null));
        let err = stderr(&o);
        assert_eq!(any_nan, err.contains("NaN"), "{case}: {err}");
    }
}
