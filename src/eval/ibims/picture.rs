//! Where a prediction's geometry fails on one iBims-1 image: its depth
//! boundaries against the annotated ones, and (optionally) each annotated
//! plane tinted by its orientation error, over the image's dimmed RGB, with a
//! legend strip below.
//!
//! This draws what [`crate::eval::ibims`] computes (as `eval/html.rs` draws
//! with `viz`): the predicted edges are the official script's Canny map
//! ([`canny::ibims_edges`]), `dbe_acc` / `dbe_com` those of
//! [`boundary_errors`] and the plane errors those of [`score_image`], so the
//! picture and `eval` never disagree.
//!
//! Edge pixels fall in four classes, by the DBE radius R = 10 px (strict, as
//! the script's `D_gt < 10`):
//! - a ground-truth edge pixel is *matched* when a predicted edge pixel lies
//!   within R, else *missed*;
//! - a predicted edge pixel is *matched* when a ground-truth edge pixel lies
//!   within R (the pixels `dbe_acc` averages over), else *spurious*.
//!
//! The distances here are honest: with no predicted edge at all every
//! ground-truth edge pixel is missed (the script's distance transform of an
//! empty map measures to a pixel outside the image instead).
//!
//! Colours are pure (every channel 0 or 255) and the background and plane
//! tints never reach 0 or 255 in any channel, so a pixel's colour alone says
//! its class: counting colours in the picture gives the counts. Where a
//! predicted edge pixel lies exactly on a ground-truth edge pixel the
//! ground-truth colour is drawn ([`EdgeCounts::coincident`]).
use super::scene::{Depth, Scene};
use super::{boundary_errors, canny, distance, score_image, PlaneScore, DBE_RADIUS_PX};
use crate::error::{Error, Result};
use crate::io::mat::{MatData, MatFile};
use crate::viz::Cmap;
use image::{Rgb, RgbImage};

/// Ground-truth edge pixel with a predicted edge within the radius.
pub const GT_MATCHED: Rgb<u8> = Rgb([0, 255, 0]);
/// Ground-truth edge pixel with no predicted edge within the radius.
pub const GT_MISSED: Rgb<u8> = Rgb([255, 0, 0]);
/// Predicted edge pixel with a ground-truth edge within the radius.
pub const PRED_MATCHED: Rgb<u8> = Rgb([0, 255, 255]);
/// Predicted edge pixel farther than the radius from every ground-truth edge.
pub const PRED_SPURIOUS: Rgb<u8> = Rgb([255, 0, 255]);
/// The stripes on a plane under the 5 % rule (no error computed).
const HATCH: Rgb<u8> = Rgb([150, 150, 150]);
const LEGEND_BACKGROUND: Rgb<u8> = Rgb([255, 255, 255]);
const INK: Rgb<u8> = Rgb([0, 0, 0]);

/// Edge pixels per class.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize)]
pub struct EdgeCounts {
    /// Ground-truth edge pixels (matched + missed).
    pub gt: usize,
    pub gt_matched: usize,
    pub gt_missed: usize,
    /// The prediction's Canny edge pixels (matched + spurious).
    pub pred: usize,
    pub pred_matched: usize,
    pub pred_spurious: usize,
    /// Predicted edge pixels on a ground-truth edge pixel (drawn in the
    /// ground-truth colour, so the picture shows `pred_matched - coincident`
    /// pixels in the predicted-matched colour).
    pub coincident: usize,
}

/// What one image's picture shows, computed before anything is drawn.
#[derive(Clone, Debug)]
pub struct EdgeAnalysis {
    pub width: usize,
    pub height: usize,
    pub gt_edges: Vec<bool>,
    pub pred_edges: Vec<bool>,
    /// Per ground-truth edge pixel: a predicted edge within the radius.
    gt_matched: Vec<bool>,
    /// Per predicted edge pixel: a ground-truth edge within the radius.
    pred_matched: Vec<bool>,
    pub counts: EdgeCounts,
    /// As the script stores them (float32); NaN without ground-truth edges.
    pub dbe_acc: f64,
    pub dbe_com: f64,
    pub planes: Vec<PlaneScore>,
    /// Per pixel: the index in `planes` of the plane it is a valid pixel of.
    plane_of: Vec<Option<u16>>,
    /// Why something could not be computed.
    pub notes: Vec<String>,
}

