//! `p3d-tools inpaint`, `crop` and `resize` end to end: golden fills through
//! files, batch behaviour (resume, shard, failures), and lossless crops.
mod common;
use common::*;
use p3d_tools::io::{read_depth, read_npy_f64, read_rgb, DepthScale};
use std::path::Path;

const MM: DepthScale = DepthScale {
    png: 1000.0,
    float: 1.0,
};

fn p(path: &Path) -> &str {
    path.to_str().unwrap()
}

fn max_diff(a: &[f32], b: &[f64]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (*x as f64 - y).abs())
        .fold(0.0, f64::max)
}

#[test]
fn inpaint_reproduces_both_goldens_through_float32_files() {
    let dir = tempfile::tempdir().unwrap();
    let root = fixtures().join("inpaint");
    for (rgb, raw, want) in [
        (
            "nyu/rgb_00000.png",
            "nyu/raw_depth_00000.png",
            "nyu/filled_00000.npy",
        ),
        (
            "synthetic/rgb.png",
            "synthetic/depth_in_mm.png",
            "synthetic/depth_out_m.npy",
        ),
    ] {
        for ext in ["npy", "exr"] {
            let out = dir.path().join(format!("out.{ext}"));
            let o = run(&[
                "inpaint",
                "--rgb",
                p(&root.join(rgb)),
                "--depth",
                p(&root.join(raw)),
                "--out",
                p(&out),
            ]);
            assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
            let got = read_depth(&out, MM).unwrap();
            let (shape, want_v) = read_npy_f64(&root.join(want)).unwrap();
            assert_eq!(shape, vec![480, 640]);
            let d = max_diff(got.data(), &want_v);
            assert!(d <= 1e-5, "{rgb} via .{ext}: max |diff| {d} m");
        }
    }
}

/// A root with `n` copies of the synthetic frame as `scene/rgb_K.png` + `scene/raw_K.png`.
fn batch_root(n: usize) -> tempfile::TempDir {
    let dir = tempfile::tempdir().unwrap();
    let src = fixtures().join("inpaint/synthetic");
    std::fs::create_dir_all(dir.path().join("root/scene")).unwrap();
    let mut list = String::new();
    for k in 0..n {
        std::fs::copy(
            src.join("rgb.png"),
            dir.path().join(format!("root/scene/rgb_{k}.png")),
        )
        .unwrap();
        std::fs::copy(
            src.join("depth_in_mm.png"),
            dir.path().join(format!("root/scene/raw_{k}.png")),
        )
        .unwrap();
        list.push_str(&format!("scene/rgb_{k}.png scene/raw_{k}.png 518.8579\n"));
    }
    std::fs::write(dir.path().join("list.txt"), list).unwrap();
    dir
}

