//! The zero-shot rules that differ from one code base to another (issue 30), checked
//! end to end on frames in each dataset's own layout: `adapt` reads them as the
//! dataset ships them, `eval` scores them with the preset's defaults, and every
//! metric must match `fixtures/eval/zero_shot/expected.json` to 1e-5 (relative).
//! The expected values come from `fixtures/eval/zero_shot/make_expected.py`, numpy
//! versions of each code base's rule on the same inputs (its docstring names the
//! code followed); for each key it also prints how far the other rule lies (1e-2 to
//! 2e-5), so each test tells the two rules apart.
mod common;
use common::*;
use p3d_tools::io::{read_depth, write_depth, write_npy_f32, DepthScale};
use p3d_tools::DepthMap;
use serde_json::Value;
use std::path::Path;

const REL_TOL: f64 = 1e-5;

fn expected(key: &str) -> Value {
    let path = fixtures().join("eval/zero_shot/expected.json");
    let all: Value = serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
    all[key].clone()
}

fn assert_metrics(key: &str, got: &Value) {
    let want = expected(key);
    let want = want
        .as_object()
        .unwrap_or_else(|| panic!("{key} missing from expected.json"));
    assert_eq!(want.len(), 9, "{key}");
    for (m, w) in want {
        let (g, w) = (got["metrics"][m].as_f64().unwrap(), w.as_f64().unwrap());
        let rel = (g - w).abs() / w.abs().max(1e-12);
        assert!(
            rel <= REL_TOL,
            "{key} {m}: got {g}, want {w} (relative error {rel:.2e})"
        );
    }
}

fn gt_png() -> DepthMap {
    read_depth(
        &fixtures().join("eval/nyu/gt/sync_depth_00000.png"),
        DepthScale::png(1000.0),
    )
    .unwrap()
}

fn pred_png() -> DepthMap {
    read_depth(
        &fixtures().join("eval/nyu/pred/rgb_00000.png"),
        DepthScale::png(1000.0),
    )
    .unwrap()
}

fn write_npy(path: &Path, map: &DepthMap) {
    std::fs::create_dir_all(path.parent().unwrap()).unwrap();
    let file = std::fs::File::create(path).unwrap();
    write_npy_f32(file, &[map.height(), map.width()], map.data().iter().copied()).unwrap();
}

fn map_with(like: &DepthMap, f: impl Fn(usize, usize, f32) -> f32) -> DepthMap {
    let (h, w) = like.shape();
    let data = (0..h * w).map(|i| f(i / w, i % w, like.data()[i])).collect();
    DepthMap::new(w, h, data).unwrap()
}

fn eval(args: &[&str]) -> (Value, String) {
    let mut all = vec!["eval", "--json", "-"];
    all.extend_from_slice(args);
    let o = run(&all);
    assert_eq!(o.status.code(), Some(0), "p3d-tools {all:?}\n{}", stderr(&o));
    (serde_json::from_str(&stdout(&o)).unwrap(), stderr(&o))
}

