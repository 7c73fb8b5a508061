//! `p3d-tools eval`: score depth predictions against ground truth under the
//! named protocols of the published code bases.
use crate::cmd::Outcome;
use anyhow::{bail, Context, Result};
use clap::Args;
use p3d_tools::depth::crop::Crop;
use p3d_tools::eval::html::{render_html, ReportInput};
use p3d_tools::eval::kitti_devkit;
use p3d_tools::eval::metric_set::MetricSet;
use p3d_tools::eval::pairs::{pair_inputs, Pairing};
use p3d_tools::eval::paper_table::{self, Format};
use p3d_tools::eval::protocol::{sources_text, Dataset, Overrides, Split};
use p3d_tools::eval::report;
use p3d_tools::eval::request::{ProtocolRequest, Resolved};
use p3d_tools::eval::scaling::Scaling;
use p3d_tools::eval::score_sets;
use p3d_tools::eval::{Failure, ProtocolResult};
use p3d_tools::io::{write_atomically, DepthScale};
use std::io::Write;
use std::path::{Path, PathBuf};

mod from_scores;
mod ibims;
mod npz;

const EXAMPLES: &str = "\
Examples:
  # NYU Depth v2, Eigen crop, 10 m cap, the P3Depth paper's protocol (median scaling):
  p3d-tools eval --dataset nyu --gt nyu/test --pred out/nyu
  # The same files under every published protocol, side by side:
  p3d-tools eval --dataset nyu --gt nyu/test --pred out/nyu --protocol all
  # KITTI as BTS's README runs it (Garg crop, kb paste, 1e-3..80 m), with no flags:
  p3d-tools eval --dataset kitti --protocol bts --gt kitti/gt --pred out/kitti
  # The KITTI evaluation server's numbers (SILog, sqErrorRel, absErrorRel, iRMSE), as its
  # devkit computes them, on val_selection_cropped:
  p3d-tools eval --dataset kitti --protocol kitti-devkit \\
      --gt val_selection_cropped/groundtruth_depth --pred out/val_selection_cropped --json -
  # monodepth2's eigen_benchmark split (annotated PNG ground truth, gt > 0, no crop):
  p3d-tools eval --dataset kitti --protocol monodepth2-benchmark --gt kitti/gt --pred out/md2
  # An affine-invariant disparity model (MiDaS, DPT, Depth Anything) on ScanNet:
  p3d-tools eval --dataset scannet --protocol marigold-disparity --gt zs/scannet/depth --pred out/disp
  # Marigold on ETH3D fits scale and shift on a copy subsampled to 1024 columns, as its
  # script does; --alignment-max-res 0 fits on every pixel instead:
  p3d-tools eval --dataset eth3d --protocol marigold --gt zs/eth3d/depth --pred out/eth3d
  # Marigold and ZoeDepth on DIODE each need their own tree (adapt diode --help):
  p3d-tools eval --dataset diode --protocol zoedepth --gt zs/diode-zoedepth/depth --pred out/diode
  # iBims-1 as its official script v0.9 scores it (planarity, boundaries, directed errors),
  # one CSV row per annotated plane:
  p3d-tools eval --dataset ibims --gt ibims1_core_mat --pred out/ibims --per-plane planes.csv
  # Near or far? Every metric also per ground-truth depth band [0, 5) and [5, 10) m:
  p3d-tools eval --dataset nyu --gt nyu/test --pred out/nyu --depth-bands 0,5,10
  # monodepth2's own ground truth file and a stacked .npy of disparities, exactly as
  # evaluate_depth.py --eval_split eigen --ext_disp_to_eval disps.npy --eval_mono
  # (prints its median-scaling ratios too; --pairs names the frames by the split's lines):
  p3d-tools eval --dataset kitti --protocol monodepth2 --gt splits/eigen/gt_depths.npz \
      --pred disps.npy --pairs splits/eigen/test_files.txt
  # Shards scored apart (one Slurm array task each, --per-image), merged into the document
  # one run over all the images gives, bootstrap included; with --gt and --pred every image
  # of their pairing must be in one shard (a lost task is an error naming its images):
  p3d-tools eval --dataset nyu --protocol bts --from-scores s0.csv s1.csv s2.csv \\
      --gt nyu/test --pred out/nyu --bootstrap 1000 --json merged.json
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
    /// Predictions: a depth file or a directory tree (e.g. out/nyu). Give it
    /// several times to score several models against the same ground truth
    /// (each ground truth decoded once), one row per set, e.g.
    /// --pred out/p3depth --pred out/bts --format latex.
    #[arg(long, value_name = "PATH")]
    pred: Vec<PathBuf>,
    /// The name of each --pred set, in order (default: the last component of
    /// its path), e.g. --name P3Depth --name BTS. With names (or several
    /// --pred) tables label rows by set, CSVs gain a `set` column and the JSON
    /// is {"sets": [{"name", ...one set's document}, ...]}.
    #[arg(long, value_name = "NAME")]
    name: Vec<String>,
    /// A CSV with columns id,gt,pred (paths relative to the CSV), or a BTS split
    /// file (`rgb depth focal`, relative to --gt and --pred), `-` for standard
    /// input, e.g. splits/nyudepthv2_test_files_with_gt.txt.
    #[arg(long, value_name = "FILE")]
    pairs: Option<PathBuf>,
    #[command(flatten)]
    protocol: ProtocolFlags,
    /// Write one CSV row per image and protocol, or `-` for stdout, e.g. --per-image scores.csv.
    #[arg(long, value_name = "FILE.csv")]
    per_image: Option<PathBuf>,
    /// --dataset ibims: write one CSV row per annotated plane (image, kind,
    /// label, valid_pixels, pe_fla, pe_ori; nan under the 5 % rule), or `-` for
    /// stdout, e.g. --per-plane planes.csv.
    #[arg(long, value_name = "FILE.csv")]
    per_plane: Option<PathBuf>,
    /// Write the JSON report to a file, or `-` for stdout (the table then goes to
    /// stderr, unless --quiet), e.g. --json - | jq .metrics.
    #[arg(long, value_name = "FILE|-")]
    json: Option<String>,
    /// Write per-scene means (scene = first path component of the id), .csv or
    /// .parquet, e.g. --summary scenes.parquet.
    #[arg(long, value_name = "FILE")]
    summary: Option<PathBuf>,
    /// Percentile bootstrap over images: N resamples of the image list, each
    /// replicate's figure the mean of the per-image values, e.g. --bootstrap 1000.
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(u64).range(1..))]
    bootstrap: Option<u64>,
    /// Central interval of --bootstrap, in percent, e.g. --ci 90.
    #[arg(long, default_value_t = 95.0, value_name = "PERCENT", value_parser = parse_ci)]
    ci: f64,
    /// Seed of the bootstrap's random stream (fixed by default, so reruns agree), e.g. --seed 7.
    #[arg(long, default_value_t = p3d_tools::eval::stats::DEFAULT_SEED, value_name = "S")]
    seed: u64,
    /// The summary as papers print it (A.Rel, S.Rel, RMSE, RMSElog, Log10,
    /// δ<1.25, δ<1.25², δ<1.25³), one row per protocol and --pred set, instead
    /// of the detailed table, e.g. --format latex (booktabs, best per column in bold).
    #[arg(long, value_enum, value_name = "FORMAT")]
    format: Option<Format>,
    /// Decimals of --format, e.g. --decimals 4.
    #[arg(long, default_value_t = 3, value_name = "N", value_parser = clap::value_parser!(u8).range(0..=12))]
    decimals: u8,
    /// Write a self-contained HTML report (the settings in words, summary,
    /// per-scene bars, histograms and abs_rel against scene depth with labelled
    /// axes, each metric per --depth-bands band, the 12 worst images), e.g.
    /// --report report.html.
    #[arg(long, value_name = "FILE.html")]
    report: Option<PathBuf>,
    /// RGB images for the report's worst-image strips (found by id), e.g. --rgb nyu/test.
    #[arg(long, value_name = "DIR", requires = "report")]
    rgb: Option<PathBuf>,
    /// With an .npz --gt (monodepth2's gt_depths.npz): multiply every prediction by F
    /// before scaling, as evaluate_depth.py's --pred_depth_scale_factor, e.g.
    /// --scale none --pred-depth-scale-factor 5.4 (stereo models).
    #[arg(long, value_name = "F")]
    pred_depth_scale_factor: Option<f32>,
    /// Merge these `--per-image` CSVs (one per shard, scored with the same
    /// --dataset, --protocol and --depth-bands) instead of scoring files: the
    /// same --json, table and --bootstrap as one run over all the images. An
    /// image in two files is an error naming both; with --gt and --pred (or
    /// --pairs) an image of that pairing in none is an error naming it, e.g.
    /// --from-scores shard0.csv shard1.csv.
    #[arg(long, value_name = "FILE.csv", num_args = 1..)]
    from_scores: Vec<PathBuf>,
    /// Score only every N-th image (by id order) starting at I, 0-based, e.g.
    /// --shard $SLURM_ARRAY_TASK_ID/4 --per-image shard$SLURM_ARRAY_TASK_ID.csv;
    /// the shards' CSVs merge with --from-scores into the run over all images.
    #[arg(long, value_name = "I/N")]
    shard: Option<p3d_tools::batch::Shard>,
    /// Worker threads (default: all cores).
    #[arg(short = 'j', long, value_name = "N")]
    jobs: Option<usize>,
    /// No progress bar or progress lines (and, with data on stdout, no table on stderr).
    #[arg(short, long)]
    quiet: bool,
}

