//! End-to-end tests of `p3d-tools pointcloud` and `p3d-tools viz` on tiny
//! synthetic inputs whose outputs can be computed by hand.
mod common;
use common::*;
use image::{Rgb, RgbImage};
use p3d_tools::io::{write_depth, write_rgb, DepthScale};
use p3d_tools::DepthMap;
use std::path::{Path, PathBuf};

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// Runs and asserts the exit status, printing both streams on failure.
fn run_ok(args: &[&str], code: i32) -> std::process::Output {
    let o = run(args);
    assert_eq!(
        o.status.code(),
        Some(code),
        "p3d-tools {args:?}\nstdout:\n{}\nstderr:\n{}",
        stdout(&o),
        stderr(&o)
    );
    o
}

/// 4x3 depth in millimetres (PNG / 1000): row-major, two holes.
/// ```text
///  1000 2000    0 4000
///  1500    0 2500 3000
///   500 1000 2000 8000
/// ```
const DEPTH_MM: [f32; 12] = [1.0, 2.0, 0.0, 4.0, 1.5, 0.0, 2.5, 3.0, 0.5, 1.0, 2.0, 8.0];

fn rgb_4x3() -> RgbImage {
    RgbImage::from_fn(4, 3, |x, y| Rgb([10 * x as u8, 100 + y as u8, (x + 4 * y) as u8]))
}

/// Writes the 4x3 frame into `dir`: rgb.png, depth.png (mm).
fn frame(dir: &Path) -> (PathBuf, PathBuf) {
    let (rgb, depth) = (dir.join("rgb.png"), dir.join("depth.png"));
    write_rgb(&rgb, &rgb_4x3()).unwrap();
    let map = DepthMap::new(4, 3, DEPTH_MM.to_vec()).unwrap();
    write_depth(&depth, &map, DepthScale::png(1000.0)).unwrap();
    (rgb, depth)
}

struct Ply {
    header: Vec<String>,
    points: Vec<([f32; 3], [u8; 3])>,
}

fn read_ply(path: &Path) -> Ply {
    let bytes = std::fs::read(path).unwrap();
    let marker = b"end_header\n";
    let end = bytes
        .windows(marker.len())
        .position(|w| w == marker)
        .expect("a PLY header")
        + marker.len();
    let header: Vec<String> = String::from_utf8(bytes[..end].to_vec())
        .unwrap()
        .lines()
        .map(str::to_string)
        .collect();
    let body = &bytes[end..];
    assert_eq!(body.len() % 15, 0, "15 bytes per vertex");
    let f = |b: &[u8]| f32::from_le_bytes(b.try_into().unwrap());
    let points = body
        .chunks(15)
        .map(|c| ([f(&c[0..4]), f(&c[4..8]), f(&c[8..12])], [c[12], c[13], c[14]]))
        .collect();
    Ply { header, points }
}

/// Files in `dir` (not recursive) whose name starts with `prefix`.
fn names(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    v.sort();
    v
}

const K: &str = "2,4,1.5,1"; // fx, fy, cx, cy

