//! `p3d-tools infer` and `convert-checkpoint` end to end, on the deterministic
//! test weights `p3d-testweights-v1` (a full ResNet-101 P3Depth, built from
//! the golden file's BatchNorm tensors, no large file shipped).
mod common;
use common::*;
use p3d_core::{map_to_vec, Device, P3DepthConfig};
use p3d_tools::io::{read_depth, read_npy_f64, DepthScale};
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

fn p(path: &Path) -> &str {
    path.to_str().unwrap()
}

/// The test weights as a .safetensors file, written once per test run.
fn weights() -> &'static Path {
    static FILE: OnceLock<(tempfile::TempDir, PathBuf)> = OnceLock::new();
    &FILE
        .get_or_init(|| {
            let dir = tempfile::tempdir().unwrap();
            let path = dir.path().join("testweights.safetensors");
            let sd = p3d_core::testweights_from_file(
                fixtures().join("model/p3depth_forward.safetensors"),
                &P3DepthConfig::nyu(),
            )
            .unwrap();
            p3d_core::weights::save_safetensors(&sd, &path).unwrap();
            (dir, path)
        })
        .1
}

/// A smooth synthetic RGB image (the network only needs plausible pixels).
fn image(path: &Path, w: u32, h: u32) {
    let img = image::RgbImage::from_fn(w, h, |x, y| {
        image::Rgb([(x * 255 / w) as u8, (y * 255 / h) as u8, ((x + y) % 256) as u8])
    });
    img.save(path).unwrap();
}

