//! Deciding between models: bootstrap intervals, `compare`, paper tables and
//! the HTML report, on hand-computable synthetic sets and the golden values.
mod common;
use common::*;
use p3d_tools::io::{write_depth, DepthScale};
use p3d_tools::DepthMap;
use std::path::Path;

const MM: DepthScale = DepthScale {
    png: 1000.0,
    float: 1.0,
};
const W: usize = 64;
const H: usize = 48;

fn p(path: &Path) -> &str {
    path.to_str().unwrap()
}

/// gt/SCENE/IMG.png at a constant 2 m, and for each prediction set a float
/// prediction `2 (1 + e)` per image, so that bts's abs_rel of image i is e(i).
fn dataset(root: &Path, sets: &[(&str, Vec<f32>)]) {
    let n = sets[0].1.len();
    for i in 0..n {
        let scene = if i % 2 == 0 { "kitchen" } else { "office" };
        let gt = DepthMap::new(W, H, vec![2.0; W * H]).unwrap();
        write_depth(&root.join(format!("gt/{scene}/{i:05}.png")), &gt, MM).unwrap();
        for (name, e) in sets {
            let pred = DepthMap::new(W, H, vec![2.0 * (1.0 + e[i]); W * H]).unwrap();
            write_depth(&root.join(format!("{name}/{scene}/{i:05}.npy")), &pred, MM).unwrap();
        }
    }
}

/// The generic dataset with the crop and caps given: bts arithmetic, no crop.
const FLAGS: [&str; 10] = [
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
];

fn eval(root: &Path, set: &str, extra: &[&str]) -> serde_json::Value {
    let (gt, pred) = (root.join("gt"), root.join(set));
    let mut args = vec![
        "eval",
        "--quiet",
        "--json",
        "-",
        "--gt",
        p(&gt),
        "--pred",
        p(&pred),
    ];
    args.extend(FLAGS);
    args.extend(extra);
    run_json(&args, 0)
}

/// `COMMAND --gt root/gt --pred root/a --pred root/b` with the generic flags.
fn two_sets(command: &str, root: &Path) -> Vec<String> {
    let mut args: Vec<String> = vec![command.into(), "--quiet".into(), "--gt".into()];
    args.push(p(&root.join("gt")).into());
    for set in ["a", "b"] {
        args.extend(["--pred".into(), p(&root.join(set)).into()]);
    }
    args.extend(FLAGS.iter().map(|f| f.to_string()));
    args
}

fn compare(root: &Path, extra: &[&str], code: i32) -> serde_json::Value {
    let mut args = two_sets("compare", root);
    args.extend(["--json", "-"].iter().chain(extra).map(|a| a.to_string()));
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    run_json(&args, code)
}

fn errors(n: usize) -> Vec<f32> {
    (0..n).map(|i| 0.02 + 0.01 * ((i * 7) % 11) as f32).collect()
}

#[test]
fn bootstrap_intervals_are_reported_and_do_not_depend_on_threads() {
    let dir = tempfile::tempdir().unwrap();
    dataset(dir.path(), &[("a", errors(40))]);
    let one = eval(dir.path(), "a", &["--bootstrap", "500", "-j", "1"]);
    let two = eval(dir.path(), "a", &["--bootstrap", "500", "-j", "2"]);
    assert_eq!(one["metrics_ci"], two["metrics_ci"]);
    assert_eq!(
        one["bootstrap"],
        serde_json::json!({"n": 500, "ci": 95.0, "seed": p3d_tools::eval::stats::DEFAULT_SEED})
    );
    let mean = one["metrics"]["abs_rel"].as_f64().unwrap();
    let ci = &one["metrics_ci"]["abs_rel"];
    let (lo, hi) = (ci[0].as_f64().unwrap(), ci[1].as_f64().unwrap());
    assert!(lo < mean && mean < hi && hi - lo < 0.05, "{lo} {mean} {hi}");
    // Another seed moves the interval a little, not the mean.
    let other = eval(dir.path(), "a", &["--bootstrap", "500", "--seed", "9"]);
    assert_ne!(other["metrics_ci"], one["metrics_ci"]);
    assert_eq!(other["metrics"], one["metrics"]);
    // The table shows `value [lo, hi]`.
    let (gt, pred) = (dir.path().join("gt"), dir.path().join("a"));
    let mut args = vec![
        "eval",
        "--quiet",
        "--gt",
        p(&gt),
        "--pred",
        p(&pred),
        "--bootstrap",
        "100",
    ];
    args.extend(FLAGS);
    let out = stdout(&run(&args));
    assert!(out.contains(&format!("{mean:.4} [")), "{out}");
    // A bad --ci is a usage error.
    args.extend(["--ci", "100"]);
    assert_eq!(run(&args).status.code(), Some(2));
}

