//! `p3d-tools viz`: colour-mapped depth PNGs, error maps,
//! `RGB | GT | prediction | error` strips and iBims-1 edge pictures. The pictures are made by
//! `p3d_tools::viz`; this file reads, pairs and writes.
use crate::cmd::Outcome;
use anyhow::{bail, Context, Result};
use clap::{Args, Subcommand};
use image::Rgb;
use p3d_tools::batch::{self, map_tree, BatchFlags, BatchReport, Done, PICTURE_EXTENSIONS};
use p3d_tools::eval::pairs::{last_digits, DEPTH_EXTENSIONS};
use p3d_tools::io::{list_files, read_depth, read_rgb, DepthScale};
use p3d_tools::viz::{
    self, colourise, colourise_error, error_map, parse_hex_colour, percentile_range, range_text,
    with_colour_bar, write_png, Cmap, Range, StripStyle,
};
use p3d_tools::DepthMap;
use std::collections::HashMap;
use std::path::{Path, PathBuf};

const AFTER_HELP: &str = "\
Examples:
  p3d-tools viz depth pred/00012.npy pred_00012.png --range 0,10 --colorbar
  p3d-tools viz depth nyu/test vis/gt --per-image --cmap magma
  p3d-tools viz error --gt nyu/test/00012.png --pred pred/00012.npy --out err_00012.png
  p3d-tools viz strip --rgb-dir nyu/rgb --gt-dir nyu/gt --pred-dir pred \\
      --ids 00012,00045 --out strips
  p3d-tools viz edges --gt ibims/office_01.mat --pred preds/office_01_results.mat \
      -o office_01_edges.png --planes

Every picture is an 8-bit RGB PNG, written atomically, with its colour range in
tEXt chunks (p3d-range = MIN,MAX, p3d-cmap, p3d-unit). Invalid pixels (0, negative
or non-finite depth; no ground truth in an error map) get --invalid-color.";

/// Colour-mapped depth, error maps and RGB | GT | prediction | error strips.
#[derive(Args, Debug)]
#[command(after_help = AFTER_HELP)]
pub struct VizArgs {
    #[command(subcommand)]
    what: VizCommand,
}

#[derive(Subcommand, Debug)]
enum VizCommand {
    /// Colour-map depth files (one file, or a tree mirrored to PNGs).
    Depth(DepthArgs),
    /// Colour-map the per-pixel abs_rel error |gt - pred| / gt.
    Error(ErrorArgs),
    /// One PNG per id: RGB | GT | prediction | error, GT and prediction on one range.
    Strip(StripArgs),
    /// One iBims-1 image: depth edges matched, missed and spurious (and plane errors).
    Edges(EdgesArgs),
}

/// Options every picture shares.
#[derive(Args, Debug)]
struct Look {
    /// Colour of invalid pixels, RRGGBB hex, e.g. --invalid-color 000000.
    #[arg(long, value_name = "RRGGBB", default_value = "808080", value_parser = parse_hex_colour)]
    invalid_color: Rgb<u8>,
    /// PNG depth values per metre (NYU, ScanNet: 1000; KITTI: 256); .npy/.exr/.pfm are
    /// metres. E.g. --depth-scale 256.
    #[arg(long, value_name = "S", default_value_t = 1000.0)]
    depth_scale: f32,
}

const DEPTH_HELP: &str = "\
Examples:
  # One map, fixed 0..10 m (the default), turbo, with a colour bar:
  p3d-tools viz depth pred/00012.npy pred_00012.png --colorbar
  # A tree of KITTI ground truths (PNG / 256), each on its own 2nd-98th percentile range:
  p3d-tools viz depth kitti/gt vis/kitti_gt --per-image --depth-scale 256 --cmap magma
  # A fixed range shared by all pictures, black holes:
  p3d-tools viz depth pred/ vis/pred --range 0.5,8 --invalid-color 000000

A directory IN is mirrored under OUT (a.npy -> OUT/a.png); outputs that exist are
skipped (--overwrite recomputes); a bad file is listed and makes the exit status 1.
A value maps to t = (v - MIN) / (MAX - MIN), clamped to 0..1 (a constant map under
--per-image: t = 0.5). The range is stored in the PNG's tEXt (p3d-range) and drawn as
tick labels on the --colorbar.";

