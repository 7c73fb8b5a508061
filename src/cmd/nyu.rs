//! `p3d-tools nyu`: the official NYU Depth v2 labeled set (`nyu extract`); `nyu sync`
//! is in `nyu_sync.rs`.
use crate::cmd::Outcome;
use anyhow::{bail, Context, Result};
use clap::{Args, Subcommand, ValueEnum};
use p3d_tools::prep::nyu::{
    bts_target, extract, flat_targets, official_split, split_of, write_bts_list, write_list, BtsEntry,
    DepthKind, Encoding, ExtractStamp, FrameResult, FrameStatus, LabeledSet, Layout, Numbering, RgbFormat,
    Split, Target, OFFICIAL_FRAMES,
};
use std::collections::{HashMap, HashSet};
use std::path::PathBuf;

const EXTRACT_AFTER_HELP: &str = "\
Examples:
  # BTS's official_splits tree (what BTS, AdaBins, ZoeDepth and P3Depth evaluate on),
  # both splits in one pass over the file:
  p3d-tools nyu extract nyu_depth_v2_labeled.mat --out nyu/official_splits
  # ...then score with BTS's own split file (paths relative to the test folder):
  p3d-tools eval --dataset nyu --gt nyu/official_splits/test --pred out/nyu \\
      --pairs nyu/official_splits/nyudepthv2_test_files_with_gt.txt
  # The same pixels without JPEG loss (black boundary included), test split only:
  p3d-tools nyu extract nyu_depth_v2_labeled.mat --out nyu/bts-png --rgb png --split test
  # One flat folder, toolbox-filled depth rounded to mm, whole frames as PNG:
  p3d-tools nyu extract nyu_depth_v2_labeled.mat --out nyu/test --layout flat
  # Flat, raw Kinect depth, the training frames, files numbered 1..1449 as in MATLAB:
  p3d-tools nyu extract nyu_depth_v2_labeled.mat --out nyu/train-raw --layout flat \\
      --split train --depths raw --numbering matlab

--layout bts (default) writes exactly what BTS's
utils/extract_official_train_test_set_from_mat.py writes:
  {test,train}/SCENE_TYPE/sync_depth_NNNNN.png  16-bit, rawDepths x 1000 (float32)
      truncated to uint16 as numpy's astype does (0 = no measurement)
  {test,train}/SCENE_TYPE/rgb_NNNNN.jpg  the frame with everything outside rows
      7..473, columns 7..631 set to black, JPEG as OpenCV's cv2.imwrite writes it
      (quality 95, 4:2:0, libjpeg-turbo); rgb_NNNNN.png with --rgb png
  nyudepthv2_{test,train}_files_with_gt.txt  `SCENE_TYPE/rgb_NNNNN.jpg
      SCENE_TYPE/sync_depth_NNNNN.png 518.8579` per frame, in BTS's order (sorted by
      path; for the complete file the test list equals BTS's shipped one line for line)
NNNNN is the 0-based frame number (MATLAB frame k is NNNNN = k-1) and SCENE_TYPE the
frame's sceneTypes entry (kitchen, living_room, ...); the file needs `sceneTypes`.

--layout flat writes into --out itself: rgb_NNNNN.png (8-bit RGB, the whole frame),
sync_depth_NNNNN.png (16-bit, millimetres = round(metres * 1000) clamped to
0..65535, 0 = no measurement) and nyu_labeled_{test,train}.txt (`rgb_NNNNN.png
sync_depth_NNNNN.png 518.8579` per frame).

Both: the lists name the frames whose two files exist; nyu_extract.json records the
options. The split is the toolbox's splits.mat (1-based indices, 654 test / 795
train, built in). MATLAB's images(r, c, :, k) is pixel (row r, col c) of frame k.

Reruns: files that exist are kept, so an interrupted run resumes; a rerun into the
same --out with other options is refused.

Exit status: 0 every frame written or already present; 1 some frames failed or the
file lacks frames that the official split names (a file with fewer than 1449 frames:
the frames it has are extracted and listed, the rest reported); 2 the file is missing,
not HDF5 / MATLAB v7.3, lacks `images`, the depth dataset or (--layout bts)
`sceneTypes`, or the flags contradict each other.";

/// NYU Depth v2 tools.
#[derive(Args, Debug)]
pub struct NyuArgs {
    #[command(subcommand)]
    command: NyuCommand,
}

