//! `eval --dataset ibims` on the v0.9 script's quirks and on bad files, with
//! scenes derived from `fixtures/ibims` (the golden scenes, a field changed).
mod common;
use common::*;
use p3d_tools::eval::ibims::{boundary_errors, scene::Scene};
use p3d_tools::io::mat::{read_mat, write_mat, MatData, MatValue, Matrix, WriteValue};
use serde_json::Value;
use std::path::{Path, PathBuf};

fn golden() -> PathBuf {
    fixtures().join("ibims")
}

fn gt_file(name: &str) -> PathBuf {
    golden().join("gt").join(format!("{name}.mat"))
}

fn pred_file(case: &str, name: &str) -> PathBuf {
    golden()
        .join(format!("pred_{case}"))
        .join(format!("{name}_results.mat"))
}

/// The fields of a ground-truth file's `data` struct, in order.
fn fields(name: &str) -> Vec<(String, Matrix)> {
    let mat = read_mat(&gt_file(name)).unwrap();
    let MatValue::Struct(s) = mat.var("data").unwrap() else {
        panic!("data is a struct")
    };
    s.fields
        .iter()
        .zip(&s.elements[0])
        .map(|(f, v)| match v {
            MatValue::Matrix(m) => (f.clone(), m.clone()),
            other => panic!("{f}: {other:?}"),
        })
        .collect()
}

fn write_gt(path: &Path, fields: &[(String, Matrix)]) {
    let refs: Vec<(&str, &Matrix)> = fields.iter().map(|(f, m)| (f.as_str(), m)).collect();
    write_mat(path, &[("data", WriteValue::Struct(refs))], true).unwrap();
}

fn write_pred(path: &Path, m: &Matrix) {
    write_mat(path, &[("pred_depths", WriteValue::Matrix(m))], true).unwrap();
}

/// A dataset folder: `imagelist.txt` and the given (name, fields) scenes.
fn dataset(dir: &Path, scenes: &[(&str, Vec<(String, Matrix)>)]) -> PathBuf {
    let gt = dir.join("gt");
    std::fs::create_dir_all(&gt).unwrap();
    let list: String = scenes.iter().map(|(n, _)| format!("{n}\n")).collect();
    std::fs::write(gt.join("imagelist.txt"), list).unwrap();
    for (name, f) in scenes {
        write_gt(&gt.join(format!("{name}.mat")), f);
    }
    gt
}

/// A prediction folder with the golden `case` predictions of `names`.
fn preds(dir: &Path, case: &str, names: &[&str]) -> PathBuf {
    let out = dir.join(format!("pred_{case}"));
    std::fs::create_dir_all(&out).unwrap();
    for n in names {
        std::fs::copy(pred_file(case, n), out.join(format!("{n}_results.mat"))).unwrap();
    }
    out
}

/// `eval --dataset ibims --gt GT --pred PRED` and the `extra` flags.
fn ibims_args<'a>(gt: &'a str, pred: &'a str, extra: &[&'a str]) -> Vec<&'a str> {
    let mut args = vec!["eval", "--dataset", "ibims", "--gt", gt, "--pred", pred];
    args.extend(extra);
    args
}

fn ibims_eval(gt: &str, pred: &str, extra: &[&str]) -> std::process::Output {
    run(&ibims_args(gt, pred, extra))
}

fn eval_json(gt: &Path, pred: &Path, code: i32) -> Value {
    let (gt, pred) = (gt.to_str().unwrap(), pred.to_str().unwrap());
    run_json(&ibims_args(gt, pred, &["--json", "-", "-q"]), code)
}

fn set(fields: &mut [(String, Matrix)], name: &str, m: Matrix) {
    let slot = fields
        .iter_mut()
        .find(|(f, _)| f == name)
        .unwrap_or_else(|| panic!("no field {name}"));
    slot.1 = m;
}