#[test]
fn inpaint_batch_goes_on_past_a_bad_frame_resumes_and_shards() {
    let dir = batch_root(3);
    let d = dir.path();
    std::fs::write(d.join("root/scene/rgb_1.png"), b"broken").unwrap();
    let (list, root, out) = (d.join("list.txt"), d.join("root"), d.join("out"));
    let args = [
        "inpaint",
        "--quiet",
        "--list",
        p(&list),
        "--root",
        p(&root),
        "--out-dir",
        p(&out),
        "--format",
        "npy",
    ];
    let o = run(&args);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    let err = stderr(&o);
    assert!(
        err.contains("2 written") && err.contains("1 failed") && err.contains("rgb_1.png"),
        "{err}"
    );
    let want = read_npy_f64(&fixtures().join("inpaint/synthetic/depth_out_m.npy"))
        .unwrap()
        .1;
    for k in [0, 2] {
        let got = read_depth(&out.join(format!("scene/raw_{k}.npy")), MM).unwrap();
        assert!(max_diff(got.data(), &want) <= 1e-5);
    }
    assert!(
        !out.join("scene/raw_1.npy").exists(),
        "no output for the bad frame"
    );
    // A rerun skips what is there and retries the failure.
    std::fs::copy(
        fixtures().join("inpaint/synthetic/rgb.png"),
        d.join("root/scene/rgb_1.png"),
    )
    .unwrap();
    let o = run(&args);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    assert!(stderr(&o).contains("1 written, 2 skipped"), "{}", stderr(&o));
    // --shard 1/2 takes items 1 only (of 0, 1, 2).
    let out2 = d.join("out2");
    let o = run(&[
        "inpaint",
        "--quiet",
        "--list",
        p(&list),
        "--root",
        p(&root),
        "--out-dir",
        p(&out2),
        "--shard",
        "1/2",
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    assert!(out2.join("scene/raw_1.png").exists() && !out2.join("scene/raw_0.png").exists());
}

#[test]
fn inpaint_refuses_what_it_cannot_fill() {
    let dir = tempfile::tempdir().unwrap();
    let rgb = fixtures().join("inpaint/synthetic/rgb.png");
    // All missing.
    let zeros = dir.path().join("zeros.png");
    p3d_tools::io::write_depth(&zeros, &p3d_tools::DepthMap::zeros(640, 480), MM).unwrap();
    let out = dir.path().join("out.png");
    let o = run(&[
        "inpaint",
        "--rgb",
        p(&rgb),
        "--depth",
        p(&zeros),
        "--out",
        p(&out),
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert!(
        stderr(&o).contains("no valid pixel") && stderr(&o).contains("zeros.png"),
        "{}",
        stderr(&o)
    );
    assert!(!out.exists());
    // RGB and depth of different sizes.
    let small = dir.path().join("small.png");
    p3d_tools::io::write_depth(
        &small,
        &p3d_tools::DepthMap::new(4, 3, vec![1.0; 12]).unwrap(),
        MM,
    )
    .unwrap();
    let o = run(&[
        "inpaint",
        "--rgb",
        p(&rgb),
        "--depth",
        p(&small),
        "--out",
        p(&out),
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert!(
        stderr(&o).contains("480x640") && stderr(&o).contains("3x4"),
        "{}",
        stderr(&o)
    );
    // A missing input names the file.
    let o = run(&[
        "inpaint",
        "--rgb",
        "/nope/rgb.png",
        "--depth",
        p(&small),
        "--out",
        p(&out),
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("/nope/rgb.png"));
}

#[test]
fn crop_is_lossless_and_knows_the_windows() {
    let dir = tempfile::tempdir().unwrap();
    let kitti = fixtures().join("eval/kitti/gt/0000000005.png");
    let out = dir.path().join("kb.png");
    let o = run(&[
        "crop",
        "--quiet",
        "--crop",
        "kb",
        "--depth-scale",
        "256",
        p(&kitti),
        p(&out),
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let full = read_depth(&kitti, DepthScale::png(256.0)).unwrap();
    let kb = read_depth(&out, DepthScale::png(256.0)).unwrap();
    assert_eq!(kb.shape(), (352, 1216));
    assert_eq!(
        kb,
        full.crop(p3d_tools::depth::crop::Crop::Kb.rect(375, 1242).unwrap())
            .unwrap()
    );
    // RGB, NYU Eigen crop, with intrinsics.
    let rgb = fixtures().join("inpaint/nyu/rgb_00000.png");
    let out = dir.path().join("rgb_crop.png");
    let o = run(&[
        "crop",
        "--quiet",
        "--crop",
        "eigen-nyu",
        "--intrinsics",
        "518.8579,519.4696,325.5824,253.7362",
        p(&rgb),
        p(&out),
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    assert_eq!(stdout(&o).trim(), "518.8579,519.4696,284.5824,208.7362");
    let (a, b) = (read_rgb(&rgb).unwrap(), read_rgb(&out).unwrap());
    assert_eq!((b.width(), b.height()), (560, 426));
    assert_eq!(b.get_pixel(0, 0), a.get_pixel(41, 45));
    // Too small for the crop: reported, exit 1, no output.
    let o = run(&[
        "crop",
        "--quiet",
        "--crop",
        "kb",
        p(&rgb),
        p(&dir.path().join("x.png")),
    ]);
    assert_eq!(o.status.code(), Some(1));
    assert!(stderr(&o).contains("352x1216"), "{}", stderr(&o));
    assert!(!dir.path().join("x.png").exists());
}

#[test]
fn resize_depth_never_blends_and_mirrors_trees() {
    let dir = tempfile::tempdir().unwrap();
    let src = dir.path().join("in/a");
    std::fs::create_dir_all(&src).unwrap();
    std::fs::copy(
        fixtures().join("inpaint/nyu/raw_depth_00000.png"),
        src.join("d.png"),
    )
    .unwrap();
    std::fs::copy(fixtures().join("inpaint/nyu/rgb_00000.png"), src.join("c.png")).unwrap();
    let out = dir.path().join("out");
    let o = run(&[
        "resize",
        "--quiet",
        "--to",
        "333x250",
        p(&dir.path().join("in")),
        p(&out),
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let before = read_depth(&src.join("d.png"), MM).unwrap();
    let after = read_depth(&out.join("a/d.png"), MM).unwrap();
    assert_eq!(after.shape(), (250, 333));
    let values: std::collections::HashSet<u32> = before.data().iter().map(|v| v.to_bits()).collect();
    assert!(
        after.data().iter().all(|v| values.contains(&v.to_bits())),
        "only source values appear"
    );
    assert!(after.data().contains(&0.0), "holes stay holes");
    let c = read_rgb(&out.join("a/c.png")).unwrap();
    assert_eq!((c.width(), c.height()), (333, 250));
    // Intrinsics scale with the image.
    let o = run(&[
        "resize",
        "--quiet",
        "--overwrite",
        "--to",
        "320x240",
        "--intrinsics",
        "518.8579,519.4696,325.5824,253.7362",
        p(&src.join("d.png")),
        p(&dir.path().join("half.png")),
    ]);
    assert_eq!(stdout(&o).trim(), "259.42895,259.7348,162.7912,126.8681");
}