#[derive(Subcommand, Debug)]
enum NyuCommand {
    /// Extract RGB, depth and the official split lists from nyu_depth_v2_labeled.mat
    /// (by default BTS's official_splits tree).
    Extract(ExtractArgs),
    /// Make BTS's sync training set (rgb_NNNNN.jpg, sync_depth_NNNNN.png, the train list)
    /// from the raw Kinect dumps, folders or zip archives; --completed adds the filled depth.
    Sync(crate::cmd::nyu_sync::SyncArgs),
}

/// Which frames to extract.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
enum SplitArg {
    /// The 654 official test frames.
    Test,
    /// The 795 official training frames.
    Train,
    /// Both splits (--layout flat: every frame of the file), and both lists.
    All,
}

/// Extract RGB, depth and the official split lists from the labeled set.
#[derive(Args, Debug)]
#[command(after_help = EXTRACT_AFTER_HELP)]
pub struct ExtractArgs {
    /// The labeled set (MATLAB v7.3 = HDF5, 2.8 GB), e.g. nyu_depth_v2_labeled.mat.
    #[arg(value_name = "FILE.mat")]
    mat: PathBuf,
    /// Output directory (created if missing), e.g. --out nyu/official_splits.
    #[arg(long, value_name = "DIR")]
    out: PathBuf,
    /// Output layout: bts (BTS's official_splits tree, the ground truth the papers
    /// report on) or flat (one folder of PNGs: whole frames, depth rounded to mm), e.g.
    /// --layout flat.
    #[arg(long, value_enum, default_value = "bts")]
    layout: Layout,
    /// --layout bts only: RGB as jpg (BTS's files, as OpenCV encodes them) or png (the
    /// same pixels, lossless); default jpg, e.g. --rgb png.
    #[arg(long, value_enum)]
    rgb: Option<RgbFormat>,
    /// Frames to extract: the official test or train split, or all (both splits;
    /// with --layout flat every frame of the file). Default: all for --layout bts,
    /// test for --layout flat, e.g. --split test.
    #[arg(long, value_enum)]
    split: Option<SplitArg>,
    /// --layout flat only: depth to write, filled (`depths`, the toolbox's colorization
    /// fill; default) or raw (`rawDepths`, 0 where the Kinect measured nothing), e.g.
    /// --depths raw.
    #[arg(long, value_enum)]
    depths: Option<DepthKind>,
    /// --layout flat only: file numbers, bts (0-based: frame 1 is rgb_00000.png, as BTS
    /// and the code bases using its split files; default) or matlab (1-based: frame 1
    /// is rgb_00001.png), e.g. --numbering matlab.
    #[arg(long, value_enum)]
    numbering: Option<Numbering>,
    /// Worker threads for encoding (default: all cores), e.g. -j 4.
    #[arg(short = 'j', long, value_name = "N")]
    jobs: Option<usize>,
    /// No progress bar or progress lines.
    #[arg(short, long)]
    quiet: bool,
}

pub fn run(args: NyuArgs) -> Result<Outcome> {
    match args.command {
        NyuCommand::Extract(a) if std::env::var_os(SUPERVISED).is_some() => {
            // The child ends with its supervisor (a signal sent to the
            // supervisor alone would otherwise leave it running).
            // SAFETY: prctl with PR_SET_PDEATHSIG takes a signal number and
            // touches no memory.
            unsafe { libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM) };
            run_extract(a)
        }
        NyuCommand::Extract(a) => supervise(&a.mat),
        NyuCommand::Sync(a) => crate::cmd::nyu_sync::run(a),
    }
}

/// Set in the child that does the extraction.
const SUPERVISED: &str = "P3D_NYU_EXTRACT_CHILD";