/// Distances to the nearest `true` pixel; `None` when there is none.
fn distances(features: &[bool], h: usize, w: usize) -> Option<Vec<f64>> {
    features
        .iter()
        .any(|&f| f)
        .then(|| distance::distance_to_nearest(features, h, w))
}

/// Analyses `pred` (as [`crate::eval::ibims::scene::read_prediction`]
/// returns it, NaN already 0) against `scene`. Err when the sizes differ.
pub fn analyse(scene: &Scene, pred: &Depth) -> std::result::Result<EdgeAnalysis, String> {
    let (h, w) = (scene.height, scene.width);
    if pred.len() != h * w {
        return Err(format!(
            "the ground truth is {h}x{w} (HxW), the prediction has {} values; the iBims-1 \
             protocol compares them pixel by pixel (no resize)",
            pred.len()
        ));
    }
    let pred_f32 = pred.to_f32();
    let (acc, com, est) = boundary_errors(&scene.edges, &pred_f32, h, w);
    let mut notes = Vec::new();
    if acc.is_nan() {
        notes.push("the ground truth has no edge pixel: dbe_acc and dbe_com are NaN".to_string());
    }
    let pred_edges = est.unwrap_or_else(|| canny::ibims_edges(&pred_f32, h, w));
    let near = |d: &Option<Vec<f64>>, i: usize| d.as_ref().is_some_and(|d| d[i] < DBE_RADIUS_PX);
    let (to_pred, to_gt) = (distances(&pred_edges, h, w), distances(&scene.edges, h, w));
    let gt_matched: Vec<bool> = (0..h * w).map(|i| scene.edges[i] && near(&to_pred, i)).collect();
    let pred_matched: Vec<bool> = (0..h * w).map(|i| pred_edges[i] && near(&to_gt, i)).collect();
    let count = |v: &[bool]| v.iter().filter(|&&b| b).count();
    let (n_gt, n_pred) = (count(&scene.edges), count(&pred_edges));
    let counts = EdgeCounts {
        gt: n_gt,
        gt_matched: count(&gt_matched),
        gt_missed: n_gt - count(&gt_matched),
        pred: n_pred,
        pred_matched: count(&pred_matched),
        pred_spurious: n_pred - count(&pred_matched),
        coincident: (0..h * w).filter(|&i| scene.edges[i] && pred_edges[i]).count(),
    };
    let (planes, plane_of) = match score_image(scene, pred) {
        Ok(score) => {
            let plane_of = plane_pixels(scene, pred, &score.planes);
            (score.planes, plane_of)
        }
        Err(why) => {
            notes.push(format!("no plane errors: {why}"));
            (Vec::new(), vec![None; h * w])
        }
    };
    Ok(EdgeAnalysis {
        width: w,
        height: h,
        gt_edges: scene.edges.clone(),
        pred_edges,
        gt_matched,
        pred_matched,
        counts,
        // The script stores the per-image values in float32.
        dbe_acc: acc as f32 as f64,
        dbe_com: com as f32 as f64,
        planes,
        plane_of,
        notes,
    })
}

/// Which plane each pixel is a valid pixel of, in the order of `planes`
/// (that of [`score_image`]: tables wall, table, floor, rows in order).
fn plane_pixels(scene: &Scene, pred: &Depth, planes: &[PlaneScore]) -> Vec<Option<u16>> {
    let n = scene.height * scene.width;
    let valid = |i: usize| scene.usable[i] && scene.depth.get(i) != 0.0 && pred.get(i) != 0.0;
    let mut of = vec![None; n];
    for (k, p) in planes.iter().enumerate() {
        let Some(table) = scene.planes.iter().find(|t| t.kind == p.kind) else {
            continue;
        };
        let k = u16::try_from(k).unwrap_or(u16::MAX);
        for i in (0..n).filter(|&i| table.labels[i] as usize == p.label && valid(i)) {
            of[i] = Some(k);
        }
    }
    of
}