/// Colour-map depth maps to PNGs.
#[derive(Args, Debug)]
#[command(after_help = DEPTH_HELP)]
struct DepthArgs {
    /// A depth file (.png 16-bit, .npy, .exr, .pfm) or a directory tree of them, e.g. pred/.
    input: PathBuf,
    /// The PNG to write, or (for a directory IN, or an existing directory) the folder, e.g. vis/.
    output: PathBuf,
    /// The colour map, e.g. --cmap magma.
    #[arg(long, value_enum, default_value = "turbo")]
    cmap: Cmap,
    /// Fixed range MIN,MAX in metres shared by all pictures (default 0,10), e.g. --range 0,80.
    #[arg(long, value_name = "MIN,MAX", conflicts_with = "per_image")]
    range: Option<Range>,
    /// Each picture on its own range: the 2nd to 98th percentile of its valid pixels.
    #[arg(long)]
    per_image: bool,
    /// Append a vertical colour bar with tick labels (metres) on the right.
    #[arg(long)]
    colorbar: bool,
    #[command(flatten)]
    look: Look,
    #[command(flatten)]
    batch: BatchFlags,
}

const ERROR_HELP: &str = "\
Examples:
  p3d-tools viz error --gt nyu/test/00012.png --pred pred/00012.npy --out err_00012.png
  p3d-tools viz error --gt gt.png --pred pred.png --out err.png --max-error 0.25 --colorbar

The error is abs_rel |g - p| / g where the ground truth is valid (finite, > 0),
coloured over 0..--max-error (0 = the colour map's first colour, larger errors
saturate); no ground truth -> --invalid-color; a non-finite prediction where the
ground truth is valid counts as the largest error. GT and prediction must have
the same size.";

/// Colour-map the per-pixel abs_rel error of a prediction.
#[derive(Args, Debug)]
#[command(after_help = ERROR_HELP)]
struct ErrorArgs {
    /// The ground-truth depth, e.g. --gt nyu/test/00012.png.
    #[arg(long, value_name = "GT")]
    gt: PathBuf,
    /// The predicted depth (same size), e.g. --pred pred/00012.npy.
    #[arg(long, value_name = "PRED")]
    pred: PathBuf,
    /// The PNG to write, e.g. --out err_00012.png.
    #[arg(long, value_name = "OUT.png")]
    out: PathBuf,
    /// The abs_rel at the top of the colour map, e.g. --max-error 0.25.
    #[arg(long, value_name = "E", default_value_t = 0.5)]
    max_error: f32,
    /// The colour map, e.g. --cmap inferno.
    #[arg(long, value_enum, default_value = "magma")]
    cmap: Cmap,
    /// Append a vertical colour bar (abs_rel) on the right.
    #[arg(long)]
    colorbar: bool,
    #[command(flatten)]
    look: Look,
}

const STRIP_HELP: &str = "\
Examples:
  p3d-tools viz strip --rgb-dir nyu/rgb --gt-dir nyu/gt --pred-dir pred \\
      --ids 00012,00045 --out strips
  # the ids of a BTS split file (first column, extension dropped):
  p3d-tools viz strip --rgb-dir sync --gt-dir sync --pred-dir pred \\
      --list nyudepthv2_test_files_with_gt.txt --out strips --range 0,10

Files are found by id in each folder: the relative path without extension
(bathroom/rgb_00045), else the same folder and last run of digits in the file
name (rgb_00045 meets sync_depth_00045), else the digits alone where unique.
GT and prediction share one range: --range, or the GT's 2nd-98th percentile.
Each strip is OUT/ID.png, 4 x the image width; RGB, GT and prediction must have
one size.";

/// Side-by-side strips: RGB | GT | prediction | error.
#[derive(Args, Debug)]
#[command(after_help = STRIP_HELP)]
struct StripArgs {
    /// The folder of RGB images, e.g. --rgb-dir nyu/rgb.
    #[arg(long, value_name = "DIR")]
    rgb_dir: PathBuf,
    /// The folder of ground-truth depth maps, e.g. --gt-dir nyu/gt.
    #[arg(long, value_name = "DIR")]
    gt_dir: PathBuf,
    /// The folder of predicted depth maps, e.g. --pred-dir pred/nyu.
    #[arg(long, value_name = "DIR")]
    pred_dir: PathBuf,
    /// Comma-separated ids, e.g. --ids 00012,bathroom/rgb_00045.
    #[arg(
        long,
        value_name = "ID,..",
        value_delimiter = ',',
        required_unless_present = "list",
        conflicts_with = "list"
    )]
    ids: Vec<String>,
    /// A file of ids, one per line (a split file's first column works), e.g. --list ids.txt.
    #[arg(long, value_name = "FILE")]
    list: Option<PathBuf>,
    /// The folder for the strips (OUT/ID.png), e.g. --out strips.
    #[arg(long, value_name = "DIR")]
    out: PathBuf,
    /// Depth colour map, e.g. --cmap viridis.
    #[arg(long, value_enum, default_value = "turbo")]
    cmap: Cmap,
    /// Fixed depth range MIN,MAX in metres for GT and prediction, e.g. --range 0,10.
    #[arg(long, value_name = "MIN,MAX")]
    range: Option<Range>,
    /// The abs_rel at the top of the error colour map, e.g. --max-error 0.25.
    #[arg(long, value_name = "E", default_value_t = 0.5)]
    max_error: f32,
    /// Error colour map, e.g. --error-cmap inferno.
    #[arg(long, value_enum, default_value = "magma")]
    error_cmap: Cmap,
    #[command(flatten)]
    look: Look,
    #[command(flatten)]
    batch: BatchFlags,
}

