//! `eval --from-scores`: the per-image CSVs of shards scored apart merge into
//! the document one run over all the images gives, bit for bit (bootstrap and
//! bands included), whatever order the shards are given in; a lost shard or
//! an image in two shards is an error that names them.
mod common;
use common::*;
use p3d_tools::io::{write_depth, DepthScale};
use p3d_tools::DepthMap;
use std::path::Path;

const MM: DepthScale = DepthScale {
    png: 1000.0,
    float: 1.0,
};
const N: usize = 7;
const SHARDS: usize = 3;

/// Image `i`: a ramp whose slope and prediction error differ per image, so
/// that every per-image figure differs and the float sums depend on order.
fn pair(i: usize) -> (DepthMap, DepthMap) {
    let (h, w) = (480, 640);
    let gt: Vec<f32> = (0..h * w)
        .map(|k| 0.8 + (1.0 + i as f32 * 0.37) * (k % w) as f32 / w as f32 + (k / w) as f32 * 0.003)
        .collect();
    let pred: Vec<f32> = gt
        .iter()
        .enumerate()
        .map(|(k, g)| g * (1.0 + 0.013 * i as f32 + 0.05 * ((k * 7919 + i * 31) % 97) as f32 / 97.0))
        .collect();
    (
        DepthMap::new(w, h, gt).unwrap(),
        DepthMap::new(w, h, pred).unwrap(),
    )
}

/// `all/{gt,pred}` with every image, `shard{s}/{gt,pred}` with every
/// SHARDS-th from s (`--shard s/SHARDS`'s rule).
fn dataset() -> tempfile::TempDir {
    let dir = tempfile::tempdir().unwrap();
    for i in 0..N {
        let (g, p) = pair(i);
        for root in ["all".to_string(), format!("shard{}", i % SHARDS)] {
            write_depth(
                &dir.path().join(format!("{root}/gt/sync_depth_{i:05}.png")),
                &g,
                MM,
            )
            .unwrap();
            write_depth(&dir.path().join(format!("{root}/pred/rgb_{i:05}.png")), &p, MM).unwrap();
        }
    }
    dir
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

const SETTINGS: [&str; 10] = [
    "--dataset",
    "nyu",
    "--protocol",
    "bts",
    "--depth-bands",
    "0,2,10",
    "--bootstrap",
    "300",
    "--seed",
    "11",
];

fn eval(root: &Path, extra: &[&str], code: i32) -> serde_json::Value {
    let (gt, pred) = (root.join("gt"), root.join("pred"));
    let mut args = vec![
        "eval",
        "--quiet",
        "--json",
        "-",
        "--gt",
        s(&gt),
        "--pred",
        s(&pred),
    ];
    args.extend(SETTINGS);
    args.extend(extra);
    run_json(&args, code)
}

fn shard_csvs(dir: &Path) -> Vec<std::path::PathBuf> {
    (0..SHARDS)
        .map(|k| {
            let csv = dir.join(format!("scores{k}.csv"));
            let shard = format!("{k}/{SHARDS}");
            let doc = eval(&dir.join("all"), &["--shard", &shard, "--per-image", s(&csv)], 0);
            // Image i is in shard i mod SHARDS (the ids sort as the indices).
            assert_eq!(doc["images"], (k..N).step_by(SHARDS).count());
            csv
        })
        .collect()
}

fn merge(csvs: &[&Path], extra: &[&str]) -> std::process::Output {
    let mut args = vec!["eval", "--quiet", "--json", "-"];
    args.extend(SETTINGS);
    args.push("--from-scores");
    args.extend(csvs.iter().map(|p| s(p)));
    args.extend(extra);
    run(&args)
}

#[test]
fn shards_merge_into_the_single_run_document_in_any_order() {
    let dir = dataset();
    let one = eval(&dir.path().join("all"), &[], 0);
    let csvs = shard_csvs(dir.path());
    let (gt, pred) = (dir.path().join("all/gt"), dir.path().join("all/pred"));
    for order in [[0, 1, 2], [2, 0, 1], [1, 2, 0]] {
        let files: Vec<&Path> = order.iter().map(|&k| csvs[k].as_path()).collect();
        for extra in [vec![], vec!["--gt", s(&gt), "--pred", s(&pred)]] {
            let o = merge(&files, &extra);
            assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
            let doc: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
            // serde_json prints each f64 in its shortest round-trip form, so
            // equal documents are equal bits.
            assert_eq!(doc, one, "shards {order:?} {extra:?}");
        }
    }
    assert!(one["metrics_ci"].is_object() && one["bands"].is_array());
}

#[test]
fn a_lost_shard_is_an_error_naming_its_images() {
    let dir = dataset();
    let csvs = shard_csvs(dir.path());
    let (gt, pred) = (dir.path().join("all/gt"), dir.path().join("all/pred"));
    let o = merge(&[&csvs[0], &csvs[2]], &["--gt", s(&gt), "--pred", s(&pred)]);
    assert_eq!(o.status.code(), Some(2));
    let err = stderr(&o);
    // Shard 1 holds images 1 and 4.
    assert!(
        err.contains("2 image(s) of the pairing have no scores") && err.contains("00001, 00004"),
        "{err}"
    );
    assert!(stdout(&o).is_empty());
}

#[test]
fn an_image_in_two_shards_is_an_error_naming_both_files() {
    let dir = dataset();
    let csvs = shard_csvs(dir.path());
    let all = dir.path().join("all.csv");
    eval(&dir.path().join("all"), &["--per-image", s(&all)], 0);
    for (a, b) in [(&csvs[1], &csvs[1]), (&csvs[0], &all)] {
        let o = merge(&[a, b], &[]);
        assert_eq!(o.status.code(), Some(2));
        let err = stderr(&o);
        assert!(
            err.contains("is in both") && err.contains(s(a)) && err.contains(s(b)),
            "{err}"
        );
    }
}

#[test]
fn scores_of_other_settings_are_refused_naming_the_file() {
    let dir = dataset();
    let csvs = shard_csvs(dir.path());
    let mut args = vec![
        "eval",
        "--quiet",
        "--dataset",
        "nyu",
        "--protocol",
        "p3depth",
        "--from-scores",
    ];
    args.push(s(&csvs[0]));
    let o = run(&args);
    assert_eq!(o.status.code(), Some(2));
    let err = stderr(&o);
    assert!(
        err.contains(s(&csvs[0])) && err.contains("not a per-image CSV of these settings"),
        "{err}"
    );
}