fn adapt(args: &[&str]) {
    let mut all = vec!["adapt", "--quiet"];
    all.extend_from_slice(args);
    let o = run(&all);
    assert_eq!(o.status.code(), Some(0), "p3d-tools {all:?}\n{}", stderr(&o));
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// Marigold's ETH3D script fits on a column-subsampled copy (`--alignment_max_res`);
/// on this 480x640 stand-in N = 256 subsamples (s = 0.4), the preset's 1024 would not.
#[test]
fn alignment_max_res_fits_on_the_subsampled_columns() {
    let eval_root = fixtures().join("eval");
    for (protocol, pred) in [("marigold", "nyu/pred"), ("marigold-disparity", "nyu/pred_disp")] {
        let gt = eval_root.join("nyu/gt");
        let pred = eval_root.join(pred);
        let common = [
            "--dataset",
            "eth3d",
            "--protocol",
            protocol,
            "--gt",
            s(&gt),
            "--pred",
            s(&pred),
        ];
        let mut args = common.to_vec();
        args.extend(["--alignment-max-res", "256"]);
        let (got, _) = eval(&args);
        assert_eq!(got["alignment_max_res"], 256);
        assert_metrics(&format!("eth3d-max-res/{protocol}"), &got);
        // The preset's own 1024 leaves a 480x640 frame whole: the fit on every pixel.
        let (whole, _) = eval(&common);
        assert_eq!(whole["alignment_max_res"], 1024);
        let mut off = common.to_vec();
        off.extend(["--alignment-max-res", "0"]);
        let (zero, _) = eval(&off);
        assert!(zero.get("alignment_max_res").is_none());
        assert_eq!(whole["metrics"], zero["metrics"]);
        assert_ne!(whole["metrics"], got["metrics"]);
    }
}

/// A DIODE scan in DIODE's layout (`<name>.png`, `_depth.npy`, `_depth_mask.npy`),
/// with depth under masked pixels (a band of columns) and depths under 0.6 m.
fn diode_tree(root: &Path) -> DepthMap {
    let gt = gt_png();
    let depth = map_with(&gt, |r, c, g| {
        let band = (300..340).contains(&c);
        if band && g == 0.0 && r % 2 == 0 {
            0.5
        } else {
            g * 0.4
        }
    });
    let mask = map_with(&gt, |_, c, g| {
        f32::from(u8::from(g > 0.0 && !(300..340).contains(&c)))
    });
    let scan = root.join("val/indoors/scene_00019/scan_00183");
    let name = "00019_00183_indoors_000_010";
    write_npy(&scan.join(format!("{name}_depth.npy")), &depth);
    write_npy(&scan.join(format!("{name}_depth_mask.npy")), &mask);
    std::fs::copy(
        fixtures().join("inpaint/nyu/rgb_00000.png"),
        scan.join(format!("{name}.png")),
    )
    .unwrap();
    map_with(&pred_png(), |_, _, p| p * 0.4)
}

/// Marigold scores DIODE on its mask alone (depths at or under the 0.6 m cap count);
/// ZoeDepth reads the mask and never uses it. Each gets the tree it needs from
/// `adapt diode`, and `eval` says that a 640x480 DIODE frame is not what either scores.
#[test]
fn diode_valid_sets_follow_each_code_base() {
    let dir = tempfile::tempdir().unwrap();
    let pred = diode_tree(dir.path());
    let pred_file = dir
        .path()
        .join("pred/scene_00019/scan_00183/00019_00183_indoors_000_010.npy");
    write_npy(&pred_file, &pred);
    let root = dir.path().join("val");
    let (marigold, zoedepth) = (dir.path().join("zs-marigold"), dir.path().join("zs-zoedepth"));
    adapt(&[
        "diode",
        "--root",
        s(&root),
        "--out",
        s(&marigold),
        "--depth-format",
        "npy",
    ]);
    adapt(&[
        "diode",
        "--root",
        s(&root),
        "--out",
        s(&zoedepth),
        "--depth-format",
        "npy",
        "--diode-mask",
        "ignore",
    ]);
    let mask = zoedepth.join("mask/scene_00019/scan_00183/00019_00183_indoors_000_010.png");
    assert!(
        mask.is_file(),
        "--diode-mask ignore writes the mask beside the depth"
    );
    let manifest = std::fs::read_to_string(marigold.join("manifest.csv")).unwrap();
    assert!(
        manifest.contains("depth/scene_00019/scan_00183/00019_00183_indoors_000_010.npy,"),
        "float32 metres, exact: {manifest}"
    );
    let preds = dir.path().join("pred");
    for (protocol, tree) in [("marigold", &marigold), ("zoedepth", &zoedepth)] {
        let gt = tree.join("depth");
        let (got, err) = eval(&[
            "--dataset",
            "diode",
            "--protocol",
            protocol,
            "--gt",
            s(&gt),
            "--pred",
            s(&preds),
        ]);
        assert_metrics(&format!("diode/{protocol}"), &got);
        assert!(
            err.contains("not 768x1024") && err.contains("adapt diode --size 1024x768"),
            "{err}"
        );
    }
}

/// ZoeDepth at DIODE's own 768x1024, as its diode_indoor config runs it: the 480x640
/// prediction upsampled onto the ground truth (bilinear, align_corners), the mask not
/// used; `adapt diode --size 1024x768 --diode-mask ignore` keeps what that needs, and
/// `eval` has nothing to note.
#[test]
fn zoedepth_scores_native_diode_with_the_prediction_upsampled() {
    let dir = tempfile::tempdir().unwrap();
    let small = dir.path().join("small");
    let pred = diode_tree(&small);
    let scan = "val/indoors/scene_00019/scan_00183";
    let name = "00019_00183_indoors_000_010";
    let from = small.join(scan);
    let read = |f: &str| read_depth(&from.join(format!("{name}{f}")), DepthScale::png(1.0)).unwrap();
    let (depth, mask) = (read("_depth.npy"), read("_depth_mask.npy"));
    let native = |m: &DepthMap| {
        let data = (0..768 * 1024)
            .map(|i| m.get(i / 1024 * 480 / 768, i % 1024 * 640 / 1024))
            .collect();
        DepthMap::new(1024, 768, data).unwrap()
    };
    let to = dir.path().join(scan);
    write_npy(&to.join(format!("{name}_depth.npy")), &native(&depth));
    write_npy(&to.join(format!("{name}_depth_mask.npy")), &native(&mask));
    image::RgbImage::new(1024, 768)
        .save(to.join(format!("{name}.png")))
        .unwrap();
    let out = dir.path().join("zs");
    adapt(&[
        "diode",
        "--root",
        s(&dir.path().join("val")),
        "--out",
        s(&out),
        "--size",
        "1024x768",
        "--diode-mask",
        "ignore",
        "--depth-format",
        "npy",
    ]);
    write_npy(
        &dir.path()
            .join("pred/scene_00019/scan_00183")
            .join(format!("{name}.npy")),
        &pred,
    );
    let (got, err) = eval(&[
        "--dataset",
        "diode",
        "--protocol",
        "zoedepth",
        "--gt",
        s(&out.join("depth")),
        "--pred",
        s(&dir.path().join("pred")),
    ]);
    assert_metrics("diode-native/zoedepth", &got);
    assert!(!err.contains("not 768x1024"), "{err}");
    assert!(err.contains("resized onto the ground truth"), "{err}");
}

/// ZoeDepth's SUN RGB-D loader: uint16 / 1000.0 in float64 (its other loaders are
/// float32), from its own rgb/rgb + gt/gt layout, which `adapt` reads as millimetres.
#[test]
fn zoedepth_scores_sunrgbd_with_a_float64_ground_truth() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("sunrgbd");
    std::fs::create_dir_all(root.join("rgb/rgb")).unwrap();
    std::fs::create_dir_all(root.join("gt/gt")).unwrap();
    std::fs::copy(
        fixtures().join("inpaint/nyu/rgb_00000.png"),
        root.join("rgb/rgb/0001.png"),
    )
    .unwrap();
    std::fs::copy(
        fixtures().join("eval/nyu/gt/sync_depth_00000.png"),
        root.join("gt/gt/0001.png"),
    )
    .unwrap();
    let out = dir.path().join("zs");
    adapt(&["sunrgbd", "--root", s(&root), "--out", s(&out)]);
    // The adapted depth is the millimetres of the file, unchanged (all under 8 m).
    let raw = |p: &Path| read_depth(p, DepthScale::png(1.0)).unwrap();
    assert_eq!(
        raw(&out.join("depth/0001.png")),
        raw(&fixtures().join("eval/nyu/gt/sync_depth_00000.png"))
    );
    let pred = map_with(&pred_png(), |_, _, p| p.max(1e-3));
    std::fs::create_dir_all(dir.path().join("pred")).unwrap();
    write_depth(&dir.path().join("pred/0001.png"), &pred, DepthScale::png(1000.0)).unwrap();
    let (got, _) = eval(&[
        "--dataset",
        "sunrgbd",
        "--protocol",
        "zoedepth",
        "--gt",
        s(&out.join("depth")),
        "--pred",
        s(&dir.path().join("pred")),
    ]);
    assert_metrics("sunrgbd/zoedepth", &got);
}

