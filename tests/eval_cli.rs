//! `p3d-tools eval` on bad input: a clear message naming the file, a non-zero
//! exit status, never a wrong number, and a batch that goes on past a bad item.
mod common;
use common::*;
use p3d_tools::io::{write_depth, DepthScale};
use p3d_tools::DepthMap;
use std::path::Path;

const MM: DepthScale = DepthScale {
    png: 1000.0,
    float: 1.0,
};

/// A 480x640 NYU-like map: a ramp from 1 m to 5 m.
fn ramp() -> DepthMap {
    let (h, w) = (480, 640);
    let data = (0..h * w)
        .map(|i| 1.0 + 4.0 * (i % w) as f32 / w as f32)
        .collect();
    DepthMap::new(w, h, data).unwrap()
}

fn scaled(map: &DepthMap, k: f32) -> DepthMap {
    DepthMap::new(
        map.width(),
        map.height(),
        map.data().iter().map(|v| v * k).collect(),
    )
    .unwrap()
}

fn write(path: &Path, map: &DepthMap) {
    write_depth(path, map, MM).unwrap();
}

fn p(path: &Path) -> &str {
    path.to_str().unwrap()
}

/// gt/ and pred/ folders with `n` good pairs (prediction = 1.1 x gt).
fn good_dataset(n: usize) -> tempfile::TempDir {
    let dir = tempfile::tempdir().unwrap();
    for i in 0..n {
        write(&dir.path().join(format!("gt/sync_depth_{i:05}.png")), &ramp());
        write(
            &dir.path().join(format!("pred/rgb_{i:05}.png")),
            &scaled(&ramp(), 1.1),
        );
    }
    dir
}

fn eval_dirs(dir: &Path, extra: &[&str], code: i32) -> serde_json::Value {
    let (gt, pred) = (dir.join("gt"), dir.join("pred"));
    let mut args = vec![
        "eval",
        "--quiet",
        "--dataset",
        "nyu",
        "--protocol",
        "bts",
        "--json",
        "-",
    ];
    args.extend(["--gt", p(&gt), "--pred", p(&pred)]);
    args.extend(extra);
    run_json(&args, code)
}

#[test]
fn a_good_dataset_scores_and_exits_zero() {
    let dir = good_dataset(3);
    let j = eval_dirs(dir.path(), &[], 0);
    assert_eq!(j["images"], 3);
    // pred = 1.1 gt exactly (up to mm rounding): abs_rel ~ 0.1, d1 = 1.
    let abs_rel = j["metrics"]["abs_rel"].as_f64().unwrap();
    assert!((abs_rel - 0.1).abs() < 1e-3, "{abs_rel}");
    assert_eq!(j["metrics"]["d1"], 1.0);
    assert_eq!(j["failed"].as_array().unwrap().len(), 0);
}

