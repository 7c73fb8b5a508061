//! Unit tests: every branch of the system construction, and the fast solver against
//! independent solvers of the same system.

use super::system::{window_weights, ColorizationSystem, DIAG, NEIGHBOURS};
use super::*;

/// Deterministic pseudo-random numbers (SplitMix64), so tests need no extra crate.
struct Rng(u64);
impl Rng {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E3779B97F4A7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58476D1CE4E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D049BB133111EB);
        z ^ (z >> 31)
    }
    fn unit(&mut self) -> f64 {
        (self.next() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }
}

/// A random frame: smooth-ish colours with edges, depths in 0.5..9.5 m, `holes` of
/// the pixels missing (0), a few at exactly 10 m.
fn random_frame(w: usize, h: usize, holes: f64, seed: u64) -> (Vec<u8>, Vec<f32>) {
    let mut rng = Rng(seed);
    let mut rgb = Vec::with_capacity(3 * w * h);
    let mut depth = Vec::with_capacity(w * h);
    for r in 0..h {
        for c in 0..w {
            let edge = if (r * 3 + c * 2) % 11 < 5 { 60.0 } else { 0.0 };
            for k in 0..3 {
                let v = 90.0 + edge + 40.0 * ((r + k) as f64 * 0.3).sin() + 25.0 * rng.unit();
                rgb.push(v.clamp(0.0, 255.0) as u8);
            }
            let u = rng.unit();
            depth.push(if u < holes {
                0.0
            } else if u < holes + 0.01 {
                10.0
            } else {
                (0.5 + 9.0 * rng.unit()) as f32
            });
        }
    }
    (rgb, depth)
}

/// Dense Gaussian elimination with partial pivoting: an independent reference.
fn dense_solve(sys: &ColorizationSystem) -> Vec<f64> {
    let n = sys.width() * sys.height();
    let mut a = vec![0.0f64; n * n];
    for (r, c, v) in sys.triplets() {
        a[r * n + c] += v;
    }
    let mut b = sys.rhs().to_vec();
    for k in 0..n {
        let p = (k..n)
            .max_by(|&i, &j| a[i * n + k].abs().total_cmp(&a[j * n + k].abs()))
            .unwrap();
        if p != k {
            for c in 0..n {
                a.swap(k * n + c, p * n + c);
            }
            b.swap(k, p);
        }
        for i in k + 1..n {
            let f = a[i * n + k] / a[k * n + k];
            if f != 0.0 {
                for c in k..n {
                    a[i * n + c] -= f * a[k * n + c];
                }
                b[i] -= f * b[k];
            }
        }
    }
    let mut x = vec![0.0; n];
    for k in (0..n).rev() {
        let mut s = b[k];
        for c in k + 1..n {
            s -= a[k * n + c] * x[c];
        }
        x[k] = s / a[k * n + k];
    }
    x
}

fn max_abs_diff(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0.0, f64::max)
}

fn solve_with_leaf(sys: &ColorizationSystem, leaf: usize) -> Vec<f64> {
    let sym = nd::Symbolic::new(sys.width(), sys.height(), leaf);
    multifrontal::solve(&sym, &Default::default(), &sys.coef, &sys.rhs, true)
}

#[test]
fn fast_solver_matches_dense_elimination() {
    for &(w, h, seed) in &[
        (7, 5, 1),
        (13, 11, 2),
        (5, 7, 3),
        (1, 12, 4),
        (9, 1, 5),
        (2, 2, 6),
    ] {
        let (rgb, depth) = random_frame(w, h, 0.4, seed);
        let sys = ColorizationSystem::new(&rgb, &depth, w, h, &FillOptions::default()).unwrap();
        let reference = dense_solve(&sys);
        for leaf in [1, 2, 4, 9, nd::DEFAULT_LEAF_AREA, 1000] {
            let x = solve_with_leaf(&sys, leaf);
            let d = max_abs_diff(&x, &reference);
            assert!(d < 1e-12, "{w}x{h} leaf {leaf}: max diff {d:e}");
        }
        let x = FillSolver::new(w, h).unwrap().solve_normalised(&sys).unwrap();
        assert!(sys.relative_residual(&x) < 1e-13);
    }
}