#[test]
fn pointcloud_header_coordinates_and_colours() {
    let dir = tempfile::tempdir().unwrap();
    let (rgb, depth) = frame(dir.path());
    let out = dir.path().join("cloud.ply");
    run_ok(
        &[
            "pointcloud",
            "--rgb",
            s(&rgb),
            "--depth",
            s(&depth),
            "--intrinsics",
            K,
            "--out",
            s(&out),
        ],
        0,
    );
    let ply = read_ply(&out);
    assert_eq!(ply.header[0], "ply");
    assert_eq!(ply.header[1], "format binary_little_endian 1.0");
    let props: Vec<&str> = ply
        .header
        .iter()
        .filter(|l| l.starts_with("property"))
        .map(String::as_str)
        .collect();
    assert_eq!(
        props,
        [
            "property float x",
            "property float y",
            "property float z",
            "property uchar red",
            "property uchar green",
            "property uchar blue"
        ]
    );
    // 12 pixels, 2 holes.
    assert!(
        ply.header.contains(&"element vertex 10".to_string()),
        "{:?}",
        ply.header
    );
    assert_eq!(ply.points.len(), 10);
    // Row-major, holes skipped: (u,v) = (0,0), (1,0), (3,0), (0,1), (2,1), ...
    // X = (u - 1.5) z / 2, Y = (v - 1) z / 4.
    assert_eq!(ply.points[0], ([-0.75, -0.25, 1.0], [0, 100, 0]));
    assert_eq!(ply.points[1], ([-0.5, -0.5, 2.0], [10, 100, 1]));
    assert_eq!(ply.points[2], ([3.0, -1.0, 4.0], [30, 100, 3]));
    assert_eq!(ply.points[3], ([-1.125, 0.0, 1.5], [0, 101, 4]));
    assert_eq!(ply.points[4], ([0.625, 0.0, 2.5], [20, 101, 6]));
    // (3,2) z = 8: X = 1.5 * 8 / 2 = 6, Y = 1 * 8 / 4 = 2.
    assert_eq!(*ply.points.last().unwrap(), ([6.0, 2.0, 8.0], [30, 102, 11]));
}

#[test]
fn pointcloud_max_depth_and_stride() {
    let dir = tempfile::tempdir().unwrap();
    let (rgb, depth) = frame(dir.path());
    let out = dir.path().join("capped.ply");
    let base = [
        "pointcloud",
        "--rgb",
        s(&rgb),
        "--depth",
        s(&depth),
        "--intrinsics",
        K,
    ];
    run_ok(&[&base[..], &["--out", s(&out), "--max-depth", "3"]].concat(), 0);
    // > 3 m: 4000 and 8000 mm go; 3000 stays (<= the cap).
    let p = read_ply(&out);
    assert_eq!(p.points.len(), 8);
    assert!(p.points.iter().all(|(xyz, _)| xyz[2] <= 3.0));
    // Stride 2: rows 0, 2 and columns 0, 2 -> (0,0)=1, (2,0)=hole, (0,2)=0.5, (2,2)=2.
    run_ok(&[&base[..], &["--out", s(&out), "--stride", "2"]].concat(), 0);
    let p = read_ply(&out);
    let z: Vec<f32> = p.points.iter().map(|(xyz, _)| xyz[2]).collect();
    assert_eq!(z, [1.0, 0.5, 2.0]);
    assert_eq!(p.points[2].1, [20, 102, 10]);
}

#[test]
fn pointcloud_float_depth_in_metres() {
    let dir = tempfile::tempdir().unwrap();
    let (rgb, _) = frame(dir.path());
    let npy = dir.path().join("depth.npy");
    let mut v = DEPTH_MM.to_vec();
    v[0] = f32::NAN; // non-finite: skipped
    write_depth(&npy, &DepthMap::new(4, 3, v).unwrap(), DepthScale::png(1000.0)).unwrap();
    let out = dir.path().join("f.ply");
    run_ok(
        &[
            "pointcloud",
            "--rgb",
            s(&rgb),
            "--depth",
            s(&npy),
            "--intrinsics",
            K,
            "--out",
            s(&out),
        ],
        0,
    );
    let p = read_ply(&out);
    assert_eq!(p.points.len(), 9);
    assert_eq!(p.points[0], ([-0.5, -0.5, 2.0], [10, 100, 1]));
}

