//! `eval --report report.html` and `compare --report`: self-contained HTML
//! pages (no network, no script; readable on screen and on paper). The eval
//! page shows the settings in words, the summary table, per-scene bars,
//! per-image histograms, abs_rel against the scene's mean depth, each metric
//! per depth band (with `--depth-bands`), and the worst images as
//! RGB | GT | prediction | error strips (PNG, inline) when RGB is given;
//! [`render_compare_html`] is the two-model page. Every chart has numbered
//! axes with labels and says its unit ([`charts`]).
use crate::depth::resize::{resize_rgb, RgbFilter};
use crate::depth::DepthMap;
use crate::error::Result;
use crate::eval::metrics::METRIC_NAMES;
use crate::eval::pairs::{last_digits, Pair};
use crate::eval::paper_table::{render, rows_of, Format, Row};
use crate::eval::protocol::{EvalConfig, GtWindow, ResizeRule};
use crate::eval::report::scene_summary;
use crate::eval::result::{ImageScore, ProtocolResult};
use crate::eval::scaling::Scaling;
use crate::io::{read_depth, read_rgb, DepthScale};
use crate::viz::{is_valid_depth, strip, ticks, Cmap, Range, StripStyle};
use base64::Engine;
use charts::{esc, figure, Axis, Series};
use image::{ImageEncoder, RgbImage};
use std::collections::HashMap;
use std::fmt::Write;
use std::path::{Path, PathBuf};

pub mod charts;
mod compare;

pub use compare::{render_compare_html, CompareInput};

/// How many of the worst images get a strip.
pub const WORST: usize = 12;

/// Everything the page shows.
pub struct ReportInput<'a> {
    pub results: &'a [ProtocolResult],
    /// The (ground truth, prediction) files of each image id.
    pub pairs: &'a [Pair],
    /// RGB images to draw the worst images with (looked up by id).
    pub rgb_dir: Option<&'a Path>,
    pub gt_scale: DepthScale,
    pub pred_scale: DepthScale,
    pub decimals: usize,
}

/// The page, or the first error (an unreadable RGB folder).
pub fn render_html(input: &ReportInput) -> Result<String> {
    let first = &input.results[0];
    let c = &first.config;
    let mut page = head(&format!(
        "p3d-tools eval: {} ({})",
        c.dataset.name(),
        c.protocol.name
    ));
    let _ = writeln!(
        page,
        "<h1>p3d-tools eval report</h1>\n<p>{} image(s) of <b>{}</b> scored under the <b>{}</b> protocol.</p>",
        first.images.len(),
        esc(c.dataset.name()),
        esc(c.protocol.name)
    );
    if input.results.len() > 1 {
        let _ = writeln!(
            page,
            "<p>The summary has all {} protocols; the settings and charts below are the <b>{}</b> protocol's.</p>",
            input.results.len(),
            esc(c.protocol.name)
        );
    }
    page += "<h2>Settings</h2>\n";
    page += &settings_html(c);

    page += "<h2>Summary</h2>\n";
    page += &summary_table(&rows_of(input.results), input.decimals);
    page += &format!("<p class=\"note\">{}</p>\n", esc(&units_sentence()));

    let scenes: Vec<(String, f64, String)> = scene_summary(std::slice::from_ref(first))
        .into_iter()
        .map(|s| (s.scene, s.metrics.abs_rel, format!("({} images)", s.images)))
        .collect();
    page += "<h2>Per scene</h2>\n";
    page += &if scenes.is_empty() {
        "<p>No images.</p>\n".to_string()
    } else {
        figure(
            &format!(
                "Per-scene mean abs_rel ({}; lower is better)",
                esc(unit("abs_rel"))
            ),
            &charts::hbars("per-scene abs_rel", &scenes, "mean abs_rel (unitless)"),
            "Scene: the first folder of the image id. Each bar: the mean over the scene's images.",
        )
    };

    page += "<h2>Per-image distributions</h2>\n<div class=\"row\">\n";
    let abs_rel: Vec<f64> = first.images.iter().map(|(_, s)| s.metrics.abs_rel).collect();
    let d1: Vec<f64> = first.images.iter().map(|(_, s)| s.metrics.d1).collect();
    page += &titled(
        "abs_rel per image (unitless; lower is better)",
        &charts::histogram("abs_rel", &abs_rel, 20, "abs_rel (unitless)"),
    );
    page += &titled(
        "δ<1.25 per image (fraction of pixels; higher is better)",
        &charts::histogram("δ<1.25", &d1, 20, "δ<1.25 (fraction of pixels)"),
    );
    page += "</div>\n";

    page += "<h2>Error against scene depth</h2>\n";
    page += &depth_scatter(first);

    if !c.bands.is_empty() {
        page += "<h2>Per depth band</h2>\n";
        page += &band_charts(&[first], &[None]);
    }

    let mut worst: Vec<&(String, ImageScore)> = first.images.iter().collect();
    worst.sort_by(|a, b| b.1.metrics.abs_rel.total_cmp(&a.1.metrics.abs_rel));
    worst.truncate(WORST);
    page += &format!("<h2>The {} worst images by abs_rel</h2>\n", worst.len());
    match input.rgb_dir {
        None => page += "<p>Give <code>--rgb DIR</code> to draw them as RGB | GT | prediction | error strips.</p>\n<ol>\n",
        Some(_) => {
            let _ = writeln!(
                page,
                "<p>Each strip: RGB | ground truth | prediction | per-pixel abs_rel error. {} \
                 Grey: no valid ground truth.</p>\n{}<ol class=\"strips\">",
                esc(&aligned_note(c)),
                error_scale("err-scale")
            );
        }
    }
    let rgb_index = input.rgb_dir.map(RgbIndex::new).transpose()?;
    let by_id: HashMap<&str, &Pair> = input.pairs.iter().map(|p| (p.id.as_str(), p)).collect();
    for (k, (id, s)) in worst.into_iter().enumerate() {
        let _ = write!(
            page,
            "<li><b>{}</b>: abs_rel {:.4}, δ<1.25 {:.4}",
            esc(id),
            s.metrics.abs_rel,
            s.metrics.d1
        );
        if let (Some(index), Some(pair)) = (&rgb_index, by_id.get(id.as_str())) {
            match strip_png(index, id, pair, input, c) {
                Ok((b64, range)) => {
                    let _ = write!(
                        page,
                        "<br><img alt=\"{0}\" src=\"data:image/png;base64,{b64}\"><br>{1}",
                        esc(id),
                        depth_scale(&format!("depth-{k}"), range)
                    );
                }
                Err(e) => {
                    let _ = write!(page, " <span class=\"warn\">(no strip: {})</span>", esc(&e));
                }
            }
        }
        page += "</li>\n";
    }
    page += "</ol>\n";
    page += &foot();
    Ok(page)
}

