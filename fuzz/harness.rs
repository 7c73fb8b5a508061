//! The fuzz targets and the deterministic mutation driver behind them, shared by
//! `examples/fuzz.rs` (`make fuzz`: long runs) and `tests/fuzz.rs` (`make test`:
//! the regression corpus under `fixtures/fuzz/` and a quick sweep).
//!
//! Every target feeds bytes to one reader of untrusted files exactly as the
//! commands call it, through a file in a work folder where the reader takes a
//! path. Iteration `i` of a target is a pure function of (target, i): first a
//! deterministic schedule over every seed (truncation at every length step, bit
//! flips over the header, interesting bytes, oversize integer fields, hostile
//! numbers in text), then stacked random mutations (havoc, splices between
//! seeds) from a generator seeded by `i`. So `--from A --iters N` chunks add up
//! to the same run as one long run, and any iteration can be replayed.
#![allow(dead_code)]

use std::path::{Path, PathBuf};

#[path = "mutate.rs"]
mod mutate;
pub use mutate::*;
#[path = "prep_targets.rs"]
mod prep_targets;
use prep_targets::*;

/// One reader under test.
pub struct Target {
    pub name: &'static str,
    /// Seeds, built from `fixtures/` and from the library's own writers.
    pub seeds: fn(&Path) -> Vec<Vec<u8>>,
    /// Prepares the work folder once (fixed files of a layout).
    pub setup: fn(&Path),
    /// Runs the reader on one input: true when it read it (an error is fine,
    /// a panic is a finding; every seed must read).
    pub exec: fn(&Path, &[u8]) -> bool,
    /// Iterations of the quick sweep in `make test`: spread evenly over the
    /// first 10^6 of `make fuzz` (deterministic steps and havoc alike).
    pub quick: u64,
}

pub fn targets() -> Vec<Target> {
    vec![
        Target {
            name: "png16",
            seeds: seeds_png16,
            setup: no_setup,
            exec: exec_png16,
            quick: 20000,
        },
        Target {
            name: "png_rgb",
            seeds: seeds_png_rgb,
            setup: no_setup,
            exec: exec_png_rgb,
            quick: 15000,
        },
        Target {
            name: "kitti_submission",
            seeds: seeds_kitti_submission,
            setup: no_setup,
            exec: exec_kitti_submission,
            quick: 3000,
        },
        Target {
            name: "jpeg",
            seeds: seeds_jpeg,
            setup: no_setup,
            exec: exec_jpeg,
            quick: 6000,
        },
        Target {
            name: "npy",
            seeds: seeds_npy,
            setup: no_setup,
            exec: exec_npy,
            quick: 20000,
        },
        Target {
            name: "pfm",
            seeds: seeds_pfm,
            setup: no_setup,
            exec: exec_pfm,
            quick: 20000,
        },
        Target {
            name: "exr",
            seeds: seeds_exr,
            setup: no_setup,
            exec: exec_exr,
            quick: 10000,
        },
        Target {
            name: "safetensors",
            seeds: seeds_safetensors,
            setup: no_setup,
            exec: exec_safetensors,
            quick: 10000,
        },
        Target {
            name: "torch_zip",
            seeds: seeds_torch_zip,
            setup: no_setup,
            exec: exec_torch_zip,
            quick: 2000,
        },
        Target {
            name: "split_list",
            seeds: seeds_split_list,
            setup: setup_split_list,
            exec: exec_split_list,
            quick: 5000,
        },
        Target {
            name: "manifest_csv",
            seeds: seeds_manifest,
            setup: no_setup,
            exec: exec_manifest,
            quick: 5000,
        },
        Target {
            name: "eth3d_raw",
            seeds: seeds_eth3d_raw,
            setup: no_setup,
            exec: exec_eth3d_raw,
            quick: 4000,
        },
        Target {
            name: "eth3d_colmap",
            seeds: seeds_eth3d_colmap,
            setup: setup_eth3d,
            exec: exec_eth3d_colmap,
            quick: 4000,
        },
        Target {
            name: "sunrgbd",
            seeds: seeds_sunrgbd,
            setup: setup_sunrgbd,
            exec: exec_sunrgbd,
            quick: 3000,
        },
        Target {
            name: "scannet",
            seeds: seeds_scannet,
            setup: setup_scannet,
            exec: exec_scannet,
            quick: 2000,
        },
        Target {
            name: "diode",
            seeds: seeds_diode,
            setup: setup_diode,
            exec: exec_diode,
            quick: 3000,
        },
        Target {
            name: "ibims_mat",
            seeds: seeds_ibims_mat,
            setup: no_setup,
            exec: exec_ibims_mat,
            quick: 6000,
        },
        Target {
            name: "pnm",
            seeds: seeds_pnm,
            setup: no_setup,
            exec: exec_pnm,
            quick: 20000,
        },
        Target {
            name: "raw_listing",
            seeds: seeds_raw_listing,
            setup: no_setup,
            exec: exec_raw_listing,
            quick: 10000,
        },
        Target {
            name: "raw_zip",
            seeds: seeds_raw_zip,
            setup: no_setup,
            exec: exec_raw_zip,
            quick: 4000,
        },
        Target {
            name: "nyu_mat",
            seeds: seeds_nyu_mat,
            setup: no_setup,
            exec: exec_nyu_mat,
            quick: 600,
        },
        // KITTI raw (issue 37): monodepth2's gt_depths.npz and the pickle inside it.
        Target {
            name: "npz",
            seeds: seeds_npz,
            setup: no_setup,
            exec: exec_npz,
            quick: 10000,
        },
        Target {
            name: "numpy_pickle",
            seeds: seeds_numpy_pickle,
            setup: no_setup,
            exec: exec_numpy_pickle,
            quick: 20000,
        },
        // Past one machine (issue 35): the Evaluator's byte state (pickle,
        // state_dict, torch.distributed) and the shards' per-image CSVs.
        Target {
            name: "score_state",
            seeds: seeds_score_state,
            setup: no_setup,
            exec: exec_score_state,
            quick: 20000,
        },
        Target {
            name: "per_image_csv",
            seeds: seeds_per_image_csv,
            setup: no_setup,
            exec: exec_per_image_csv,
            quick: 10000,
        },
    ]
}

