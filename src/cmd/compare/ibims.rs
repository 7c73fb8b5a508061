//! `compare --dataset ibims`: two prediction sets under the iBims-1 script's
//! figures. Each figure as the script aggregates it (per-image nanmean; the
//! plane errors pooled over planes), over the images both sets scored; the
//! interval resamples those images (planes follow their image); the sign-flip
//! p-value and "B better" use per-image differences (for the plane errors the
//! image's summed plane errors, over the planes both sets scored, to which the
//! pooled difference is proportional).
use super::CompareArgs;
use crate::cmd::Outcome;
use anyhow::{bail, Context, Result};
use p3d_tools::eval::ibims::dataset::{score_dataset, PredictionSet};
use p3d_tools::eval::ibims::{lower_is_better, IbimsResult, IbimsScore, IMAGE_NAMES, NAMES};
use p3d_tools::eval::report::write_json;
use p3d_tools::eval::stats::{bootstrap_ci, sign_flip_p, wins};
use serde_json::{json, Value};
use std::collections::HashSet;

pub fn run(args: &CompareArgs, names: &[String]) -> Result<Outcome> {
    let p = &args.protocol;
    if p.split.is_some()
        || p.crop.is_some()
        || p.min_depth.is_some()
        || p.max_depth.is_some()
        || p.scale.is_some()
        || args.pairs.is_some()
    {
        bail!("--split, --crop, --min-depth, --max-depth, --scale and --pairs have no meaning under the ibims protocol (the script scores every valid pixel, unscaled)");
    }
    let Some(gt) = args.gt.as_deref() else {
        bail!("give --gt: the iBims-1 folder (imagelist.txt and NAME.mat)");
    };
    let sets: Vec<PredictionSet> = names
        .iter()
        .zip(&args.pred)
        .map(|(n, dir)| PredictionSet {
            name: Some(n.clone()),
            dir: dir.clone(),
        })
        .collect();
    p3d_tools::batch::set_threads(args.jobs);
    let png_scale = p.pred_scale.or(p.gt_scale).unwrap_or(1000.0);
    let scores = score_dataset(gt, &sets, png_scale, args.quiet)?;
    for f in &scores.failed {
        eprintln!(
            "failed [{}]: {}: {}",
            f.set.as_deref().unwrap_or(""),
            f.id,
            f.reason
        );
    }
    // The images both sets scored, in list order, so a.images[i] and
    // b.images[i] are the same image.
    let failed = scores.failed;
    let mut results = scores.sets.into_iter().map(|s| s.result);
    let (ra, rb) = (results.next().expect("set A"), results.next().expect("set B"));
    let ids = |r: &IbimsResult| -> HashSet<String> { r.images.iter().map(|(id, _)| id.clone()).collect() };
    let common: HashSet<String> = ids(&ra).intersection(&ids(&rb)).cloned().collect();
    let keep = |r: IbimsResult| IbimsResult {
        images: r
            .images
            .into_iter()
            .filter(|(id, _)| common.contains(id))
            .collect(),
    };
    let (a, b) = (keep(ra), keep(rb));
    if a.images.is_empty() {
        bail!("the two prediction sets have no scored image in common; nothing to compare");
    }
    let pairs = || a.images.iter().zip(&b.images).map(|((id, x), (_, y))| (id, x, y));
    let (fig_a, fig_b) = (a.mean(), b.mean());
    let bounds: [(f64, f64); 14] = bootstrap_ci(
        a.images.len(),
        args.bootstrap as usize,
        args.ci,
        args.seed,
        |drawn| {
            let (x, y) = (a.mean_of(drawn), b.mean_of(drawn));
            std::array::from_fn(|k| y[k] - x[k])
        },
    );
    let mut metrics = serde_json::Map::new();
    for (k, m) in NAMES.iter().enumerate() {
        let d: Vec<f64> = pairs().filter_map(|(_, x, y)| per_image_diff(m, x, y)).collect();
        let (pv, kind) = if d.is_empty() {
            (f64::NAN, None)
        } else {
            let (pv, kind) = sign_flip_p(&d, args.permutations as usize, args.seed);
            (pv, Some(kind))
        };
        let b_better = wins(&d, lower_is_better(m));
        metrics.insert(
            m.to_string(),
            json!({"a": num(fig_a[k]), "b": num(fig_b[k]), "diff": num(fig_b[k] - fig_a[k]),
                   "ci": [num(bounds[k].0), num(bounds[k].1)], "p": num(pv), "permutation": kind,
                   "b_better": b_better, "images": d.len()}),
        );
    }
    let rel = |s: &IbimsScore| s.values[0] as f64;
    let mut by_gap: Vec<(&String, &IbimsScore, &IbimsScore)> = pairs().collect();
    by_gap.sort_by(|x, y| {
        (rel(y.2) - rel(y.1))
            .abs()
            .total_cmp(&(rel(x.2) - rel(x.1)).abs())
            .then(x.0.cmp(y.0))
    });
    let largest: Vec<Value> = by_gap
        .iter()
        .take(args.top)
        .map(|(id, x, y)| json!({"id": id, "rel_a": rel(x), "rel_b": rel(y)}))
        .collect();
    let doc = json!({
        "protocol": "ibims",
        "dataset": "ibims",
        "names": names,
        "images": a.images.len(),
        "planes": a.planes(),
        "bootstrap": {"n": args.bootstrap, "ci": args.ci, "seed": args.seed},
        "metrics": metrics,
        "largest_differences": largest,
        "failed": failed,
    });
    let table = super::human_table(&doc, names, args.ci, &NAMES, "rel");
    if args.json.as_deref() == Some("-") {
        eprint!("{table}");
    } else {
        print!("{table}");
    }
    if let Some(target) = &args.json {
        write_json(target, &doc).context("writing --json")?;
    }
    Ok(if failed.is_empty() {
        Outcome::Success
    } else {
        Outcome::SomeFailed
    })
}

/// B - A on one image: the per-image value, or for the plane errors the sum
/// over the planes both scored; `None` where either is NaN or no plane counts.
fn per_image_diff(metric: &str, a: &IbimsScore, b: &IbimsScore) -> Option<f64> {
    let d = match metric {
        "pe_fla" | "pe_ori" => {
            let pick =
                |p: &p3d_tools::eval::ibims::PlaneScore| if metric == "pe_fla" { p.pe_fla } else { p.pe_ori };
            let both: Vec<(f64, f64)> = a
                .planes
                .iter()
                .zip(&b.planes)
                .map(|(x, y)| (pick(x), pick(y)))
                .filter(|(x, y)| !x.is_nan() && !y.is_nan())
                .collect();
            if both.is_empty() {
                return None;
            }
            both.iter().map(|(x, y)| y - x).sum()
        }
        _ => {
            let k = IMAGE_NAMES.iter().position(|n| *n == metric)?;
            b.values[k] as f64 - a.values[k] as f64
        }
    };
    (!d.is_nan()).then_some(d)
}

fn num(v: f64) -> Value {
    if v.is_finite() {
        json!(v)
    } else {
        Value::Null
    }
}