pub fn run(args: VizArgs) -> Result<Outcome> {
    match args.what {
        VizCommand::Depth(a) => run_depth(a),
        VizCommand::Error(a) => run_error(a),
        VizCommand::Strip(a) => run_strip(a),
        VizCommand::Edges(a) => run_edges(a),
    }
}

fn outcome(report: &BatchReport, what: &str) -> Outcome {
    report.print(what);
    if report.failed.is_empty() {
        Outcome::Success
    } else {
        Outcome::SomeFailed
    }
}

fn check_scale(s: f32) -> Result<()> {
    if !(s.is_finite() && s > 0.0) {
        bail!("--depth-scale must be > 0; got {s}");
    }
    Ok(())
}

fn run_depth(a: DepthArgs) -> Result<Outcome> {
    check_scale(a.look.depth_scale)?;
    let scale = DepthScale::png(a.look.depth_scale);
    let fixed = a.range.unwrap_or(Range { min: 0.0, max: 10.0 });
    let one = |input: &Path, out: &Path| -> Result<Range, String> {
        let map = read_depth(input, scale).map_err(|e| e.to_string())?;
        let range = if a.per_image {
            percentile_range(&map, 2.0, 98.0)
                .ok_or_else(|| format!("{}: no valid pixel for a per-image range", input.display()))?
        } else {
            fixed
        };
        let mut img = colourise(&map, range, a.cmap, a.look.invalid_color);
        if a.colorbar {
            img = with_colour_bar(&img, range, a.cmap);
        }
        write_png(out, &img, &range_text(range, a.cmap, "m")).map_err(|e| e.to_string())?;
        Ok(range)
    };
    if a.input.is_file() {
        let out = if a.output.is_dir() {
            a.output
                .join(Path::new(a.input.file_name().unwrap_or_default()).with_extension("png"))
        } else {
            a.output.clone()
        };
        let range = one(&a.input, &out).map_err(anyhow::Error::msg)?;
        println!(
            "{}: {} over {}..{} m",
            out.display(),
            a.cmap.name(),
            range.min,
            range.max
        );
        return Ok(Outcome::Success);
    }
    // A tree, mirrored with every file becoming a .png.
    let report = map_tree(
        &a.input,
        &a.output,
        &DEPTH_EXTENSIONS,
        Some("png"),
        &a.batch,
        "viz depth",
        |i, o| one(i, o).map(|_| ()),
    )?;
    Ok(outcome(&report, "viz depth"))
}

fn check_max_error(e: f32) -> Result<()> {
    if !(e.is_finite() && e > 0.0) {
        bail!("--max-error must be > 0; got {e}");
    }
    Ok(())
}

/// Reads GT and prediction and computes the error map; errors name the files.
fn read(path: &Path, scale: DepthScale) -> Result<DepthMap, String> {
    read_depth(path, scale).map_err(|e| e.to_string())
}

fn read_error(gt: &Path, pred: &Path, scale: DepthScale) -> Result<(DepthMap, DepthMap, DepthMap), String> {
    let g = read_depth(gt, scale).map_err(|e| e.to_string())?;
    let p = read_depth(pred, scale).map_err(|e| e.to_string())?;
    let err = error_map(&g, &p).map_err(|e| format!("{} vs {}: {e}", gt.display(), pred.display()))?;
    Ok((g, p, err))
}

