//! `p3d-tools compare`: two prediction sets scored under one protocol, and
//! whether their difference is more than noise: per metric the paired mean
//! difference, its bootstrap interval, a sign-flip permutation p-value, how
//! many images B wins, and the images where the two differ most.
use crate::cmd::eval::{pairing_of, parse_ci, ProtocolFlags};
use crate::cmd::Outcome;
use anyhow::{bail, Context, Result};
use clap::Args;
use p3d_tools::eval::html::{render_compare_html, CompareInput};
use p3d_tools::eval::metric_set::MetricSet;
use p3d_tools::eval::metrics::Metrics;
use p3d_tools::eval::pairs::Pair;
use p3d_tools::eval::paper_table::{self, Format, Row};
use p3d_tools::eval::report::write_json;
use p3d_tools::eval::stats::{paired_diff_ci, sign_flip_p, PermutationKind, DEFAULT_SEED};
use p3d_tools::eval::{score, ImageScore};
use p3d_tools::io::read_depth;
use rayon::prelude::*;
use serde_json::{json, Value};
use std::collections::{BTreeMap, BTreeSet, HashMap, HashSet};
use std::path::PathBuf;

mod ibims;

const AFTER_HELP: &str = "\
Examples:
  # Is model B better than model A on NYU under the P3Depth paper's protocol?
  p3d-tools compare --dataset nyu --gt nyu/test --pred out/a --pred out/b --name base --name ours
  # KITTI as BTS runs it, JSON for a script, the 5 images that differ most:
  p3d-tools compare --dataset kitti --protocol bts --gt kitti/gt --pred a --pred b --top 5 --json -
  # One HTML page: both summaries, per-band bars, A against B, the 10 largest gaps as strips:
  p3d-tools compare --dataset nyu --gt nyu/test --pred out/a --pred out/b --depth-bands 0,5,10 \
      --report compare.html --rgb nyu/test
  # The iBims-1 script's 14 figures (planes pooled, resampled with their image):
  p3d-tools compare --dataset ibims --gt ibims1_core_mat --pred out/a --pred out/b

For each metric: the means of A and B over the images both sets have, diff = mean(B) -
mean(A), its paired percentile bootstrap interval (images resampled together), a
two-sided paired sign-flip permutation p-value (exact over all 2^n sign patterns up to
20 images, else --permutations random ones: p = (1 + hits) / (1 + N)), and b_better:
the images where B is better (lower error; higher for d1-d3). Images missing from
either set are listed and left out of both.

Exit status: 0 compared; 1 compared, but some images failed or were missing (listed);
2 bad arguments or nothing in common.";