fn field<'a>(fields: &'a [(String, Matrix)], name: &str) -> &'a Matrix {
    &fields.iter().find(|(f, _)| f == name).unwrap().1
}

#[test]
fn an_image_without_ground_truth_edges_has_nan_boundary_errors_left_out_of_the_mean() {
    let dir = tempfile::tempdir().unwrap();
    let mut office = fields("synth_office_01");
    let zeros = Matrix::new(vec![480, 640], MatData::U8(vec![0; 480 * 640])).unwrap();
    set(&mut office, "edges", zeros);
    let gt = dataset(
        dir.path(),
        &[
            ("synth_office_01", office),
            ("synth_meeting_02", fields("synth_meeting_02")),
        ],
    );
    let pred = preds(dir.path(), "noisy", &["synth_office_01", "synth_meeting_02"]);
    let csv = dir.path().join("images.csv");
    let o = ibims_eval(
        gt.to_str().unwrap(),
        pred.to_str().unwrap(),
        &["--json", "-", "--per-image", csv.to_str().unwrap()],
    );
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("synth_office_01: dbe_acc and dbe_com are NaN"),
        "{}",
        stderr(&o)
    );
    let doc: Value = serde_json::from_slice(&o.stdout).unwrap();
    let text = std::fs::read_to_string(&csv).unwrap();
    let rows: Vec<&str> = text.lines().collect();
    assert!(
        rows[1].starts_with("synth_office_01") && rows[1].ends_with("nan,nan"),
        "{text}"
    );
    // The mean is the other image's value (nanmean skips the nan).
    let header: Vec<&str> = rows[0].split(',').collect();
    let meeting: Vec<&str> = rows[2].split(',').collect();
    for m in ["dbe_acc", "dbe_com"] {
        let k = header.iter().position(|h| *h == m).unwrap();
        let own: f32 = meeting[k].parse().unwrap();
        assert_eq!(doc["metrics"][m].as_f64().unwrap() as f32, own, "{m}");
    }
}

#[test]
fn a_constant_prediction_finds_no_edge_and_scores_the_radius() {
    let g = golden();
    let doc = eval_json(&g.join("gt"), &g.join("pred_constant"), 0);
    assert_eq!(doc["metrics"]["dbe_acc"], 10.0);
    assert_eq!(doc["metrics"]["dbe_com"], 10.0);
    // Exact planes: the flatness error is rounding noise.
    assert!(doc["metrics"]["pe_fla"].as_f64().unwrap() < 1e-9);
}

#[test]
fn planes_under_the_five_percent_rule_are_nan_and_skipped() {
    let g = golden();
    let dir = tempfile::tempdir().unwrap();
    let planes = dir.path().join("planes.csv");
    let o = ibims_eval(
        g.join("gt").to_str().unwrap(),
        g.join("pred_near_perfect").to_str().unwrap(),
        &["--per-plane", planes.to_str().unwrap(), "--json", "-"],
    );
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("1 plane(s) have fewer valid pixels")
            && stderr(&o).contains("synth_meeting_02 wall 3"),
        "{}",
        stderr(&o)
    );
    let doc: Value = serde_json::from_slice(&o.stdout).unwrap();
    let text = std::fs::read_to_string(&planes).unwrap();
    let small: Vec<&str> = text.lines().filter(|l| l.ends_with("nan,nan")).collect();
    assert_eq!(small.len(), 1, "{text}");
    let cells: Vec<&str> = small[0].split(',').collect();
    assert_eq!(&cells[..3], ["synth_meeting_02", "wall", "3"]);
    assert!(cells[3].parse::<usize>().unwrap() < 15360);
    assert_eq!(doc["planes"], 12);
    assert_eq!(doc["planes_scored"], 11);
    // The pooled mean: the 11 other planes' plain mean.
    let fla: Vec<f64> = text
        .lines()
        .skip(1)
        .filter_map(|l| l.split(',').nth(4)?.parse().ok())
        .filter(|v: &f64| !v.is_nan())
        .collect();
    let mean = fla.iter().sum::<f64>() / fla.len() as f64;
    assert!((doc["metrics"]["pe_fla"].as_f64().unwrap() - mean).abs() < 1e-12 * mean);
}