/// How the picture is drawn.
#[derive(Clone, Copy, Debug)]
pub struct EdgeStyle {
    /// Tint the annotated planes and list them in the legend.
    pub planes: bool,
    /// The orientation error, degrees, at the top of the plane colour map.
    pub max_ori_deg: f64,
    pub cmap: Cmap,
}

impl Default for EdgeStyle {
    fn default() -> Self {
        EdgeStyle {
            planes: false,
            max_ori_deg: 10.0,
            cmap: Cmap::Viridis,
        }
    }
}

/// The RGB as a dim grey, every channel within 40..=155: far from the pure
/// edge colours, and light enough for the RGB to be recognised.
fn dim(rgb: Rgb<u8>) -> u8 {
    let [r, g, b] = rgb.0.map(f64::from);
    let luma = 0.299 * r + 0.587 * g + 0.114 * b;
    (40.0 + luma * 0.45).round() as u8
}

/// A plane tint: 60 % of the colour over the grey (channels stay within 16..=214).
fn tint(grey: u8, c: Rgb<u8>) -> Rgb<u8> {
    Rgb(c
        .0
        .map(|v| (0.4 * grey as f64 + 0.6 * (v as f64).clamp(26.0, 229.0)).round() as u8))
}

fn ori_colour(style: &EdgeStyle, pe_ori: f64) -> Rgb<u8> {
    style.cmap.at(pe_ori / style.max_ori_deg)
}

/// The image part of the picture (no legend): `rgb` must be the scene's size.
pub fn draw_image(a: &EdgeAnalysis, rgb: &RgbImage, style: &EdgeStyle) -> Result<RgbImage> {
    let (w, h) = (a.width, a.height);
    if (rgb.width() as usize, rgb.height() as usize) != (w, h) {
        return Err(Error::Invalid(format!(
            "the RGB image is {}x{} (WxH) but the depth is {w}x{h}",
            rgb.width(),
            rgb.height()
        )));
    }
    let mut img = RgbImage::new(w as u32, h as u32);
    for (i, (px, src)) in img.pixels_mut().zip(rgb.pixels()).enumerate() {
        let grey = dim(*src);
        let (x, y) = (i % w, i / w);
        *px = match a.plane_of[i]
            .filter(|_| style.planes)
            .map(|k| &a.planes[k as usize])
        {
            Some(p) if p.pe_ori.is_nan() => {
                if (x + y) / 4 % 2 == 0 {
                    HATCH
                } else {
                    Rgb([grey; 3])
                }
            }
            Some(p) => tint(grey, ori_colour(style, p.pe_ori)),
            None => Rgb([grey; 3]),
        };
    }
    // Ground truth last: it wins where both have an edge pixel.
    for i in 0..w * h {
        let colour = if a.gt_edges[i] {
            if a.gt_matched[i] {
                GT_MATCHED
            } else {
                GT_MISSED
            }
        } else if a.pred_edges[i] {
            if a.pred_matched[i] {
                PRED_MATCHED
            } else {
                PRED_SPURIOUS
            }
        } else {
            continue;
        };
        img.put_pixel((i % w) as u32, (i / w) as u32, colour);
    }
    Ok(img)
}

/// The legend's font scale for an image `width` pixels wide.
fn font_scale(width: usize) -> u32 {
    if width >= 480 {
        2
    } else {
        1
    }
}

