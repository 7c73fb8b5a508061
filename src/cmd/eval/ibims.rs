//! `eval --dataset ibims`: the iBims-1 files scored as the official script
//! v0.9 scores them ([`p3d_tools::eval::ibims`]). The flags that configure the
//! papers' presets (crops, caps, scaling, pairing lists) have no meaning here
//! and are refused by name.
use super::EvalArgs;
use crate::cmd::Outcome;
use anyhow::{bail, Context, Result};
use p3d_tools::eval::ibims::dataset::{score_dataset, PredictionSet};
use p3d_tools::eval::ibims::report::{self, IbimsBootstrap};
use p3d_tools::eval::ibims::scene::ListSource;
use p3d_tools::eval::paper_table::{self, ValueRow, IBIMS_COLUMNS};
use std::path::Path;

pub fn run(args: &EvalArgs) -> Result<Outcome> {
    refuse_preset_flags(args)?;
    let Some(gt) = args.gt.as_deref() else {
        bail!("give --gt: the iBims-1 folder (imagelist.txt and NAME.mat)");
    };
    if args.pred.is_empty() {
        bail!("give --pred: a folder of NAME_results.mat (pred_depths) or NAME.{{exr,npy,pfm,png}}");
    }
    if !gt.is_dir() {
        bail!(
            "--gt {}: the iBims-1 protocol reads a folder holding imagelist.txt and NAME.mat",
            gt.display()
        );
    }
    for p in &args.pred {
        if !p.is_dir() {
            bail!(
                "--pred {}: not a folder (iBims-1 predictions are found by image name in a folder)",
                p.display()
            );
        }
    }
    let outputs: Vec<(&str, &Path)> = [
        (
            "--json",
            args.json.as_deref().filter(|j| *j != "-").map(Path::new),
        ),
        (
            "--per-image",
            args.per_image.as_deref().filter(|p| !p3d_tools::io::is_stdio(p)),
        ),
        (
            "--per-plane",
            args.per_plane.as_deref().filter(|p| !p3d_tools::io::is_stdio(p)),
        ),
    ]
    .into_iter()
    .filter_map(|(flag, path)| path.map(|p| (flag, p)))
    .collect();
    let inputs: Vec<&Path> = std::iter::once(gt)
        .chain(args.pred.iter().map(|p| p.as_path()))
        .collect();
    super::check_outputs(&outputs, &inputs)?;
    let to_stdout = [args.per_image.as_deref(), args.per_plane.as_deref()]
        .into_iter()
        .flatten()
        .filter(|p| p3d_tools::io::is_stdio(p))
        .count()
        + usize::from(args.json.as_deref() == Some("-"));
    if to_stdout > 1 {
        bail!("only one of --json, --per-image and --per-plane can write to stdout (-); send the others to files");
    }

    let names = super::set_names(&args.pred, &args.name)?;
    let sets: Vec<PredictionSet> = names
        .iter()
        .zip(&args.pred)
        .map(|(name, dir)| PredictionSet {
            name: name.clone(),
            dir: dir.clone(),
        })
        .collect();
    p3d_tools::batch::set_threads(args.jobs);
    let png_scale = args
        .protocol
        .pred_scale
        .or(args.protocol.gt_scale)
        .unwrap_or(1000.0);
    let scores = score_dataset(gt, &sets, png_scale, args.quiet)?;
    if !args.quiet {
        match &scores.list {
            ListSource::File(list) if list.parent() != Some(gt) => {
                eprintln!("note [ibims]: image names from {}", list.display())
            }
            ListSource::File(_) => {}
            ListSource::Folder => eprintln!(
                "note [ibims]: no imagelist.txt in {} or its parent: every NAME.mat, sorted by name \
                 (the means' float32 sums follow this order; the script follows imagelist.txt)",
                gt.display()
            ),
        }
    }
    let ci: Vec<Option<IbimsBootstrap>> = scores
        .sets
        .iter()
        .map(|s| {
            args.bootstrap
                .and_then(|n| s.result.bootstrap(n as usize, args.ci, args.seed))
        })
        .collect();

    for s in &scores.sets {
        let label = s.name.as_deref().map(|n| format!(" [{n}]")).unwrap_or_default();
        let notes: Vec<(&str, &String)> = s
            .result
            .images
            .iter()
            .flat_map(|(id, sc)| sc.nan_reasons.iter().map(move |r| (id.as_str(), r)))
            .collect();
        for (id, why) in notes.iter().take(10) {
            eprintln!("note [ibims]{label}: {id}: {why}");
        }
        if notes.len() > 10 {
            eprintln!("note [ibims]{label}: ... and {} more NaN notes", notes.len() - 10);
        }
        let small: Vec<String> = s
            .result
            .images
            .iter()
            .flat_map(|(id, sc)| {
                sc.planes
                    .iter()
                    .filter(|p| p.pe_fla.is_nan())
                    .map(move |p| format!("{id} {} {} ({} px)", p.kind.name(), p.label, p.valid_pixels))
            })
            .collect();
        if !small.is_empty() {
            eprintln!(
                "note [ibims]{label}: {} plane(s) have fewer valid pixels than the script's 5 % of 640x480 \
                 (15360): pe_fla and pe_ori are nan there and left out of the pooled means: {}",
                small.len(),
                small.join(", ")
            );
        }
    }

    let data_on_stdout = to_stdout > 0;
    let people = match args.format {
        Some(f) => {
            let rows: Vec<ValueRow> = scores
                .sets
                .iter()
                .zip(&ci)
                .map(|(s, b)| ValueRow {
                    label: s.name.clone().unwrap_or_else(|| "ibims".into()),
                    values: s.result.mean().to_vec(),
                    ci: b.as_ref().map(|b| b.bounds.to_vec()),
                })
                .collect();
            paper_table::render_values(&rows, &IBIMS_COLUMNS, f, args.decimals as usize)
        }
        None => {
            let first = &scores.sets[0].result;
            format!(
                "dataset ibims, protocol ibims ({}), {} of {} image(s), {} plane(s), work dtype {}, {} failed\n{}",
                report::REFERENCE,
                first.images.len(),
                scores.names.len(),
                first.planes(),
                first.work_dtype(),
                scores.failed.len(),
                report::table(&scores.sets, &ci)
            )
        }
    };
    if !data_on_stdout {
        print!("{people}");
    } else if !args.quiet {
        eprint!("{people}");
    }
    if let Some(target) = &args.json {
        let doc = report::json_document(&scores.sets, &scores.failed, &ci);
        p3d_tools::eval::report::write_json(target, &doc).context("writing --json")?;
    }
    if let Some(path) = &args.per_image {
        report::write_per_image_csv(path, &scores.sets)
            .with_context(|| format!("--per-image {}", path.display()))?;
    }
    if let Some(path) = &args.per_plane {
        report::write_per_plane_csv(path, &scores.sets)
            .with_context(|| format!("--per-plane {}", path.display()))?;
    }
    super::print_failures(&scores.failed, |f| f.set.as_deref());
    if scores.sets.iter().all(|s| s.result.images.is_empty()) {
        bail!("nothing was scored: every image failed (listed above)");
    }
    Ok(super::outcome(scores.failed.len()))
}

