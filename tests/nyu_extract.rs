//! `p3d-tools nyu extract` on small HDF5 files laid out like
//! nyu_depth_v2_labeled.mat (MATLAB v7.3: a 512-byte user block, then HDF5 with
//! every MATLAB dimension reversed), written here with the hdf5 crate.
mod common;

use common::stderr;
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::sync::RwLock;

/// The HDF5 library opens files without close-on-exec and locks them: a binary
/// started by one test while another test is writing its .mat would inherit
/// that file's lock and make the other test's run fail with "unable to lock
/// file". Files are written under the write lock, binaries started under the
/// read lock.
static FORK: RwLock<()> = RwLock::new(());

fn run(args: &[&str]) -> Output {
    let child = {
        let _no_hdf5_writer = FORK.read().unwrap_or_else(|e| e.into_inner());
        Command::new(env!("CARGO_BIN_EXE_p3d-tools"))
            .args(args)
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .expect("the p3d-tools binary starts")
    };
    child.wait_with_output().expect("the p3d-tools binary runs")
}

const W: usize = 640;
const H: usize = 480;

/// MATLAB's images(row, col, ch, k), 1-based k: distinct per row, column, channel
/// and frame, so a transposed or mirrored frame cannot pass.
fn rgb_value(k: usize, ch: usize, row: usize, col: usize) -> u8 {
    ((row * 7 + col * 13 + ch * 50 + k * 91) % 256) as u8
}

/// MATLAB's depths(row, col, k) in metres, with hand-picked rounding cases in column 0.
fn filled_value(k: usize, row: usize, col: usize) -> f64 {
    if col == 0 {
        match row {
            0 => return 0.0,
            1 => return 1.2344999,
            2 => return 1.2345001,
            3 => return 70.0,
            4 => return -1.0,
            5 => return 0.0004,
            6 => return 0.0005001,
            7 => return 65.5356,
            _ => {}
        }
    }
    0.5 + k as f64 + (row * W + col) as f64 * 1e-5
}

/// MATLAB's rawDepths(row, col, k): the filled value plus 0.25 m, with holes (0).
fn raw_value(k: usize, row: usize, col: usize) -> f64 {
    match (row + 2 * col + k) % 5 {
        0 => 0.0,
        _ => filled_value(k, row, col) + 0.25,
    }
}

/// The expected PNG value: round(m * 1000) of the stored (float32 or float64) metres.
fn mm(m: f64) -> u16 {
    let v = (m * 1000.0).round();
    if v.is_nan() || v <= 0.0 {
        0
    } else {
        v.min(65535.0) as u16
    }
}

#[derive(Clone, Copy, PartialEq)]
enum Float {
    F32,
    F64,
}

struct Layout {
    frames: usize,
    width: usize,
    height: usize,
    images: bool,
    depths: bool,
    raw: bool,
    float: Float,
}

impl Layout {
    fn labeled(frames: usize) -> Self {
        Layout {
            frames,
            width: W,
            height: H,
            images: true,
            depths: true,
            raw: true,
            float: Float::F32,
        }
    }
}

/// Writes a MATLAB-v7.3-like file: HDF5 after a 512-byte user block that starts
/// with MATLAB's text header; chunked, deflated datasets as MATLAB writes them.
fn write_mat(path: &Path, l: &Layout) {
    let (n, w, h) = (l.frames, l.width, l.height);
    let _no_fork = FORK.write().unwrap_or_else(|e| e.into_inner());
    {
        let file = hdf5::File::with_options()
            .with_fcpl(|p| p.userblock(512))
            .create(path)
            .expect("create the test .mat");
        if l.images {
            let mut data = vec![0u8; n * 3 * w * h];
            for k in 0..n {
                for ch in 0..3 {
                    for col in 0..w {
                        for row in 0..h {
                            data[((k * 3 + ch) * w + col) * h + row] = rgb_value(k + 1, ch, row, col);
                        }
                    }
                }
            }
            let ds = file
                .new_dataset::<u8>()
                .chunk((1, 3, w.min(80), h))
                .deflate(3)
                .shape((n, 3, w, h))
                .create("images")
                .unwrap();
            ds.write_raw(&data).unwrap();
        }
        for (name, wanted, value) in [
            ("depths", l.depths, filled_value as fn(usize, usize, usize) -> f64),
            ("rawDepths", l.raw, raw_value),
        ] {
            if !wanted {
                continue;
            }
            let mut data = vec![0f64; n * w * h];
            for k in 0..n {
                for col in 0..w {
                    for row in 0..h {
                        data[(k * w + col) * h + row] = value(k + 1, row, col);
                    }
                }
            }
            match l.float {
                Float::F32 => {
                    let data: Vec<f32> = data.iter().map(|&v| v as f32).collect();
                    let ds = file
                        .new_dataset::<f32>()
                        .chunk((n.min(2), w.min(64), h))
                        .deflate(3)
                        .shape((n, w, h))
                        .create(name)
                        .unwrap();
                    ds.write_raw(&data).unwrap();
                }
                Float::F64 => {
                    let ds = file.new_dataset::<f64>().shape((n, w, h)).create(name).unwrap();
                    ds.write_raw(&data).unwrap();
                }
            }
        }
    }
    // MATLAB's header in the user block, as in the real file.
    use std::io::{Seek, Write};
    let mut f = std::fs::OpenOptions::new().write(true).open(path).unwrap();
    f.seek(std::io::SeekFrom::Start(0)).unwrap();
    f.write_all(
        b"MATLAB 7.3 MAT-file, Platform: GLNXA64, Created on: Mon Jan  1 00:00:00 2024 HDF5 schema 1.00 .",
    )
    .unwrap();
}

