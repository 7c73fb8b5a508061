//! `p3d-tools eval`: score depth predictions against ground truth under the
//! named protocols of the published code bases.
use crate::cmd::Outcome;
use anyhow::{bail, Context, Result};
use clap::Args;
use p3d_tools::crop::Crop;
use p3d_tools::eval::score;
use p3d_tools::io::{read_depth, DepthScale};
use p3d_tools::pairs::{pair_directories, pair_from_list, Pair, Pairing};
use p3d_tools::protocol::{protocol, Dataset, EvalConfig, Overrides, Split, PROTOCOLS};
use p3d_tools::report::{self, Failure, ProtocolResult};
use p3d_tools::scaling::Scaling;
use rayon::prelude::*;
use std::path::{Path, PathBuf};

const AFTER_HELP: &str = "\
Examples:
  # NYU Depth v2, Eigen crop, 10 m cap, the P3Depth paper's protocol (median scaling):
  p3d-tools eval --dataset nyu --gt nyu/test --pred out/nyu
  # The same files under every published protocol, side by side:
  p3d-tools eval --dataset nyu --gt nyu/test --pred out/nyu --protocol all
  # KITTI Eigen test, Garg crop, 50 m cap; 352x1216 predictions are pasted or
  # the ground truth is kb-cropped, as the protocol does:
  p3d-tools eval --dataset kitti --split garg --protocol bts --gt kitti/gt --pred out/kitti
  # A BTS split file, JSON for scripts, one CSV row per image:
  p3d-tools eval --dataset nyu --pairs splits/nyudepthv2_test_files_with_gt.txt \\
      --gt nyu/test --pred out/nyu --json - --per-image scores.csv

Pairing: with --gt and --pred directories, files pair by relative path (extension
ignored), then by folder and the last run of digits in the file name
(rgb_00012.png <-> sync_depth_00012.png). Depth files: 16-bit .png (divided by
--gt-scale / --pred-scale; NYU 1000, KITTI 256), float .exr/.npy/.pfm in metres.

