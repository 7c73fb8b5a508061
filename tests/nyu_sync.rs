//! `p3d-tools nyu sync` against what BTS's script and the NYU toolbox wrote in
//! GNU Octave for the golden raw scene (`fixtures/nyu_raw`, a copy of
//! `shared/golden/nyu_raw`; its GOLDEN_README.md is the specification), and the
//! batch behaviour: folders and zip archives alike, shards, resuming, bad input.
mod common;
use common::*;
use p3d_tools::prep::nyu::raw::{self, RawSet};
use std::collections::BTreeMap;
use std::io::{Read, Write};
use std::path::{Path, PathBuf};
use std::process::Command;

const SCENE: &str = "bedroom_0901";

fn p(path: &Path) -> &str {
    path.to_str().unwrap()
}

fn golden() -> PathBuf {
    fixtures().join("nyu_raw")
}

fn golden_zip() -> PathBuf {
    golden().join("raw").join(format!("{SCENE}.zip"))
}

fn expected(name: &str) -> PathBuf {
    golden().join("sync").join(SCENE).join(name)
}

/// Unpacks a zip (the fixture's raw scene) into `dir`, as `unzip` would.
fn unzip(zip: &Path, dir: &Path) {
    let mut archive = zip::ZipArchive::new(std::fs::File::open(zip).unwrap()).unwrap();
    for i in 0..archive.len() {
        let mut member = archive.by_index(i).unwrap();
        let path = dir.join(member.name().unwrap().as_ref());
        if member.is_dir() {
            std::fs::create_dir_all(&path).unwrap();
            continue;
        }
        std::fs::create_dir_all(path.parent().unwrap()).unwrap();
        let mut bytes = Vec::new();
        member.read_to_end(&mut bytes).unwrap();
        std::fs::write(path, bytes).unwrap();
    }
}

/// The golden scene unpacked under `dir/raw/`, as the archives unpack.
fn raw_folder(dir: &Path) -> PathBuf {
    let raw = dir.join("raw");
    unzip(&golden_zip(), &raw);
    raw
}

/// A zip of the given files (name in the archive, bytes), deflated.
fn write_zip(path: &Path, files: &[(String, Vec<u8>)]) {
    let mut w = zip::ZipWriter::new(std::fs::File::create(path).unwrap());
    let opts = zip::write::SimpleFileOptions::default().compression_method(zip::CompressionMethod::Deflated);
    for (name, bytes) in files {
        w.start_file(name.as_str(), opts).unwrap();
        w.write_all(bytes).unwrap();
    }
    w.finish().unwrap();
}

/// Every file under `root` (relative path -> bytes).
fn tree(root: &Path) -> BTreeMap<String, Vec<u8>> {
    let mut out = BTreeMap::new();
    let mut stack = vec![root.to_path_buf()];
    while let Some(dir) = stack.pop() {
        for e in std::fs::read_dir(&dir).unwrap() {
            let path = e.unwrap().path();
            if path.is_dir() {
                stack.push(path);
            } else {
                let rel = path.strip_prefix(root).unwrap().to_string_lossy().into_owned();
                out.insert(rel, std::fs::read(&path).unwrap());
            }
        }
    }
    out
}

fn png16(path: &Path) -> (usize, usize, Vec<u16>) {
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let (w, h, v) = p3d_tools::io::decode_png16(&bytes, 1.0).unwrap();
    (w, h, v.into_iter().map(|x| x as u16).collect())
}

fn sync(args: &[&str]) -> std::process::Output {
    let mut all = vec!["nyu", "sync", "--quiet"];
    all.extend_from_slice(args);
    run(&all)
}

/// `sampled.txt`: `index frame depth rgb` per written frame.
fn sampled() -> Vec<(usize, usize, String, String)> {
    std::fs::read_to_string(expected("sampled.txt"))
        .unwrap()
        .lines()
        .map(|l| {
            let c: Vec<&str> = l.split_whitespace().collect();
            (
                c[0].parse().unwrap(),
                c[1].parse().unwrap(),
                c[2].into(),
                c[3].into(),
            )
        })
        .collect()
}

