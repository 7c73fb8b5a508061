//! Benchmark uploads: the KITTI online depth-prediction benchmark (issue 26).
//! [`check_dir`] checks a folder of predictions for what the evaluation server
//! checks, so that none of a researcher's few uploads is spent on a file that
//! is misnamed, 8-bit or clipped; [`write_zip`] writes the upload, atomically,
//! once nothing is wrong.
//!
//! The server's test set (the devkit's `test_depth_prediction_anonymous`) is
//! 500 frames, `0000000000.png` .. `0000000499.png`, each a 16-bit grayscale
//! PNG of 1216 x 352 holding depth x 256 (0: no prediction), so depths run
//! from 0 to 255.99 m and a pixel at 65535 is a prediction that was clipped.
//!
//! ```no_run
//! use p3d_tools::submission::{check_dir, write_zip, Names};
//! use std::path::Path;
//!
//! let check = check_dir(Path::new("pred/kitti_test"), Names::Test, true)?;
//! if check.is_ok() {
//!     let bytes = write_zip(&check, Path::new("submission.zip"), true)?;
//!     println!("{} files, {bytes} bytes", check.files.len());
//! } else {
//!     for (problem, findings) in &check.problems {
//!         println!("{}: {}", problem.key(), findings.len());
//!     }
//! }
//! # Ok::<(), p3d_tools::Error>(())
//! ```
use crate::error::{Error, Result};
use rayon::prelude::*;
use std::collections::BTreeMap;
use std::io::{BufReader, Read};
use std::path::{Path, PathBuf};

/// The number of frames in the KITTI depth-prediction test set.
pub const TEST_FILES: usize = 500;
/// The width and height of every frame the server scores.
pub const WIDTH: u32 = 1216;
pub const HEIGHT: u32 = 352;
/// The stored value of a saturated (clipped) pixel: 255.99 m at the scale 256.
pub const SATURATED: u16 = u16::MAX;
/// No 1216 x 352 depth PNG needs more than this (uncompressed it is 0.86 MB):
/// larger files are refused before anything is read.
const MAX_FILE_BYTES: u64 = 16 << 20;

/// The test-set file names, in order: `0000000000.png` .. `0000000499.png`.
pub fn test_names() -> Vec<String> {
    (0..TEST_FILES).map(|i| format!("{i:010}.png")).collect()
}

/// Which file names the folder must hold.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Names {
    /// Exactly the 500 test-set names; anything else is a problem.
    Test,
    /// Any `*.png` names (e.g. the 1000 of `val_selection_cropped`); only the
    /// per-file checks apply, and other files are left out of the zip.
    Any,
}

/// One kind of problem the server would refuse or mis-score.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Problem {
    Missing,
    Unexpected,
    Unreadable,
    Not16Bit,
    NotGrayscale,
    WrongSize,
    AllZero,
    Saturated,
}

impl Problem {
    pub const ALL: [Problem; 8] = [
        Problem::Missing,
        Problem::Unexpected,
        Problem::Unreadable,
        Problem::Not16Bit,
        Problem::NotGrayscale,
        Problem::WrongSize,
        Problem::AllZero,
        Problem::Saturated,
    ];

    /// The kind's name in messages and in `--json`.
    pub fn key(self) -> &'static str {
        match self {
            Problem::Missing => "missing",
            Problem::Unexpected => "unexpected",
            Problem::Unreadable => "unreadable",
            Problem::Not16Bit => "not-16-bit",
            Problem::NotGrayscale => "not-grayscale",
            Problem::WrongSize => "wrong-size",
            Problem::AllZero => "all-zero",
            Problem::Saturated => "saturated",
        }
    }

    /// What the kind means, for people.
    pub fn meaning(self) -> &'static str {
        match self {
            Problem::Missing => "test-set names with no file",
            Problem::Unexpected => "files or folders not among the 500 test-set names",
            Problem::Unreadable => "not a readable PNG",
            Problem::Not16Bit => "not 16 bits per sample (the server reads depth x 256 from 16 bits)",
            Problem::NotGrayscale => "not single-channel grayscale (RGB, palette or alpha)",
            Problem::WrongSize => "not 1216 x 352",
            Problem::AllZero => "every pixel 0 (no prediction at all)",
            Problem::Saturated => "pixels at 65535, i.e. depth clipped at 255.99 m",
        }
    }
}

/// One file's problem of one kind, with what was found (e.g. `640x480`).
#[derive(Clone, Debug, PartialEq, Eq, serde::Serialize)]
pub struct Finding {
    pub file: String,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub detail: Option<String>,
}