#[test]
fn pointcloud_from_manifest_one_id_and_all() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("set");
    std::fs::create_dir_all(data.join("a")).unwrap();
    std::fs::create_dir_all(data.join("b")).unwrap();
    frame(&data.join("a"));
    // Frame b: the same depth stored at 256 per metre (KITTI-style PNG).
    write_rgb(&data.join("b/rgb.png"), &rgb_4x3()).unwrap();
    let map = DepthMap::new(4, 3, DEPTH_MM.to_vec()).unwrap();
    write_depth(&data.join("b/depth.png"), &map, DepthScale::png(256.0)).unwrap();
    let manifest = data.join("manifest.csv");
    std::fs::write(
        &manifest,
        "id,rgb,depth,fx,fy,cx,cy,depth_scale,max_depth,source\n\
         a/0,a/rgb.png,a/depth.png,2,4,1.5,1,1000,10,test\n\
         b/0,b/rgb.png,b/depth.png,2,4,1.5,1,256,3,test\n",
    )
    .unwrap();
    let one = dir.path().join("one.ply");
    run_ok(
        &[
            "pointcloud",
            "--manifest",
            s(&manifest),
            "--id",
            "a/0",
            "--out",
            s(&one),
        ],
        0,
    );
    let p = read_ply(&one);
    assert_eq!(p.points.len(), 10);
    assert_eq!(p.points[0], ([-0.75, -0.25, 1.0], [0, 100, 0]));

    let all = dir.path().join("clouds");
    run_ok(
        &[
            "pointcloud",
            "--manifest",
            s(&manifest),
            "--out",
            s(&all),
            "--quiet",
        ],
        0,
    );
    assert_eq!(read_ply(&all.join("a/0.ply")).points.len(), 10);
    // b: scale 256 from the manifest, its max_depth 3 m applies.
    let b = read_ply(&all.join("b/0.ply"));
    assert_eq!(b.points.len(), 8);
    assert_eq!(b.points[0].0, [-0.75, -0.25, 1.0]);
    // A rerun skips what is there.
    let o = run_ok(
        &[
            "pointcloud",
            "--manifest",
            s(&manifest),
            "--out",
            s(&all),
            "--quiet",
        ],
        0,
    );
    assert!(stderr(&o).contains("0 written, 2 skipped"), "{}", stderr(&o));
    // An unknown id is an error naming the manifest.
    let o = run_ok(
        &[
            "pointcloud",
            "--manifest",
            s(&manifest),
            "--id",
            "zz",
            "--out",
            s(&one),
        ],
        2,
    );
    assert!(
        stderr(&o).contains("manifest.csv") && stderr(&o).contains("zz"),
        "{}",
        stderr(&o)
    );
}

#[test]
fn pointcloud_bad_inputs_fail_cleanly() {
    let dir = tempfile::tempdir().unwrap();
    let (_, depth) = frame(dir.path());
    let small = dir.path().join("small.png");
    write_rgb(&small, &RgbImage::new(3, 3)).unwrap();
    let out_dir = dir.path().join("out");
    std::fs::create_dir(&out_dir).unwrap();
    let out = out_dir.join("x.ply");
    let o = run_ok(
        &[
            "pointcloud",
            "--rgb",
            s(&small),
            "--depth",
            s(&depth),
            "--intrinsics",
            K,
            "--out",
            s(&out),
        ],
        2,
    );
    assert!(
        stderr(&o).contains("small.png") && stderr(&o).contains("3x3"),
        "{}",
        stderr(&o)
    );
    assert!(
        names(&out_dir).is_empty(),
        "no output, no temporary: {:?}",
        names(&out_dir)
    );
    let missing = dir.path().join("nope.png");
    let o = run_ok(
        &[
            "pointcloud",
            "--rgb",
            s(&small),
            "--depth",
            s(&missing),
            "--intrinsics",
            K,
            "--out",
            s(&out),
        ],
        2,
    );
    assert!(stderr(&o).contains("nope.png"), "{}", stderr(&o));
    assert!(names(&out_dir).is_empty());
    let o = run_ok(
        &[
            "pointcloud",
            "--rgb",
            s(&small),
            "--depth",
            s(&depth),
            "--intrinsics",
            "1,2,3",
            "--out",
            s(&out),
        ],
        2,
    );
    assert!(stderr(&o).contains("fx,fy,cx,cy"), "{}", stderr(&o));
}

// ---------------------------------------------------------------- viz

fn read_png(path: &Path) -> RgbImage {
    image::open(path).unwrap().into_rgb8()
}

fn png_text(path: &Path, key: &str) -> Option<String> {
    let dec = png::Decoder::new(std::io::BufReader::new(std::fs::File::open(path).unwrap()));
    let reader = dec.read_info().unwrap();
    reader
        .info()
        .uncompressed_latin1_text
        .iter()
        .find(|t| t.keyword == key)
        .map(|t| t.text.clone())
}

