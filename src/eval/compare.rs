//! Two prediction sets scored under one protocol, and whether their
//! difference is more than noise (`p3d-tools compare`, and the Python
//! package's `compare` and `compare_evaluators`): per metric both sets'
//! figures, the paired mean difference B - A, its bootstrap interval, a
//! sign-flip permutation p-value and how many images B wins; the same per
//! depth band; and the images where the two differ most.
//!
//! ```text
//! score_two_sets (files) or join (scores in memory) -> TwoSets -> document
//! ```
use crate::error::{Error, Result};
use crate::eval::metric_set::MetricSet;
use crate::eval::metrics::Metrics;
use crate::eval::pairs::{Pair, Pairing};
use crate::eval::protocol::EvalConfig;
use crate::eval::result::ImageScore;
use crate::eval::score::score;
use crate::eval::stats::{paired_diff_ci, sign_flip_p, wins, DEFAULT_SEED};
use crate::io::{read_depth, DepthScale};
use rayon::prelude::*;
use serde_json::{json, Value};
use std::collections::{BTreeMap, BTreeSet, HashMap, HashSet};

/// The statistics' settings: `compare --bootstrap --ci --permutations --seed --top`.
#[derive(Clone, Copy, Debug)]
pub struct CompareSettings {
    /// Bootstrap resamples of the paired differences.
    pub bootstrap: usize,
    /// Central interval in percent.
    pub ci: f64,
    /// Random sign patterns when the images are too many to enumerate.
    pub permutations: usize,
    /// Seed of the bootstrap and permutation streams.
    pub seed: u64,
    /// How many of the images that differ most to list.
    pub top: usize,
}

impl Default for CompareSettings {
    fn default() -> Self {
        CompareSettings {
            bootstrap: 1000,
            ci: 95.0,
            permutations: 10000,
            seed: DEFAULT_SEED,
            top: 10,
        }
    }
}

/// Both sets' scores on the images they have in common, by id, and what
/// kept the others out.
#[derive(Clone, Debug, Default)]
pub struct TwoSets {
    pub a: BTreeMap<String, ImageScore>,
    pub b: BTreeMap<String, ImageScore>,
    /// Ids one set (or both) has no score for: `{"id", "missing_in"}`.
    pub missing: Vec<Value>,
    /// Images that could not be scored: (set name, or "both" for the
    /// ground truth; id; reason).
    pub failed: Vec<(String, String, String)>,
}

/// Lower is better for the errors, higher for the delta accuracies.
pub fn lower_is_better(metric: &str) -> bool {
    !matches!(metric, "d1" | "d2" | "d3")
}

fn missing_entry(id: &str, in_a: bool, in_b: bool, names: &[String; 2]) -> Option<Value> {
    match (in_a, in_b) {
        (true, true) => None,
        (true, false) => Some(json!({"id": id, "missing_in": names[1]})),
        (false, true) => Some(json!({"id": id, "missing_in": names[0]})),
        (false, false) => Some(json!({"id": id, "missing_in": "both"})),
    }
}

