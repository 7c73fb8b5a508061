//! Pictures of depth: colour-mapped depth maps, per-pixel error maps, a
//! vertical colour bar, and side-by-side strips (`RGB | GT | prediction | error`);
//! [`pointcloud`] turns a depth map with its RGB into a coloured PLY.
//!
//! Everything here is a pure function from maps to [`RgbImage`]s; the only
//! I/O is [`write_png`] (atomic, with the colour range in the PNG's `tEXt`
//! chunks so a picture says what its colours mean).
//!
//! Conventions:
//! - a depth pixel is valid when it is finite and > 0 (0 = no measurement, as
//!   in the files); invalid pixels get one neutral colour, never a map colour;
//! - a value maps to the fraction `t = (v - min) / (max - min)` clamped to
//!   0..1 and then to the colour `gradient.eval_continuous(t)` of the
//!   [colorous](https://docs.rs/colorous) gradient (no hand-typed tables);
//!   a degenerate range (`max <= min`, e.g. a per-image range of a constant
//!   map) maps every valid value to `t = 0.5`;
//! - the error map is abs_rel, `|g - p| / g`, wherever the ground truth is
//!   valid; a non-finite prediction there counts as an infinite error.
//!
//! ```
//! use p3d_tools::viz::{colourise, percentile_range, Cmap, NEUTRAL};
//! use p3d_tools::DepthMap;
//!
//! let map = DepthMap::new(2, 1, vec![1.0, 0.0])?; // one valid pixel, one hole
//! let range = percentile_range(&map, 2.0, 98.0).expect("one valid pixel");
//! let img = colourise(&map, range, Cmap::Turbo, NEUTRAL);
//! assert_eq!(*img.get_pixel(1, 0), NEUTRAL); // holes never get a map colour
//! # Ok::<(), p3d_tools::Error>(())
//! ```
use crate::depth::DepthMap;
use crate::error::{Error, Result};
use image::{Rgb, RgbImage};
use std::path::Path;
use std::str::FromStr;

pub mod pointcloud;

/// The colour maps offered (all perceptually ordered, low to high).
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Cmap {
    Turbo,
    Magma,
    Viridis,
    Inferno,
    Plasma,
}

impl Cmap {
    pub fn gradient(self) -> colorous::Gradient {
        match self {
            Cmap::Turbo => colorous::TURBO,
            Cmap::Magma => colorous::MAGMA,
            Cmap::Viridis => colorous::VIRIDIS,
            Cmap::Inferno => colorous::INFERNO,
            Cmap::Plasma => colorous::PLASMA,
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            Cmap::Turbo => "turbo",
            Cmap::Magma => "magma",
            Cmap::Viridis => "viridis",
            Cmap::Inferno => "inferno",
            Cmap::Plasma => "plasma",
        }
    }

    /// The colour at fraction `t` (clamped to 0..1).
    pub fn at(self, t: f64) -> Rgb<u8> {
        let t = if t.is_nan() { 0.0 } else { t.clamp(0.0, 1.0) };
        Rgb(self.gradient().eval_continuous(t).into_array())
    }
}

/// The value range a colour map spans, in the map's unit (metres for depth).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Range {
    pub min: f32,
    pub max: f32,
}

impl Range {
    /// The fraction of the colour map for value `v` (see the module docs).
    pub fn fraction(&self, v: f32) -> f64 {
        let (lo, hi) = (self.min as f64, self.max as f64);
        if hi > lo {
            ((v as f64 - lo) / (hi - lo)).clamp(0.0, 1.0)
        } else {
            0.5
        }
    }
}

impl FromStr for Range {
    type Err = String;
    /// `MIN,MAX`, e.g. `0,10`.
    fn from_str(s: &str) -> std::result::Result<Self, String> {
        let bad = || format!("a range is MIN,MAX with MIN < MAX, e.g. 0,10; got {s:?}");
        let (a, b) = s.split_once(',').ok_or_else(bad)?;
        let (min, max): (f32, f32) = (
            a.trim().parse().map_err(|_| bad())?,
            b.trim().parse().map_err(|_| bad())?,
        );
        if !(min.is_finite() && max.is_finite() && min < max) {
            return Err(bad());
        }
        Ok(Range { min, max })
    }
}

