//! The iBims-1 DBE's Canny maps, pixel for pixel: for each of the 7 cases x 3 scenes of
//! `fixtures/ibims` (a copy of shared/golden/ibims), `eval::ibims::canny::ibims_edges` of the prediction must equal
//! the map scikit-image returned inside the official script (`canny_CASE/NAME.png`,
//! 255 = edge) and its edge count (`n_canny_edges` in `expected.json`). The prediction
//! goes in as the script hands it over: `pred_depths` with NaN -> 0, rounded to float32.
use p3d_tools::eval::ibims::canny::ibims_edges;
use p3d_tools::eval::ibims::distance::distance_to_nearest;
use p3d_tools::io::mat::{read_mat, MatData};
use serde_json::Value;
use std::path::{Path, PathBuf};

const CASES: [&str; 7] = [
    "near_perfect",
    "noisy",
    "noisy_f64",
    "blurred",
    "scaled_shifted",
    "holes",
    "constant",
];

fn golden() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures/ibims")
}

fn scenes() -> Vec<String> {
    let list = std::fs::read_to_string(golden().join("imagelist.txt")).unwrap();
    list.lines()
        .map(str::trim)
        .filter(|l| !l.is_empty())
        .map(String::from)
        .collect()
}

/// The prediction as the DBE receives it: NaN -> 0 in the stored dtype (the script's
/// first step), then float32.
fn prediction(case: &str, scene: &str) -> (usize, usize, Vec<f32>) {
    let path = golden().join(format!("pred_{case}/{scene}_results.mat"));
    let file = read_mat(&path).unwrap_or_else(|e| panic!("{e}"));
    let m = file.matrix("pred_depths").unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(m.dims.len(), 2, "{}", path.display());
    let data = match &m.data {
        MatData::F64(v) => v
            .iter()
            .map(|&x| if x.is_nan() { 0.0 } else { x } as f32)
            .collect(),
        _ => m
            .to_f32()
            .unwrap()
            .into_iter()
            .map(|x| if x.is_nan() { 0.0 } else { x })
            .collect(),
    };
    (m.rows(), m.cols(), data)
}

fn reference_map(case: &str, scene: &str) -> (usize, usize, Vec<bool>) {
    let path = golden().join(format!("canny_{case}/{scene}.png"));
    let img = image::open(&path)
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
        .to_luma8();
    assert!(
        img.pixels().all(|p| p.0[0] == 0 || p.0[0] == 255),
        "{}",
        path.display()
    );
    (
        img.height() as usize,
        img.width() as usize,
        img.pixels().map(|p| p.0[0] == 255).collect(),
    )
}

#[test]
fn all_21_maps_match_scikit_image_pixel_for_pixel() {
    let expected: Value =
        serde_json::from_str(&std::fs::read_to_string(golden().join("expected.json")).unwrap()).unwrap();
    let mut failures = Vec::new();
    let mut checked = 0;
    for case in CASES {
        for scene in scenes() {
            let (h, w, pred) = prediction(case, &scene);
            let (rh, rw, want) = reference_map(case, &scene);
            assert_eq!((h, w), (rh, rw), "{case}/{scene}: prediction and map sizes");
            let got = ibims_edges(&pred, h, w);
            let n_want = expected["cases"][case]["per_image"][scene.as_str()]["n_canny_edges"]
                .as_u64()
                .unwrap_or_else(|| panic!("{case}/{scene}: no n_canny_edges in expected.json"));
            let n_got = got.iter().filter(|&&e| e).count() as u64;
            let diffs: Vec<String> = (0..h * w)
                .filter(|&p| got[p] != want[p])
                .take(8)
                .map(|p| format!("(row {}, col {}: got {}, want {})", p / w, p % w, got[p], want[p]))
                .collect();
            if !diffs.is_empty() || n_got != n_want {
                let total = (0..h * w).filter(|&p| got[p] != want[p]).count();
                failures.push(format!(
                    "{case}/{scene}: {n_got} edges (expected.json {n_want}), {total} pixels differ, first {}",
                    diffs.join(" ")
                ));
            }
            checked += 1;
        }
    }
    assert_eq!(checked, 21);
    assert!(
        failures.is_empty(),
        "{} of 21 maps differ:\n{}",
        failures.len(),
        failures.join("\n")
    );
}

#[test]
fn distances_to_the_edges_are_consistent_with_the_maps() {
    // The DBE's second half on a real map: 0 exactly on the edges, at least 1 off them,
    // and never more than one pixel away from a neighbour's distance plus one.
    let (h, w, edges) = reference_map("noisy", "synth_office_01");
    let d = distance_to_nearest(&edges, h, w);
    for p in 0..h * w {
        assert_eq!(d[p] == 0.0, edges[p], "pixel {p}");
        if !edges[p] {
            assert!(d[p] >= 1.0);
        }
        if p % w + 1 < w {
            assert!((d[p] - d[p + 1]).abs() <= 1.0 + 1e-12, "pixel {p}");
        }
        if p + w < h * w {
            assert!((d[p] - d[p + w]).abs() <= 1.0 + 1e-12, "pixel {p}");
        }
    }
}