/// Two images' scores under nyu/bts with two depth bands (one image without
/// pixels in the second), as the library's writers store them.
fn scored_results() -> Vec<p3d_tools::eval::ProtocolResult> {
    use p3d_tools::eval::metrics::Metrics;
    use p3d_tools::eval::protocol::{protocol, Dataset, EvalConfig, Overrides};
    use p3d_tools::eval::{BandScore, ImageScore, ProtocolResult};
    let mut config =
        EvalConfig::resolve(protocol("bts").unwrap(), Dataset::Nyu, Overrides::default()).unwrap();
    config.bands = vec![(0.0, 2.0), (2.0, 10.0)];
    let score = |v: f64, second: bool| ImageScore {
        valid_pixels: 100,
        metrics: Metrics::from_values([v, v * 2.0, 0.3, 0.04, 0.05, 6.0, 0.9, 0.95, f64::NAN]),
        resized_from: Some((4, 5)),
        crop_off_size: true,
        gt_size: (480, 640),
        nan_reason: Some("why".into()),
        mean_gt_depth: Some(2.5),
        bands: vec![
            Some(BandScore {
                valid_pixels: 60,
                metrics: Metrics::from_values([v; 9]),
            }),
            second.then(|| BandScore {
                valid_pixels: 40,
                metrics: Metrics::from_values([-0.0; 9]),
            }),
        ],
        scale: Some(1.25),
    };
    vec![ProtocolResult {
        images: vec![
            ("a/00000".into(), score(0.1, true)),
            ("b/00001".into(), score(0.2, false)),
        ],
        ..ProtocolResult::new(config)
    }]
}

fn seeds_score_state(_: &Path) -> Vec<Vec<u8>> {
    use p3d_tools::eval::merge::ScoreSet;
    let results = scored_results();
    let mut set = ScoreSet::new(1);
    for (id, s) in &results[0].images {
        set.insert(id.clone(), vec![s.clone()]).unwrap();
    }
    vec![set.to_bytes(), ScoreSet::new(2).to_bytes()]
}

fn exec_score_state(_: &Path, data: &[u8]) -> bool {
    match p3d_tools::eval::merge::ScoreSet::from_bytes(data, "fuzz") {
        // What reads must write back to the same bytes.
        Ok(set) => {
            assert_eq!(set.to_bytes(), data, "a state that reads writes back the same");
            true
        }
        Err(_) => false,
    }
}

fn seeds_per_image_csv(dir: &Path) -> Vec<Vec<u8>> {
    let p = dir.join("seed.csv");
    p3d_tools::eval::report::write_per_image_csv(&p, &scored_results()).unwrap();
    vec![std::fs::read(&p).unwrap()]
}

fn exec_per_image_csv(dir: &Path, data: &[u8]) -> bool {
    let p = exec_file(dir, "scores.csv", data);
    let configs: Vec<_> = scored_results().into_iter().map(|r| r.config).collect();
    p3d_tools::eval::merge::read_per_image_csv(&[p.as_path()], &configs).is_ok()
}

pub fn target(name: &str) -> Option<Target> {
    targets().into_iter().find(|t| t.name == name)
}

/// The repository root (for fixtures).
pub fn repo_root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

// ---------------------------------------------------------------------------
// Seeds

fn fixture(rel: &str) -> Vec<u8> {
    let p = repo_root().join("fixtures").join(rel);
    std::fs::read(&p).unwrap_or_else(|e| panic!("seed {}: {e}", p.display()))
}

