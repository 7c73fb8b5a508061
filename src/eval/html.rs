//! `eval --report report.html`: one self-contained HTML page (no network, no
//! script from elsewhere): the summary table, per-scene means as a bar chart,
//! histograms of the per-image abs_rel and delta1, and the worst images as
//! RGB | GT | prediction | error strips (PNG, inline) when RGB is given.
use crate::depth::resize::{resize_rgb, RgbFilter};
use crate::error::Result;
use crate::eval::metrics::METRIC_NAMES;
use crate::eval::pairs::{last_digits, Pair};
use crate::eval::paper_table::{render, rows_of, Format, Row};
use crate::eval::report::scene_summary;
use crate::eval::result::ProtocolResult;
use crate::io::{read_depth, read_rgb, DepthScale};
use crate::viz::{strip, StripStyle};
use base64::Engine;
use image::ImageEncoder;
use std::collections::HashMap;
use std::fmt::Write;
use std::path::{Path, PathBuf};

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
    let mut page = String::new();
    let first = &input.results[0];
    let c = &first.config;
    let _ = write!(
        page,
        "<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n<title>p3d-tools eval: {} ({})</title>\n<style>{}</style>\n</head>\n<body>\n",
        esc(c.dataset.name()),
        esc(c.protocol.name),
        STYLE
    );
    let _ = writeln!(
        page,
        "<h1>p3d-tools eval report</h1>\n<p>Dataset <b>{}</b>, {} image(s), crop <b>{}</b>, caps {}..{} m. Protocol defaults from: {}.</p>",
        esc(c.dataset.name()),
        first.images.len(),
        esc(c.crop.name()),
        c.min_depth,
        c.max_depth,
        esc(c.source)
    );

    page += "<h2>Summary</h2>\n";
    page += &summary_table(&rows_of(input.results), input.decimals);

    page += &format!("<h2>Per-scene mean abs_rel ({})</h2>\n", esc(c.protocol.name));
    let scenes: Vec<(String, f64)> = scene_summary(std::slice::from_ref(first))
        .into_iter()
        .map(|s| (s.scene, s.metrics.abs_rel))
        .collect();
    page += &bar_chart(&scenes);

    page += "<h2>Per-image distributions</h2>\n<div class=\"row\">\n";
    let abs_rel: Vec<f64> = first.images.iter().map(|(_, s)| s.metrics.abs_rel).collect();
    let d1: Vec<f64> = first.images.iter().map(|(_, s)| s.metrics.d1).collect();
    page += &histogram("abs_rel", &abs_rel, 20);
    page += &histogram("δ<1.25", &d1, 20);
    page += "</div>\n";

    let mut worst: Vec<&(String, crate::eval::result::ImageScore)> = first.images.iter().collect();
    worst.sort_by(|a, b| b.1.metrics.abs_rel.total_cmp(&a.1.metrics.abs_rel));
    worst.truncate(WORST);
    page += &format!("<h2>The {} worst images by abs_rel</h2>\n", worst.len());
    match input.rgb_dir {
        None => page += "<p>Give <code>--rgb DIR</code> to draw them as RGB | GT | prediction | error strips.</p>\n<ol>\n",
        Some(_) => page += "<ol class=\"strips\">\n",
    }
    let rgb_index = input.rgb_dir.map(RgbIndex::new).transpose()?;
    let by_id: HashMap<&str, &Pair> = input.pairs.iter().map(|p| (p.id.as_str(), p)).collect();
    for (id, s) in worst {
        let _ = write!(
            page,
            "<li><b>{}</b>: abs_rel {:.4}, δ<1.25 {:.4}",
            esc(id),
            s.metrics.abs_rel,
            s.metrics.d1
        );
        if let (Some(index), Some(pair)) = (&rgb_index, by_id.get(id.as_str())) {
            match strip_png(index, id, pair, input) {
                Ok(b64) => {
                    let _ = write!(
                        page,
                        "<br><img alt=\"{0}\" src=\"data:image/png;base64,{b64}\">",
                        esc(id)
                    );
                }
                Err(e) => {
                    let _ = write!(page, " <span class=\"warn\">(no strip: {})</span>", esc(&e));
                }
            }
        }
        page += "</li>\n";
    }
    page += "</ol>\n<p class=\"foot\">Made by p3d-tools. Metrics: ";
    page += &METRIC_NAMES.join(", ");
    page += ".</p>\n</body>\n</html>\n";
    Ok(page)
}