/// The presets' flags, refused by name: the script has no crop, no caps, no
/// scaling of the global errors, and finds predictions by image name.
fn refuse_preset_flags(args: &EvalArgs) -> Result<()> {
    let p = &args.protocol;
    let given = [
        ("--split", p.split.is_some()),
        ("--crop", p.crop.is_some()),
        ("--min-depth", p.min_depth.is_some()),
        ("--max-depth", p.max_depth.is_some()),
        ("--gt-min", p.gt_min.is_some()),
        ("--gt-max", p.gt_max.is_some()),
        ("--scale", p.scale.is_some()),
        ("--alignment-max-res", p.alignment_max_res.is_some()),
        ("--depth-bands", p.depth_bands.is_some()),
        ("--pairs", args.pairs.is_some()),
        ("--summary", args.summary.is_some()),
        ("--report", args.report.is_some()),
    ];
    if let Some((flag, _)) = given.iter().find(|(_, on)| *on) {
        bail!(
            "{flag} has no meaning under the ibims protocol: the iBims-1 script scores every valid pixel \
             (no crop, no caps, no scaling of the global errors; planes are median-scaled on their own) \
             and finds predictions by image name. To run the papers' presets on iBims-1, convert it \
             first: p3d-tools adapt ibims --help"
        );
    }
    Ok(())
}