fn write_to_vec(path_ext: &str, dir: &Path, write: impl FnOnce(&Path)) -> Vec<u8> {
    let p = dir.join(format!("seed.{path_ext}"));
    write(&p);
    let bytes = std::fs::read(&p).expect("seed written");
    std::fs::remove_file(&p).ok();
    bytes
}

fn small_depth(w: usize, h: usize) -> p3d_tools::DepthMap {
    let data = (0..w * h)
        .map(|i| if i % 5 == 0 { 0.0 } else { 0.5 + i as f32 * 0.25 })
        .collect();
    p3d_tools::DepthMap::new(w, h, data).unwrap()
}

fn depth_file(dir: &Path, ext: &str, w: usize, h: usize) -> Vec<u8> {
    write_to_vec(ext, dir, |p| {
        p3d_tools::io::write_depth(p, &small_depth(w, h), p3d_tools::io::DepthScale::png(1000.0)).unwrap()
    })
}

fn small_rgb(w: u32, h: u32) -> image::RgbImage {
    image::RgbImage::from_fn(w, h, |x, y| {
        image::Rgb([(x * 40) as u8, (y * 50) as u8, ((x + y) * 20) as u8])
    })
}

fn rgb_file(dir: &Path, ext: &str, w: u32, h: u32) -> Vec<u8> {
    write_to_vec(ext, dir, |p| {
        p3d_tools::io::write_rgb(p, &small_rgb(w, h)).unwrap()
    })
}

fn seeds_png16(dir: &Path) -> Vec<Vec<u8>> {
    // Two larger files whose rows go through the wavefront of the fast
    // reader (Paeth rows) and its row-by-row path (a mix of filters).
    let banded = |filter: png::Filter| {
        let (w, h) = (24, 17);
        let mut out = Vec::new();
        let mut enc = png::Encoder::new(&mut out, w, h);
        enc.set_color(png::ColorType::Grayscale);
        enc.set_depth(png::BitDepth::Sixteen);
        enc.set_filter(filter);
        let samples: Vec<u8> = (0..w * h)
            .flat_map(|i| ((i % w) * 97 + (i / w) * 1301 + (i * i) % 13).to_be_bytes()[2..].to_vec())
            .collect();
        enc.write_header().unwrap().write_image_data(&samples).unwrap();
        out
    };
    vec![
        depth_file(dir, "png", 5, 4),
        depth_file(dir, "png", 1, 1),
        banded(png::Filter::Paeth),
        banded(png::Filter::Adaptive),
    ]
}

/// `data` with every chunk's CRC recomputed (as far as the chunk lengths make
/// sense), so that mutations reach the inflater and the unfiltering.
fn with_png_checksums_fixed(data: &[u8]) -> Vec<u8> {
    let mut file = data.to_vec();
    let mut pos = 8;
    while let Some(header) = file.get(pos..pos + 8) {
        let len = u32::from_be_bytes(header[..4].try_into().unwrap()) as usize;
        let Some(end) = pos
            .checked_add(12)
            .and_then(|e| e.checked_add(len))
            .filter(|&e| e <= file.len())
        else {
            break;
        };
        let crc = libdeflater::crc32(&file[pos + 4..end - 4]);
        file[end - 4..end].copy_from_slice(&crc.to_be_bytes());
        pos = end;
    }
    file
}

fn seeds_png_rgb(dir: &Path) -> Vec<Vec<u8>> {
    // An 8-bit RGB PNG, a gray PNG, and the 16-bit kind read_picture calls depth.
    let gray = write_to_vec("png", dir, |p| {
        image::GrayImage::from_fn(3, 2, |x, y| image::Luma([(x * 9 + y) as u8]))
            .save(p)
            .unwrap()
    });
    vec![rgb_file(dir, "png", 6, 4), gray, depth_file(dir, "png", 3, 2)]
}

fn seeds_jpeg(dir: &Path) -> Vec<Vec<u8>> {
    let small = rgb_file(dir, "jpg", 8, 8);
    let (w, h) = (16, 8);
    let rgb = small_rgb(w as u32, h as u32).into_raw();
    let turbo = p3d_tools::io::jpeg::encode_rgb_like_opencv(w, h, &rgb, 95).unwrap();
    vec![small, turbo]
}

fn seeds_npy(dir: &Path) -> Vec<Vec<u8>> {
    let mut f64_fortran = Vec::new();
    // A float64 Fortran-order H x W x 1 array, written by hand as numpy does.
    let header = "{'descr': '<f8', 'fortran_order': True, 'shape': (2, 3, 1), }";
    let mut h = header.to_string();
    let pad = 63 - (10 + h.len()) % 64;
    h.push_str(&" ".repeat(pad));
    h.push('\n');
    f64_fortran.extend_from_slice(b"\x93NUMPY\x01\x00");
    f64_fortran.extend_from_slice(&(h.len() as u16).to_le_bytes());
    f64_fortran.extend_from_slice(h.as_bytes());
    for v in 0..6 {
        f64_fortran.extend_from_slice(&(v as f64 * 1.5).to_le_bytes());
    }
    vec![depth_file(dir, "npy", 4, 3), f64_fortran]
}