/// The preset's own default at ETH3D's size (4032x6048): the fit sees 1024 columns,
/// `floor(189 j / 32)`, with no flag given. The frame is `make_expected.py`'s
/// `eth3d_full()`, made here by the same integer steps.
#[test]
fn marigold_subsamples_an_eth3d_sized_frame_by_default() {
    let (h, w) = (4032usize, 6048usize);
    let mut gt = Vec::with_capacity(h * w);
    let mut pred = Vec::with_capacity(h * w);
    for r in 0..h as i64 {
        for c in 0..w as i64 {
            let g = if (r * 7 + c * 3) % 23 == 0 {
                0
            } else {
                500 + (r * 37 + c * 11) % 4000
            };
            let p = if g == 0 {
                700 + (r + c) % 50
            } else {
                g * 11 / 10 + (r * 13 + c * 5) % 97 - 48 + (c % 7) * 40
            };
            gt.push(g as f32 / 1000.0);
            pred.push(p.max(1) as f32 / 1000.0);
        }
    }
    let dir = tempfile::tempdir().unwrap();
    for (name, data) in [("gt", gt), ("pred", pred)] {
        std::fs::create_dir_all(dir.path().join(name)).unwrap();
        let map = DepthMap::new(w, h, data).unwrap();
        write_depth(
            &dir.path().join(name).join("frame.png"),
            &map,
            DepthScale::png(1000.0),
        )
        .unwrap();
    }
    let (got, _) = eval(&[
        "--dataset",
        "eth3d",
        "--protocol",
        "marigold",
        "--gt",
        s(&dir.path().join("gt")),
        "--pred",
        s(&dir.path().join("pred")),
    ]);
    assert_eq!(got["alignment_max_res"], 1024);
    assert_metrics("eth3d-full/marigold", &got);
}