#[test]
fn a_negative_prediction_makes_that_images_log10_nan_and_the_mean_skips_it() {
    let g = golden();
    let dir = tempfile::tempdir().unwrap();
    let csv = dir.path().join("images.csv");
    let o = ibims_eval(
        g.join("gt").to_str().unwrap(),
        g.join("pred_holes").to_str().unwrap(),
        &["--per-image", csv.to_str().unwrap(), "--json", "-", "-q"],
    );
    assert_eq!(o.status.code(), Some(0));
    let doc: Value = serde_json::from_slice(&o.stdout).unwrap();
    let text = std::fs::read_to_string(&csv).unwrap();
    let header: Vec<&str> = text.lines().next().unwrap().split(',').collect();
    let k = header.iter().position(|h| *h == "log10").unwrap();
    let logs: Vec<String> = text
        .lines()
        .skip(1)
        .map(|l| l.split(',').nth(k).unwrap().to_string())
        .collect();
    assert_eq!(logs[1], "nan", "synth_meeting_02 holds -0.5 m predictions");
    let (a, b): (f32, f32) = (logs[0].parse().unwrap(), logs[2].parse().unwrap());
    // np.nanmean in float32: the float32 sum over the images, divided by 2.
    assert_eq!(
        doc["metrics"]["log10"].as_f64().unwrap() as f32,
        (((a + 0.0) + b) as f64 / 2.0) as f32
    );
}

/// A NaN hole poisons the smoothing within 6 px and the gradient within 7:
/// no predicted edge lies within 7 px (Chebyshev) of a hole, so a hole on a
/// boundary costs completeness.
#[test]
fn nan_holes_suppress_edges_nearby() {
    let scene = Scene::read(&gt_file("synth_office_01")).unwrap();
    let (h, w) = (scene.height, scene.width);
    let mut pred: Vec<f32> = scene.depth.to_f32();
    // The ground truth has holes of its own: fill them so only ours count.
    for v in pred.iter_mut().filter(|v| **v == 0.0) {
        *v = 2.0;
    }
    let (_, com_whole, edges_whole) = boundary_errors(&scene.edges, &pred, h, w);
    // A 30x30 hole centred on the first GT edge pixel.
    let first = scene.edges.iter().position(|&e| e).unwrap();
    let (r0, c0) = (first / w, first % w);
    let rows = r0.saturating_sub(15)..(r0 + 15).min(h);
    let cols = c0.saturating_sub(15)..(c0 + 15).min(w);
    for r in rows.clone() {
        for c in cols.clone() {
            pred[r * w + c] = f32::NAN;
        }
    }
    let (_, com_hole, edges_hole) = boundary_errors(&scene.edges, &pred, h, w);
    let (edges_whole, edges_hole) = (edges_whole.unwrap(), edges_hole.unwrap());
    for r in 0..h {
        for c in 0..w {
            let near = (rows.start.saturating_sub(7)..rows.end + 7).contains(&r)
                && (cols.start.saturating_sub(7)..cols.end + 7).contains(&c);
            assert!(
                !(near && edges_hole[r * w + c]),
                "edge at ({r}, {c}) next to the hole"
            );
        }
    }
    let count = |e: &[bool]| e.iter().filter(|&&x| x).count();
    assert!(count(&edges_hole) < count(&edges_whole));
    assert!(com_hole > com_whole, "{com_hole} vs {com_whole}");
}