fn seeds_pfm(dir: &Path) -> Vec<Vec<u8>> {
    let mut be = b"Pf\n3 2\n1.0\n".to_vec();
    for v in 0..6 {
        be.extend_from_slice(&(v as f32).to_be_bytes());
    }
    vec![depth_file(dir, "pfm", 4, 3), be]
}

fn seeds_exr(dir: &Path) -> Vec<Vec<u8>> {
    // The writer's own file (ZIP-compressed f32), and an uncompressed
    // two-channel f16 file with the depth in `Z`.
    let other = write_to_vec("exr", dir, |p| {
        use exr::prelude::*;
        let z: Vec<f16> = (0..12).map(|i| f16::from_f32(i as f32)).collect();
        let channels = vec![
            AnyChannel::new("R", FlatSamples::F16(z.clone())),
            AnyChannel::new("Z", FlatSamples::F16(z)),
        ];
        let layer = Layer::new(
            (4, 3),
            LayerAttributes::named("x"),
            Encoding::UNCOMPRESSED,
            AnyChannels::sort(SmallVec::from_vec(channels)),
        );
        Image::from_layer(layer).write().to_file(p).unwrap();
    });
    vec![depth_file(dir, "exr", 4, 3), other]
}

fn seeds_safetensors(_: &Path) -> Vec<Vec<u8>> {
    vec![fixture("model/plain_state_dict.expected.safetensors")]
}

fn seeds_torch_zip(_: &Path) -> Vec<Vec<u8>> {
    vec![
        fixture("model/plain_state_dict.pth"),
        fixture("model/lightning_like.ckpt"),
        // Adam state in storages the state dict does not use; a 21-character stem.
        fixture("model/trained_with_adam_e24.ckpt"),
    ]
}

fn seeds_split_list(_: &Path) -> Vec<Vec<u8>> {
    let kitti = b"2011_09_26/2011_09_26_drive_0002_sync/image_02/data/0000000069.png 2011_09_26_drive_0002_sync/proj_depth/groundtruth/image_02/0000000069.png 721.5377\n\
2011_09_26/2011_09_26_drive_0009_sync/image_02/data/0000000042.png None 721.5377\n"
        .to_vec();
    vec![fixture("nyu_extract/nyudepthv2_test_files_with_gt.txt"), kitti]
}

fn seeds_manifest(_: &Path) -> Vec<Vec<u8>> {
    vec![
        b"id,rgb,depth,fx,fy,cx,cy,depth_scale,max_depth,source\n\
scene0/00000,rgb/scene0/00000.png,depth/scene0/00000.png,518.85,519.46,325.58,253.73,1000,10,scannet\n\
scene0/00001,rgb/scene0/00001.png,depth/scene0/00001.png,518.85,519.46,325.58,253.73,,,scannet\n"
            .to_vec(),
        b"id,gt,pred\na/1,gt/1.png,pred/1.npy\n\"b,2\",gt/2.png,pred/2.png\n".to_vec(),
        b"id,rgb,depth,focal\nx,rgb/x.jpg,depth/x.png,518.8\n".to_vec(),
    ]
}

fn seeds_eth3d_raw(dir: &Path) -> Vec<Vec<u8>> {
    let raw: Vec<u8> = (0..12).flat_map(|i| (i as f32 * 0.5).to_le_bytes()).collect();
    let mut raw2: Vec<u8> = (0..48).flat_map(|i| (i as f32 * 0.25).to_le_bytes()).collect();
    raw2[..4].copy_from_slice(&f32::NAN.to_le_bytes());
    vec![
        join_files(&[&rgb_file(dir, "jpg", 4, 3), &raw]),
        join_files(&[&rgb_file(dir, "jpg", 8, 6), &raw2]),
    ]
}

fn seeds_eth3d_colmap(_: &Path) -> Vec<Vec<u8>> {
    let cameras = b"# Camera list\n0 PINHOLE 8 6 3.4 3.5 4.0 3.0\n1 SIMPLE_PINHOLE 4 3 2.0 2.0 1.5\n";
    let images = b"# Image list\n1 1 0 0 0 0 0 0 0 dslr_images_undistorted/a.JPG\n1.0 2.0 -1\n\
2 1 0 0 0 0 0 0 1 dslr_images_undistorted/b.JPG\n";
    vec![join_files(&[cameras, images])]
}

fn seeds_sunrgbd(dir: &Path) -> Vec<Vec<u8>> {
    let k = b"518.857901 0.000000 284.582449\n0.000000 519.469611 208.736166\n0.000000 0.000000 1.000000\n";
    vec![join_files(&[k, &depth_file(dir, "png", 4, 3)])]
}