/// Compare two prediction sets on the same ground truth.
#[derive(Args, Debug)]
#[command(after_help = AFTER_HELP)]
pub struct CompareArgs {
    /// Ground truth: a depth file or a directory tree, e.g. --gt nyu/test.
    #[arg(long, value_name = "PATH")]
    gt: Option<PathBuf>,
    /// A prediction set, twice: A then B, e.g. --pred out/a --pred out/b.
    #[arg(long, value_name = "PATH", required = true, num_args = 1)]
    pred: Vec<PathBuf>,
    /// Names of A and B for the tables (default A, B), e.g. --name base --name ours.
    #[arg(long, value_name = "NAME", num_args = 1)]
    name: Vec<String>,
    /// A BTS split file or id,gt,pred CSV, resolved under --gt and each --pred, e.g.
    /// --pairs nyudepthv2_test_files_with_gt.txt.
    #[arg(long, value_name = "FILE")]
    pairs: Option<PathBuf>,
    #[command(flatten)]
    protocol: ProtocolFlags,
    /// Bootstrap resamples for the intervals, e.g. --bootstrap 2000.
    #[arg(long, default_value_t = 1000, value_name = "N", value_parser = clap::value_parser!(u64).range(1..))]
    bootstrap: u64,
    /// Central interval in percent, e.g. --ci 90.
    #[arg(long, default_value_t = 95.0, value_name = "PERCENT", value_parser = parse_ci)]
    ci: f64,
    /// Random sign patterns when the images are too many to enumerate, e.g. --permutations 100000.
    #[arg(long, default_value_t = 10000, value_name = "N", value_parser = clap::value_parser!(u64).range(1..))]
    permutations: u64,
    /// Seed of the bootstrap and permutation streams, e.g. --seed 7.
    #[arg(long, default_value_t = DEFAULT_SEED, value_name = "S")]
    seed: u64,
    /// How many of the images where abs_rel (kitti-devkit: scale_invariant_log)
    /// differs most to list, e.g. --top 20.
    #[arg(long, default_value_t = 10, value_name = "K")]
    top: usize,
    /// Write the JSON report to a file, or `-` for stdout (the table then goes to stderr).
    #[arg(long, value_name = "FILE|-")]
    json: Option<String>,
    /// Also print the two sets as papers print them, e.g. --format latex.
    #[arg(long, value_enum, value_name = "FORMAT")]
    format: Option<Format>,
    /// Decimals of --format, e.g. --decimals 4.
    #[arg(long, default_value_t = 3, value_name = "N", value_parser = clap::value_parser!(u8).range(0..=12))]
    decimals: u8,
    /// Worker threads (default: all cores).
    #[arg(short = 'j', long, value_name = "N")]
    jobs: Option<usize>,
    /// No progress bar or progress lines (and, with data on stdout, no table on stderr).
    #[arg(short, long)]
    quiet: bool,
    /// Write a self-contained HTML page: both summaries with the paired
    /// differences, per-band bars, abs_rel of A against B, and the images
    /// that differ most as GT | A | B | A-B strips, e.g. --report ab.html.
    #[arg(long, value_name = "FILE.html")]
    report: Option<PathBuf>,
    /// RGB images for the report's strips (found by id), e.g. --rgb nyu/test.
    #[arg(long, value_name = "DIR", requires = "report")]
    rgb: Option<PathBuf>,
}

/// Lower is better for the errors, higher for the delta accuracies.
fn lower_is_better(metric: &str) -> bool {
    !matches!(metric, "d1" | "d2" | "d3")
}