fn run_error(a: ErrorArgs) -> Result<Outcome> {
    check_scale(a.look.depth_scale)?;
    check_max_error(a.max_error)?;
    let (_, _, err) =
        read_error(&a.gt, &a.pred, DepthScale::png(a.look.depth_scale)).map_err(anyhow::Error::msg)?;
    let range = Range {
        min: 0.0,
        max: a.max_error,
    };
    let mut img = colourise_error(&err, a.max_error, a.cmap, a.look.invalid_color);
    if a.colorbar {
        img = with_colour_bar(&img, range, a.cmap);
    }
    write_png(&a.out, &img, &range_text(range, a.cmap, "abs_rel"))?;
    println!(
        "{}: abs_rel, {} over 0..{}",
        a.out.display(),
        a.cmap.name(),
        a.max_error
    );
    Ok(Outcome::Success)
}

/// The files of one folder, found by id (see STRIP_HELP).
struct Folder {
    root: PathBuf,
    by_stem: HashMap<String, PathBuf>,
    by_folder_digits: HashMap<String, Vec<PathBuf>>,
    by_digits: HashMap<String, Vec<PathBuf>>,
}

fn stem_id(rel: &Path) -> String {
    rel.with_extension("").to_string_lossy().replace('\\', "/")
}

fn folder_key(rel: &Path, digits: &str) -> String {
    let parent = rel
        .parent()
        .map(|p| p.to_string_lossy().replace('\\', "/"))
        .unwrap_or_default();
    format!("{parent}/{digits}")
}

impl Folder {
    fn index(root: &Path, extensions: &[&str]) -> Result<Folder> {
        if !root.is_dir() {
            bail!("{}: not a directory", root.display());
        }
        let mut f = Folder {
            root: root.to_path_buf(),
            by_stem: HashMap::new(),
            by_folder_digits: HashMap::new(),
            by_digits: HashMap::new(),
        };
        for rel in list_files(root, extensions)? {
            if let Some(d) = last_digits(&rel) {
                f.by_folder_digits
                    .entry(folder_key(&rel, &d))
                    .or_default()
                    .push(rel.clone());
                f.by_digits.entry(d).or_default().push(rel.clone());
            }
            f.by_stem.insert(stem_id(&rel), rel);
        }
        Ok(f)
    }

    fn find(&self, id: &str) -> Result<PathBuf, String> {
        let rel = Path::new(id);
        for key in [id.to_string(), stem_id(rel)] {
            if let Some(p) = self.by_stem.get(&key) {
                return Ok(self.root.join(p));
            }
        }
        let none = || format!("{}: no file for id {id:?}", self.root.display());
        let digits = last_digits(rel).ok_or_else(none)?;
        for hits in [
            self.by_folder_digits.get(&folder_key(rel, &digits)),
            self.by_digits.get(&digits),
        ]
        .into_iter()
        .flatten()
        {
            match hits.as_slice() {
                [one] => return Ok(self.root.join(one)),
                [] => {}
                many => {
                    return Err(format!(
                        "{}: id {id:?} is ambiguous ({} files end in {digits}, e.g. {})",
                        self.root.display(),
                        many.len(),
                        many[0].display()
                    ))
                }
            }
        }
        Err(none())
    }
}

/// Ids from a file: one per line, first whitespace-separated column, extension
/// dropped; blank lines and `#` comments skipped.
fn read_ids(path: &Path) -> Result<Vec<String>> {
    let text = std::fs::read_to_string(path).with_context(|| format!("{}", path.display()))?;
    Ok(text
        .lines()
        .filter_map(|l| l.split_whitespace().next())
        .filter(|t| !t.starts_with('#'))
        .map(|t| stem_id(Path::new(t)))
        .collect())
}

