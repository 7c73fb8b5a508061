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
        let o = devkit(&gt, &pred, &["--json", "-", "--per-image", csv.to_str().unwrap()]);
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

fn copy_dir(from: &std::path::Path, to: &std::path::Path, rename: impl Fn(&str) -> String) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap() {
        let name = e.unwrap().file_name().into_string().unwrap();
        std::fs::copy(from.join(&name), to.join(rename(&name))).unwrap();
    }
}

fn devkit(gt: &std::path::Path, pred: &std::path::Path, extra: &[&str]) -> std::process::Output {
    let mut args = vec![
        "eval",
        "--dataset",
        "kitti",
        "--protocol",
        "kitti-devkit",
        "--gt",
        gt.to_str().unwrap(),
        "--pred",
        pred.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    run(&args)
}

/// val_selection_cropped's names: `<drive>_groundtruth_depth_<frame>_image_0X.png` with a
/// prediction named like the RGB, `<drive>_image_<frame>_image_0X.png`. The last digits
/// are the camera: pairing by them alone would find two files per key.
#[test]
fn val_selection_cropped_names_pair_by_frame_and_camera() {
    let root = fixtures().join("kitti_devkit");
    let dir = tempfile::tempdir().unwrap();
    let slot = |name: &str| match name {
        "m3d_0000000005.png" => "0000000001_image_02",
        "v23_02_0000000000.png" => "0000000001_image_03",
        "v23_02_0000000006.png" => "0000000002_image_02",
        _ => "0000000002_image_03",
    };
    let drive = "2011_09_26_drive_0002_sync";
    let (gt, pred) = (dir.path().join("groundtruth_depth"), dir.path().join("image"));
    copy_dir(&root.join("gt"), &gt, |n| {
        format!("{drive}_groundtruth_depth_{}.png", slot(n))
    });
    copy_dir(&root.join("pred_dense"), &pred, |n| {
        format!("{drive}_image_{}.png", slot(n))
    });
    let o = devkit(&gt, &pred, &["--json", "-"]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    assert!(!stderr(&o).contains("warning"), "{}", stderr(&o));
    let got: Value = serde_json::from_str(&stdout(&o)).unwrap();
    assert_eq!(got["images"], 4);
    let want = &expected()["cases"]["dense"]["mean"];
    for m in want.as_object().unwrap().keys() {
        close(
            &format!("renamed dense {m}"),
            got["metrics"][m].as_f64(),
            &want[m],
        );
    }
}

/// The devkit never compares names: where its sorted-index pairing would differ
/// from eval's pairing by name, eval says so and names the first file.
#[test]
fn pairing_by_index_is_checked_against_pairing_by_name() {
    let root = fixtures().join("kitti_devkit");
    let dir = tempfile::tempdir().unwrap();
    let gt = root.join("gt");
    // A missing prediction: the image fails, and the devkit would stop.
    let missing = dir.path().join("missing");
    copy_dir(&root.join("pred_dense"), &missing, |n| n.to_string());
    std::fs::remove_file(missing.join("v23_02_0000000006.png")).unwrap();
    let o = devkit(&gt, &missing, &[]);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("4 ground-truth and 3 prediction PNG files"),
        "{}",
        stderr(&o)
    );
    // An extra prediction: scored by name, with both warnings.
    let extra = dir.path().join("extra");
    copy_dir(&root.join("pred_dense"), &extra, |n| n.to_string());
    std::fs::copy(extra.join("m3d_0000000005.png"), extra.join("zz_0000000099.png")).unwrap();
    let o = devkit(&gt, &extra, &[]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let err = stderr(&o);
    assert!(
        err.contains("zz_0000000099.png") && err.contains("4 ground-truth and 5 prediction"),
        "{err}"
    );
    // As many files, one name off: eval still pairs it by its frame number, but the
    // devkit's pairs shift from the first file on.
    let shifted = dir.path().join("shifted");
    copy_dir(&root.join("pred_dense"), &shifted, |n| {
        n.replace("v23_02_0000000006", "a_0000000006")
    });
    let o = devkit(&gt, &shifted, &[]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let err = stderr(&o);
    assert!(
        err.contains("pairs files by sorted index")
            && err.contains("m3d_0000000005.png")
            && err.contains("a_0000000006.png"),
        "{err}"
    );
}

/// The devkit refuses a prediction of another size; so does the preset (no resize).
#[test]
fn a_prediction_of_another_size_is_refused() {
    let root = fixtures().join("kitti_devkit");
    let dir = tempfile::tempdir().unwrap();
    let pred = dir.path().join("pred");
    std::fs::create_dir_all(&pred).unwrap();
    let full = p3d_tools::DepthMap::new(1242, 375, vec![10.0; 1242 * 375]).unwrap();
    let gt = dir.path().join("gt");
    std::fs::create_dir_all(&gt).unwrap();
    std::fs::copy(root.join("gt/m3d_0000000005.png"), gt.join("m3d_0000000005.png")).unwrap();
    p3d_tools::io::write_depth(
        &pred.join("m3d_0000000005.png"),
        &full,
        p3d_tools::io::DepthScale::png(256.0),
    )
    .unwrap();
    let o = devkit(&gt, &pred, &["--json", "-"]);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    let got: Value = serde_json::from_str(&stdout(&o)).unwrap();
    let reason = got["failed"][0]["reason"].as_str().unwrap();
    assert!(
        reason.contains("size mismatch") && reason.contains("kitti-devkit"),
        "{reason}"
    );
}

/// The preset works with the rest of `eval` and with `compare`: the paper table prints
/// the server's columns, the bootstrap and the comparison use the devkit's metrics.
#[test]
fn tables_bootstrap_and_compare_use_the_devkits_metrics() {
    let root = fixtures().join("kitti_devkit");
    let (gt, dense, holes) = (root.join("gt"), root.join("pred_dense"), root.join("pred_holes"));
    let exp = expected();
    let o = devkit(&gt, &dense, &["--format", "markdown", "--quiet"]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let md = stdout(&o);
    let silog = exp["cases"]["dense"]["mean"]["scale_invariant_log"]
        .as_f64()
        .unwrap()
        * 100.0;
    assert!(
        md.contains("SILog") && md.contains("iRMSE") && md.contains(&format!("{silog:.3}")),
        "{md}"
    );
    let o = devkit(&gt, &dense, &["--bootstrap", "50", "--json", "-", "--quiet"]);
    let j: Value = serde_json::from_str(&stdout(&o)).unwrap();
    let ci = &j["metrics_ci"]["scale_invariant_log"];
    assert!(ci[0].as_f64().unwrap() <= ci[1].as_f64().unwrap(), "{j}");
    let o = run(&[
        "compare",
        "--dataset",
        "kitti",
        "--protocol",
        "kitti-devkit",
        "--gt",
        gt.to_str().unwrap(),
        "--pred",
        dense.to_str().unwrap(),
        "--pred",
        holes.to_str().unwrap(),
        "--json",
        "-",
        "--quiet",
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let c: Value = serde_json::from_str(&stdout(&o)).unwrap();
    assert_eq!(c["images"], 4);
    let a = c["metrics"]["squared_relative"]["a"].as_f64().unwrap();
    let want: f64 = exp["cases"]["dense"]["per_image"]
        .as_object()
        .unwrap()
        .values()
        .map(|w| w["values"]["squared_relative"].as_f64().unwrap())
        .sum::<f64>()
        / 4.0;
    assert!((a - want).abs() <= 1e-6 * want, "{a} vs {want}");
    assert!(
        c["largest_differences"][0].get("scale_invariant_log_a").is_some(),
        "{c}"
    );
}