fn seeds_scannet(dir: &Path) -> Vec<Vec<u8>> {
    let kd = b"577.590698 0.000000 318.905426 0.000000\n0.000000 578.729797 242.683609 0.000000\n0.000000 0.000000 1.000000 0.000000\n0.000000 0.000000 0.000000 1.000000\n";
    let kc = b"1169.621094 0.000000 646.295044 0.000000\n0.000000 1167.105103 489.927032 0.000000\n0.000000 0.000000 1.000000 0.000000\n0.000000 0.000000 0.000000 1.000000\n";
    vec![join_files(&[kd, kc, &depth_file(dir, "png", 4, 3)])]
}

fn mask_npy(h: usize, w: usize, descr: &str, values: &[u8]) -> Vec<u8> {
    let mut hd = format!("{{'descr': '{descr}', 'fortran_order': False, 'shape': ({h}, {w}), }}");
    let pad = 63 - (10 + hd.len()) % 64;
    hd.push_str(&" ".repeat(pad));
    hd.push('\n');
    let mut out = b"\x93NUMPY\x01\x00".to_vec();
    out.extend_from_slice(&(hd.len() as u16).to_le_bytes());
    out.extend_from_slice(hd.as_bytes());
    out.extend_from_slice(values);
    out
}

fn seeds_diode(dir: &Path) -> Vec<Vec<u8>> {
    let depth = depth_file(dir, "npy", 4, 3);
    let m_u8 = mask_npy(3, 4, "|u1", &[1, 1, 0, 1, 1, 1, 1, 0, 1, 1, 1, 1]);
    let m_f4: Vec<u8> = (0..12).flat_map(|i| ((i % 2) as f32).to_le_bytes()).collect();
    let m_f4 = mask_npy(3, 4, "<f4", &m_f4);
    vec![join_files(&[&depth, &m_u8]), join_files(&[&depth, &m_f4])]
}

/// A tiny labeled-set `.mat` (HDF5): images 2 x 3 x 4 x 3 (chunked, deflate),
/// depths float32 (chunked, deflate), rawDepths float64 (contiguous). In the
/// earliest file format, as MATLAB v7.3 writes it (superblock 0, symbol-table
/// groups with a local heap): HDF5 2.x would otherwise write superblock 2 and
/// compact links, which no labeled set has.
fn seeds_nyu_mat(dir: &Path) -> Vec<Vec<u8>> {
    let p = dir.join("seed.mat");
    {
        let (n, w, h) = (2usize, 4usize, 3usize);
        let file = hdf5::File::with_options()
            .with_fapl(|p| p.libver_earliest())
            .create(&p)
            .unwrap();
        let images: Vec<u8> = (0..n * 3 * w * h).map(|i| (i * 7) as u8).collect();
        file.new_dataset::<u8>()
            .chunk((1, 3, w, h))
            .deflate(3)
            .shape((n, 3, w, h))
            .create("images")
            .unwrap()
            .write_raw(&images)
            .unwrap();
        let depths: Vec<f32> = (0..n * w * h).map(|i| 1.0 + i as f32 * 0.1).collect();
        file.new_dataset::<f32>()
            .chunk((1, w, h))
            .deflate(3)
            .shape((n, w, h))
            .create("depths")
            .unwrap()
            .write_raw(&depths)
            .unwrap();
        let raw: Vec<f64> = (0..n * w * h).map(|i| (i % 3) as f64 * 0.7).collect();
        file.new_dataset::<f64>()
            .shape((n, w, h))
            .create("rawDepths")
            .unwrap()
            .write_raw(&raw)
            .unwrap();
    }
    let bytes = std::fs::read(&p).unwrap();
    std::fs::remove_file(&p).ok();
    vec![bytes]
}

// ---------------------------------------------------------------------------
// Layouts and executions

fn no_setup(_: &Path) {}

fn put(path: &Path, bytes: &[u8]) {
    std::fs::write(path, bytes).expect("write a fuzz input");
}

fn exec_file(dir: &Path, name: &str, data: &[u8]) -> PathBuf {
    let p = dir.join(name);
    put(&p, data);
    p
}

fn exec_png16(dir: &Path, data: &[u8]) -> bool {
    // Where the fast reader decodes a file, the png crate must decode it to
    // the same bits; with the checksums mended too, to get past them.
    for bytes in [data.to_vec(), with_png_checksums_fixed(data)] {
        if let Err(why) = p3d_tools::io::check_png16_fast_path(&bytes) {
            panic!("png16 fast path: {why}");
        }
    }
    let p = exec_file(dir, "input.png", data);
    p3d_tools::io::read_depth(&p, p3d_tools::io::DepthScale::png(1000.0)).is_ok()
}

