//! Properties every protocol must have, on random depth maps.
use p3d_tools::crop::Crop;
use p3d_tools::eval::score;
use p3d_tools::protocol::{protocol, Dataset, EvalConfig, Overrides, Split, PROTOCOLS};
use p3d_tools::scaling::Scaling;
use p3d_tools::DepthMap;
use proptest::prelude::*;

const W: usize = 24;
const H: usize = 16;

fn config(name: &str, scaling: Option<Scaling>) -> EvalConfig {
    let ov = Overrides {
        crop: Some(Crop::None),
        scaling,
        ..Default::default()
    };
    EvalConfig::resolve(protocol(name).unwrap(), Dataset::Generic, Split::None, ov).unwrap()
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
            cfg.protocol.clip_before_scaling = false;
            let a = score(&gt, &pred, &cfg).unwrap();
            let b = score(&gt, &times(&pred, k), &cfg).unwrap();
            prop_assert_eq!(a.valid_pixels, b.valid_pixels);
            for (x, y) in a.metrics.values().iter().zip(b.metrics.values()) {
                prop_assert!((x - y).abs() <= 1e-5 * x.abs().max(1e-3), "{} {:?}: {} vs {}", name, scaling, x, y);
            }
        }
    }

    /// A perfect prediction scores abs_rel 0 and d1 1 under every protocol.
    #[test]
    fn a_perfect_prediction_is_perfect((gt, _pred) in maps()) {
        for p in PROTOCOLS.iter() {
            let s = score(&gt, &gt, &config(p.name, None)).unwrap();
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
        let want = gt.data().iter().filter(|&&g| g > 1e-3 && g < max as f32).count();
        match score(&gt, &pred, &cfg) {
            Ok(s) => prop_assert_eq!(s.valid_pixels, want),
            Err(e) => prop_assert!(want == 0, "{}", e),
        }
    }
}

#[test]
fn kb_prediction_is_pasted_or_meets_a_cropped_gt() {
    // 375x1242 gt of 10 m; a 352x1216 prediction of 10 m except one stripe.
    let gt = DepthMap::new(1242, 375, vec![10.0; 1242 * 375]).unwrap();
    let pred = DepthMap::new(1216, 352, vec![10.0; 1216 * 352]).unwrap();
    let ov = Overrides::default();
    for name in ["bts", "zoedepth"] {
        let cfg = EvalConfig::resolve(protocol(name).unwrap(), Dataset::Kitti, Split::Garg, ov).unwrap();
        let s = score(&gt, &pred, &cfg).unwrap();
        // Garg crop of the full frame (bts) or of the kb window (zoedepth).
        let want = if name == "bts" {
            (371 - 153) * (1197 - 44)
        } else {
            (349 - 143) * (1172 - 43)
        };
        assert_eq!(s.valid_pixels, want, "{name}");
        assert_eq!(s.metrics.abs_rel, 0.0, "{name}");
    }
}
