//! `p3d-tools eval`: score depth predictions against ground truth under the
//! named protocols of the published code bases.
use crate::cmd::Outcome;
use anyhow::{bail, Context, Result};
use clap::Args;
use p3d_tools::crop::Crop;
use p3d_tools::eval::score;
use p3d_tools::io::{read_depth, DepthScale};
use p3d_tools::pairs::{pair_directories, pair_from_list, Pair, Pairing};
use p3d_tools::protocol::{presets_for, protocol, sources_text, Dataset, EvalConfig, Overrides, Split};
use p3d_tools::report::{self, Failure, ProtocolResult};
use p3d_tools::scaling::Scaling;
use rayon::prelude::*;
use std::path::{Path, PathBuf};

const EXAMPLES: &str = "\
Examples:
  # NYU Depth v2, Eigen crop, 10 m cap, the P3Depth paper's protocol (median scaling):
  p3d-tools eval --dataset nyu --gt nyu/test --pred out/nyu
  # The same files under every published protocol, side by side:
  p3d-tools eval --dataset nyu --gt nyu/test --pred out/nyu --protocol all
  # KITTI as BTS's README runs it (Garg crop, kb paste, 1e-3..80 m), with no flags:
  p3d-tools eval --dataset kitti --protocol bts --gt kitti/gt --pred out/kitti
  # monodepth2's eigen_benchmark split (annotated PNG ground truth, gt > 0, no crop):
  p3d-tools eval --dataset kitti --protocol monodepth2-benchmark --gt kitti/gt --pred out/md2
  # An affine-invariant disparity model (MiDaS, DPT, Depth Anything) on ScanNet:
  p3d-tools eval --dataset scannet --protocol marigold-disparity --gt zs/scannet/depth --pred out/disp
  # A BTS split file, JSON for scripts, one CSV row per image:
  p3d-tools eval --dataset nyu --pairs splits/nyudepthv2_test_files_with_gt.txt \\
      --gt nyu/test --pred out/nyu --json - --per-image scores.csv

Pairing: with --gt and --pred directories, files pair by relative path (extension
ignored), then by folder and the last run of digits in the file name
(rgb_00012.png <-> sync_depth_00012.png). Depth files: 16-bit .png (divided by
--gt-scale / --pred-scale; NYU 1000, KITTI 256), float .exr/.npy/.pfm in metres.

Exit status: 0 all images scored; 1 results written but some images failed (listed
at the end and in the JSON under \"failed\"); 2 bad arguments or nothing to score.

Defaults: each preset uses its code base's own configuration for the dataset (crop,
caps, ground-truth window); a dataset the code base has no configuration for is
refused unless --crop, --min-depth and --max-depth are all given. --protocol all runs
the presets that have one and names the ones it skipped. Where each default comes from:
";

fn after_help() -> String {
    format!("{EXAMPLES}{}", sources_text())
}

/// Score depth predictions against ground truth.
#[derive(Args, Debug)]
#[command(after_help = after_help())]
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
    /// The dataset: sets the PNG scale and picks the preset's configuration for it.
    #[arg(long, value_enum)]
    dataset: Dataset,
    /// Crop family: eigen (NYU Eigen crop / KITTI Eigen crop), garg (KITTI Garg
    /// crop; 50 m under p3depth), none. Default: the preset's own for the dataset
    /// (KITTI: garg for bts, zoedepth, monodepth2; eigen for p3depth, p3depth-code,
    /// marigold), e.g. --split eigen.
    #[arg(long, value_enum)]
    split: Option<Split>,
    /// Protocol preset (p3depth, p3depth-code, bts, zoedepth, monodepth2,
    /// monodepth2-benchmark, marigold, marigold-disparity) or `all` for every
    /// preset that has a configuration for the dataset, e.g. --protocol bts.
    #[arg(long, default_value = "p3depth", value_name = "NAME")]
    protocol: String,
    /// Lower cap in metres: the prediction clip and, unless the preset fixes it
    /// or --gt-min is given, the valid ground-truth bound, e.g. --min-depth 1e-3.
    #[arg(long, value_name = "M")]
    min_depth: Option<f64>,
    /// Upper cap in metres: the prediction clip and, unless the preset has no
    /// ground-truth cap or --gt-max is given, the valid ground-truth bound, e.g. --max-depth 80.
    #[arg(long, value_name = "M")]
    max_depth: Option<f64>,
    /// Valid ground truth must exceed this (metres), independently of the
    /// prediction clip, e.g. --gt-min 0 (monodepth2's eigen_benchmark: gt > 0).
    #[arg(long, value_name = "M")]
    gt_min: Option<f64>,
    /// Valid ground truth must be below this (metres; `inf` for no cap),
    /// independently of the prediction clip, e.g. --gt-max inf.
    #[arg(long, value_name = "M")]
    gt_max: Option<f64>,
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
    let overrides = Overrides {
        split: args.split,
        min_depth: args.min_depth,
        max_depth: args.max_depth,
        gt_min: args.gt_min,
        gt_max: args.gt_max,
        crop: args.crop,
        scaling: args.scale,
    };
    let presets: Vec<_> = if args.protocol == "all" {
        let (run, skipped) = presets_for(args.dataset, &overrides);
        if !skipped.is_empty() && !args.quiet {
            eprintln!(
                "note: --protocol all skips {} (no configuration for {}; give --crop, --min-depth \
                 and --max-depth to run them)",
                skipped.join(", "),
                args.dataset.name()
            );
        }
        if run.is_empty() {
            bail!(
                "no preset has a configuration for dataset {}: pass --crop, --min-depth and --max-depth",
                args.dataset.name()
            );
        }
        run
    } else {
        vec![protocol(&args.protocol)?]
    };
    let configs = presets
        .into_iter()
        .map(|p| EvalConfig::resolve(p, args.dataset, overrides))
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

    print_notes(&results);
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

/// Says on stderr where a protocol resized predictions or met a crop on a
/// size it was not made for: both are the code base's behaviour, and rarely
/// what the user meant.
fn print_notes(results: &[ProtocolResult]) {
    for r in results {
        let c = &r.config;
        let resized: Vec<_> = r
            .images
            .iter()
            .filter_map(|(id, s)| s.resized_from.map(|f| (id, f)))
            .collect();
        if let Some((id, (ph, pw))) = resized.first() {
            eprintln!(
                "note [{}]: {} prediction(s) differ in size from their ground truth and were {} \
                 (e.g. {id}: {ph}x{pw})",
                c.protocol.name,
                resized.len(),
                c.protocol.resize.describe()
            );
        }
        let off = r.images.iter().filter(|(_, s)| s.crop_off_size).count();
        if off > 0 {
            eprintln!(
                "note [{}]: the {} crop is defined on 480x640; on {off} image(s) of another size it \
                 was applied as the reference code's numpy slicing does (rows 45:471, cols 41:601, clamped)",
                c.protocol.name,
                c.crop.name()
            );
        }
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
