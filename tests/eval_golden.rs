//! Golden parity: `p3d-tools eval` reproduces every key of
//! fixtures/eval/expected.json (a copy of shared/golden/eval, computed by the
//! reference code bases) to a relative error of 1e-5 on every metric, with the
//! caps the protocol's defaults choose.
mod common;
use common::*;
use serde_json::Value;

const METRICS: [&str; 9] = [
    "silog", "log10", "abs_rel", "sq_rel", "rmse", "rmse_log", "d1", "d2", "d3",
];
const REL_TOL: f64 = 1e-5;

fn expected() -> serde_json::Map<String, Value> {
    let text = std::fs::read_to_string(fixtures().join("eval/expected.json")).unwrap();
    serde_json::from_str(&text).unwrap()
}

/// The command line for a golden key: the dataset from the key, the
/// prediction folder the golden README names, and no cap or crop flag: the
/// preset's defaults must reproduce the code base's own command. Only the two
/// keys whose split is not the preset's default pass `--split`.
fn args_for(key: &str) -> Vec<String> {
    let (set, protocol) = key.split_once('/').unwrap();
    let root = fixtures().join("eval");
    let mut args = vec!["eval".to_string(), "--quiet".into(), "--json".into(), "-".into()];
    let (dataset, gt, pred) = match set {
        "nyu" | "diode" | "scannet" | "eth3d" => {
            // The NYU frame stands in for the indoor zero-shot sets.
            let pred = if protocol == "marigold-disparity" {
                "nyu/pred_disp"
            } else {
                "nyu/pred"
            };
            (set, "nyu/gt", pred)
        }
        kitti => {
            let pred = if protocol.starts_with("monodepth2") {
                "kitti/pred_full"
            } else {
                "kitti/pred_kb"
            };
            // The table: bts, zoedepth, monodepth2 default to Garg on
            // KITTI; p3depth, p3depth-code and marigold to Eigen.
            let default_split = match protocol {
                "bts" | "zoedepth" | "monodepth2" => "garg",
                "monodepth2-benchmark" => "benchmark",
                _ => "eigen",
            };
            let split = kitti.strip_prefix("kitti-").unwrap();
            if split != default_split {
                args.extend(["--split".into(), split.into()]);
            }
            ("kitti", "kitti/gt", pred)
        }
    };
    args.extend([
        "--dataset".into(),
        dataset.into(),
        "--protocol".into(),
        protocol.into(),
    ]);
    args.extend([
        "--gt".into(),
        root.join(gt).display().to_string(),
        "--pred".into(),
        root.join(pred).display().to_string(),
    ]);
    args
}

fn assert_close(what: &str, got: f64, want: f64) {
    let rel = (got - want).abs() / want.abs().max(1e-12);
    // Printed with --nocapture: how far inside the tolerance each figure is.
    if rel > 1e-7 {
        eprintln!("{what}: relative error {rel:.2e}");
    }
    assert!(
        rel <= REL_TOL,
        "{what}: got {got}, want {want} (relative error {rel:.2e})"
    );
}

#[test]
fn every_golden_key_matches() {
    let expected = expected();
    assert!(
        expected.len() >= 18,
        "the golden file lists every preset x dataset case"
    );
    for (key, want) in &expected {
        let args = args_for(key);
        let argv: Vec<&str> = args.iter().map(String::as_str).collect();
        let got = run_json(&argv, 0);
        assert_eq!(
            got["min_depth"].as_f64(),
            want["min_depth"].as_f64(),
            "{key}: default min depth"
        );
        // expected.json writes an infinite cap as "inf"; the JSON report as null.
        let want_max = match &want["max_depth"] {
            Value::String(s) if s == "inf" => None,
            v => Some(v.as_f64().unwrap_or_else(|| panic!("{key}: max_depth {v}"))),
        };
        assert_eq!(got["max_depth"].as_f64(), want_max, "{key}: default max depth");
        if let Some(cap) = want.get("gt_cap") {
            assert_eq!(got["gt_cap"].as_f64(), cap.as_f64(), "{key}: ground-truth cap");
        }
        assert_eq!(got["images"], 1, "{key}");
        for m in METRICS {
            assert_close(
                &format!("{key} mean {m}"),
                got["metrics"][m].as_f64().unwrap(),
                want["mean"][m].as_f64().unwrap(),
            );
        }
    }
}