pub fn run(args: EvalArgs) -> Result<Outcome> {
    if args.protocol.is_ibims()? {
        if !args.from_scores.is_empty() || args.shard.is_some() {
            bail!("--from-scores and --shard merge the papers' per-image metrics; the ibims protocol's figures are pooled over planes");
        }
        return ibims::run(&args);
    }
    if !args.from_scores.is_empty() {
        return from_scores::run(&args);
    }
    if args.shard.is_some() && (args.gt.as_deref().is_some_and(npz::is_npz) || args.report.is_some()) {
        bail!("--shard scores a part of the files for --per-image (merged with --from-scores); not with an .npz --gt or --report");
    }
    if args.gt.as_deref().is_some_and(npz::is_npz) {
        return npz::run(&args);
    }
    if args.pred_depth_scale_factor.is_some() {
        bail!("--pred-depth-scale-factor applies to an .npz ground truth (monodepth2's gt_depths.npz); use --pred-scale for files");
    }
    if args.per_plane.is_some() {
        bail!("--per-plane lists the iBims-1 planes: it needs --dataset ibims");
    }
    if args.json.as_deref() == Some("-") && args.per_image.as_deref().is_some_and(p3d_tools::io::is_stdio) {
        bail!("--json - and --per-image - would both write to stdout; send one of them to a file");
    }
    let mut resolved = args.protocol.resolve(true, args.quiet)?;
    if args.report.is_some() {
        // The report plots abs_rel against each scene's mean ground-truth depth.
        for c in &mut resolved.configs {
            c.scene_depth = true;
        }
    }
    let configs = &resolved.configs;
    let (gt_scale, pred_scale) = args.protocol.scales()?;
    let outputs = output_files(&args);
    let inputs: Vec<&Path> = args
        .pairs
        .iter()
        .chain(&args.gt)
        .chain(&args.pred)
        .map(PathBuf::as_path)
        .collect();
    check_outputs(&outputs, &inputs)?;

    let names = set_names(&args.pred, &args.name)?;
    if names.len() > 1 && args.report.is_some() {
        bail!("--report shows one prediction set; give one --pred (or use `p3d-tools compare` for two sets)");
    }
    // The devkit's rules follow its metric set, not its name (presets are data).
    let devkit = configs
        .iter()
        .any(|c| c.protocol.metric_set == MetricSet::KittiDevkit);
    if args.report.is_some() && devkit {
        bail!("--report draws the papers' metrics (abs_rel, d1); the kitti-devkit protocol reports the devkit's: use --per-image or --json");
    }
    let mut pairings = Vec::new();
    for (k, name) in names.iter().enumerate() {
        let pairing = pairing_of(
            args.pairs.as_deref(),
            args.gt.as_deref(),
            args.pred.get(k).map(|p| p.as_path()),
        );
        let mut pairing = match (name, args.pred.len()) {
            (Some(name), 2..) => pairing.with_context(|| format!("prediction set {name}"))?,
            _ => pairing?,
        };
        if let Some(shard) = args.shard {
            pairing = pairing.shard(shard);
        }
        for extra in &pairing.extra {
            eprintln!("warning: {}: {}", extra.path.display(), extra.reason);
        }
        // The devkit pairs by sorted index: say where that would not give these pairs.
        if devkit && args.pairs.is_none() {
            if let Some(why) = kitti_devkit::byte_order_divergence(&pairing) {
                eprintln!("warning [kitti-devkit]: {why}");
            }
        }
        pairings.push(pairing);
    }
    if pairings.iter().all(|p| p.pairs.is_empty()) {
        for m in pairings.iter().flat_map(|p| &p.missing) {
            eprintln!("error: {}: {}", m.id, m.reason);
        }
        bail!("nothing to evaluate: no (ground truth, prediction) pairs were found");
    }
    p3d_tools::batch::set_threads(args.jobs);
    let sets: Vec<(Option<&str>, &Pairing)> = names.iter().map(|n| n.as_deref()).zip(&pairings).collect();
    let (mut results, failed) = score_sets(&sets, configs, gt_scale, pred_scale, args.quiet);
    if let Some(n) = args.bootstrap {
        for r in results.iter_mut() {
            r.bootstrap(n as usize, args.ci, args.seed);
        }
    }

    print_notes(&results);
    emit(&args, &resolved, &results, &failed, None)?;
    if let Some(path) = &args.report {
        let input = ReportInput {
            results: &results,
            pairs: &pairings[0].pairs,
            rgb_dir: args.rgb.as_deref(),
            gt_scale,
            pred_scale,
            decimals: args.decimals as usize,
        };
        let page = render_html(&input)?;
        write_atomically(path, |f| f.write_all(page.as_bytes()))
            .with_context(|| format!("writing --report {}", path.display()))?;
    }
    print_failures(&failed, |f| f.protocol.as_deref());
    Ok(outcome(failed.len()))
}