fn tmp() -> tempfile::TempDir {
    tempfile::tempdir().unwrap()
}

fn mat(dir: &Path, l: &Layout) -> PathBuf {
    let p = dir.join("labeled.mat");
    write_mat(&p, l);
    p
}

/// Runs `nyu extract MAT --out OUT ARGS... --quiet`, asserting the exit code; returns stderr.
fn extract(mat: &Path, out: &Path, args: &[&str], code: i32) -> String {
    let mut all = vec![
        "nyu",
        "extract",
        mat.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--quiet",
    ];
    all.extend_from_slice(args);
    let o = run(&all);
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(code), "p3d-tools {all:?}\nstderr:\n{err}");
    err
}

fn read_rgb(path: &Path) -> image::RgbImage {
    match image::open(path).unwrap_or_else(|e| panic!("{}: {e}", path.display())) {
        image::DynamicImage::ImageRgb8(img) => img,
        other => panic!("{}: not 8-bit RGB but {:?}", path.display(), other.color()),
    }
}

fn read_u16(path: &Path) -> image::ImageBuffer<image::Luma<u16>, Vec<u16>> {
    match image::open(path).unwrap_or_else(|e| panic!("{}: {e}", path.display())) {
        image::DynamicImage::ImageLuma16(img) => img,
        other => panic!("{}: not 16-bit gray but {:?}", path.display(), other.color()),
    }
}

fn check_rgb(path: &Path, k: usize) {
    let img = read_rgb(path);
    assert_eq!(img.dimensions(), (W as u32, H as u32), "{}", path.display());
    for (col, row, px) in img.enumerate_pixels() {
        let (row, col) = (row as usize, col as usize);
        let want = [0, 1, 2].map(|ch| rgb_value(k, ch, row, col));
        assert_eq!(px.0, want, "{} frame {k} at row {row} col {col}", path.display());
    }
}

fn check_depth(path: &Path, k: usize, value: fn(usize, usize, usize) -> f64, float: Float) {
    let img = read_u16(path);
    assert_eq!(img.dimensions(), (W as u32, H as u32), "{}", path.display());
    for (col, row, px) in img.enumerate_pixels() {
        let (row, col) = (row as usize, col as usize);
        let m = value(k, row, col);
        let stored = if float == Float::F32 { m as f32 as f64 } else { m };
        assert_eq!(
            px.0[0],
            mm(stored),
            "{} frame {k} at row {row} col {col} ({m} m)",
            path.display()
        );
    }
}

fn lines(path: &Path) -> Vec<String> {
    std::fs::read_to_string(path)
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
        .lines()
        .map(str::to_string)
        .collect()
}

fn pngs(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.ends_with(".png"))
        .collect();
    v.sort();
    v
}

#[test]
fn rounding_cases_are_what_the_test_claims() {
    // 1.2344999 -> 1234, 1.2345001 -> 1235, 70 m and 65.5354 m clamp to 65535,
    // negatives and sub-half-millimetre values are 0, 0.5001 mm rounds up to 1.
    let got: Vec<u16> = (0..8).map(|r| mm(filled_value(1, r, 0) as f32 as f64)).collect();
    assert_eq!(got, [0, 1234, 1235, 65535, 0, 0, 1, 65535]);
}

