//! `eval --from-scores A.csv B.csv ...`: the per-image CSVs of several shards
//! (each `eval --per-image` of one Slurm array task, say) merged into the
//! document one run over all the images gives, bootstrap included, with the
//! library's order-free merge (`eval::merge`), which Python's
//! `Evaluator.merge` uses too.
use super::{check_outputs, emit, output_files, pairing_of, EvalArgs};
use crate::cmd::Outcome;
use anyhow::{bail, Context, Result};
use p3d_tools::eval::merge::read_per_image_csv;
use std::path::Path;

/// How many missing ids an error lists before it counts the rest.
const NAMED: usize = 10;

pub fn run(args: &EvalArgs) -> Result<Outcome> {
    if args.report.is_some() || args.summary.is_some() || args.rgb.is_some() {
        bail!("--from-scores merges per-image scores; --report and --summary need the files (score them, then merge with --per-image)");
    }
    if args.shard.is_some() {
        bail!("--from-scores merges the shards; --shard picks one to score");
    }
    if args.pred.len() > 1 || !args.name.is_empty() {
        bail!("--from-scores merges the shards of one prediction set; give at most one --pred and no --name");
    }
    let resolved = args.protocol.resolve(true, args.quiet)?;
    let outputs = output_files(args);
    let inputs: Vec<&Path> = args.from_scores.iter().map(|p| p.as_path()).collect();
    check_outputs(&outputs, &inputs)?;
    let set = read_per_image_csv(&inputs, &resolved.configs).context("--from-scores")?;
    if set.is_empty() {
        bail!("nothing to merge: the --from-scores files hold no image");
    }
    // A lost array task leaves a set that looks complete: with the pairing the
    // shards were cut from, every one of its images must have scores, and the
    // means are summed in its order (a --pairs list's, which a single run keeps).
    let mut results = if args.gt.is_some() || args.pairs.is_some() {
        let pairing = pairing_of(
            args.pairs.as_deref(),
            args.gt.as_deref(),
            args.pred.first().map(|p| p.as_path()),
        )?;
        let ids: Vec<&str> = pairing.pairs.iter().map(|p| p.id.as_str()).collect();
        let missing: Vec<&str> = ids
            .iter()
            .copied()
            .chain(pairing.missing.iter().map(|m| m.id.as_str()))
            .filter(|id| !set.contains(id))
            .collect();
        if !missing.is_empty() {
            let more = missing.len().saturating_sub(NAMED);
            bail!(
                "{} image(s) of the pairing have no scores in the --from-scores files (a shard missing?): {}{}",
                missing.len(),
                missing[..missing.len().min(NAMED)].join(", "),
                if more > 0 { format!(" and {more} more") } else { String::new() }
            );
        }
        set.results_in(&resolved.configs, &ids).context("--from-scores")?
    } else {
        set.results(&resolved.configs)
    };
    if let Some(n) = args.bootstrap {
        for r in results.iter_mut() {
            r.bootstrap(n as usize, args.ci, args.seed);
        }
    }
    emit(args, &resolved, &results, &[], None)?;
    Ok(Outcome::Success)
}