#[test]
fn missing_input_path_is_an_error_naming_it() {
    let o = run(&[
        "eval",
        "--dataset",
        "nyu",
        "--gt",
        "/nonexistent/gt",
        "--pred",
        "/nonexistent/pred",
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("/nonexistent/gt"), "{}", stderr(&o));
    assert!(stdout(&o).is_empty());
}

#[test]
fn a_corrupt_file_fails_that_item_and_the_rest_goes_on() {
    let dir = good_dataset(2);
    std::fs::write(dir.path().join("pred/rgb_00001.png"), b"not a png at all").unwrap();
    let j = eval_dirs(dir.path(), &[], 1);
    assert_eq!(j["images"], 1);
    let failed = j["failed"].as_array().unwrap();
    assert_eq!(failed.len(), 1);
    assert_eq!(failed[0]["id"], "00001");
    let reason = failed[0]["reason"].as_str().unwrap();
    assert!(
        reason.contains("rgb_00001.png") && reason.contains("PNG"),
        "{reason}"
    );
    // The mean is the one good image's score, not polluted by the bad one.
    let good = eval_dirs(good_dataset(1).path(), &[], 0);
    assert_eq!(j["metrics"], good["metrics"]);
}

#[test]
fn an_8bit_png_is_not_taken_for_depth() {
    let dir = good_dataset(1);
    let img = image::GrayImage::from_pixel(640, 480, image::Luma([7u8]));
    img.save(dir.path().join("pred/rgb_00000.png")).unwrap();
    let j = eval_dirs(dir.path(), &[], 1);
    let reason = j["failed"][0]["reason"].as_str().unwrap();
    assert!(reason.contains("16-bit"), "{reason}");
}

#[test]
fn a_size_mismatch_no_protocol_explains_is_reported() {
    let dir = good_dataset(1);
    let small = DepthMap::new(320, 240, vec![2.0; 320 * 240]).unwrap();
    write(&dir.path().join("pred/rgb_00000.png"), &small);
    let o = run(&[
        "eval",
        "--quiet",
        "--dataset",
        "nyu",
        "--gt",
        p(&dir.path().join("gt")),
        "--pred",
        p(&dir.path().join("pred")),
    ]);
    assert_eq!(o.status.code(), Some(1));
    let err = stderr(&o);
    assert!(
        err.contains("size mismatch") && err.contains("480x640") && err.contains("240x320"),
        "{err}"
    );
}

#[test]
fn an_image_without_valid_pixels_is_excluded_and_counted() {
    let dir = good_dataset(2);
    write(
        &dir.path().join("gt/sync_depth_00001.png"),
        &DepthMap::zeros(640, 480),
    );
    let j = eval_dirs(dir.path(), &[], 1);
    assert_eq!(j["images"], 1);
    let failed = j["failed"].as_array().unwrap();
    assert_eq!(failed.len(), 1);
    assert!(failed[0]["reason"].as_str().unwrap().contains("no valid pixels"));
    assert_eq!(j["valid_pixels"].as_u64().unwrap(), 426 * 560);
}

#[test]
fn missing_pairs_are_listed_not_dropped() {
    let dir = good_dataset(3);
    std::fs::remove_file(dir.path().join("pred/rgb_00002.png")).unwrap();
    let j = eval_dirs(dir.path(), &[], 1);
    assert_eq!(j["images"], 2);
    let failed = j["failed"].as_array().unwrap();
    assert_eq!(failed.len(), 1);
    assert_eq!(failed[0]["id"], "sync_depth_00002");
    assert!(failed[0]["reason"].as_str().unwrap().contains("no prediction"));
}

#[test]
fn nan_predictions_follow_each_protocol() {
    let dir = tempfile::tempdir().unwrap();
    write(&dir.path().join("gt/0001.png"), &ramp());
    let mut pred = scaled(&ramp(), 1.1);
    pred.data_mut()[100 * 640 + 100] = f32::NAN;
    pred.data_mut()[100 * 640 + 101] = f32::INFINITY;
    write(&dir.path().join("pred/0001.npy"), &pred);
    // BTS has no NaN rule: the image fails with a reason, no NaN is printed.
    let j = eval_dirs(dir.path(), &[], 1);
    assert!(j["failed"][0]["reason"].as_str().unwrap().contains("NaN"));
    assert!(j["metrics"].is_null());
    // ZoeDepth maps NaN to min depth and inf to max depth: a finite score.
    let j = eval_dirs(dir.path(), &["--protocol", "zoedepth"], 0);
    assert!(j["metrics"]["abs_rel"].as_f64().unwrap().is_finite());
    assert_eq!(j["valid_pixels"].as_u64().unwrap(), 426 * 560);
}

#[test]
fn a_truncated_npy_is_reported() {
    let dir = good_dataset(1);
    let path = dir.path().join("pred/rgb_00000.npy");
    std::fs::remove_file(dir.path().join("pred/rgb_00000.png")).unwrap();
    write(&path, &ramp());
    let bytes = std::fs::read(&path).unwrap();
    std::fs::write(&path, &bytes[..bytes.len() / 2]).unwrap();
    let j = eval_dirs(dir.path(), &[], 1);
    let reason = j["failed"][0]["reason"].as_str().unwrap();
    assert!(reason.contains("rgb_00000.npy"), "{reason}");
}

#[test]
fn bad_arguments_exit_2_with_a_reason() {
    let dir = good_dataset(1);
    let (gt, pred) = (dir.path().join("gt"), dir.path().join("pred"));
    for (args, needle) in [
        (vec!["--protocol", "nope"], "unknown protocol"),
        (vec!["--split", "garg"], "garg"),
        (vec!["--min-depth", "5", "--max-depth", "1"], "min < max"),
        // A zero scale would turn every depth into infinity, then a score.
        (vec!["--gt-scale", "0"], "--gt-scale must be a positive number"),
        (
            vec!["--pred-scale=-256"],
            "--pred-scale must be a positive number",
        ),
        (
            vec!["--pred-scale", "nan"],
            "--pred-scale must be a positive number",
        ),
    ] {
        let mut a = vec!["eval", "--dataset", "nyu", "--gt", p(&gt), "--pred", p(&pred)];
        a.extend(args);
        let o = run(&a);
        assert_eq!(o.status.code(), Some(2), "{a:?}");
        assert!(stderr(&o).contains(needle), "{a:?}: {}", stderr(&o));
    }
    // A file against a directory.
    let o = run(&[
        "eval",
        "--dataset",
        "nyu",
        "--gt",
        p(&gt.join("sync_depth_00000.png")),
        "--pred",
        p(&pred),
    ]);
    assert_eq!(o.status.code(), Some(2));
}

#[test]
fn pairs_csv_and_bts_split_file() {
    let dir = good_dataset(2);
    let csv = dir.path().join("pairs.csv");
    std::fs::write(&csv, "id,gt,pred\na,gt/sync_depth_00000.png,pred/rgb_00000.png\nb,gt/sync_depth_00001.png,pred/missing.png\n")
        .unwrap();
    let j = run_json(
        &[
            "eval",
            "--quiet",
            "--dataset",
            "nyu",
            "--pairs",
            p(&csv),
            "--json",
            "-",
        ],
        1,
    );
    assert_eq!(j["images"], 1);
    assert!(j["failed"][0]["reason"].as_str().unwrap().contains("missing.png"));

    let split = dir.path().join("split.txt");
    std::fs::write(
        &split,
        "rgb_00000.jpg sync_depth_00000.png 518.8579\nrgb_00001.jpg sync_depth_00001.png 518.8579\n",
    )
    .unwrap();
    let (gt, pred) = (dir.path().join("gt"), dir.path().join("pred"));
    let j = run_json(
        &[
            "eval",
            "--quiet",
            "--dataset",
            "nyu",
            "--pairs",
            p(&split),
            "--gt",
            p(&gt),
            "--pred",
            p(&pred),
            "--json",
            "-",
        ],
        0,
    );
    assert_eq!(j["images"], 2);
}

#[test]
fn outputs_are_complete_files() {
    let dir = good_dataset(2);
    let out = dir.path().join("out");
    let (json, csv, pq, sum) = (
        out.join("r.json"),
        out.join("r.csv"),
        out.join("s.parquet"),
        out.join("s.csv"),
    );
    let o = run(&[
        "eval",
        "--quiet",
        "--dataset",
        "nyu",
        "--protocol",
        "all",
        "--gt",
        p(&dir.path().join("gt")),
        "--pred",
        p(&dir.path().join("pred")),
        "--json",
        p(&json),
        "--per-image",
        p(&csv),
        "--summary",
        p(&pq),
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    assert!(
        stdout(&o).contains("p3depth-code"),
        "the table lists every protocol"
    );
    let j: serde_json::Value = serde_json::from_slice(&std::fs::read(&json).unwrap()).unwrap();
    assert_eq!(j["results"].as_array().unwrap().len(), 6);
    let rows = std::fs::read_to_string(&csv).unwrap().lines().count();
    assert_eq!(rows, 1 + 6 * 2);
    let parquet = std::fs::read(&pq).unwrap();
    assert_eq!(&parquet[..4], b"PAR1");
    assert_eq!(&parquet[parquet.len() - 4..], b"PAR1");
    let o = run(&[
        "eval",
        "--quiet",
        "--dataset",
        "nyu",
        "--gt",
        p(&dir.path().join("gt")),
        "--pred",
        p(&dir.path().join("pred")),
        "--summary",
        p(&sum),
    ]);
    assert_eq!(o.status.code(), Some(0));
    let text = std::fs::read_to_string(&sum).unwrap();
    assert!(
        text.starts_with("protocol,scene,images,valid_pixels,abs_rel"),
        "{text}"
    );
    assert!(text.contains("p3depth,(root),2,"), "{text}");
    // No temporary files are left beside the outputs.
    let leftovers: Vec<_> = std::fs::read_dir(&out)
        .unwrap()
        .filter_map(|e| e.ok())
        .filter(|e| e.file_name().to_string_lossy().ends_with(".tmp"))
        .collect();
    assert!(leftovers.is_empty());
}

#[test]
fn a_resized_prediction_is_said_on_stderr() {
    let dir = good_dataset(1);
    let small = DepthMap::new(320, 240, vec![2.0; 320 * 240]).unwrap();
    write(&dir.path().join("pred/rgb_00000.png"), &small);
    let (gt, pred) = (dir.path().join("gt"), dir.path().join("pred"));
    let o = run(&[
        "eval",
        "--dataset",
        "nyu",
        "--protocol",
        "zoedepth",
        "--json",
        "-",
        "--gt",
        p(&gt),
        "--pred",
        p(&pred),
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let err = stderr(&o);
    assert!(
        err.contains("note [zoedepth]: 1 prediction(s)")
            && err.contains("align_corners=True")
            && err.contains("240x320"),
        "{err}"
    );
    let j: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(j["images"], 1);
}

#[test]
fn a_dataset_without_a_config_is_refused_with_what_to_pass() {
    let dir = good_dataset(1);
    let (gt, pred) = (dir.path().join("gt"), dir.path().join("pred"));
    let base = ["eval", "--quiet", "--gt", p(&gt), "--pred", p(&pred), "--dataset"];
    let mut a = base.to_vec();
    a.extend(["scannet", "--protocol", "bts"]);
    let o = run(&a);
    assert_eq!(o.status.code(), Some(2));
    let err = stderr(&o);
    assert!(
        err.contains("no configuration for scannet") && err.contains("--crop, --min-depth"),
        "{err}"
    );
    // With the three flags the preset's arithmetic runs.
    a.extend([
        "--crop",
        "none",
        "--min-depth",
        "1e-3",
        "--max-depth",
        "10",
        "--json",
        "-",
    ]);
    let o = run(&a);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    // --protocol all runs the presets that have a config and names the rest.
    let mut a = base.to_vec();
    a.retain(|s| *s != "--quiet");
    a.extend(["scannet", "--protocol", "all", "--json", "-"]);
    let o = run(&a);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let j: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let names: Vec<_> = j["results"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| r["protocol"].as_str().unwrap().to_string())
        .collect();
    assert_eq!(names, ["p3depth", "marigold", "marigold-disparity"]);
    assert_eq!(
        j["skipped"],
        serde_json::json!([
            "p3depth-code",
            "bts",
            "zoedepth",
            "monodepth2",
            "monodepth2-benchmark"
        ])
    );
    assert!(
        stderr(&o).contains("skips p3depth-code, bts, zoedepth, monodepth2, monodepth2-benchmark"),
        "{}",
        stderr(&o)
    );
    // The generic dataset has no code-base configuration at all.
    let mut a = base.to_vec();
    a.extend(["generic", "--protocol", "all"]);
    assert_eq!(run(&a).status.code(), Some(2));
}

#[test]
fn ground_truth_range_flags_are_independent_of_the_clip() {
    // gt 1..5 m; with --gt-max 3 only the ramp's lower part is valid, while
    // the prediction clip stays at 10 m.
    let dir = good_dataset(1);
    let all = eval_dirs(dir.path(), &[], 0);
    let capped = eval_dirs(dir.path(), &["--gt-max", "3"], 0);
    assert!(capped["valid_pixels"].as_u64() < all["valid_pixels"].as_u64());
    assert_eq!(capped["gt_cap"], 3.0);
    assert_eq!(capped["pred_clip"], serde_json::json!([0.001, 10.0]));
    let open = eval_dirs(dir.path(), &["--gt-max", "inf", "--gt-min", "0"], 0);
    assert!(open["gt_cap"].is_null());
    assert_eq!(open["min_depth"], 0.0);
}

#[test]
fn help_says_where_each_default_comes_from() {
    let o = run(&["eval", "--help"]);
    // clap wraps the text to the terminal width.
    let out = stdout(&o).split_whitespace().collect::<Vec<_>>().join(" ");
    for needle in [
        "--max_depth_eval 80 --do_kb_crop --garg_crop",
        "eigen_benchmark",
        "data_eth3d.yaml",
        "diode_indoor",
        "NYU_dataset.py",
    ] {
        assert!(out.contains(needle), "{needle} missing from eval --help");
    }
}

#[test]
fn the_readme_matrix_is_the_code() {
    let readme = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/README.md")).unwrap();
    let matrix = p3d_tools::eval::protocol::matrix_markdown();
    assert!(
        readme.contains(&matrix),
        "README's preset x dataset matrix differs from the code:\n{matrix}"
    );
}

/// The Parquet summary holds the CSV summary's table, column for column and bit for bit:
/// read back with the `parquet` crate's own reader, under every protocol, on three scenes
/// (so several rows per protocol) that score differently.
#[test]
fn parquet_summary_holds_the_csv_summary() {
    use parquet::file::reader::{FileReader, SerializedFileReader};
    use parquet::record::Field;
    let root = tempfile::tempdir().unwrap();
    for (i, (scene, factor)) in [("kitchen_0001", 1.1), ("office_0002", 0.8), ("bath_0003", 1.02)]
        .iter()
        .enumerate()
    {
        write(
            &root.path().join(format!("gt/{scene}/sync_depth_{i:05}.png")),
            &ramp(),
        );
        let pred = scaled(&ramp(), *factor);
        write(&root.path().join(format!("pred/{scene}/rgb_{i:05}.png")), &pred);
    }
    let root = root.path();
    let out = tempfile::tempdir().unwrap();
    let summary = |name: &str| {
        let path = out.path().join(name);
        let o = run(&[
            "eval",
            "--quiet",
            "--dataset",
            "nyu",
            "--protocol",
            "all",
            "--gt",
            p(&root.join("gt")),
            "--pred",
            p(&root.join("pred")),
            "--summary",
            p(&path),
        ]);
        assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
        path
    };
    let csv_text = std::fs::read_to_string(summary("s.csv")).unwrap();
    let mut lines = csv_text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let csv_rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
    assert!(csv_rows.len() > 6, "more than one scene per protocol");

    let file = std::fs::File::open(summary("s.parquet")).unwrap();
    let reader = SerializedFileReader::new(file).unwrap();
    let schema = reader.metadata().file_metadata().schema_descr();
    let columns: Vec<&str> = schema.columns().iter().map(|c| c.name()).collect();
    assert_eq!(columns, header);
    let mut n = 0;
    for (row, expected) in reader.get_row_iter(None).unwrap().zip(&csv_rows) {
        let row = row.unwrap();
        for ((name, field), want) in row.get_column_iter().zip(expected) {
            match field {
                Field::Str(s) => assert_eq!(s, want, "{name}"),
                Field::ULong(v) => assert_eq!(v.to_string(), *want, "{name}"),
                Field::Double(v) => {
                    assert_eq!(v.to_bits(), want.parse::<f64>().unwrap().to_bits(), "{name}")
                }
                other => panic!("{name}: unexpected Parquet value {other:?}"),
            }
        }
        n += 1;
    }
    assert_eq!(n, csv_rows.len());
}
