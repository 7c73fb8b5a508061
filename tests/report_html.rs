//! The HTML reports of `eval --report` and `compare --report` on a small
//! synthetic set whose scenes lie at different depths: the settings in words,
//! numbered and labelled axes, the scatters (one circle per image, the
//! diagonal on compare's), the per-band charts, the strips; and both pages
//! rendered in headless Chromium, the screenshots kept for a person to look at.
mod common;
use common::*;
use p3d_tools::io::{write_depth, DepthScale};
use p3d_tools::DepthMap;
use std::path::{Path, PathBuf};

const MM: DepthScale = DepthScale {
    png: 1000.0,
    float: 1.0,
};
const W: usize = 64;
const H: usize = 48;
const N: usize = 12;

fn p(path: &Path) -> &str {
    path.to_str().unwrap()
}

/// The generic dataset with the crop and caps given: bts arithmetic, no crop,
/// no scaling, three depth bands.
const FLAGS: [&str; 12] = [
    "--dataset",
    "generic",
    "--protocol",
    "bts",
    "--crop",
    "none",
    "--min-depth",
    "1e-3",
    "--max-depth",
    "10",
    "--depth-bands",
    "0,2,4,10",
];

/// gt/SCENE/IMG.png: a vertical ramp from `base` to `2 base` metres (base
/// grows with the image, so the scenes lie at different depths); a/ the
/// prediction `gt (1 + e_i)` with a ripple, b/ a copy of a scaled by 0.9
/// (better where a over-estimates by more than about 11 %, worse elsewhere);
/// rgb/ a picture of the same size.
fn dataset(root: &Path) {
    for i in 0..N {
        let scene = if i % 2 == 0 { "kitchen" } else { "office" };
        let base = 1.0 + 0.3 * i as f32;
        let e = 0.02 + 0.025 * i as f32;
        let gt: Vec<f32> = (0..W * H)
            .map(|k| base * (1.0 + (k / W) as f32 / H as f32))
            .collect();
        let a: Vec<f32> = gt
            .iter()
            .enumerate()
            .map(|(k, g)| g * (1.0 + e + 0.03 * ((k % W) as f32 * 0.4).sin()))
            .collect();
        let b: Vec<f32> = a.iter().map(|v| v * 0.9).collect();
        let name = format!("{scene}/{i:05}");
        write_depth(
            &root.join(format!("gt/{name}.png")),
            &DepthMap::new(W, H, gt).unwrap(),
            MM,
        )
        .unwrap();
        for (set, v) in [("a", a), ("b", b)] {
            write_depth(
                &root.join(format!("{set}/{name}.npy")),
                &DepthMap::new(W, H, v).unwrap(),
                MM,
            )
            .unwrap();
        }
        let img = image::RgbImage::from_fn(W as u32, H as u32, |x, y| {
            image::Rgb([(x * 4) as u8, (y * 5) as u8, 90])
        });
        let path = root.join(format!("rgb/{name}.png"));
        std::fs::create_dir_all(path.parent().unwrap()).unwrap();
        img.save(&path).unwrap();
    }
}

/// The text of every `<svg ... class="CLASS"` element.
fn svgs<'a>(page: &'a str, class: &str) -> Vec<&'a str> {
    let open = format!("class=\"{class}\"");
    page.match_indices("<svg ")
        .map(|(i, _)| &page[i..i + page[i..].find("</svg>").unwrap()])
        .filter(|s| s[..s.find('>').unwrap()].contains(&open))
        .collect()
}

/// The numbers of the tick labels.
fn tick_values(svg: &str) -> Vec<f64> {
    svg.split("class=\"tick\"")
        .skip(1)
        .filter_map(|t| {
            let t = &t[t.find('>')? + 1..];
            t[..t.find('<')?].parse().ok()
        })
        .collect()
}

/// Every chart a reader reads numbers off has numbered ticks and labels.
fn assert_readable(page: &str) {
    for needle in ["src=\"http", "href=\"http", "<link", "<script", "url(http"] {
        assert!(!page.contains(needle), "self-contained: {needle}");
    }
    for class in ["scatter", "bands"] {
        for svg in svgs(page, class) {
            assert!(
                tick_values(svg).len() >= 3,
                "numbered ticks on every {class} chart: {svg}"
            );
            assert!(svg.contains("class=\"axis-label\""), "{svg}");
        }
    }
    // Settings in words.
    for needle in [
        "<h2>Settings</h2>",
        "Valid ground truth",
        "0.001 m &lt; gt &lt; 10 m",
        "Caps",
        "Scaling",
        "none: metric depth",
        "Resize rule",
        "Defaults from",
        "Crop",
        "Depth bands",
        "[2, 4) m",
    ] {
        assert!(page.contains(needle), "settings: {needle}");
    }
    // Nine per-band charts, with the image counts under the bands and the direction of the deltas.
    assert_eq!(svgs(page, "bands").len(), 9, "one band chart per metric");
    assert!(page.contains("n = "), "image counts under the bands");
    assert!(page.contains("δ&lt;1.25 (fraction of pixels; higher is better) per depth band"));
    assert!(page.contains("rmse (m; lower is better) per depth band"));
}