pub fn run(args: CompareArgs) -> Result<Outcome> {
    if args.pred.len() != 2 {
        bail!(
            "give exactly two prediction sets: --pred A --pred B (got {})",
            args.pred.len()
        );
    }
    let names: Vec<String> = match args.name.len() {
        0 => vec!["A".into(), "B".into()],
        2 => args.name.clone(),
        n => bail!("give no --name or two (one per --pred), got {n}"),
    };
    if args.protocol.is_ibims()? {
        if args.report.is_some() {
            bail!("--report draws the papers' metrics per image; the iBims-1 figures are pooled over planes: use --json");
        }
        return ibims::run(&args, &names);
    }
    let mut configs = args.protocol.configs(false, args.quiet)?;
    report_configs(&args, &mut configs)?;
    let json_file = args
        .json
        .as_deref()
        .filter(|j| *j != "-")
        .map(std::path::Path::new);
    let inputs: Vec<&std::path::Path> = args
        .pairs
        .iter()
        .chain(&args.gt)
        .chain(&args.pred)
        .map(|p| p.as_path())
        .collect();
    crate::cmd::eval::check_outputs(
        &json_file
            .map(|p| ("--json", p))
            .into_iter()
            .chain(args.report.as_deref().map(|p| ("--report", p)))
            .collect::<Vec<_>>(),
        &inputs,
    )?;
    let (gt_scale, pred_scale) = args.protocol.scales();
    p3d_tools::batch::set_threads(args.jobs);

    // Pair the ground truth with each set, then score the images both sets
    // have in one pass: each ground truth is decoded once for both.
    let mut pairings = Vec::new();
    for (name, pred) in names.iter().zip(&args.pred) {
        let pairing = pairing_of(args.pairs.as_deref(), args.gt.as_deref(), Some(pred))
            .with_context(|| format!("prediction set {name}"))?;
        for extra in &pairing.extra {
            eprintln!("warning: {}: {}", extra.path.display(), extra.reason);
        }
        pairings.push(pairing);
    }
    let in_b: HashMap<&str, &Pair> = pairings[1].pairs.iter().map(|p| (p.id.as_str(), p)).collect();
    let in_a: HashSet<&str> = pairings[0].pairs.iter().map(|p| p.id.as_str()).collect();
    let joint: Vec<(&Pair, &Pair)> = pairings[0]
        .pairs
        .iter()
        .filter_map(|a| in_b.get(a.id.as_str()).map(|b| (a, *b)))
        .collect();
    // Every ground truth one of the sets lacks a prediction for.
    let all_ids: BTreeSet<&str> = pairings
        .iter()
        .flat_map(|p| {
            p.pairs
                .iter()
                .map(|x| x.id.as_str())
                .chain(p.missing.iter().map(|m| m.id.as_str()))
        })
        .collect();
    let missing: Vec<Value> = all_ids
        .into_iter()
        .filter_map(|id| match (in_a.contains(id), in_b.contains_key(id)) {
            (true, true) => None,
            (true, false) => Some(json!({"id": id, "missing_in": names[1]})),
            (false, true) => Some(json!({"id": id, "missing_in": names[0]})),
            (false, false) => Some(json!({"id": id, "missing_in": "both"})),
        })
        .collect();

    let config = &configs[0];
    let bar = p3d_tools::progress::bar(joint.len(), "compare", args.quiet);
    let read = |path: &std::path::Path, scale| read_depth(path, scale).map_err(|e| e.to_string());
    // An error names the set whose file failed (None: the ground truth).
    type Scored = Result<(ImageScore, ImageScore), (Option<usize>, String)>;
    let outcomes: Vec<(&str, Scored)> = joint
        .par_iter()
        .map(|(pa, pb)| {
            let scored = (|| {
                let gt = read(&pa.gt, gt_scale).map_err(|e| (None, e))?;
                let mut both = Vec::with_capacity(2);
                for (set, pair) in [pa, pb].into_iter().enumerate() {
                    let pred = read(&pair.pred, pred_scale).map_err(|e| (Some(set), e))?;
                    both.push(score(&gt, &pred, config).map_err(|e| (Some(set), e))?);
                }
                let b = both.pop().expect("two scores");
                let a = both.pop().expect("two scores");
                Ok((a, b))
            })();
            bar.inc(1);
            (pa.id.as_str(), scored)
        })
        .collect();
    bar.finish_and_clear();
    let (mut a, mut b) = (BTreeMap::new(), BTreeMap::new());
    let mut failed: Vec<(String, String, String)> = Vec::new();
    for (id, outcome) in outcomes {
        match outcome {
            Ok((sa, sb)) => {
                a.insert(id.to_string(), sa);
                b.insert(id.to_string(), sb);
            }
            Err((set, reason)) => {
                let set = set.map_or("both".to_string(), |k| names[k].clone());
                failed.push((set, id.to_string(), reason))
            }
        }
    }
    let common: Vec<&String> = a.keys().collect();
    if common.is_empty() {
        bail!("the two prediction sets have no scored image in common; nothing to compare");
    }

    let set = configs[0].protocol.metric_set;
    let value = |s: &ImageScore, k: usize| s.metrics.values()[k];
    let pairs: Vec<(&Metrics, &Metrics)> = common
        .iter()
        .map(|id| (&a[*id].metrics, &b[*id].metrics))
        .collect();
    let metrics = paired(set, &pairs, &args);
    // `--depth-bands`: the same per band, over the images both sets have
    // pixels of the band in (the same pixels: the band is the ground truth's).
    let bands: Vec<Value> = configs[0]
        .bands
        .iter()
        .enumerate()
        .map(|(k, &range)| {
            let pairs: Vec<(&Metrics, &Metrics)> = common
                .iter()
                .filter_map(|id| Some((band_metrics(&a[*id], k)?, band_metrics(&b[*id], k)?)))
                .collect();
            let metrics = if pairs.is_empty() {
                Value::Null
            } else {
                Value::Object(paired(set, &pairs, &args))
            };
            json!({"range": [range.0, range.1], "images": pairs.len(), "metrics": metrics})
        })
        .collect();
    // The images ranked by the gap in the set's primary metric (abs_rel; the
    // devkit's scale_invariant_log, the server's ranking).
    let primary = set.primary();
    let primary_name = set.names()[primary];
    let mut by_gap: Vec<(&String, f64, f64)> = common
        .iter()
        .map(|id| (*id, value(&a[*id], primary), value(&b[*id], primary)))
        .collect();
    by_gap.sort_by(|x, y| (y.2 - y.1).abs().total_cmp(&(x.2 - x.1).abs()).then(x.0.cmp(y.0)));
    let largest: Vec<Value> = by_gap
        .iter()
        .take(args.top)
        .map(|(id, x, y)| json!({"id": id, format!("{primary_name}_a"): x, format!("{primary_name}_b"): y}))
        .collect();
    let config = &configs[0];
    let doc = json!({
        "protocol": config.protocol.name,
        "dataset": config.dataset.name(),
        "names": names,
        "images": common.len(),
        "bootstrap": {"n": args.bootstrap, "ci": args.ci, "seed": args.seed},
        "metrics": metrics,
        "bands": bands,
        "largest_differences": largest,
        "missing": missing,
        "failed": failed.iter().map(|(set, id, reason)| json!({"set": set, "id": id, "reason": reason})).collect::<Vec<_>>(),
    });

    let table = human_table(&doc, &names, args.ci, &set.names(), primary_name);
    let metric_set = set;
    let to_stdout = args.json.as_deref() == Some("-");
    let paper = args.format.map(|f| {
        let rows: Vec<Row> = [&a, &b]
            .iter()
            .zip(&names)
            .filter_map(|(set, name)| {
                metric_set
                    .mean(common.iter().map(|id| &set[*id].metrics))
                    .map(|m| Row {
                        label: name.clone(),
                        set: metric_set,
                        metrics: m,
                        ci: None,
                    })
            })
            .collect();
        paper_table::render(&rows, f, args.decimals as usize)
    });
    if to_stdout {
        eprint!("{table}{}", paper.as_deref().unwrap_or(""));
    } else {
        print!("{table}{}", paper.as_deref().unwrap_or(""));
    }
    if let Some(target) = &args.json {
        write_json(target, &doc).context("writing --json")?;
    }
    if let Some(path) = &args.report {
        let input = CompareInput {
            config,
            names: &names,
            doc: &doc,
            a: &a,
            b: &b,
            pairs: [&pairings[0].pairs, &pairings[1].pairs],
            rgb_dir: args.rgb.as_deref(),
            gt_scale,
            pred_scale,
        };
        let page = render_compare_html(&input)?;
        p3d_tools::io::write_atomically(path, |f| std::io::Write::write_all(f, page.as_bytes()))
            .with_context(|| format!("writing --report {}", path.display()))?;
    }
    for (set, id, reason) in &failed {
        eprintln!("failed [{set}]: {id}: {reason}");
    }
    for m in &missing {
        eprintln!(
            "missing: {} has no score in {}",
            m["id"].as_str().unwrap_or(""),
            m["missing_in"].as_str().unwrap_or("")
        );
    }
    Ok(if failed.is_empty() && missing.is_empty() {
        Outcome::Success
    } else {
        Outcome::SomeFailed
    })
}

