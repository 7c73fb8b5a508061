//! `p3d-tools adapt ibims` on the iBims-1 fixture (three synthetic scenes in
//! the dataset's own .mat format): values against the .mat files, the
//! manifest's intrinsics, both mask rules, a broken file in the batch, and the
//! output scored by `eval`.
mod common;
use common::*;
use p3d_tools::eval::ibims::scene::read_prediction;
use p3d_tools::io::mat::{read_mat, write_mat, MatFile, Matrix, WriteValue};
use p3d_tools::io::{read_depth, read_rgb, write_depth, DepthScale};
use p3d_tools::prep::adapt::read_manifest;
use p3d_tools::DepthMap;
use std::path::{Path, PathBuf};

const NAMES: [&str; 3] = ["synth_office_01", "synth_meeting_02", "synth_storage_03"];

fn p(path: &Path) -> &str {
    path.to_str().unwrap()
}

fn gt_dir() -> PathBuf {
    fixtures().join("ibims/gt")
}

fn mat(name: &str) -> MatFile {
    read_mat(&gt_dir().join(format!("{name}.mat"))).unwrap()
}

fn field(m: &MatFile, f: &str) -> Vec<f64> {
    m.field("data", f).unwrap().to_f64()
}

/// Runs `adapt ibims --root ROOT --out OUT --quiet` plus `extra`, expecting `code`.
fn adapt(root: &Path, out: &Path, extra: &[&str], code: i32) -> String {
    let mut args = vec!["adapt", "ibims", "--quiet", "--root", p(root), "--out", p(out)];
    args.extend(extra);
    let o = run(&args);
    assert_eq!(o.status.code(), Some(code), "{args:?}\n{}", stderr(&o));
    stderr(&o)
}

fn usable(m: &MatFile) -> Vec<bool> {
    let (inv, tr) = (field(m, "mask_invalid"), field(m, "mask_transp"));
    inv.iter().zip(&tr).map(|(a, b)| *a != 0.0 && *b != 0.0).collect()
}

#[test]
fn rgb_depth_and_intrinsics_come_from_the_mat_files() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    adapt(&gt_dir(), &out, &[], 0);
    let rows = read_manifest(&out.join("manifest.csv")).unwrap();
    assert_eq!(
        rows.iter().map(|r| r.id.as_str()).collect::<Vec<_>>(),
        NAMES,
        "imagelist.txt order"
    );
    let csv = std::fs::read_to_string(out.join("manifest.csv")).unwrap();
    assert!(csv.lines().nth(1).unwrap().ends_with(",1000,10,ibims"), "{csv}");
    let list = std::fs::read_to_string(out.join("list.txt")).unwrap();
    assert!(
        list.starts_with("rgb/synth_office_01.png depth/synth_office_01.png "),
        "{list}"
    );
    for (name, row) in NAMES.iter().zip(&rows) {
        let m = mat(name);
        let calib = field(&m, "calib");
        // MATLAB layout [[fx,0,0],[0,fy,0],[cx,cy,1]], principal point 1-based.
        let k = row.intrinsics;
        assert_eq!(
            (k.fx, k.fy, k.cx, k.cy),
            (calib[0], calib[4], calib[6] - 1.0, calib[7] - 1.0),
            "{name}"
        );
        assert_eq!(row.depth_scale, Some(1000.0));
        let rgb = read_rgb(&out.join(format!("rgb/{name}.png"))).unwrap();
        assert_eq!(rgb.dimensions(), (640, 480));
        let want: Vec<u8> = field(&m, "rgb").iter().map(|&v| v as u8).collect();
        assert_eq!(rgb.as_raw(), &want, "{name}: RGB is lossless");
        let depth = read_depth(&out.join(format!("depth/{name}.png")), DepthScale::png(1000.0)).unwrap();
        assert_eq!((depth.width(), depth.height()), (640, 480));
        let (gt, ok) = (field(&m, "depth"), usable(&m));
        let (mut kept, mut masked) = (0, 0);
        for i in 0..gt.len() {
            let d = depth.data()[i] as f64;
            if ok[i] && gt[i] > 0.0 {
                kept += 1;
                assert!(
                    (d - gt[i]).abs() <= 0.0005 + 1e-6,
                    "{name} pixel {i}: {d} vs {}",
                    gt[i]
                );
            } else {
                masked += usize::from(gt[i] > 0.0);
                assert_eq!(d, 0.0, "{name} pixel {i}: masked or missing is 0");
            }
        }
        assert!(
            kept > 200_000 && masked > 1000,
            "{name}: {kept} kept, {masked} masked"
        );
    }
    assert!(
        !out.join("mask").exists(),
        "no mask folder when the masks are applied"
    );
    // A rerun skips every frame and still writes the rows (intrinsics from the files).
    adapt(&gt_dir(), &out, &[], 0);
    assert_eq!(read_manifest(&out.join("manifest.csv")).unwrap(), rows);
}

