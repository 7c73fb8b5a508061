//! `inpaint` on a KITTI annotated frame (375x1242, 1/256 m) against the NYU toolbox's
//! `fill_depth_colorization` run in GNU Octave (fixtures/kitti_completion, a copy of
//! shared/golden/kitti_completion; GOLDEN_README.md there), the toolbox's 10 m rule, and
//! `--list --out-layout completed` writing P3Depth's layout.
mod common;
use common::*;
use p3d_tools::io::{read_depth, read_npy_f64, read_rgb, DepthScale};
use p3d_tools::prep::inpaint::{ten_metre_pixels, FillOptions, FillSolver};
use std::path::PathBuf;

fn dir() -> PathBuf {
    fixtures().join("kitti_completion")
}

fn frame() -> (Vec<u8>, Vec<f32>, usize, usize, Vec<f64>) {
    let rgb = read_rgb(&dir().join("rgb_0000000005.png")).unwrap();
    let depth = read_depth(&dir().join("depth_0000000005.png"), DepthScale::png(256.0)).unwrap();
    let (shape, expect) = read_npy_f64(&dir().join("filled_0000000005.npy")).unwrap();
    assert_eq!(shape, [depth.height(), depth.width()]);
    let (w, h) = (depth.width(), depth.height());
    (rgb.into_raw(), depth.into_data(), w, h, expect)
}

fn max_rel(a: &[f64], b: &[f64]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs() / y.abs())
        .fold(0.0, f64::max)
}

/// The README expects agreement to about 1e-9 relative (a sparse direct solve on
/// each side, not bit identity); value / 256 is exact in f32, so the f32 input is the
/// reference's input.
#[test]
fn the_fill_equals_the_toolbox_on_a_kitti_frame() {
    let (rgb, depth, w, h, expect) = frame();
    assert_eq!(
        ten_metre_pixels(&depth),
        17,
        "the golden frame's 2560s (GOLDEN_README.md)"
    );
    let solver = FillSolver::new(w, h).unwrap();
    let out = solver.fill(&rgb, &depth, &FillOptions::default()).unwrap();
    let rel = max_rel(&out, &expect);
    eprintln!("kitti 375x1242: max relative difference to the toolbox {rel:.2e}");
    assert!(rel <= 1e-9, "max relative difference {rel:e}");
    // Keeping the 10 m measurements changes the answer at and around them, only there.
    let kept = solver
        .fill(
            &rgb,
            &depth,
            &FillOptions {
                keep_ten_metres: true,
                ..Default::default()
            },
        )
        .unwrap();
    let tens: Vec<usize> = (0..depth.len()).filter(|&p| depth[p] == 10.0).collect();
    // Known pixels are soft constraints, so a kept 10 m is pulled towards 10, not
    // pinned to it: on the whole the kept maps are nearer 10 m there.
    let off = |x: &[f64]| tens.iter().map(|&p| (x[p] - 10.0).abs()).sum::<f64>() / tens.len() as f64;
    eprintln!(
        "at the 17 10-m pixels: mean |x - 10| toolbox {:.4} m, --keep-10m {:.4} m",
        off(&out),
        off(&kept)
    );
    assert!(off(&kept) < off(&out));
    let far: Vec<usize> = (0..depth.len())
        .filter(|&p| (kept[p] - out[p]).abs() > 1e-9)
        .collect();
    assert!(!far.is_empty());
    assert!(tens.iter().any(|&p| (kept[p] - out[p]).abs() > 1e-4));
}

#[test]
fn the_cli_writes_the_toolbox_fill_and_says_what_the_10m_rule_dropped() {
    let (_, _, _, _, expect) = frame();
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("filled.npy");
    let (rgb, depth) = (
        dir().join("rgb_0000000005.png"),
        dir().join("depth_0000000005.png"),
    );
    let args = |out: &PathBuf, extra: &[&str]| {
        let mut a = vec![
            "inpaint".to_string(),
            "--rgb".into(),
            rgb.display().to_string(),
            "--depth".into(),
            depth.display().to_string(),
            "--out".into(),
            out.display().to_string(),
            "--depth-scale".into(),
            "256".into(),
        ];
        a.extend(extra.iter().map(|s| s.to_string()));
        a
    };
    let a = args(&out, &[]);
    let o = run(&a.iter().map(String::as_str).collect::<Vec<_>>());
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("17 pixel(s) at exactly 10 m in 1 frame(s) as missing"),
        "{}",
        stderr(&o)
    );
    let (_, got) = read_npy_f64(&out).unwrap();
    // float32 output: the float64 answer rounded once (half an ulp, 6e-8 relative) plus
    // the solve's 1e-9.
    let worst = got
        .iter()
        .zip(&expect)
        .map(|(g, e)| (g - e).abs() / e.abs())
        .fold(0.0, f64::max);
    assert!(worst <= 6.0e-8 + 1e-9, "max relative difference {worst:e}");

    let kept = tmp.path().join("kept.npy");
    let a = args(&kept, &["--keep-10m"]);
    let o = run(&a.iter().map(String::as_str).collect::<Vec<_>>());
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("kept 17 pixel(s) at exactly 10 m"),
        "{}",
        stderr(&o)
    );
    assert_ne!(read_npy_f64(&kept).unwrap().1, got);
}

/// BTS's Eigen train list layout: RGB under the raw tree, depth under
/// data_depth_annotated; each map lands at its path with groundtruth -> completed.
#[test]
fn list_mode_writes_p3depths_completed_layout() {
    let tmp = tempfile::tempdir().unwrap();
    let (raw, ann) = (
        tmp.path().join("kitti_raw"),
        tmp.path().join("data_depth_annotated"),
    );
    let rgb_rel = "2011_09_26/2011_09_26_drive_0001_sync/image_02/data/0000000005.png";
    let depth_rel = "2011_09_26_drive_0001_sync/proj_depth/groundtruth/image_02/0000000005.png";
    for (root, rel, from) in [
        (&raw, rgb_rel, "rgb_0000000005.png"),
        (&ann, depth_rel, "depth_0000000005.png"),
    ] {
        let p = root.join(rel);
        std::fs::create_dir_all(p.parent().unwrap()).unwrap();
        std::fs::copy(dir().join(from), p).unwrap();
    }
    let list = tmp.path().join("eigen_train_files_with_gt.txt");
    std::fs::write(&list, format!("{rgb_rel} {depth_rel} 721.5377\n")).unwrap();
    let o = run(&[
        "inpaint",
        "--quiet",
        "--list",
        list.to_str().unwrap(),
        "--root",
        raw.to_str().unwrap(),
        "--depth-root",
        ann.to_str().unwrap(),
        "--out-dir",
        ann.to_str().unwrap(),
        "--out-layout",
        "completed",
        "--depth-scale",
        "256",
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let completed = ann.join("2011_09_26_drive_0001_sync/proj_depth/completed/image_02/0000000005.png");
    assert!(completed.is_file(), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("17 pixel(s) at exactly 10 m"),
        "{}",
        stderr(&o)
    );
    // The same values as the single-frame command's PNG.
    let single = tmp.path().join("single.png");
    let o = run(&[
        "inpaint",
        "--rgb",
        raw.join(rgb_rel).to_str().unwrap(),
        "--depth",
        ann.join(depth_rel).to_str().unwrap(),
        "--out",
        single.to_str().unwrap(),
        "--depth-scale",
        "256",
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let s = DepthScale::png(1.0);
    assert_eq!(
        read_depth(&completed, s).unwrap(),
        read_depth(&single, s).unwrap()
    );
}