/// The exit status after the failures were listed: 1 when any image failed.
fn outcome(failed: usize) -> Outcome {
    if failed == 0 {
        return Outcome::Success;
    }
    eprintln!("{failed} item(s) failed; they are excluded from the means above");
    Outcome::SomeFailed
}

/// The failure list on stderr, one line each: `failed [label]: id (file): reason`.
fn print_failures<'a>(failed: &'a [Failure], label: impl Fn(&'a Failure) -> Option<&'a str>) {
    for f in failed {
        let what = f
            .pred
            .as_ref()
            .or(f.gt.as_ref())
            .map(|p| p.display().to_string())
            .unwrap_or_default();
        let label = label(f).map(|p| format!(" [{p}]")).unwrap_or_default();
        eprintln!("failed{label}: {} ({what}): {}", f.id, f.reason);
    }
}

/// Before any work: every output file can be written (not a directory, not an
/// input, its folder writable), and no two flags name the same file.
/// The output files the flags name, with the flag (standard output left out),
/// for [`check_outputs`]; one list for every way `eval` runs.
pub fn output_files(args: &EvalArgs) -> Vec<(&'static str, &Path)> {
    [
        (
            "--json",
            args.json.as_deref().filter(|j| *j != "-").map(Path::new),
        ),
        (
            "--per-image",
            args.per_image.as_deref().filter(|p| !p3d_tools::io::is_stdio(p)),
        ),
        ("--summary", args.summary.as_deref()),
        ("--report", args.report.as_deref()),
    ]
    .into_iter()
    .filter_map(|(flag, path)| path.map(|p| (flag, p)))
    .collect()
}