/// `kitti-submission`'s per-file check: a good 1216x352 prediction, one
/// with a saturated pixel, an 8-bit one and one of the wrong size.
fn seeds_kitti_submission(_dir: &Path) -> Vec<Vec<u8>> {
    let png = |w: u32, h: u32, bits: png::BitDepth, value: &dyn Fn(u32) -> u16| {
        let samples: Vec<u8> = (0..w * h)
            .flat_map(|i| match bits {
                png::BitDepth::Sixteen => value(i).to_be_bytes().to_vec(),
                _ => vec![value(i) as u8],
            })
            .collect();
        let mut out = Vec::new();
        let mut enc = png::Encoder::new(&mut out, w, h);
        enc.set_color(png::ColorType::Grayscale);
        enc.set_depth(bits);
        enc.write_header().unwrap().write_image_data(&samples).unwrap();
        out
    };
    let (w, h) = (p3d_tools::submission::WIDTH, p3d_tools::submission::HEIGHT);
    vec![
        png(w, h, png::BitDepth::Sixteen, &|i| 2560 + (i % 1216 / 64) as u16),
        png(w, h, png::BitDepth::Sixteen, &|i| {
            if i == 5 {
                65535
            } else {
                3000
            }
        }),
        png(w, h, png::BitDepth::Eight, &|i| (i % 200) as u16),
        png(7, 5, png::BitDepth::Sixteen, &|i| i as u16),
    ]
}

fn exec_kitti_submission(dir: &Path, data: &[u8]) -> bool {
    use p3d_tools::submission::{check_file, check_png, Problem};
    let read = |found: &[(Problem, Option<String>)]| !found.iter().any(|(k, _)| *k == Problem::Unreadable);
    let in_memory = read(&check_png(std::io::Cursor::new(data)));
    let p = exec_file(dir, "0000000000.png", data);
    assert_eq!(read(&check_file(&p)), in_memory, "the file and the bytes agree");
    in_memory
}

fn exec_png_rgb(dir: &Path, data: &[u8]) -> bool {
    let p = exec_file(dir, "input.png", data);
    let a = p3d_tools::io::read_rgb(&p).is_ok();
    p3d_tools::io::read_picture(&p, p3d_tools::io::DepthScale::png(1000.0)).is_ok() && a
}

fn exec_jpeg(dir: &Path, data: &[u8]) -> bool {
    let p = exec_file(dir, "input.jpg", data);
    let a = p3d_tools::io::read_rgb(&p).is_ok();
    let b = image::image_dimensions(&p).is_ok();
    p3d_tools::io::jpeg::decode_rgb(data).is_ok() && a && b
}

fn exec_npy(dir: &Path, data: &[u8]) -> bool {
    let p = exec_file(dir, "input.npy", data);
    p3d_tools::io::read_depth(&p, p3d_tools::io::DepthScale::png(1000.0)).is_ok()
}

fn exec_pfm(dir: &Path, data: &[u8]) -> bool {
    let p = exec_file(dir, "input.pfm", data);
    p3d_tools::io::read_depth(&p, p3d_tools::io::DepthScale::png(1000.0)).is_ok()
}

fn exec_exr(dir: &Path, data: &[u8]) -> bool {
    let p = exec_file(dir, "input.exr", data);
    p3d_tools::io::read_depth(&p, p3d_tools::io::DepthScale::png(1000.0)).is_ok()
}

fn exec_safetensors(dir: &Path, data: &[u8]) -> bool {
    let p = exec_file(dir, "input.safetensors", data);
    p3d_core::weights::read_state_dict(&p).is_ok()
}

fn exec_torch_zip(dir: &Path, data: &[u8]) -> bool {
    let p = exec_file(dir, "input.pth", data);
    p3d_core::weights::read_state_dict(&p).is_ok()
}

fn setup_split_list(dir: &Path) {
    std::fs::create_dir_all(dir.join("gt")).unwrap();
    std::fs::create_dir_all(dir.join("pred")).unwrap();
}

fn exec_split_list(dir: &Path, data: &[u8]) -> bool {
    let p = exec_file(dir, "list.txt", data);
    let a = p3d_tools::batch::read_list(&p).is_ok();
    // Pairing checks that files exist; none do here, so only the parse counts.
    let _ = p3d_tools::eval::pairs::pair_from_list(&p, Some(&dir.join("gt")), Some(&dir.join("pred")));
    a
}

fn exec_manifest(dir: &Path, data: &[u8]) -> bool {
    let p = exec_file(dir, "manifest.csv", data);
    let a = p3d_tools::prep::adapt::manifest::read_manifest(&p).is_ok();
    let b = p3d_tools::batch::read_list(&p).is_ok();
    let c = p3d_tools::eval::pairs::pair_from_list(&p, None, None).is_ok();
    a || b || c
}

fn exec_eth3d_raw(dir: &Path, data: &[u8]) -> bool {
    // The depth's size comes from the image header, as `adapt eth3d` reads it.
    let f = split_files(data, 2);
    let rgb = exec_file(dir, "image.JPG", f[0]);
    let depth = exec_file(dir, "depth.JPG", f[1]);
    let item = p3d_tools::prep::adapt::Item {
        id: "s/a".into(),
        rgb,
        depth,
        ..Default::default()
    };
    p3d_tools::prep::adapt::eth3d::load(&Default::default(), &item).is_ok()
}

