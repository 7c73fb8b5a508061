//! `p3d-tools nyu extract` on small HDF5 files laid out like
//! nyu_depth_v2_labeled.mat (MATLAB v7.3: a 512-byte user block, then HDF5 with
//! every MATLAB dimension reversed), written here with the hdf5 crate.
mod common;

use common::stderr;
use std::collections::HashMap;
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
    /// `sceneTypes`, one per frame (MATLAB cell of char arrays); `None`: no such dataset.
    scenes: Option<Vec<String>>,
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
            scenes: Some((1..=frames).map(scene_of).collect()),
        }
    }
}

/// The scene type the test files give frame k (1-based).
fn scene_of(k: usize) -> String {
    ["office", "kitchen", "living_room"][k % 3].to_string()
}

/// Writes a MATLAB-v7.3-like file: HDF5 after a 512-byte user block that starts
/// with MATLAB's text header, in the earliest file format (superblock 0,
/// symbol-table groups; HDF5 2.x's default is superblock 2); chunked, deflated
/// datasets as MATLAB writes them.
fn write_mat(path: &Path, l: &Layout) {
    let (n, w, h) = (l.frames, l.width, l.height);
    let _no_fork = FORK.write().unwrap_or_else(|e| e.into_inner());
    {
        let file = hdf5::File::with_options()
            .with_fapl(|p| p.libver_earliest())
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
        if let Some(scenes) = &l.scenes {
            // As MATLAB writes a cell of strings: each string a uint16 char
            // column under #refs#, the cell a 1 x N array of object references.
            let refs_group = file.create_group("#refs#").unwrap();
            let mut refs = Vec::new();
            for (k, scene) in scenes.iter().enumerate() {
                let units: Vec<u16> = scene.encode_utf16().collect();
                let name = format!("t{k}");
                let ds = refs_group
                    .new_dataset::<u16>()
                    .shape((units.len(), 1))
                    .create(name.as_str())
                    .unwrap();
                ds.write_raw(&units).unwrap();
                refs.push(
                    file.reference::<hdf5::ObjectReference1>(&format!("#refs#/{name}"))
                        .unwrap(),
                );
            }
            let ds = file
                .new_dataset::<hdf5::ObjectReference1>()
                .shape((1, scenes.len()))
                .create("sceneTypes")
                .unwrap();
            ds.write_raw(&refs).unwrap();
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

/// The binary reads with the HDF5 library built from hdf5-metno-src (2.x), not a
/// system libhdf5: 1.10.8 segfaulted on 153 damaged files that 2.x refuses
/// (RELIABILITY.md, `nyu_mat`). `--version` asks the linked library itself.
#[test]
fn the_linked_hdf5_is_the_bundled_2x() {
    let o = run(&["--version"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let out = common::stdout(&o);
    let version = out
        .lines()
        .find_map(|l| l.strip_prefix("HDF5 "))
        .unwrap_or_else(|| panic!("no HDF5 line in --version: {out}"));
    let major: u32 = version.split('.').next().unwrap().parse().unwrap();
    assert!(major >= 2, "HDF5 {version} is linked, not the bundled 2.x");
    assert!(version.contains("linked statically"), "{version}");
}

#[test]
fn rounding_cases_are_what_the_test_claims() {
    // 1.2344999 -> 1234, 1.2345001 -> 1235, 70 m and 65.5354 m clamp to 65535,
    // negatives and sub-half-millimetre values are 0, 0.5001 mm rounds up to 1.
    let got: Vec<u16> = (0..8).map(|r| mm(filled_value(1, r, 0) as f32 as f64)).collect();
    assert_eq!(got, [0, 1234, 1235, 65535, 0, 0, 1, 65535]);
}

/// `--layout flat`'s defaults: the official test split, filled depth, BTS
/// numbering. A 3-frame file has test frames 1 and 2 (frame 3 is a training
/// frame): those are extracted, pixel for pixel, and listed; the other 652 test
/// frames are reported and the exit status is 1.
#[test]
fn flat_test_split_of_a_small_file() {
    let dir = tmp();
    let mat = mat(dir.path(), &Layout::labeled(3));
    let out = dir.path().join("out");
    let err = extract(&mat, &out, &["--layout", "flat"], 1);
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
    extract(
        &mat,
        &out,
        &["--layout", "flat", "--split", "train", "--depths", "raw"],
        1,
    );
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
        &[
            "--layout",
            "flat",
            "--split",
            "all",
            "--numbering",
            "matlab",
            "-j",
            "2",
        ],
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
    let err = extract(&mat, &out, &["--layout", "flat"], 0);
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
    let text =
        std::fs::read_to_string(common::fixtures().join("splits/nyudepthv2_test_files_with_gt.txt")).unwrap();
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
    extract(&mat, &out, &["--layout", "flat"], 1);
    // A kept file is not rewritten: mark one, delete another.
    let marked = out.join("rgb_00000.png");
    std::fs::write(&marked, b"kept").unwrap();
    std::fs::remove_file(out.join("sync_depth_00001.png")).unwrap();
    let err = extract(&mat, &out, &["--layout", "flat"], 1);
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
    let err = extract(&mat, &out, &["--layout", "flat", "--depths", "raw"], 2);
    assert!(
        err.contains("--depths filled") && err.contains("--depths raw"),
        "{err}"
    );
    // ...and so is the other layout.
    let err = extract(&mat, &out, &[], 2);
    assert!(
        err.contains("--layout flat") && err.contains("--layout bts"),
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
    let err = extract(
        &mat,
        &dir.path().join("out"),
        &["--layout", "flat", "--depths", "raw"],
        2,
    );
    assert!(
        err.contains("labeled.mat") && err.contains("`rawDepths`"),
        "{err}"
    );
    // BTS's tree is made of rawDepths: the default needs them too.
    let err = extract(&mat, &dir.path().join("out"), &[], 2);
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

// ---------------------------------------------------------------------------
// --layout bts (the default): BTS's official_splits tree.

/// Largest difference allowed between the decoded pixels of our JPEGs and of
/// BTS's (both decoded by the same libjpeg-turbo): none. OpenCV and this tool
/// encode with the same library and settings (accurate DCT, quality 95, 4:2:0,
/// standard Huffman tables); measured with Debian's libturbojpeg 2.1.5 against
/// BTS's files from OpenCV 4.10: difference 0, and all 6 files byte-identical.
const JPEG_TOLERANCE: i32 = 0;

/// Relative paths of the files under `dir`, sorted, `/`-separated.
fn files_under(dir: &Path) -> Vec<String> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap_or_else(|e| panic!("{}: {e}", d.display())) {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else {
                let rel = p.strip_prefix(dir).unwrap();
                out.push(rel.to_string_lossy().replace('\\', "/"));
            }
        }
    }
    out.sort();
    out
}

fn decode_jpeg(path: &Path) -> (usize, usize, Vec<u8>) {
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    p3d_tools::io::jpeg::decode_rgb(&bytes).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

fn max_diff(a: &[u8], b: &[u8]) -> i32 {
    assert_eq!(a.len(), b.len());
    a.iter()
        .zip(b)
        .map(|(x, y)| i32::from(x.abs_diff(*y)))
        .max()
        .unwrap_or(0)
}

fn text(path: &Path) -> String {
    std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

fn golden() -> PathBuf {
    common::fixtures().join("nyu_extract")
}

/// The golden 6-frame file (the real file's layout) with default flags gives
/// BTS's tree: the same files, depth pixels equal, JPEGs decoding to BTS's
/// pixels, the two lists byte for byte.
#[test]
fn golden_6_frames_give_btss_official_splits() {
    let dir = tmp();
    let out = dir.path().join("official_splits");
    let err = extract(&golden().join("nyu_depth_v2_labeled_6frames.mat"), &out, &[], 1);
    assert!(
        err.contains("6 written, 0 skipped") && err.contains("--layout bts --rgb jpg"),
        "{err}"
    );
    // Exit status 1: the official split names 1443 frames the 6-frame file lacks.
    assert!(err.contains("652 frame(s) of the official test split"), "{err}");
    let reference = golden().join("official_splits");
    let want = files_under(&reference);
    assert_eq!(want.len(), 12);
    let got: Vec<String> = files_under(&out)
        .into_iter()
        .filter(|f| f.contains('/'))
        .collect();
    assert_eq!(got, want);
    let (mut worst, mut identical) = (0, 0);
    for f in &want {
        let (ours, theirs) = (out.join(f), reference.join(f));
        if f.ends_with(".png") {
            let (a, b) = (read_u16(&ours), read_u16(&theirs));
            assert_eq!(a.dimensions(), b.dimensions(), "{f}");
            assert!(a.as_raw() == b.as_raw(), "{f}: depth pixels differ");
        } else {
            identical += usize::from(std::fs::read(&ours).unwrap() == std::fs::read(&theirs).unwrap());
            let (aw, ah, a) = decode_jpeg(&ours);
            let (bw, bh, b) = decode_jpeg(&theirs);
            assert_eq!((aw, ah), (bw, bh), "{f}");
            let d = max_diff(&a, &b);
            eprintln!("{f}: max decoded pixel difference to BTS's JPEG {d}");
            worst = worst.max(d);
        }
    }
    eprintln!("golden JPEGs: max decoded pixel difference {worst}; {identical} of 6 files byte-identical");
    assert!(worst <= JPEG_TOLERANCE, "JPEG pixels differ by up to {worst}");
    for list in [
        "nyudepthv2_test_files_with_gt.txt",
        "nyudepthv2_train_files_with_gt.txt",
    ] {
        assert_eq!(text(&out.join(list)), text(&golden().join(list)), "{list}");
    }
    // A rerun finds everything in place.
    let err = extract(&golden().join("nyu_depth_v2_labeled_6frames.mat"), &out, &[], 1);
    assert!(err.contains("0 written, 6 skipped"), "{err}");
}

/// `--rgb png`: the pixels that went into the JPEG (black boundary included), losslessly.
#[test]
fn rgb_png_holds_the_pixels_before_jpeg() {
    let dir = tmp();
    let out = dir.path().join("out");
    let mat = golden().join("nyu_depth_v2_labeled_6frames.mat");
    let err = extract(&mat, &out, &["--rgb", "png", "--split", "test"], 1);
    assert!(err.contains("2 written"), "{err}");
    assert_eq!(
        files_under(&out),
        [
            "nyu_extract.json",
            "nyudepthv2_test_files_with_gt.txt",
            "test/office/rgb_00000.png",
            "test/office/rgb_00001.png",
            "test/office/sync_depth_00000.png",
            "test/office/sync_depth_00001.png",
        ]
    );
    assert_eq!(
        text(&out.join("nyudepthv2_test_files_with_gt.txt")),
        "office/rgb_00000.png office/sync_depth_00000.png 518.8579\n\
         office/rgb_00001.png office/sync_depth_00001.png 518.8579\n"
    );
    let frame = {
        let _no_fork = FORK.write().unwrap_or_else(|e| e.into_inner());
        let set = p3d_tools::prep::nyu::LabeledSet::open(&mat).unwrap();
        set.read_rgb(1).unwrap()
    };
    let png = read_rgb(&out.join("test/office/rgb_00000.png"));
    for (col, row, px) in png.enumerate_pixels() {
        let (row, col) = (row as usize, col as usize);
        let inside = (7..474).contains(&row) && (7..632).contains(&col);
        let want = if inside { frame.pixel(row, col) } else { [0; 3] };
        assert_eq!(px.0, want, "row {row} col {col}");
    }
    // Encoded as OpenCV would, these pixels give BTS's JPEG.
    let jpeg = p3d_tools::io::jpeg::encode_rgb_like_opencv(640, 480, png.as_raw(), 95).unwrap();
    let (_, _, ours) = p3d_tools::io::jpeg::decode_rgb(&jpeg).unwrap();
    let (_, _, theirs) = decode_jpeg(&golden().join("official_splits/test/office/rgb_00000.jpg"));
    assert!(max_diff(&ours, &theirs) <= JPEG_TOLERANCE);
}

/// BTS's depth: metres x 1000 in float32, then numpy's astype(np.uint16), which
/// truncates (and wraps out of range: 70.25 m -> 4714, -0.75 m -> 64786).
fn bts_mm(m: f64) -> u16 {
    let v = f64::from(m as f32 * 1000.0f32);
    if v.is_nan() || v.abs() >= 2_147_483_648.0 {
        0
    } else {
        (v as i32) as u16
    }
}

#[test]
fn bts_tree_of_a_small_file() {
    let dir = tmp();
    let mat = mat(dir.path(), &Layout::labeled(3));
    let out = dir.path().join("out");
    let err = extract(&mat, &out, &["--rgb", "png", "-j", "2"], 1);
    assert!(err.contains("3 written"), "{err}");
    // Frames 1, 2 are test frames, 3 a training frame; scenes kitchen, living_room, office.
    assert_eq!(
        files_under(&out),
        [
            "nyu_extract.json",
            "nyudepthv2_test_files_with_gt.txt",
            "nyudepthv2_train_files_with_gt.txt",
            "test/kitchen/rgb_00000.png",
            "test/kitchen/sync_depth_00000.png",
            "test/living_room/rgb_00001.png",
            "test/living_room/sync_depth_00001.png",
            "train/office/rgb_00002.png",
            "train/office/sync_depth_00002.png",
        ]
    );
    for (k, file) in [
        (1, "test/kitchen/rgb_00000.png"),
        (3, "train/office/rgb_00002.png"),
    ] {
        let img = read_rgb(&out.join(file));
        for (col, row, px) in img.enumerate_pixels() {
            let (row, col) = (row as usize, col as usize);
            let inside = (7..474).contains(&row) && (7..632).contains(&col);
            let want = if inside {
                [0, 1, 2].map(|ch| rgb_value(k, ch, row, col))
            } else {
                [0; 3]
            };
            assert_eq!(px.0, want, "{file} row {row} col {col}");
        }
    }
    let depth = read_u16(&out.join("test/living_room/sync_depth_00001.png"));
    for (col, row, px) in depth.enumerate_pixels() {
        let (row, col) = (row as usize, col as usize);
        let m = raw_value(2, row, col);
        assert_eq!(px.0[0], bts_mm(m), "row {row} col {col} ({m} m)");
    }
    // The quirks are there: wrapped, not clamped.
    assert_eq!(bts_mm(70.25), 4714);
    assert_eq!(bts_mm(-0.75), 64786);
    assert_eq!(
        lines(&out.join("nyudepthv2_test_files_with_gt.txt")),
        [
            "kitchen/rgb_00000.png kitchen/sync_depth_00000.png 518.8579",
            "living_room/rgb_00001.png living_room/sync_depth_00001.png 518.8579"
        ]
    );
    assert_eq!(
        text(&out.join("nyudepthv2_train_files_with_gt.txt")),
        "office/rgb_00002.png office/sync_depth_00002.png 518.8579\n"
    );
    // Default --rgb jpg into the same folder would mix formats: refused.
    let err = extract(&mat, &out, &[], 2);
    assert!(err.contains("--rgb png") && err.contains("--rgb jpg"), "{err}");
}

#[test]
fn bts_layout_needs_scene_types() {
    let dir = tmp();
    let mat = mat(
        dir.path(),
        &Layout {
            scenes: None,
            ..Layout::labeled(1)
        },
    );
    let out = dir.path().join("out");
    let err = extract(&mat, &out, &[], 2);
    assert!(
        err.contains("labeled.mat") && err.contains("`sceneTypes`") && err.contains("--layout flat"),
        "{err}"
    );
    assert!(!out.exists());
    // The flat layout does without.
    extract(&mat, &out, &["--layout", "flat"], 1);
    assert!(out.join("rgb_00000.png").exists());
}

#[test]
fn a_frame_with_an_unusable_scene_type_fails_alone() {
    let dir = tmp();
    let scenes = ["kitchen", "../up", "office"].map(String::from).to_vec();
    let mat = mat(
        dir.path(),
        &Layout {
            scenes: Some(scenes),
            ..Layout::labeled(3)
        },
    );
    let out = dir.path().join("out");
    let err = extract(&mat, &out, &[], 1);
    assert!(err.contains("2 written") && err.contains("1 failed"), "{err}");
    assert!(err.contains("failed: frame 2") && err.contains("../up"), "{err}");
    assert!(!dir.path().join("up").exists());
    assert_eq!(
        lines(&out.join("nyudepthv2_test_files_with_gt.txt")),
        ["kitchen/rgb_00000.jpg kitchen/sync_depth_00000.png 518.8579"]
    );
    assert!(out.join("train/office/rgb_00002.jpg").exists());
}

#[test]
fn flags_of_the_other_layout_are_refused() {
    let dir = tmp();
    let mat = mat(dir.path(), &Layout::labeled(1));
    let out = dir.path().join("out");
    for (args, needle) in [
        (&["--depths", "raw"][..], "--layout flat"),
        (&["--numbering", "matlab"][..], "--layout flat"),
        (&["--layout", "flat", "--rgb", "jpg"][..], "--layout bts"),
    ] {
        let err = extract(&mat, &out, args, 2);
        assert!(err.contains(needle), "{args:?}: {err}");
    }
    assert!(!out.exists());
}

/// BTS's shipped test list, the scene of each 0-based frame number in it, and the
/// official 1-based test indices.
fn shipped_test_list() -> (String, HashMap<usize, String>, Vec<usize>) {
    let shipped = text(&common::fixtures().join("splits/nyudepthv2_test_files_with_gt.txt"));
    let scenes: HashMap<usize, String> = shipped
        .lines()
        .map(|l| {
            let rgb = l.split(' ').next().unwrap();
            let (scene, name) = rgb.split_once('/').unwrap();
            let n = name.trim_start_matches("rgb_").trim_end_matches(".jpg");
            (n.parse().unwrap(), scene.to_string())
        })
        .collect();
    let official: Vec<usize> = text(&common::fixtures().join("splits/nyu_labeled_test_1based.txt"))
        .split_whitespace()
        .map(|t| t.parse().unwrap())
        .collect();
    (shipped, scenes, official)
}

/// The test list of the complete 1449-frame file, built from the official
/// 1-based indices by the list writer the extractor uses, is BTS's shipped
/// `nyudepthv2_test_files_with_gt.txt` line for line. (There are no real
/// sceneTypes here, so each frame's scene comes from the shipped list; what is
/// checked is the index set, official minus 1, the line format, the order and
/// the final newline.)
#[test]
fn test_list_of_the_complete_file_is_btss_shipped_list() {
    use p3d_tools::prep::nyu::{write_bts_list, BtsEntry, RgbFormat};
    let (shipped, scenes, official) = shipped_test_list();
    assert_eq!((official.len(), scenes.len()), (654, 654));
    let entries: Vec<BtsEntry> = official
        .iter()
        .map(|&k| BtsEntry {
            index: k,
            scene: scenes
                .get(&(k - 1))
                .unwrap_or_else(|| panic!("official test frame {k} is not {:05} in BTS's list", k - 1))
                .clone(),
        })
        .collect();
    let dir = tmp();
    let path = dir.path().join("nyudepthv2_test_files_with_gt.txt");
    write_bts_list(&path, &entries, RgbFormat::Jpg).unwrap();
    let ours = text(&path);
    let (a, b): (Vec<&str>, Vec<&str>) = (ours.lines().collect(), shipped.lines().collect());
    assert_eq!(a.len(), b.len());
    for (i, (x, y)) in a.iter().zip(&b).enumerate() {
        assert_eq!(x, y, "line {}", i + 1);
    }
    // Every line of ours ends in a newline, as in the golden lists; BTS's shipped
    // file lacks the last one, the only byte that differs.
    assert!(ours.ends_with(".png 518.8579\n") && !shipped.ends_with('\n'));
    assert_eq!(ours.strip_suffix('\n').unwrap(), shipped);
    // The order is BTS's, not a plain sort: 19 of its lines are out of path order.
    let mut sorted = b.clone();
    sorted.sort();
    assert_ne!(sorted, b);
}

/// End to end: a 1449-frame file (tiny frames) whose sceneTypes are the real
/// file's test scenes, extracted with default flags: nothing fails and the test
/// list is BTS's shipped one.
#[test]
fn full_size_file_with_default_flags_gives_btss_test_list() {
    let (shipped, scenes, _) = shipped_test_list();
    let all: Vec<String> = (0..1449)
        .map(|n| scenes.get(&n).cloned().unwrap_or_else(|| "bedroom".into()))
        .collect();
    let dir = tmp();
    let mat = mat(
        dir.path(),
        &Layout {
            width: 4,
            height: 3,
            scenes: Some(all),
            ..Layout::labeled(1449)
        },
    );
    let out = dir.path().join("out");
    let err = extract(&mat, &out, &[], 0);
    assert!(
        err.contains("1449 written, 0 skipped (already there), 0 failed"),
        "{err}"
    );
    assert_eq!(
        text(&out.join("nyudepthv2_test_files_with_gt.txt")).strip_suffix('\n'),
        Some(&shipped[..])
    );
    assert_eq!(lines(&out.join("nyudepthv2_train_files_with_gt.txt")).len(), 795);
    assert!(out.join("test/bathroom/rgb_00045.jpg").exists());
    assert!(out.join("train/bedroom/sync_depth_00002.png").exists());
}

/// BTS's out-of-order lines belong to the real file's scenes: a file whose
/// frames carry other scenes gets a plainly sorted list.
#[test]
fn other_scenes_give_a_plainly_sorted_list() {
    use p3d_tools::prep::nyu::{bts_list_lines, BtsEntry, RgbFormat};
    let (_, _, official) = shipped_test_list();
    let entries: Vec<BtsEntry> = official
        .iter()
        .map(|&k| BtsEntry {
            index: k,
            scene: format!("scene_{}", k % 3),
        })
        .collect();
    let lines = bts_list_lines(&entries, RgbFormat::Jpg);
    let mut sorted = lines.clone();
    sorted.sort();
    assert_eq!(lines, sorted);
    assert_eq!(lines.len(), 654);
}

/// Every `nyu_mat` fuzz finding (`fixtures/fuzz/nyu_mat/`; RELIABILITY.md) goes
/// through `nyu extract`: the 153 inputs that segfaulted or aborted Debian's
/// HDF5 1.10.8, the 5 that took it seconds to minutes, and those that once
/// crashed or stalled our own reader. With the bundled HDF5 2.x none crashes
/// the library: each is an error naming the file (exit 2, or 1 where only some
/// frames fail). The supervised child still stands between a crash inside the
/// library and the command.
#[test]
fn hdf5_crashers_become_clear_errors() {
    let corpus = common::fixtures().join("fuzz/nyu_mat");
    let mut files: Vec<_> = std::fs::read_dir(&corpus)
        .unwrap()
        .flatten()
        .map(|e| e.path())
        .collect();
    files.sort();
    let crashers = files
        .iter()
        .filter(|p| p.file_name().unwrap().to_string_lossy().starts_with("abort-"))
        .count();
    assert!(crashers >= 150, "{crashers} crashers");
    let mut crashes = Vec::new();
    for mat in &files {
        let dir = tmp();
        let out = dir.path().join("out");
        let o = run(&[
            "nyu",
            "extract",
            mat.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
            "--layout",
            "flat",
            "--split",
            "all",
            "--depths",
            "raw",
            "-j",
            "1",
            "--quiet",
        ]);
        let err = stderr(&o);
        assert!(
            matches!(o.status.code(), Some(1 | 2)),
            "{}: {:?}\n{err}",
            mat.display(),
            o.status
        );
        assert!(
            err.contains(mat.to_str().unwrap()),
            "{}: the error names the file: {err}",
            mat.display()
        );
        if err.contains("the HDF5 library crashed") {
            crashes.push(err);
        }
    }
    assert!(
        crashes.is_empty(),
        "{} of {} inputs crashed the HDF5 library:\n{}",
        crashes.len(),
        files.len(),
        crashes.join("")
    );
}