/// The default: the official test split, filled depth, BTS numbering. A 3-frame
/// file has test frames 1 and 2 (frame 3 is a training frame): those are
/// extracted, pixel for pixel, and listed; the other 652 test frames are
/// reported and the exit status is 1.
#[test]
fn test_split_of_a_small_file() {
    let dir = tmp();
    let mat = mat(dir.path(), &Layout::labeled(3));
    let out = dir.path().join("out");
    let err = extract(&mat, &out, &[], 1);
    assert!(
        err.contains("652 frame(s) of the official test split") && err.contains("1449"),
        "{err}"
    );
    assert_eq!(
        pngs(&out),
        [
            "rgb_00000.png",
            "rgb_00001.png",
            "sync_depth_00000.png",
            "sync_depth_00001.png"
        ]
    );
    for k in [1, 2] {
        check_rgb(&out.join(format!("rgb_{:05}.png", k - 1)), k);
        check_depth(
            &out.join(format!("sync_depth_{:05}.png", k - 1)),
            k,
            filled_value,
            Float::F32,
        );
    }
    assert_eq!(
        lines(&out.join("nyu_labeled_test.txt")),
        [
            "rgb_00000.png sync_depth_00000.png 518.8579",
            "rgb_00001.png sync_depth_00001.png 518.8579"
        ]
    );
    assert!(!out.join("nyu_labeled_train.txt").exists());
}

#[test]
fn raw_depths_of_the_train_split() {
    let dir = tmp();
    let mat = mat(dir.path(), &Layout::labeled(3));
    let out = dir.path().join("out");
    extract(&mat, &out, &["--split", "train", "--depths", "raw"], 1);
    assert_eq!(pngs(&out), ["rgb_00002.png", "sync_depth_00002.png"]);
    check_rgb(&out.join("rgb_00002.png"), 3);
    check_depth(&out.join("sync_depth_00002.png"), 3, raw_value, Float::F32);
    let holes = read_u16(&out.join("sync_depth_00002.png"))
        .pixels()
        .filter(|p| p.0[0] == 0)
        .count();
    assert!(holes > W * H / 6, "raw depth keeps its holes: {holes}");
    assert_eq!(
        lines(&out.join("nyu_labeled_train.txt")),
        ["rgb_00002.png sync_depth_00002.png 518.8579"]
    );
}

/// `--split all` writes every frame and both lists; float64 depths are read too.
#[test]
fn all_frames_matlab_numbering_f64_depths() {
    let dir = tmp();
    let mat = mat(
        dir.path(),
        &Layout {
            float: Float::F64,
            ..Layout::labeled(3)
        },
    );
    let out = dir.path().join("out");
    let err = extract(
        &mat,
        &out,
        &["--split", "all", "--numbering", "matlab", "-j", "2"],
        1,
    );
    assert!(err.contains("of the official train split"), "{err}");
    let want: Vec<String> = (1..=3)
        .map(|k| format!("rgb_{k:05}.png"))
        .chain((1..=3).map(|k| format!("sync_depth_{k:05}.png")))
        .collect();
    assert_eq!(pngs(&out), want);
    for k in 1..=3 {
        check_rgb(&out.join(format!("rgb_{k:05}.png")), k);
        check_depth(
            &out.join(format!("sync_depth_{k:05}.png")),
            k,
            filled_value,
            Float::F64,
        );
    }
    assert_eq!(
        lines(&out.join("nyu_labeled_test.txt")),
        [
            "rgb_00001.png sync_depth_00001.png 518.8579",
            "rgb_00002.png sync_depth_00002.png 518.8579"
        ]
    );
    assert_eq!(
        lines(&out.join("nyu_labeled_train.txt")),
        ["rgb_00003.png sync_depth_00003.png 518.8579"]
    );
}

