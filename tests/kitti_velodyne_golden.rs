//! `kitti velodyne` and `eval --gt gt_depths.npz` against monodepth2's own outputs
//! (fixtures/kitti_velodyne, a copy of shared/golden/kitti_velodyne; GOLDEN_README.md
//! there specifies generate_depth_map, export_gt_depth.py and evaluate_depth.py).
//!
//! Every depth value must be the reference's: PNGs pixel for pixel, float32 maps bit
//! for bit against the float32 cast of monodepth2's float64 maps (gt_depths.npz), the
//! float64 maps of the vel_depth=False extras bit for bit; the metrics within 1e-6.
mod common;
use common::*;
use p3d_tools::io::pickle::PickledArray;
use p3d_tools::io::{read_depth, read_npz_array, read_npz_maps, DepthScale};
use p3d_tools::prep::kitti::{generate_depth_map, read_scan, read_split, Projection};
use serde_json::Value;
use std::path::{Path, PathBuf};

fn root() -> PathBuf {
    fixtures().join("kitti_velodyne")
}

fn expected() -> Value {
    serde_json::from_str(&std::fs::read_to_string(root().join("expected.json")).unwrap()).unwrap()
}

fn split() -> PathBuf {
    root().join("splits/eigen/test_files.txt")
}

/// A 16-bit PNG's stored values.
fn png_values(path: &Path) -> Vec<f32> {
    read_depth(path, DepthScale::png(1.0))
        .unwrap_or_else(|e| panic!("{e}"))
        .into_data()
}

fn velodyne(out: &Path, extra: &[&str]) {
    let (raw, split, out) = (root().join("raw"), split(), out.to_path_buf());
    let mut args = vec!["kitti", "velodyne", "--quiet", "--raw", raw.to_str().unwrap()];
    args.extend(["--split", split.to_str().unwrap(), "--out", out.to_str().unwrap()]);
    args.extend(extra);
    let o = run(&args);
    assert_eq!(o.status.code(), Some(0), "{args:?}\n{}", stderr(&o));
}

fn assert_same(what: &str, got: &[f32], want: &[f32]) {
    assert_eq!(got.len(), want.len(), "{what}: sizes");
    let diff: Vec<usize> = (0..got.len())
        .filter(|&i| got[i].to_bits() != want[i].to_bits())
        .collect();
    assert!(
        diff.is_empty(),
        "{what}: {} pixels differ, e.g. #{} got {} want {}",
        diff.len(),
        diff[0],
        got[diff[0]],
        want[diff[0]]
    );
}

#[test]
fn export_gt_depth_maps_pngs_and_npz_equal_monodepth2s() {
    let dir = tempfile::tempdir().unwrap();
    let (png, npy) = (dir.path().join("png"), dir.path().join("npy"));
    let npz = dir.path().join("gt_depths.npz");
    velodyne(
        &png,
        &["--cam", "2", "--vel-depth", "--npz", npz.to_str().unwrap()],
    );
    velodyne(&npy, &["--cam", "2", "--vel-depth", "--format", "npy"]);
    let golden = read_npz_maps(&root().join("expected/gt_depths.npz"), None).unwrap();
    let ours = read_npz_maps(&npz, None).unwrap();
    let exp = expected();
    let frames = exp["frames"].as_array().unwrap();
    assert_eq!((golden.len(), ours.len()), (frames.len(), frames.len()));
    for (k, f) in frames.iter().enumerate() {
        let rel = f["png"].as_str().unwrap().trim_start_matches("expected/depth/");
        let want_png = png_values(&root().join(f["png"].as_str().unwrap()));
        assert_same(&format!("{rel} png"), &png_values(&png.join(rel)), &want_png);
        let npy_map = read_depth(&npy.join(rel).with_extension("npy"), DepthScale::png(1.0)).unwrap();
        let shape = f["shape"].as_array().unwrap();
        assert_eq!(
            (npy_map.height() as u64, npy_map.width() as u64),
            (shape[0].as_u64().unwrap(), shape[1].as_u64().unwrap())
        );
        assert_same(&format!("{rel} npy"), npy_map.data(), golden[k].data());
        assert_same(&format!("{rel} in our npz"), ours[k].data(), golden[k].data());
        let valid = npy_map.data().iter().filter(|&&v| v > 0.0).count() as u64;
        assert_eq!(valid, f["valid_pixels"].as_u64().unwrap(), "{rel}: valid pixels");
    }
    // Two sizes: a 1-D object array of float32 maps, as export_gt_depth.py's np.array gives.
    let PickledArray::Objects(items) = read_npz_array(&npz, None).unwrap() else {
        panic!("our npz should hold an object array (two map sizes)")
    };
    assert!(items.iter().all(|a| a.dtype.kind == b'f' && a.dtype.size == 4));
}