/// The interval against an independent implementation (written here from the
/// documented rule: PCG-64 MCG stream, index = high half of next_u64 * n, numpy
/// linear percentile) on the golden per-image abs_rel values of all 18 keys.
#[test]
fn bootstrap_matches_an_independent_implementation_on_golden_values() {
    use rand_core::{Rng, SeedableRng};
    let text = std::fs::read_to_string(fixtures().join("eval/expected.json")).unwrap();
    let golden: serde_json::Map<String, serde_json::Value> = serde_json::from_str(&text).unwrap();
    let values: Vec<f64> = golden
        .values()
        .flat_map(|v| {
            v["per_image"]
                .as_object()
                .unwrap()
                .values()
                .map(|m| m["abs_rel"].as_f64().unwrap())
        })
        .collect();
    assert_eq!(values.len(), 18);
    let (replicates, seed) = (2000, 11);
    let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(seed);
    let mut means: Vec<f64> = (0..replicates)
        .map(|_| {
            let n = values.len();
            (0..n)
                .map(|_| values[((rng.next_u64() as u128 * n as u128) >> 64) as usize])
                .sum::<f64>()
                / n as f64
        })
        .collect();
    means.sort_by(|a, b| a.partial_cmp(b).unwrap());
    let pct = |q: f64| {
        let pos = q / 100.0 * (means.len() - 1) as f64;
        let (i, f) = (pos.floor() as usize, pos - pos.floor());
        means[i] * (1.0 - f) + means[(i + 1).min(means.len() - 1)] * f
    };
    let rows: Vec<[f64; 1]> = values.iter().map(|&v| [v]).collect();
    let (lo, hi) = p3d_tools::eval::stats::bootstrap_mean_ci(&rows, replicates, 95.0, seed)[0];
    assert!(
        (lo - pct(2.5)).abs() < 1e-12 && (hi - pct(97.5)).abs() < 1e-12,
        "{lo} {hi} vs {} {}",
        pct(2.5),
        pct(97.5)
    );
}

#[test]
fn identical_sets_differ_by_zero_with_p_one() {
    let dir = tempfile::tempdir().unwrap();
    let e = errors(30);
    dataset(dir.path(), &[("a", e.clone()), ("b", e)]);
    let j = compare(dir.path(), &["--name", "base", "--name", "same"], 0);
    assert_eq!(j["names"], serde_json::json!(["base", "same"]));
    assert_eq!(j["images"], 30);
    for m in ["abs_rel", "rmse", "d1"] {
        assert_eq!(j["metrics"][m]["diff"], 0.0, "{m}");
        assert_eq!(j["metrics"][m]["p"], 1.0, "{m}");
        assert_eq!(j["metrics"][m]["b_better"], 0, "{m}");
    }
}

#[test]
fn a_constant_shift_collapses_the_interval() {
    let dir = tempfile::tempdir().unwrap();
    let e = errors(30);
    let shifted: Vec<f32> = e.iter().map(|v| v + 0.05).collect();
    dataset(dir.path(), &[("a", e), ("b", shifted)]);
    let j = compare(dir.path(), &[], 0);
    let m = &j["metrics"]["abs_rel"];
    let diff = m["diff"].as_f64().unwrap();
    assert!((diff - 0.05).abs() < 1e-6, "{diff}");
    let (lo, hi) = (m["ci"][0].as_f64().unwrap(), m["ci"][1].as_f64().unwrap());
    assert!(hi - lo < 1e-6 && (lo - 0.05).abs() < 1e-6, "{lo} {hi}");
    // B is worse on every image; 30 images: random flips, p = 1 / (1 + N).
    assert_eq!(m["b_better"], 0);
    assert_eq!(m["permutation"], "random");
    assert!((m["p"].as_f64().unwrap() - 1.0 / 10001.0).abs() < 1e-12);
    assert_eq!(j["largest_differences"].as_array().unwrap().len(), 10);
}

