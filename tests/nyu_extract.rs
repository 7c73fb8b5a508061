//! `p3d-tools nyu extract --layout flat` and bad files, on small HDF5 files
//! laid out like nyu_depth_v2_labeled.mat (`nyu_mat/`).
mod common;
mod nyu_mat;

use common::stderr;
use nyu_mat::*;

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