/// The document head with the style sheet, and the opening body.
fn head(title: &str) -> String {
    format!(
        "<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n<title>{}</title>\n<style>{STYLE}</style>\n</head>\n<body>\n",
        esc(title)
    )
}

fn foot() -> String {
    format!(
        "<p class=\"foot\">Made by p3d-tools {}. Metrics: {}.</p>\n</body>\n</html>\n",
        env!("CARGO_PKG_VERSION"),
        METRIC_NAMES.join(", ")
    )
}

// Dark ink on white, no colour carries meaning alone (values are printed),
// and figures are not split across printed pages.
const STYLE: &str = "body{font-family:sans-serif;margin:2em;color:#222;background:#fff;max-width:1400px}\
table{border-collapse:collapse;margin:0.5em 0}td,th{padding:4px 10px;border-bottom:1px solid #ccc;text-align:right}table.compare td{white-space:nowrap}\
td:first-child,th:first-child,td.l,th.l{text-align:left}.ci{color:#555;font-size:85%}.row{display:flex;gap:2em;flex-wrap:wrap}\
table.settings td{text-align:left}table.settings th{text-align:left;white-space:nowrap;vertical-align:top}\
figure{margin:0.8em 0;break-inside:avoid;page-break-inside:avoid}figcaption,.note{color:#444;font-size:90%;max-width:60em}\
.chart-title{font-weight:bold;margin-bottom:4px}img{max-width:100%;margin:4px 0}.warn{color:#a00}\
.foot{color:#666;font-size:85%}svg text{font-size:11px;fill:#222}svg .axis-label{font-size:12px}\
svg .count{fill:#444}svg .grid{stroke:#ddd;stroke-width:1}svg .axis{stroke:#333;stroke-width:1}\
svg .whisker{stroke:#111;stroke-width:1.2;fill:none}svg .diagonal{stroke:#a00;stroke-width:1.2;stroke-dasharray:5 3}\
svg.scatter circle{fill:#4878a8;fill-opacity:0.7;stroke:#1d3d5e;stroke-width:0.6}\
li{margin-bottom:0.8em;break-inside:avoid;page-break-inside:avoid}\
@media print{body{margin:0.5cm;font-size:10pt}h2{break-after:avoid;page-break-after:avoid}}";