#[test]
fn three_images_give_the_enumerated_permutation_p() {
    // abs_rel differences d = [0.01, 0.02, 0.03]: of the 8 sign patterns, |sum d|
    // is 0.06 for two (all plus, all minus) and smaller for the rest: p = 2/8.
    let dir = tempfile::tempdir().unwrap();
    dataset(
        dir.path(),
        &[("a", vec![0.1, 0.1, 0.1]), ("b", vec![0.11, 0.12, 0.13])],
    );
    let j = compare(dir.path(), &["--top", "2"], 0);
    let m = &j["metrics"]["abs_rel"];
    assert_eq!(m["permutation"], "exact");
    assert_eq!(m["p"], 0.25);
    assert_eq!(m["b_better"], 0);
    let top = j["largest_differences"].as_array().unwrap();
    assert_eq!(top.len(), 2);
    assert_eq!(top[0]["id"], "kitchen/00002");
}

#[test]
fn images_missing_from_one_set_are_listed_and_left_out() {
    let dir = tempfile::tempdir().unwrap();
    let e = errors(6);
    dataset(dir.path(), &[("a", e.clone()), ("b", e)]);
    std::fs::remove_file(dir.path().join("b/office/00003.npy")).unwrap();
    let j = compare(dir.path(), &[], 1);
    assert_eq!(j["images"], 5);
    let missing = j["missing"].as_array().unwrap();
    assert_eq!(missing.len(), 1);
    assert_eq!(missing[0]["id"], "office/00003");
    assert_eq!(missing[0]["missing_in"], "B");
    // A broken ground truth fails the image for both sets (it is decoded once).
    std::fs::write(dir.path().join("gt/kitchen/00000.png"), b"broken").unwrap();
    let j = compare(dir.path(), &[], 1);
    assert_eq!(j["images"], 4);
    let failed = j["failed"].as_array().unwrap();
    assert_eq!(failed.len(), 1, "{failed:?}");
    assert_eq!(
        (failed[0]["set"].as_str(), failed[0]["id"].as_str()),
        (Some("both"), Some("kitchen/00000"))
    );
    // One --pred is a usage error.
    let (gt, a) = (dir.path().join("gt"), dir.path().join("a"));
    let mut args = vec!["compare", "--gt", p(&gt), "--pred", p(&a)];
    args.extend(FLAGS);
    assert_eq!(run(&args).status.code(), Some(2));
}

#[test]
fn formats_print_the_paper_columns() {
    let dir = tempfile::tempdir().unwrap();
    dataset(dir.path(), &[("a", errors(4))]);
    let (gt, pred) = (dir.path().join("gt"), dir.path().join("a"));
    let base = ["eval", "--quiet", "--gt", p(&gt), "--pred", p(&pred)];
    let with = |extra: &[&str]| {
        let mut args = base.to_vec();
        args.extend(FLAGS);
        args.extend(extra);
        let o = run(&args);
        assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
        stdout(&o)
    };
    let csv = with(&["--format", "csv"]);
    assert!(
        csv.contains("name,abs_rel,sq_rel,rmse,rmse_log,log10,d1,d2,d3\nbts,"),
        "{csv}"
    );
    let tex = with(&["--format", "latex", "--decimals", "4"]);
    assert!(
        tex.contains("\\toprule") && tex.contains("$\\delta<1.25^3$ $\\uparrow$"),
        "{tex}"
    );
    let md = with(&["--format", "markdown", "--bootstrap", "50"]);
    assert!(md.contains("A.Rel ↓ |") && md.contains("] |"), "{md}");
    // Nothing but the table on stdout: CSV pipes straight into other tools.
    assert!(csv.starts_with("name,"), "{csv}");
}