/// An `RRGGBB` hex colour (a leading `#` is allowed), e.g. `808080`.
pub fn parse_hex_colour(s: &str) -> std::result::Result<Rgb<u8>, String> {
    let h = s.trim().trim_start_matches('#');
    let bad = || format!("a colour is RRGGBB in hex, e.g. 808080; got {s:?}");
    if h.len() != 6 || !h.is_ascii() {
        return Err(bad());
    }
    let byte = |i: usize| u8::from_str_radix(&h[i..i + 2], 16).map_err(|_| bad());
    Ok(Rgb([byte(0)?, byte(2)?, byte(4)?]))
}

/// The default neutral colour of invalid pixels (mid grey).
pub const NEUTRAL: Rgb<u8> = Rgb([0x80, 0x80, 0x80]);

/// A depth pixel holds a measurement.
pub fn is_valid_depth(v: f32) -> bool {
    v.is_finite() && v > 0.0
}

/// The `lo`-th to `hi`-th percentiles (0..100, linear interpolation between
/// order statistics as numpy's default) of the valid pixels; `None` if none.
pub fn percentile_range(map: &DepthMap, lo: f64, hi: f64) -> Option<Range> {
    let mut v: Vec<f32> = map
        .data()
        .iter()
        .copied()
        .filter(|&x| is_valid_depth(x))
        .collect();
    if v.is_empty() {
        return None;
    }
    v.sort_by(f32::total_cmp);
    let q = |p: f64| {
        let pos = (p / 100.0).clamp(0.0, 1.0) * (v.len() - 1) as f64;
        let (i, f) = (pos.floor() as usize, pos.fract());
        let j = (i + 1).min(v.len() - 1);
        (v[i] as f64 + (v[j] as f64 - v[i] as f64) * f) as f32
    };
    Some(Range {
        min: q(lo),
        max: q(hi),
    })
}

/// Colours a depth map: valid pixels (finite, > 0) by `cmap` over `range`,
/// the others `invalid`.
pub fn colourise(map: &DepthMap, range: Range, cmap: Cmap, invalid: Rgb<u8>) -> RgbImage {
    colourise_with(map, range, cmap, invalid, is_valid_depth)
}

/// As [`colourise`], with the validity rule given (the error map counts 0 as
/// a valid value and NaN as "no ground truth").
pub fn colourise_with(
    map: &DepthMap,
    range: Range,
    cmap: Cmap,
    invalid: Rgb<u8>,
    valid: impl Fn(f32) -> bool,
) -> RgbImage {
    let gradient = cmap.gradient();
    let mut img = RgbImage::new(map.width() as u32, map.height() as u32);
    for (px, &v) in img.pixels_mut().zip(map.data()) {
        *px = if valid(v) {
            Rgb(gradient.eval_continuous(range.fraction(v)).into_array())
        } else {
            invalid
        };
    }
    img
}

/// Per-pixel abs_rel `|g - p| / g` where `gt` is valid (finite, > 0), NaN
/// elsewhere. A non-finite prediction at a valid ground-truth pixel gives
/// `+inf` (drawn in the top colour). The sizes must agree.
pub fn error_map(gt: &DepthMap, pred: &DepthMap) -> Result<DepthMap> {
    if gt.shape() != pred.shape() {
        return Err(Error::Invalid(format!(
            "ground truth is {}x{} (HxW) but the prediction is {}x{}",
            gt.height(),
            gt.width(),
            pred.height(),
            pred.width()
        )));
    }
    let data = gt
        .data()
        .iter()
        .zip(pred.data())
        .map(|(&g, &p)| {
            if !is_valid_depth(g) {
                f32::NAN
            } else if !p.is_finite() {
                f32::INFINITY
            } else {
                (g - p).abs() / g
            }
        })
        .collect();
    DepthMap::new(gt.width(), gt.height(), data)
}

/// Colours an error map from [`error_map`] by `cmap` over `0..max_error`
/// (0 = the gradient's first colour); NaN (no ground truth) is `invalid`.
pub fn colourise_error(err: &DepthMap, max_error: f32, cmap: Cmap, invalid: Rgb<u8>) -> RgbImage {
    let range = Range {
        min: 0.0,
        max: max_error,
    };
    colourise_with(err, range, cmap, invalid, |v| !v.is_nan())
}