fn opts(root: &Path) -> p3d_tools::prep::adapt::Options {
    p3d_tools::prep::adapt::Options {
        root: root.to_path_buf(),
        ..Default::default()
    }
}

/// Discovers a layout and loads every item it finds: true when all of it read.
fn discover_and_load(
    source: p3d_tools::prep::adapt::Source,
    root: &Path,
    load: fn(
        &p3d_tools::prep::adapt::Options,
        &p3d_tools::prep::adapt::Item,
    ) -> Result<p3d_tools::prep::adapt::Frame, String>,
) -> bool {
    let o = opts(root);
    match p3d_tools::prep::adapt::discover(source, &o) {
        Ok(d) => {
            let mut ok = d.failed.is_empty() && !d.items.is_empty();
            for item in d.items.iter().take(4) {
                ok &= load(&o, item).is_ok();
            }
            ok
        }
        Err(_) => false,
    }
}

fn setup_eth3d(dir: &Path) {
    let scene = dir.join("eth3d/s");
    std::fs::create_dir_all(scene.join("dslr_calibration_undistorted")).unwrap();
    std::fs::create_dir_all(scene.join("images/dslr_images_undistorted")).unwrap();
    std::fs::create_dir_all(scene.join("ground_truth_depth/dslr_images")).unwrap();
    for (name, w, h) in [("a.JPG", 8, 6), ("b.JPG", 4, 3)] {
        small_rgb(w, h)
            .save_with_format(
                scene.join("images/dslr_images_undistorted").join(name),
                image::ImageFormat::Jpeg,
            )
            .unwrap();
        let raw: Vec<u8> = (0..w * h).flat_map(|i| (i as f32).to_le_bytes()).collect();
        put(&scene.join("ground_truth_depth/dslr_images").join(name), &raw);
    }
}

fn exec_eth3d_colmap(dir: &Path, data: &[u8]) -> bool {
    let f = split_files(data, 2);
    let calib = dir.join("eth3d/s/dslr_calibration_undistorted");
    put(&calib.join("cameras.txt"), f[0]);
    put(&calib.join("images.txt"), f[1]);
    discover_and_load(
        p3d_tools::prep::adapt::Source::Eth3d,
        &dir.join("eth3d"),
        p3d_tools::prep::adapt::eth3d::load,
    )
}

fn setup_sunrgbd(dir: &Path) {
    let scene = dir.join("sun/kv1/NYUdata/NYU0001");
    std::fs::create_dir_all(scene.join("image")).unwrap();
    std::fs::create_dir_all(scene.join("depth")).unwrap();
    small_rgb(4, 3).save(scene.join("image/NYU0001.jpg")).unwrap();
}

fn exec_sunrgbd(dir: &Path, data: &[u8]) -> bool {
    let f = split_files(data, 2);
    let scene = dir.join("sun/kv1/NYUdata/NYU0001");
    put(&scene.join("intrinsics.txt"), f[0]);
    put(&scene.join("depth/NYU0001.png"), f[1]);
    discover_and_load(
        p3d_tools::prep::adapt::Source::Sunrgbd,
        &dir.join("sun"),
        p3d_tools::prep::adapt::sunrgbd::load,
    )
}

fn setup_scannet(dir: &Path) {
    let scene = dir.join("scannet/scene0000_00");
    for sub in ["color", "depth", "intrinsic"] {
        std::fs::create_dir_all(scene.join(sub)).unwrap();
    }
    small_rgb(6, 5).save(scene.join("color/0.jpg")).unwrap();
}

fn exec_scannet(dir: &Path, data: &[u8]) -> bool {
    let f = split_files(data, 3);
    let scene = dir.join("scannet/scene0000_00");
    put(&scene.join("intrinsic/intrinsic_depth.txt"), f[0]);
    put(&scene.join("intrinsic/intrinsic_color.txt"), f[1]);
    put(&scene.join("depth/0.png"), f[2]);
    discover_and_load(
        p3d_tools::prep::adapt::Source::Scannet,
        &dir.join("scannet"),
        p3d_tools::prep::adapt::scannet::load,
    )
}

fn setup_diode(dir: &Path) {
    let scan = dir.join("diode/val/indoors/scene_00019/scan_00183");
    std::fs::create_dir_all(&scan).unwrap();
    small_rgb(4, 3).save(scan.join("a.png")).unwrap();
}

fn exec_diode(dir: &Path, data: &[u8]) -> bool {
    let f = split_files(data, 2);
    let scan = dir.join("diode/val/indoors/scene_00019/scan_00183");
    put(&scan.join("a_depth.npy"), f[0]);
    put(&scan.join("a_depth_mask.npy"), f[1]);
    discover_and_load(
        p3d_tools::prep::adapt::Source::Diode,
        &dir.join("diode"),
        p3d_tools::prep::adapt::diode::load,
    )
}

