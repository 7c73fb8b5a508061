//! Properties every protocol must have, on random depth maps.
use p3d_tools::depth::crop::Crop;
use p3d_tools::eval::metric_set::MetricSet;
use p3d_tools::eval::protocol::{protocol, Dataset, EvalConfig, Overrides, Split, PROTOCOLS};
use p3d_tools::eval::scaling::Scaling;
use p3d_tools::eval::scaling::Scaling::LstsqDisparity;
use p3d_tools::eval::score;
use p3d_tools::DepthMap;
use proptest::prelude::*;

const W: usize = 24;
const H: usize = 16;

fn config(name: &str, scaling: Option<Scaling>) -> EvalConfig {
    // The generic dataset has no code-base configuration: crop and caps are given.
    let ov = Overrides {
        crop: Some(Crop::None),
        min_depth: Some(1e-3),
        max_depth: Some(10.0),
        scaling,
        ..Default::default()
    };
    EvalConfig::resolve(protocol(name).unwrap(), Dataset::Generic, ov).unwrap()
}

/// Depth maps in (0.5, 9) m with some holes (0), and a prediction near them.
fn maps() -> impl Strategy<Value = (DepthMap, DepthMap)> {
    let gt = prop::collection::vec(prop_oneof![1 => Just(0.0f32), 9 => 0.5f32..9.0], W * H);
    let noise = prop::collection::vec(0.7f32..1.4, W * H);
    (gt, noise).prop_filter_map("needs valid pixels", |(gt, noise)| {
        if gt.iter().filter(|&&v| v > 0.0).count() < 8 {
            return None;
        }
        let pred = gt
            .iter()
            .zip(&noise)
            .map(|(g, n)| if *g > 0.0 { g * n } else { 3.0 })
            .collect();
        Some((
            DepthMap::new(W, H, gt).unwrap(),
            DepthMap::new(W, H, pred).unwrap(),
        ))
    })
}

fn times(map: &DepthMap, k: f32) -> DepthMap {
    DepthMap::new(
        map.width(),
        map.height(),
        map.data().iter().map(|v| v * k).collect(),
    )
    .unwrap()
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    /// Median and mean scaling make the score blind to the prediction's scale.
    #[test]
    fn median_and_mean_scaling_are_scale_invariant((gt, pred) in maps(), k in 0.2f32..5.0) {
        for (name, scaling) in [("p3depth", None), ("monodepth2", None), ("p3depth", Some(Scaling::Mean)), ("marigold", None)] {
            // No caps here, so clipping cannot break the invariance.
            let mut cfg = config(name, scaling);
            cfg.max_depth = f64::INFINITY;
            cfg.gt_max = f64::INFINITY;
            cfg.protocol.clip_before_scaling = false;
            let a = score(&gt, &pred, &cfg).unwrap();
            let b = score(&gt, &times(&pred, k), &cfg).unwrap();
            prop_assert_eq!(a.valid_pixels, b.valid_pixels);
            // k * pred is rounded to float32, so the scaled predictions agree up
            // to rounding, and a pixel whose ratio lies within rounding of 1.25
            // (or 1.25^2, 1.25^3) may flip: d1-d3 may differ by one pixel's
            // share, as in the disparity test below (a case is kept in
            // eval_properties.proptest-regressions; the code before this
            // session's changes, f5b41d9, fails it the same way).
            let one_pixel = 1.0 / a.valid_pixels as f64;
            for (i, (x, y)) in a.metrics.values().iter().zip(b.metrics.values()).enumerate() {
                let tolerance = if i >= 6 { one_pixel + 1e-12 } else { 1e-5 * x.abs().max(1e-3) };
                prop_assert!((x - y).abs() <= tolerance, "{} {:?} metric {}: {} vs {}", name, scaling, i, x, y);
            }
        }
    }

    /// Disparity alignment makes the score blind to an affine map of the disparity.
    #[test]
    fn disparity_alignment_is_affine_invariant((gt, pred) in maps(), a in 0.2f32..5.0, b in 0.0f32..1.0) {
        let cfg = config("marigold-disparity", None);
        let disp = |k: f32, t: f32| DepthMap::new(W, H, pred.data().iter().map(|&d| k / d + t).collect()).unwrap();
        let x = score(&gt, &disp(1.0, 0.0), &cfg).unwrap();
        let y = score(&gt, &disp(a, b), &cfg).unwrap();
        // The fit recovers the map up to float32 rounding, so a pixel whose
        // ratio lies within rounding of 1.25 (or 1.25^2, 1.25^3) may flip:
        // d1-d3 may differ by one pixel's share (a case of this is kept in
        // eval_properties.proptest-regressions).
        let one_pixel = 1.0 / x.valid_pixels as f64;
        for (k, (u, v)) in x.metrics.values().iter().zip(y.metrics.values()).enumerate() {
            let tolerance = if k >= 6 { one_pixel + 1e-12 } else { 2e-4 * u.abs().max(1e-2) };
            prop_assert!((u - v).abs() <= tolerance, "metric {}: {} vs {}", k, u, v);
        }
    }

    /// A perfect prediction scores abs_rel 0 and d1 1 under every protocol.
    #[test]
    fn a_perfect_prediction_is_perfect((gt, _pred) in maps()) {
        let disparity = DepthMap::new(W, H, gt.data().iter().map(|&g| if g > 0.0 { 1.0 / g } else { 0.0 }).collect()).unwrap();
        for p in PROTOCOLS.iter() {
            if p.metric_set == MetricSet::KittiDevkit {
                // The devkit's nine errors are all exactly 0.
                let s = score(&gt, &gt, &config(p.name, None)).unwrap();
                prop_assert_eq!(s.metrics.values(), [0.0; 9], "{}", p.name);
                continue;
            }
            // A disparity protocol's perfect prediction is the disparity.
            let pred = if p.scaling == LstsqDisparity { &disparity } else { &gt };
            let s = score(&gt, pred, &config(p.name, None)).unwrap();
            prop_assert!(s.metrics.abs_rel.abs() < 1e-6, "{}: {:?}", p.name, s.metrics);
            prop_assert!(s.metrics.rmse.abs() < 1e-5, "{}: {:?}", p.name, s.metrics);
            prop_assert_eq!(s.metrics.d1, 1.0);
            prop_assert!(s.metrics.silog.abs() < 1e-2, "{}: {:?}", p.name, s.metrics);
        }
    }

    /// Valid pixels are exactly the gt pixels inside (min, max).
    #[test]
    fn valid_pixels_follow_the_caps((gt, pred) in maps(), max in 1.0f64..9.0) {
        let mut cfg = config("bts", None);
        cfg.max_depth = max;
        cfg.gt_max = max;
        let want = gt.data().iter().filter(|&&g| g > 1e-3 && g < max as f32).count();
        match score(&gt, &pred, &cfg) {
            Ok(s) => prop_assert_eq!(s.valid_pixels, want),
            Err(e) => prop_assert!(want == 0, "{}", e),
        }
    }
}