#[test]
fn float_depth_is_exact_and_ignore_keeps_the_masked_pixels() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    adapt(
        &gt_dir(),
        &out,
        &["--depth-format", "npy", "--ibims-mask", "ignore"],
        0,
    );
    let csv = std::fs::read_to_string(out.join("manifest.csv")).unwrap();
    assert!(csv.contains("depth/synth_office_01.npy"), "{csv}");
    for name in NAMES {
        let m = mat(name);
        let (gt, ok) = (field(&m, "depth"), usable(&m));
        let depth = read_depth(&out.join(format!("depth/{name}.npy")), DepthScale::png(1000.0)).unwrap();
        let want: Vec<f32> = gt.iter().map(|&v| v as f32).collect();
        assert_eq!(
            depth.data(),
            &want[..],
            "{name}: the depth as stored, masked pixels too"
        );
        let mask = image::open(out.join(format!("mask/{name}.png")))
            .unwrap()
            .into_luma8();
        assert_eq!(mask.dimensions(), (640, 480));
        for (i, v) in mask.as_raw().iter().enumerate() {
            assert_eq!(*v, if ok[i] { 255 } else { 0 }, "{name} mask pixel {i}");
        }
    }
    let o = run(&[
        "adapt",
        "diode",
        "--root",
        p(&gt_dir()),
        "--out",
        p(&out),
        "--ibims-mask",
        "ignore",
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert!(
        stderr(&o).contains("--ibims-mask applies to ibims only"),
        "{}",
        stderr(&o)
    );
}

/// A copy of `name`'s fields with `drop` left out and `replace` put in.
fn write_variant(dst: &Path, name: &str, drop: &str, replace: Option<(&str, &Matrix)>) {
    let m = mat(name);
    let p3d_tools::io::mat::MatValue::Struct(s) = m.var("data").unwrap() else {
        panic!("data is a struct")
    };
    let mut fields: Vec<(&str, &Matrix)> = Vec::new();
    for (f, v) in s.fields.iter().zip(&s.elements[0]) {
        let p3d_tools::io::mat::MatValue::Matrix(mx) = v else {
            continue;
        };
        if f == drop {
            continue;
        }
        match replace {
            Some((r, with)) if r == f => fields.push((f, with)),
            _ => fields.push((f, mx)),
        }
    }
    write_mat(dst, &[("data", WriteValue::Struct(fields))], true).unwrap();
}

#[test]
fn a_broken_file_is_listed_and_the_rest_is_written() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("ibims");
    let gt = root.join("gt");
    std::fs::create_dir_all(&gt).unwrap();
    // The list in the parent of gt/, as the dataset's script keeps it; one
    // name has no file.
    std::fs::write(
        root.join("imagelist.txt"),
        format!("{}\nsynth_missing_09\n", NAMES.join("\n")),
    )
    .unwrap();
    write_variant(&gt.join("synth_office_01.mat"), "synth_office_01", "rgb", None);
    let small = Matrix::new(vec![2, 2], p3d_tools::io::mat::MatData::U8(vec![1; 4])).unwrap();
    write_variant(
        &gt.join("synth_meeting_02.mat"),
        "synth_meeting_02",
        "",
        Some(("mask_transp", &small)),
    );
    std::fs::copy(
        gt_dir().join("synth_storage_03.mat"),
        gt.join("synth_storage_03.mat"),
    )
    .unwrap();
    let out = dir.path().join("out");
    // --root may be the folder above gt/.
    let err = adapt(&root, &out, &[], 1);
    assert!(
        err.contains("synth_office_01.mat") && err.contains("field 'rgb': no such field"),
        "{err}"
    );
    assert!(
        err.contains("synth_meeting_02.mat") && err.contains("`mask_transp`") && err.contains("2x2"),
        "{err}"
    );
    assert!(err.contains("synth_missing_09.mat"), "{err}");
    let rows = read_manifest(&out.join("manifest.csv")).unwrap();
    assert_eq!(
        rows.iter().map(|r| r.id.as_str()).collect::<Vec<_>>(),
        ["synth_storage_03"]
    );
    assert!(out.join("depth/synth_storage_03.png").is_file());
    assert!(
        !out.join("rgb/synth_office_01.png").exists() && !out.join("depth/synth_meeting_02.png").exists()
    );
    // Not an iBims-1 folder: fatal, exit 2, naming it.
    let empty = dir.path().join("empty");
    std::fs::create_dir_all(&empty).unwrap();
    let err = adapt(&empty, &out, &[], 2);
    assert!(err.contains("empty") && err.contains("imagelist.txt"), "{err}");
}

#[test]
fn eval_scores_the_output() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    adapt(&gt_dir(), &out, &[], 0);
    let pred = dir.path().join("pred");
    for name in NAMES {
        let path = fixtures().join(format!("ibims/pred_near_perfect/{name}_results.mat"));
        let (h, w, depth) = read_prediction(&path, 1000.0).unwrap();
        let map = DepthMap::new(w, h, depth.to_f32()).unwrap();
        std::fs::create_dir_all(&pred).unwrap();
        write_depth(&pred.join(format!("{name}.npy")), &map, DepthScale::png(1000.0)).unwrap();
    }
    let j = run_json(
        &[
            "eval",
            "--quiet",
            "--dataset",
            "generic",
            "--crop",
            "none",
            "--min-depth",
            "1e-3",
            "--max-depth",
            "10",
            "--gt",
            p(&out.join("depth")),
            "--pred",
            p(&pred),
            "--json",
            "-",
        ],
        0,
    );
    assert_eq!(j["images"], 3, "{j}");
    let abs_rel = j["metrics"]["abs_rel"].as_f64().unwrap();
    // The prediction is the true depth at 1/256 m, the ground truth at 1 mm.
    assert!(abs_rel < 2e-3, "{abs_rel}");
    assert_eq!(j["metrics"]["d1"], 1.0, "{j}");
}
