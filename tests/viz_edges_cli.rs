//! `p3d-tools viz edges` on the iBims-1 fixture: the picture's size and
//! colours against its JSON counts, the counts against the fixture's edges and
//! the official script's Canny maps, the numbers against the script's, and bad
//! inputs refused with exit 2 and no picture.
mod common;
use common::*;
use p3d_tools::eval::ibims::scene::read_prediction;
use p3d_tools::io::mat::{read_mat, write_mat, MatData, MatValue, Matrix, WriteValue};
use p3d_tools::io::{write_depth, DepthScale};
use p3d_tools::DepthMap;
use std::path::{Path, PathBuf};

const NAME: &str = "synth_office_01";

fn p(path: &Path) -> &str {
    path.to_str().unwrap()
}

fn gt() -> PathBuf {
    fixtures().join(format!("ibims/gt/{NAME}.mat"))
}

fn pred(case: &str) -> PathBuf {
    fixtures().join(format!("ibims/pred_{case}/{NAME}_results.mat"))
}

/// Runs `viz edges` with `--json -`, expecting exit 0; returns the JSON and stderr.
fn edges(gt: &Path, pred: &Path, out: &Path, extra: &[&str]) -> (serde_json::Value, String) {
    let mut args = vec![
        "viz",
        "edges",
        "--gt",
        p(gt),
        "--pred",
        p(pred),
        "-o",
        p(out),
        "--json",
        "-",
    ];
    args.extend(extra);
    let o = run(&args);
    assert_eq!(o.status.code(), Some(0), "{args:?}\n{}", stderr(&o));
    let j = serde_json::from_slice(&o.stdout).unwrap_or_else(|e| panic!("not JSON ({e}): {}", stdout(&o)));
    (j, stderr(&o))
}

fn count(j: &serde_json::Value, k: &str) -> usize {
    j["edges"][k]
        .as_u64()
        .unwrap_or_else(|| panic!("edges.{k} in {j}")) as usize
}

/// Pixels of each edge colour in the image part (above the legend).
fn colour_counts(img: &image::RgbImage, height: u32) -> [usize; 4] {
    let colours = [[0, 255, 0], [255, 0, 0], [0, 255, 255], [255, 0, 255]];
    let mut n = [0; 4];
    for (_, y, px) in img.enumerate_pixels() {
        if y < height {
            if let Some(k) = colours.iter().position(|c| *c == px.0) {
                n[k] += 1;
            }
        }
    }
    n
}

fn expected() -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(fixtures().join("ibims/expected.json")).unwrap()).unwrap()
}

fn close(a: f64, b: f64, rel: f64) -> bool {
    (a - b).abs() <= rel * b.abs().max(1e-12)
}

#[test]
fn the_picture_shows_the_counts_the_json_gives() {
    let dir = tempfile::tempdir().unwrap();
    let gt_edges: usize = read_mat(&gt())
        .unwrap()
        .field("data", "edges")
        .unwrap()
        .to_f64()
        .iter()
        .filter(|&&v| v == 1.0)
        .count();
    assert_eq!(gt_edges, 1779, "the fixture's README");
    let want = expected();
    let mut missed = Vec::new();
    for case in ["near_perfect", "blurred"] {
        let out = dir.path().join(format!("{case}.png"));
        let (j, err) = edges(&gt(), &pred(case), &out, &["--planes"]);
        assert!(
            err.starts_with(&format!("{NAME}: gt edges 1779 (matched ")),
            "{err}"
        );
        let img = image::open(&out).unwrap().into_rgb8();
        let legend = j["legend_height"].as_u64().unwrap() as u32;
        assert!(legend > 0);
        assert_eq!(img.dimensions(), (640, 480 + legend), "{case}");
        let [green, red, cyan, magenta] = colour_counts(&img, 480);
        assert_eq!(
            count(&j, "gt_matched") + count(&j, "gt_missed"),
            gt_edges,
            "{case}"
        );
        assert_eq!(count(&j, "gt"), gt_edges);
        assert_eq!(
            (green, red),
            (count(&j, "gt_matched"), count(&j, "gt_missed")),
            "{case}"
        );
        assert_eq!(
            cyan,
            count(&j, "pred_matched") - count(&j, "coincident"),
            "{case}"
        );
        assert_eq!(magenta, count(&j, "pred_spurious"), "{case}");
        assert_eq!(
            count(&j, "pred_matched") + count(&j, "pred_spurious"),
            count(&j, "pred")
        );
        // The predicted edges are the official script's Canny map.
        let canny = image::open(fixtures().join(format!("ibims/canny_{case}/{NAME}.png")))
            .unwrap()
            .into_luma8();
        let script_edges = canny.as_raw().iter().filter(|&&v| v == 255).count();
        assert_eq!(count(&j, "pred"), script_edges, "{case}");
        // dbe_acc, dbe_com and the plane errors are the script's numbers.
        let per = &want["cases"][case]["per_image"][NAME];
        for k in ["dbe_acc", "dbe_com"] {
            let (got, w) = (j[k].as_f64().unwrap(), per["values"][k].as_f64().unwrap());
            assert!(close(got, w, 1e-6), "{case} {k}: {got} vs {w}");
        }
        let planes = j["planes"].as_array().unwrap();
        let want_planes = per["planes"].as_array().unwrap();
        assert_eq!(planes.len(), want_planes.len(), "{case}");
        for (g, w) in planes.iter().zip(want_planes) {
            assert_eq!((&g["kind"], &g["label"]), (&w["kind"], &w["label"]));
            assert_eq!(g["valid_pixels"], w["n_valid_px"]);
            for k in ["pe_fla", "pe_ori"] {
                let (a, b) = (g[k].as_f64().unwrap(), w[k].as_f64().unwrap());
                assert!(close(a, b, 1e-6), "{case} {k}: {a} vs {b}");
            }
        }
        missed.push(count(&j, "gt_missed"));
    }
    assert!(
        missed[0] < missed[1],
        "near_perfect misses fewer GT edge pixels than blurred: {missed:?}"
    );
}