fn kitti(name: &str) -> EvalConfig {
    EvalConfig::resolve(protocol(name).unwrap(), Dataset::Kitti, Overrides::default()).unwrap()
}

/// Crop none, caps 1e-3..80, on a dataset without code-base configurations.
fn generic(name: &str) -> EvalConfig {
    let ov = Overrides {
        crop: Some(Crop::None),
        min_depth: Some(1e-3),
        max_depth: Some(80.0),
        ..Default::default()
    };
    EvalConfig::resolve(protocol(name).unwrap(), Dataset::Generic, ov).unwrap()
}

fn map(w: usize, h: usize, v: &[f32]) -> DepthMap {
    DepthMap::new(w, h, v.to_vec()).unwrap()
}

#[test]
fn kb_prediction_is_pasted_or_meets_a_cropped_gt() {
    // 375x1242 gt of 10 m; a 352x1216 prediction of 10 m.
    let gt = DepthMap::new(1242, 375, vec![10.0; 1242 * 375]).unwrap();
    let pred = DepthMap::new(1216, 352, vec![10.0; 1216 * 352]).unwrap();
    for name in ["bts", "zoedepth"] {
        let s = score(&gt, &pred, &kitti(name)).unwrap();
        // Garg crop of the full frame (bts) or of the kb window (zoedepth).
        let want = if name == "bts" {
            (371 - 153) * (1197 - 44)
        } else {
            (349 - 143) * (1172 - 43)
        };
        assert_eq!(s.valid_pixels, want, "{name}");
        assert_eq!(s.metrics.abs_rel, 0.0, "{name}");
        assert_eq!(s.resized_from, None, "{name}");
    }
    // A full-size prediction: marigold and p3depth-code cut it with the
    // ground truth; zoedepth resizes it onto the kb-cut ground truth.
    let full = DepthMap::new(
        1242,
        375,
        (0..1242 * 375).map(|i| 10.0 + (i % 7) as f32 * 0.01).collect(),
    )
    .unwrap();
    for name in ["marigold", "p3depth-code"] {
        assert_eq!(
            score(&gt, &full, &kitti(name)).unwrap().resized_from,
            None,
            "{name}"
        );
    }
    let s = score(&gt, &full, &kitti("zoedepth")).unwrap();
    assert_eq!(s.resized_from, Some((375, 1242)));
    assert_eq!(s.valid_pixels, (349 - 143) * (1172 - 43));
}