/// Runs this same command in a child process and reports how it ended.
/// Why: the .mat is parsed by the HDF5 C library, which can crash (SIGSEGV,
/// SIGABRT) on a damaged file however the file is checked beforehand
/// (RELIABILITY.md: Debian's 1.10.8 did on 153 fuzzed inputs; the bundled 2.x
/// on none found so far, but it is still C reading untrusted bytes). In a
/// child, a crash becomes a clear error naming the file; every output is
/// written atomically, so what the child finished is whole and a rerun resumes.
fn supervise(mat: &std::path::Path) -> Result<Outcome> {
    use std::os::unix::process::ExitStatusExt;
    let exe = std::env::current_exe().context("finding the p3d-tools executable")?;
    let status = std::process::Command::new(exe)
        .args(std::env::args_os().skip(1))
        .env(SUPERVISED, "1")
        .status()
        .context("starting the extraction process")?;
    match (status.code(), status.signal()) {
        (Some(0), _) => Ok(Outcome::Success),
        (Some(1), _) => Ok(Outcome::SomeFailed),
        (Some(code), _) => Ok(Outcome::Exit(code.clamp(0, 255) as u8)),
        // Interrupted: end the same way (the signal reached this process too).
        (None, Some(sig @ (2 | 15))) => Ok(Outcome::Exit(128 + sig as u8)),
        (None, Some(9)) => bail!(
            "{}: the extraction process was killed (signal 9; the system may have run out of \
             memory reading this file); files written so far are whole, and a rerun resumes",
            mat.display()
        ),
        (None, sig) => bail!(
            "{}: the HDF5 library crashed reading this file (signal {}): it is damaged, truncated \
             or not a MATLAB v7.3 file; files written before the crash are whole, and a rerun \
             resumes after the file is replaced",
            mat.display(),
            sig.map_or("unknown".into(), |s| s.to_string())
        ),
    }
}

