//! `p3d-tools nyu`: the official NYU Depth v2 labeled set.
use crate::cmd::Outcome;
use anyhow::{bail, Result};
use clap::{Args, Subcommand, ValueEnum};
use p3d_tools::nyu::{
    extract, official_split, write_list, DepthKind, ExtractStamp, FrameStatus, LabeledSet, Numbering, Split,
    OFFICIAL_FRAMES,
};
use std::collections::HashSet;
use std::path::PathBuf;

const EXTRACT_AFTER_HELP: &str = "\
Examples:
  # The 654 official test frames, toolbox-filled depth, BTS file names:
  p3d-tools nyu extract nyu_depth_v2_labeled.mat --out nyu/test
  # Raw Kinect depth (0 = no measurement) for the 795 training frames:
  p3d-tools nyu extract nyu_depth_v2_labeled.mat --out nyu/train-raw --split train --depths raw
  # Every frame, both split lists, files numbered 1..1449 as in MATLAB:
  p3d-tools nyu extract nyu_depth_v2_labeled.mat --out nyu/all --split all --numbering matlab
  # Then score predictions named like the extracted RGB files:
  p3d-tools eval --dataset nyu --pairs nyu/test/nyu_labeled_test.txt --gt nyu/test --pred out/nyu

Output in --out: rgb_NNNNN.png (8-bit RGB, 480x640), sync_depth_NNNNN.png (16-bit,
millimetres = round(metres * 1000) clamped to 0..65535, 0 = no measurement),
nyu_labeled_{test,train}.txt (`rgb_NNNNN.png sync_depth_NNNNN.png 518.8579` per
frame, BTS's split-file format, listing the frames whose two files exist) and
nyu_extract.json (the options, checked on a rerun).

Frames: MATLAB's images(r, c, :, k) is pixel (row r, col c) of frame k. The split is
the toolbox's splits.mat (1-based indices, 654 test / 795 train, built in). With
--numbering bts (default) frame k is written as NNNNN = k-1, the names in BTS's
nyudepthv2_test_files_with_gt.txt; with --numbering matlab NNNNN = k.

Reruns: files that exist are kept, so an interrupted run resumes; a rerun into the
same --out with another --depths or --numbering is refused.

Exit status: 0 every frame written or already present; 1 some frames failed or the
file lacks frames that the official split names (a file with fewer than 1449 frames:
the frames it has are extracted and listed, the rest reported); 2 the file is missing,
not HDF5 / MATLAB v7.3, or lacks the `images` or the chosen depth dataset.";

/// NYU Depth v2 tools.
#[derive(Args, Debug)]
pub struct NyuArgs {
    #[command(subcommand)]
    command: NyuCommand,
}

#[derive(Subcommand, Debug)]
enum NyuCommand {
    /// Extract RGB and depth PNGs and the official split lists from nyu_depth_v2_labeled.mat.
    Extract(ExtractArgs),
}

/// Which frames to extract.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
enum SplitArg {
    /// The 654 official test frames.
    Test,
    /// The 795 official training frames.
    Train,
    /// Every frame of the file, and both lists.
    All,
}

/// Extract RGB and depth PNGs and the official split lists from the labeled set.
#[derive(Args, Debug)]
#[command(after_help = EXTRACT_AFTER_HELP)]
pub struct ExtractArgs {
    /// The labeled set (MATLAB v7.3 = HDF5, 2.8 GB), e.g. nyu_depth_v2_labeled.mat.
    #[arg(value_name = "FILE.mat")]
    mat: PathBuf,
    /// Output directory (created if missing), e.g. --out nyu/test.
    #[arg(long, value_name = "DIR")]
    out: PathBuf,
    /// Frames to extract: the official test or train split, or all (every frame,
    /// both lists), e.g. --split all.
    #[arg(long, value_enum, default_value = "test")]
    split: SplitArg,
    /// Depth to write: filled (`depths`, the toolbox's colorization fill) or raw
    /// (`rawDepths`, 0 where the Kinect measured nothing), e.g. --depths raw.
    #[arg(long, value_enum, default_value = "filled")]
    depths: DepthKind,
    /// File numbers: bts (0-based: frame 1 is rgb_00000.png, as BTS and the code bases
    /// using its split files) or matlab (1-based: frame 1 is rgb_00001.png), e.g.
    /// --numbering matlab.
    #[arg(long, value_enum, default_value = "bts")]
    numbering: Numbering,
    /// Worker threads for encoding PNGs (default: all cores), e.g. -j 4.
    #[arg(short = 'j', long, value_name = "N")]
    jobs: Option<usize>,
    /// No progress bar.
    #[arg(short, long)]
    quiet: bool,
}

pub fn run(args: NyuArgs) -> Result<Outcome> {
    match args.command {
        NyuCommand::Extract(a) => run_extract(a),
    }
}

fn run_extract(a: ExtractArgs) -> Result<Outcome> {
    let set = LabeledSet::open(&a.mat).map_err(plain)?;
    set.check_depth(a.depths).map_err(plain)?;
    let n = set.frame_count();
    let splits: &[Split] = match a.split {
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
    let frames: Vec<usize> = match a.split {
        SplitArg::All => (1..=n).collect(),
        _ => official_split(splits[0])
            .into_iter()
            .filter(|&i| i <= n)
            .collect(),
    };
    if n > OFFICIAL_FRAMES {
        eprintln!(
            "warning: {} has {n} frames, the official labeled set {OFFICIAL_FRAMES}: \
             the official split indexes the latter",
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

    ExtractStamp {
        frames: n,
        depths: a.depths,
        numbering: a.numbering,
    }
    .check_or_write(&a.out)
    .map_err(plain)?;

    p3d_tools::batch::set_threads(a.jobs);
    let bar = p3d_tools::progress::bar(frames.len(), "extract", a.quiet);
    let results = extract(&set, &a.out, &frames, a.depths, a.numbering, &|| bar.inc(1)).map_err(plain)?;
    bar.finish_and_clear();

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
        "extract: {} -> {}: {written} written, {skipped} skipped (already there), {} failed \
         (--depths {}, --numbering {})",
        a.mat.display(),
        a.out.display(),
        failed.len(),
        a.depths.name(),
        a.numbering.name()
    );
    for &s in splits {
        let official = official_split(s);
        let listed: Vec<usize> = official.iter().copied().filter(|i| present.contains(i)).collect();
        let path = a.out.join(s.list_name());
        write_list(&path, &listed, a.numbering).map_err(plain)?;
        eprintln!(
            "{}: {} of the {} frames of the official {} split",
            path.display(),
            listed.len(),
            official.len(),
            s.name()
        );
    }

    for (index, reason) in &failed {
        eprintln!(
            "failed: frame {index} ({}): {reason}",
            a.numbering.rgb_name(*index)
        );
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