#[test]
fn per_image_csv_matches_the_golden_per_image_values() {
    let expected = expected();
    let dir = tempfile::tempdir().unwrap();
    for (key, want) in &expected {
        let csv_path = dir.path().join(format!("{}.csv", key.replace('/', "_")));
        let mut args = args_for(key);
        args.extend(["--per-image".into(), csv_path.display().to_string()]);
        let argv: Vec<&str> = args.iter().map(String::as_str).collect();
        run_json(&argv, 0);
        let mut rdr = csv::Reader::from_path(&csv_path).unwrap();
        let headers = rdr.headers().unwrap().clone();
        let rows: Vec<csv::StringRecord> = rdr.records().map(|r| r.unwrap()).collect();
        let per_image = want["per_image"].as_object().unwrap();
        assert_eq!(rows.len(), per_image.len(), "{key}");
        for row in &rows {
            let id = &row[0];
            let want_img = per_image
                .get(id)
                .unwrap_or_else(|| panic!("{key}: unexpected id {id}"));
            for m in METRICS {
                let col = headers.iter().position(|h| h == m).unwrap();
                assert_close(
                    &format!("{key} {id} {m}"),
                    row[col].parse().unwrap(),
                    want_img[m].as_f64().unwrap(),
                );
            }
        }
    }
}

#[test]
fn protocol_all_equals_the_single_runs() {
    let root = fixtures().join("eval");
    let (gt, pred) = (root.join("nyu/gt"), root.join("nyu/pred"));
    let (gt, pred) = (gt.to_str().unwrap(), pred.to_str().unwrap());
    let all = run_json(
        &[
            "eval",
            "--quiet",
            "--dataset",
            "nyu",
            "--protocol",
            "all",
            "--gt",
            gt,
            "--pred",
            pred,
            "--json",
            "-",
        ],
        0,
    );
    let results = all["results"].as_array().unwrap();
    // NYU: every preset but the two KITTI-only monodepth2 ones.
    assert_eq!(results.len(), 6);
    for r in results {
        let name = r["protocol"].as_str().unwrap();
        let single = run_json(
            &[
                "eval",
                "--quiet",
                "--dataset",
                "nyu",
                "--protocol",
                name,
                "--gt",
                gt,
                "--pred",
                pred,
                "--json",
                "-",
            ],
            0,
        );
        assert_eq!(r["metrics"], single["metrics"], "{name}");
    }
    let expected = expected();
    for key in ["nyu/bts", "nyu/p3depth", "nyu/marigold"] {
        let name = key.split_once('/').unwrap().1;
        let r = results.iter().find(|r| r["protocol"] == name).unwrap();
        assert_close(
            key,
            r["metrics"]["abs_rel"].as_f64().unwrap(),
            expected[key]["mean"]["abs_rel"].as_f64().unwrap(),
        );
    }
}