#[test]
fn several_prediction_sets_give_one_row_each() {
    let dir = tempfile::tempdir().unwrap();
    let e = errors(6);
    let doubled: Vec<f32> = e.iter().map(|x| 2.0 * x).collect();
    dataset(dir.path(), &[("a", e), ("b", doubled)]);
    let two = |extra: &[&str], code: i32| -> std::process::Output {
        let mut args = two_sets("eval", dir.path());
        args.extend(extra.iter().map(|a| a.to_string()));
        let args: Vec<&str> = args.iter().map(String::as_str).collect();
        let o = run(&args);
        assert_eq!(o.status.code(), Some(code), "{}", stderr(&o));
        o
    };
    // Each set's figures are exactly what a run on that set alone gives.
    let o = two(&["--name", "A", "--name", "B", "--json", "-"], 0);
    let j: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let sets = j["sets"].as_array().unwrap();
    assert_eq!(sets.len(), 2);
    for (set, dir_name, name) in [(&sets[0], "a", "A"), (&sets[1], "b", "B")] {
        let alone = eval(dir.path(), dir_name, &[]);
        assert_eq!(set["name"], name);
        assert_eq!(set["images"], 6);
        assert_eq!(set["metrics"], alone["metrics"], "set {name}");
    }
    let (ra, rb) = (
        sets[0]["metrics"]["abs_rel"].as_f64().unwrap(),
        sets[1]["metrics"]["abs_rel"].as_f64().unwrap(),
    );
    assert!((rb / ra - 2.0).abs() < 1e-5, "{ra} {rb}");
    // Paper tables: one row per set, named by the path's last component.
    let csv = stdout(&two(&["--format", "csv"], 0));
    let rows: Vec<&str> = csv.lines().collect();
    assert_eq!(rows.len(), 3, "{csv}");
    assert!(rows[1].starts_with("a,") && rows[2].starts_with("b,"), "{csv}");
    let tex = stdout(&two(
        &["--format", "latex", "--name", "Ours", "--name", "Theirs"],
        0,
    ));
    let ours = tex.lines().find(|l| l.starts_with("Ours")).unwrap();
    assert!(ours.contains("\\textbf"), "the better set is bold: {tex}");
    // Several protocols too: rows named "set / protocol" (the least-squares
    // presets cannot fit these constant predictions: those images fail, exit 1,
    // and their rows are left out).
    let all = stdout(&two(&["--protocol", "all", "--format", "csv"], 1));
    let labels: Vec<&str> = all
        .lines()
        .skip(1)
        .map(|l| l.split(',').next().unwrap())
        .collect();
    assert!(
        labels.contains(&"a / bts") && labels.contains(&"b / p3depth"),
        "{all}"
    );
    let of = |set: &str| labels.iter().filter(|l| l.starts_with(set)).count();
    assert!(of("a / ") >= 4 && of("a / ") == of("b / "), "{all}");
    // The per-scene summary carries the set.
    let summary = dir.path().join("scenes.csv");
    two(&["--summary", p(&summary)], 0);
    let text = std::fs::read_to_string(&summary).unwrap();
    assert!(text.starts_with("set,protocol,scene,images"), "{text}");
    assert_eq!(
        text.lines().filter(|l| l.starts_with("b,bts,")).count(),
        2,
        "{text}"
    );
    // Per-image rows carry the set.
    let per = stdout(&two(&["--per-image", "-"], 0));
    assert!(per.starts_with("set,id,protocol,valid_pixels,abs_rel"), "{per}");
    assert_eq!(per.lines().filter(|l| l.starts_with("a,")).count(), 6);
    assert_eq!(per.lines().filter(|l| l.starts_with("b,")).count(), 6);
    // A prediction missing from one set fails there only; a broken ground
    // truth fails the image in both sets.
    std::fs::remove_file(dir.path().join("b/office/00003.npy")).unwrap();
    std::fs::write(dir.path().join("gt/kitchen/00000.png"), b"broken").unwrap();
    let o = two(&["--json", "-"], 1);
    let j: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let sets = j["sets"].as_array().unwrap();
    assert_eq!(
        (sets[0]["images"].as_u64(), sets[1]["images"].as_u64()),
        (Some(5), Some(4))
    );
    let failed_ids = |k: usize| -> Vec<String> {
        let mut v: Vec<String> = sets[k]["failed"]
            .as_array()
            .unwrap()
            .iter()
            .map(|f| f["id"].as_str().unwrap().to_string())
            .collect();
        v.sort();
        v
    };
    assert_eq!(failed_ids(0), ["kitchen/00000"]);
    assert_eq!(failed_ids(1), ["kitchen/00000", "office/00003"]);
    // Usage errors: a --name count that does not match, a report of two sets.
    two(&["--name", "A"], 2);
    let page = dir.path().join("r.html");
    let o = two(&["--report", p(&page)], 2);
    assert!(
        stderr(&o).contains("--report shows one prediction set"),
        "{}",
        stderr(&o)
    );
    assert!(!page.exists());
}