fn run_strip(a: StripArgs) -> Result<Outcome> {
    check_scale(a.look.depth_scale)?;
    check_max_error(a.max_error)?;
    let ids: Vec<String> = match &a.list {
        Some(list) => read_ids(list)?,
        None => a
            .ids
            .iter()
            .map(|s| s.trim().to_string())
            .filter(|s| !s.is_empty())
            .collect(),
    };
    if ids.is_empty() {
        bail!("no ids to draw (give --ids or a non-empty --list)");
    }
    let rgb_dir = Folder::index(&a.rgb_dir, &PICTURE_EXTENSIONS)?;
    let gt_dir = Folder::index(&a.gt_dir, &DEPTH_EXTENSIONS)?;
    let pred_dir = Folder::index(&a.pred_dir, &DEPTH_EXTENSIONS)?;
    let scale = DepthScale::png(a.look.depth_scale);
    let ids = a.batch.prepare(ids);
    let report = batch::run(
        &ids,
        |id| id.clone(),
        "viz strip",
        a.batch.quiet,
        |id| {
            let out = a.out.join(format!("{id}.png"));
            if out.exists() && !a.batch.overwrite {
                return Ok(Done::Skipped);
            }
            let (rgb_path, gt_path, pred_path) = (rgb_dir.find(id)?, gt_dir.find(id)?, pred_dir.find(id)?);
            let rgb = read_rgb(&rgb_path).map_err(|e| e.to_string())?;
            let (gt, pred) = (read(&gt_path, scale)?, read(&pred_path, scale)?);
            let style = StripStyle {
                range: a.range,
                cmap: a.cmap,
                error_cmap: a.error_cmap,
                max_error: a.max_error,
                invalid: a.look.invalid_color,
            };
            let (strip, range) = viz::strip(&rgb, &gt, &pred, style).map_err(|e| {
                format!(
                    "{} | {} | {}: {e}",
                    rgb_path.display(),
                    gt_path.display(),
                    pred_path.display()
                )
            })?;
            let mut text = range_text(range, a.cmap, "m");
            text.push(("p3d-error-range".into(), format!("0,{}", a.max_error)));
            text.push(("p3d-error-cmap".into(), a.error_cmap.name().into()));
            text.push(("p3d-panels".into(), "rgb|gt|pred|abs_rel".into()));
            write_png(&out, &strip, &text).map_err(|e| e.to_string())?;
            Ok(Done::Written)
        },
    );
    Ok(outcome(&report, "viz strip"))
}

const EDGES_HELP: &str = "\
Examples:
  p3d-tools viz edges --gt ibims/office_01.mat --pred preds/office_01_results.mat \\
      -o office_01_edges.png
  # with the planes tinted by their orientation error, the numbers as JSON on stdout:
  p3d-tools viz edges --gt ibims/office_01.mat --pred preds/office_01.npy -o office_01_edges.png \\
      --planes --json -

Where a prediction's geometry fails on one iBims-1 image, drawn over its RGB
(data.rgb, dimmed to grey). The predicted edges are the official script's
(v0.9: Canny of the min-max normalised prediction, sigma sqrt(2), thresholds
0.1/0.2), the radius its DBE radius, 10 px (strictly within):
  green   (00ff00) ground-truth edge pixel, a predicted edge within 10 px
  red     (ff0000) ground-truth edge pixel, no predicted edge within 10 px (missed)
  cyan    (00ffff) predicted edge pixel, a ground-truth edge within 10 px
  magenta (ff00ff) predicted edge pixel farther than 10 px from every ground-truth edge