fn colour(g: colorous::Gradient, t: f64) -> Rgb<u8> {
    Rgb(g.eval_continuous(t).into_array())
}

fn npy(path: &Path, w: usize, h: usize, v: Vec<f32>) {
    write_depth(path, &DepthMap::new(w, h, v).unwrap(), DepthScale::png(1.0)).unwrap();
}

#[test]
fn viz_depth_constant_map_and_invalid_pixels() {
    let dir = tempfile::tempdir().unwrap();
    let input = dir.path().join("c.npy");
    let mut v = vec![2.5f32; 6 * 4];
    v[5] = 0.0;
    v[7] = f32::NAN;
    v[9] = f32::INFINITY;
    npy(&input, 6, 4, v);
    let out = dir.path().join("c.png");
    let o = run_ok(&["viz", "depth", s(&input), s(&out)], 0);
    assert!(stdout(&o).contains("0..10"), "{}", stdout(&o));
    let img = read_png(&out);
    assert_eq!(img.dimensions(), (6, 4));
    let expect = colour(colorous::TURBO, 0.25); // 2.5 m in 0..10 m
    for (i, px) in img.pixels().enumerate() {
        let want = if [5, 7, 9].contains(&i) {
            Rgb([0x80, 0x80, 0x80])
        } else {
            expect
        };
        assert_eq!(*px, want, "pixel {i}");
    }
    assert_eq!(png_text(&out, "p3d-range").as_deref(), Some("0,10"));
    assert_eq!(png_text(&out, "p3d-cmap").as_deref(), Some("turbo"));
    // Another map, range and invalid colour.
    run_ok(
        &[
            "viz",
            "depth",
            s(&input),
            s(&out),
            "--cmap",
            "viridis",
            "--range",
            "2,3",
            "--invalid-color",
            "#ff0000",
        ],
        0,
    );
    let img = read_png(&out);
    assert_eq!(*img.get_pixel(0, 0), colour(colorous::VIRIDIS, 0.5));
    assert_eq!(*img.get_pixel(5, 0), Rgb([255, 0, 0]));
    // A 16-bit PNG in millimetres reads through --depth-scale.
    let png_in = dir.path().join("mm.png");
    write_depth(
        &png_in,
        &DepthMap::new(2, 1, vec![5.0, 0.0]).unwrap(),
        DepthScale::png(1000.0),
    )
    .unwrap();
    let out2 = dir.path().join("mm_vis.png");
    run_ok(&["viz", "depth", s(&png_in), s(&out2), "--cmap", "magma"], 0);
    let img = read_png(&out2);
    assert_eq!(*img.get_pixel(0, 0), colour(colorous::MAGMA, 0.5));
    assert_eq!(*img.get_pixel(1, 0), Rgb([0x80, 0x80, 0x80]));
}