/// Images side by side, left to right, no gaps. The heights must agree.
pub fn hstack(images: &[&RgbImage]) -> Result<RgbImage> {
    let Some(first) = images.first() else {
        return Err(Error::Invalid("nothing to put side by side".into()));
    };
    let h = first.height();
    if let Some(bad) = images.iter().find(|i| i.height() != h) {
        return Err(Error::Invalid(format!(
            "images side by side need one height; got {h} and {}",
            bad.height()
        )));
    }
    let w: u32 = images.iter().map(|i| i.width()).sum();
    let mut out = RgbImage::new(w, h);
    let mut x0 = 0;
    for img in images {
        image::imageops::replace(&mut out, *img, x0 as i64, 0);
        x0 += img.width();
    }
    Ok(out)
}

/// Background of the colour bar's margin and label area.
const BAR_BACKGROUND: Rgb<u8> = Rgb([255, 255, 255]);
const BAR_INK: Rgb<u8> = Rgb([0, 0, 0]);

/// Tick values with their labels: both ends of the range, and between them
/// the multiples of a "nice" step (1, 2 or 5 x 10^k, about 5 intervals).
/// Interior labels use the step's decimals; the ends are printed with up to
/// `max(2, step decimals)` decimals, trailing zeros dropped.
pub fn ticks(range: Range) -> Vec<(f32, String)> {
    let (lo, hi) = (range.min as f64, range.max as f64);
    let trim = |s: String| {
        if s.contains('.') {
            s.trim_end_matches('0').trim_end_matches('.').to_string()
        } else {
            s
        }
    };
    if !(hi > lo) {
        return vec![(range.min, trim(format!("{lo:.2}")))];
    }
    let raw = (hi - lo) / 5.0;
    let mag = 10f64.powf(raw.log10().floor());
    let step = [1.0, 2.0, 5.0, 10.0]
        .iter()
        .map(|m| m * mag)
        .find(|s| *s >= raw * (1.0 - 1e-6)) // f32 ends: 0.05f32 / 5 is a hair above 0.01
        .unwrap_or(10.0 * mag);
    let decimals = (-step.log10().floor()).max(0.0) as usize;
    let end_decimals = decimals.max(2);
    let mut v = vec![(range.min, trim(format!("{lo:.end_decimals$}")))];
    let eps = step * 1e-6;
    let mut k = (lo / step).ceil();
    while k * step < hi - eps {
        let t = k * step;
        if t > lo + eps {
            v.push((t as f32, format!("{t:.decimals$}")));
        }
        k += 1.0;
    }
    v.push((range.max, trim(format!("{hi:.end_decimals$}"))));
    v
}

/// A 3x5 bitmap font for tick labels: digits, '.', '-' (rows top to bottom,
/// 3 bits each, most significant = left).
pub(crate) fn glyph(c: char) -> Option<[u8; 5]> {
    Some(match c {
        '0' => [7, 5, 5, 5, 7],
        '1' => [2, 6, 2, 2, 7],
        '2' => [7, 1, 7, 4, 7],
        '3' => [7, 1, 7, 1, 7],
        '4' => [5, 5, 7, 1, 1],
        '5' => [7, 4, 7, 1, 7],
        '6' => [7, 4, 7, 5, 7],
        '7' => [7, 1, 1, 1, 1],
        '8' => [7, 5, 7, 5, 7],
        '9' => [7, 5, 7, 1, 7],
        '.' => [0, 0, 0, 0, 2],
        '-' => [0, 0, 7, 0, 0],
        _ => return None,
    })
}

/// Draws `text` with its top-left corner at (x, y), each font pixel a
/// `scale` x `scale` square; clipped at the image border.
fn draw_text(img: &mut RgbImage, x: i64, y: i64, text: &str, scale: u32, ink: Rgb<u8>) {
    let s = scale as i64;
    for (k, c) in text.chars().enumerate() {
        let Some(rows) = glyph(c) else { continue };
        let gx = x + k as i64 * 4 * s;
        for (r, bits) in rows.iter().enumerate() {
            for col in 0..3 {
                if bits & (4 >> col) == 0 {
                    continue;
                }
                for dy in 0..s {
                    for dx in 0..s {
                        let (px, py) = (gx + col * s + dx, y + r as i64 * s + dy);
                        if px >= 0 && py >= 0 && (px as u32) < img.width() && (py as u32) < img.height() {
                            img.put_pixel(px as u32, py as u32, ink);
                        }
                    }
                }
            }
        }
    }
}