fn run_extract(a: ExtractArgs) -> Result<Outcome> {
    match a.layout {
        Layout::Bts => {
            if let Some(d) = a.depths {
                bail!(
                    "--depths {} applies to --layout flat: BTS's tree always holds rawDepths x 1000 \
                     truncated to uint16 (add --layout flat to choose the depths)",
                    d.name()
                );
            }
            if let Some(n) = a.numbering {
                bail!(
                    "--numbering {} applies to --layout flat: BTS's tree numbers files from 0 \
                     (add --layout flat to choose the numbering)",
                    n.name()
                );
            }
        }
        Layout::Flat => {
            if let Some(r) = a.rgb {
                bail!(
                    "--rgb {} applies to --layout bts: --layout flat writes the whole frame as PNG",
                    r.name()
                );
            }
        }
    }
    let stamp = ExtractStamp {
        frames: 0,
        layout: a.layout,
        depths: match a.layout {
            Layout::Bts => DepthKind::Raw,
            Layout::Flat => a.depths.unwrap_or(DepthKind::Filled),
        },
        rgb: match a.layout {
            Layout::Bts => a.rgb.unwrap_or(RgbFormat::Jpg),
            Layout::Flat => RgbFormat::Png,
        },
        numbering: a.numbering.unwrap_or(Numbering::Bts),
    };
    let split_arg = a.split.unwrap_or(match a.layout {
        Layout::Bts => SplitArg::All,
        Layout::Flat => SplitArg::Test,
    });

    p3d_tools::batch::check_output_dir(&a.out).map_err(plain)?;
    let set = LabeledSet::open(&a.mat).map_err(plain)?;
    set.check_depth(stamp.depths).map_err(plain)?;
    let scenes = match a.layout {
        Layout::Bts => Some(set.scene_types().map_err(plain)?),
        Layout::Flat => None,
    };
    let n = set.frame_count();
    let splits: &[Split] = match split_arg {
        SplitArg::Test => &[Split::Test],
        SplitArg::Train => &[Split::Train],
        SplitArg::All => &[Split::Test, Split::Train],
    };
    // Official indices the file does not have: reported, not extracted.
    let beyond: Vec<(Split, Vec<usize>)> = splits
        .iter()
        .map(|&s| {
            (
                s,
                official_split(s)
                    .into_iter()
                    .filter(|&i| i > n)
                    .collect::<Vec<_>>(),
            )
        })
        .filter(|(_, v)| !v.is_empty())
        .collect();
    // In file order, so that the file is read in one pass.
    let frames: Vec<usize> = match (split_arg, a.layout) {
        (SplitArg::All, Layout::Flat) => (1..=n).collect(),
        _ => {
            let mut f: Vec<usize> = splits
                .iter()
                .flat_map(|&s| official_split(s))
                .filter(|&i| i <= n)
                .collect();
            f.sort_unstable();
            f
        }
    };
    if n > OFFICIAL_FRAMES {
        let what = match a.layout {
            Layout::Bts => "frames beyond it are in neither split and are not extracted",
            Layout::Flat => "the official split indexes the latter",
        };
        eprintln!(
            "warning: {} has {n} frames, the official labeled set {OFFICIAL_FRAMES}: {what}",
            a.mat.display()
        );
    }
    if frames.is_empty() {
        bail!(
            "{}: the file has {n} frame(s) and the official {} split none of them \
             (the split indexes the complete {OFFICIAL_FRAMES}-frame labeled set)",
            a.mat.display(),
            splits[0].name()
        );
    }

    // Where each frame goes; under --layout bts a frame whose scene type is
    // unusable fails alone.
    let mut failed_early: Vec<FrameResult> = Vec::new();
    let targets: Vec<Target> = match &scenes {
        None => flat_targets(&a.out, &frames, stamp.numbering),
        Some(scenes) => frames
            .iter()
            .filter_map(|&index| {
                let split = split_of(index).expect("frames are official indices");
                match &scenes[index - 1] {
                    Ok(scene) => Some(bts_target(&a.out, index, split, scene, stamp.rgb)),
                    Err(reason) => {
                        failed_early.push(FrameResult {
                            index,
                            status: FrameStatus::Failed(reason.clone()),
                        });
                        None
                    }
                }
            })
            .collect(),
    };

    let stamp = ExtractStamp { frames: n, ..stamp };
    stamp.check_or_write(&a.out).map_err(plain)?;

    p3d_tools::batch::set_threads(a.jobs);
    let encoding = match a.layout {
        Layout::Bts => Encoding::Bts(stamp.rgb),
        Layout::Flat => Encoding::Flat(stamp.depths),
    };
    let bar = p3d_tools::progress::bar(frames.len(), "extract", a.quiet);
    for _ in &failed_early {
        bar.inc(1);
    }
    let mut results = extract(&set, &targets, encoding, &|| bar.inc(1)).map_err(plain)?;
    bar.finish_and_clear();
    results.extend(failed_early);
    results.sort_by_key(|r| r.index);

    let mut written = 0;
    let mut skipped = 0;
    let mut present = HashSet::new();
    let mut failed = Vec::new();
    for r in &results {
        match &r.status {
            FrameStatus::Written => written += 1,
            FrameStatus::Skipped => skipped += 1,
            FrameStatus::Failed(reason) => {
                failed.push((r.index, reason));
                continue;
            }
        }
        present.insert(r.index);
    }
    eprintln!(
        "extract: {} -> {}: {written} written, {skipped} skipped (already there), {} failed ({})",
        a.mat.display(),
        a.out.display(),
        failed.len(),
        stamp.flags()
    );
    for &s in splits {
        let official = official_split(s);
        let listed: Vec<usize> = official.iter().copied().filter(|i| present.contains(i)).collect();
        let path = match &scenes {
            None => {
                let path = a.out.join(s.list_name());
                write_list(&path, &listed, stamp.numbering).map_err(plain)?;
                path
            }
            Some(scenes) => {
                let entries: Vec<BtsEntry> = listed
                    .iter()
                    .filter_map(|&index| {
                        let scene = scenes[index - 1].as_ref().ok()?;
                        Some(BtsEntry {
                            index,
                            scene: scene.clone(),
                        })
                    })
                    .collect();
                let path = a.out.join(s.bts_list_name());
                write_bts_list(&path, &entries, stamp.rgb).map_err(plain)?;
                path
            }
        };
        eprintln!(
            "{}: {} of the {} frames of the official {} split",
            path.display(),
            listed.len(),
            official.len(),
            s.name()
        );
    }

    let names: HashMap<usize, String> = targets
        .iter()
        .map(|t| {
            let rel = t.rgb.strip_prefix(&a.out).unwrap_or(&t.rgb);
            (t.index, rel.display().to_string())
        })
        .collect();
    for (index, reason) in &failed {
        let name = names.get(index).map(String::as_str).unwrap_or("no file");
        eprintln!("failed: frame {index} ({name}): {reason}");
    }
    for (s, missing) in &beyond {
        eprintln!(
            "failed: {} frame(s) of the official {} split (from frame {} to {}) are beyond the {n} frame(s) of {}; \
             the official split needs the complete {OFFICIAL_FRAMES}-frame nyu_depth_v2_labeled.mat",
            missing.len(),
            s.name(),
            missing[0],
            missing[missing.len() - 1],
            a.mat.display()
        );
    }
    let count = failed.len() + beyond.iter().map(|(_, m)| m.len()).sum::<usize>();
    if count == 0 {
        Ok(Outcome::Success)
    } else {
        eprintln!("{count} frame(s) failed; the lists name only the frames that were extracted");
        Ok(Outcome::SomeFailed)
    }
}

/// The library error as its message alone: `p3d_tools::Error::Io` prints its
/// OS error and also reports it as its source, which `{:#}` would print twice.
fn plain(e: p3d_tools::Error) -> anyhow::Error {
    anyhow::anyhow!("{e}")
}