/// Legend rows: two of edge classes, one of DBE numbers; with planes, one of
/// the colour key and the planes in columns of 320 px (at scale 2).
fn legend_layout(a: &EdgeAnalysis, style: &EdgeStyle) -> (u32, u32, usize, u32) {
    let scale = font_scale(a.width);
    let row_h = 9 * scale;
    let column_w = 160 * scale;
    let columns = (a.width as u32 / column_w).max(1) as usize;
    let mut rows = 3;
    if style.planes {
        rows += 1 + a.planes.len().div_ceil(columns);
    }
    let height = 2 * 3 * scale + rows as u32 * row_h;
    (height, row_h, columns, column_w)
}

/// The height of the legend strip [`draw`] puts below the image.
pub fn legend_height(a: &EdgeAnalysis, style: &EdgeStyle) -> u32 {
    legend_layout(a, style).0
}

/// Numbers for people: 4 decimals, NaN as "nan".
fn num(v: f64) -> String {
    if v.is_nan() {
        "nan".into()
    } else {
        format!("{v:.4}")
    }
}

fn legend(a: &EdgeAnalysis, style: &EdgeStyle) -> RgbImage {
    let (height, row_h, columns, column_w) = legend_layout(a, style);
    let scale = font_scale(a.width);
    let mut img = RgbImage::from_pixel(a.width as u32, height, LEGEND_BACKGROUND);
    let pad = 3 * scale;
    let sw = 6 * scale; // swatch side
    let text_x = |x: u32| x + sw + 2 * scale;
    let row_y = |r: u32| pad + r * row_h;
    let c = &a.counts;
    let half = (a.width as u32 / 2).max(column_w);
    let items = [
        (0, 0, GT_MATCHED, format!("gt matched {}", c.gt_matched)),
        (0, half, GT_MISSED, format!("gt missed {}", c.gt_missed)),
        (1, 0, PRED_MATCHED, format!("pred matched {}", c.pred_matched)),
        (
            1,
            half,
            PRED_SPURIOUS,
            format!("pred spurious {}", c.pred_spurious),
        ),
    ];
    for (r, x, colour, text) in items {
        let x = x + pad;
        swatch(&mut img, x, row_y(r), sw, |_, _| colour);
        draw_label(&mut img, text_x(x), row_y(r), &text, scale);
    }
    let dbe = format!(
        "dbe_acc {} px  dbe_com {} px  (r = {} px)",
        num(a.dbe_acc),
        num(a.dbe_com),
        DBE_RADIUS_PX
    );
    draw_label(&mut img, pad, row_y(2), &dbe, scale);
    if !style.planes {
        return img;
    }
    // The colour key: pe_ori from 0 to the top of the map, and the hatch.
    let y = row_y(3);
    let label = "pe_ori 0";
    draw_label(&mut img, pad, y, label, scale);
    let bar_x = pad + (label.len() as u32 + 1) * 4 * scale;
    let bar_w = 60 * scale;
    for dx in 0..bar_w {
        let colour = style.cmap.at(dx as f64 / (bar_w - 1) as f64);
        for dy in 0..sw {
            put(&mut img, bar_x + dx, y + dy, colour);
        }
    }
    let end = format!("{} deg", style.max_ori_deg);
    draw_label(&mut img, bar_x + bar_w + 2 * scale, y, &end, scale);
    let hatch_x = bar_x + bar_w + (end.len() as u32 + 3) * 4 * scale;
    swatch(&mut img, hatch_x, y, sw, |x, y| {
        if (x + y) / 2 % 2 == 0 {
            HATCH
        } else {
            INK
        }
    });
    draw_label(&mut img, text_x(hatch_x), y, "nan (under 15360 px)", scale);
    for (k, p) in a.planes.iter().enumerate() {
        let (r, col) = ((4 + k / columns) as u32, (k % columns) as u32);
        let x = pad + col * column_w;
        let y = row_y(r);
        if p.pe_ori.is_nan() {
            swatch(
                &mut img,
                x,
                y,
                sw,
                |x, y| if (x + y) / 2 % 2 == 0 { HATCH } else { INK },
            );
        } else {
            let colour = ori_colour(style, p.pe_ori);
            swatch(&mut img, x, y, sw, |_, _| colour);
        }
        let text = format!(
            "{} {} {} cm {} deg",
            p.kind.name(),
            p.label,
            num(p.pe_fla),
            num(p.pe_ori)
        );
        draw_label(&mut img, text_x(x), y, &text, scale);
    }
    img
}

