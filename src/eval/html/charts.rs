//! Inline SVG charts for the HTML reports: numbered axes with labels,
//! horizontal bars, grouped bars with counts, histograms, scatters and colour
//! scales. Plain SVG and CSS, no script, so a page reads the same offline,
//! in any browser and on paper.
use std::fmt::Write;

/// Escapes text for HTML and SVG.
pub fn esc(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

/// A linear axis: the data range widened to multiples of a 1-2-5 step, with
/// a numbered tick at every multiple (so a reader can read values off it).
#[derive(Clone, Debug)]
pub struct Axis {
    pub label: String,
    pub lo: f64,
    pub hi: f64,
    pub ticks: Vec<(f64, String)>,
}

/// The 1, 2 or 5 x 10^k step at or above `raw`.
pub fn nice_step(raw: f64) -> f64 {
    let raw = if raw.is_finite() && raw > 0.0 { raw } else { 1.0 };
    let mag = 10f64.powf(raw.log10().floor());
    [1.0, 2.0, 5.0, 10.0]
        .iter()
        .map(|m| m * mag)
        .find(|s| *s >= raw * (1.0 - 1e-9))
        .unwrap_or(10.0 * mag)
}

/// Decimals that print every multiple of `step` exactly.
fn decimals(step: f64) -> usize {
    (-step.log10() - 1e-9).ceil().max(0.0) as usize
}

impl Axis {
    /// An axis over `lo..hi` (about five intervals); a degenerate or
    /// non-finite range gets a unit-wide one.
    pub fn new(label: impl Into<String>, lo: f64, hi: f64) -> Axis {
        let (mut lo, mut hi) = if lo.is_finite() && hi.is_finite() {
            (lo.min(hi), lo.max(hi))
        } else {
            (0.0, 1.0)
        };
        if hi - lo <= 1e-12 * lo.abs().max(1e-12) {
            let pad = if lo != 0.0 { lo.abs() * 0.1 } else { 0.5 };
            lo -= pad;
            hi += pad;
        }
        let step = nice_step((hi - lo) / 5.0);
        // The tolerance points inwards: an end a hair off a multiple is that multiple.
        let (a, b) = (
            (lo / step + 1e-9).floor() as i64,
            (hi / step - 1e-9).ceil() as i64,
        );
        Self::stepped(label, a, b, step)
    }

    /// An axis from 0 to at least `max` (bar lengths are read from zero).
    pub fn from_zero(label: impl Into<String>, max: f64) -> Axis {
        let max = if max.is_finite() && max > 0.0 { max } else { 1.0 };
        Self::new(label, 0.0, max)
    }

    /// Counts: whole-number ticks from 0 to at least `max`.
    pub fn counts(label: impl Into<String>, max: usize) -> Axis {
        let step = nice_step(max.max(1) as f64 / 5.0).max(1.0).round();
        let b = (max.max(1) as f64 / step).ceil() as i64;
        Self::stepped(label, 0, b, step)
    }

    fn stepped(label: impl Into<String>, a: i64, b: i64, step: f64) -> Axis {
        let d = decimals(step);
        let ticks = (a..=b)
            .map(|k| {
                let v = k as f64 * step;
                let v = if v.abs() < step * 1e-9 { 0.0 } else { v };
                (v, format!("{v:.d$}"))
            })
            .collect();
        Axis {
            label: label.into(),
            lo: a as f64 * step,
            hi: b as f64 * step,
            ticks,
        }
    }

    /// Where `v` falls between pixel positions `p0` (at lo) and `p1` (at hi),
    /// clamped to the axis.
    pub fn pos(&self, v: f64, p0: f64, p1: f64) -> f64 {
        let t = ((v - self.lo) / (self.hi - self.lo)).clamp(0.0, 1.0);
        p0 + t * (p1 - p0)
    }
}

/// The plot area inside an SVG of `w` x `h`: margins for the tick numbers
/// and axis labels.
#[derive(Clone, Copy)]
struct Plot {
    w: f64,
    h: f64,
    x0: f64,
    x1: f64,
    y0: f64,
    y1: f64,
}

impl Plot {
    fn new(w: f64, h: f64, left: f64, bottom: f64) -> Plot {
        Plot {
            w,
            h,
            x0: left,
            x1: w - 16.0,
            y0: 14.0,
            y1: h - bottom,
        }
    }
}

fn svg_open(p: &Plot, class: &str, aria: &str) -> String {
    format!(
        "<svg xmlns=\"http://www.w3.org/2000/svg\" class=\"{class}\" width=\"{}\" height=\"{}\" viewBox=\"0 0 {0} {1}\" role=\"img\" aria-label=\"{}\">\n",
        p.w,
        p.h,
        esc(aria)
    )
}

/// The y axis: grid lines, numbered ticks and the rotated label.
fn y_axis(svg: &mut String, p: &Plot, y: &Axis) {
    for (v, label) in &y.ticks {
        let py = y.pos(*v, p.y1, p.y0);
        let _ = writeln!(
            svg,
            "<line class=\"grid\" x1=\"{}\" y1=\"{py:.1}\" x2=\"{}\" y2=\"{py:.1}\"/><text class=\"tick\" x=\"{}\" y=\"{:.1}\" text-anchor=\"end\">{}</text>",
            p.x0,
            p.x1,
            p.x0 - 5.0,
            py + 4.0,
            esc(label)
        );
    }
    let cy = (p.y0 + p.y1) / 2.0;
    let _ = writeln!(
        svg,
        "<line class=\"axis\" x1=\"{0}\" y1=\"{1}\" x2=\"{0}\" y2=\"{2}\"/><text class=\"axis-label\" x=\"14\" y=\"{cy:.1}\" text-anchor=\"middle\" transform=\"rotate(-90 14 {cy:.1})\">{3}</text>",
        p.x0,
        p.y0,
        p.y1,
        esc(&y.label)
    );
}

/// The x axis: numbered ticks under the plot and the label below them.
fn x_axis(svg: &mut String, p: &Plot, x: &Axis) {
    for (v, label) in &x.ticks {
        let px = x.pos(*v, p.x0, p.x1);
        let _ = writeln!(
            svg,
            "<line class=\"axis\" x1=\"{px:.1}\" y1=\"{0}\" x2=\"{px:.1}\" y2=\"{1}\"/><text class=\"tick\" x=\"{px:.1}\" y=\"{2}\" text-anchor=\"middle\">{3}</text>",
            p.y1,
            p.y1 + 4.0,
            p.y1 + 16.0,
            esc(label)
        );
    }
    let _ = writeln!(
        svg,
        "<line class=\"axis\" x1=\"{0}\" y1=\"{2}\" x2=\"{1}\" y2=\"{2}\"/><text class=\"axis-label\" x=\"{3:.1}\" y=\"{4}\" text-anchor=\"middle\">{5}</text>",
        p.x0,
        p.x1,
        p.y1,
        (p.x0 + p.x1) / 2.0,
        p.y1 + 32.0,
        esc(&x.label)
    );
}

/// A chart with its title (with the unit) above and a caption below.
pub fn figure(title: &str, svg: &str, caption: &str) -> String {
    format!(
        "<figure>\n<div class=\"chart-title\">{}</div>\n{svg}<figcaption>{caption}</figcaption>\n</figure>\n",
        esc(title)
    )
}

/// Horizontal bars, one per row (label, value, note shown after the value).
pub fn hbars(aria: &str, rows: &[(String, f64, String)], x_label: &str) -> String {
    let label_w = 8.0
        * rows
            .iter()
            .map(|r| r.0.chars().count())
            .max()
            .unwrap_or(4)
            .clamp(4, 28) as f64;
    let row_h = 18.0;
    let max = rows
        .iter()
        .map(|r| r.1)
        .filter(|v| v.is_finite())
        .fold(0.0, f64::max);
    let x = Axis::from_zero(x_label, max);
    let h = row_h * rows.len() as f64 + 14.0 + 44.0;
    let mut p = Plot::new(label_w + 16.0 + 480.0 + 110.0, h, label_w + 16.0, 44.0);
    p.x1 = p.x0 + 480.0;
    let mut svg = svg_open(&p, "bars", aria);
    for (v, _) in &x.ticks {
        let px = x.pos(*v, p.x0, p.x1);
        let _ = writeln!(
            svg,
            "<line class=\"grid\" x1=\"{px:.1}\" y1=\"{}\" x2=\"{px:.1}\" y2=\"{}\"/>",
            p.y0, p.y1
        );
    }
    for (i, (label, v, note)) in rows.iter().enumerate() {
        let y = p.y0 + i as f64 * row_h;
        let w = if v.is_finite() {
            (x.pos(*v, p.x0, p.x1) - p.x0).max(1.0)
        } else {
            0.0
        };
        let _ = writeln!(
            svg,
            "<text x=\"{:.1}\" y=\"{:.1}\" text-anchor=\"end\">{}</text><rect x=\"{:.1}\" y=\"{y:.1}\" width=\"{w:.1}\" height=\"{}\" fill=\"#4878a8\"/><text class=\"value\" x=\"{:.1}\" y=\"{:.1}\">{v:.4} {}</text>",
            p.x0 - 6.0,
            y + 12.0,
            esc(label),
            p.x0,
            row_h - 4.0,
            p.x0 + w + 4.0,
            y + 12.0,
            esc(note)
        );
    }
    x_axis(&mut svg, &p, &x);
    svg + "</svg>\n"
}

/// A histogram of `values` in `bins` equal bins over a numbered axis, the
/// count of images on the y axis.
pub fn histogram(name: &str, values: &[f64], bins: usize, x_label: &str) -> String {
    let finite: Vec<f64> = values.iter().copied().filter(|v| v.is_finite()).collect();
    if finite.is_empty() {
        return format!("<p>{}: no values.</p>\n", esc(name));
    }
    let lo = finite.iter().copied().fold(f64::INFINITY, f64::min);
    let hi = finite.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let x = Axis::new(x_label, lo, hi);
    let width = (x.hi - x.lo) / bins as f64;
    let mut counts = vec![0usize; bins];
    for v in &finite {
        let k = (((v - x.lo) / width).max(0.0) as usize).min(bins - 1);
        counts[k] += 1;
    }
    let top = *counts.iter().max().unwrap_or(&1);
    let y = Axis::counts("images", top);
    let p = Plot::new(420.0, 230.0, 52.0, 44.0);
    let mut svg = format!(
        "<figure><svg xmlns=\"http://www.w3.org/2000/svg\" class=\"histogram\" width=\"{}\" height=\"{}\" role=\"img\" aria-label=\"histogram of {}\">\n",
        p.w,
        p.h,
        esc(name)
    );
    y_axis(&mut svg, &p, &y);
    let bw = (p.x1 - p.x0) / bins as f64;
    for (k, &n) in counts.iter().enumerate() {
        let top_y = y.pos(n as f64, p.y1, p.y0);
        let _ = writeln!(
            svg,
            "<rect x=\"{:.1}\" y=\"{top_y:.1}\" width=\"{:.1}\" height=\"{:.1}\" fill=\"#d0743c\"><title>{n} image(s) in [{:.4}, {:.4})</title></rect>",
            p.x0 + k as f64 * bw,
            (bw - 1.0).max(0.5),
            p.y1 - top_y,
            x.lo + k as f64 * width,
            x.lo + (k + 1) as f64 * width
        );
    }
    x_axis(&mut svg, &p, &x);
    let _ = writeln!(
        svg,
        "</svg><figcaption>{}: {} image(s) in {bins} bins; tallest bin {top}</figcaption></figure>",
        esc(name),
        finite.len()
    );
    svg
}

/// One set of bars in a [`grouped_bars`] chart.
pub struct Series {
    pub name: String,
    pub colour: &'static str,
    /// One value per category (NaN: no bar).
    pub values: Vec<f64>,
    /// An interval per category, drawn as a whisker.
    pub bounds: Option<Vec<(f64, f64)>>,
}

/// The colours of the first and second model, told apart in grey print too.
pub const COLOURS: [&str; 2] = ["#4878a8", "#d0743c"];

/// Vertical bars per category (a depth band), one per series side by side,
/// each with its value above and the category's note (the image count)
/// under its label.
pub fn grouped_bars(
    aria: &str,
    categories: &[String],
    notes: &[String],
    series: &[Series],
    y_label: &str,
) -> String {
    let mut max = 0.0f64;
    for s in series {
        for (k, v) in s.values.iter().enumerate() {
            max = max.max(if v.is_finite() { *v } else { 0.0 });
            if let Some((_, hi)) = s.bounds.as_ref().and_then(|b| b.get(k)) {
                if hi.is_finite() {
                    max = max.max(*hi);
                }
            }
        }
    }
    let y = Axis::from_zero(y_label, max);
    let group_w = 34.0 * series.len() as f64 + 40.0;
    let legend = if series.len() > 1 { 24.0 } else { 0.0 };
    let mut p = Plot::new(
        60.0 + group_w * categories.len().max(1) as f64 + 16.0,
        250.0 + legend,
        60.0,
        58.0,
    );
    p.y0 += legend;
    let mut svg = svg_open(&p, "bands", aria);
    y_axis(&mut svg, &p, &y);
    for (i, s) in series.iter().enumerate().filter(|_| series.len() > 1) {
        let lx = p.x0 + 10.0 + i as f64 * 130.0;
        let _ = writeln!(
            svg,
            "<rect x=\"{lx}\" y=\"4\" width=\"12\" height=\"12\" fill=\"{}\"/><text x=\"{}\" y=\"14\">{}</text>",
            s.colour,
            lx + 16.0,
            esc(&s.name)
        );
    }
    let bar_w = 28.0;
    for (c, cat) in categories.iter().enumerate() {
        let gx = p.x0 + c as f64 * group_w + 20.0;
        for (i, s) in series.iter().enumerate() {
            let bx = gx + i as f64 * (bar_w + 6.0);
            let cx = bx + bar_w / 2.0;
            let Some(&v) = s.values.get(c).filter(|v| v.is_finite()) else {
                let _ = writeln!(
                    svg,
                    "<text class=\"value\" x=\"{cx:.1}\" y=\"{:.1}\" text-anchor=\"middle\">none</text>",
                    p.y1 - 4.0
                );
                continue;
            };
            let top = y.pos(v, p.y1, p.y0);
            let _ = writeln!(
                svg,
                "<rect x=\"{bx:.1}\" y=\"{top:.1}\" width=\"{bar_w}\" height=\"{:.1}\" fill=\"{}\"><title>{}: {v:.4}</title></rect>",
                (p.y1 - top).max(0.5),
                s.colour,
                esc(&s.name)
            );
            let mut label_y = top - 4.0;
            if let Some(&(lo, hi)) = s
                .bounds
                .as_ref()
                .and_then(|b| b.get(c))
                .filter(|b| b.0.is_finite() && b.1.is_finite())
            {
                let (ylo, yhi) = (y.pos(lo, p.y1, p.y0), y.pos(hi, p.y1, p.y0));
                let _ = writeln!(
                    svg,
                    "<path class=\"whisker\" d=\"M{cx:.1} {ylo:.1}V{yhi:.1}M{:.1} {ylo:.1}h8M{:.1} {yhi:.1}h8\"/>",
                    cx - 4.0,
                    cx - 4.0
                );
                label_y = label_y.min(yhi - 4.0);
            }
            let _ = writeln!(
                svg,
                "<text class=\"value\" x=\"{cx:.1}\" y=\"{label_y:.1}\" text-anchor=\"middle\">{}</text>",
                short(v)
            );
        }
        let mid = gx + (series.len() as f64 * (bar_w + 6.0) - 6.0) / 2.0;
        let _ = writeln!(
            svg,
            "<text class=\"tick\" x=\"{mid:.1}\" y=\"{:.1}\" text-anchor=\"middle\">{}</text><text class=\"count\" x=\"{mid:.1}\" y=\"{:.1}\" text-anchor=\"middle\">{}</text>",
            p.y1 + 15.0,
            esc(cat),
            p.y1 + 29.0,
            esc(notes.get(c).map_or("", String::as_str))
        );
    }
    let _ = writeln!(
        svg,
        "<line class=\"axis\" x1=\"{0}\" y1=\"{2}\" x2=\"{1}\" y2=\"{2}\"/><text class=\"axis-label\" x=\"{3:.1}\" y=\"{4}\" text-anchor=\"middle\">ground-truth depth band (m)</text>",
        p.x0,
        p.x1,
        p.y1,
        (p.x0 + p.x1) / 2.0,
        p.y1 + 48.0
    );
    svg + "</svg>\n"
}

/// A value with three significant digits for a bar's label.
fn short(v: f64) -> String {
    if v == 0.0 || !v.is_finite() {
        return format!("{v}");
    }
    let d = (2 - v.abs().log10().floor() as i64).clamp(0, 6) as usize;
    format!("{v:.d$}")
}

/// A scatter: one `<circle>` per point (x, y, tooltip); with `diagonal` the
/// line y = x is drawn (both axes should then be the same).
pub fn scatter(aria: &str, x: &Axis, y: &Axis, points: &[(f64, f64, String)], diagonal: bool) -> String {
    let side = if diagonal { 400.0 } else { 480.0 };
    let mut p = Plot::new(side + 76.0, 400.0 + 58.0, 60.0, 58.0);
    p.x1 = p.x0 + side;
    p.w = p.x1 + 16.0;
    let mut svg = svg_open(&p, "scatter", aria);
    y_axis(&mut svg, &p, y);
    for (v, _) in &x.ticks {
        let px = x.pos(*v, p.x0, p.x1);
        let _ = writeln!(
            svg,
            "<line class=\"grid\" x1=\"{px:.1}\" y1=\"{}\" x2=\"{px:.1}\" y2=\"{}\"/>",
            p.y0, p.y1
        );
    }
    if diagonal {
        let lo = x.lo.max(y.lo);
        let hi = x.hi.min(y.hi);
        let _ = writeln!(
            svg,
            "<line class=\"diagonal\" x1=\"{:.1}\" y1=\"{:.1}\" x2=\"{:.1}\" y2=\"{:.1}\"><title>y = x</title></line>",
            x.pos(lo, p.x0, p.x1),
            y.pos(lo, p.y1, p.y0),
            x.pos(hi, p.x0, p.x1),
            y.pos(hi, p.y1, p.y0)
        );
    }
    for (px, py, tip) in points {
        let _ = writeln!(
            svg,
            "<circle cx=\"{:.1}\" cy=\"{:.1}\" r=\"3.5\"><title>{}</title></circle>",
            x.pos(*px, p.x0, p.x1),
            y.pos(*py, p.y1, p.y0),
            esc(tip)
        );
    }
    x_axis(&mut svg, &p, x);
    svg + "</svg>\n"
}

/// A horizontal colour scale: `stops` (left to right) with numbered ticks at
/// fractions 0..1 and a label, for the strips' colour maps.
pub fn colour_scale(id: &str, stops: &[[u8; 3]], ticks: &[(f64, String)], label: &str) -> String {
    // Wide enough for the label (about 6 px a character at 12 px).
    let (x0, bar_w) = (10.0, 280.0);
    let w = (label.chars().count() as f64 * 6.2 + 20.0).max(x0 + bar_w + 20.0);
    let mut svg = format!(
        "<svg xmlns=\"http://www.w3.org/2000/svg\" class=\"scale\" width=\"{w}\" height=\"52\" role=\"img\" aria-label=\"colour scale: {}\">\n<defs><linearGradient id=\"{id}\">",
        esc(label)
    );
    let n = stops.len().max(2) - 1;
    for (k, c) in stops.iter().enumerate() {
        let _ = write!(
            svg,
            "<stop offset=\"{:.3}\" stop-color=\"#{:02x}{:02x}{:02x}\"/>",
            k as f64 / n as f64,
            c[0],
            c[1],
            c[2]
        );
    }
    let _ = writeln!(
        svg,
        "</linearGradient></defs><rect x=\"{x0}\" y=\"2\" width=\"{bar_w}\" height=\"12\" fill=\"url(#{id})\" stroke=\"#333\" stroke-width=\"0.5\"/>"
    );
    for (t, text) in ticks {
        let px = x0 + t.clamp(0.0, 1.0) * bar_w;
        let _ = writeln!(
            svg,
            "<line class=\"axis\" x1=\"{px:.1}\" y1=\"14\" x2=\"{px:.1}\" y2=\"18\"/><text class=\"tick\" x=\"{px:.1}\" y=\"29\" text-anchor=\"middle\">{}</text>",
            esc(text)
        );
    }
    let _ = writeln!(
        svg,
        "<text class=\"axis-label\" x=\"{:.1}\" y=\"46\" text-anchor=\"middle\">{}</text></svg>",
        w / 2.0,
        esc(label)
    );
    svg
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn axes_end_on_numbered_multiples() {
        let a = Axis::new("x", 0.013, 0.087);
        let labels: Vec<&str> = a.ticks.iter().map(|t| t.1.as_str()).collect();
        assert_eq!(labels, ["0.00", "0.02", "0.04", "0.06", "0.08", "0.10"]);
        let c = Axis::counts("n", 7);
        assert_eq!(
            c.ticks.iter().map(|t| t.1.as_str()).collect::<Vec<_>>(),
            ["0", "2", "4", "6", "8"]
        );
        let z = Axis::new("flat", 2.0, 2.0);
        assert!(z.lo < 2.0 && z.hi > 2.0);
        assert_eq!(Axis::new("neg", -0.3, 0.2).ticks[3].1, "0.0");
    }
}