Where a predicted edge pixel lies on a ground-truth edge pixel the ground-truth
colour is drawn (JSON: edges.coincident). With --planes each annotated plane's
valid pixels (both masks, ground truth and prediction) are tinted by pe_ori on
--plane-cmap over 0..--max-ori degrees (clamped); planes under the 5 % rule
(fewer than 15360 valid pixels: no error) are hatched grey. A legend strip below
the image (its height in the PNG's tEXt p3d-legend-height and in the JSON)
gives the colour key and the numbers: edge pixel counts, dbe_acc and dbe_com
(px, as eval --dataset ibims reports them), and with --planes each plane's
kind, label, pe_fla (cm) and pe_ori (deg).

stdout: one summary line (counts, dbe_acc, dbe_com) and one line per plane;
with --json - the JSON goes to stdout and the lines to stderr. The plane
numbers are computed and printed with or without --planes.

A prediction is NAME_results.mat (pred_depths) or any depth file (.npy, .exr,
.pfm, .png divided by --depth-scale); NaN and 0 mean no prediction. It must
have the ground truth's size. A missing or unreadable file, a .mat without a
needed field, or a size mismatch: exit 2, naming the file and the reason, and
no picture is written.";

/// Depth edges and plane errors of one iBims-1 prediction, as a picture.
#[derive(Args, Debug)]
#[command(after_help = EDGES_HELP)]
struct EdgesArgs {
    /// The iBims-1 ground truth NAME.mat (struct `data` with rgb, depth, edges,
    /// masks and plane tables), e.g. --gt ibims/office_01.mat.
    #[arg(long, value_name = "NAME.mat")]
    gt: PathBuf,
    /// The prediction: NAME_results.mat (pred_depths, metres) or a depth file,
    /// e.g. --pred preds/office_01_results.mat.
    #[arg(long, value_name = "PRED")]
    pred: PathBuf,
    /// The PNG to write, e.g. -o office_01_edges.png.
    #[arg(short = 'o', long, value_name = "OUT.png")]
    out: PathBuf,
    /// Tint the annotated planes by their orientation error and list them in the
    /// legend (off by default: the edges read best alone), e.g. --planes.
    #[arg(long)]
    planes: bool,
    /// The pe_ori, in degrees, at the top of the plane colour map, e.g. --max-ori 5.
    #[arg(long, value_name = "DEG", default_value_t = 10.0)]
    max_ori: f64,
    /// The plane colour map, e.g. --plane-cmap turbo.
    #[arg(long, value_enum, default_value = "viridis")]
    plane_cmap: Cmap,
    /// Write the numbers as JSON to a file, or `-` for stdout (the summary lines
    /// then go to stderr), e.g. --json edges.json.
    #[arg(long, value_name = "FILE|-")]
    json: Option<String>,
    /// PNG prediction values per metre (.mat, .npy, .exr, .pfm are metres), e.g. --depth-scale 256.
    #[arg(long, value_name = "S", default_value_t = 1000.0)]
    depth_scale: f32,
}

fn run_edges(a: EdgesArgs) -> Result<Outcome> {
    use p3d_tools::eval::ibims::picture as edges;
    use p3d_tools::eval::ibims::scene::{read_prediction, Scene};
    check_scale(a.depth_scale)?;
    if !(a.max_ori.is_finite() && a.max_ori > 0.0) {
        bail!("--max-ori must be > 0 degrees; got {}", a.max_ori);
    }
    // One decode of the ground-truth file for the scene and its RGB.
    let mat = p3d_tools::io::mat::read_mat(&a.gt)?;
    let scene = Scene::from_mat(&mat)?;
    let rgb = edges::scene_rgb(&mat)?;
    let (ph, pw, pred) = read_prediction(&a.pred, a.depth_scale)?;
    if (ph, pw) != (scene.height, scene.width) {
        bail!(
            "{} is {ph}x{pw} (HxW) but the ground truth {} is {}x{}; the iBims-1 protocol \
             compares them pixel by pixel (no resize)",
            a.pred.display(),
            a.gt.display(),
            scene.height,
            scene.width
        );
    }
    let analysis = edges::analyse(&scene, &pred)
        .map_err(|e| anyhow::anyhow!("{} vs {}: {e}", a.gt.display(), a.pred.display()))?;
    let style = edges::EdgeStyle {
        planes: a.planes,
        max_ori_deg: a.max_ori,
        cmap: a.plane_cmap,
    };
    let picture = edges::draw(&analysis, &rgb, &style).with_context(|| a.gt.display().to_string())?;
    let legend_height = edges::legend_height(&analysis, &style);
    let text = vec![
        ("p3d-legend-height".to_string(), legend_height.to_string()),
        (
            "p3d-edge-colours".to_string(),
            "gt_matched=00ff00,gt_missed=ff0000,pred_matched=00ffff,pred_spurious=ff00ff".to_string(),
        ),
        ("p3d-pe-ori-range".to_string(), format!("0,{}", a.max_ori)),
        ("p3d-cmap".to_string(), a.plane_cmap.name().to_string()),
        (
            "Software".to_string(),
            format!("p3d-tools {}", env!("CARGO_PKG_VERSION")),
        ),
    ];
    write_png(&a.out, &picture, &text)?;
    let mut lines = edges::summary_lines(&scene.name, &analysis);
    lines.push(format!(
        "{}: {}x{} (the image and a {legend_height} px legend below it)",
        a.out.display(),
        picture.width(),
        picture.height()
    ));
    let json_to_stdout = a.json.as_deref() == Some("-");
    for line in &lines {
        if json_to_stdout {
            eprintln!("{line}");
        } else {
            println!("{line}");
        }
    }
    if let Some(target) = &a.json {
        let mut doc = edges::summary_json(&analysis);
        if let serde_json::Value::Object(map) = &mut doc {
            map.insert("image".into(), scene.name.clone().into());
            map.insert("gt".into(), a.gt.display().to_string().into());
            map.insert("pred".into(), a.pred.display().to_string().into());
            map.insert("out".into(), a.out.display().to_string().into());
            map.insert("legend_height".into(), legend_height.into());
            map.insert("planes_drawn".into(), a.planes.into());
        }
        p3d_tools::eval::report::write_json(target, &doc).context("writing --json")?;
    }
    Ok(Outcome::Success)
}