/// What [`check_dir`] found.
#[derive(Debug)]
pub struct Check {
    pub dir: PathBuf,
    pub names: Names,
    /// The files checked, sorted: what the zip holds when nothing is wrong.
    pub files: Vec<String>,
    /// With [`Names::Any`]: the entries that are not `*.png` files, left out.
    pub ignored: Vec<String>,
    /// The problems by kind, each list in file-name order; no empty lists.
    pub problems: BTreeMap<Problem, Vec<Finding>>,
}

impl Check {
    /// Whether the folder is fit to upload.
    pub fn is_ok(&self) -> bool {
        self.problems.is_empty()
    }

    /// Findings of all kinds together (a file may have several).
    pub fn problem_count(&self) -> usize {
        self.problems.values().map(Vec::len).sum()
    }

    /// The report as one JSON object: every kind with its count (0 too) and
    /// every file, so that scripts can ask for `.problems.saturated.count`.
    pub fn to_json(&self) -> serde_json::Value {
        let mut problems = serde_json::Map::new();
        for kind in Problem::ALL {
            let found = self.problems.get(&kind).map(Vec::as_slice).unwrap_or(&[]);
            problems.insert(
                kind.key().into(),
                serde_json::json!({"count": found.len(), "meaning": kind.meaning(), "files": found}),
            );
        }
        serde_json::json!({
            "dir": self.dir.display().to_string(),
            "names": self.names,
            "checked": self.files.len(),
            "ignored": self.ignored,
            "ok": self.is_ok(),
            "problem_count": self.problem_count(),
            "problems": problems,
        })
    }
}

/// Checks every file of `dir` (its top level; names starting with `.` are
/// passed over, as every folder listing in this crate does) in parallel, with
/// a progress bar unless `quiet`. `Err` only when `dir` cannot be listed, or
/// holds no PNG with [`Names::Any`]; everything wrong with the files is in
/// [`Check::problems`].
pub fn check_dir(dir: &Path, names: Names, quiet: bool) -> Result<Check> {
    if !dir.is_dir() {
        return Err(match std::fs::metadata(dir) {
            Err(e) => Error::io(dir, e),
            Ok(_) => Error::format(dir, "not a folder; give the folder of prediction PNGs"),
        });
    }
    let mut entries: Vec<(String, bool)> = Vec::new();
    for entry in std::fs::read_dir(dir).map_err(|e| Error::io(dir, e))? {
        let entry = entry.map_err(|e| Error::io(dir, e))?;
        let name = entry.file_name().to_string_lossy().into_owned();
        if !name.starts_with('.') {
            entries.push((name, entry.path().is_dir()));
        }
    }
    entries.sort();
    let mut problems: BTreeMap<Problem, Vec<Finding>> = BTreeMap::new();
    let mut add = |kind: Problem, file: String, detail: Option<String>| {
        problems.entry(kind).or_default().push(Finding { file, detail });
    };
    let mut files = Vec::new();
    let mut ignored = Vec::new();
    match names {
        Names::Test => {
            let expected = test_names();
            let wanted: std::collections::HashSet<&str> = expected.iter().map(String::as_str).collect();
            let present: std::collections::HashSet<&str> = entries.iter().map(|(n, _)| n.as_str()).collect();
            for name in &expected {
                if !present.contains(name.as_str()) {
                    add(Problem::Missing, name.clone(), None);
                }
            }
            for (name, is_dir) in &entries {
                if !wanted.contains(name.as_str()) {
                    add(
                        Problem::Unexpected,
                        name.clone(),
                        is_dir.then(|| "a folder".to_string()),
                    );
                } else {
                    files.push(name.clone());
                }
            }
        }
        Names::Any => {
            for (name, is_dir) in &entries {
                let png = Path::new(name)
                    .extension()
                    .is_some_and(|e| e.eq_ignore_ascii_case("png"));
                if png && !is_dir {
                    files.push(name.clone());
                } else {
                    ignored.push(name.clone());
                }
            }
            if files.is_empty() {
                return Err(Error::format(dir, "no .png files in this folder"));
            }
        }
    }
    let bar = crate::progress::bar(files.len(), "kitti-submission", quiet);
    let found: Vec<Vec<(Problem, Option<String>)>> = files
        .par_iter()
        .map(|name| {
            let r = check_file(&dir.join(name));
            bar.inc(1);
            r
        })
        .collect();
    bar.finish_and_clear();
    for (name, file_problems) in files.iter().zip(found) {
        for (kind, detail) in file_problems {
            add(kind, name.clone(), detail);
        }
    }
    Ok(Check {
        dir: dir.to_path_buf(),
        names,
        files,
        ignored,
        problems,
    })
}