/// iBims-1 ground truth (MAT v5 through `io::mat`, then every field check of
/// `Scene::read`): a 6x8 scene with one wall, written compressed and plain.
fn seeds_ibims_mat(dir: &Path) -> Vec<Vec<u8>> {
    use p3d_tools::io::mat::{write_mat, MatClass, MatData, Matrix, WriteValue};
    let (h, w) = (6usize, 8usize);
    let n = h * w;
    let m = |dims: Vec<usize>, data: MatData| Matrix::new(dims, data).expect("consistent dims");
    let logical = |v: Vec<u8>| Matrix {
        class: MatClass::Logical,
        ..m(vec![h, w], MatData::U8(v))
    };
    let fields: Vec<(&str, Matrix)> = vec![
        (
            "rgb",
            m(vec![h, w, 3], MatData::U8((0..n * 3).map(|i| i as u8).collect())),
        ),
        (
            "depth",
            m(
                vec![h, w],
                MatData::F32((0..n).map(|i| 1.0 + i as f32 / 64.0).collect()),
            ),
        ),
        ("edges", logical((0..n).map(|i| (i % w == 4) as u8).collect())),
        (
            "calib",
            m(
                vec![3, 3],
                MatData::F64(vec![5.0, 0.0, 0.0, 0.0, 5.0, 0.0, 4.5, 3.5, 1.0]),
            ),
        ),
        ("mask_invalid", logical(vec![1; n])),
        ("mask_transp", logical(vec![1; n])),
        (
            "mask_wall",
            m(
                vec![h, w],
                MatData::U8((0..n).map(|i| (i % w < 3) as u8).collect()),
            ),
        ),
        (
            "mask_wall_paras",
            m(
                vec![1, 7],
                MatData::F64(vec![0.0, 2.0, 0.0, -2.0, 0.0, -1.0, 0.0]),
            ),
        ),
        ("mask_table", m(vec![h, w], MatData::U8(vec![0; n]))),
        ("mask_table_paras", m(vec![0, 0], MatData::F64(vec![]))),
        ("mask_floor", m(vec![h, w], MatData::U8(vec![0; n]))),
        ("mask_floor_paras", m(vec![0, 0], MatData::F64(vec![]))),
    ];
    let refs: Vec<(&str, &Matrix)> = fields.iter().map(|(f, m)| (*f, m)).collect();
    [true, false]
        .into_iter()
        .map(|compress| {
            let p = dir.join(format!("seed_{compress}.mat"));
            write_mat(&p, &[("data", WriteValue::Struct(refs.clone()))], compress).expect("seed written");
            std::fs::read(&p).expect("seed read back")
        })
        .collect()
}

fn exec_ibims_mat(dir: &Path, data: &[u8]) -> bool {
    let p = exec_file(dir, "input.mat", data);
    p3d_tools::eval::ibims::scene::Scene::read(&p).is_ok()
}

fn exec_nyu_mat(dir: &Path, data: &[u8]) -> bool {
    use p3d_tools::prep::nyu::{DepthKind, LabeledSet};
    let p = exec_file(dir, "input.mat", data);
    let Ok(set) = LabeledSet::open(&p) else {
        return false;
    };
    let mut ok = true;
    let last = set.frame_count().clamp(1, 2);
    for k in [1, last] {
        ok &= set.read_rgb(k).is_ok();
        for kind in [DepthKind::Filled, DepthKind::Raw] {
            ok &= set.check_depth(kind).is_ok();
            ok &= set.read_depth(k, kind).is_ok();
            ok &= set.read_depth_mm(k, kind).is_ok();
        }
        ok &= set.read_bts_depth_mm(k).is_ok();
    }
    // The seed has no sceneTypes (the flat layout does without).
    let _ = set.scene_types();
    ok
}

/// Runs one input, turning a panic into its message.
pub fn run_one(t: &Target, dir: &Path, data: &[u8]) -> Result<bool, String> {
    std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| (t.exec)(dir, data))).map_err(|e| {
        e.downcast_ref::<String>()
            .cloned()
            .or_else(|| e.downcast_ref::<&str>().map(|s| s.to_string()))
            .unwrap_or_else(|| "panic".into())
    })
}

/// The regression cases of a target: every file under `fixtures/fuzz/<name>/`.
pub fn corpus(name: &str) -> Vec<PathBuf> {
    let dir = repo_root().join("fixtures/fuzz").join(name);
    let mut out: Vec<PathBuf> = std::fs::read_dir(&dir)
        .map(|rd| {
            rd.filter_map(|e| e.ok())
                .map(|e| e.path())
                .filter(|p| p.is_file())
                .collect()
        })
        .unwrap_or_default();
    out.sort();
    out
}