/// The unit of a metric (the error terms' arithmetic: depth in metres).
pub fn unit(metric: &str) -> &'static str {
    match metric {
        "sq_rel" | "rmse" => "m",
        "silog" => "unitless, x100",
        "d1" | "d2" | "d3" => "fraction of pixels",
        _ => "unitless",
    }
}

/// The name a reader knows a metric by.
pub fn label(metric: &str) -> String {
    match metric {
        "d1" => "δ<1.25".into(),
        "d2" => "δ<1.25²".into(),
        "d3" => "δ<1.25³".into(),
        m => m.into(),
    }
}

/// Which way a metric improves.
pub fn direction(metric: &str) -> &'static str {
    if matches!(metric, "d1" | "d2" | "d3") {
        "higher is better"
    } else {
        "lower is better"
    }
}

/// A chart title: the metric, its unit and which way is better.
fn metric_title(metric: &str) -> String {
    format!("{} ({}; {})", label(metric), unit(metric), direction(metric))
}

fn units_sentence() -> String {
    let parts: Vec<String> = METRIC_NAMES
        .iter()
        .map(|m| format!("{} {}", label(m), unit(m)))
        .collect();
    format!(
        "Units: {}. The δ columns are the fraction of valid pixels within the threshold (higher is better); \
         every other column is an error (lower is better).",
        parts.join(", ")
    )
}

fn titled(title: &str, body: &str) -> String {
    format!(
        "<div><div class=\"chart-title\">{}</div>\n{body}</div>\n",
        esc(title)
    )
}

fn metres(v: f64) -> String {
    if v.is_finite() {
        format!("{v} m")
    } else {
        "no cap".into()
    }
}

/// The protocol's settings in words: every [`EvalConfig`] field that
/// changes a number, and where its defaults came from.
pub fn settings_html(c: &EvalConfig) -> String {
    let p = &c.protocol;
    let clip = match (p.clip_before_scaling, p.clip_after_scaling) {
        (true, true) => "before and after scaling",
        (true, false) => "before scaling",
        (false, true) => "after scaling",
        (false, false) => "",
    };
    let caps = if clip.is_empty() {
        format!(
            "predictions are not clipped (caps {} to {})",
            metres(c.min_depth),
            metres(c.max_depth)
        )
    } else {
        format!(
            "predictions clipped to [{}, {}] {clip}",
            metres(c.min_depth),
            metres(c.max_depth)
        )
    };
    let caps = match p.final_floor {
        Some(f) => format!("{caps}; finally floored at {f}"),
        None => caps,
    };
    let window = match c.window {
        GtWindow::Full => "the whole ground-truth frame".to_string(),
        GtWindow::KbPaste => "a 352x1216 KITTI-benchmark prediction is pasted into the full ground-truth frame at the kb window; pixels outside it are not scored".to_string(),
        GtWindow::Cut(crop) => format!("the ground truth is first cut to the {} window (as the code base's data loader does); crops are taken in the cut frame", crop.name()),
    };
    let scaling = match p.scaling {
        Scaling::None => "none: metric depth, scored as predicted".to_string(),
        Scaling::Median => {
            "median: each prediction times median(gt) / median(prediction) over its valid pixels".to_string()
        }
        Scaling::Mean => {
            "mean: each prediction times mean(gt) / mean(prediction) over its valid pixels".to_string()
        }
        Scaling::Lstsq => "least-squares scale and shift of each prediction to the ground truth".to_string(),
        Scaling::LstsqDisparity => {
            "the prediction is a disparity: least-squares scale and shift to 1 / gt, then depth = 1 / x"
                .to_string()
        }
    };
    let scaling = match c.alignment_max_res {
        Some(n) => {
            format!("{scaling}; the fit sees a copy subsampled to {n} columns when the frame is larger")
        }
        None => scaling,
    };
    let resize = match p.resize {
        ResizeRule::Refuse => {
            "a prediction of another size than the ground truth is not resized: the image fails".to_string()
        }
        r => format!("a prediction of another size is {}", r.describe()),
    };
    let mut rows: Vec<(&str, String)> = vec![
        (
            "Dataset",
            format!("{} (split {})", c.dataset.name(), c.split.name()),
        ),
        ("Protocol", format!("{}: {}", p.name, p.reference)),
        ("Crop", crop_words(c.crop)),
        ("Ground-truth frame", window),
        (
            "Valid ground truth",
            format!("{} < gt < {}", metres(c.gt_min), metres(c.gt_max)),
        ),
        ("Caps", caps),
        ("Scaling", scaling),
        ("Resize rule", resize),
    ];
    if !c.bands.is_empty() {
        let bands: Vec<String> = c.bands.iter().map(|b| band_name(*b)).collect();
        rows.push((
            "Depth bands",
            format!("{}: each scored on the pixels whose ground truth lies in it, after the whole image's scaling", bands.join(", ")),
        ));
    }
    rows.push(("Defaults from", c.source.to_string()));
    let mut out = String::from("<table class=\"settings\">\n");
    for (k, v) in rows {
        let _ = writeln!(out, "<tr><th>{k}</th><td>{}</td></tr>", esc(&v));
    }
    out + "</table>\n"
}