/// The problems of one prediction file; none when it is fit to upload.
pub fn check_file(path: &Path) -> Vec<(Problem, Option<String>)> {
    let unreadable = |why: String| vec![(Problem::Unreadable, Some(why))];
    let meta = match std::fs::metadata(path) {
        Ok(m) => m,
        Err(e) => return unreadable(e.to_string()),
    };
    if meta.is_dir() {
        return unreadable("a folder, not a file".into());
    }
    if meta.len() > MAX_FILE_BYTES {
        return unreadable(format!(
            "{} bytes, more than any 1216x352 depth PNG needs ({MAX_FILE_BYTES})",
            meta.len()
        ));
    }
    match std::fs::File::open(path) {
        Ok(f) => check_png(BufReader::new(f)),
        Err(e) => unreadable(e.to_string()),
    }
}

/// [`check_file`] on a PNG being read: the header's bit depth, colour type
/// and size are checked before the image is decoded (and before memory is
/// taken for it); only a 16-bit grayscale 1216 x 352 file is decoded, to find
/// all-zero and saturated files.
pub fn check_png<R: std::io::BufRead + std::io::Seek>(reader: R) -> Vec<(Problem, Option<String>)> {
    let unreadable = |e: png::DecodingError| vec![(Problem::Unreadable, Some(e.to_string()))];
    let mut decoder = png::Decoder::new(reader);
    decoder.set_transformations(png::Transformations::IDENTITY);
    let mut png = match decoder.read_info() {
        Ok(r) => r,
        Err(e) => return unreadable(e),
    };
    let info = png.info();
    let mut problems = Vec::new();
    if info.bit_depth != png::BitDepth::Sixteen {
        problems.push((Problem::Not16Bit, Some(format!("{}-bit", info.bit_depth as u8))));
    }
    if info.color_type != png::ColorType::Grayscale {
        problems.push((Problem::NotGrayscale, Some(format!("{:?}", info.color_type))));
    }
    if (info.width, info.height) != (WIDTH, HEIGHT) {
        problems.push((
            Problem::WrongSize,
            Some(format!("{}x{}", info.width, info.height)),
        ));
    }
    if !problems.is_empty() {
        return problems;
    }
    // 16-bit grayscale of the checked size: 856 kB, big-endian samples.
    let mut buf = vec![0u8; WIDTH as usize * HEIGHT as usize * 2];
    if let Err(e) = png.next_frame(&mut buf) {
        return unreadable(e);
    }
    let (mut zeros, mut saturated) = (0usize, 0usize);
    for b in buf.chunks_exact(2) {
        match u16::from_be_bytes([b[0], b[1]]) {
            0 => zeros += 1,
            SATURATED => saturated += 1,
            _ => {}
        }
    }
    if zeros == buf.len() / 2 {
        problems.push((Problem::AllZero, None));
    }
    if saturated > 0 {
        let s = if saturated == 1 { "" } else { "s" };
        problems.push((Problem::Saturated, Some(format!("{saturated} pixel{s} at 65535"))));
    }
    problems
}

/// Writes the zip of a folder that passed [`check_dir`]: its files at the
/// zip's root (no folder), stored (they are deflate streams already, so
/// deflating again gains nothing), in name order, through the atomic writer:
/// `out` appears whole or not at all, and an existing `out` is replaced only
/// once the new zip is complete. Returns the zip's size in bytes. Refuses a
/// check that found problems, so that no zip of a bad folder is written.
pub fn write_zip(check: &Check, out: &Path, quiet: bool) -> Result<u64> {
    if !check.is_ok() {
        return Err(Error::Invalid(format!(
            "{}: {} problems found; no zip written",
            check.dir.display(),
            check.problem_count()
        )));
    }
    let options = zip::write::SimpleFileOptions::default()
        .compression_method(zip::CompressionMethod::Stored)
        .unix_permissions(0o644);
    let bar = crate::progress::bar(check.files.len(), "kitti-submission: zip", quiet);
    let written = crate::io::write_atomically(out, |f| {
        let mut zip = zip::ZipWriter::new(f);
        for name in &check.files {
            let path = check.dir.join(name);
            let named = |e: std::io::Error| std::io::Error::new(e.kind(), format!("{}: {e}", path.display()));
            let mut file = std::fs::File::open(&path).map_err(named)?;
            zip.start_file(name.as_str(), options)
                .map_err(std::io::Error::other)?;
            // Streamed, never more than the size checked: a file that grew
            // since the check is an error, not a bigger allocation.
            let copied = std::io::copy(&mut (&mut file).take(MAX_FILE_BYTES + 1), &mut zip).map_err(named)?;
            if copied > MAX_FILE_BYTES {
                return Err(named(std::io::Error::other(
                    "the file grew past its size limit during the zip",
                )));
            }
            bar.inc(1);
        }
        zip.finish().map_err(std::io::Error::other)?;
        Ok(())
    });
    bar.finish_and_clear();
    written?;
    std::fs::metadata(out)
        .map(|m| m.len())
        .map_err(|e| Error::io(out, e))
}