#[test]
fn none_framing_equals_the_library_forward_and_saves_extras() {
    let dir = tempfile::tempdir().unwrap();
    let (img, out) = (dir.path().join("room.png"), dir.path().join("room.npy"));
    image(&img, 140, 106);
    let o = run(&[
        "infer",
        "--quiet",
        "--checkpoint",
        p(weights()),
        "--input",
        p(&img),
        "--out",
        p(&out),
        "--save",
        "confidence,offsets,planes,init",
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let got = read_depth(&out, DepthScale::png(1000.0)).unwrap();
    assert_eq!(got.shape(), (106, 140), "resized back to the input size");
    // The same forward through the library, at the network's 108x140 output, from the
    // weights read into memory first (the CLI builds from the mapped file, each tensor
    // copied out as its layer is built): both must give the same bits.
    let sd = p3d_core::read_state_dict(weights()).unwrap();
    let model = p3d_core::P3Depth::from_state_dict(sd, &P3DepthConfig::nyu(), &Device::Cpu).unwrap();
    let rgb = p3d_tools::io::read_rgb(&img).unwrap();
    let fwd = model.infer_rgb8(rgb.as_raw(), 106, 140).unwrap();
    let (h, w, want) = map_to_vec(&fwd.depth_final).unwrap();
    assert_eq!((h, w), (108, 140));
    let want =
        p3d_tools::infer::resize_nearest_legacy(&p3d_tools::DepthMap::new(w, h, want).unwrap(), 106, 140);
    assert_eq!(got, want);
    // Depth is 1 / clamp(disparity, 1 / MAX_DEPTH): in (0, 10] up to f32 rounding.
    let bad: Vec<f32> = got
        .data()
        .iter()
        .copied()
        .filter(|v| !(*v > 0.0 && *v <= 10.0 + 1e-5))
        .take(5)
        .collect();
    assert!(bad.is_empty(), "depths outside (0, 10]: {bad:?}");
    // Extras at the network's resolution.
    let (shape, off) = read_npy_f64(&dir.path().join("room.offsets.npy")).unwrap();
    assert_eq!(shape, vec![108, 140, 2]);
    assert!(off.iter().all(|v| v.abs() <= 2.0));
    assert_eq!(
        read_npy_f64(&dir.path().join("room.planes.npy")).unwrap().0,
        vec![108, 140, 4]
    );
    let (shape, conf) = read_npy_f64(&dir.path().join("room.confidence.npy")).unwrap();
    assert_eq!(shape, vec![108, 140]);
    assert!(conf.iter().all(|c| (0.0..=1.0).contains(c)));
    for f in ["room.confidence.png", "room.offsets.png", "room.init.npy"] {
        assert!(dir.path().join(f).exists(), "{f}");
    }
}

/// `infer --quiet` of a folder with the test weights under a dataset's framing.
fn framed_infer<'a>(input: &'a Path, out: &'a Path, dataset: &'a str) -> [&'a str; 10] {
    [
        "infer",
        "--quiet",
        "--checkpoint",
        p(weights()),
        "--input",
        p(input),
        "--out",
        p(out),
        "--dataset",
        dataset,
    ]
}

#[test]
fn nyu_framing_is_scored_by_eval_directly() {
    let dir = tempfile::tempdir().unwrap();
    let input = dir.path().join("in");
    std::fs::create_dir_all(input.join("scene")).unwrap();
    image(&input.join("scene/rgb_00001.png"), 640, 480);
    std::fs::write(input.join("scene/broken.png"), b"nope").unwrap();
    let out = dir.path().join("pred");
    let args = framed_infer(&input, &out, "nyu");
    let o = run(&args);
    assert_eq!(o.status.code(), Some(1), "one bad image: {}", stderr(&o));
    assert!(
        stderr(&o).contains("broken.png") && stderr(&o).contains("1 written"),
        "{}",
        stderr(&o)
    );
    let pred = read_depth(&out.join("scene/rgb_00001.png"), DepthScale::png(1000.0)).unwrap();
    assert_eq!(pred.shape(), (480, 640));
    assert_eq!(pred.get(44, 300), 0.0, "no prediction outside the Eigen crop");
    assert_eq!(pred.get(471, 300), 0.0);
    assert!(pred.get(45, 41) > 0.0 && pred.get(470, 600) > 0.0);
    // A rerun skips the finished image.
    let o = run(&args);
    assert!(stderr(&o).contains("1 skipped"), "{}", stderr(&o));
    // eval takes the output as it is: a gt equal to the prediction scores perfectly.
    let gt = dir.path().join("gt/scene");
    std::fs::create_dir_all(&gt).unwrap();
    std::fs::copy(out.join("scene/rgb_00001.png"), gt.join("sync_depth_00001.png")).unwrap();
    let j = run_json(
        &[
            "eval",
            "--quiet",
            "--dataset",
            "nyu",
            "--protocol",
            "bts",
            "--gt",
            p(&dir.path().join("gt")),
            "--pred",
            p(&out),
            "--json",
            "-",
        ],
        0,
    );
    assert_eq!(j["metrics"]["abs_rel"], 0.0);
    // Valid = inside the crop and below the 10 m cap (random test weights saturate many pixels at 10 m).
    let valid = (45..471)
        .flat_map(|r| (41..601).map(move |c| (r, c)))
        .filter(|&(r, c)| pred.get(r, c) < 10.0)
        .count();
    assert!(valid > 0);
    assert_eq!(j["valid_pixels"].as_u64().unwrap(), valid as u64);
}

/// On the KITTI benchmark's own 1216x352 images `--dataset kitti` writes what the
/// server takes (16-bit PNG, depth x 256, the image's name and size), and
/// `eval --protocol kitti-devkit` pairs it with the benchmark's ground-truth names.
#[test]
fn kitti_framing_writes_the_benchmark_format() {
    let dir = tempfile::tempdir().unwrap();
    let input = dir.path().join("image");
    std::fs::create_dir_all(&input).unwrap();
    let name = "2011_09_26_drive_0002_sync_image_0000000005_image_02.png";
    image(&input.join(name), 1216, 352);
    let out = dir.path().join("pred");
    let o = run(&framed_infer(&input, &out, "kitti"));
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let written = out.join(name);
    let decoder = png::Decoder::new(std::io::BufReader::new(std::fs::File::open(&written).unwrap()));
    let info = decoder.read_info().unwrap().info().clone();
    assert_eq!((info.width, info.height), (1216, 352));
    assert_eq!(
        (info.color_type, info.bit_depth),
        (png::ColorType::Grayscale, png::BitDepth::Sixteen)
    );
    let raw = read_depth(&written, DepthScale::png(1.0)).unwrap();
    let metres = read_depth(&written, DepthScale::png(256.0)).unwrap();
    assert!(raw.data().iter().zip(metres.data()).all(|(r, m)| r / 256.0 == *m));
    // A ground truth equal to the prediction, under the benchmark's name: every error 0.
    let gt = dir.path().join("groundtruth_depth");
    std::fs::create_dir_all(&gt).unwrap();
    std::fs::copy(
        &written,
        gt.join("2011_09_26_drive_0002_sync_groundtruth_depth_0000000005_image_02.png"),
    )
    .unwrap();
    let j = run_json(
        &[
            "eval",
            "--dataset",
            "kitti",
            "--protocol",
            "kitti-devkit",
            "--gt",
            p(&gt),
            "--pred",
            p(&out),
            "--json",
            "-",
        ],
        0,
    );
    assert_eq!(j["images"], 1);
    assert_eq!(j["metrics"]["mae"], 0.0);
    assert_eq!(j["server"]["SILog"], 0.0);
}

#[test]
fn bad_inputs_are_reported() {
    let dir = tempfile::tempdir().unwrap();
    let img = dir.path().join("small.png");
    image(&img, 20, 20);
    let out = dir.path().join("o.png");
    let o = run(&[
        "infer",
        "--checkpoint",
        p(weights()),
        "--input",
        p(&img),
        "--out",
        p(&out),
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert!(
        stderr(&o).contains("small.png") && stderr(&o).to_lowercase().contains("small"),
        "{}",
        stderr(&o)
    );
    assert!(!out.exists());
    // Not 480x640 for --dataset nyu.
    let o = run(&[
        "infer",
        "--checkpoint",
        p(weights()),
        "--input",
        p(&img),
        "--out",
        p(&out),
        "--dataset",
        "nyu",
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("480x640"), "{}", stderr(&o));
    // A truncated checkpoint.
    let bytes = std::fs::read(fixtures().join("model/lightning_like.ckpt")).unwrap();
    let trunc = dir.path().join("trunc.ckpt");
    std::fs::write(&trunc, &bytes[..bytes.len() / 3]).unwrap();
    let o = run(&[
        "infer",
        "--checkpoint",
        p(&trunc),
        "--input",
        p(&img),
        "--out",
        p(&out),
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("trunc.ckpt"), "{}", stderr(&o));
    // --device cuda without the feature.
    let o = run(&[
        "infer",
        "--checkpoint",
        p(weights()),
        "--input",
        p(&img),
        "--out",
        p(&out),
        "--device",
        "cuda",
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("cuda"), "{}", stderr(&o));
}

/// Both Lightning-style files: `lightning_like` (OmegaConf hyper-parameters, transposed
/// strides) and `trained_with_adam_e24` (Adam state, a 21-character name: see
/// p3d-core/tests/weights.rs).
#[test]
fn convert_checkpoint_writes_what_the_ckpt_holds() {
    let dir = tempfile::tempdir().unwrap();
    for name in ["lightning_like", "trained_with_adam_e24"] {
        let out = dir.path().join(format!("{name}.safetensors"));
        let o = run(&[
            "convert-checkpoint",
            p(&fixtures().join(format!("model/{name}.ckpt"))),
            p(&out),
        ]);
        assert_eq!(o.status.code(), Some(0), "{name}: {}", stderr(&o));
        let got = p3d_core::read_state_dict(&out).unwrap();
        let want =
            p3d_core::read_state_dict(fixtures().join(format!("model/{name}.expected.safetensors"))).unwrap();
        // The converter drops the buffers a model does not load (net.coords, num_batches_tracked).
        let loadable = |k: &str| !k.ends_with("num_batches_tracked") && !k.ends_with("coords");
        let want: Vec<_> = want.iter().filter(|(k, _)| loadable(k)).collect();
        assert_eq!(
            got.len(),
            want.len(),
            "{name}: {:?}",
            got.keys().collect::<Vec<_>>()
        );
        for (k, v) in want {
            let key = k.strip_prefix("net.").unwrap_or(k);
            let g = got
                .get(key)
                .or_else(|| got.get(k))
                .unwrap_or_else(|| panic!("{name}: {k} missing"));
            assert_eq!(g.dims(), v.dims(), "{name}: {k}");
            let (a, b) = (
                g.flatten_all().unwrap().to_dtype(p3d_core::DType::F64).unwrap(),
                v.flatten_all().unwrap().to_dtype(p3d_core::DType::F64).unwrap(),
            );
            assert_eq!(
                a.to_vec1::<f64>().unwrap(),
                b.to_vec1::<f64>().unwrap(),
                "{name}: {k}"
            );
        }
    }
    let o = run(&[
        "convert-checkpoint",
        p(&fixtures().join("model/lightning_like.ckpt")),
        p(&dir.path().join("w.bin")),
    ]);
    assert_eq!(o.status.code(), Some(2));
}

/// `--input -`: the image list comes from standard input (paths under --root).
#[test]
fn a_list_on_stdin_is_read() {
    let dir = tempfile::tempdir().unwrap();
    image(&dir.path().join("a.png"), 140, 106);
    let out = dir.path().join("out");
    let args = [
        "infer",
        "--quiet",
        "--checkpoint",
        p(weights()),
        "--input",
        "-",
        "--root",
        p(dir.path()),
        "--out",
        p(&out),
    ];
    // A BTS-style list (rgb depth focal), as a split file would have it.
    let o = run_with_stdin(&args, b"a.png a.png 518.8579\n");
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let written: Vec<_> = std::fs::read_dir(&out)
        .unwrap()
        .flatten()
        .map(|e| e.file_name())
        .collect();
    assert_eq!(written.len(), 1, "{written:?}");
}

/// The prepared-weights cache: the first run writes it, the next maps it, and a damaged
/// file is not used; every run gives the same bits as a run without it. (With AMX it holds
/// the packed AMX operands, without AMX the float32 Winograd filters.)
#[test]
fn prepared_weights_give_the_same_depth_and_are_kept_once() {
    let dir = tempfile::tempdir().unwrap();
    let (img, cache) = (dir.path().join("room.png"), dir.path().join("cache"));
    image(&img, 140, 106);
    let infer = |out: &Path, cache_arg: &str| {
        let o = run(&[
            "infer",
            "--checkpoint",
            p(weights()),
            "--input",
            p(&img),
            "--out",
            p(out),
            "--prepared-cache",
            cache_arg,
        ]);
        assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
        (std::fs::read(out).unwrap(), stderr(&o))
    };
    let files = || -> Vec<PathBuf> {
        let mut v: Vec<PathBuf> = std::fs::read_dir(&cache)
            .map(|rd| rd.map(|e| e.unwrap().path()).collect())
            .unwrap_or_default();
        v.sort();
        v
    };
    let (plain, _) = infer(&dir.path().join("plain.npy"), "off");
    assert!(files().is_empty(), "--prepared-cache off writes nothing");
    let (first, log) = infer(&dir.path().join("first.npy"), p(&cache));
    assert_eq!(first, plain, "written while building");
    assert!(log.contains("prepared weights written to"), "{log}");
    let kept = files();
    assert_eq!(kept.len(), 1, "one file, no temporary left: {kept:?}");
    assert!(kept[0].extension().is_some_and(|x| x == "p3dprep"));
    let size = std::fs::metadata(&kept[0]).unwrap().len();
    // With AMX, the packed Winograd and 1x1 operands of the test ResNet-101 (400 MB):
    // bf16x3 is 6 bytes per element, so more than the checkpoint's 338 MB. Without, the
    // float32 Winograd filters of its stride-1 3x3 layers (16/9 of those weights, 36/9 in
    // the F(4x4) layers) and the weights its 1x1 layers and the decoder's bottleneck use as
    // they are: 521 MB.
    let checkpoint = std::fs::metadata(weights()).unwrap().len();
    let least = if p3d_core::amx::available() {
        checkpoint
    } else {
        checkpoint * 3 / 2
    };
    assert!(
        size > least,
        "prepared file {size} bytes, checkpoint {checkpoint}"
    );
    let (second, log) = infer(&dir.path().join("second.npy"), p(&cache));
    assert_eq!(second, plain, "mapped");
    assert!(!log.contains("written"), "mapped, not written again: {log}");
    // A truncated file is not used (and is replaced).
    let f = std::fs::OpenOptions::new().write(true).open(&kept[0]).unwrap();
    f.set_len(size / 2).unwrap();
    drop(f);
    let (third, log) = infer(&dir.path().join("third.npy"), p(&cache));
    assert_eq!(third, plain, "after truncation");
    assert!(log.contains("prepared weights written to"), "{log}");
    // A cache that cannot be written is a warning, not a failure (/proc takes no folders).
    let (unwritable, log) = infer(&dir.path().join("unwritable.npy"), "/proc/p3d-no-cache");
    assert_eq!(unwritable, plain, "without a writable cache");
    assert!(log.contains("warning: prepared weights not kept"), "{log}");
    // The same operands, written in another order (the layers are built in parallel): the
    // index's offsets, and so its length, may differ by a few bytes.
    assert!(std::fs::metadata(&kept[0]).unwrap().len().abs_diff(size) < 4096);
}

/// `--timings` reports every phase as one JSON line on stderr, one entry per forward of
/// `--repeat`, whose output is the same depth as a single forward; `--repeat 0` is refused.
#[test]
fn timings_report_each_phase_and_repeat_keeps_the_depth() {
    let dir = tempfile::tempdir().unwrap();
    let img = dir.path().join("room.png");
    image(&img, 140, 106);
    // `env`: one variable set for this run (P3D_PROFILE).
    let infer_env = |out: &Path, extra: &[&str], env: (&str, &str)| {
        let mut args = vec![
            "infer",
            "--quiet",
            "--checkpoint",
            p(weights()),
            "--input",
            p(&img),
            "--out",
            p(out),
            "--prepared-cache",
            "off",
        ];
        args.extend_from_slice(extra);
        command().args(&args).env(env.0, env.1).output().unwrap()
    };
    let infer = |out: &Path, extra: &[&str]| infer_env(out, extra, ("P3D_PROFILE", "0"));
    let once = dir.path().join("once.npy");
    let o = infer(&once, &[]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    assert!(stderr(&o).is_empty(), "no timings unless asked: {}", stderr(&o));
    let thrice = dir.path().join("thrice.npy");
    let o = infer(&thrice, &["--repeat", "3", "--timings"]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    assert_eq!(std::fs::read(&thrice).unwrap(), std::fs::read(&once).unwrap());
    let line = stderr(&o);
    let t: serde_json::Value = serde_json::from_str(line.trim()).unwrap_or_else(|e| panic!("{e}: {line}"));
    let forwards = t["forwards"].as_array().unwrap();
    assert_eq!(forwards.len(), 3, "{t}");
    let wall = |v: &serde_json::Value| v["wall_s"].as_f64().unwrap();
    let mut inside = wall(&t["load"]) + wall(&t["decode"]) + wall(&t["write"]);
    for f in forwards {
        assert!(wall(f) > 0.0 && f["user_s"].as_f64().unwrap() >= 0.0, "{f}");
        assert!(f["minor_faults"].is_u64(), "{f}");
        inside += wall(f);
    }
    let total = wall(&t["total"]);
    assert!(
        inside <= total && total < inside + 1.0,
        "phases {inside} s of {total} s: {t}"
    );
    assert!(t.get("stages").is_none(), "stages only with P3D_PROFILE=1: {t}");
    // With P3D_PROFILE=1, each forward's stages: the decoder and encoder totals among
    // them, each within its forward's wall time.
    let profiled = dir.path().join("profiled.npy");
    let o = infer_env(&profiled, &["--repeat", "2", "--timings"], ("P3D_PROFILE", "1"));
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let line = stderr(&o);
    let t: serde_json::Value = serde_json::from_str(line.trim()).unwrap_or_else(|e| panic!("{e}: {line}"));
    let stages = t["stages"].as_array().unwrap_or_else(|| panic!("no stages: {t}"));
    assert_eq!(stages.len(), 2, "{t}");
    for (s, f) in stages.iter().zip(t["forwards"].as_array().unwrap()) {
        for key in ["decoder (total)", "encoder (total)"] {
            let secs = s[key].as_f64().unwrap_or_else(|| panic!("{key} missing: {s}"));
            assert!(secs > 0.0 && secs <= wall(f), "{key} {secs} s of a {f} forward");
        }
    }
    let o = infer(&dir.path().join("none.npy"), &["--repeat", "0"]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("--repeat"), "{}", stderr(&o));
}