/// A size whose upper fronts exceed `SMALL_FRONT`, so the blocked faer path (and the
/// recursive square LU) runs, checked against faer's own sparse LU (with pivoting).
#[test]
fn fast_solver_matches_faer_sparse_lu_mid_size() {
    use faer::linalg::solvers::Solve;
    use faer::sparse::{SparseColMat, Triplet};
    let (w, h) = (64, 48);
    let (rgb, depth) = random_frame(w, h, 0.5, 7);
    let sys = ColorizationSystem::new(&rgb, &depth, w, h, &FillOptions::default()).unwrap();
    let n = w * h;
    let trips: Vec<_> = sys
        .triplets()
        .into_iter()
        .map(|(r, c, v)| Triplet::new(r, c, v))
        .collect();
    let a = SparseColMat::<usize, f64>::try_new_from_triplets(n, n, &trips).unwrap();
    let lu = a.sp_lu().unwrap();
    let b = faer::Mat::from_fn(n, 1, |i, _| sys.rhs()[i]);
    let xr = lu.solve(b.as_ref());
    let reference: Vec<f64> = (0..n).map(|i| xr[(i, 0)]).collect();
    let solver = FillSolver::new(w, h).unwrap();
    // both storage layouts occur: split fronts with ring rows, and single-block fronts
    assert!(solver
        .sym
        .nodes
        .iter()
        .any(|nd| nd.split_row == nd.npiv && nd.m() > nd.npiv));
    assert!(solver.sym.nodes.iter().any(|nd| nd.split_row == nd.m()));
    let x = solver.solve_normalised(&sys).unwrap();
    let d = max_abs_diff(&x, &reference);
    assert!(d < 1e-12, "max diff {d:e}");
    assert!(sys.relative_residual(&x) < 1e-13);
    // a different leaf size gives a different tree, same answer
    let d = max_abs_diff(&solve_with_leaf(&sys, 64), &reference);
    assert!(d < 1e-12, "leaf 64: max diff {d:e}");
}

/// The dense kernels alone, on a front large enough to recurse several times.
#[test]
fn partial_lu_blocked_matches_unblocked() {
    let mut rng = Rng(11);
    let (m, s) = (230, 170);
    let nc = m + 1;
    let mut f = vec![0.0; m * nc];
    for j in 0..nc {
        for i in 0..m {
            f[j * m + i] = if i == j {
                4.0 + rng.unit()
            } else {
                (rng.unit() - 0.5) * 0.02
            };
        }
    }
    let mut a = f.clone();
    let mut b = f.clone();
    dense::partial_lu(&mut a, m, nc, s, faer::Par::Seq);
    // reference: plain elimination, written out here
    for j in 0..s {
        let p = b[j * m + j];
        for i in j + 1..m {
            b[j * m + i] /= p;
        }
        for c in j + 1..nc {
            let t = b[c * m + j];
            for i in j + 1..m {
                b[c * m + i] -= b[j * m + i] * t;
            }
        }
    }
    assert!(max_abs_diff(&a, &b) < 1e-13);
    let mut c = f.clone();
    dense::partial_lu(&mut c, m, nc, s, faer::Par::rayon(2));
    assert!(max_abs_diff(&c, &b) < 1e-13);
}

fn row_of(sys: &ColorizationSystem, p: usize) -> Vec<(usize, f64)> {
    let mut r: Vec<_> = sys
        .triplets()
        .into_iter()
        .filter(|&(i, _, _)| i == p)
        .map(|(_, c, v)| (c, v))
        .collect();
    r.sort_by_key(|&(c, _)| c);
    r
}