fn crop_words(crop: crate::depth::crop::Crop) -> String {
    use crate::depth::crop::Crop;
    let what = match crop {
        Crop::EigenNyu => "the NYU Eigen crop as BTS, AdaBins, ZoeDepth and P3Depth code it: rows 45:471, cols 41:601 of 480x640",
        Crop::EigenNyuToolbox => "the NYU toolbox's crop: rows 44:471, cols 40:601 of 480x640",
        Crop::Garg => "Garg et al.'s KITTI crop, as fractions of the image size",
        Crop::EigenKitti => "Eigen et al.'s KITTI crop, as fractions of the image size",
        Crop::Kb => "the KITTI-benchmark window, 352x1216 at the bottom centre",
        Crop::None => "none: the whole image",
    };
    format!("{} ({what})", crop.name())
}

/// `[a, b) m`
pub fn band_name((a, b): (f64, f64)) -> String {
    format!("[{a}, {b}) m")
}

/// The paper-order summary as an HTML table (the Markdown renderer's cells).
fn summary_table(rows: &[Row], decimals: usize) -> String {
    let md = render(rows, Format::Markdown, decimals);
    let mut out = String::from("<table>\n");
    for (k, line) in md.lines().enumerate() {
        if k == 1 {
            continue; // the Markdown rule
        }
        let cells: Vec<&str> = line.trim_matches('|').split('|').map(str::trim).collect();
        let is_ci = k > 1 && cells[0].is_empty();
        let tag = if k == 0 { "th" } else { "td" };
        out += if is_ci { "<tr class=\"ci\">" } else { "<tr>" };
        for cell in cells {
            let _ = write!(out, "<{tag}>{}</{tag}>", esc(cell));
        }
        out += "</tr>\n";
    }
    out + "</table>\n"
}

/// Per-image abs_rel against the scene's mean valid ground-truth depth.
fn depth_scatter(r: &ProtocolResult) -> String {
    let points: Vec<(f64, f64, String)> = r
        .images
        .iter()
        .filter_map(|(id, s)| {
            let d = s.mean_gt_depth?;
            (d.is_finite() && s.metrics.abs_rel.is_finite()).then(|| {
                (
                    d,
                    s.metrics.abs_rel,
                    format!("{id}: {d:.2} m, abs_rel {:.4}", s.metrics.abs_rel),
                )
            })
        })
        .collect();
    if points.is_empty() {
        return "<p>No image has a mean ground-truth depth to plot.</p>\n".into();
    }
    let (xs, ys): (Vec<f64>, Vec<f64>) = points.iter().map(|p| (p.0, p.1)).unzip();
    let x = Axis::new(
        "mean valid ground-truth depth of the image (m)",
        min(&xs),
        max(&xs),
    );
    let y = Axis::from_zero("abs_rel (unitless)", max(&ys));
    let left_out = r.images.len() - points.len();
    figure(
        "abs_rel per image against the scene's mean depth (x: m; y: unitless, lower is better)",
        &charts::scatter("abs_rel against mean ground-truth depth", &x, &y, &points, false),
        &format!(
            "One point per image ({} of {}{}): x, the mean of its valid ground truth; y, its abs_rel. \
             A trend says whether far scenes are harder.",
            points.len(),
            r.images.len(),
            if left_out > 0 {
                "; the others have no finite value"
            } else {
                ""
            }
        ),
    )
}

fn min(v: &[f64]) -> f64 {
    v.iter().copied().fold(f64::INFINITY, f64::min)
}