/// Every preset x dataset cell of the table, through the CLI with no
/// cap or crop flag: the defaults the JSON reports (crop, valid ground-truth
/// range, cap, ground-truth window), on the NYU frame (standing in for the
/// indoor sets) or the KITTI frame. Cells without a configuration are refused.
#[test]
fn every_cell_of_the_preset_matrix_has_its_code_bases_defaults() {
    let inf = f64::INFINITY;
    // (preset, dataset, crop, gt_min, cap, gt_cap, window)
    let cells: &[(&str, &str, &str, f64, f64, f64, &str)] = &[
        ("bts", "nyu", "eigen-nyu", 1e-3, 10.0, 10.0, "full"),
        ("bts", "kitti", "garg", 1e-3, 80.0, 80.0, "kb-paste"),
        ("zoedepth", "nyu", "eigen-nyu", 1e-3, 10.0, 10.0, "full"),
        ("zoedepth", "kitti", "garg", 1e-3, 80.0, 80.0, "cut-kb"),
        ("zoedepth", "sunrgbd", "eigen-nyu", 0.0, 8.0, 8.0, "full"),
        ("zoedepth", "diode", "eigen-nyu", 1e-3, 10.0, 10.0, "full"),
        ("monodepth2", "kitti", "garg", 1e-3, 80.0, 80.0, "full"),
        ("monodepth2-benchmark", "kitti", "none", 0.0, 80.0, inf, "full"),
        ("p3depth-code", "nyu", "none", 1e-3, 10.0, 10.0, "cut-eigen-nyu"),
        ("p3depth-code", "kitti", "eigen-kitti", 1e-3, 80.0, 80.0, "cut-kb"),
        ("p3depth", "nyu", "eigen-nyu", 1e-3, 10.0, 10.0, "full"),
        ("p3depth", "kitti", "eigen-kitti", 1e-3, 80.0, 80.0, "kb-paste"),
        ("p3depth", "scannet", "none", 1e-3, 10.0, 10.0, "full"),
        ("p3depth", "sunrgbd", "none", 1e-3, 10.0, 10.0, "full"),
        ("p3depth", "diode", "none", 1e-3, 10.0, 10.0, "full"),
        ("p3depth", "eth3d", "none", 1e-3, 10.0, 10.0, "full"),
        ("marigold", "nyu", "eigen-nyu", 1e-3, 10.0, 10.0, "full"),
        ("marigold", "kitti", "eigen-kitti", 1e-5, 80.0, 80.0, "cut-kb"),
        ("marigold", "scannet", "none", 1e-3, 10.0, 10.0, "full"),
        // Marigold on DIODE: the mask alone is the valid set (gt > 0); 0.6..350 clips.
        ("marigold", "diode", "none", 0.0, 350.0, inf, "full"),
        ("marigold", "eth3d", "none", 1e-5, inf, inf, "full"),
        ("marigold-disparity", "nyu", "eigen-nyu", 1e-3, 10.0, 10.0, "full"),
        (
            "marigold-disparity",
            "kitti",
            "eigen-kitti",
            1e-5,
            80.0,
            80.0,
            "cut-kb",
        ),
        ("marigold-disparity", "scannet", "none", 1e-3, 10.0, 10.0, "full"),
        ("marigold-disparity", "diode", "none", 0.0, 350.0, inf, "full"),
        ("marigold-disparity", "eth3d", "none", 1e-5, inf, inf, "full"),
    ];
    let root = fixtures().join("eval");
    let files = |dataset: &str| {
        if dataset == "kitti" {
            (root.join("kitti/gt"), root.join("kitti/pred_kb"))
        } else {
            (root.join("nyu/gt"), root.join("nyu/pred"))
        }
    };
    let json_num = |v: f64| {
        if v.is_finite() {
            serde_json::json!(v)
        } else {
            Value::Null
        }
    };
    for &(preset, dataset, crop, gt_min, cap, gt_cap, window) in cells {
        let (gt, pred) = files(dataset);
        let args = [
            "eval",
            "--quiet",
            "--json",
            "-",
            "--dataset",
            dataset,
            "--protocol",
            preset,
            "--gt",
            gt.to_str().unwrap(),
            "--pred",
            pred.to_str().unwrap(),
        ];
        let o = run(&args);
        assert!(
            matches!(o.status.code(), Some(0 | 1)),
            "{preset}/{dataset}: {}",
            stderr(&o)
        );
        let j: Value = serde_json::from_slice(&o.stdout).unwrap();
        let what = format!("{preset}/{dataset}");
        assert_eq!(j["crop"], crop, "{what}");
        assert_eq!(j["min_depth"], json_num(gt_min), "{what}");
        assert_eq!(j["max_depth"], json_num(cap), "{what}");
        assert_eq!(j["gt_cap"], json_num(gt_cap), "{what}");
        assert_eq!(j["gt_window"], window, "{what}");
    }
    // The rest of the matrix has no configuration: refused, naming the flags.
    for preset in [
        "bts",
        "zoedepth",
        "monodepth2",
        "monodepth2-benchmark",
        "p3depth-code",
        "marigold",
        "marigold-disparity",
    ] {
        for dataset in ["nyu", "kitti", "scannet", "sunrgbd", "diode", "eth3d"] {
            if cells.iter().any(|c| c.0 == preset && c.1 == dataset) {
                continue;
            }
            let (gt, pred) = files(dataset);
            let o = run(&[
                "eval",
                "--dataset",
                dataset,
                "--protocol",
                preset,
                "--gt",
                gt.to_str().unwrap(),
                "--pred",
                pred.to_str().unwrap(),
            ]);
            assert_eq!(o.status.code(), Some(2), "{preset}/{dataset} has no config");
            assert!(
                stderr(&o).contains("--crop, --min-depth"),
                "{preset}/{dataset}: {}",
                stderr(&o)
            );
        }
    }
}
