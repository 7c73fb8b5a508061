//! `compare --report FILE.html`: two models on one page. Their summaries side
//! by side with the paired differences, intervals and p-values of compare's
//! JSON document; per-band bars for both; per-image abs_rel of A against B
//! with the diagonal; and the images where they differ most as
//! RGB | GT | A | B | A-B error strips.
use super::charts::{self, esc, figure, nice_step, Axis};
use super::{
    aligned_for_display, aligned_note, band_charts, depth_scale, direction, half_png, head, label, max,
    settings_html, unit, RgbIndex,
};
use crate::depth::DepthMap;
use crate::error::Result;
use crate::eval::metrics::METRIC_NAMES;
use crate::eval::pairs::Pair;
use crate::eval::protocol::EvalConfig;
use crate::eval::result::{ImageScore, ProtocolResult};
use crate::io::{read_depth, read_rgb, DepthScale};
use crate::viz::{colourise, error_map, hstack, percentile_range, Range, StripStyle};
use image::{Rgb, RgbImage};
use serde_json::Value;
use std::collections::{BTreeMap, HashMap};
use std::fmt::Write;
use std::path::Path;

/// Everything the two-model page shows.
pub struct CompareInput<'a> {
    pub config: &'a EvalConfig,
    /// The names of A and B.
    pub names: &'a [String],
    /// compare's JSON document (per metric a, b, diff, ci, p, b_better;
    /// largest_differences; bootstrap).
    pub doc: &'a Value,
    /// Each model's scores on the images both have, by id.
    pub a: &'a BTreeMap<String, ImageScore>,
    pub b: &'a BTreeMap<String, ImageScore>,
    /// The (ground truth, prediction) files of A and of B.
    pub pairs: [&'a [Pair]; 2],
    pub rgb_dir: Option<&'a Path>,
    pub gt_scale: DepthScale,
    pub pred_scale: DepthScale,
}

/// The page, or the first error (an unreadable RGB folder).
pub fn render_compare_html(input: &CompareInput) -> Result<String> {
    let c = input.config;
    let (na, nb) = (&input.names[0], &input.names[1]);
    let n = input.a.len();
    let mut page = head(&format!(
        "p3d-tools compare: {na} vs {nb} ({}, {})",
        c.dataset.name(),
        c.protocol.name
    ));
    let _ = writeln!(
        page,
        "<h1>p3d-tools compare report</h1>\n<p>A = <b>{}</b>, B = <b>{}</b>: {n} image(s) of <b>{}</b> that both \
         scored, under the <b>{}</b> protocol.</p>",
        esc(na),
        esc(nb),
        esc(c.dataset.name()),
        esc(c.protocol.name)
    );
    page += "<h2>Settings</h2>\n";
    page += &settings_html(c);
    page += "<h2>Summary</h2>\n";
    page += &summary(input);

    let result = |m: &BTreeMap<String, ImageScore>| ProtocolResult {
        set: None,
        config: c.clone(),
        images: m.iter().map(|(id, s)| (id.clone(), s.clone())).collect(),
        ci: None,
    };
    if !c.bands.is_empty() {
        page += "<h2>Per depth band</h2>\n";
        let (ra, rb) = (result(input.a), result(input.b));
        page += &band_charts(&[&ra, &rb], &[Some(na), Some(nb)]);
        page += &band_differences(input.doc);
    }

    page += "<h2>Per image</h2>\n";
    page += &ab_scatter(input);

    page += &strips(input)?;
    page += &super::foot();
    Ok(page)
}