#[test]
fn the_toolbox_matching_and_bts_sampling_equal_octave_s() {
    let set = RawSet::discover(&golden().join("raw")).unwrap();
    let scene = &set.scenes[SCENE];
    let frames = raw::synched_frames(&scene.file_names()).unwrap();
    let want: Vec<String> = std::fs::read_to_string(expected("frames.txt"))
        .unwrap()
        .lines()
        .map(str::to_string)
        .collect();
    let got: Vec<String> = frames
        .iter()
        .map(|f| format!("{} {} {}", f.depth, f.rgb, f.accel.as_deref().unwrap()))
        .collect();
    assert_eq!(got, want);
    let got: Vec<(usize, usize, String, String)> = raw::bts_sample(&frames, 7)
        .into_iter()
        .map(|s| (s.output_index, s.frame_number, s.frame.depth, s.frame.rgb))
        .collect();
    assert_eq!(got, sampled());
}

#[test]
fn the_projection_equals_octave_s_float64_depth_and_undistorted_rgb() {
    let set = RawSet::discover(&golden_zip()).unwrap();
    let scene = &set.scenes[SCENE];
    let mut npys = zip::ZipArchive::new(std::fs::File::open(expected("depth_m.zip")).unwrap()).unwrap();
    let dir = tempfile::tempdir().unwrap();
    for (index, _, depth, rgb) in sampled() {
        let frame = raw::SyncedFrame {
            depth,
            rgb,
            accel: None,
        };
        let rawf = raw::read_raw_frame(scene, &frame).unwrap();
        let out = raw::project_depth_map(&rawf.disparity, &rawf.rgb);
        // The float64 depth, within 1e-9 m of Octave's.
        let npy = dir.path().join("d.npy");
        let mut bytes = Vec::new();
        npys.by_name(&format!("depth_m_{index:05}.npy"))
            .unwrap()
            .read_to_end(&mut bytes)
            .unwrap();
        std::fs::write(&npy, bytes).unwrap();
        let (shape, want) = p3d_tools::io::read_npy_f64(&npy).unwrap();
        assert_eq!(shape, vec![480, 640]);
        let worst = out
            .depth
            .iter()
            .zip(&want)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        assert!(worst <= 1e-9, "frame {index}: max |depth - Octave's| = {worst} m");
        assert!(
            want.contains(&10.0) || index == 1,
            "the scene exercises the 10 m clamp"
        );
        // The undistorted RGB, identical.
        let ud = p3d_tools::io::read_rgb(&expected(&format!("rgbUd_{index:05}.png"))).unwrap();
        assert_eq!(out.rgb, ud.into_raw(), "frame {index}: the undistorted RGB");
        // uint16(depth * 1000), pixel for pixel.
        let (_, _, png) = png16(&expected(&format!("sync_depth_{index:05}.png")));
        assert_eq!(raw::sync_depth_mm(&out.depth), png, "frame {index}: sync_depth");
    }
}

