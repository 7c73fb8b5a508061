//! A whole iBims-1 folder against one or more prediction sets: each
//! `NAME.mat` decoded once for every set, images in parallel, results in
//! `imagelist.txt` order.
use super::scene::{find_prediction, image_list, read_prediction, ListSource, Scene};
use super::{score_image, IbimsResult, IbimsScore};
use crate::error::Result;
use crate::eval::result::Failure;
use rayon::prelude::*;
use std::path::{Path, PathBuf};

/// One prediction set: its name (when there are several) and its folder.
#[derive(Clone, Debug)]
pub struct PredictionSet {
    pub name: Option<String>,
    pub dir: PathBuf,
}

/// One set's results.
#[derive(Clone, Debug)]
pub struct SetResult {
    pub name: Option<String>,
    pub result: IbimsResult,
}

/// What scoring a folder gives: per set its results, and every image left
/// out (no prediction, an unreadable file, a size mismatch) with the reason.
pub struct DatasetScores {
    pub sets: Vec<SetResult>,
    pub failed: Vec<Failure>,
    /// The image names, in the order of the means.
    pub names: Vec<String>,
    /// Where the names came from.
    pub list: ListSource,
}

/// The protocol's name where results name it.
pub const PROTOCOL: &str = "ibims";

/// Scores `gt_dir` (holding `imagelist.txt` and `NAME.mat`) against every set.
/// PNG predictions are divided by `png_scale`. Errors only when the image
/// list cannot be read; everything per image goes to `failed`.
pub fn score_dataset(
    gt_dir: &Path,
    sets: &[PredictionSet],
    png_scale: f32,
    quiet: bool,
) -> Result<DatasetScores> {
    let (names, list) = image_list(gt_dir)?;
    let bar = crate::progress::bar(names.len(), "eval", quiet);
    type PerSet = Vec<std::result::Result<IbimsScore, (Option<PathBuf>, String)>>;
    let outcomes: Vec<std::result::Result<PerSet, String>> = names
        .par_iter()
        .map(|name| {
            let gt_path = gt_dir.join(format!("{name}.mat"));
            let out = Scene::read(&gt_path).map_err(|e| e.to_string()).map(|scene| {
                sets.iter()
                    .map(|set| {
                        let Some(pred_path) = find_prediction(&set.dir, name) else {
                            return Err((
                                None,
                                format!(
                                    "no prediction in {} ({name}_results.mat, or {name}.mat/.exr/.npy/.pfm/.png)",
                                    set.dir.display()
                                ),
                            ));
                        };
                        let scored = read_prediction(&pred_path, png_scale)
                            .map_err(|e| e.to_string())
                            .and_then(|(h, w, pred)| {
                                if (h, w) != (scene.height, scene.width) {
                                    return Err(format!(
                                        "size mismatch: the ground truth is {}x{}, the prediction {h}x{w}; \
                                         the iBims-1 script compares them pixel by pixel (no resize)",
                                        scene.height, scene.width
                                    ));
                                }
                                score_image(&scene, &pred)
                            });
                        scored.map_err(|e| (Some(pred_path), e))
                    })
                    .collect()
            });
            bar.inc(1);
            out
        })
        .collect();
    bar.finish_and_clear();

    let mut results: Vec<SetResult> = sets
        .iter()
        .map(|s| SetResult {
            name: s.name.clone(),
            result: IbimsResult::default(),
        })
        .collect();
    let mut failed = Vec::new();
    for (name, outcome) in names.iter().zip(outcomes) {
        let gt = Some(gt_dir.join(format!("{name}.mat")));
        match outcome {
            Err(reason) => {
                for set in sets {
                    failed.push(Failure {
                        id: name.clone(),
                        set: set.name.clone(),
                        protocol: None,
                        gt: gt.clone(),
                        pred: None,
                        reason: reason.clone(),
                    });
                }
            }
            Ok(per_set) => {
                for (k, s) in per_set.into_iter().enumerate() {
                    match s {
                        Ok(score) => results[k].result.images.push((name.clone(), score)),
                        Err((pred, reason)) => failed.push(Failure {
                            id: name.clone(),
                            set: sets[k].name.clone(),
                            protocol: Some(PROTOCOL.into()),
                            gt: gt.clone(),
                            pred,
                            reason,
                        }),
                    }
                }
            }
        }
    }
    Ok(DatasetScores {
        sets: results,
        failed,
        names,
        list,
    })
}