/// `--report` draws the papers' metrics per image (not the devkit's) and
/// plots them against each scene's mean ground-truth depth.
fn report_configs(args: &CompareArgs, configs: &mut [p3d_tools::eval::protocol::EvalConfig]) -> Result<()> {
    if args.report.is_none() {
        return Ok(());
    }
    if configs
        .iter()
        .any(|c| c.protocol.metric_set == MetricSet::KittiDevkit)
    {
        bail!("--report draws the papers' metrics (abs_rel, d1); the kitti-devkit protocol reports the devkit's: use --json");
    }
    for c in configs.iter_mut() {
        c.scene_depth = true;
    }
    Ok(())
}

fn band_metrics(s: &ImageScore, k: usize) -> Option<&Metrics> {
    s.bands.get(k).and_then(Option::as_ref).map(|x| &x.metrics)
}

/// Per metric: both sets' figures as the protocol aggregates them, the mean
/// paired difference B - A, its bootstrap interval, the sign-flip p-value and
/// the images where B is better, over `pairs` (A's metrics, B's) of one image each.
fn paired(
    set: MetricSet,
    pairs: &[(&Metrics, &Metrics)],
    args: &CompareArgs,
) -> serde_json::Map<String, Value> {
    let fig_a = set.mean(pairs.iter().map(|p| p.0));
    let fig_b = set.mean(pairs.iter().map(|p| p.1));
    let mut metrics = serde_json::Map::new();
    for (k, m) in set.names().iter().enumerate() {
        let d: Vec<f64> = pairs.iter().map(|(x, y)| y.values()[k] - x.values()[k]).collect();
        let mean = d.iter().sum::<f64>() / d.len() as f64;
        let (lo, hi) = paired_diff_ci(&d, args.bootstrap as usize, args.ci, args.seed);
        let (p, kind) = sign_flip_p(&d, args.permutations as usize, args.seed);
        let b_better = d
            .iter()
            .filter(|&&x| if lower_is_better(m) { x < 0.0 } else { x > 0.0 })
            .count();
        metrics.insert(
            m.to_string(),
            json!({"a": fig_a.map(|f| f.values()[k]), "b": fig_b.map(|f| f.values()[k]), "diff": mean, "ci": [lo, hi], "p": p,
                   "permutation": kind, "b_better": b_better}),
        );
    }
    metrics
}