/// The two summaries side by side, the paired difference with its interval
/// and p-value, and what they say.
fn summary(input: &CompareInput) -> String {
    let d = input.doc;
    let ci = d["bootstrap"]["ci"].as_f64().unwrap_or(95.0);
    let num = |v: &Value| v.as_f64().unwrap_or(f64::NAN);
    let mut out = format!(
        "<table class=\"compare\">\n<tr><th>metric</th><th class=\"l\">unit</th><th class=\"l\">better</th><th>{}</th><th>{}</th><th>B − A</th><th>{ci}% interval</th><th>p</th><th>B better on</th><th class=\"l\">reading</th></tr>\n",
        esc(&input.names[0]),
        esc(&input.names[1])
    );
    for m in METRIC_NAMES {
        let v = &d["metrics"][m];
        if v.is_null() {
            continue;
        }
        let (lo, hi) = (num(&v["ci"][0]), num(&v["ci"][1]));
        let higher = direction(m).starts_with("higher");
        // The interval excluding 0 is the reading; the p-value is printed beside it.
        let reading = if lo > 0.0 || hi < 0.0 {
            let b_wins = (lo > 0.0) == higher;
            format!("{} better (interval excludes 0)", if b_wins { "B" } else { "A" })
        } else {
            "no clear difference (interval contains 0)".into()
        };
        let exact = if v["permutation"] == "exact" {
            " (exact)"
        } else {
            ""
        };
        let _ = writeln!(
            out,
            "<tr><td>{}</td><td class=\"l\">{}</td><td class=\"l\">{}</td><td>{:.4}</td><td>{:.4}</td><td>{:+.4}</td><td>[{lo:+.4}, {hi:+.4}]</td><td>{:.4}{exact}</td><td>{} / {}</td><td class=\"l\">{}</td></tr>",
            esc(&label(m)),
            unit(m),
            if higher { "higher" } else { "lower" },
            num(&v["a"]),
            num(&v["b"]),
            num(&v["diff"]),
            num(&v["p"]),
            v["b_better"],
            d["images"],
            esc(&reading)
        );
    }
    out += "</table>\n";
    let _ = writeln!(
        out,
        "<p class=\"note\">B − A: the mean over the {} common images of B's value minus A's (negative: B's error is lower; \
         for the δ columns positive is B better). Interval: the paired percentile bootstrap ({} resamples, seed {}), \
         the images resampled together. p: the two-sided paired sign-flip permutation test. B better on: the images \
         where B's value is better. {}</p>",
        d["images"],
        d["bootstrap"]["n"],
        d["bootstrap"]["seed"],
        esc(&super::units_sentence())
    );
    out
}

/// Per band, the paired differences of compare's document for the metrics
/// people quote first.
fn band_differences(doc: &Value) -> String {
    let Some(bands) = doc["bands"].as_array().filter(|b| !b.is_empty()) else {
        return String::new();
    };
    const SHOWN: [&str; 3] = ["abs_rel", "rmse", "d1"];
    let ci = doc["bootstrap"]["ci"].as_f64().unwrap_or(95.0);
    let mut out = String::from("<div class=\"chart-title\">Paired differences per band (B − A)</div>\n<table class=\"compare\">\n<tr><th>band</th><th>images</th>");
    for m in SHOWN {
        let _ = write!(
            out,
            "<th>{} B − A ({})</th><th>{ci}% interval</th><th>p</th>",
            esc(&label(m)),
            unit(m)
        );
    }
    out += "</tr>\n";
    let num = |v: &Value| v.as_f64().unwrap_or(f64::NAN);
    for b in bands {
        let range = (num(&b["range"][0]), num(&b["range"][1]));
        let _ = write!(
            out,
            "<tr><td>{}</td><td>{}</td>",
            esc(&super::band_name(range)),
            b["images"]
        );
        for m in SHOWN {
            let v = &b["metrics"][m];
            if v.is_null() {
                out += "<td>none</td><td></td><td></td>";
            } else {
                let _ = write!(
                    out,
                    "<td>{:+.4}</td><td>[{:+.4}, {:+.4}]</td><td>{:.4}</td>",
                    num(&v["diff"]),
                    num(&v["ci"][0]),
                    num(&v["ci"][1]),
                    num(&v["p"])
                );
            }
        }
        out += "</tr>\n";
    }
    out + "</table>\n<p class=\"note\">Over the images both models have pixels of the band in (the same pixels: bands are the ground truth's); interval and p as in the summary. For δ&lt;1.25 positive is B better.</p>\n"
}

