//! Small HDF5 files laid out like nyu_depth_v2_labeled.mat (MATLAB v7.3: a
//! 512-byte user block, then HDF5 with every MATLAB dimension reversed),
//! written with the hdf5 crate, and the checks on what `nyu extract` makes of
//! them: shared by `nyu_extract.rs` (`--layout flat`, bad files) and
//! `nyu_extract_bts.rs` (`--layout bts`).
#![allow(dead_code)]
use crate::common::stderr;
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::sync::RwLock;

/// The HDF5 library opens files without close-on-exec and locks them: a binary
/// started by one test while another test is writing its .mat would inherit
/// that file's lock and make the other test's run fail with "unable to lock
/// file". Files are written under the write lock, binaries started under the
/// read lock.
pub static FORK: RwLock<()> = RwLock::new(());

pub fn run(args: &[&str]) -> Output {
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

pub const W: usize = 640;
pub const H: usize = 480;

/// MATLAB's images(row, col, ch, k), 1-based k: distinct per row, column, channel
/// and frame, so a transposed or mirrored frame cannot pass.
pub fn rgb_value(k: usize, ch: usize, row: usize, col: usize) -> u8 {
    ((row * 7 + col * 13 + ch * 50 + k * 91) % 256) as u8
}

/// MATLAB's depths(row, col, k) in metres, with hand-picked rounding cases in column 0.
pub fn filled_value(k: usize, row: usize, col: usize) -> f64 {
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
pub fn raw_value(k: usize, row: usize, col: usize) -> f64 {
    match (row + 2 * col + k) % 5 {
        0 => 0.0,
        _ => filled_value(k, row, col) + 0.25,
    }
}

/// The expected PNG value: round(m * 1000) of the stored (float32 or float64) metres.
pub fn mm(m: f64) -> u16 {
    let v = (m * 1000.0).round();
    if v.is_nan() || v <= 0.0 {
        0
    } else {
        v.min(65535.0) as u16
    }
}

#[derive(Clone, Copy, PartialEq)]
pub enum Float {
    F32,
    F64,
}

pub struct Layout {
    pub frames: usize,
    pub width: usize,
    pub height: usize,
    pub images: bool,
    pub depths: bool,
    pub raw: bool,
    pub float: Float,
    /// `sceneTypes`, one per frame (MATLAB cell of char arrays); `None`: no such dataset.
    pub scenes: Option<Vec<String>>,
}

impl Layout {
    pub fn labeled(frames: usize) -> Self {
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
pub fn scene_of(k: usize) -> String {
    ["office", "kitchen", "living_room"][k % 3].to_string()
}

/// Writes a MATLAB-v7.3-like file: HDF5 after a 512-byte user block that starts
/// with MATLAB's text header, in the earliest file format (superblock 0,
/// symbol-table groups; HDF5 2.x's default is superblock 2); chunked, deflated
/// datasets as MATLAB writes them.
pub fn write_mat(path: &Path, l: &Layout) {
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

pub fn tmp() -> tempfile::TempDir {
    tempfile::tempdir().unwrap()
}

pub fn mat(dir: &Path, l: &Layout) -> PathBuf {
    let p = dir.join("labeled.mat");
    write_mat(&p, l);
    p
}

/// Runs `nyu extract MAT --out OUT ARGS... --quiet`, asserting the exit code; returns stderr.
pub fn extract(mat: &Path, out: &Path, args: &[&str], code: i32) -> String {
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

pub fn read_rgb(path: &Path) -> image::RgbImage {
    match image::open(path).unwrap_or_else(|e| panic!("{}: {e}", path.display())) {
        image::DynamicImage::ImageRgb8(img) => img,
        other => panic!("{}: not 8-bit RGB but {:?}", path.display(), other.color()),
    }
}

pub fn read_u16(path: &Path) -> image::ImageBuffer<image::Luma<u16>, Vec<u16>> {
    match image::open(path).unwrap_or_else(|e| panic!("{}: {e}", path.display())) {
        image::DynamicImage::ImageLuma16(img) => img,
        other => panic!("{}: not 16-bit gray but {:?}", path.display(), other.color()),
    }
}

pub fn check_rgb(path: &Path, k: usize) {
    let img = read_rgb(path);
    assert_eq!(img.dimensions(), (W as u32, H as u32), "{}", path.display());
    for (col, row, px) in img.enumerate_pixels() {
        let (row, col) = (row as usize, col as usize);
        let want = [0, 1, 2].map(|ch| rgb_value(k, ch, row, col));
        assert_eq!(px.0, want, "{} frame {k} at row {row} col {col}", path.display());
    }
}

pub fn check_depth(path: &Path, k: usize, value: fn(usize, usize, usize) -> f64, float: Float) {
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

pub fn lines(path: &Path) -> Vec<String> {
    std::fs::read_to_string(path)
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
        .lines()
        .map(str::to_string)
        .collect()
}

pub fn pngs(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.ends_with(".png"))
        .collect();
    v.sort();
    v
}