#[test]
fn borders_have_3_5_and_8_neighbours_and_rows_sum_to_zero() {
    let (w, h) = (6, 5);
    let (rgb, depth) = random_frame(w, h, 0.5, 3);
    let sys = ColorizationSystem::new(&rgb, &depth, w, h, &FillOptions::default()).unwrap();
    let count = |p: usize| row_of(&sys, p).len() - 1;
    assert_eq!(count(0), 3); // corner
    assert_eq!(count(w - 1), 3);
    assert_eq!(count(w * (h - 1)), 3);
    assert_eq!(count(w * h - 1), 3);
    assert_eq!(count(2), 5); // top edge
    assert_eq!(count(w * 2), 5); // left edge
    assert_eq!(count(w * 2 + w - 1), 5); // right edge
    assert_eq!(count(w * (h - 1) + 3), 5); // bottom edge
    assert_eq!(count(w * 2 + 2), 8); // interior
    for p in 0..w * h {
        let row = row_of(&sys, p);
        let diag = row.iter().find(|&&(c, _)| c == p).unwrap().1;
        let off: f64 = row.iter().filter(|&&(c, _)| c != p).map(|&(_, v)| v).sum();
        let expect_diag = if sys.known()[p] { 2.0 } else { 1.0 };
        assert_eq!(diag, expect_diag);
        assert!((off + 1.0).abs() < 1e-14, "weights of {p} sum to {}", -off);
    }
}

/// Corner pixel weights computed by hand from the toolbox's formulas.
#[test]
fn corner_weights_follow_the_toolbox_formula() {
    // 2x2 image: every pixel is a corner with 3 neighbours.
    let rgb = [10u8, 20, 30, 200, 100, 50, 0, 0, 0, 255, 255, 255];
    let depth = [1.0f32, 0.0, 0.0, 2.0];
    let sys = ColorizationSystem::new(&rgb, &depth, 2, 2, &FillOptions::default()).unwrap();
    let g: Vec<f64> = rgb
        .chunks(3)
        .map(|p| {
            p[0] as f64 / 255.0 * 0.298936021293775
                + p[1] as f64 / 255.0 * 0.587043074451121
                + p[2] as f64 / 255.0 * 0.114020904255103
        })
        .collect();
    // pixel 0: neighbours 1, 2, 3 (window order), centre 0
    let all = [g[1], g[2], g[3], g[0]];
    let mean = all.iter().sum::<f64>() / 4.0;
    let var = all.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / 4.0;
    let mgv = [g[1], g[2], g[3]]
        .iter()
        .map(|v| (v - g[0]).powi(2))
        .fold(f64::MAX, f64::min);
    let csig = (0.6 * var).max(-mgv / 0.01f64.ln()).max(2e-6);
    let e: Vec<f64> = [g[1], g[2], g[3]]
        .iter()
        .map(|v| (-(v - g[0]).powi(2) / csig).exp())
        .collect();
    let sum: f64 = e.iter().sum();
    let row = row_of(&sys, 0);
    assert_eq!(row.len(), 4);
    for (k, q) in [1usize, 2, 3].iter().enumerate() {
        let v = row.iter().find(|&&(c, _)| c == *q).unwrap().1;
        assert!((v + e[k] / sum).abs() < 1e-15);
    }
    assert_eq!(sys.scale(), 2.0);
    assert_eq!(sys.rhs(), &[0.5, 0.0, 0.0, 1.0]);
}

#[test]
fn flat_gray_hits_the_2e_6_floor() {
    let g = [0.5; 8];
    let mut w = [0.0; 8];
    window_weights(&g, 0.5, &mut w);
    assert!(w.iter().all(|&v| (v - 0.125).abs() < 1e-16));
    // a tiny variation: 0.6 var and the mgv floor are both below 2e-6, so the 2e-6
    // floor decides the weights
    let g = [0.5, 0.5005, 0.5, 0.5, 0.5, 0.5, 0.5, 0.5];
    window_weights(&g, 0.5, &mut w);
    let e1 = (-(0.5005f64 - 0.5).powi(2) / 2e-6).exp();
    let sum = 7.0 + e1;
    assert!((w[1] - e1 / sum).abs() < 1e-15);
    assert!((w[0] - 1.0 / sum).abs() < 1e-15);
}