/// The other arguments of generate_depth_map on the first frame of each date:
/// cam 2 without vel_depth (float64 in the .npz, bit for bit, and PNG), cam 3 both ways (PNG).
#[test]
fn other_cameras_and_projective_depth_equal_monodepth2s() {
    let exp = expected();
    let dir = tempfile::tempdir().unwrap();
    let runs = [
        (2, false, dir.path().join("c2v0"), vec!["--cam", "2"]),
        (3, false, dir.path().join("c3v0"), vec!["--cam", "3"]),
        (
            3,
            true,
            dir.path().join("c3v1"),
            vec!["--cam", "3", "--vel-depth"],
        ),
    ];
    for (_, _, out, flags) in &runs {
        velodyne(out, flags);
    }
    let mut checked = 0;
    for e in exp["extras"].as_array().unwrap() {
        let (cam, vel) = (e["cam"].as_u64().unwrap(), e["vel_depth"].as_bool().unwrap());
        let line = e["line"].as_str().unwrap();
        let folder = line.split(' ').next().unwrap();
        let rel = format!("{folder}/0000000000.png");
        let (_, _, out, _) = runs.iter().find(|(c, v, _, _)| *c == cam && *v == vel).unwrap();
        let want = png_values(&root().join(e["png"].as_str().unwrap()));
        assert_same(
            &format!("{rel} cam {cam} vel_depth {vel}"),
            &png_values(&out.join(&rel)),
            &want,
        );
        if let Some(npz) = e["npz"].as_str() {
            // The float64 map itself, from the library.
            let date = folder.split('/').next().unwrap();
            let proj = Projection::from_calib_dir(&root().join("raw").join(date), 2).unwrap();
            let scan = read_scan(
                &root()
                    .join("raw")
                    .join(folder)
                    .join("velodyne_points/data/0000000000.bin"),
            )
            .unwrap();
            let ours = generate_depth_map(&scan, &proj, false);
            let PickledArray::Numeric(a) = read_npz_array(&root().join(npz), Some("depth")).unwrap() else {
                panic!("{npz}: not a numeric array")
            };
            assert_eq!(a.shape, [ours.height, ours.width]);
            assert_eq!((a.dtype.kind, a.dtype.size), (b'f', 8));
            let n = ours.depth.len();
            let diff = (0..n)
                .filter(|&i| a.dtype.value(&a.data, i).to_bits() != ours.depth[i].to_bits())
                .count();
            assert_eq!(diff, 0, "{npz}: float64 values differ at {diff} pixels");
        }
        checked += 1;
    }
    assert_eq!(checked, 6);
}

/// The golden split's third line is an `r` line on purpose: read as side r (camera 3 for
/// `--cam side`), while the export above used camera 2 for it, as export_gt_depth.py does.
#[test]
fn the_split_reads_both_sides_and_the_export_ignores_the_side() {
    let frames = read_split(&split()).unwrap();
    assert_eq!(frames.len(), 5);
    assert_eq!(frames[2].side.camera(), 3, "frame 2 is an `r` line on purpose");
}