fn human_table(doc: &Value, names: &[String], ci: f64, metric_names: &[&str], primary: &str) -> String {
    let mut out = format!(
        "{} vs {} under {} on {}: {} image(s) in common\n",
        names[0],
        names[1],
        doc["protocol"].as_str().unwrap_or(""),
        doc["dataset"].as_str().unwrap_or(""),
        doc["images"]
    );
    let header = [
        "metric".to_string(),
        names[0].clone(),
        names[1].clone(),
        "B - A".into(),
        format!("{ci}% CI"),
        "p".into(),
        "B better".into(),
    ];
    out += &paired_rows(
        &doc["metrics"],
        &header,
        metric_names,
        doc["images"].as_u64().unwrap_or(0),
    );
    if let Some(bands) = doc["bands"].as_array() {
        for band in bands {
            let n = band["images"].as_u64().unwrap_or(0);
            out += &format!(
                "gt in [{}, {}) m, {n} image(s) with pixels in the band in both sets:\n",
                band["range"][0], band["range"][1]
            );
            if n > 0 {
                out += &paired_rows(&band["metrics"], &header, metric_names, n);
            }
        }
    }
    if let Some(list) = doc["largest_differences"].as_array() {
        if !list.is_empty() {
            out += &format!("largest {primary} differences (id: A -> B):");
            for x in list {
                out += &format!(
                    " {}: {:.4} -> {:.4};",
                    x["id"].as_str().unwrap_or(""),
                    x[format!("{primary}_a")].as_f64().unwrap_or(0.0),
                    x[format!("{primary}_b")].as_f64().unwrap_or(0.0)
                );
            }
            out.pop();
            out.push('\n');
        }
    }
    out
}

/// The aligned rows of one paired block (the whole images, or one band).
fn paired_rows(metrics: &Value, header: &[String], metric_names: &[&str], images: u64) -> String {
    let mut out = String::new();
    let mut rows = vec![header.to_vec()];
    for m in metric_names {
        let v = &metrics[*m];
        let f = |x: &Value| format!("{:.4}", x.as_f64().unwrap_or(f64::NAN));
        rows.push(vec![
            m.to_string(),
            f(&v["a"]),
            f(&v["b"]),
            format!("{:+.4}", v["diff"].as_f64().unwrap_or(f64::NAN)),
            format!(
                "[{:+.4}, {:+.4}]",
                v["ci"][0].as_f64().unwrap_or(f64::NAN),
                v["ci"][1].as_f64().unwrap_or(f64::NAN)
            ),
            format!(
                "{:.4}{}",
                v["p"].as_f64().unwrap_or(f64::NAN),
                if v["permutation"] == json!(PermutationKind::Exact) {
                    " (exact)"
                } else {
                    ""
                }
            ),
            format!("{}/{images}", v["b_better"]),
        ]);
    }
    out += &p3d_tools::eval::report::align(&rows, 1);
    out
}