/// Where the screenshots (and the pages) are kept for a person to look at.
fn shots_dir() -> PathBuf {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("report-screenshots");
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn chromium() -> Option<&'static Path> {
    let found = ["/usr/bin/chromium", "/usr/bin/chromium-browser"]
        .iter()
        .map(Path::new)
        .find(|p| p.exists());
    if found.is_none() {
        eprintln!("SKIPPED the browser half of this test: Chromium is not installed (make deps installs it)");
    }
    found
}

/// True if the PNG has real content: not a single colour.
fn non_blank(png: &Path) -> bool {
    let img = image::open(png).unwrap().to_rgb8();
    let first = *img.get_pixel(0, 0);
    img.pixels().filter(|px| **px != first).count() > (img.width() * img.height() / 100) as usize
}

/// Renders `page` in headless Chromium into `NAME.png` (and keeps the page as
/// `NAME.html`) under the screenshot folder; asserts no console message and
/// a screenshot that is not blank.
fn render(page: &Path, name: &str) {
    let Some(chromium) = chromium() else { return };
    let dir = shots_dir();
    let (html, shot) = (dir.join(format!("{name}.html")), dir.join(format!("{name}.png")));
    std::fs::copy(page, &html).unwrap();
    let profile = tempfile::tempdir().unwrap();
    let o = std::process::Command::new(chromium)
        .args([
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--disable-quic",
            "--no-first-run",
            "--disable-background-networking",
            "--disable-component-update",
            "--disable-sync",
            "--enable-logging=stderr",
            "--v=0",
            "--hide-scrollbars",
            "--window-size=1400,7000",
        ])
        .arg(format!("--user-data-dir={}", profile.path().display()))
        .arg(format!("--screenshot={}", shot.display()))
        .arg(format!("file://{}", html.display()))
        .output()
        .expect("chromium runs");
    assert!(o.status.success(), "chromium failed: {}", stderr(&o));
    let console: Vec<String> = stderr(&o)
        .lines()
        .filter(|l| l.contains(":CONSOLE"))
        .map(str::to_string)
        .collect();
    assert!(console.is_empty(), "console messages: {console:?}");
    assert!(non_blank(&shot), "the screenshot is blank");
    println!("screenshot of the {name} report: {}", shot.display());
}

#[test]
fn the_eval_report_has_settings_axes_bands_and_the_depth_scatter() {
    let dir = tempfile::tempdir().unwrap();
    dataset(dir.path());
    let (gt, pred, rgb, html) = (
        dir.path().join("gt"),
        dir.path().join("a"),
        dir.path().join("rgb"),
        dir.path().join("eval.html"),
    );
    let mut args = vec![
        "eval",
        "--quiet",
        "--gt",
        p(&gt),
        "--pred",
        p(&pred),
        "--report",
        p(&html),
        "--rgb",
        p(&rgb),
        "--bootstrap",
        "200",
    ];
    args.extend(FLAGS);
    let o = run(&args);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let page = std::fs::read_to_string(&html).unwrap();
    assert_readable(&page);
    assert!(page.contains("bts: BTS"), "the protocol with its reference");
    // The scatter of abs_rel against the scene's depth: one circle per image,
    // x from the nearest scene's mean depth (1.5 m) to the farthest (6.45 m).
    let scatter = svgs(&page, "scatter");
    assert_eq!(scatter.len(), 1);
    assert_eq!(scatter[0].matches("<circle").count(), N);
    assert!(scatter[0].contains("mean valid ground-truth depth of the image (m)"));
    assert!(scatter[0].contains(">abs_rel (unitless)<"));
    let ticks = tick_values(scatter[0]);
    assert!(
        ticks.iter().any(|&t| t <= 1.5) && ticks.iter().any(|&t| t >= 6.45),
        "{ticks:?}"
    );
    assert!(
        !page.contains("class=\"diagonal\""),
        "no diagonal on one model's scatter"
    );
    // Histograms and bars: numbered, labelled axes.
    for h in svgs(&page, "histogram") {
        assert!(h.contains(">images<") && tick_values(h).len() >= 3, "{h}");
    }
    assert!(svgs(&page, "bars")[0].contains("mean abs_rel (unitless)"));
    assert!(page.contains("Per-scene mean abs_rel (unitless; lower is better)"));
    // The band bars carry the bootstrap whiskers.
    assert!(svgs(&page, "bands")[0].contains("class=\"whisker\""));
    // The 12 worst images as strips, each with its depth scale, and the error scale.
    assert_eq!(page.matches("data:image/png;base64,").count(), N);
    assert_eq!(svgs(&page, "scale").len(), N + 1);
    render(&html, "eval");
}