const STYLE: &str = "body{font-family:sans-serif;margin:2em;color:#222;background:#fff}\
table{border-collapse:collapse}td,th{padding:4px 10px;border-bottom:1px solid #ccc;text-align:right}\
td:first-child,th:first-child{text-align:left}.ci{color:#666;font-size:85%}.row{display:flex;gap:2em;flex-wrap:wrap}\
img{max-width:100%;margin:4px 0}.warn{color:#a00}.foot{color:#888;font-size:85%}svg text{font-size:11px}";

fn esc(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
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

/// Horizontal bars, one per scene.
fn bar_chart(bars: &[(String, f64)]) -> String {
    if bars.is_empty() {
        return "<p>No images.</p>\n".into();
    }
    let max = bars.iter().map(|b| b.1).fold(0.0f64, f64::max).max(1e-12);
    let (label_w, bar_w, row_h) = (160.0, 420.0, 18.0);
    let h = row_h * bars.len() as f64 + 10.0;
    let mut svg = format!(
        "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{}\" height=\"{h}\" role=\"img\" aria-label=\"per-scene abs_rel\">\n",
        label_w + bar_w + 70.0
    );
    for (i, (scene, v)) in bars.iter().enumerate() {
        let y = 5.0 + i as f64 * row_h;
        let w = (v / max * bar_w).max(1.0);
        let _ = writeln!(
            svg,
            "<text x=\"{}\" y=\"{}\" text-anchor=\"end\">{}</text><rect x=\"{label_w}\" y=\"{y}\" width=\"{w:.1}\" height=\"{}\" fill=\"#4878a8\"/><text x=\"{:.1}\" y=\"{}\">{v:.4}</text>",
            label_w - 6.0,
            y + 12.0,
            esc(scene),
            row_h - 4.0,
            label_w + w + 4.0,
            y + 12.0
        );
    }
    svg + "</svg>\n"
}

/// A histogram of `values` in `bins` equal bins over their range.
fn histogram(name: &str, values: &[f64], bins: usize) -> String {
    let finite: Vec<f64> = values.iter().copied().filter(|v| v.is_finite()).collect();
    if finite.is_empty() {
        return format!("<p>{}: no values.</p>\n", esc(name));
    }
    let lo = finite.iter().copied().fold(f64::INFINITY, f64::min);
    let hi = finite.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let width = if hi > lo { (hi - lo) / bins as f64 } else { 1.0 };
    let mut counts = vec![0usize; bins];
    for v in &finite {
        let k = (((v - lo) / width) as usize).min(bins - 1);
        counts[k] += 1;
    }
    let top = *counts.iter().max().unwrap_or(&1) as f64;
    let (w, h, pad) = (360.0, 160.0, 24.0);
    let bw = w / bins as f64;
    let mut svg = format!(
        "<figure><svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{}\" height=\"{}\" role=\"img\" aria-label=\"histogram of {}\">\n",
        w + 2.0 * pad,
        h + 2.0 * pad,
        esc(name)
    );
    for (k, &n) in counts.iter().enumerate() {
        let bh = n as f64 / top * h;
        let _ = writeln!(
            svg,
            "<rect x=\"{:.1}\" y=\"{:.1}\" width=\"{:.1}\" height=\"{bh:.1}\" fill=\"#d0743c\"><title>{n}</title></rect>",
            pad + k as f64 * bw,
            pad + h - bh,
            (bw - 1.0).max(0.5)
        );
    }
    let _ = writeln!(
        svg,
        "<line x1=\"{pad}\" y1=\"{0}\" x2=\"{1}\" y2=\"{0}\" stroke=\"#333\"/><text x=\"{pad}\" y=\"{2}\">{lo:.3}</text><text x=\"{1}\" y=\"{2}\" text-anchor=\"end\">{hi:.3}</text></svg><figcaption>{3}: {4} image(s), max bin {top}</figcaption></figure>",
        pad + h,
        pad + w,
        pad + h + 14.0,
        esc(name),
        finite.len()
    );
    svg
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

/// The strip of one image, halved in size, as base64 PNG.
fn strip_png(
    index: &RgbIndex,
    id: &str,
    pair: &Pair,
    input: &ReportInput,
) -> std::result::Result<String, String> {
    let rgb_path = index
        .find(id)
        .ok_or_else(|| format!("no RGB image for {id} under --rgb"))?;
    let rgb = read_rgb(rgb_path).map_err(|e| e.to_string())?;
    let gt = read_depth(&pair.gt, input.gt_scale).map_err(|e| e.to_string())?;
    let pred = read_depth(&pair.pred, input.pred_scale).map_err(|e| e.to_string())?;
    let (img, _) = strip(&rgb, &gt, &pred, StripStyle::default()).map_err(|e| e.to_string())?;
    let img = resize_rgb(
        &img,
        (img.width() / 2).max(1) as usize,
        (img.height() / 2).max(1) as usize,
        RgbFilter::Area,
    );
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
