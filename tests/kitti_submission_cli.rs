//! `kitti-submission`: a folder of KITTI depth-benchmark test predictions is
//! checked as the server checks it; a good one becomes a zip with the 500 files
//! at its root, a bad one exits 1 naming each problem and file, with no zip.
mod common;
use common::*;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

const W: u32 = 1216;
const H: u32 = 352;

fn p(path: &Path) -> &str {
    path.to_str().unwrap()
}

fn name(i: usize) -> String {
    format!("{i:010}.png")
}

/// A PNG of `w` x `h` with `channels` samples of `bits` each, every sample
/// `value` except the first, which is `first` (16-bit samples big-endian).
fn png_bytes(w: u32, h: u32, color: png::ColorType, bits: png::BitDepth, value: u16, first: u16) -> Vec<u8> {
    let channels = match color {
        png::ColorType::Rgb => 3,
        _ => 1,
    };
    let samples = (w * h) as usize * channels;
    let mut data = Vec::with_capacity(samples * 2);
    for k in 0..samples {
        let v = if k == 0 { first } else { value };
        match bits {
            png::BitDepth::Sixteen => data.extend_from_slice(&v.to_be_bytes()),
            _ => data.push(v as u8),
        }
    }
    let mut out = Vec::new();
    let mut enc = png::Encoder::new(&mut out, w, h);
    enc.set_color(color);
    enc.set_depth(bits);
    let mut writer = enc.write_header().unwrap();
    writer.write_image_data(&data).unwrap();
    writer.finish().unwrap();
    out
}

/// A good prediction: depth 10 m + i/256 m everywhere (stored 2560 + i), 0 in the corner.
fn good_png(i: usize) -> Vec<u8> {
    png_bytes(
        W,
        H,
        png::ColorType::Grayscale,
        png::BitDepth::Sixteen,
        2560 + i as u16,
        0,
    )
}

/// The 500 good files, written once; each test hard-links them into its own folder.
fn template() -> &'static Path {
    static DIR: OnceLock<tempfile::TempDir> = OnceLock::new();
    DIR.get_or_init(|| {
        let dir = tempfile::tempdir().unwrap();
        // Five distinct contents are enough; the rest are copies.
        let contents: Vec<Vec<u8>> = (0..5).map(good_png).collect();
        for i in 0..500 {
            std::fs::write(dir.path().join(name(i)), &contents[i % 5]).unwrap();
        }
        dir
    })
    .path()
}

/// A fresh folder (`<tmp>/pred`) holding the 500 good files, and `<tmp>/out.zip`.
fn good_folder() -> (tempfile::TempDir, PathBuf, PathBuf) {
    let tmp = tempfile::tempdir().unwrap();
    let pred = tmp.path().join("pred");
    std::fs::create_dir(&pred).unwrap();
    for i in 0..500 {
        let n = name(i);
        std::fs::hard_link(template().join(&n), pred.join(&n)).unwrap();
    }
    let zip = tmp.path().join("out.zip");
    (tmp, pred, zip)
}

/// Replaces a file (never writing through a hard link into the template).
fn replace(path: &Path, bytes: &[u8]) {
    let _ = std::fs::remove_file(path);
    std::fs::write(path, bytes).unwrap();
}

fn no_temporaries(dir: &Path) {
    let left: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n.starts_with(".p3d-"))
        .collect();
    assert!(left.is_empty(), "temporary files left: {left:?}");
}