/// Per-image abs_rel of A (x) against B (y), one scale for both, with y = x.
fn ab_scatter(input: &CompareInput) -> String {
    let points: Vec<(f64, f64, String)> = input
        .a
        .iter()
        .filter_map(|(id, sa)| {
            let (x, y) = (sa.metrics.abs_rel, input.b.get(id)?.metrics.abs_rel);
            (x.is_finite() && y.is_finite()).then(|| (x, y, format!("{id}: A {x:.4}, B {y:.4}")))
        })
        .collect();
    if points.is_empty() {
        return "<p>No image has a finite abs_rel in both sets.</p>\n".into();
    }
    let top = max(&points.iter().flat_map(|p| [p.0, p.1]).collect::<Vec<_>>());
    let x = Axis::from_zero(format!("abs_rel of A = {} (unitless)", input.names[0]), top);
    let y = Axis {
        label: format!("abs_rel of B = {} (unitless)", input.names[1]),
        ..x.clone()
    };
    let b_wins = points.iter().filter(|p| p.1 < p.0).count();
    let a_wins = points.iter().filter(|p| p.1 > p.0).count();
    figure(
        "abs_rel per image, A against B (both unitless; lower is better)",
        &charts::scatter("abs_rel of A against abs_rel of B", &x, &y, &points, true),
        &format!(
            "One point per image ({}). The dashed line is y = x: points under the diagonal are B's wins \
             (B's abs_rel lower), {b_wins} image(s); points above it are A's wins, {a_wins}; the rest tie.",
            points.len()
        ),
    )
}

/// The images where the two differ most, as strips (with RGB when given).
fn strips(input: &CompareInput) -> Result<String> {
    let ids: Vec<&str> = input.doc["largest_differences"]
        .as_array()
        .map(|v| v.iter().filter_map(|x| x["id"].as_str()).collect())
        .unwrap_or_default();
    let mut out = format!(
        "<h2>The {} images where A and B differ most in abs_rel</h2>\n",
        ids.len()
    );
    let c = input.config;
    let _ = writeln!(
        out,
        "<p>Each strip: {}ground truth | A | B | A−B error, the per-pixel abs_rel of A minus that of B \
         (blue: B closer to the ground truth; red: A closer). Depth colours span the ground truth's \
         2nd-98th percentile; grey: no valid ground truth. {}{}</p>",
        if input.rgb_dir.is_some() { "RGB | " } else { "" },
        esc(&aligned_note(c)),
        if input.rgb_dir.is_none() {
            " Give <code>--rgb DIR</code> to add the RGB image."
        } else {
            ""
        }
    );
    out += "<ol class=\"strips\">\n";
    let rgb_index = input.rgb_dir.map(RgbIndex::new).transpose()?;
    let by_id =
        |k: usize| -> HashMap<&str, &Pair> { input.pairs[k].iter().map(|p| (p.id.as_str(), p)).collect() };
    let (pa, pb) = (by_id(0), by_id(1));
    for (k, id) in ids.iter().enumerate() {
        let (Some(sa), Some(sb)) = (input.a.get(*id), input.b.get(*id)) else {
            continue;
        };
        let (x, y) = (sa.metrics.abs_rel, sb.metrics.abs_rel);
        let _ = write!(
            out,
            "<li><b>{}</b>: abs_rel A {x:.4}, B {y:.4} (B − A {:+.4}; {} better)",
            esc(id),
            y - x,
            if y < x { "B" } else { "A" }
        );
        if let (Some(a), Some(b)) = (pa.get(id), pb.get(id)) {
            match strip(rgb_index.as_ref(), id, a, b, input) {
                Ok((b64, range, s)) => {
                    let _ = write!(
                        out,
                        "<br><img alt=\"{}\" src=\"data:image/png;base64,{b64}\"><br><span class=\"row\">{}{}</span>",
                        esc(id),
                        depth_scale(&format!("cdepth-{k}"), range),
                        diff_scale(&format!("cdiff-{k}"), s)
                    );
                }
                Err(e) => {
                    let _ = write!(out, " <span class=\"warn\">(no strip: {})</span>", esc(&e));
                }
            }
        }
        out += "</li>\n";
    }
    Ok(out + "</ol>\n")
}

/// The diverging colour of a difference `d` on the scale ±`s` (0 white).
fn diverging(d: f32, s: f32) -> Rgb<u8> {
    let t = (0.5 + d as f64 / (2.0 * s as f64)).clamp(0.0, 1.0);
    Rgb(colorous::RED_BLUE.eval_continuous(t).into_array())
}