/// Runs `nyu sync` on `raw` into `out` and checks every file against Octave's.
fn check_golden_run(raw: &Path, out: &Path, rgb_format: &str) {
    let o = sync(&[
        "--raw",
        p(raw),
        "--out",
        p(out),
        "--scenes",
        p(&golden().join("scenes.txt")),
        "--rgb-format",
        rgb_format,
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let files: Vec<String> = tree(out).into_keys().collect();
    let mut want = vec![
        format!("{SCENE}/rgb_00000.{rgb_format}"),
        format!("{SCENE}/rgb_00001.{rgb_format}"),
        format!("{SCENE}/sync_depth_00000.png"),
        format!("{SCENE}/sync_depth_00001.png"),
        "nyu_sync.json".to_string(),
        "nyudepthv2_train_files_with_gt.txt".to_string(),
    ];
    want.sort();
    assert_eq!(files, want, "the frames written");
    for (index, ..) in sampled() {
        let name = format!("sync_depth_{index:05}.png");
        let (w, h, got) = png16(&out.join(SCENE).join(&name));
        assert_eq!((w, h), (640, 480));
        assert_eq!(got, png16(&expected(&name)).2, "{name}: pixel for pixel");
        let ud = p3d_tools::io::read_rgb(&expected(&format!("rgbUd_{index:05}.png"))).unwrap();
        let ours =
            p3d_tools::io::read_rgb(&out.join(SCENE).join(format!("rgb_{index:05}.{rgb_format}"))).unwrap();
        assert_eq!(ours.dimensions(), (640, 480));
        if rgb_format == "png" {
            assert_eq!(ours, ud, "rgb_{index:05}.png: the undistorted RGB, lossless");
        } else {
            // JPEG bytes are the encoder's (Octave's GraphicsMagick writes
            // optimised Huffman tables and a 72 dpi JFIF header), but the
            // quantisation tables (libjpeg's at quality 75), the 4:2:0
            // subsampling and the accurate integer DCT are the same, so the
            // coefficients are: both files decode to the same pixels.
            let octave = p3d_tools::io::read_rgb(&expected(&format!("rgb_{index:05}.jpg"))).unwrap();
            assert_eq!(
                ours, octave,
                "rgb_{index:05}.jpg decodes to the pixels of Octave's file"
            );
            let ours_bytes = std::fs::read(out.join(SCENE).join(format!("rgb_{index:05}.jpg"))).unwrap();
            assert_ne!(
                ours_bytes,
                std::fs::read(expected(&format!("rgb_{index:05}.jpg"))).unwrap()
            );
        }
    }
    let list = std::fs::read_to_string(out.join("nyudepthv2_train_files_with_gt.txt")).unwrap();
    let want: String = sampled()
        .iter()
        .map(|(i, ..)| format!("/{SCENE}/rgb_{i:05}.{rgb_format} /{SCENE}/sync_depth_{i:05}.png 518.8579\n"))
        .collect();
    assert_eq!(list, want);
}

#[test]
fn a_scene_folder_gives_octave_s_files() {
    let dir = tempfile::tempdir().unwrap();
    let raw = raw_folder(dir.path());
    check_golden_run(&raw, &dir.path().join("jpg"), "jpg");
    check_golden_run(&raw, &dir.path().join("png"), "png");
}

#[test]
fn zip_archives_read_in_place_give_the_same_bytes_as_the_folder() {
    let dir = tempfile::tempdir().unwrap();
    let raw = raw_folder(dir.path());
    let folder_out = dir.path().join("from-folder");
    check_golden_run(&raw, &folder_out, "jpg");
    // A folder of archives (as downloaded), and one archive given directly.
    let zips = dir.path().join("zips");
    std::fs::create_dir_all(&zips).unwrap();
    std::fs::copy(golden_zip(), zips.join(format!("{SCENE}.zip"))).unwrap();
    for (k, source) in [zips.clone(), zips.join(format!("{SCENE}.zip"))]
        .iter()
        .enumerate()
    {
        let out = dir.path().join(format!("from-zip-{k}"));
        check_golden_run(source, &out, "jpg");
        assert_eq!(tree(&out), tree(&folder_out), "{}", source.display());
    }
}

#[test]
fn completed_equals_inpaint_on_the_written_frames() {
    let dir = tempfile::tempdir().unwrap();
    let (out, completed) = (dir.path().join("sync"), dir.path().join("completed"));
    let o = sync(&[
        "--raw",
        p(&golden_zip()),
        "--out",
        p(&out),
        "--completed",
        p(&completed),
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let sync_err = stderr(&o);
    let list = out.join("nyudepthv2_train_files_with_gt.txt");
    // The projection's 10 m clamp (frame 0's far block) is what the toolbox's
    // fill treats as missing: both commands say how many pixels that was.
    let tens: usize = (0..2)
        .map(|i| {
            let (_, _, v) = png16(&out.join(SCENE).join(format!("sync_depth_{i:05}.png")));
            v.iter().filter(|&&mm| mm == 10000).count()
        })
        .sum();
    assert!(tens > 0);
    let note = format!("treated {tens} pixel(s) at exactly 10 m in 1 frame(s) as missing");
    assert!(sync_err.contains(&note), "{sync_err}");
    let by_inpaint = dir.path().join("by-inpaint");
    let o = run(&[
        "inpaint",
        "--quiet",
        "--list",
        p(&list),
        "--root",
        p(&out),
        "--out-dir",
        p(&by_inpaint),
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    assert!(stderr(&o).contains(&note), "{}", stderr(&o));
    let mut ours = tree(&completed);
    let listed = ours.remove("nyudepthv2_train_files_with_gt.txt").unwrap();
    assert_eq!(listed, std::fs::read(&list).unwrap(), "the completed tree's list");
    assert_eq!(ours.len(), 2);
    assert_eq!(ours, tree(&by_inpaint), "--completed = inpaint on the same files");
    // Dense: the fill leaves no hole.
    for bytes in ours.values() {
        let (_, _, v) = p3d_tools::io::decode_png16(bytes, 1.0).unwrap();
        assert!(v.iter().all(|&x| x > 0.0));
    }
    // eval --pairs reads the list as it is (its paths start with '/'): the
    // dense maps scored against the sparse ones they were filled from.
    let doc = run_json(
        &[
            "eval",
            "--dataset",
            "nyu",
            "--gt",
            p(&out),
            "--pred",
            p(&completed),
            "--pairs",
            p(&list),
            "--json",
            "-",
        ],
        0,
    );
    assert_eq!(doc["images"], 2, "{doc}");
    assert!(doc["failed"].as_array().unwrap().is_empty(), "{doc}");
    // --keep-10m: the far block counts as measured, so frame 0 fills otherwise.
    let kept = dir.path().join("kept");
    let o = sync(&[
        "--raw",
        p(&golden_zip()),
        "--out",
        p(&out),
        "--completed",
        p(&kept),
        "--keep-10m",
    ]);
    assert!(
        stderr(&o).contains(&format!("kept {tens} pixel(s) at exactly 10 m")),
        "{}",
        stderr(&o)
    );
    let name = format!("{SCENE}/sync_depth_00000.png");
    assert_ne!(tree(&kept)[&name], ours[&name]);
}

/// The golden scene under another name: a second scene for shard tests.
fn two_scene_zips(dir: &Path) -> PathBuf {
    let zips = dir.join("zips");
    std::fs::create_dir_all(&zips).unwrap();
    std::fs::copy(golden_zip(), zips.join(format!("{SCENE}.zip"))).unwrap();
    let set = RawSet::discover(&golden_zip()).unwrap();
    let scene = &set.scenes[SCENE];
    let files: Vec<(String, Vec<u8>)> = scene
        .file_names()
        .iter()
        .map(|n| (format!("parts/kitchen_0999/{n}"), scene.read(n).unwrap()))
        .collect();
    write_zip(&zips.join("kitchens.zip"), &files);
    zips
}

#[test]
fn shards_own_whole_scenes_and_their_union_is_one_run() {
    let dir = tempfile::tempdir().unwrap();
    let zips = two_scene_zips(dir.path());
    let whole = dir.path().join("whole");
    let o = sync(&["--raw", p(&zips), "--out", p(&whole), "--rgb-format", "png"]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let whole_tree = tree(&whole);
    assert_eq!(whole_tree.len(), 2 * 4 + 2);
    let sharded = dir.path().join("sharded");
    for shard in ["1/2", "0/2"] {
        let o = sync(&[
            "--raw",
            p(&zips),
            "--out",
            p(&sharded),
            "--rgb-format",
            "png",
            "--shard",
            shard,
        ]);
        assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
        if shard == "1/2" {
            // Shard 1 of 2 owns the second scene (kitchen_0999) only.
            let t = tree(&sharded);
            assert!(t.keys().all(|k| !k.starts_with("bedroom")), "{:?}", t.keys());
        }
    }
    assert_eq!(
        tree(&sharded),
        whole_tree,
        "the union of the shards is byte-identical to one run"
    );
    let list = String::from_utf8(whole_tree["nyudepthv2_train_files_with_gt.txt"].clone()).unwrap();
    assert_eq!(list.lines().count(), 4);
    assert!(list.starts_with("/bedroom_0901/rgb_00000.png /bedroom_0901/sync_depth_00000.png 518.8579\n"));
    // A rerun writes nothing and changes nothing.
    let o = sync(&["--raw", p(&zips), "--out", p(&whole), "--rgb-format", "png"]);
    assert!(stderr(&o).contains("0 written, 4 skipped"), "{}", stderr(&o));
    assert_eq!(tree(&whole), whole_tree);
    // Another step into the same folder is refused.
    let o = sync(&[
        "--raw",
        p(&zips),
        "--out",
        p(&whole),
        "--rgb-format",
        "png",
        "--step",
        "5",
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("--step 7"), "{}", stderr(&o));
}

fn leftovers(root: &Path) -> Vec<String> {
    tree(root).into_keys().filter(|k| k.contains(".p3d-")).collect()
}

#[test]
fn bad_dumps_and_scenes_are_named_and_the_run_goes_on() {
    let dir = tempfile::tempdir().unwrap();
    let raw = raw_folder(dir.path());
    let scene = raw.join(SCENE);
    // A copy whose first sampled depth frame is truncated and whose second RGB
    // frame is the wrong size: both named, no output for either.
    let bad = raw.join("bedroom_0902");
    std::fs::create_dir_all(&bad).unwrap();
    for e in std::fs::read_dir(&scene).unwrap() {
        let path = e.unwrap().path();
        std::fs::copy(&path, bad.join(path.file_name().unwrap())).unwrap();
    }
    let first = "d-1315166702.662404-2452085951.pgm";
    let bytes = std::fs::read(bad.join(first)).unwrap();
    std::fs::write(bad.join(first), &bytes[..bytes.len() - 100]).unwrap();
    let rgb = "r-1315166702.905110-2466000863.ppm";
    let mut small = b"P6 320 240 255\n".to_vec();
    small.extend(vec![0u8; 320 * 240 * 3]);
    std::fs::write(bad.join(rgb), small).unwrap();
    // A scene without depth frames, one without RGB frames.
    let no_depth = raw.join("office_0001");
    std::fs::create_dir_all(&no_depth).unwrap();
    std::fs::copy(scene.join(rgb), no_depth.join(rgb)).unwrap();
    let no_rgb = raw.join("office_0002");
    std::fs::create_dir_all(&no_rgb).unwrap();
    std::fs::copy(scene.join(first), no_rgb.join(first)).unwrap();
    // A corrupt archive member: one byte of a depth frame's deflated data flipped.
    let zips = dir.path().join("zips");
    std::fs::create_dir_all(&zips).unwrap();
    let files: Vec<(String, Vec<u8>)> = std::fs::read_dir(&scene)
        .unwrap()
        .map(|e| {
            let path = e.unwrap().path();
            let name = path.file_name().unwrap().to_string_lossy().into_owned();
            (format!("bedroom_0903/{name}"), std::fs::read(&path).unwrap())
        })
        .collect();
    let zip_path = zips.join("bedrooms.zip");
    write_zip(&zip_path, &files);
    let set = RawSet::discover(&zip_path).unwrap();
    let member_name = format!("bedroom_0903/{first}");
    let mut archive = zip::ZipArchive::new(std::fs::File::open(&zip_path).unwrap()).unwrap();
    let start = archive.by_name(&member_name).unwrap().data_start().unwrap();
    drop(set);
    let mut zbytes = std::fs::read(&zip_path).unwrap();
    zbytes[start as usize + 2000] ^= 0x55;
    std::fs::write(&zip_path, zbytes).unwrap();
    std::fs::rename(&zip_path, raw.join("bedrooms.zip")).unwrap();

    let scenes = dir.path().join("scenes.txt");
    std::fs::write(
        &scenes,
        "bedroom_0901\nbedroom_0902\noffice_0001\noffice_0002\nbedroom_0903\nmissing_0001\n",
    )
    .unwrap();
    let out = dir.path().join("out");
    let o = sync(&["--raw", p(&raw), "--out", p(&out), "--scenes", p(&scenes)]);
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(1), "{err}");
    for needle in [
        &format!("bedroom_0902/{first}: truncated") as &str,
        &format!("bedroom_0902/{rgb}: the frame is 320x240"),
        "office_0001: the scene has no depth frames",
        "office_0002: the scene has 1 depth frames but no RGB frames",
        &format!("bedrooms.zip: bedroom_0903/{first}: "),
        "missing_0001: scene not found",
    ] {
        assert!(err.contains(needle), "stderr lacks {needle:?}:\n{err}");
    }
    let t = tree(&out);
    // The good scene whole; the good frame of no bad scene is lost.
    for s in ["bedroom_0901", "bedroom_0903"] {
        assert!(
            t.contains_key(&format!("{s}/sync_depth_00001.png")),
            "{s}: {:?}",
            t.keys()
        );
    }
    assert!(t.contains_key("bedroom_0901/sync_depth_00000.png"));
    assert!(!t.contains_key("bedroom_0902/sync_depth_00000.png"));
    assert!(!t.contains_key("bedroom_0902/sync_depth_00001.png"));
    assert!(!t.contains_key("bedroom_0903/sync_depth_00000.png"));
    assert_eq!(leftovers(&out), Vec::<String>::new());
    let list = String::from_utf8(t["nyudepthv2_train_files_with_gt.txt"].clone()).unwrap();
    assert_eq!(list.lines().count(), 3, "{list}");
}

#[test]
fn unusable_arguments_are_errors_before_any_work() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    let missing = dir.path().join("nope");
    let o = sync(&["--raw", p(&missing), "--out", p(&out)]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("nope"), "{}", stderr(&o));
    let not_zip = dir.path().join("scene.txt");
    std::fs::write(&not_zip, "x").unwrap();
    let o = sync(&["--raw", p(&not_zip), "--out", p(&out)]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("--raw takes"), "{}", stderr(&o));
    let fake_zip = dir.path().join("fake.zip");
    std::fs::write(&fake_zip, "not a zip").unwrap();
    let o = sync(&["--raw", p(&fake_zip), "--out", p(&out)]);
    assert_eq!(o.status.code(), Some(2));
    assert!(
        stderr(&o).contains("fake.zip: not a readable zip archive"),
        "{}",
        stderr(&o)
    );
    let scenes = dir.path().join("scenes.txt");
    std::fs::write(&scenes, "../../etc\n").unwrap();
    let o = sync(&[
        "--raw",
        p(&golden_zip()),
        "--out",
        p(&out),
        "--scenes",
        p(&scenes),
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("not a scene folder name"), "{}", stderr(&o));
    let o = sync(&["--raw", p(&golden_zip()), "--out", p(&out), "--step", "0"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(!out.exists(), "nothing written");
}

/// SIGTERM mid-scene: no partial file, and a rerun ends with the same tree as
/// an uninterrupted run.
#[test]
fn a_run_terminated_mid_scene_resumes_to_the_same_outputs() {
    let dir = tempfile::tempdir().unwrap();
    let raw = raw_folder(dir.path());
    let args = |out: &Path| {
        vec![
            "nyu".to_string(),
            "sync".into(),
            "--quiet".into(),
            "-j".into(),
            "1".into(),
            "--step".into(),
            "1".into(),
            "--raw".into(),
            p(&raw).into(),
            "--out".into(),
            p(out).into(),
        ]
    };
    let clean = dir.path().join("clean");
    let o = command().args(args(&clean)).output().unwrap();
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let clean_tree = tree(&clean);
    assert_eq!(clean_tree.len(), 14 * 2 + 2, "15 frames, the faulty one skipped");

    let out = dir.path().join("interrupted");
    let mut child = command().args(args(&out)).spawn().unwrap();
    let t0 = std::time::Instant::now();
    let frames = |d: &Path| {
        std::fs::read_dir(d.join(SCENE))
            .map(|r| {
                r.filter(|e| {
                    !e.as_ref()
                        .unwrap()
                        .file_name()
                        .to_string_lossy()
                        .starts_with(".p3d-")
                })
                .count()
            })
            .unwrap_or(0)
    };
    while frames(&out) < 6 && t0.elapsed().as_secs() < 120 {
        std::thread::sleep(std::time::Duration::from_millis(2));
    }
    let status = Command::new("kill")
        .args(["-TERM", &child.id().to_string()])
        .status();
    assert!(status.unwrap().success());
    let code = child.wait().unwrap();
    assert!(!code.success(), "the run was still going when signalled");
    let partial = tree(&out);
    assert!(partial.len() < clean_tree.len(), "interrupted before the end");
    assert_eq!(leftovers(&out), Vec::<String>::new());
    for (name, bytes) in &partial {
        if name.contains('/') {
            assert_eq!(bytes, &clean_tree[name], "{name}: every file there is whole");
        }
    }
    let o = command().args(args(&out)).output().unwrap();
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    assert_eq!(tree(&out), clean_tree);
}