#[test]
fn mgv_floor_keeps_the_closest_neighbour_at_one_percent() {
    // centre 0, neighbours 1, 1, 1.2: 0.6 * var = 0.132 < -1 / ln 0.01 = 0.217
    let g = [1.0, 1.0, 1.2];
    let mut w = [0.0; 3];
    window_weights(&g, 0.0, &mut w);
    let csig = -1.0 / 0.01f64.ln();
    let e = [0.01f64, 0.01, (-1.44 / csig).exp()];
    let sum: f64 = e.iter().sum();
    for k in 0..3 {
        assert!(
            (w[k] - e[k] / sum).abs() < 1e-15,
            "{k}: {} vs {}",
            w[k],
            e[k] / sum
        );
    }
    // and when 0.6 var is larger, it is used as is
    let g = [1.0, 1.0, 2.0];
    window_weights(&g, 0.0, &mut w);
    let all = [1.0, 1.0, 2.0, 0.0f64];
    let mean = 1.0;
    let csig = 0.6 * all.iter().map(|v| (v - mean) * (v - mean)).sum::<f64>() / 4.0;
    let e = [(-1.0 / csig).exp(), (-1.0 / csig).exp(), (-4.0 / csig).exp()];
    let sum: f64 = e.iter().sum();
    for k in 0..3 {
        assert!((w[k] - e[k] / sum).abs() < 1e-15);
    }
}

#[test]
fn single_known_pixel_gives_a_constant() {
    let (w, h) = (9, 7);
    let (rgb, _) = random_frame(w, h, 0.0, 9);
    let mut depth = vec![0.0f32; w * h];
    depth[3 * w + 4] = 3.25;
    let out = fill_depth_colorization(&rgb, &depth, w, h, &FillOptions::default()).unwrap();
    assert!(out.iter().all(|&v| (v - 3.25).abs() < 1e-12), "{out:?}");
}

#[test]
fn one_pixel_image_has_no_neighbours() {
    // The toolbox's row is then the diagonal alone: (1 + alpha) x = alpha * 1.
    let out = fill_depth_colorization(&[10, 20, 30], &[4.0f32], 1, 1, &FillOptions::default()).unwrap();
    assert_eq!(out, vec![2.0]);
}

#[test]
fn missing_rules_zero_ten_and_nan() {
    let (w, h) = (5, 4);
    let (rgb, _) = random_frame(w, h, 0.0, 10);
    let mut depth = vec![0.0f32; w * h];
    depth[7] = 2.0;
    depth[3] = 10.0; // missing: must not pull the answer nor set the scale
    depth[12] = f32::NAN;
    depth[15] = f32::INFINITY;
    let sys = ColorizationSystem::new(&rgb, &depth, w, h, &FillOptions::default()).unwrap();
    let known: Vec<usize> = (0..w * h).filter(|&p| sys.known()[p]).collect();
    assert_eq!(known, vec![7]);
    assert_eq!(sys.scale(), 2.0);
    let out = fill_depth_colorization(&rgb, &depth, w, h, &FillOptions::default()).unwrap();
    assert!(out.iter().all(|&v| (v - 2.0).abs() < 1e-12));
    // 9.999 m is a measurement
    depth[3] = 9.999;
    let sys = ColorizationSystem::new(&rgb, &depth, w, h, &FillOptions::default()).unwrap();
    assert!(sys.known()[3]);
    assert_eq!(sys.scale(), 9.999f32 as f64);
}

#[test]
fn errors_are_values_not_panics() {
    let (w, h) = (4, 3);
    let rgb = vec![128u8; 3 * w * h];
    let opts = FillOptions::default();
    let all_missing = [
        0.0f32,
        10.0,
        f32::NAN,
        0.0,
        0.0,
        0.0,
        0.0,
        0.0,
        0.0,
        0.0,
        0.0,
        0.0,
    ];
    assert_eq!(
        fill_depth_colorization(&rgb, &all_missing, w, h, &opts),
        Err(FillError::AllMissing)
    );
    let depth = vec![1.0f32; w * h];
    assert!(matches!(
        fill_depth_colorization(&rgb[1..], &depth, w, h, &opts),
        Err(FillError::SizeMismatch { what: "rgb", .. })
    ));
    assert!(matches!(
        fill_depth_colorization(&rgb, &depth[1..], w, h, &opts),
        Err(FillError::SizeMismatch { what: "depth", .. })
    ));
    assert!(matches!(
        fill_depth_colorization(&rgb, &depth, 0, h, &opts),
        Err(FillError::BadSize { .. })
    ));
    for alpha in [0.0, -1.0, f64::NAN, f64::INFINITY] {
        let o = FillOptions { alpha, ..opts };
        assert!(matches!(
            fill_depth_colorization(&rgb, &depth, w, h, &o),
            Err(FillError::InvalidAlpha(_))
        ));
    }
    let solver = FillSolver::new(w + 1, h).unwrap();
    assert!(matches!(
        solver.solve_normalised(&ColorizationSystem::new(&rgb, &depth, w, h, &opts).unwrap()),
        Err(FillError::SolverSize { .. })
    ));
    assert!(FillError::AllMissing.to_string().contains("no valid pixel"));
}