fn eval_npz(extra: &[&str]) -> (Value, String) {
    let (gt, pred) = (
        root().join("expected/gt_depths.npz"),
        root().join("pred/disp_good.npy"),
    );
    let mut args = vec![
        "eval",
        "--dataset",
        "kitti",
        "--protocol",
        "monodepth2",
        "--json",
        "-",
    ];
    args.extend(["--gt", gt.to_str().unwrap(), "--pred", pred.to_str().unwrap()]);
    args.extend(extra);
    let o = run(&args);
    assert_eq!(o.status.code(), Some(0), "{args:?}\n{}", stderr(&o));
    (serde_json::from_slice(&o.stdout).unwrap(), stderr(&o))
}

fn close(what: &str, got: f64, want: f64) {
    let rel = (got - want).abs() / want.abs().max(1e-12);
    assert!(rel <= 1e-6, "{what}: got {got}, want {want} (relative {rel:.2e})");
}

#[test]
fn evaluate_depth_numbers_from_the_npz_and_stacked_disparities() {
    let exp = expected();
    for (case, extra) in [
        ("good/median", vec![]),
        (
            "good/scale",
            vec!["--scale", "none", "--pred-depth-scale-factor", "27.0"],
        ),
    ] {
        let (doc, err) = eval_npz(&extra);
        let want = &exp["eval"][case];
        for (name, v) in want["mean"].as_object().unwrap() {
            let ours = match name.as_str() {
                "a1" => "d1",
                "a2" => "d2",
                "a3" => "d3",
                n => n,
            };
            close(
                &format!("{case} {name}"),
                doc["metrics"][ours].as_f64().unwrap(),
                v.as_f64().unwrap(),
            );
        }
        if case == "good/median" {
            // The printed ratio line, on stderr when stdout carries the JSON.
            let line = err
                .lines()
                .find(|l| l.starts_with("scaling ratios"))
                .expect("a ratio line");
            assert!(line.contains("med: 26.933 | std: 0.099"), "{line}");
            let num = |key: &str| -> f64 {
                let at = line.find(key).unwrap() + key.len();
                line[at..]
                    .trim_start()
                    .split([' ', ')', ','])
                    .next()
                    .unwrap()
                    .parse()
                    .unwrap()
            };
            close(
                "ratio median",
                num("(median"),
                want["ratio_med"].as_f64().unwrap(),
            );
            close(
                "ratio std",
                num("std(ratios / median)"),
                want["ratio_std_over_med"].as_f64().unwrap(),
            );
        }
    }
}