/// With as many frames as the official file (tiny ones), the lists are the
/// official split, nothing fails and the exit status is 0.
#[test]
fn full_size_file_lists_the_official_split() {
    let dir = tmp();
    let mat = mat(
        dir.path(),
        &Layout {
            width: 4,
            height: 3,
            ..Layout::labeled(1449)
        },
    );
    let out = dir.path().join("out");
    let err = extract(&mat, &out, &[], 0);
    assert!(err.contains("654 written, 0 skipped"), "{err}");
    let test = lines(&out.join("nyu_labeled_test.txt"));
    assert_eq!(test.len(), 654);
    let official: Vec<usize> =
        std::fs::read_to_string(common::fixtures().join("splits/nyu_labeled_test_1based.txt"))
            .unwrap()
            .split_whitespace()
            .map(|t| t.parse().unwrap())
            .collect();
    for (line, k) in test.iter().zip(&official) {
        assert_eq!(
            line,
            &format!("rgb_{0:05}.png sync_depth_{0:05}.png 518.8579", k - 1)
        );
    }
    // BTS's own test list names the same 654 frames (0-based, in scene folders).
    let bts =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/splits/nyudepthv2_test_files_with_gt.txt");
    if let Ok(text) = std::fs::read_to_string(bts) {
        let mut theirs: Vec<String> = text
            .lines()
            .filter_map(|l| l.split_whitespace().nth(1))
            .map(|d| d.rsplit('/').next().unwrap().to_string())
            .collect();
        theirs.sort();
        let mut ours: Vec<String> = test
            .iter()
            .map(|l| l.split(' ').nth(1).unwrap().to_string())
            .collect();
        ours.sort();
        assert_eq!(ours, theirs);
    }
    // A tiny frame, pixel for pixel: frame 9 (the third test frame) is rgb_00008.
    let img = read_rgb(&out.join("rgb_00008.png"));
    assert_eq!(img.dimensions(), (4, 3));
    for (col, row, px) in img.enumerate_pixels() {
        let want = [0, 1, 2].map(|ch| rgb_value(9, ch, row as usize, col as usize));
        assert_eq!(px.0, want);
    }
}

#[test]
fn rerun_skips_existing_outputs() {
    let dir = tmp();
    let mat = mat(dir.path(), &Layout::labeled(3));
    let out = dir.path().join("out");
    extract(&mat, &out, &[], 1);
    // A kept file is not rewritten: mark one, delete another.
    let marked = out.join("rgb_00000.png");
    std::fs::write(&marked, b"kept").unwrap();
    std::fs::remove_file(out.join("sync_depth_00001.png")).unwrap();
    let err = extract(&mat, &out, &[], 1);
    assert!(err.contains("1 written, 1 skipped"), "{err}");
    assert_eq!(std::fs::read(&marked).unwrap(), b"kept");
    check_depth(&out.join("sync_depth_00001.png"), 2, filled_value, Float::F32);
    let leftovers: Vec<_> = std::fs::read_dir(&out)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.ends_with(".tmp"))
        .collect();
    assert!(leftovers.is_empty(), "{leftovers:?}");
    // Other options into the same folder would mix depth kinds: refused.
    let err = extract(&mat, &out, &["--depths", "raw"], 2);
    assert!(
        err.contains("--depths filled") && err.contains("--depths raw"),
        "{err}"
    );
}

#[test]
fn missing_file_is_an_error() {
    let dir = tmp();
    let missing = dir.path().join("nope.mat");
    let err = extract(&missing, &dir.path().join("out"), &[], 2);
    assert!(err.contains("nope.mat") && err.contains("No such file"), "{err}");
    assert!(!dir.path().join("out").exists());
}

#[test]
fn file_without_images_is_an_error() {
    let dir = tmp();
    let mat = mat(
        dir.path(),
        &Layout {
            images: false,
            ..Layout::labeled(1)
        },
    );
    let err = extract(&mat, &dir.path().join("out"), &[], 2);
    assert!(err.contains("labeled.mat") && err.contains("`images`"), "{err}");
}

#[test]
fn file_without_the_chosen_depth_is_an_error() {
    let dir = tmp();
    let mat = mat(
        dir.path(),
        &Layout {
            raw: false,
            ..Layout::labeled(1)
        },
    );
    let err = extract(&mat, &dir.path().join("out"), &["--depths", "raw"], 2);
    assert!(
        err.contains("labeled.mat") && err.contains("`rawDepths`"),
        "{err}"
    );
}

#[test]
fn not_an_hdf5_file_is_an_error() {
    let dir = tmp();
    let v5 = dir.path().join("v5.mat");
    let mut bytes = b"MATLAB 5.0 MAT-file, Platform: GLNXA64, Created on: Mon Jan  1 00:00:00 2024".to_vec();
    bytes.resize(4096, 0);
    std::fs::write(&v5, bytes).unwrap();
    let err = extract(&v5, &dir.path().join("out"), &[], 2);
    assert!(err.contains("v5.mat") && err.contains("v7.3"), "{err}");
    let text = dir.path().join("text.mat");
    std::fs::write(&text, "hello").unwrap();
    let err = extract(&text, &dir.path().join("out"), &[], 2);
    assert!(err.contains("text.mat") && err.contains("HDF5"), "{err}");
}