/// The picture: [`draw_image`] with the legend strip below it.
pub fn draw(a: &EdgeAnalysis, rgb: &RgbImage, style: &EdgeStyle) -> Result<RgbImage> {
    let top = draw_image(a, rgb, style)?;
    let bottom = legend(a, style);
    let mut out = RgbImage::new(top.width(), top.height() + bottom.height());
    image::imageops::replace(&mut out, &top, 0, 0);
    image::imageops::replace(&mut out, &bottom, 0, top.height() as i64);
    Ok(out)
}

fn put(img: &mut RgbImage, x: u32, y: u32, c: Rgb<u8>) {
    if x < img.width() && y < img.height() {
        img.put_pixel(x, y, c);
    }
}

/// A `side` x `side` square at (x, y), coloured by `f(dx, dy)`.
fn swatch(img: &mut RgbImage, x: u32, y: u32, side: u32, f: impl Fn(u32, u32) -> Rgb<u8>) {
    for dy in 0..side {
        for dx in 0..side {
            put(img, x + dx, y + dy, f(dx, dy));
        }
    }
}

/// Letters (drawn as capitals) and the signs the legend uses, in the 3x5
/// cells of the colour bar's digits (rows top to bottom, 3 bits each, most
/// significant = left).
fn letter(c: char) -> Option<[u8; 5]> {
    Some(match c.to_ascii_lowercase() {
        'a' => [2, 5, 7, 5, 5],
        'b' => [6, 5, 6, 5, 6],
        'c' => [3, 4, 4, 4, 3],
        'd' => [6, 5, 5, 5, 6],
        'e' => [7, 4, 6, 4, 7],
        'f' => [7, 4, 6, 4, 4],
        'g' => [3, 4, 5, 5, 3],
        'h' => [5, 5, 7, 5, 5],
        'i' => [7, 2, 2, 2, 7],
        'j' => [1, 1, 1, 5, 2],
        'k' => [5, 5, 6, 5, 5],
        'l' => [4, 4, 4, 4, 7],
        'm' => [5, 7, 7, 5, 5],
        'n' => [6, 5, 5, 5, 5],
        'o' => [2, 5, 5, 5, 2],
        'p' => [6, 5, 6, 4, 4],
        'q' => [2, 5, 5, 6, 3],
        'r' => [6, 5, 6, 5, 5],
        's' => [3, 4, 2, 1, 6],
        't' => [7, 2, 2, 2, 2],
        'u' => [5, 5, 5, 5, 7],
        'v' => [5, 5, 5, 5, 2],
        'w' => [5, 5, 7, 7, 5],
        'x' => [5, 5, 2, 5, 5],
        'y' => [5, 5, 2, 2, 2],
        'z' => [7, 1, 2, 4, 7],
        '_' => [0, 0, 0, 0, 7],
        '%' => [5, 1, 2, 4, 5],
        '=' => [0, 7, 0, 7, 0],
        '(' => [1, 2, 2, 2, 1],
        ')' => [4, 2, 2, 2, 4],
        _ => return None,
    })
}

/// Draws `text` in ink with its top-left corner at (x, y); unknown
/// characters (and spaces) leave a blank cell.
fn draw_label(img: &mut RgbImage, x: u32, y: u32, text: &str, scale: u32) {
    for (k, c) in text.chars().enumerate() {
        let Some(rows) = crate::viz::glyph(c).or_else(|| letter(c)) else {
            continue;
        };
        let gx = x + k as u32 * 4 * scale;
        for (r, bits) in rows.iter().enumerate() {
            for col in 0..3 {
                if bits & (4 >> col) != 0 {
                    swatch(img, gx + col * scale, y + r as u32 * scale, scale, |_, _| INK);
                }
            }
        }
    }
}

