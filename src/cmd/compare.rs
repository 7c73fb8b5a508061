//! `p3d-tools compare`: two prediction sets scored under one protocol, and
//! whether their difference is more than noise: per metric the paired mean
//! difference, its bootstrap interval, a sign-flip permutation p-value, how
//! many images B wins, and the images where the two differ most.
use crate::cmd::eval::{pairing_of, parse_ci, ProtocolFlags};
use crate::cmd::Outcome;
use anyhow::{bail, Context, Result};
use clap::Args;
use p3d_tools::eval::compare::{self, CompareSettings};
use p3d_tools::eval::html::{render_compare_html, CompareInput};
use p3d_tools::eval::metric_set::MetricSet;
use p3d_tools::eval::paper_table::{self, Format, Row};
use p3d_tools::eval::report::write_json;
use p3d_tools::eval::stats::{PermutationKind, DEFAULT_SEED};
use serde_json::{json, Value};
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

pub fn run(args: CompareArgs) -> Result<Outcome> {
    if args.pred.len() != 2 {
        bail!(
            "give exactly two prediction sets: --pred A --pred B (got {})",
            args.pred.len()
        );
    }
    let names: [String; 2] = match args.name.len() {
        0 => ["A".into(), "B".into()],
        2 => [args.name[0].clone(), args.name[1].clone()],
        n => bail!("give no --name or two (one per --pred), got {n}"),
    };
    if args.protocol.is_ibims()? {
        if args.report.is_some() {
            bail!("--report draws the papers' metrics per image; the iBims-1 figures are pooled over planes: use --json");
        }
        return ibims::run(&args, &names);
    }
    let mut configs = args.protocol.resolve(false, args.quiet)?.configs;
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
    let (gt_scale, pred_scale) = args.protocol.scales()?;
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
    let config = &configs[0];
    let sets = compare::score_two_sets(
        [&pairings[0], &pairings[1]],
        &names,
        config,
        (gt_scale, pred_scale),
        args.quiet,
    );
    let settings = CompareSettings {
        bootstrap: args.bootstrap as usize,
        ci: args.ci,
        permutations: args.permutations as usize,
        seed: args.seed,
        top: args.top,
    };
    let doc = compare::document(config, &names, &sets, &settings)?;
    let (a, b, failed, missing) = (&sets.a, &sets.b, &sets.failed, &sets.missing);
    let common: Vec<&String> = a.keys().collect();
    let set = config.protocol.metric_set;
    let primary_name = set.names()[set.primary()];
    let table = human_table(&doc, &names, args.ci, &set.names(), primary_name);
    let metric_set = set;
    let to_stdout = args.json.as_deref() == Some("-");
    let paper = args.format.map(|f| {
        let rows: Vec<Row> = [a, b]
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
            a,
            b,
            pairs: [&pairings[0].pairs, &pairings[1].pairs],
            rgb_dir: args.rgb.as_deref(),
            gt_scale,
            pred_scale,
        };
        let page = render_compare_html(&input)?;
        p3d_tools::io::write_atomically(path, |f| std::io::Write::write_all(f, page.as_bytes()))
            .with_context(|| format!("writing --report {}", path.display()))?;
    }
    for (set, id, reason) in failed {
        eprintln!("failed [{set}]: {id}: {reason}");
    }
    for m in missing {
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