Exit status: 0 all images scored; 1 results written but some images failed (listed
at the end and in the JSON under \"failed\"); 2 bad arguments or nothing to score.";

/// Score depth predictions against ground truth.
#[derive(Args, Debug)]
#[command(after_help = AFTER_HELP)]
pub struct EvalArgs {
    /// Ground truth: a depth file or a directory tree (e.g. nyu/test).
    #[arg(long, value_name = "PATH")]
    gt: Option<PathBuf>,
    /// Predictions: a depth file or a directory tree (e.g. out/nyu).
    #[arg(long, value_name = "PATH")]
    pred: Option<PathBuf>,
    /// A CSV with columns id,gt,pred (paths relative to the CSV), or a BTS split
    /// file (`rgb depth focal`, relative to --gt and --pred), e.g.
    /// splits/nyudepthv2_test_files_with_gt.txt.
    #[arg(long, value_name = "FILE")]
    pairs: Option<PathBuf>,
    /// The dataset: sets the PNG scale and the default crop and caps.
    #[arg(long, value_enum)]
    dataset: Dataset,
    /// Crop and cap family: eigen (NYU Eigen crop / KITTI Eigen crop, 80 m),
    /// garg (KITTI Garg crop, 50 m), none. Default: eigen for nyu and kitti,
    /// none elsewhere.
    #[arg(long, value_enum)]
    split: Option<Split>,
    /// Protocol preset (p3depth, p3depth-code, bts, zoedepth, monodepth2,
    /// marigold) or `all` to compare every preset, e.g. --protocol bts.
    #[arg(long, default_value = "p3depth", value_name = "NAME")]
    protocol: String,
    /// Minimum valid depth in metres (overrides the preset), e.g. --min-depth 1e-3.
    #[arg(long, value_name = "M")]
    min_depth: Option<f64>,
    /// Maximum valid depth in metres (overrides the preset), e.g. --max-depth 80.
    #[arg(long, value_name = "M")]
    max_depth: Option<f64>,
    /// Evaluation crop (overrides the split), e.g. --crop eigen-nyu-toolbox.
    #[arg(long, value_enum)]
    crop: Option<Crop>,
    /// Per-image scaling (overrides the preset), e.g. --scale median.
    #[arg(long, value_enum)]
    scale: Option<Scaling>,
    /// Ground-truth values per metre (PNG: dataset default 1000 or 256; float files: 1).
    #[arg(long, value_name = "S")]
    gt_scale: Option<f32>,
    /// Prediction values per metre (PNG: same default as the ground truth; float files: 1).
    #[arg(long, value_name = "S")]
    pred_scale: Option<f32>,
    /// Write one CSV row per image and protocol, e.g. --per-image scores.csv.
    #[arg(long, value_name = "FILE.csv")]
    per_image: Option<PathBuf>,
    /// Write the JSON report to a file, or `-` for stdout (the table then goes nowhere).
    #[arg(long, value_name = "FILE|-")]
    json: Option<String>,
    /// Write per-scene means (scene = first path component of the id), .csv or .parquet.
    #[arg(long, value_name = "FILE")]
    summary: Option<PathBuf>,
    /// Worker threads (default: all cores).
    #[arg(short = 'j', long, value_name = "N")]
    jobs: Option<usize>,
    /// No progress bar.
    #[arg(short, long)]
    quiet: bool,
}

pub fn run(args: EvalArgs) -> Result<Outcome> {
    let split = args.split.unwrap_or(args.dataset.default_split());
    let overrides = Overrides {
        min_depth: args.min_depth,
        max_depth: args.max_depth,
        crop: args.crop,
        scaling: args.scale,
    };
    let presets: Vec<_> = if args.protocol == "all" {
        PROTOCOLS.iter().collect()
    } else {
        vec![protocol(&args.protocol)?]
    };
    let configs = presets
        .into_iter()
        .map(|p| EvalConfig::resolve(p, args.dataset, split, overrides))
        .collect::<p3d_tools::Result<Vec<_>>>()?;
    let png_scale = args.dataset.png_scale();
    let gt_scale = scale_of(args.gt_scale, png_scale);
    let pred_scale = scale_of(args.pred_scale.or(args.gt_scale), png_scale);

    let pairing = pairing(&args)?;
    for extra in &pairing.extra {
        eprintln!("warning: {}: {}", extra.path.display(), extra.reason);
    }
    let mut failed: Vec<Failure> = pairing
        .missing
        .iter()
        .map(|m| Failure {
            id: m.id.clone(),
            protocol: None,
            gt: Some(m.path.clone()),
            pred: None,
            reason: m.reason.clone(),
        })
        .collect();
    if pairing.pairs.is_empty() {
        for f in &failed {
            eprintln!("error: {}: {}", f.id, f.reason);
        }
        bail!("nothing to evaluate: no (ground truth, prediction) pairs were found");
    }

    p3d_tools::batch::set_threads(args.jobs);
    let bar = p3d_tools::progress::bar(pairing.pairs.len(), "eval", args.quiet);
    // Each pair is decoded once and scored under every requested protocol.
    let outcomes: Vec<(&Pair, Result<Vec<_>, String>)> = pairing
        .pairs
        .par_iter()
        .map(|pair| {
            let scored = load_pair(pair, gt_scale, pred_scale)
                .map(|(gt, pred)| configs.iter().map(|cfg| score(&gt, &pred, cfg)).collect());
            bar.inc(1);
            (pair, scored)
        })
        .collect();
    bar.finish_and_clear();

    let mut results: Vec<ProtocolResult> = configs
        .iter()
        .map(|c| ProtocolResult {
            config: c.clone(),
            images: Vec::new(),
        })
        .collect();
    for (pair, outcome) in outcomes {
        let fail = |protocol: Option<&str>, reason: String| Failure {
            id: pair.id.clone(),
            protocol: protocol.map(str::to_string),
            gt: Some(pair.gt.clone()),
            pred: Some(pair.pred.clone()),
            reason,
        };
        match outcome {
            Err(reason) => failed.push(fail(None, reason)),
            Ok(scores) => {
                for (result, s) in results.iter_mut().zip(scores) {
                    match s {
                        Ok(s) => result.images.push((pair.id.clone(), s)),
                        Err(reason) => failed.push(fail(Some(result.config.protocol.name), reason)),
                    }
                }
            }
        }
    }

    emit(&args, &results, &failed)?;
    for f in &failed {
        let what = f
            .pred
            .as_ref()
            .or(f.gt.as_ref())
            .map(|p| p.display().to_string())
            .unwrap_or_default();
        let proto = f
            .protocol
            .as_deref()
            .map(|p| format!(" [{p}]"))
            .unwrap_or_default();
        eprintln!("failed{proto}: {} ({what}): {}", f.id, f.reason);
    }
    if failed.is_empty() {
        Ok(Outcome::Success)
    } else {
        eprintln!(
            "{} item(s) failed; they are excluded from the means above",
            failed.len()
        );
        Ok(Outcome::SomeFailed)
    }
}

fn scale_of(explicit: Option<f32>, png: f32) -> DepthScale {
    match explicit {
        Some(s) => DepthScale { png: s, float: s },
        None => DepthScale::png(png),
    }
}

fn pairing(args: &EvalArgs) -> Result<Pairing> {
    if let Some(list) = &args.pairs {
        return Ok(pair_from_list(list, args.gt.as_deref(), args.pred.as_deref())?);
    }
    let (Some(gt), Some(pred)) = (&args.gt, &args.pred) else {
        bail!("give --gt and --pred (files or directories), or --pairs FILE");
    };
    for p in [gt, pred] {
        if !p.exists() {
            bail!("{}: no such file or directory", p.display());
        }
    }
    match (gt.is_dir(), pred.is_dir()) {
        (true, true) => Ok(pair_directories(gt, pred)?),
        (false, false) => Ok(Pairing {
            pairs: vec![Pair {
                id: single_id(gt),
                gt: gt.clone(),
                pred: pred.clone(),
            }],
            ..Default::default()
        }),
        _ => bail!(
            "--gt {} and --pred {} must both be files or both be directories",
            gt.display(),
            pred.display()
        ),
    }
}

fn single_id(path: &Path) -> String {
    let stem = path
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    p3d_tools::pairs::last_digits(path).unwrap_or(stem)
}

fn load_pair(
    pair: &Pair,
    gt_scale: DepthScale,
    pred_scale: DepthScale,
) -> Result<(p3d_tools::DepthMap, p3d_tools::DepthMap), String> {
    let gt = read_depth(&pair.gt, gt_scale).map_err(|e| e.to_string())?;
    let pred = read_depth(&pair.pred, pred_scale).map_err(|e| e.to_string())?;
    Ok((gt, pred))
}

fn emit(args: &EvalArgs, results: &[ProtocolResult], failed: &[Failure]) -> Result<()> {
    let json_to_stdout = args.json.as_deref() == Some("-");
    if !json_to_stdout {
        let c = &results[0].config;
        println!(
            "dataset {}, split {}, {} pair(s), {} failed",
            c.dataset.name(),
            c.split.name(),
            results.iter().map(|r| r.images.len()).max().unwrap_or(0),
            failed.len()
        );
        print!("{}", report::table(results));
    }
    if let Some(target) = &args.json {
        report::write_json(target, &report::json_document(results, failed)).context("writing --json")?;
    }
    if let Some(path) = &args.per_image {
        report::write_per_image_csv(path, results)?;
    }
    if let Some(path) = &args.summary {
        report::write_summary(path, results)?;
    }
    Ok(())
}