#[test]
fn viz_depth_per_image_versus_fixed_range() {
    let dir = tempfile::tempdir().unwrap();
    let input = dir.path().join("ramp.npy");
    // 1..=100 m, one row: the 2nd..98th percentiles are 2.98 and 98.02.
    npy(&input, 100, 1, (1..=100).map(|v| v as f32).collect());
    let fixed = dir.path().join("fixed.png");
    let per = dir.path().join("per.png");
    run_ok(&["viz", "depth", s(&input), s(&fixed), "--cmap", "plasma"], 0);
    run_ok(
        &[
            "viz",
            "depth",
            s(&input),
            s(&per),
            "--cmap",
            "plasma",
            "--per-image",
        ],
        0,
    );
    let (f, p) = (read_png(&fixed), read_png(&per));
    // Fixed 0..10: 10 m and above saturate.
    assert_eq!(*f.get_pixel(50, 0), colour(colorous::PLASMA, 1.0));
    assert_eq!(*f.get_pixel(0, 0), colour(colorous::PLASMA, 0.1));
    // Per image: the ends clamp to the ends of the map, the middle is mid-way.
    assert_eq!(*p.get_pixel(0, 0), colour(colorous::PLASMA, 0.0));
    assert_eq!(*p.get_pixel(99, 0), colour(colorous::PLASMA, 1.0));
    let t = (51.0f64 - 2.98) / (98.02 - 2.98);
    let mid = p.get_pixel(50, 0).0;
    let want = colour(colorous::PLASMA, t).0;
    assert!(
        mid.iter()
            .zip(want)
            .all(|(a, b)| (*a as i32 - b as i32).abs() <= 1),
        "{mid:?} vs {want:?}"
    );
    let range = png_text(&per, "p3d-range").unwrap();
    let (lo, hi) = range.split_once(',').unwrap();
    assert!((lo.parse::<f32>().unwrap() - 2.98).abs() < 1e-4, "{range}");
    assert!((hi.parse::<f32>().unwrap() - 98.02).abs() < 1e-4, "{range}");
    // --range and --per-image exclude each other.
    run_ok(
        &[
            "viz",
            "depth",
            s(&input),
            s(&per),
            "--per-image",
            "--range",
            "0,5",
        ],
        2,
    );
}

#[test]
fn viz_colour_bar_widens_the_picture() {
    let dir = tempfile::tempdir().unwrap();
    let input = dir.path().join("d.npy");
    let (w, h) = (64usize, 200usize);
    npy(&input, w, h, (0..w * h).map(|i| (i % w) as f32 / 6.4).collect());
    let (plain, bar) = (dir.path().join("plain.png"), dir.path().join("bar.png"));
    run_ok(&["viz", "depth", s(&input), s(&plain)], 0);
    run_ok(&["viz", "depth", s(&input), s(&bar), "--colorbar"], 0);
    let (p, b) = (read_png(&plain), read_png(&bar));
    assert_eq!(b.height(), p.height());
    assert!(b.width() > p.width() + 10, "{} vs {}", b.width(), p.width());
    // The picture is unchanged on the left; the bar holds the ends of the map.
    for y in 0..h as u32 {
        for x in 0..w as u32 {
            assert_eq!(b.get_pixel(x, y), p.get_pixel(x, y));
        }
    }
    let strip: Vec<Rgb<u8>> = (w as u32..b.width()).map(|x| *b.get_pixel(x, 0)).collect();
    assert!(
        strip.contains(&colour(colorous::TURBO, 1.0)),
        "top of the bar = max"
    );
    let bottom: Vec<Rgb<u8>> = (w as u32..b.width())
        .map(|x| *b.get_pixel(x, h as u32 - 1))
        .collect();
    assert!(
        bottom.contains(&colour(colorous::TURBO, 0.0)),
        "bottom of the bar = min"
    );
    // Tick labels are ink (black) pixels to the right of the gradient.
    let ink = (w as u32..b.width())
        .flat_map(|x| (0..h as u32).map(move |y| (x, y)))
        .filter(|&(x, y)| *b.get_pixel(x, y) == Rgb([0, 0, 0]))
        .count();
    assert!(ink > 50, "ticks and labels drawn: {ink} ink pixels");
}

#[test]
fn viz_depth_mirrors_a_tree_and_reports_bad_files() {
    let dir = tempfile::tempdir().unwrap();
    let input = dir.path().join("in");
    std::fs::create_dir_all(input.join("scene")).unwrap();
    npy(&input.join("scene/a.npy"), 3, 2, vec![1.0; 6]);
    write_depth(
        &input.join("b.png"),
        &DepthMap::new(3, 2, vec![1.0; 6]).unwrap(),
        DepthScale::png(1000.0),
    )
    .unwrap();
    std::fs::write(input.join("broken.npy"), b"not a numpy file").unwrap();
    let out = dir.path().join("out");
    let o = run_ok(&["viz", "depth", s(&input), s(&out), "--quiet"], 1);
    let err = stderr(&o);
    assert!(
        err.contains("2 written") && err.contains("1 failed") && err.contains("broken.npy"),
        "{err}"
    );
    assert_eq!(read_png(&out.join("scene/a.png")).dimensions(), (3, 2));
    assert_eq!(read_png(&out.join("b.png")).dimensions(), (3, 2));
    assert_eq!(
        names(&out),
        ["b.png", "scene"],
        "no output for the broken file, no temporaries"
    );
    let o = run_ok(&["viz", "depth", s(&input), s(&out), "--quiet"], 1);
    assert!(stderr(&o).contains("0 written, 2 skipped"), "{}", stderr(&o));
    // A missing input names itself.
    let o = run_ok(&["viz", "depth", s(&dir.path().join("gone.npy")), s(&out)], 2);
    assert!(stderr(&o).contains("gone.npy"), "{}", stderr(&o));
}