#[test]
fn alpha_and_paste_known() {
    let (w, h) = (11, 8);
    let (rgb, depth) = random_frame(w, h, 0.3, 12);
    let solver = FillSolver::new(w, h).unwrap();
    let base = solver.fill(&rgb, &depth, &FillOptions::default()).unwrap();
    let pasted = solver
        .fill(
            &rgb,
            &depth,
            &FillOptions {
                paste_known: true,
                ..Default::default()
            },
        )
        .unwrap();
    let mut n_known = 0;
    for p in 0..w * h {
        let d = depth[p] as f64;
        if d != 0.0 && d != 10.0 {
            n_known += 1;
            assert_eq!(pasted[p], d);
        } else {
            assert_eq!(pasted[p], base[p]);
        }
    }
    assert!(n_known > 0);
    // the toolbox does not paste: known pixels move
    assert!((0..w * h).any(|p| depth[p] != 0.0 && (base[p] - depth[p] as f64).abs() > 1e-3));
    // a large alpha pins known pixels to their measurement
    let pinned = solver
        .fill(
            &rgb,
            &depth,
            &FillOptions {
                alpha: 1e9,
                ..Default::default()
            },
        )
        .unwrap();
    for p in 0..w * h {
        let d = depth[p] as f64;
        if d != 0.0 && d != 10.0 {
            assert!((pinned[p] - d).abs() < 1e-7);
        }
    }
    // alpha changes the system exactly as documented
    let sys = ColorizationSystem::new(
        &rgb,
        &depth,
        w,
        h,
        &FillOptions {
            alpha: 0.25,
            ..Default::default()
        },
    )
    .unwrap();
    for p in 0..w * h {
        let expect = if sys.known()[p] { 1.25 } else { 1.0 };
        assert_eq!(sys.coef[9 * p + DIAG], expect);
    }
    let x = solver.solve_normalised(&sys).unwrap();
    assert!(sys.relative_residual(&x) < 1e-13);
    assert_eq!(NEIGHBOURS.len(), 8);
}

#[test]
fn f64_and_f32_depths_agree() {
    let (w, h) = (10, 6);
    let (rgb, depth) = random_frame(w, h, 0.3, 13);
    let d64: Vec<f64> = depth.iter().map(|&d| d as f64).collect();
    let a = fill_depth_colorization(&rgb, &depth, w, h, &FillOptions::default()).unwrap();
    let b = fill_depth_colorization(&rgb, &d64, w, h, &FillOptions::default()).unwrap();
    assert_eq!(a, b);
}

#[test]
fn solver_is_send_sync_and_reusable_across_threads() {
    fn assert_send_sync<T: Send + Sync>() {}
    assert_send_sync::<FillSolver>();
    use rayon::prelude::*;
    let (w, h) = (40, 30);
    let solver = FillSolver::new(w, h).unwrap();
    let frames: Vec<_> = (0..4).map(|s| random_frame(w, h, 0.3, 100 + s)).collect();
    let par: Vec<Vec<f64>> = frames
        .par_iter()
        .map(|(rgb, d)| solver.fill(rgb, d, &FillOptions::default()).unwrap())
        .collect();
    let opts = FillOptions::default();
    let par_seq: Vec<Vec<f64>> = frames
        .par_iter()
        .map(|(rgb, d)| solver.fill_sequential(rgb, d, &opts).unwrap())
        .collect();
    for (((rgb, d), out), out_seq) in frames.iter().zip(&par).zip(&par_seq) {
        let seq = solver.fill_sequential(rgb, d, &opts).unwrap();
        assert!(max_abs_diff(&seq, out) < 1e-12);
        assert!(max_abs_diff(&seq, out_seq) < 1e-12);
    }
}