#[test]
fn the_compare_report_has_both_models_the_diagonal_and_difference_strips() {
    let dir = tempfile::tempdir().unwrap();
    dataset(dir.path());
    let html = dir.path().join("compare.html");
    let (gt, a, b, rgb) = (
        dir.path().join("gt"),
        dir.path().join("a"),
        dir.path().join("b"),
        dir.path().join("rgb"),
    );
    let mut args = vec![
        "compare",
        "--quiet",
        "--gt",
        p(&gt),
        "--pred",
        p(&a),
        "--pred",
        p(&b),
        "--name",
        "golden",
        "--name",
        "scaled",
        "--bootstrap",
        "200",
        "--top",
        "5",
        "--report",
        p(&html),
        "--rgb",
        p(&rgb),
    ];
    args.extend(FLAGS);
    let o = run(&args);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let page = std::fs::read_to_string(&html).unwrap();
    assert_readable(&page);
    // Both summaries side by side with the paired difference, interval and p.
    for needle in [
        "<th>golden</th><th>scaled</th><th>B − A</th><th>95% interval</th><th>p</th>",
        "<td>abs_rel</td><td class=\"l\">unitless</td><td class=\"l\">lower</td>",
        "<td>rmse</td><td class=\"l\">m</td>",
    ] {
        assert!(page.contains(needle), "{needle}");
    }
    // Per-band bars for both models, with a legend naming them.
    let bands = svgs(&page, "bands");
    assert!(bands[0].contains(">golden<") && bands[0].contains(">scaled<"));
    assert!(page.contains("Paired differences per band (B − A)") && page.contains("<td>[4, 10) m</td>"));
    // A against B: one circle per image, the diagonal, and the caption that reads it.
    let scatter = svgs(&page, "scatter");
    assert_eq!(scatter.len(), 1);
    assert_eq!(scatter[0].matches("<circle").count(), N);
    assert!(scatter[0].contains("class=\"diagonal\""));
    assert!(
        scatter[0].contains("abs_rel of A = golden (unitless)")
            && scatter[0].contains("abs_rel of B = scaled (unitless)")
    );
    assert!(page.contains("points under the diagonal are B's wins"));
    // The 5 images that differ most: RGB | GT | A | B | A-B strips, with both scales.
    assert_eq!(page.matches("data:image/png;base64,").count(), 5);
    let scales = svgs(&page, "scale");
    assert_eq!(scales.len(), 10);
    assert!(
        scales
            .iter()
            .filter(|s| s.contains("abs_rel of A minus B per pixel"))
            .count()
            == 5
    );
    let strip = page.split("data:image/png;base64,").nth(1).unwrap();
    let png = base64_png(&strip[..strip.find('"').unwrap()]);
    assert_eq!(
        (png.width(), png.height()),
        (5 * W as u32, H as u32),
        "five panels (small ones kept at full size)"
    );
    render(&html, "compare");
}

fn base64_png(b64: &str) -> image::RgbImage {
    use base64::Engine;
    let bytes = base64::engine::general_purpose::STANDARD.decode(b64).unwrap();
    image::load_from_memory(&bytes).unwrap().to_rgb8()
}

#[test]
fn compare_refuses_a_report_it_cannot_draw() {
    let dir = tempfile::tempdir().unwrap();
    let page = dir.path().join("r.html");
    let (gt, a, b) = (dir.path().join("gt"), dir.path().join("a"), dir.path().join("b"));
    for d in [&gt, &a, &b] {
        std::fs::create_dir_all(d).unwrap();
    }
    let base = [
        "compare",
        "--gt",
        p(&gt),
        "--pred",
        p(&a),
        "--pred",
        p(&b),
        "--report",
        p(&page),
    ];
    let o = run(&[&base[..], &["--dataset", "ibims"]].concat());
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("--report draws the papers' metrics per image"),
        "{}",
        stderr(&o)
    );
    let o = run(&[&base[..], &["--dataset", "kitti", "--protocol", "kitti-devkit"]].concat());
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("the kitti-devkit protocol reports the devkit's"),
        "{}",
        stderr(&o)
    );
    assert!(!page.exists());
}