#[test]
fn viz_error_map() {
    let dir = tempfile::tempdir().unwrap();
    let (gt, pred) = (dir.path().join("gt.npy"), dir.path().join("pred.npy"));
    // gt: 2, 2, 0 (no gt), 4; pred: 2 (exact), 2.5 (abs_rel 0.25), 7, 8 (abs_rel 1 -> saturates).
    npy(&gt, 4, 1, vec![2.0, 2.0, 0.0, 4.0]);
    npy(&pred, 4, 1, vec![2.0, 2.5, 7.0, 8.0]);
    let out = dir.path().join("err.png");
    run_ok(
        &[
            "viz",
            "error",
            "--gt",
            s(&gt),
            "--pred",
            s(&pred),
            "--out",
            s(&out),
        ],
        0,
    );
    let img = read_png(&out);
    assert_eq!(
        *img.get_pixel(0, 0),
        colour(colorous::MAGMA, 0.0),
        "pred = gt -> zero colour"
    );
    assert_eq!(
        *img.get_pixel(1, 0),
        colour(colorous::MAGMA, 0.5),
        "0.25 of max 0.5"
    );
    assert_eq!(*img.get_pixel(2, 0), Rgb([0x80, 0x80, 0x80]), "no ground truth");
    assert_eq!(*img.get_pixel(3, 0), colour(colorous::MAGMA, 1.0));
    assert_eq!(png_text(&out, "p3d-range").as_deref(), Some("0,0.5"));
    assert_eq!(png_text(&out, "p3d-unit").as_deref(), Some("abs_rel"));
    run_ok(
        &[
            "viz",
            "error",
            "--gt",
            s(&gt),
            "--pred",
            s(&pred),
            "--out",
            s(&out),
            "--max-error",
            "0.25",
        ],
        0,
    );
    assert_eq!(*read_png(&out).get_pixel(1, 0), colour(colorous::MAGMA, 1.0));
    // Size mismatch: an error naming both files, nothing written.
    let small = dir.path().join("small.npy");
    npy(&small, 3, 1, vec![1.0; 3]);
    let bad = dir.path().join("bad.png");
    let o = run_ok(
        &[
            "viz",
            "error",
            "--gt",
            s(&gt),
            "--pred",
            s(&small),
            "--out",
            s(&bad),
        ],
        2,
    );
    assert!(
        stderr(&o).contains("gt.npy") && stderr(&o).contains("small.npy"),
        "{}",
        stderr(&o)
    );
    assert!(!bad.exists());
    let before = names(dir.path());
    run_ok(
        &[
            "viz",
            "error",
            "--gt",
            s(&dir.path().join("none.npy")),
            "--pred",
            s(&pred),
            "--out",
            s(&bad),
        ],
        2,
    );
    assert_eq!(names(dir.path()), before, "no temporaries left behind");
}