/// A vertical colour bar `height` pixels tall for `range` (top = max,
/// bottom = min): a white margin, the gradient, tick marks at
/// [`ticks`] and their labels (in the range's unit) on the right. Labels are
/// drawn only where the bar is tall enough to hold them apart.
pub fn colour_bar(height: u32, range: Range, cmap: Cmap) -> RgbImage {
    let scale = (height / 160).clamp(1, 4);
    let all = ticks(range);
    let chars = all.iter().map(|(_, l)| l.chars().count()).max().unwrap_or(1) as u32;
    let (margin, bar_w, tick_w, gap) = (4 * scale, 12 * scale, 3 * scale, 2 * scale);
    let label_w = chars * 4 * scale;
    let width = margin + bar_w + tick_w + gap + label_w + margin;
    let mut img = RgbImage::from_pixel(width, height, BAR_BACKGROUND);
    let gradient = cmap.gradient();
    for y in 0..height {
        let t = if height > 1 {
            1.0 - y as f64 / (height - 1) as f64
        } else {
            0.5
        };
        let c = Rgb(gradient.eval_continuous(t).into_array());
        for x in margin..margin + bar_w {
            img.put_pixel(x, y, c);
        }
    }
    let y_of = |v: f32| {
        let t = range.fraction(v);
        (((1.0 - t) * (height.max(1) - 1) as f64).round() as i64).clamp(0, height as i64 - 1)
    };
    // Labels need one glyph height and a gap between them: the ends always
    // stay, interior ticks too close to a kept one are left out.
    let glyph_h = (5 * scale) as i64;
    let spacing = glyph_h + 2 * scale as i64;
    let (first, last) = (all[0].clone(), all[all.len() - 1].clone());
    let mut kept = vec![first.clone()];
    if all.len() > 1 {
        for t in &all[1..all.len() - 1] {
            let y = y_of(t.0);
            let prev = y_of(kept[kept.len() - 1].0);
            if (prev - y).abs() >= spacing && (y - y_of(last.0)).abs() >= spacing {
                kept.push(t.clone());
            }
        }
        kept.push(last);
    }
    let draw_labels = height as i64 >= 2 * spacing;
    for (v, label) in &kept {
        let y = y_of(*v);
        for x in margin + bar_w..margin + bar_w + tick_w {
            for dy in 0..scale as i64 {
                let yy = (y + dy).min(height as i64 - 1);
                img.put_pixel(x, yy as u32, BAR_INK);
            }
        }
        if draw_labels {
            let top = (y - glyph_h / 2).clamp(0, (height as i64 - glyph_h).max(0));
            draw_text(
                &mut img,
                (margin + bar_w + tick_w + gap) as i64,
                top,
                label,
                scale,
                BAR_INK,
            );
        }
    }
    img
}

/// Appends a [`colour_bar`] as tall as `img` on its right.
pub fn with_colour_bar(img: &RgbImage, range: Range, cmap: Cmap) -> RgbImage {
    let bar = colour_bar(img.height(), range, cmap);
    hstack(&[img, &bar]).expect("same height")
}

/// `tEXt` entries that describe a colour-mapped picture.
pub fn range_text(range: Range, cmap: Cmap, unit: &str) -> Vec<(String, String)> {
    vec![
        ("p3d-range".into(), format!("{},{}", range.min, range.max)),
        ("p3d-cmap".into(), cmap.name().into()),
        ("p3d-unit".into(), unit.into()),
        (
            "Software".into(),
            format!("p3d-tools {}", env!("CARGO_PKG_VERSION")),
        ),
    ]
}

/// Writes an 8-bit RGB PNG atomically, with `tEXt` chunks (keyword, text).
pub fn write_png(path: &Path, img: &RgbImage, text: &[(String, String)]) -> Result<()> {
    crate::io::write_atomically(path, |file| {
        let mut enc = png::Encoder::new(file, img.width(), img.height());
        enc.set_color(png::ColorType::Rgb);
        enc.set_depth(png::BitDepth::Eight);
        for (k, v) in text {
            enc.add_text_chunk(k.clone(), v.clone())
                .map_err(std::io::Error::other)?;
        }
        let mut w = enc.write_header().map_err(std::io::Error::other)?;
        w.write_image_data(img.as_raw()).map_err(std::io::Error::other)?;
        w.finish().map_err(std::io::Error::other)
    })
}