#[test]
fn a_float32_npy_prediction_scores_as_its_mat() {
    let g = golden();
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("npy");
    std::fs::create_dir_all(&out).unwrap();
    for name in ["synth_office_01", "synth_meeting_02", "synth_storage_03"] {
        let m = read_mat(&pred_file("noisy", name)).unwrap();
        let v = m.matrix("pred_depths").unwrap().to_f32().unwrap();
        let map = p3d_tools::DepthMap::new(640, 480, v).unwrap();
        let path = out.join(format!("{name}.npy"));
        p3d_tools::io::write_depth(&path, &map, p3d_tools::io::DepthScale::png(1000.0)).unwrap();
    }
    let a = eval_json(&g.join("gt"), &g.join("pred_noisy"), 0);
    let b = eval_json(&g.join("gt"), &out, 0);
    assert_eq!(a["metrics"], b["metrics"]);
}

/// Every way a ground-truth file can be unusable: the image is listed with
/// the file and the field, the others are scored (exit 1).
#[test]
fn bad_ground_truth_files_are_listed_by_file_and_field() {
    type Damage = Box<dyn Fn(&mut Vec<(String, Matrix)>)>;
    let cases: Vec<(&str, Damage, &str)> = vec![
        (
            "missing field",
            Box::new(|f| f.retain(|(n, _)| n != "edges")),
            "edges",
        ),
        (
            "wrong size",
            Box::new(|f| {
                set(
                    f,
                    "mask_invalid",
                    Matrix::new(vec![479, 640], MatData::U8(vec![1; 479 * 640])).unwrap(),
                )
            }),
            "mask_invalid",
        ),
        (
            "0/255 edges",
            Box::new(|f| {
                let e: Vec<u8> = field(f, "edges")
                    .to_f64()
                    .iter()
                    .map(|&v| if v > 0.0 { 255 } else { 0 })
                    .collect();
                set(f, "edges", Matrix::new(vec![480, 640], MatData::U8(e)).unwrap())
            }),
            "0 and 1",
        ),
        (
            "integer depth",
            Box::new(|f| {
                set(
                    f,
                    "depth",
                    Matrix::new(vec![480, 640], MatData::U16(vec![1000; 480 * 640])).unwrap(),
                )
            }),
            "depth",
        ),
        (
            "short plane table",
            Box::new(|f| {
                set(
                    f,
                    "mask_floor_paras",
                    Matrix::new(vec![1, 4], MatData::F64(vec![0.0; 4])).unwrap(),
                )
            }),
            "mask_floor_paras",
        ),
    ];
    for (what, damage, needle) in cases {
        let dir = tempfile::tempdir().unwrap();
        let mut broken = fields("synth_office_01");
        damage(&mut broken);
        let gt = dataset(
            dir.path(),
            &[
                ("synth_office_01", broken),
                ("synth_meeting_02", fields("synth_meeting_02")),
            ],
        );
        let pred = preds(dir.path(), "noisy", &["synth_office_01", "synth_meeting_02"]);
        let doc = eval_json(&gt, &pred, 1);
        assert_eq!(doc["images"], 1, "{what}");
        let failed = doc["failed"].as_array().unwrap();
        assert_eq!(failed.len(), 1, "{what}: {failed:?}");
        let reason = failed[0]["reason"].as_str().unwrap();
        assert!(
            reason.contains("synth_office_01.mat") && reason.contains(needle),
            "{what}: {reason}"
        );
    }
}

