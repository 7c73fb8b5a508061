//! `eval --gt gt_depths.npz`: monodepth2's stacked ground truth, with a
//! stacked `.npy` of disparities or per-frame files as the prediction.
use super::{check_outputs, emit, outcome, output_files, print_failures, print_notes, EvalArgs};
use crate::cmd::Outcome;
use anyhow::{bail, Context, Result};
use p3d_tools::eval::pairs::{list_depth_files, DEPTH_EXTENSIONS};
use p3d_tools::eval::stacked::{ratio_stats, read_stacked_disparities, score_stacked, StackedPred};
use p3d_tools::io::read_npz_maps;
use p3d_tools::prep::kitti::read_split;
use std::path::{Path, PathBuf};

/// Whether a --gt names a stacked ground truth.
pub fn is_npz(path: &Path) -> bool {
    path.extension().is_some_and(|e| e.eq_ignore_ascii_case("npz"))
}

pub fn run(args: &EvalArgs) -> Result<Outcome> {
    let gt_path = args.gt.as_deref().expect("called with an .npz --gt");
    if args.pred.len() != 1 {
        bail!("with --gt {} give one --pred: a stacked .npy of disparities (N, H, W) or a folder of per-frame depth files", gt_path.display());
    }
    if args.report.is_some() || args.summary.is_some() {
        bail!("--report and --summary need per-frame ground-truth files; an .npz ground truth has none");
    }
    let pred_path = &args.pred[0];
    let resolved = args.protocol.resolve(true, args.quiet)?;
    let (_, pred_scale) = args.protocol.scales()?;
    let outputs = output_files(args);
    check_outputs(&outputs, &[gt_path, pred_path.as_path()])?;

    let gts = read_npz_maps(gt_path, None).with_context(|| format!("reading --gt {}", gt_path.display()))?;
    // Ids: the split's frames (`<date>/<drive>/<frame>`) when --pairs names it, else the index.
    let ids: Vec<String> = match &args.pairs {
        Some(split) => {
            let frames = read_split(split).with_context(|| format!("reading --pairs {}", split.display()))?;
            if frames.len() != gts.len() {
                bail!(
                    "--pairs {} lists {} frames, --gt {} holds {} maps (they must be the same split)",
                    split.display(),
                    frames.len(),
                    gt_path.display(),
                    gts.len()
                );
            }
            frames.iter().map(|f| f.id()).collect()
        }
        None => {
            let width = gts.len().saturating_sub(1).to_string().len();
            (0..gts.len()).map(|k| format!("{k:0width$}")).collect()
        }
    };
    let pred = if pred_path.is_dir() {
        let files: Vec<PathBuf> = if args.pairs.is_some() {
            ids.iter()
                .map(|id| {
                    DEPTH_EXTENSIONS
                        .iter()
                        .map(|e| pred_path.join(format!("{id}.{e}")))
                        .find(|p| p.is_file())
                        .unwrap_or_else(|| pred_path.join(format!("{id}.png")))
                })
                .collect()
        } else {
            list_depth_files(pred_path)?
                .into_iter()
                .map(|r| pred_path.join(r))
                .collect()
        };
        StackedPred::Files(files, pred_scale)
    } else {
        StackedPred::Disparities(
            read_stacked_disparities(pred_path)
                .with_context(|| format!("reading --pred {}", pred_path.display()))?,
        )
    };
    if pred.len() != gts.len() {
        bail!(
            "--pred {} has {} predictions, --gt {} holds {} maps; evaluate_depth.py pairs them by position",
            pred_path.display(),
            pred.len(),
            gt_path.display(),
            gts.len()
        );
    }
    p3d_tools::batch::set_threads(args.jobs);
    let factor = args.pred_depth_scale_factor.unwrap_or(1.0);
    let (mut results, failed) =
        score_stacked(&gts, &ids, gt_path, &pred, &resolved.configs, factor, args.quiet);
    if let Some(n) = args.bootstrap {
        for r in results.iter_mut() {
            r.bootstrap(n as usize, args.ci, args.seed);
        }
    }
    print_notes(&results);
    // evaluate_depth.py prints the median-scaling ratios before its table.
    let data_on_stdout =
        args.json.as_deref() == Some("-") || args.per_image.as_deref().is_some_and(p3d_tools::io::is_stdio);
    let mut ratios = Vec::new();
    for r in &results {
        if let Some((med, std)) = ratio_stats(r) {
            ratios.push(serde_json::json!({
                "protocol": r.config.protocol.name,
                "median": med,
                "std_over_median": std,
            }));
            let line = format!(
                "scaling ratios [{}]: med: {med:.3} | std: {std:.3}  (median {med:.9}, std(ratios / median) {std:.9})",
                r.config.protocol.name
            );
            if data_on_stdout {
                if !args.quiet {
                    eprintln!("{line}");
                }
            } else {
                println!("{line}");
            }
        }
    }
    // In --json too: {"scaling_ratios": [{"protocol", "median", "std_over_median"}]}.
    let extra = (!ratios.is_empty()).then(|| ("scaling_ratios", serde_json::Value::Array(ratios)));
    emit(args, &resolved, &results, &failed, extra)?;
    print_failures(&failed, |f| f.protocol.as_deref());
    Ok(outcome(failed.len()))
}