/// The files of both sets scored under `config`, the images both have in
/// parallel, each ground truth decoded once for the two.
pub fn score_two_sets(
    pairings: [&Pairing; 2],
    names: &[String; 2],
    config: &EvalConfig,
    scales: (DepthScale, DepthScale),
    quiet: bool,
) -> TwoSets {
    let (gt_scale, pred_scale) = scales;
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
    let missing = all_ids
        .into_iter()
        .filter_map(|id| missing_entry(id, in_a.contains(id), in_b.contains_key(id), names))
        .collect();

    let bar = crate::progress::bar(joint.len(), "compare", quiet);
    let read = |path: &std::path::Path, scale| read_depth(path, scale).map_err(|e| e.to_string());
    // An error names the set whose file failed (None: the ground truth).
    type Scored = std::result::Result<(ImageScore, ImageScore), (Option<usize>, String)>;
    let outcomes: Vec<(&str, Scored)> = joint
        .par_iter()
        .map(|(pa, pb)| {
            let scored = (|| {
                let gt = read(&pa.gt, gt_scale).map_err(|e| (None, e))?;
                let mut both = Vec::with_capacity(2);
                for (set, pair) in [pa, pb].into_iter().enumerate() {
                    let pred = read(&pair.pred, pred_scale).map_err(|e| (Some(set), e))?;
                    both.push(score(&gt, &pred, config).map_err(|e| (Some(set), e.to_string()))?);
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
    let mut sets = TwoSets {
        missing,
        ..TwoSets::default()
    };
    for (id, outcome) in outcomes {
        match outcome {
            Ok((sa, sb)) => {
                sets.a.insert(id.to_string(), sa);
                sets.b.insert(id.to_string(), sb);
            }
            Err((set, reason)) => {
                let set = set.map_or("both".to_string(), |k| names[k].clone());
                sets.failed.push((set, id.to_string(), reason))
            }
        }
    }
    sets
}

/// Two sets of scores already computed (the Python package's evaluators),
/// joined by id: the ids both have are compared, the others are listed as
/// missing. An id given twice in one set is refused: which of its scores to
/// compare would be a guess.
pub fn join(
    names: &[String; 2],
    a: impl IntoIterator<Item = (String, ImageScore)>,
    b: impl IntoIterator<Item = (String, ImageScore)>,
) -> Result<TwoSets> {
    let mut a = by_id(&names[0], a)?;
    let mut b = by_id(&names[1], b)?;
    let ids: BTreeSet<String> = a.keys().chain(b.keys()).cloned().collect();
    let missing: Vec<Value> = ids
        .iter()
        .filter_map(|id| missing_entry(id, a.contains_key(id), b.contains_key(id), names))
        .collect();
    a.retain(|id, _| b.contains_key(id));
    b.retain(|id, _| a.contains_key(id));
    Ok(TwoSets {
        a,
        b,
        missing,
        failed: Vec::new(),
    })
}

/// One set's scores by id; an id given twice is an error naming the set.
fn by_id(
    name: &str,
    items: impl IntoIterator<Item = (String, ImageScore)>,
) -> Result<BTreeMap<String, ImageScore>> {
    let mut map = BTreeMap::new();
    for (id, s) in items {
        if map.contains_key(&id) {
            return Err(Error::Invalid(format!(
                "set {name}: image {id:?} was added twice; give each image its own id"
            )));
        }
        map.insert(id, s);
    }
    Ok(map)
}

fn band_metrics(s: &ImageScore, k: usize) -> Option<&Metrics> {
    s.bands.get(k).and_then(Option::as_ref).map(|x| &x.metrics)
}

/// `compare --json`'s document: the protocol, both names, the image count,
/// the settings, per metric {a, b, diff, ci, p, permutation, b_better}, the
/// same per depth band, the largest differences, missing and failed images.
/// An error when the sets have no scored image in common.
pub fn document(
    config: &EvalConfig,
    names: &[String; 2],
    sets: &TwoSets,
    settings: &CompareSettings,
) -> Result<Value> {
    let (a, b) = (&sets.a, &sets.b);
    let common: Vec<&String> = a.keys().collect();
    if common.is_empty() {
        return Err(Error::Invalid(
            "the two prediction sets have no scored image in common; nothing to compare".into(),
        ));
    }
    let set = config.protocol.metric_set;
    let pairs: Vec<(&Metrics, &Metrics)> = common
        .iter()
        .map(|id| (&a[*id].metrics, &b[*id].metrics))
        .collect();
    let metrics = paired(set, &pairs, settings);
    // Per band, over the images both sets have pixels of the band in (the
    // same pixels: the band is the ground truth's).
    let bands: Vec<Value> = config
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
                Value::Object(paired(set, &pairs, settings))
            };
            json!({"range": [range.0, range.1], "images": pairs.len(), "metrics": metrics})
        })
        .collect();
    // The images ranked by the gap in the set's primary metric (abs_rel; the
    // devkit's scale_invariant_log, the server's ranking).
    let primary = set.primary();
    let primary_name = set.names()[primary];
    let value = |s: &ImageScore| s.metrics.values()[primary];
    let mut by_gap: Vec<(&String, f64, f64)> = common
        .iter()
        .map(|id| (*id, value(&a[*id]), value(&b[*id])))
        .collect();
    by_gap.sort_by(|x, y| (y.2 - y.1).abs().total_cmp(&(x.2 - x.1).abs()).then(x.0.cmp(y.0)));
    let largest: Vec<Value> = by_gap
        .iter()
        .take(settings.top)
        .map(|(id, x, y)| json!({"id": id, format!("{primary_name}_a"): x, format!("{primary_name}_b"): y}))
        .collect();
    Ok(json!({
        "protocol": config.protocol.name,
        "dataset": config.dataset.name(),
        "names": names,
        "images": common.len(),
        "bootstrap": {"n": settings.bootstrap, "ci": settings.ci, "seed": settings.seed},
        "metrics": metrics,
        "bands": bands,
        "largest_differences": largest,
        "missing": sets.missing,
        "failed": sets.failed.iter().map(|(set, id, reason)| json!({"set": set, "id": id, "reason": reason})).collect::<Vec<_>>(),
    }))
}

/// Per metric: both sets' figures as the protocol aggregates them, the mean
/// paired difference B - A, its bootstrap interval, the sign-flip p-value and
/// the images where B is better, over `pairs` (A's metrics, B's) of one image each.
fn paired(
    set: MetricSet,
    pairs: &[(&Metrics, &Metrics)],
    settings: &CompareSettings,
) -> serde_json::Map<String, Value> {
    let fig_a = set.mean(pairs.iter().map(|p| p.0));
    let fig_b = set.mean(pairs.iter().map(|p| p.1));
    let mut metrics = serde_json::Map::new();
    for (k, m) in set.names().iter().enumerate() {
        let d: Vec<f64> = pairs.iter().map(|(x, y)| y.values()[k] - x.values()[k]).collect();
        let mean = d.iter().sum::<f64>() / d.len() as f64;
        let (lo, hi) = paired_diff_ci(&d, settings.bootstrap, settings.ci, settings.seed);
        let (p, kind) = sign_flip_p(&d, settings.permutations, settings.seed);
        let b_better = wins(&d, lower_is_better(m));
        metrics.insert(
            m.to_string(),
            json!({"a": fig_a.map(|f| f.values()[k]), "b": fig_b.map(|f| f.values()[k]), "diff": mean, "ci": [lo, hi], "p": p,
                   "permutation": kind, "b_better": b_better}),
        );
    }
    metrics
}