/// The A−B colour scale, numbered in abs_rel.
fn diff_scale(id: &str, s: f32) -> String {
    let stops: Vec<[u8; 3]> = (0..=16)
        .map(|k| diverging((k as f32 / 8.0 - 1.0) * s, s).0)
        .collect();
    let fmt = |v: f32| {
        let t = format!("{v:.3}");
        let t = t.trim_end_matches('0').trim_end_matches('.').to_string();
        if t == "-0" {
            "0".into()
        } else {
            t
        }
    };
    let ticks: Vec<(f64, String)> = [-1.0f32, -0.5, 0.0, 0.5, 1.0]
        .iter()
        .map(|f| ((f + 1.0) as f64 / 2.0, fmt(f * s)))
        .collect();
    charts::colour_scale(
        id,
        &stops,
        &ticks,
        "abs_rel of A minus B per pixel (blue: B closer; red: A closer)",
    )
}

/// One strip: [RGB |] GT | A | B | A−B as base64 PNG ([`half_png`]), with the
/// depth range and the difference scale.
fn strip(
    index: Option<&RgbIndex>,
    id: &str,
    pa: &Pair,
    pb: &Pair,
    input: &CompareInput,
) -> std::result::Result<(String, Range, f32), String> {
    let c = input.config;
    let gt = read_depth(&pa.gt, input.gt_scale).map_err(|e| e.to_string())?;
    let mut preds: Vec<DepthMap> = Vec::new();
    for pair in [pa, pb] {
        let p = read_depth(&pair.pred, input.pred_scale).map_err(|e| e.to_string())?;
        if p.shape() != gt.shape() {
            return Err(format!(
                "{} is {}x{} and the ground truth {}x{} (HxW); strips need one frame",
                pair.pred.display(),
                p.height(),
                p.width(),
                gt.height(),
                gt.width()
            ));
        }
        preds.push(aligned_for_display(&gt, &p, c));
    }
    let style = StripStyle::default();
    let range = percentile_range(&gt, 2.0, 98.0).unwrap_or(Range { min: 0.0, max: 10.0 });
    let (ea, eb) = (
        error_map(&gt, &preds[0]).map_err(|e| e.to_string())?,
        error_map(&gt, &preds[1]).map_err(|e| e.to_string())?,
    );
    let d: Vec<f32> = ea.data().iter().zip(eb.data()).map(|(x, y)| x - y).collect();
    // The scale: the 98th percentile of |A−B| rounded up to 1, 2 or 5 x 10^k, so
    // one image's few extreme pixels do not wash out the rest.
    let mut mags: Vec<f32> = d
        .iter()
        .copied()
        .filter(|v| v.is_finite())
        .map(f32::abs)
        .collect();
    mags.sort_by(f32::total_cmp);
    let p98 = mags
        .get((mags.len().saturating_sub(1) as f64 * 0.98) as usize)
        .copied()
        .unwrap_or(0.0);
    let s = nice_step(p98.max(0.01) as f64) as f32;
    let mut diff = RgbImage::new(gt.width() as u32, gt.height() as u32);
    for (px, &v) in diff.pixels_mut().zip(&d) {
        // NaN: no ground truth (or both errors infinite); an infinite side clamps.
        *px = if v.is_nan() {
            style.invalid
        } else {
            diverging(v, s)
        };
    }
    let mut panels: Vec<RgbImage> = Vec::new();
    if let Some(index) = index {
        let path = index
            .find(id)
            .ok_or_else(|| format!("no RGB image for {id} under --rgb"))?;
        let rgb = read_rgb(path).map_err(|e| e.to_string())?;
        if (rgb.width() as usize, rgb.height() as usize) != (gt.width(), gt.height()) {
            return Err(format!(
                "the RGB image is {}x{} (WxH) but the ground truth is {}x{}",
                rgb.width(),
                rgb.height(),
                gt.width(),
                gt.height()
            ));
        }
        panels.push(rgb);
    }
    panels.push(colourise(&gt, range, style.cmap, style.invalid));
    for p in &preds {
        panels.push(colourise(p, range, style.cmap, style.invalid));
    }
    panels.push(diff);
    let img = hstack(&panels.iter().collect::<Vec<_>>()).map_err(|e| e.to_string())?;
    Ok((half_png(&img)?, range, s))
}