#[test]
fn bad_predictions_are_listed_with_the_reason() {
    let dir = tempfile::tempdir().unwrap();
    let gt = dataset(
        dir.path(),
        &[
            ("synth_office_01", fields("synth_office_01")),
            ("synth_meeting_02", fields("synth_meeting_02")),
        ],
    );
    let pred = preds(dir.path(), "noisy", &["synth_meeting_02"]);
    // No prediction at all for office_01.
    let doc = eval_json(&gt, &pred, 1);
    assert!(
        doc["failed"][0]["reason"]
            .as_str()
            .unwrap()
            .contains("no prediction"),
        "{doc}"
    );
    // A prediction of the wrong size.
    let small = Matrix::new(vec![240, 320], MatData::F32(vec![2.0; 240 * 320])).unwrap();
    write_pred(&pred.join("synth_office_01_results.mat"), &small);
    let doc = eval_json(&gt, &pred, 1);
    assert!(
        doc["failed"][0]["reason"]
            .as_str()
            .unwrap()
            .contains("size mismatch"),
        "{doc}"
    );
    // A .mat without pred_depths.
    let m = Matrix::new(vec![480, 640], MatData::F32(vec![2.0; 480 * 640])).unwrap();
    write_mat(
        &pred.join("synth_office_01_results.mat"),
        &[("depth", WriteValue::Matrix(&m))],
        false,
    )
    .unwrap();
    let doc = eval_json(&gt, &pred, 1);
    let reason = doc["failed"][0]["reason"].as_str().unwrap();
    assert!(
        reason.contains("pred_depths") && reason.contains("synth_office_01_results.mat"),
        "{reason}"
    );
    // Nothing scorable at all: exit 2.
    std::fs::write(pred.join("synth_meeting_02_results.mat"), b"not a mat file").unwrap();
    let o = ibims_eval(gt.to_str().unwrap(), pred.to_str().unwrap(), &[]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("synth_meeting_02_results.mat"),
        "{}",
        stderr(&o)
    );
}