fn max(v: &[f64]) -> f64 {
    v.iter().copied().fold(f64::NEG_INFINITY, f64::max)
}

/// One chart per metric: bars per depth band (one per result, side by side)
/// with the image count under each; `names` label the results.
fn band_charts(results: &[&ProtocolResult], names: &[Option<&str>]) -> String {
    let means: Vec<_> = results.iter().map(|r| r.band_means()).collect();
    let bands = &results[0].config.bands;
    let categories: Vec<String> = bands.iter().map(|b| band_name(*b)).collect();
    let notes: Vec<String> = (0..bands.len())
        .map(|b| {
            let counts: Vec<String> = means.iter().map(|m| m[b].images.to_string()).collect();
            format!("n = {}", counts.join(" / "))
        })
        .collect();
    let ci = results[0].ci.as_ref().map(|c| c.ci);
    let mut out = format!(
        "<p class=\"note\">Each bar: the mean over the images with valid pixels in the band, of the metric on those \
         pixels only (after the whole image's scaling). Under each band: n, the number of such images{}.{}</p>\n<div class=\"row\">\n",
        if results.len() > 1 { " for each model" } else { "" },
        match ci {
            Some(ci) if results.len() == 1 => format!(" Whiskers: the {ci}% bootstrap interval over those images."),
            _ => String::new(),
        }
    );
    for (k, m) in METRIC_NAMES.iter().enumerate() {
        let series: Vec<Series> = results
            .iter()
            .zip(&means)
            .enumerate()
            .map(|(i, (r, bm))| Series {
                name: names.get(i).copied().flatten().unwrap_or("").to_string(),
                colour: charts::COLOURS[i % 2],
                values: bm
                    .iter()
                    .map(|b| b.metrics.map_or(f64::NAN, |x| x.values()[k]))
                    .collect(),
                bounds: r
                    .ci
                    .as_ref()
                    .filter(|_| results.len() == 1)
                    .map(|c| c.band_bounds.iter().map(|b| b[k]).collect()),
            })
            .collect();
        let svg = charts::grouped_bars(
            &format!("{m} per depth band"),
            &categories,
            &notes,
            &series,
            &format!("{} ({})", label(m), unit(m)),
        );
        out += &titled(&format!("{} per depth band", metric_title(m)), &svg);
    }
    out + "</div>\n"
}

/// The sentence that says which predictions the strips draw.
fn aligned_note(c: &EvalConfig) -> String {
    match c.protocol.scaling {
        Scaling::None => "Predictions as scored (metric, no scaling).".into(),
        s => format!(
            "Predictions aligned for display by the protocol's {} fit over the frame's valid ground truth \
             (the scored fit uses the crop's pixels only).",
            s.name()
        ),
    }
}

/// The prediction as the protocol's scaling would align it, fitted on every
/// valid pixel of the frame (the strips show what was scored, not a
/// relative-depth model's raw output); unchanged where the fit is undefined.
fn aligned_for_display(gt: &DepthMap, pred: &DepthMap, c: &EvalConfig) -> DepthMap {
    let s = c.protocol.scaling;
    if s == Scaling::None || gt.shape() != pred.shape() {
        return pred.clone();
    }
    let disparity = s == Scaling::LstsqDisparity;
    let (mut g, mut p) = (Vec::new(), Vec::new());
    for (&gv, &pv) in gt.data().iter().zip(pred.data()) {
        let ok = is_valid_depth(gv) && (gv as f64) > c.gt_min && (gv as f64) < c.gt_max && pv.is_finite();
        if ok && (disparity || pv > 0.0) {
            g.push(if disparity { 1.0 / gv as f64 } else { gv as f64 });
            p.push(pv as f64);
        }
    }
    let Some((scale, shift)) = s.fit(&g, &p) else {
        return pred.clone();
    };
    let data = pred
        .data()
        .iter()
        .map(|&v| {
            let x = scale * v as f64 + shift;
            (if disparity { 1.0 / x.max(1e-3) } else { x }) as f32
        })
        .collect();
    DepthMap::new(pred.width(), pred.height(), data).unwrap_or_else(|_| pred.clone())
}

/// A colour map's gradient sampled for an SVG scale.
fn stops(cmap: Cmap) -> Vec<[u8; 3]> {
    (0..=16).map(|k| cmap.at(k as f64 / 16.0).0).collect()
}