/// True if the PNG has real content: not a single colour.
fn non_blank(png: &Path) -> bool {
    let img = image::open(png).unwrap().to_rgb8();
    let first = *img.get_pixel(0, 0);
    img.pixels().filter(|px| **px != first).count() > (img.width() * img.height() / 100) as usize
}

/// Renders `page` in headless Chromium: the screenshot and the console lines.
fn render_in_chromium(chromium: &Path, page: &Path, shot: &Path) -> Vec<String> {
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
            "--window-size=1280,2000",
        ])
        .arg(format!("--user-data-dir={}", profile.path().display()))
        .arg(format!("--screenshot={}", shot.display()))
        .arg(format!("file://{}", page.display()))
        .output()
        .expect("chromium runs");
    assert!(o.status.success(), "chromium failed: {}", stderr(&o));
    stderr(&o)
        .lines()
        .filter(|l| l.contains(":CONSOLE"))
        .map(str::to_string)
        .collect()
}

#[test]
fn the_html_report_is_self_contained_and_renders() {
    let dir = tempfile::tempdir().unwrap();
    dataset(dir.path(), &[("a", errors(14))]);
    // RGB for the strips, named like the depth files.
    for i in 0..14 {
        let scene = if i % 2 == 0 { "kitchen" } else { "office" };
        let img = image::RgbImage::from_fn(W as u32, H as u32, |x, y| {
            image::Rgb([(x * 4) as u8, (y * 5) as u8, 90])
        });
        let path = dir.path().join(format!("rgb/{scene}/{i:05}.png"));
        std::fs::create_dir_all(path.parent().unwrap()).unwrap();
        img.save(&path).unwrap();
    }
    let (gt, pred, rgb, html) = (
        dir.path().join("gt"),
        dir.path().join("a"),
        dir.path().join("rgb"),
        dir.path().join("report.html"),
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
    assert_eq!(
        page.matches("data:image/png;base64,").count(),
        12,
        "the 12 worst images as strips"
    );
    assert!(
        page.contains("kitchen") && page.contains("office"),
        "per-scene bars"
    );
    assert_eq!(page.matches("aria-label=\"histogram of").count(), 2);
    // Self-contained: nothing is fetched from anywhere.
    for needle in ["src=\"http", "href=\"http", "<link", "<script src", "url(http"] {
        assert!(!page.contains(needle), "{needle}");
    }

    let Some(chromium) = ["/usr/bin/chromium", "/usr/bin/chromium-browser"]
        .iter()
        .map(Path::new)
        .find(|p| p.exists())
    else {
        eprintln!("SKIPPED the browser half of this test: Chromium is not installed (make deps installs it)");
        return;
    };
    let shot = dir.path().join("shot.png");
    let console = render_in_chromium(chromium, &html, &shot);
    assert!(console.is_empty(), "console messages: {console:?}");
    assert!(non_blank(&shot), "the screenshot is blank");
    // The check itself can fail: a page with a script error is caught.
    let bad = dir.path().join("bad.html");
    std::fs::write(
        &bad,
        "<html><body><p>x</p><script>undefinedFunction();</script></body></html>",
    )
    .unwrap();
    assert!(!render_in_chromium(chromium, &bad, &dir.path().join("bad.png")).is_empty());
}