#[test]
fn without_planes_the_image_is_grey_under_the_edges_and_the_numbers_stay() {
    let dir = tempfile::tempdir().unwrap();
    let (with, without) = (dir.path().join("with.png"), dir.path().join("without.png"));
    let (jw, _) = edges(&gt(), &pred("noisy"), &with, &["--planes"]);
    let (j, _) = edges(&gt(), &pred("noisy"), &without, &[]);
    assert_eq!(
        j["planes"], jw["planes"],
        "plane numbers with or without --planes"
    );
    assert!(j["legend_height"].as_u64() < jw["legend_height"].as_u64());
    let img = image::open(&without).unwrap().into_rgb8();
    let tinted = |img: &image::RgbImage| {
        img.enumerate_pixels()
            .filter(|(_, y, px)| *y < 480 && !(px.0[0] == px.0[1] && px.0[1] == px.0[2]))
            .count()
    };
    let edge_pixels: usize = colour_counts(&img, 480).iter().sum();
    assert_eq!(tinted(&img), edge_pixels, "only the edges are coloured");
    let img = image::open(&with).unwrap().into_rgb8();
    assert!(tinted(&img) > edge_pixels + 100_000, "the planes are tinted");
    // Plain output: the summary on stdout.
    let o = run(&[
        "viz",
        "edges",
        "--gt",
        p(&gt()),
        "--pred",
        p(&pred("noisy")),
        "-o",
        p(&without),
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let text = stdout(&o);
    assert!(text.starts_with(&format!("{NAME}: gt edges 1779")), "{text}");
    assert!(
        text.contains("dbe_acc") && text.contains("wall") && text.contains("pe_ori"),
        "{text}"
    );
}

#[test]
fn a_depth_file_prediction_gives_the_same_numbers() {
    let dir = tempfile::tempdir().unwrap();
    let (h, w, depth) = read_prediction(&pred("blurred"), 1000.0).unwrap();
    let npy = dir.path().join(format!("{NAME}.npy"));
    write_depth(
        &npy,
        &DepthMap::new(w, h, depth.to_f32()).unwrap(),
        DepthScale::png(1000.0),
    )
    .unwrap();
    let (a, _) = edges(&gt(), &pred("blurred"), &dir.path().join("a.png"), &[]);
    let (b, _) = edges(&gt(), &npy, &dir.path().join("b.png"), &[]);
    for k in ["edges", "dbe_acc", "dbe_com", "planes"] {
        assert_eq!(a[k], b[k], "{k}");
    }
}

/// `name`'s ground truth with the field `drop` left out.
fn without_field(dst: &Path, drop: &str) {
    let m = read_mat(&gt()).unwrap();
    let MatValue::Struct(s) = m.var("data").unwrap() else {
        panic!("data is a struct")
    };
    let fields: Vec<(&str, &Matrix)> = s
        .fields
        .iter()
        .zip(&s.elements[0])
        .filter(|(f, _)| *f != drop)
        .filter_map(|(f, v)| match v {
            MatValue::Matrix(mx) => Some((f.as_str(), mx)),
            _ => None,
        })
        .collect();
    write_mat(dst, &[("data", WriteValue::Struct(fields))], true).unwrap();
}

#[test]
fn bad_inputs_exit_2_name_the_file_and_write_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out.png");
    let no_edges = dir.path().join("no_edges.mat");
    without_field(&no_edges, "edges");
    let no_rgb = dir.path().join("no_rgb.mat");
    without_field(&no_rgb, "rgb");
    let small = dir.path().join("small_results.mat");
    let m = Matrix::new(vec![2, 3], MatData::F32(vec![1.0; 6])).unwrap();
    write_mat(&small, &[("pred_depths", WriteValue::Matrix(&m))], true).unwrap();
    let wrong_var = dir.path().join("wrong_results.mat");
    write_mat(&wrong_var, &[("depth", WriteValue::Matrix(&m))], true).unwrap();
    let missing = dir.path().join("missing.mat");
    let good_pred = pred("noisy");
    let cases: [(&Path, &Path, &[&str]); 5] = [
        (&missing, &good_pred, &["missing.mat"]),
        (&no_edges, &good_pred, &["no_edges.mat", "edges"]),
        (&no_rgb, &good_pred, &["no_rgb.mat", "rgb"]),
        (&gt(), &small, &["small_results.mat", "2x3", "480x640"]),
        (&gt(), &wrong_var, &["wrong_results.mat", "pred_depths"]),
    ];
    for (g, pr, words) in cases {
        let o = run(&["viz", "edges", "--gt", p(g), "--pred", p(pr), "-o", p(&out)]);
        assert_eq!(o.status.code(), Some(2), "{g:?} {pr:?}: {}", stderr(&o));
        for w in words {
            assert!(stderr(&o).contains(w), "{g:?} {pr:?}: {w:?} in {}", stderr(&o));
        }
        assert!(!out.exists(), "no picture for {g:?} {pr:?}");
    }
    let o = run(&[
        "viz",
        "edges",
        "--gt",
        p(&gt()),
        "--pred",
        p(&good_pred),
        "-o",
        p(&out),
        "--max-ori",
        "0",
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert!(!out.exists());
    let o = run(&["viz", "edges", "--no-such-flag"]);
    assert_eq!(o.status.code(), Some(2));
}