/// How a strip is drawn: the depth range (None: the ground truth's 2nd-98th
/// percentile), the colour maps, the abs_rel at the top of the error map and
/// the colour of invalid pixels.
#[derive(Clone, Copy, Debug)]
pub struct StripStyle {
    pub range: Option<Range>,
    pub cmap: Cmap,
    pub error_cmap: Cmap,
    pub max_error: f32,
    pub invalid: Rgb<u8>,
}

impl Default for StripStyle {
    fn default() -> Self {
        StripStyle {
            range: None,
            cmap: Cmap::Turbo,
            error_cmap: Cmap::Magma,
            max_error: 0.5,
            invalid: Rgb([0x80, 0x80, 0x80]),
        }
    }
}

/// The `RGB | GT | prediction | abs_rel error` strip (what `viz strip` writes),
/// and the depth range it used. All three inputs must have the same size.
pub fn strip(rgb: &RgbImage, gt: &DepthMap, pred: &DepthMap, style: StripStyle) -> Result<(RgbImage, Range)> {
    if (rgb.width() as usize, rgb.height() as usize) != (gt.width(), gt.height()) {
        return Err(Error::Invalid(format!(
            "the RGB image is {}x{} (WxH) but the ground truth is {}x{}",
            rgb.width(),
            rgb.height(),
            gt.width(),
            gt.height()
        )));
    }
    let err = error_map(gt, pred)?;
    let range = style
        .range
        .or_else(|| percentile_range(gt, 2.0, 98.0))
        .or_else(|| percentile_range(pred, 2.0, 98.0))
        .unwrap_or(Range { min: 0.0, max: 10.0 });
    let panels = [
        rgb.clone(),
        colourise(gt, range, style.cmap, style.invalid),
        colourise(pred, range, style.cmap, style.invalid),
        colourise_error(&err, style.max_error, style.error_cmap, style.invalid),
    ];
    Ok((hstack(&panels.iter().collect::<Vec<_>>())?, range))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ranges_and_colours_parse() {
        assert_eq!("0,10".parse::<Range>().unwrap(), Range { min: 0.0, max: 10.0 });
        assert!("10,0".parse::<Range>().is_err());
        assert!("3".parse::<Range>().is_err());
        assert_eq!(parse_hex_colour("#102030").unwrap(), Rgb([16, 32, 48]));
        assert!(parse_hex_colour("12345").is_err());
    }

    #[test]
    fn percentiles_interpolate() {
        let m = DepthMap::new(5, 1, vec![0.0, 1.0, 2.0, 3.0, 4.0]).unwrap();
        let r = percentile_range(&m, 0.0, 50.0).unwrap();
        assert_eq!((r.min, r.max), (1.0, 2.5));
    }

    #[test]
    fn ticks_include_the_ends() {
        let labels = |r: Range| ticks(r).into_iter().map(|(_, l)| l).collect::<Vec<_>>();
        assert_eq!(
            labels(Range { min: 0.0, max: 10.0 }),
            ["0", "2", "4", "6", "8", "10"]
        );
        assert_eq!(
            labels(Range {
                min: 1.714818,
                max: 6.2379317
            }),
            ["1.71", "2", "3", "4", "5", "6", "6.24"]
        );
        assert_eq!(
            labels(Range { min: 0.0, max: 0.5 }),
            ["0", "0.1", "0.2", "0.3", "0.4", "0.5"]
        );
        let t = ticks(Range { min: 0.3, max: 0.7 });
        assert_eq!((t[0].0, t[t.len() - 1].0), (0.3, 0.7));
    }

    #[test]
    fn error_is_nan_without_ground_truth() {
        let g = DepthMap::new(3, 1, vec![0.0, 2.0, 2.0]).unwrap();
        let p = DepthMap::new(3, 1, vec![1.0, 1.0, f32::NAN]).unwrap();
        let e = error_map(&g, &p).unwrap();
        assert!(e.data()[0].is_nan());
        assert_eq!(e.data()[1], 0.5);
        assert_eq!(e.data()[2], f32::INFINITY);
    }
}