#[test]
fn the_presets_flags_and_other_protocols_are_refused() {
    let g = golden();
    let (gt, pred) = (g.join("gt"), g.join("pred_noisy"));
    let (gt, pred) = (gt.to_str().unwrap(), pred.to_str().unwrap());
    for (extra, needle) in [
        (&["--crop", "eigen-nyu"][..], "--crop"),
        (&["--max-depth", "10"][..], "--max-depth"),
        (&["--protocol", "bts"][..], "adapt ibims"),
    ] {
        let mut args = vec!["eval", "--dataset", "ibims", "--gt", gt, "--pred", pred];
        args.extend_from_slice(extra);
        let o = run(&args);
        assert_eq!(o.status.code(), Some(2), "{extra:?}");
        assert!(stderr(&o).contains(needle), "{extra:?}: {}", stderr(&o));
    }
    let o = run(&[
        "eval",
        "--dataset",
        "nyu",
        "--protocol",
        "ibims",
        "--gt",
        gt,
        "--pred",
        pred,
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("--dataset ibims"), "{}", stderr(&o));
    let o = run(&[
        "eval",
        "--dataset",
        "nyu",
        "--gt",
        gt,
        "--pred",
        pred,
        "--per-plane",
        "x.csv",
    ]);
    assert_eq!(o.status.code(), Some(2));
}

#[test]
fn bootstrap_sets_and_paper_tables() {
    let g = golden();
    let gt = g.join("gt");
    let (a, b) = (g.join("pred_near_perfect"), g.join("pred_blurred"));
    let args = |extra: &[&str]| {
        let mut v: Vec<String> = [
            "eval",
            "--dataset",
            "ibims",
            "--gt",
            gt.to_str().unwrap(),
            "--pred",
            a.to_str().unwrap(),
        ]
        .map(String::from)
        .to_vec();
        v.extend(extra.iter().map(|s| s.to_string()));
        v
    };
    let run_args = |v: Vec<String>| run(&v.iter().map(String::as_str).collect::<Vec<_>>());
    let o = run_args(args(&["--bootstrap", "200", "--json", "-", "-q"]));
    let doc: Value = serde_json::from_slice(&o.stdout).unwrap();
    let ci = doc["metrics_ci"].as_object().unwrap();
    assert_eq!(ci.len(), 14);
    let (lo, hi) = (ci["rel"][0].as_f64().unwrap(), ci["rel"][1].as_f64().unwrap());
    assert!(lo <= hi && lo > 0.0, "{lo} {hi}");
    let again: Value =
        serde_json::from_slice(&run_args(args(&["--bootstrap", "200", "--json", "-", "-q"])).stdout).unwrap();
    assert_eq!(doc["metrics_ci"], again["metrics_ci"], "seeded");
    let o = run_args(args(&[
        "--pred",
        b.to_str().unwrap(),
        "--name",
        "exact",
        "--name",
        "blur",
        "--format",
        "markdown",
    ]));
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let md = stdout(&o);
    assert!(
        md.contains("PE_plan") && md.contains("DBE_comp") && md.contains("| exact") && md.contains("| blur"),
        "{md}"
    );
    let o = run_args(args(&["--pred", b.to_str().unwrap(), "--json", "-", "-q"]));
    let doc: Value = serde_json::from_slice(&o.stdout).unwrap();
    let sets = doc["sets"].as_array().unwrap();
    assert_eq!(sets.len(), 2);
    assert!(
        sets[1]["metrics"]["dbe_com"].as_f64().unwrap() > sets[0]["metrics"]["dbe_com"].as_f64().unwrap()
    );
}

#[test]
fn compare_gives_each_figure_as_the_script_aggregates_it() {
    let g = golden();
    let gt = g.join("gt");
    let (a, b) = (g.join("pred_near_perfect"), g.join("pred_blurred"));
    let doc = run_json(
        &[
            "compare",
            "--dataset",
            "ibims",
            "--gt",
            gt.to_str().unwrap(),
            "--pred",
            a.to_str().unwrap(),
            "--pred",
            b.to_str().unwrap(),
            "--bootstrap",
            "100",
            "--json",
            "-",
            "-q",
        ],
        0,
    );
    assert_eq!(doc["images"], 3);
    let (ea, eb) = (eval_json(&gt, &a, 0), eval_json(&gt, &b, 0));
    let metrics = doc["metrics"].as_object().unwrap();
    assert_eq!(metrics.len(), 14);
    for (m, v) in metrics {
        assert_eq!(v["a"], ea["metrics"][m], "{m}");
        assert_eq!(v["b"], eb["metrics"][m], "{m}");
    }
    let dbe = &doc["metrics"]["dbe_com"];
    assert!(
        dbe["diff"].as_f64().unwrap() > 30.0 && dbe["b_better"] == 0,
        "{dbe}"
    );
    assert_eq!(doc["metrics"]["pe_fla"]["permutation"], "exact");
}

/// A float64 .npy keeps its dtype, so the work dtype (and every value) is
/// that of the float64 .mat prediction.
#[test]
fn a_float64_npy_prediction_scores_as_its_float64_mat() {
    let g = golden();
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("npy64");
    std::fs::create_dir_all(&out).unwrap();
    for name in ["synth_office_01", "synth_meeting_02", "synth_storage_03"] {
        let m = read_mat(&pred_file("noisy_f64", name)).unwrap();
        let v = m.matrix("pred_depths").unwrap().to_f64();
        let mut header = "{'descr': '<f8', 'fortran_order': False, 'shape': (480, 640), }".to_string();
        header.push_str(&" ".repeat(63 - (10 + header.len()) % 64));
        header.push('\n');
        let mut bytes = b"\x93NUMPY\x01\x00".to_vec();
        bytes.extend_from_slice(&(header.len() as u16).to_le_bytes());
        bytes.extend_from_slice(header.as_bytes());
        v.iter().for_each(|x| bytes.extend_from_slice(&x.to_le_bytes()));
        std::fs::write(out.join(format!("{name}.npy")), bytes).unwrap();
    }
    let a = eval_json(&g.join("gt"), &g.join("pred_noisy_f64"), 0);
    let b = eval_json(&g.join("gt"), &out, 0);
    assert_eq!(b["work_dtype"], "float64");
    assert_eq!(a["metrics"], b["metrics"]);
}