pub fn check_outputs(outputs: &[(&str, &Path)], inputs: &[&Path]) -> Result<()> {
    for (i, (flag, path)) in outputs.iter().enumerate() {
        if let Some((other, _)) = outputs[..i].iter().find(|(_, p)| p == path) {
            bail!(
                "{other} and {flag} both name {}; give each output its own file",
                path.display()
            );
        }
        let mut checks: Vec<(Option<&Path>, &Path)> =
            inputs.iter().map(|input| (Some(*input), *path)).collect();
        checks.push((None, *path));
        p3d_tools::batch::check_outputs(checks).with_context(|| format!("{flag} {}", path.display()))?;
    }
    Ok(())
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
        let nan: Vec<_> = r
            .images
            .iter()
            .filter_map(|(id, s)| s.nan_reason.as_ref().map(|why| (id, why)))
            .collect();
        for (id, why) in nan.iter().take(5) {
            eprintln!("note [{}]: {id}: {why}", c.protocol.name);
        }
        if nan.len() > 5 {
            eprintln!(
                "note [{}]: ... and {} more images with a NaN metric",
                c.protocol.name,
                nan.len() - 5
            );
        }
        if let Some(((nh, nw), how)) = c.native {
            let other: Vec<_> = r.images.iter().filter(|(_, s)| s.gt_size != (nh, nw)).collect();
            if let Some((id, s)) = other.first() {
                eprintln!(
                    "note [{}]: {} ground truth(s) are not {nh}x{nw} (e.g. {id}: {}x{}), so these are not \
                     the code base's numbers: {how}",
                    c.protocol.name,
                    other.len(),
                    s.gt_size.0,
                    s.gt_size.1
                );
            }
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

/// The protocol choice shared by `eval` and `compare`: the dataset, the preset
/// and every flag that overrides it.
#[derive(Args, Debug)]
pub struct ProtocolFlags {
    /// The dataset: sets the PNG scale and picks the preset's configuration for it.
    #[arg(long, value_enum)]
    pub dataset: Dataset,
    /// Crop family: eigen (NYU Eigen crop / KITTI Eigen crop), garg (KITTI Garg
    /// crop; 50 m under p3depth), none. Default: the preset's own for the dataset
    /// (KITTI: garg for bts, zoedepth, monodepth2; eigen for p3depth, p3depth-code,
    /// marigold), e.g. --split eigen.
    #[arg(long, value_enum)]
    pub split: Option<Split>,
    /// Protocol preset (p3depth, p3depth-code, bts, zoedepth, monodepth2,
    /// monodepth2-benchmark, marigold, marigold-disparity; kitti-devkit, the KITTI
    /// benchmark server's own metrics; ibims, the iBims-1 script's) or `all` for
    /// every preset with the papers' metrics that has a configuration for the
    /// dataset. Default: p3depth (ibims for --dataset ibims), e.g. --protocol bts.
    #[arg(long, value_name = "NAME")]
    pub protocol: Option<String>,
    /// Lower cap in metres: the prediction clip and, unless the preset fixes it
    /// or --gt-min is given, the valid ground-truth bound, e.g. --min-depth 1e-3.
    #[arg(long, value_name = "M")]
    pub min_depth: Option<f64>,
    /// Upper cap in metres: the prediction clip and, unless the preset has no
    /// ground-truth cap or --gt-max is given, the valid ground-truth bound, e.g. --max-depth 80.
    #[arg(long, value_name = "M")]
    pub max_depth: Option<f64>,
    /// Valid ground truth must exceed this (metres), independently of the
    /// prediction clip, e.g. --gt-min 0 (monodepth2's eigen_benchmark: gt > 0).
    #[arg(long, value_name = "M")]
    pub gt_min: Option<f64>,
    /// Valid ground truth must be below this (metres; `inf` for no cap),
    /// independently of the prediction clip, e.g. --gt-max inf.
    #[arg(long, value_name = "M")]
    pub gt_max: Option<f64>,
    /// Evaluation crop (overrides the split), e.g. --crop eigen-nyu-toolbox.
    #[arg(long, value_enum)]
    pub crop: Option<Crop>,
    /// Per-image scaling (overrides the preset), e.g. --scale median.
    #[arg(long, value_enum)]
    pub scale: Option<Scaling>,
    /// Fit the least-squares scaling (lstsq, lstsq-disparity) on a nearest-subsampled
    /// copy when the frame is larger than N pixels, as Marigold's --alignment_max_res
    /// does (its columns only, every row kept, then applied at full size); 0 fits on
    /// every pixel. Default: the preset's (marigold on eth3d: 1024, as its
    /// 32_eval_eth3d.sh), e.g. --alignment-max-res 0.
    #[arg(long, value_name = "N")]
    pub alignment_max_res: Option<usize>,
    /// Also score every metric per ground-truth depth band, edges in metres:
    /// bands [a, b) of the valid pixels, after the whole image's scaling, each
    /// aggregated as the protocol aggregates (over the images with pixels in
    /// the band; the image count is shown), e.g. --depth-bands 0,5,10 (indoor)
    /// or --depth-bands 0,20,60,80 (KITTI).
    #[arg(long, value_name = "EDGES", allow_hyphen_values = true)]
    pub depth_bands: Option<String>,
    /// Ground-truth values per metre (PNG: dataset default 1000 or 256; float files: 1).
    #[arg(long, value_name = "S")]
    pub gt_scale: Option<f32>,
    /// Prediction values per metre (PNG: same default as the ground truth; float files: 1).
    #[arg(long, value_name = "S")]
    pub pred_scale: Option<f32>,
}

impl ProtocolFlags {
    /// The flags as the library's request (the Python package fills in the same).
    pub fn request(&self) -> ProtocolRequest {
        ProtocolRequest {
            dataset: self.dataset,
            protocol: self.protocol.clone(),
            overrides: Overrides {
                split: self.split,
                min_depth: self.min_depth,
                max_depth: self.max_depth,
                gt_min: self.gt_min,
                gt_max: self.gt_max,
                crop: self.crop,
                scaling: self.scale,
                alignment_max_res: self.alignment_max_res,
            },
            depth_bands: self.depth_bands.clone(),
            gt_scale: self.gt_scale,
            pred_scale: self.pred_scale,
        }
    }

    /// Whether this is the iBims-1 protocol; it and its dataset go together.
    pub fn is_ibims(&self) -> Result<bool> {
        Ok(self.request().is_ibims()?)
    }

    /// The preset(s) bound to the dataset with the overrides; `all` (where
    /// allowed) is every preset with a configuration for the dataset, and
    /// the note of what it skipped goes to stderr.
    pub fn resolve(&self, allow_all: bool, quiet: bool) -> Result<Resolved> {
        let resolved = self.request().resolve(allow_all)?;
        if !resolved.skipped.is_empty() && !quiet {
            eprintln!(
                "note: --protocol all skips {} (no configuration for {}; give --crop, --min-depth \
                 and --max-depth to run them)",
                resolved.skipped.join(", "),
                self.dataset.name()
            );
        }
        Ok(resolved)
    }

    /// The ground-truth and prediction scales (PNG values per metre).
    pub fn scales(&self) -> Result<(DepthScale, DepthScale)> {
        Ok(self.request().scales()?)
    }
}

/// A central interval in percent: 0 < ci < 100.
pub fn parse_ci(s: &str) -> std::result::Result<f64, String> {
    let v: f64 = s.parse().map_err(|_| format!("{s:?} is not a number"))?;
    if v > 0.0 && v < 100.0 {
        Ok(v)
    } else {
        Err(format!(
            "the interval must lie strictly between 0 and 100 percent, got {v}"
        ))
    }
}

/// The name of each prediction set: None for a single set (the output keeps
/// its one-set form), else --name or the last component of the path, made
/// unique with the whole path where two coincide.
fn set_names(preds: &[PathBuf], names: &[String]) -> Result<Vec<Option<String>>> {
    if preds.len() <= 1 {
        if names.len() > 1 {
            bail!("{} --name values for {} --pred", names.len(), preds.len());
        }
        return Ok(vec![names.first().cloned()]);
    }
    if !names.is_empty() && names.len() != preds.len() {
        bail!(
            "give one --name per --pred ({} --pred, {} --name), or none",
            preds.len(),
            names.len()
        );
    }
    if !names.is_empty() {
        let mut seen = std::collections::HashSet::new();
        if let Some(dup) = names.iter().find(|n| !seen.insert(n.as_str())) {
            bail!("--name {dup} is given twice; each prediction set needs its own name");
        }
        return Ok(names.iter().cloned().map(Some).collect());
    }
    let short = |p: &PathBuf| {
        p.file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_else(|| p.display().to_string())
    };
    let shorts: Vec<String> = preds.iter().map(short).collect();
    Ok(preds
        .iter()
        .zip(&shorts)
        .map(|(p, s)| {
            let unique = shorts.iter().filter(|t| *t == s).count() == 1;
            Some(if unique {
                s.clone()
            } else {
                p.display().to_string()
            })
        })
        .collect())
}

/// The (ground truth, prediction) pairs of a list file, two directories or two files.
pub fn pairing_of(pairs: Option<&Path>, gt: Option<&Path>, pred: Option<&Path>) -> Result<Pairing> {
    match pair_inputs(pairs, gt, pred) {
        Some(pairing) => Ok(pairing?),
        None => bail!("give --gt and --pred (files or directories), or --pairs FILE"),
    }
}

/// `extra`: a key and value added to the --json document (the npz path's ratio statistics).
fn emit(
    args: &EvalArgs,
    resolved: &Resolved,
    results: &[ProtocolResult],
    failed: &[Failure],
    extra: Option<(&str, serde_json::Value)>,
) -> Result<()> {
    // When stdout carries data (JSON or CSV), the people's table goes to stderr.
    let csv_to_stdout = args.per_image.as_deref().is_some_and(p3d_tools::io::is_stdio);
    let data_on_stdout = args.json.as_deref() == Some("-") || csv_to_stdout;
    let c = &results[0].config;
    let mut people = String::new();
    if args.format.is_none() {
        people += &format!(
            "dataset {}, split {}, {} pair(s), {} failed\n",
            c.dataset.name(),
            c.split.name(),
            results.iter().map(|r| r.images.len()).max().unwrap_or(0),
            failed.len()
        );
    }
    people += &match args.format {
        Some(f) => paper_table::render(&paper_table::rows_of(results), f, args.decimals as usize),
        None => report::table(results),
    };
    if !data_on_stdout {
        print!("{people}");
    } else if !args.quiet {
        eprint!("{people}");
    }
    if let Some(target) = &args.json {
        let mut doc = report::request_document(resolved, results, failed);
        if let (Some((key, value)), serde_json::Value::Object(map)) = (extra, &mut doc) {
            map.insert(key.to_string(), value);
        }
        report::write_json(target, &doc).context("writing --json")?;
    }
    if let Some(path) = &args.per_image {
        report::write_per_image_csv(path, results)?;
    }
    if let Some(path) = &args.summary {
        report::write_summary(path, results)?;
    }
    Ok(())
}
