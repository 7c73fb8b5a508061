//! `p3d-tools adapt`: every adapter on a small synthetic dataset written here
//! in its exact native layout and encoding, checked value by value.
//!
//! Native frames are 128x96 (ScanNet colour 256x192) made of 4x4 blocks of
//! constant depth and colour; the output is 64x48, so each output block is
//! 16x12 and its centre (16j+8, 12i+6) maps to the inside of native block
//! (i, j) under both the nearest-depth and the area-RGB rule.
mod common;
use common::*;
use image::{ImageBuffer, Luma, Rgb, RgbImage};
use std::collections::HashMap;
use std::path::{Path, PathBuf};

const W: u32 = 128;
const H: u32 = 96;

/// Block index of native pixel (x, y) in a `w` x `h` image of 4x4 blocks.
fn block(x: u32, y: u32, w: u32, h: u32) -> usize {
    ((y * 4 / h) * 4 + x * 4 / w) as usize
}

fn colour(b: usize) -> [u8; 3] {
    let b = b as u32;
    [
        (40 + 12 * b) as u8,
        (200 - 9 * b) as u8,
        (60 + (b * 37) % 150) as u8,
    ]
}

/// Depth of block b in mm (block 5 is left for the invalid cases).
fn depth_mm(b: usize) -> u16 {
    500 + 300 * b as u16
}

fn mkdir(p: &Path) {
    std::fs::create_dir_all(p).unwrap();
}

fn rgb_image(w: u32, h: u32) -> RgbImage {
    ImageBuffer::from_fn(w, h, |x, y| Rgb(colour(block(x, y, w, h))))
}

fn save_rgb(path: &Path, img: &RgbImage) {
    mkdir(path.parent().unwrap());
    let ext = path.extension().unwrap().to_string_lossy().to_ascii_lowercase();
    if ext == "jpg" || ext == "jpeg" {
        let mut f = std::fs::File::create(path).unwrap();
        image::codecs::jpeg::JpegEncoder::new_with_quality(&mut f, 100)
            .encode_image(img)
            .unwrap();
    } else {
        img.save(path).unwrap();
    }
}

fn save_png16(path: &Path, w: u32, h: u32, value: impl Fn(usize) -> u16) {
    mkdir(path.parent().unwrap());
    let img: ImageBuffer<Luma<u16>, Vec<u16>> =
        ImageBuffer::from_fn(w, h, |x, y| Luma([value(block(x, y, w, h))]));
    img.save(path).unwrap();
}

/// A .npy file with the given dtype descr, shape and raw little-endian data.
fn save_npy(path: &Path, descr: &str, shape: &[usize], data: &[u8]) {
    mkdir(path.parent().unwrap());
    let shape_s = match shape {
        [a] => format!("({a},)"),
        _ => format!(
            "({})",
            shape.iter().map(|d| d.to_string()).collect::<Vec<_>>().join(", ")
        ),
    };
    let mut header = format!("{{'descr': '{descr}', 'fortran_order': False, 'shape': {shape_s}, }}");
    while (10 + header.len() + 1) % 64 != 0 {
        header.push(' ');
    }
    header.push('\n');
    let mut bytes = b"\x93NUMPY\x01\x00".to_vec();
    bytes.extend_from_slice(&(header.len() as u16).to_le_bytes());
    bytes.extend_from_slice(header.as_bytes());
    bytes.extend_from_slice(data);
    std::fs::write(path, bytes).unwrap();
}

fn f32_grid(w: u32, h: u32, value: impl Fn(usize) -> f32) -> Vec<u8> {
    let mut out = Vec::new();
    for y in 0..h {
        for x in 0..w {
            out.extend_from_slice(&value(block(x, y, w, h)).to_le_bytes());
        }
    }
    out
}

fn tmp() -> tempfile::TempDir {
    tempfile::tempdir().unwrap()
}