#[test]
fn viz_strip_pairs_by_id_and_digits() {
    let dir = tempfile::tempdir().unwrap();
    let (rgb_dir, gt_dir, pred_dir) = (
        dir.path().join("rgb"),
        dir.path().join("gt"),
        dir.path().join("pred"),
    );
    let (w, h) = (5usize, 3usize);
    for n in [1, 2] {
        let rgb = RgbImage::from_pixel(w as u32, h as u32, Rgb([n * 40, 7, 9]));
        write_rgb(&rgb_dir.join(format!("rgb_0000{n}.png")), &rgb).unwrap();
        let gt = DepthMap::new(w, h, vec![2.0 * n as f32; w * h]).unwrap();
        write_depth(
            &gt_dir.join(format!("sync_depth_0000{n}.png")),
            &gt,
            DepthScale::png(1000.0),
        )
        .unwrap();
        npy(
            &pred_dir.join(format!("0000{n}.npy")),
            w,
            h,
            vec![2.0 * n as f32; w * h],
        );
    }
    let out = dir.path().join("strips");
    run_ok(
        &[
            "viz",
            "strip",
            "--rgb-dir",
            s(&rgb_dir),
            "--gt-dir",
            s(&gt_dir),
            "--pred-dir",
            s(&pred_dir),
            "--ids",
            "00001,rgb_00002",
            "--out",
            s(&out),
            "--range",
            "0,8",
            "--quiet",
        ],
        0,
    );
    let a = read_png(&out.join("00001.png"));
    assert_eq!(a.dimensions(), (4 * w as u32, h as u32));
    assert_eq!(*a.get_pixel(0, 0), Rgb([40, 7, 9]));
    let depth_colour = colour(colorous::TURBO, 0.25); // 2 m in 0..8
    assert_eq!(*a.get_pixel(w as u32, 0), depth_colour, "GT panel");
    assert_eq!(
        *a.get_pixel(2 * w as u32, 0),
        depth_colour,
        "prediction panel, same range"
    );
    assert_eq!(
        *a.get_pixel(3 * w as u32, 0),
        colour(colorous::MAGMA, 0.0),
        "zero error"
    );
    let b = read_png(&out.join("rgb_00002.png"));
    assert_eq!(*b.get_pixel(w as u32, 1), colour(colorous::TURBO, 0.5));
    // A list file (a split file's first column) works too, and reruns skip.
    let list = dir.path().join("ids.txt");
    std::fs::write(&list, "# test ids\nrgb_00001.jpg sync_depth_00001.png 518.8\n\n").unwrap();
    let o = run_ok(
        &[
            "viz",
            "strip",
            "--rgb-dir",
            s(&rgb_dir),
            "--gt-dir",
            s(&gt_dir),
            "--pred-dir",
            s(&pred_dir),
            "--list",
            s(&list),
            "--out",
            s(&out),
            "--quiet",
        ],
        0,
    );
    assert!(stderr(&o).contains("1 written"), "{}", stderr(&o));
    assert!(out.join("rgb_00001.png").exists());
}

#[test]
fn viz_strip_failures_name_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let (rgb_dir, gt_dir, pred_dir) = (
        dir.path().join("rgb"),
        dir.path().join("gt"),
        dir.path().join("pred"),
    );
    write_rgb(&rgb_dir.join("0001.png"), &RgbImage::new(4, 3)).unwrap();
    write_rgb(&rgb_dir.join("0002.png"), &RgbImage::new(4, 3)).unwrap();
    for n in ["0001", "0002"] {
        npy(&gt_dir.join(format!("{n}.npy")), 4, 3, vec![1.0; 12]);
    }
    npy(&pred_dir.join("0001.npy"), 4, 2, vec![1.0; 8]); // wrong size
    let out = dir.path().join("strips");
    let o = run_ok(
        &[
            "viz",
            "strip",
            "--rgb-dir",
            s(&rgb_dir),
            "--gt-dir",
            s(&gt_dir),
            "--pred-dir",
            s(&pred_dir),
            "--ids",
            "0001,0002",
            "--out",
            s(&out),
            "--quiet",
        ],
        1,
    );
    let err = stderr(&o);
    assert!(err.contains("2 failed"), "{err}");
    assert!(err.contains("0001.npy"), "size mismatch names the files: {err}");
    assert!(
        err.contains("no file for id \"0002\""),
        "missing prediction: {err}"
    );
    assert!(!out.exists() || names(&out).is_empty(), "nothing half-written");
}