#[test]
fn zoedepth_resizes_bilinear_with_aligned_corners() {
    // interpolate([[1, 2], [3, 4]], (3, 3), align_corners=True) is exactly this gt.
    let gt = map(3, 3, &[1.0, 1.5, 2.0, 2.0, 2.5, 3.0, 3.0, 3.5, 4.0]);
    let pred = map(2, 2, &[1.0, 2.0, 3.0, 4.0]);
    let s = score(&gt, &pred, &generic("zoedepth")).unwrap();
    assert_eq!(
        (s.valid_pixels, s.metrics.abs_rel, s.resized_from),
        (9, 0.0, Some((2, 2)))
    );
    // A half-pixel (align_corners=False) resize would not be perfect.
    let off = map(3, 3, &[1.0, 1.25, 1.75, 1.5, 1.75, 2.25, 2.5, 2.75, 3.25]);
    assert!(score(&off, &pred, &generic("zoedepth")).unwrap().metrics.abs_rel > 0.01);
}

#[test]
fn monodepth2_resizes_the_disparity_then_inverts() {
    // Depth [1, 0.25] is disparity [1, 4]; cv2.resize to 4 wide gives
    // [1, 1.75, 3.25, 4] (half-pixel centres), i.e. depth 1/x of those.
    let pred = map(2, 1, &[1.0, 0.25]);
    let gt = map(4, 1, &[1.0, 1.0 / 1.75, 1.0 / 3.25, 0.25]);
    for name in ["monodepth2", "monodepth2-benchmark"] {
        let s = score(&gt, &pred, &generic(name)).unwrap();
        assert_eq!(s.resized_from, Some((1, 2)), "{name}");
        assert!(s.metrics.abs_rel < 1e-7, "{name}: {:?}", s.metrics);
    }
    // Resizing the depth instead would miss: the middle values are 0.8125 and 0.4375.
    let depth_resized = map(4, 1, &[1.0, 0.8125, 0.4375, 0.25]);
    assert!(
        score(&depth_resized, &pred, &generic("monodepth2"))
            .unwrap()
            .metrics
            .abs_rel
            > 0.05
    );
}

#[test]
fn protocols_without_a_resize_rule_refuse_other_sizes() {
    let gt = map(3, 3, &[1.0; 9]);
    let pred = map(2, 2, &[1.0; 4]);
    for name in ["bts", "p3depth", "marigold", "marigold-disparity", "p3depth-code"] {
        let err = score(&gt, &pred, &generic(name)).unwrap_err();
        assert!(
            err.contains("size mismatch") && err.contains("does not resize"),
            "{name}: {err}"
        );
    }
}

#[test]
fn p3depth_code_cuts_nyu_ground_truth_to_its_loader_window() {
    let cfg = EvalConfig::resolve(
        protocol("p3depth-code").unwrap(),
        Dataset::Nyu,
        Overrides::default(),
    )
    .unwrap();
    // Ground truth 2 m inside rows 45:471, cols 41:601, 5 m outside.
    let mut gt = vec![5.0f32; 480 * 640];
    for r in 45..471 {
        gt[r * 640 + 41..r * 640 + 601].fill(2.0);
    }
    let gt = map(640, 480, &gt);
    let small = DepthMap::new(560, 426, vec![2.0; 560 * 426]).unwrap();
    let s = score(&gt, &small, &cfg).unwrap();
    assert_eq!((s.valid_pixels, s.metrics.abs_rel), (426 * 560, 0.0));
    let full = DepthMap::new(640, 480, vec![2.0; 640 * 480]).unwrap();
    assert_eq!(score(&gt, &full, &cfg).unwrap(), s);
}

#[test]
fn eigen_crop_on_other_sizes_is_numpy_slicing() {
    // ZoeDepth's DIODE config applies eval_mask[45:471, 41:601] to 768x1024 frames.
    let cfg = EvalConfig::resolve(
        protocol("zoedepth").unwrap(),
        Dataset::Diode,
        Overrides::default(),
    )
    .unwrap();
    let gt = DepthMap::new(1024, 768, vec![3.0; 1024 * 768]).unwrap();
    let s = score(&gt, &gt, &cfg).unwrap();
    assert_eq!((s.valid_pixels, s.crop_off_size), ((471 - 45) * (601 - 41), true));
    let _ = Split::Eigen;
}