#[test]
fn per_image_metrics_match_too() {
    let exp = expected();
    let (gt, pred) = (
        root().join("expected/gt_depths.npz"),
        root().join("pred/disp_good.npy"),
    );
    let o = run(&[
        "eval",
        "--dataset",
        "kitti",
        "--protocol",
        "monodepth2",
        "--quiet",
        "--per-image",
        "-",
        "--gt",
        gt.to_str().unwrap(),
        "--pred",
        pred.to_str().unwrap(),
        "--pairs",
        split().to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let text = stdout(&o);
    let mut rdr = csv::Reader::from_reader(text.as_bytes());
    let header = rdr.headers().unwrap().clone();
    let col = |n: &str| header.iter().position(|h| h == n).unwrap();
    let rows: Vec<csv::StringRecord> = rdr.records().map(Result::unwrap).collect();
    let want = exp["eval"]["good/median"]["per_image"].as_array().unwrap();
    assert_eq!(rows.len(), want.len());
    let frames = exp["frames"].as_array().unwrap();
    for (k, (row, w)) in rows.iter().zip(want).enumerate() {
        let line = frames[k]["line"].as_str().unwrap();
        let mut parts = line.split(' ');
        let id = format!("{}/{}", parts.next().unwrap(), parts.next().unwrap());
        assert_eq!(&row[col("id")], id, "ids follow the split");
        for (m, ours) in [
            ("abs_rel", "abs_rel"),
            ("rmse", "rmse"),
            ("a1", "d1"),
            ("rmse_log", "rmse_log"),
        ] {
            close(
                &format!("image {k} {m}"),
                row[col(ours)].parse().unwrap(),
                w[m].as_f64().unwrap(),
            );
        }
    }
}

/// A truncated scan, a malformed calibration line and a missing drive each fail their
/// frames, naming the file; the other frames are written and the run exits 1.
#[test]
fn bad_inputs_fail_their_frames_and_the_run_goes_on() {
    let dir = tempfile::tempdir().unwrap();
    let raw = dir.path().join("raw");
    for (from, to) in walk(&root().join("raw")) {
        let dest = raw.join(to);
        std::fs::create_dir_all(dest.parent().unwrap()).unwrap();
        std::fs::copy(from, dest).unwrap();
    }
    // Frame 1 of 2011_09_26: truncated by 10 bytes.
    let scan = raw.join("2011_09_26/2011_09_26_drive_0023_sync/velodyne_points/data/0000000001.bin");
    let bytes = std::fs::read(&scan).unwrap();
    std::fs::write(&scan, &bytes[..bytes.len() - 10]).unwrap();
    // 2099_01_01: a blank line in the middle of its calibration.
    let calib = raw.join("2099_01_01/calib_velo_to_cam.txt");
    let text = std::fs::read_to_string(&calib).unwrap();
    std::fs::write(&calib, text.replacen('\n', "\n\n", 1)).unwrap();
    let split = dir.path().join("split.txt");
    let mut lines = std::fs::read_to_string(self::split()).unwrap();
    lines.push_str("2011_09_26/2011_09_26_drive_0999_sync 0000000000 l\n");
    std::fs::write(&split, lines).unwrap();
    let out = dir.path().join("out");
    let npz = dir.path().join("gt.npz");
    let o = run(&[
        "kitti",
        "velodyne",
        "--quiet",
        "--raw",
        raw.to_str().unwrap(),
        "--split",
        split.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--vel-depth",
        "--npz",
        npz.to_str().unwrap(),
    ]);
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(
        err.contains("0000000001.bin") && err.contains("truncated"),
        "{err}"
    );
    assert!(
        err.contains("calib_velo_to_cam.txt") && err.contains("line 2"),
        "{err}"
    );
    assert!(
        err.contains("2011_09_26_drive_0999_sync") && err.contains("does not exist"),
        "{err}"
    );
    assert!(err.contains("2 written") && err.contains("4 failed"), "{err}");
    assert!(!npz.exists(), "no npz from a split with failed frames");
    assert!(out
        .join("2011_09_26/2011_09_26_drive_0023_sync/0000000000.png")
        .is_file());
    assert!(out
        .join("2011_09_26/2011_09_26_drive_0023_sync/0000000002.png")
        .is_file());
}

fn walk(dir: &Path) -> Vec<(PathBuf, PathBuf)> {
    let mut out = Vec::new();
    let mut stack = vec![PathBuf::new()];
    while let Some(rel) = stack.pop() {
        for e in std::fs::read_dir(dir.join(&rel)).unwrap() {
            let e = e.unwrap();
            let r = rel.join(e.file_name());
            if e.path().is_dir() {
                stack.push(r);
            } else {
                out.push((e.path(), r));
            }
        }
    }
    out
}

/// The exit-status convention (README): bad arguments and unreadable required inputs exit 2,
/// naming the input.
#[test]
fn bad_arguments_and_missing_inputs_exit_2() {
    assert_eq!(
        run(&["kitti", "velodyne", "--no-such-flag"]).status.code(),
        Some(2)
    );
    let split = split();
    let split = split.to_str().unwrap();
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("out");
    let out = out.to_str().unwrap();
    for args in [
        vec![
            "kitti",
            "velodyne",
            "--raw",
            "/nonexistent/raw",
            "--split",
            split,
            "--out",
            out,
        ],
        vec![
            "kitti",
            "velodyne",
            "--raw",
            "fixtures",
            "--split",
            "/nonexistent/split.txt",
            "--out",
            out,
        ],
        vec![
            "eval",
            "--dataset",
            "kitti",
            "--protocol",
            "monodepth2",
            "--gt",
            "/nonexistent/gt.npz",
            "--pred",
            split,
        ],
    ] {
        let o = run(&args);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {}", stderr(&o));
        assert!(
            stderr(&o).contains("/nonexistent/"),
            "{args:?} names the input: {}",
            stderr(&o)
        );
    }
    // --npz needs the whole split.
    let raw = root().join("raw");
    let o = run(&[
        "kitti",
        "velodyne",
        "--raw",
        raw.to_str().unwrap(),
        "--split",
        split,
        "--out",
        out,
        "--npz",
        "/tmp/p3d-never.npz",
        "--shard",
        "0/2",
    ]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
}

/// A rerun skips the maps that exist, and two shards write what one run writes.
#[test]
fn reruns_resume_and_shards_partition() {
    let tmp = tempfile::tempdir().unwrap();
    let (a, b) = (tmp.path().join("a"), tmp.path().join("b"));
    velodyne(&a, &["--vel-depth"]);
    let raw = root().join("raw");
    let o = run(&[
        "kitti",
        "velodyne",
        "--quiet",
        "--raw",
        raw.to_str().unwrap(),
        "--split",
        split().to_str().unwrap(),
        "--out",
        a.to_str().unwrap(),
        "--vel-depth",
    ]);
    assert!(stderr(&o).contains("0 written, 5 skipped"), "{}", stderr(&o));
    velodyne(&b, &["--vel-depth", "--shard", "0/2"]);
    velodyne(&b, &["--vel-depth", "--shard", "1/2"]);
    for f in read_split(&split()).unwrap() {
        let rel = format!("{}.png", f.id());
        assert_eq!(
            std::fs::read(a.join(&rel)).unwrap(),
            std::fs::read(b.join(&rel)).unwrap(),
            "{rel}"
        );
    }
}

/// `--pred` as per-frame depth files (named by the split's ids with --pairs) scores as the
/// stacked disparities do, up to float32's 1/(1/d) (the file holds depth = 1/d and the
/// preset resizes the disparity 1/depth).
#[test]
fn per_frame_prediction_files_score_as_the_stack() {
    let tmp = tempfile::tempdir().unwrap();
    let disps =
        p3d_tools::eval::stacked::read_stacked_disparities(&root().join("pred/disp_good.npy")).unwrap();
    let frames = read_split(&split()).unwrap();
    for (f, d) in frames.iter().zip(&disps) {
        let depth =
            p3d_tools::DepthMap::new(d.width(), d.height(), d.data().iter().map(|v| 1.0 / v).collect())
                .unwrap();
        let p = tmp.path().join(format!("{}.npy", f.id()));
        p3d_tools::io::write_depth(&p, &depth, DepthScale::png(256.0)).unwrap();
    }
    let (stacked, _) = eval_npz(&[]);
    let (gt, s) = (root().join("expected/gt_depths.npz"), split());
    let o = run(&[
        "eval",
        "--dataset",
        "kitti",
        "--protocol",
        "monodepth2",
        "--json",
        "-",
        "--gt",
        gt.to_str().unwrap(),
        "--pred",
        tmp.path().to_str().unwrap(),
        "--pairs",
        s.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let files: Value = serde_json::from_slice(&o.stdout).unwrap();
    for m in ["abs_rel", "sq_rel", "rmse", "rmse_log", "d1", "d2", "d3"] {
        close(
            &format!("files vs stack {m}"),
            files["metrics"][m].as_f64().unwrap(),
            stacked["metrics"][m].as_f64().unwrap(),
        );
    }
}

/// pip's OpenCV (IPP) resizes by lerps, so a hole (depth 0, disparity inf) next to a hole
/// gives inf - inf = NaN where OpenCV's own path gives inf: on fixtures/eval's kb-size
/// prediction, cv2.resize with IPP on (OpenCV 5.1) leaves 539 NaN depths at valid pixels of
/// the Eigen crop, and evaluate_depth.py's metrics would be NaN. The image fails, saying so.
#[test]
fn monodepth2_resizes_holes_as_pips_opencv_does() {
    let eval = fixtures().join("eval/kitti");
    let o = run(&[
        "eval",
        "--dataset",
        "kitti",
        "--protocol",
        "monodepth2",
        "--split",
        "eigen",
        "--gt",
        eval.join("gt").to_str().unwrap(),
        "--pred",
        eval.join("pred_kb").to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("prediction is NaN at 539 valid pixels"),
        "{}",
        stderr(&o)
    );
}