#[test]
fn a_good_folder_becomes_a_zip_of_the_500_files_at_its_root() {
    let (tmp, pred, zip) = good_folder();
    let o = run(&["kitti-submission", "--quiet", p(&pred), "--out", p(&zip)]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let line = stdout(&o);
    assert_eq!(line.lines().count(), 1, "one summary line: {line}");
    assert!(
        line.contains("500 files checked") && line.contains("out.zip"),
        "{line}"
    );
    let mut archive = zip::ZipArchive::new(std::fs::File::open(&zip).unwrap()).unwrap();
    assert_eq!(archive.len(), 500);
    let names: Vec<String> = archive.file_names().map(|n| n.unwrap().into_owned()).collect();
    let mut sorted = names.clone();
    sorted.sort();
    assert_eq!(sorted, (0..500).map(name).collect::<Vec<_>>());
    assert!(names.iter().all(|n| !n.contains('/')), "entries at the root");
    let mut entry = archive.by_name("0000000123.png").unwrap();
    assert_eq!(entry.compression(), zip::CompressionMethod::Stored);
    let mut bytes = Vec::new();
    std::io::Read::read_to_end(&mut entry, &mut bytes).unwrap();
    assert_eq!(bytes, std::fs::read(pred.join("0000000123.png")).unwrap());
    no_temporaries(tmp.path());

    // --json -: the report on stdout, the summary on stderr; the zip replaced.
    let doc = run_json(
        &[
            "kitti-submission",
            "--quiet",
            p(&pred),
            "--out",
            p(&zip),
            "--json",
            "-",
        ],
        0,
    );
    assert_eq!(doc["checked"], 500);
    assert_eq!(doc["ok"], true);
    assert_eq!(doc["problems"]["saturated"]["count"], 0);
    assert_eq!(doc["zip"]["entries"], 500);
    assert_eq!(doc["zip"]["bytes"], std::fs::metadata(&zip).unwrap().len());
    assert_eq!(doc["zip"]["path"], p(&zip));
}

#[test]
fn without_out_it_only_checks() {
    let (tmp, pred, _) = good_folder();
    let o = run(&["kitti-submission", "--quiet", p(&pred)]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    assert!(stdout(&o).contains("nothing written"), "{}", stdout(&o));
    let entries = std::fs::read_dir(tmp.path()).unwrap().count();
    assert_eq!(entries, 1, "only pred/");
}

/// Breaks a good folder with `spoil`, then expects exit 1, `kind` and `file`
/// (the name, then what was found, if anything) on stderr, no zip (an older zip left as it was) and no temporary file.
fn expect_problem(spoil: impl FnOnce(&Path), kind: &str, file: &str) {
    let (tmp, pred, zip) = good_folder();
    spoil(&pred);
    std::fs::write(&zip, b"an older zip").unwrap();
    let o = run(&["kitti-submission", "--quiet", p(&pred), "--out", p(&zip)]);
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(1), "{kind}: {err}");
    assert!(err.contains(kind) && err.contains(file), "{kind} {file}:\n{err}");
    assert!(err.contains("no zip written"), "{err}");
    assert_eq!(
        std::fs::read(&zip).unwrap(),
        b"an older zip",
        "{kind}: the zip is untouched"
    );
    no_temporaries(tmp.path());
    // The JSON report counts the kind and names the file.
    let json = tmp.path().join("report.json");
    std::fs::remove_file(&zip).unwrap();
    let o = run(&[
        "kitti-submission",
        "--quiet",
        p(&pred),
        "--out",
        p(&zip),
        "--json",
        p(&json),
    ]);
    assert_eq!(o.status.code(), Some(1));
    assert!(!zip.exists(), "{kind}: no zip");
    let doc: serde_json::Value = serde_json::from_slice(&std::fs::read(&json).unwrap()).unwrap();
    assert_eq!(doc["ok"], false);
    assert!(doc["zip"].is_null());
    assert_eq!(doc["problems"][kind]["count"], 1, "{kind}: {doc}");
    let file_name = file.split(' ').next().unwrap();
    assert_eq!(doc["problems"][kind]["files"][0]["file"], file_name);
}

#[test]
fn a_missing_file_is_a_problem() {
    expect_problem(
        |d| std::fs::remove_file(d.join("0000000499.png")).unwrap(),
        "missing",
        "0000000499.png",
    );
}

#[test]
fn an_extra_file_is_a_problem() {
    expect_problem(
        |d| {
            std::fs::copy(d.join("0000000000.png"), d.join("0000000500.png"))
                .map(drop)
                .unwrap()
        },
        "unexpected",
        "0000000500.png",
    );
}

#[test]
fn a_wrong_size_is_a_problem() {
    expect_problem(
        |d| {
            let bytes = png_bytes(
                640,
                480,
                png::ColorType::Grayscale,
                png::BitDepth::Sixteen,
                2560,
                0,
            );
            replace(&d.join("0000000007.png"), &bytes)
        },
        "wrong-size",
        "0000000007.png (640x480)",
    );
}

#[test]
fn an_8_bit_png_is_a_problem() {
    expect_problem(
        |d| {
            let bytes = png_bytes(W, H, png::ColorType::Grayscale, png::BitDepth::Eight, 10, 0);
            replace(&d.join("0000000042.png"), &bytes)
        },
        "not-16-bit",
        "0000000042.png",
    );
}

#[test]
fn an_rgb_png_is_a_problem() {
    expect_problem(
        |d| {
            let bytes = png_bytes(W, H, png::ColorType::Rgb, png::BitDepth::Sixteen, 2560, 0);
            replace(&d.join("0000000100.png"), &bytes)
        },
        "not-grayscale",
        "0000000100.png",
    );
}

#[test]
fn an_all_zero_file_is_a_problem() {
    expect_problem(
        |d| {
            let bytes = png_bytes(W, H, png::ColorType::Grayscale, png::BitDepth::Sixteen, 0, 0);
            replace(&d.join("0000000200.png"), &bytes)
        },
        "all-zero",
        "0000000200.png",
    );
}

#[test]
fn a_saturated_pixel_is_a_problem() {
    expect_problem(
        |d| {
            let bytes = png_bytes(
                W,
                H,
                png::ColorType::Grayscale,
                png::BitDepth::Sixteen,
                2560,
                65535,
            );
            replace(&d.join("0000000300.png"), &bytes)
        },
        "saturated",
        "0000000300.png (1 pixel at 65535)",
    );
}

#[test]
fn a_file_that_is_not_a_png_is_a_problem() {
    expect_problem(
        |d| replace(&d.join("0000000400.png"), b"not a png"),
        "unreadable",
        "0000000400.png",
    );
}

#[test]
fn many_problems_list_the_first_files_of_each_kind() {
    let (_tmp, pred, _) = good_folder();
    for i in 490..500 {
        std::fs::remove_file(pred.join(name(i))).unwrap();
    }
    std::fs::write(pred.join("notes.txt"), b"x").unwrap();
    let o = run(&["kitti-submission", "--quiet", p(&pred)]);
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(err.contains("missing, 10 files"), "{err}");
    assert!(err.contains("0000000494.png, and 5 more"), "{err}");
    assert!(!err.contains("0000000495.png"), "only the first five: {err}");
    assert!(
        err.contains("unexpected, 1 file") && err.contains("notes.txt"),
        "{err}"
    );
}

#[test]
fn names_any_checks_other_names_and_leaves_other_files_out() {
    let tmp = tempfile::tempdir().unwrap();
    let pred = tmp.path().join("val");
    std::fs::create_dir(&pred).unwrap();
    for n in [
        "2011_09_26_drive_0002_sync_image_0000000005_image_02.png",
        "b.png",
        "c.PNG",
    ] {
        std::fs::write(pred.join(n), good_png(1)).unwrap();
    }
    std::fs::write(pred.join("readme.txt"), b"x").unwrap();
    let zip = tmp.path().join("val.zip");
    let o = run(&[
        "kitti-submission",
        "--quiet",
        "--names",
        "any",
        p(&pred),
        "--out",
        p(&zip),
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    assert!(stdout(&o).contains("3 files checked"), "{}", stdout(&o));
    let archive = zip::ZipArchive::new(std::fs::File::open(&zip).unwrap()).unwrap();
    assert_eq!(archive.len(), 3);
    // The per-file checks still apply.
    replace(&pred.join("b.png"), b"junk");
    let o = run(&["kitti-submission", "--quiet", "--names", "any", p(&pred)]);
    assert_eq!(o.status.code(), Some(1));
    assert!(stderr(&o).contains("b.png"), "{}", stderr(&o));
}

#[test]
fn bad_arguments_and_an_unreadable_folder_exit_2() {
    let (tmp, pred, zip) = good_folder();
    let missing = tmp.path().join("nope");
    for args in [
        vec!["kitti-submission", p(&missing), "--out", p(&zip)],
        vec!["kitti-submission", p(&pred), "--out", "submission.tar"],
        vec!["kitti-submission", p(&pred), "--names", "some"],
        vec!["kitti-submission", p(&pred), "--no-such-flag"],
    ] {
        let o = run(&args);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {}", stderr(&o));
    }
    let inside = pred.join("submission.zip");
    let o = run(&["kitti-submission", "--quiet", p(&pred), "--out", p(&inside)]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("outside PRED_DIR"), "{}", stderr(&o));
    assert!(!inside.exists() && !zip.exists());
}

#[test]
fn help_explains_every_flag_with_an_example() {
    let o = run(&["kitti-submission", "--help"]);
    assert_eq!(o.status.code(), Some(0));
    let help = stdout(&o);
    for flag in [
        "--out",
        "--names",
        "--json",
        "--jobs",
        "--quiet",
        "Examples:",
        "Exit status",
    ] {
        assert!(help.contains(flag), "{flag} in --help:\n{help}");
    }
}