/// The depth colour scale of one strip, numbered in metres.
fn depth_scale(id: &str, range: Range) -> String {
    let all = ticks(range);
    let last = all.len().saturating_sub(1);
    // Interior ticks too close to an end would print over its number.
    let t: Vec<(f64, String)> = all
        .into_iter()
        .enumerate()
        .map(|(k, (v, l))| (k, range.fraction(v), l))
        .filter(|(k, f, _)| *k == 0 || *k == last || (*f > 0.08 && *f < 0.92))
        .map(|(_, f, l)| (f, l))
        .collect();
    charts::colour_scale(
        id,
        &stops(StripStyle::default().cmap),
        &t,
        "depth (m), this image's ground-truth 2nd-98th percentile",
    )
}

/// The error maps' colour scale (abs_rel, 0 to the strip's top value).
fn error_scale(id: &str) -> String {
    let top = StripStyle::default().max_error;
    let range = Range { min: 0.0, max: top };
    let t: Vec<(f64, String)> = ticks(range)
        .into_iter()
        .map(|(v, l)| (range.fraction(v), l))
        .collect();
    charts::colour_scale(
        id,
        &stops(StripStyle::default().error_cmap),
        &t,
        &format!("per-pixel abs_rel |gt - pred| / gt (unitless; {top} and above: the top colour)"),
    )
}

/// RGB files under a folder, found by relative stem or by folder and digits
/// (`bathroom/rgb_00045.jpg` for the id `bathroom/rgb_00045` or `bathroom/00045`).
struct RgbIndex {
    by_key: HashMap<String, PathBuf>,
}

impl RgbIndex {
    fn new(root: &Path) -> Result<Self> {
        let mut by_key = HashMap::new();
        for rel in crate::io::list_files(root, &["png", "jpg", "jpeg", "bmp"])? {
            let path = root.join(&rel);
            let rel = rel.with_extension("");
            let parent = rel
                .parent()
                .map(|p| p.to_string_lossy().into_owned())
                .unwrap_or_default();
            by_key.insert(rel.to_string_lossy().into_owned(), path.clone());
            if let Some(d) = last_digits(&rel) {
                by_key
                    .entry(format!("{parent}/{d}"))
                    .or_insert_with(|| path.clone());
                by_key.entry(d).or_insert(path);
            }
        }
        Ok(RgbIndex { by_key })
    }

    fn find(&self, id: &str) -> Option<&PathBuf> {
        let rel = Path::new(id);
        let parent = rel
            .parent()
            .map(|p| p.to_string_lossy().into_owned())
            .unwrap_or_default();
        self.by_key.get(id).or_else(|| {
            let d = last_digits(rel)?;
            self.by_key
                .get(&format!("{parent}/{d}"))
                .or_else(|| self.by_key.get(&d))
        })
    }
}

/// The strip of one image as base64 PNG ([`half_png`]), with its depth range.
fn strip_png(
    index: &RgbIndex,
    id: &str,
    pair: &Pair,
    input: &ReportInput,
    c: &EvalConfig,
) -> std::result::Result<(String, Range), String> {
    let rgb_path = index
        .find(id)
        .ok_or_else(|| format!("no RGB image for {id} under --rgb"))?;
    let rgb = read_rgb(rgb_path).map_err(|e| e.to_string())?;
    let gt = read_depth(&pair.gt, input.gt_scale).map_err(|e| e.to_string())?;
    let pred = read_depth(&pair.pred, input.pred_scale).map_err(|e| e.to_string())?;
    let pred = aligned_for_display(&gt, &pred, c);
    let (img, range) = strip(&rgb, &gt, &pred, StripStyle::default()).map_err(|e| e.to_string())?;
    Ok((half_png(&img)?, range))
}

/// A strip as base64 PNG, halved in size (area filter) where its panels are
/// dataset-sized (240 rows and more), so a page of them stays light.
fn half_png(img: &RgbImage) -> std::result::Result<String, String> {
    let img = if img.height() >= 240 {
        resize_rgb(
            img,
            (img.width() / 2).max(1) as usize,
            (img.height() / 2).max(1) as usize,
            RgbFilter::Area,
        )
    } else {
        img.clone()
    };
    let mut png = Vec::new();
    image::codecs::png::PngEncoder::new(&mut png)
        .write_image(
            img.as_raw(),
            img.width(),
            img.height(),
            image::ExtendedColorType::Rgb8,
        )
        .map_err(|e| e.to_string())?;
    Ok(base64::engine::general_purpose::STANDARD.encode(png))
}