fn adapt(args: &[&str], code: i32) -> String {
    let o = run(&[&["adapt"], args].concat());
    assert_eq!(
        o.status.code(),
        Some(code),
        "p3d-tools adapt {args:?}\nstdout:\n{}\nstderr:\n{}",
        stdout(&o),
        stderr(&o)
    );
    stderr(&o)
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// manifest.csv rows by id.
fn manifest(out: &Path) -> HashMap<String, HashMap<String, String>> {
    let mut rdr = csv::Reader::from_path(out.join("manifest.csv")).unwrap();
    let headers = rdr.headers().unwrap().clone();
    assert_eq!(
        headers.iter().collect::<Vec<_>>(),
        [
            "id",
            "rgb",
            "depth",
            "fx",
            "fy",
            "cx",
            "cy",
            "depth_scale",
            "max_depth",
            "source"
        ]
    );
    rdr.records()
        .map(|r| {
            let r = r.unwrap();
            let row: HashMap<String, String> = headers
                .iter()
                .zip(r.iter())
                .map(|(h, v)| (h.to_string(), v.to_string()))
                .collect();
            (row["id"].clone(), row)
        })
        .collect()
}

fn assert_k(row: &HashMap<String, String>, k: [f64; 4]) {
    for (name, want) in ["fx", "fy", "cx", "cy"].iter().zip(k) {
        let got: f64 = row[*name].parse().unwrap();
        assert!((got - want).abs() < 1e-9, "{name}: {got} != {want} in {row:?}");
    }
}

fn read_depth_png(path: &Path) -> ImageBuffer<Luma<u16>, Vec<u16>> {
    image::open(path)
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
        .into_luma16()
}

/// Checks the output frame `id` at the 16 block centres: depth (stored
/// values) and colour (within `tol`, JPEG inputs).
fn check_frame(
    out: &Path,
    id: &str,
    depth: impl Fn(usize) -> u16,
    rgb_at: impl Fn(u32, u32) -> (u32, u32, usize),
    tol: i32,
) {
    let d = read_depth_png(&out.join(format!("depth/{id}.png")));
    let c = image::open(out.join(format!("rgb/{id}.png")))
        .unwrap()
        .into_rgb8();
    assert_eq!(d.dimensions(), (64, 48));
    assert_eq!(c.dimensions(), (64, 48));
    for i in 0..4u32 {
        for j in 0..4u32 {
            let b = (i * 4 + j) as usize;
            let (x, y) = (16 * j + 8, 12 * i + 6);
            assert_eq!(
                d.get_pixel(x, y)[0],
                depth(b),
                "{id}: depth of block {b} at ({x},{y})"
            );
            let (cx, cy, cb) = rgb_at(i, j);
            let got = c.get_pixel(cx, cy).0;
            let want = colour(cb);
            for k in 0..3 {
                assert!(
                    (got[k] as i32 - want[k] as i32).abs() <= tol,
                    "{id}: colour at ({cx},{cy}) is {got:?}, expected {want:?} (block {cb})"
                );
            }
        }
    }
}

fn centres(i: u32, j: u32) -> (u32, u32, usize) {
    (16 * j + 8, 12 * i + 6, (i * 4 + j) as usize)
}

fn mm_with_hole(b: usize) -> u16 {
    if b == 5 {
        0
    } else {
        depth_mm(b)
    }
}

// ---------------------------------------------------------------- ScanNet

fn scannet_scene(root: &Path, scene: &str, frames: &[&str]) -> PathBuf {
    let dir = root.join(scene);
    let intr = dir.join("intrinsic");
    mkdir(&intr);
    // Depth camera: 128x96, principal point at the image centre.
    std::fs::write(
        intr.join("intrinsic_depth.txt"),
        "100.000000 0.000000 63.500000 0.000000\n0.000000 100.000000 47.500000 0.000000\n0.000000 0.000000 1.000000 0.000000\n0.000000 0.000000 0.000000 1.000000\n",
    )
    .unwrap();
    // Colour camera: twice the focal length, principal point 32 px right of
    // centre: depth pixel u sees colour u_c = 2u + 32, v_c = 2v.
    std::fs::write(
        intr.join("intrinsic_color.txt"),
        "200 0 159 0\n0 200 95 0\n0 0 1 0\n0 0 0 1\n",
    )
    .unwrap();
    for f in frames {
        save_rgb(&dir.join(format!("color/{f}.jpg")), &rgb_image(256, 192));
        save_png16(&dir.join(format!("depth/{f}.png")), W, H, mm_with_hole);
    }
    dir
}

#[test]
fn scannet_warps_colour_into_the_depth_camera() {
    let t = tmp();
    let (root, out) = (t.path().join("scans"), t.path().join("out"));
    scannet_scene(&root, "scene0707_00", &["0", "10"]);
    let err = adapt(
        &[
            "scannet",
            "--root",
            s(&root),
            "--out",
            s(&out),
            "--size",
            "64x48",
            "--quiet",
        ],
        0,
    );
    assert!(err.contains("2 written"), "{err}");
    let m = manifest(&out);
    assert_eq!(m.len(), 2);
    let row = &m["scene0707_00/0"];
    assert_eq!(row["rgb"], "rgb/scene0707_00/0.png");
    assert_eq!(row["depth"], "depth/scene0707_00/0.png");
    assert_eq!(
        (
            row["depth_scale"].as_str(),
            row["max_depth"].as_str(),
            row["source"].as_str()
        ),
        ("1000", "10", "scannet")
    );
    // K_depth scaled by 1/2.
    assert_k(row, [50.0, 50.0, 31.75, 23.75]);
    // Depth at block centres; colour warped: output (16j, 12i+6) sees colour
    // pixels 64j+32.., 48i+24.. = the centre of colour block (i, j). A plain
    // resize would show block (i, j) at (16j+8, ..) instead.
    for id in ["scene0707_00/0", "scene0707_00/10"] {
        check_frame(
            &out,
            id,
            mm_with_hole,
            |i, j| (16 * j, 12 * i + 6, (i * 4 + j) as usize),
            3,
        );
        // Where the two rules disagree: output x = 16j - 4 sees colour x =
        // 64j + 16.. (block j) once warped, but 64j - 16.. (block j - 1) by a
        // plain resize.
        check_frame(
            &out,
            id,
            mm_with_hole,
            |i, j| {
                (
                    if j == 0 { 2 } else { 16 * j - 4 },
                    12 * i + 6,
                    (i * 4 + j) as usize,
                )
            },
            3,
        );
    }
    let list = std::fs::read_to_string(out.join("list.txt")).unwrap();
    assert_eq!(
        list,
        "rgb/scene0707_00/0.png depth/scene0707_00/0.png 50\nrgb/scene0707_00/10.png depth/scene0707_00/10.png 50\n"
    );
    // A rerun skips both.
    let err = adapt(
        &[
            "scannet",
            "--root",
            s(&root),
            "--out",
            s(&out),
            "--size",
            "64x48",
            "--quiet",
        ],
        0,
    );
    assert!(err.contains("0 written, 2 skipped"), "{err}");
    assert_eq!(manifest(&out).len(), 2);
}

#[test]
fn a_corrupt_frame_is_reported_and_the_rest_goes_on() {
    let t = tmp();
    let (root, out) = (t.path().join("scans"), t.path().join("out"));
    let dir = scannet_scene(&root, "scene0001_00", &["0", "1", "2"]);
    let bad = dir.join("depth/1.png");
    std::fs::write(&bad, b"not a png at all").unwrap();
    let args = [
        "scannet",
        "--root",
        s(&root),
        "--out",
        s(&out),
        "--size",
        "64x48",
        "--quiet",
    ];
    let err = adapt(&args, 1);
    assert!(err.contains("2 written") && err.contains("1 failed"), "{err}");
    assert!(err.contains("scene0001_00/1") && err.contains(s(&bad)), "{err}");
    let m = manifest(&out);
    assert_eq!(m.len(), 2);
    assert!(!m.contains_key("scene0001_00/1"));
    // Fixed and rerun: the manifest is completed, the others skipped.
    save_png16(&bad, W, H, mm_with_hole);
    let err = adapt(&args, 0);
    assert!(err.contains("1 written, 2 skipped"), "{err}");
    assert_eq!(manifest(&out).len(), 3);
    assert_k(&manifest(&out)["scene0001_00/0"], [50.0, 50.0, 31.75, 23.75]);
}

#[test]
fn unknown_or_empty_layouts_are_fatal() {
    let t = tmp();
    let empty = t.path().join("empty");
    mkdir(&empty.join("something"));
    std::fs::write(empty.join("readme.txt"), "hi").unwrap();
    let out = t.path().join("out");
    for ds in ["scannet", "sunrgbd", "diode", "eth3d", "nyu", "kitti"] {
        let err = adapt(&[ds, "--root", s(&empty), "--out", s(&out)], 2);
        assert!(err.contains(s(&empty)), "{ds}: {err}");
        assert!(err.contains("expected") || err.contains("--list"), "{ds}: {err}");
    }
    let err = adapt(
        &["nyu", "--root", s(&t.path().join("missing")), "--out", s(&out)],
        2,
    );
    assert!(err.contains("not a directory"), "{err}");
    assert!(!out.join("manifest.csv").exists());
}

// ---------------------------------------------------------------- SUN RGB-D

fn rotate(d: u16) -> u16 {
    // The inverse of the toolbox's (raw >> 3) | (raw << 13).
    d.rotate_left(3)
}

#[test]
fn sunrgbd_toolbox_layout_is_bit_rotated_and_capped_at_8m() {
    let t = tmp();
    let (root, out) = (t.path().join("SUNRGBD"), t.path().join("out"));
    let scene = root.join("kv1/NYUdata/NYU0001");
    save_rgb(&scene.join("image/NYU0001.jpg"), &rgb_image(W, H));
    // Block 5: no measurement; block 6: 9 m, beyond the toolbox's 8 m cap.
    let stored = |b: usize| match b {
        5 => 0,
        6 => rotate(9000),
        _ => rotate(depth_mm(b)),
    };
    save_png16(&scene.join("depth/NYU0001.png"), W, H, stored);
    mkdir(&scene.join("depth_bfx"));
    std::fs::write(scene.join("intrinsics.txt"), "100 0 64.5\n0 101 48.5\n0 0 1\n").unwrap();
    adapt(
        &[
            "sunrgbd",
            "--root",
            s(&root),
            "--out",
            s(&out),
            "--size",
            "64x48",
            "--quiet",
        ],
        0,
    );
    let want = |b: usize| match b {
        5 => 0,
        6 => 8000,
        _ => depth_mm(b),
    };
    check_frame(&out, "kv1/NYUdata/NYU0001", want, centres, 3);
    let m = manifest(&out);
    // 1-based (MATLAB) principal point to 0-based, then halved.
    assert_k(&m["kv1/NYUdata/NYU0001"], [50.0, 50.5, 31.75, 23.75]);
    assert_eq!(m["kv1/NYUdata/NYU0001"]["source"], "sunrgbd");
}

/// The flat 5050-image test set, each layout read as the code base that evaluates
/// on it reads it: ZoeDepth's rgb/rgb + gt/gt as millimetres with > 8 m invalid
/// (`sun_rgbd_loader.py`), ankurhanda's rgb/img-N + depth/N as 1/10 mm (its README,
/// Depth-Anything's loader).
#[test]
fn sunrgbd_flat_test_layouts_follow_their_code_bases() {
    let t = tmp();
    let (root, out) = (t.path().join("sun_test"), t.path().join("out"));
    let zoe_raw = |b: usize| if b == 15 { 9000 } else { mm_with_hole(b) };
    let zoe_mm = |b: usize| if b == 15 { 0 } else { mm_with_hole(b) };
    save_rgb(&root.join("rgb/rgb/0001.jpg"), &rgb_image(W, H));
    save_png16(&root.join("gt/gt/0001.png"), W, H, zoe_raw);
    let err = adapt(
        &[
            "sunrgbd",
            "--root",
            s(&root),
            "--out",
            s(&out),
            "--size",
            "64x48",
            "--quiet",
        ],
        0,
    );
    assert!(err.contains("approximation"), "{err}");
    check_frame(&out, "0001", zoe_mm, centres, 3);
    assert_k(
        &manifest(&out)["0001"],
        [518.8579 / 2.0, 518.8579 / 2.0, 32.0, 24.0],
    );
    // ankurhanda/sunrgbd-meta-data: img-000001.jpg pairs with depth/1.png.
    let (root10k, out10k) = (t.path().join("sunrgbd_meta"), t.path().join("out10k"));
    save_rgb(&root10k.join("rgb/img-000001.jpg"), &rgb_image(W, H));
    save_png16(&root10k.join("depth/1.png"), W, H, |b| mm_with_hole(b) * 10);
    adapt(
        &[
            "sunrgbd",
            "--root",
            s(&root10k),
            "--out",
            s(&out10k),
            "--size",
            "64x48",
            "--quiet",
        ],
        0,
    );
    check_frame(&out10k, "img-000001", mm_with_hole, centres, 3);
    // --intrinsics replaces the approximation; the forced encoding is used.
    let out2 = t.path().join("out2");
    adapt(
        &[
            "sunrgbd",
            "--root",
            s(&root),
            "--out",
            s(&out2),
            "--size",
            "64x48",
            "--quiet",
            "--intrinsics",
            "120,122,60,44",
            "--sunrgbd-encoding",
            "rotated",
        ],
        0,
    );
    assert_k(&manifest(&out2)["0001"], [60.0, 61.0, 30.0, 22.0]);
    let d = read_depth_png(&out2.join("depth/0001.png"));
    let raw: u16 = zoe_raw(0);
    let metres = (((raw >> 3) | raw.wrapping_shl(13)) as f32 / 1000.0).min(8.0);
    assert_eq!(d.get_pixel(8, 6)[0], (metres * 1000.0).round() as u16);
}

// ---------------------------------------------------------------- DIODE

fn diode_scan(root: &Path, kind: &str, scene: &str, scan: &str, mask_dtype: &str) -> String {
    let dir = root.join(format!("val/{kind}/{scene}/{scan}"));
    let name = format!("{}_{}_{kind}_000_010", &scene[6..], &scan[5..]);
    save_rgb(&dir.join(format!("{name}.png")), &rgb_image(W, H));
    // Block 5 has depth 0 with mask 1; block 6 a depth the mask rejects.
    let depth = f32_grid(W, H, |b| if b == 5 { 0.0 } else { depth_mm(b) as f32 / 1000.0 });
    save_npy(
        &dir.join(format!("{name}_depth.npy")),
        "<f4",
        &[H as usize, W as usize, 1],
        &depth,
    );
    let valid = |b: usize| b != 6;
    let mask: Vec<u8> = match mask_dtype {
        "<f4" => f32_grid(W, H, |b| if valid(b) { 1.0 } else { 0.0 }),
        _ => f32_grid(W, H, |b| if valid(b) { 1.0 } else { 0.0 })
            .chunks(4)
            .map(|c| (c != [0, 0, 0, 0]) as u8)
            .collect(),
    };
    save_npy(
        &dir.join(format!("{name}_depth_mask.npy")),
        mask_dtype,
        &[H as usize, W as usize],
        &mask,
    );
    format!("{scene}/{scan}/{name}")
}

#[test]
fn diode_masks_invalid_depth_and_leaves_outdoor_out() {
    let t = tmp();
    let (root, out) = (t.path().join("diode"), t.path().join("out"));
    let a = diode_scan(&root, "indoors", "scene_00019", "scan_00183", "<f4");
    let b = diode_scan(&root, "indoors", "scene_00020", "scan_00185", "|b1");
    let c = diode_scan(&root, "outdoor", "scene_00022", "scan_00193", "|u1");
    let err = adapt(
        &[
            "diode",
            "--root",
            s(&root),
            "--out",
            s(&out),
            "--size",
            "64x48",
            "--quiet",
        ],
        0,
    );
    assert!(err.contains("1 outdoor"), "{err}");
    let want = |b: usize| if b == 5 || b == 6 { 0 } else { depth_mm(b) };
    let m = manifest(&out);
    assert_eq!(m.len(), 2);
    for id in [&a, &b] {
        check_frame(&out, id, want, centres, 0);
        // 886.81, 927.06, 512, 384 at 1024x768 -> 128x96 -> 64x48.
        assert_k(&m[id.as_str()], [886.81 / 16.0, 927.06 / 16.0, 32.0, 24.0]);
    }
    let out2 = t.path().join("out2");
    adapt(
        &[
            "diode",
            "--root",
            s(&root.join("val")),
            "--out",
            s(&out2),
            "--size",
            "64x48",
            "--quiet",
            "--diode-outdoor",
        ],
        0,
    );
    assert_eq!(manifest(&out2).len(), 3);
    check_frame(&out2, &c, want, centres, 0);
    // --diode-scenes outdoor: the outdoor scan alone; all: the three.
    for (scenes, n) in [("outdoor", 1), ("all", 3)] {
        let out3 = t.path().join(format!("out-{scenes}"));
        adapt(
            &[
                "diode",
                "--root",
                s(&root.join("val")),
                "--out",
                s(&out3),
                "--size",
                "64x48",
                "--quiet",
                "--diode-scenes",
                scenes,
            ],
            0,
        );
        assert_eq!(manifest(&out3).len(), n, "{scenes}");
    }
}

// ---------------------------------------------------------------- ETH3D

#[test]
fn eth3d_reads_raw_float_depth_of_the_image_size() {
    let t = tmp();
    let (root, out) = (t.path().join("eth3d"), t.path().join("out"));
    let scene = root.join("courtyard");
    let calib = scene.join("dslr_calibration_undistorted");
    mkdir(&calib);
    std::fs::write(
        calib.join("cameras.txt"),
        "# Camera list with one line of data per camera:\n#   CAMERA_ID, MODEL, WIDTH, HEIGHT, PARAMS[]\n# Number of cameras: 1\n0 PINHOLE 128 96 100 101 64.5 48.5\n",
    )
    .unwrap();
    std::fs::write(
        calib.join("images.txt"),
        "# Image list with two lines of data per image:\n#   IMAGE_ID, QW, QX, QY, QZ, TX, TY, TZ, CAMERA_ID, NAME\n#   POINTS2D[] as (X, Y, POINT3D_ID)\n\
         1 0.9 0.1 0.1 0.1 1.0 2.0 3.0 0 dslr_images_undistorted/DSC_0286.JPG\n10.5 20.5 -1 11.5 21.5 7 1.5 2.5 -1 3.5 4.5 -1\n\
         2 0.9 0.1 0.1 0.1 1.0 2.0 3.0 0 dslr_images_undistorted/DSC_0287.JPG\n\n\
         3 0.9 0.1 0.1 0.1 1.0 2.0 3.0 0 dslr_images_undistorted/DSC_0288.JPG\n\
         4 0.9 0.1 0.1 0.1 1.0 2.0 3.0 0 dslr_images_undistorted/DSC_0289.JPG\n",
    )
    .unwrap();
    for n in ["DSC_0286", "DSC_0287", "DSC_0288", "DSC_0289"] {
        save_rgb(
            &scene.join(format!("images/dslr_images_undistorted/{n}.JPG")),
            &rgb_image(W, H),
        );
    }
    let gt = scene.join("ground_truth_depth/dslr_images");
    mkdir(&gt);
    // Block 5: inf, 6: 0, 7: NaN -> all invalid.
    let depth = f32_grid(W, H, |b| match b {
        5 => f32::INFINITY,
        6 => 0.0,
        7 => f32::NAN,
        _ => depth_mm(b) as f32 / 1000.0,
    });
    for n in ["DSC_0286", "DSC_0288", "DSC_0289"] {
        std::fs::write(gt.join(format!("{n}.JPG")), &depth).unwrap();
    }
    // The second is truncated: a failure naming the file.
    std::fs::write(gt.join("DSC_0287.JPG"), &depth[..depth.len() - 8]).unwrap();
    let err = adapt(
        &[
            "eth3d",
            "--root",
            s(&root),
            "--out",
            s(&out),
            "--size",
            "64x48",
            "--quiet",
        ],
        1,
    );
    assert!(
        err.contains("courtyard/DSC_0287") && err.contains("DSC_0287.JPG") && err.contains("bytes"),
        "{err}"
    );
    let want = |b: usize| if (5..=7).contains(&b) { 0 } else { depth_mm(b) };
    assert!(err.contains("3 written") && err.contains("1 failed"), "{err}");
    for id in ["courtyard/DSC_0286", "courtyard/DSC_0288", "courtyard/DSC_0289"] {
        check_frame(&out, id, want, centres, 3);
    }
    let m = manifest(&out);
    assert_eq!(m.len(), 3);
    // COLMAP pixel-corner principal point -> pixel centres, halved.
    assert_k(&m["courtyard/DSC_0286"], [50.0, 50.5, 32.0, 24.0]);
    assert_eq!(m["courtyard/DSC_0286"]["source"], "eth3d");
}

// ---------------------------------------------------------------- NYU

#[test]
fn nyu_bts_layout_with_and_without_a_split_file() {
    let t = tmp();
    let (root, out) = (t.path().join("nyu"), t.path().join("out"));
    for (scene, n) in [("bathroom", "00045"), ("kitchen_0028b", "00111")] {
        save_rgb(&root.join(format!("{scene}/rgb_{n}.jpg")), &rgb_image(W, H));
        save_png16(
            &root.join(format!("{scene}/sync_depth_{n}.png")),
            W,
            H,
            mm_with_hole,
        );
    }
    let list = t.path().join("split.txt");
    std::fs::write(
        &list,
        "/bathroom/rgb_00045.jpg /bathroom/sync_depth_00045.png 518.8579\n",
    )
    .unwrap();
    adapt(
        &[
            "nyu",
            "--root",
            s(&root),
            "--list",
            s(&list),
            "--out",
            s(&out),
            "--size",
            "64x48",
            "--quiet",
        ],
        0,
    );
    let m = manifest(&out);
    assert_eq!(m.len(), 1);
    check_frame(&out, "bathroom/rgb_00045", mm_with_hole, centres, 3);
    // 518.8579, 519.4696, 325.5824, 253.7362 at 640x480 -> 128x96 -> 64x48.
    assert_k(
        &m["bathroom/rgb_00045"],
        [518.8579 / 10.0, 519.4696 / 10.0, 325.5824 / 10.0, 253.7362 / 10.0],
    );
    let out2 = t.path().join("out2");
    adapt(
        &[
            "nyu",
            "--root",
            s(&root),
            "--out",
            s(&out2),
            "--size",
            "64x48",
            "--quiet",
        ],
        0,
    );
    assert_eq!(manifest(&out2).len(), 2);
    check_frame(&out2, "kitchen_0028b/rgb_00111", mm_with_hole, centres, 3);
}

// ---------------------------------------------------------------- KITTI

#[test]
fn kitti_eigen_split_keeps_1_256_m_and_reports_none() {
    let t = tmp();
    let (root, gt, out) = (t.path().join("raw"), t.path().join("gt"), t.path().join("out"));
    // Depth in metres: 5 m steps up to 80 m (past what mm in uint16 holds); block 5 invalid.
    let stored = |b: usize| if b == 5 { 0 } else { (5 * (b as u16 + 1)) * 256 };
    let frames = [
        ("2011_09_26", "2011_09_26_drive_0002_sync", "0000000069"),
        ("2011_09_28", "2011_09_28_drive_0001_sync", "0000000010"),
    ];
    let mut list = String::new();
    for (date, drive, f) in frames {
        save_rgb(
            &root.join(format!("{date}/{drive}/image_02/data/{f}.png")),
            &rgb_image(W, H),
        );
        save_png16(
            &gt.join(format!("val/{drive}/proj_depth/groundtruth/image_02/{f}.png")),
            W,
            H,
            stored,
        );
        list += &format!(
            "{date}/{drive}/image_02/data/{f}.png {drive}/proj_depth/groundtruth/image_02/{f}.png 721.5377\n"
        );
    }
    list += "2011_09_26/2011_09_26_drive_0002_sync/image_02/data/0000000075.png None 721.5377\n";
    std::fs::write(
        root.join("2011_09_28/calib_cam_to_cam.txt"),
        "calib_time: 09-Jan-2012 13:57:47\nS_rect_02: 1.280000e+02 9.600000e+01\nP_rect_02: 7.000000e+02 0.000000e+00 6.000000e+01 4.500000e+01 0.000000e+00 7.100000e+02 5.000000e+01 0.000000e+00 0.000000e+00 0.000000e+00 1.000000e+00 0.000000e+00\n",
    )
    .unwrap();
    let list_path = t.path().join("eigen_test_files_with_gt.txt");
    std::fs::write(&list_path, list).unwrap();
    let base = [
        "kitti",
        "--root",
        s(&root),
        "--depth-root",
        s(&gt),
        "--list",
        s(&list_path),
        "--quiet",
    ];
    let err = adapt(&[&base[..], &["--out", s(&out), "--size", "64x48"]].concat(), 0);
    assert!(err.contains("1 list lines have no ground truth"), "{err}");
    let m = manifest(&out);
    assert_eq!(m.len(), 2);
    let a = "2011_09_26_drive_0002_sync/image_02/0000000069";
    let b = "2011_09_28_drive_0001_sync/image_02/0000000010";
    check_frame(&out, a, stored, centres, 0);
    assert_eq!(
        (
            m[a]["depth_scale"].as_str(),
            m[a]["max_depth"].as_str(),
            m[a]["source"].as_str()
        ),
        ("256", "80", "kitti")
    );
    // No calibration: the list's focal, centre of the image.
    assert_k(&m[a], [721.5377 / 2.0, 721.5377 / 2.0, 32.0, 24.0]);
    // P_rect_02.
    assert_k(&m[b], [350.0, 355.0, 30.0, 25.0]);
    // Without --size: the native size.
    let out2 = t.path().join("out2");
    adapt(&[&base[..], &["--out", s(&out2)]].concat(), 0);
    let d = read_depth_png(&out2.join(format!("depth/{a}.png")));
    assert_eq!(d.dimensions(), (W, H));
    assert_eq!(d.get_pixel(100, 90)[0], stored(15));
    assert_k(&manifest(&out2)[a], [721.5377, 721.5377, 64.0, 48.0]);
}

#[test]
fn shards_split_the_work_and_the_manifest_covers_every_shard() {
    let t = tmp();
    let (root, out) = (t.path().join("scans"), t.path().join("out"));
    scannet_scene(&root, "scene0002_00", &["0", "1", "2", "3"]);
    let base = [
        "scannet",
        "--root",
        s(&root),
        "--out",
        s(&out),
        "--size",
        "64x48",
        "--quiet",
        "-j",
        "2",
    ];
    let err = adapt(&[&base[..], &["--shard", "0/2"]].concat(), 0);
    assert!(err.contains("2 written"), "{err}");
    assert_eq!(manifest(&out).len(), 2);
    adapt(&[&base[..], &["--shard", "1/2"]].concat(), 0);
    assert_eq!(manifest(&out).len(), 4);
}
