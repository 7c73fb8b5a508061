//! `p3d-tools nyu extract` with its default `--layout bts`: BTS's
//! official_splits tree, on the golden 6-frame file and on small HDF5 files
//! laid out like nyu_depth_v2_labeled.mat (`nyu_mat/`).
mod common;
mod nyu_mat;

use common::stderr;
use nyu_mat::*;
use std::collections::HashMap;
use std::path::{Path, PathBuf};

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