/// `data.rgb` of a decoded iBims-1 file: uint8 H x W x 3.
pub fn scene_rgb(mat: &MatFile) -> Result<RgbImage> {
    let path = mat.path.as_path();
    let m = mat.field("data", "rgb")?;
    let bad = |why: String| Error::format(path, format!("field `rgb` of `data` {why}"));
    let MatData::U8(bytes) = &m.data else {
        return Err(bad(format!("is {}; expected uint8 H x W x 3", m.class_name())));
    };
    let [h, w, 3] = m.dims[..] else {
        let dims: Vec<String> = m.dims.iter().map(|d| d.to_string()).collect();
        return Err(bad(format!("is {}; expected H x W x 3", dims.join("x"))));
    };
    RgbImage::from_raw(w as u32, h as u32, bytes.clone()).ok_or_else(|| bad("is truncated".into()))
}

/// The machine-readable summary (`viz edges --json`); NaN becomes null.
pub fn summary_json(a: &EdgeAnalysis) -> serde_json::Value {
    let planes: Vec<serde_json::Value> = a
        .planes
        .iter()
        .map(|p| {
            serde_json::json!({
                "kind": p.kind,
                "label": p.label,
                "valid_pixels": p.valid_pixels,
                "pe_fla": finite(p.pe_fla),
                "pe_ori": finite(p.pe_ori),
            })
        })
        .collect();
    serde_json::json!({
        "width": a.width,
        "height": a.height,
        "radius_px": DBE_RADIUS_PX,
        "edges": a.counts,
        "dbe_acc": finite(a.dbe_acc),
        "dbe_com": finite(a.dbe_com),
        "planes": planes,
        "notes": a.notes,
    })
}

fn finite(v: f64) -> Option<f64> {
    v.is_finite().then_some(v)
}

/// The one-line summary for people, and one line per plane.
pub fn summary_lines(name: &str, a: &EdgeAnalysis) -> Vec<String> {
    let c = &a.counts;
    let mut lines = vec![format!(
        "{name}: gt edges {} (matched {}, missed {}), pred edges {} (matched {}, spurious {}); \
         dbe_acc {} px, dbe_com {} px; {} planes",
        c.gt,
        c.gt_matched,
        c.gt_missed,
        c.pred,
        c.pred_matched,
        c.pred_spurious,
        num(a.dbe_acc),
        num(a.dbe_com),
        a.planes.len()
    )];
    for p in &a.planes {
        let what = if p.pe_fla.is_nan() {
            " (under the 5 % rule)"
        } else {
            ""
        };
        lines.push(format!(
            "  {:<5} {:>2}: pe_fla {} cm, pe_ori {} deg, {} valid px{what}",
            p.kind.name(),
            p.label,
            num(p.pe_fla),
            num(p.pe_ori),
            p.valid_pixels
        ));
    }
    lines.extend(a.notes.iter().map(|n| format!("  note: {n}")));
    lines
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn background_and_tints_never_reach_an_edge_colour() {
        for v in [0u8, 255] {
            let g = dim(Rgb([v; 3]));
            assert!((40..=155).contains(&g));
            for c in [Rgb([0, 0, 0]), Rgb([255, 255, 255])] {
                let t = tint(g, c);
                assert!(t.0.iter().all(|&x| x > 0 && x < 255), "{t:?}");
            }
        }
    }

    #[test]
    fn every_legend_character_has_a_glyph() {
        for c in "gt matched missed pred spurious dbe_acc dbe_com px (r = 10) pe_ori deg nan (under 15360 px) wall table floor cm 0.1234".chars() {
            assert!(c == ' ' || crate::viz::glyph(c).or_else(|| letter(c)).is_some(), "{c:?}");
        }
    }
}
