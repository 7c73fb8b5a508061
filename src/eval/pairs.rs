//! Which ground-truth file goes with which prediction.
//!
//! Sources, in the order `eval` tries them:
//! - two single files;
//! - two directories: pairs by relative path (extension ignored), then by the
//!   KITTI benchmark's names (`<drive>_groundtruth_depth_<frame>_image_0X` with
//!   `<drive>_image_<frame>_image_0X` or `_velodyne_raw_`, where the last digits are
//!   the camera, not the frame), then by
//!   folder + the last run of digits in the file stem (so BTS's
//!   `rgb_00012.png` meets `sync_depth_00012.png`), then by the digits alone
//!   where they are unique on both sides;
//! - a pairs CSV with columns `id,gt,pred` (paths relative to the CSV's folder
//!   or absolute), or a BTS split file (`rgb depth focal` per line, paths
//!   relative to the --gt and --pred roots).
use crate::error::{Error, Result};
use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};

#[derive(Clone, Debug, PartialEq, Eq, serde::Serialize)]
pub struct Pair {
    pub id: String,
    pub gt: PathBuf,
    pub pred: PathBuf,
}

/// An item that could not be paired, with the reason.
#[derive(Clone, Debug, PartialEq, Eq, serde::Serialize)]
pub struct Unpaired {
    pub id: String,
    pub path: PathBuf,
    pub reason: String,
}

#[derive(Debug, Default)]
pub struct Pairing {
    pub pairs: Vec<Pair>,
    /// Ground truths with no prediction: failures.
    pub missing: Vec<Unpaired>,
    /// Predictions with no ground truth: reported, not failures.
    pub extra: Vec<Unpaired>,
}

impl Pairing {
    /// `--shard I/N`'s part of the pairing: the images (paired or missing a
    /// prediction) whose rank in id order is I mod N, so that the N shards
    /// partition the images whatever the pairing's own order, and their
    /// per-image scores merge back (`eval --from-scores`).
    pub fn shard(self, shard: crate::batch::Shard) -> Pairing {
        let mut ids: Vec<&str> = self
            .pairs
            .iter()
            .map(|p| p.id.as_str())
            .chain(self.missing.iter().map(|m| m.id.as_str()))
            .collect();
        ids.sort_unstable();
        let mine: std::collections::HashSet<String> =
            shard.select(ids).into_iter().map(str::to_string).collect();
        Pairing {
            pairs: self.pairs.into_iter().filter(|p| mine.contains(&p.id)).collect(),
            missing: self
                .missing
                .into_iter()
                .filter(|m| mine.contains(&m.id))
                .collect(),
            extra: self.extra,
        }
    }
}

pub const DEPTH_EXTENSIONS: [&str; 4] = ["png", "exr", "npy", "pfm"];

/// All depth files under `root`, as paths relative to it, sorted.
pub fn list_depth_files(root: &Path) -> Result<Vec<PathBuf>> {
    crate::io::list_files(root, &DEPTH_EXTENSIONS)
}

/// `a/b/rgb_00012.png` -> `a/b/rgb_00012` (the id of a path match).
fn stem_path(rel: &Path) -> String {
    rel.with_extension("").to_string_lossy().replace('\\', "/")
}

/// The last run of ASCII digits in the file stem, if any.
pub fn last_digits(rel: &Path) -> Option<String> {
    let stem = rel.file_stem()?.to_str()?;
    let bytes = stem.as_bytes();
    let end = bytes.iter().rposition(|b| b.is_ascii_digit())? + 1;
    let start = bytes[..end]
        .iter()
        .rposition(|b| !b.is_ascii_digit())
        .map_or(0, |i| i + 1);
    Some(stem[start..end].to_string())
}

/// The KITTI depth benchmark's `val_selection_cropped` names, whatever the
/// folder: `<drive>_{groundtruth_depth,velodyne_raw,image}_<10-digit frame>_image_<camera>`
/// -> `<drive>_<frame>_image_<camera>`, with the folder in front.
pub fn kitti_benchmark_key(rel: &Path) -> Option<String> {
    let stem = rel.file_stem()?.to_str()?;
    let (rest, camera) = stem.rsplit_once("_image_")?;
    if camera.len() != 2 || !camera.bytes().all(|b| b.is_ascii_digit()) {
        return None;
    }
    let (rest, frame) = rest.rsplit_once('_')?;
    if frame.len() != 10 || !frame.bytes().all(|b| b.is_ascii_digit()) {
        return None;
    }
    let drive = ["_groundtruth_depth", "_velodyne_raw", "_image"]
        .iter()
        .find_map(|kind| rest.strip_suffix(kind))?;
    Some(join_id(
        &parent_string(rel),
        &format!("{drive}_{frame}_image_{camera}"),
    ))
}

fn parent_string(rel: &Path) -> String {
    rel.parent()
        .map(|p| p.to_string_lossy().replace('\\', "/"))
        .unwrap_or_default()
}

/// Pairs the files of two directory trees.
pub fn pair_directories(gt_root: &Path, pred_root: &Path) -> Result<Pairing> {
    let gts = list_depth_files(gt_root)?;
    let preds = list_depth_files(pred_root)?;
    if gts.is_empty() {
        return Err(Error::format(
            gt_root,
            "no depth files (.png, .exr, .npy, .pfm) in this directory",
        ));
    }
    let mut gt_left: BTreeMap<String, PathBuf> = gts.into_iter().map(|p| (stem_path(&p), p)).collect();
    let mut pred_left: BTreeMap<String, PathBuf> = preds.into_iter().map(|p| (stem_path(&p), p)).collect();
    let mut pairs = Vec::new();

    // 1. Same relative path, any extension.
    let common: Vec<String> = gt_left
        .keys()
        .filter(|k| pred_left.contains_key(*k))
        .cloned()
        .collect();
    for id in common {
        let (g, p) = (gt_left.remove(&id).unwrap(), pred_left.remove(&id).unwrap());
        pairs.push(Pair {
            id,
            gt: gt_root.join(g),
            pred: pred_root.join(p),
        });
    }
    // 2. The KITTI benchmark's names; 3. same folder and digits; 4. digits
    // alone. A key must be unique on both sides, or it is ambiguous and left
    // unpaired.
    type KeyFn = fn(&Path) -> Option<String>;
    let by_kitti: KeyFn = kitti_benchmark_key;
    let by_folder: KeyFn = |p| last_digits(p).map(|d| join_id(&parent_string(p), &d));
    let by_digits: KeyFn = last_digits;
    for key_of in [by_kitti, by_folder, by_digits] {
        let index = |m: &BTreeMap<String, PathBuf>| {
            let mut idx: HashMap<String, Vec<String>> = HashMap::new();
            for (k, p) in m {
                if let Some(key) = key_of(p) {
                    idx.entry(key).or_default().push(k.clone());
                }
            }
            idx
        };
        let (gi, pi) = (index(&gt_left), index(&pred_left));
        let mut matched: Vec<(String, String, String)> = gi
            .iter()
            .filter_map(
                |(key, gs)| match (gs.as_slice(), pi.get(key).map(|v| v.as_slice())) {
                    ([g], Some([p])) => Some((key.clone(), g.clone(), p.clone())),
                    _ => None,
                },
            )
            .collect();
        matched.sort();
        for (key, g, p) in matched {
            let (g, p) = (gt_left.remove(&g).unwrap(), pred_left.remove(&p).unwrap());
            let id = match kitti_benchmark_key(&g) {
                Some(k) if k == key => k,
                _ => join_id(&parent_string(&g), &last_digits(&g).unwrap_or(key)),
            };
            pairs.push(Pair {
                id,
                gt: gt_root.join(g),
                pred: pred_root.join(p),
            });
        }
    }
    pairs.sort_by(|a, b| a.id.cmp(&b.id));
    let missing = gt_left
        .into_iter()
        .map(|(id, p)| Unpaired {
            id,
            path: gt_root.join(p),
            reason: format!(
                "no prediction in {} matches this ground truth",
                pred_root.display()
            ),
        })
        .collect();
    let extra = pred_left
        .into_iter()
        .map(|(id, p)| Unpaired {
            id,
            path: pred_root.join(p),
            reason: format!("no ground truth in {} matches this prediction", gt_root.display()),
        })
        .collect();
    Ok(Pairing {
        pairs,
        missing,
        extra,
    })
}

fn join_id(folder: &str, name: &str) -> String {
    if folder.is_empty() {
        name.to_string()
    } else {
        format!("{folder}/{name}")
    }
}

/// Reads a pairs CSV (`id,gt,pred` header) or a BTS split file (`-`: from
/// standard input). `gt_root`/`pred_root` resolve the relative paths of a split
/// file; CSV paths are relative to the CSV's own folder (stdin: the current one).
pub fn pair_from_list(list: &Path, gt_root: Option<&Path>, pred_root: Option<&Path>) -> Result<Pairing> {
    let text = crate::io::read_text(list)?;
    let first = text.lines().find(|l| !l.trim().is_empty()).unwrap_or("");
    if first.trim_start().starts_with("id,") || first.contains(",gt") {
        pair_from_csv(list, &text)
    } else {
        let (Some(gt_root), Some(pred_root)) = (gt_root, pred_root) else {
            return Err(Error::format(
                list,
                "a BTS split file needs --gt and --pred directories to resolve its relative paths",
            ));
        };
        pair_from_split(list, &text, gt_root, pred_root)
    }
}

fn pair_from_csv(list: &Path, text: &str) -> Result<Pairing> {
    let base = list.parent().unwrap_or(Path::new("."));
    let mut rdr = csv::ReaderBuilder::new()
        .trim(csv::Trim::All)
        .from_reader(text.as_bytes());
    let headers = rdr
        .headers()
        .map_err(|e| Error::format(list, e.to_string()))?
        .clone();
    let col = |name: &str| {
        headers.iter().position(|h| h == name).ok_or_else(|| {
            Error::format(
                list,
                format!("pairs CSV needs columns id,gt,pred; column {name:?} is missing"),
            )
        })
    };
    let (ci, cg, cp) = (col("id")?, col("gt")?, col("pred")?);
    let mut out = Pairing::default();
    for (n, rec) in rdr.records().enumerate() {
        let rec = rec.map_err(|e| Error::format(list, format!("line {}: {e}", n + 2)))?;
        let field = |i: usize| rec.get(i).unwrap_or("").to_string();
        let (id, gt, pred) = (field(ci), field(cg), field(cp));
        if id.is_empty() || gt.is_empty() || pred.is_empty() {
            return Err(Error::format(
                list,
                format!("line {}: empty id, gt or pred", n + 2),
            ));
        }
        out.pairs.push(Pair {
            id,
            gt: base.join(gt),
            pred: base.join(pred),
        });
    }
    Ok(out)
}

fn pair_from_split(list: &Path, text: &str, gt_root: &Path, pred_root: &Path) -> Result<Pairing> {
    let mut out = Pairing::default();
    for (n, line) in text.lines().enumerate() {
        let cols: Vec<&str> = line.split_whitespace().collect();
        if cols.is_empty() {
            continue;
        }
        if cols.len() < 2 {
            return Err(Error::format(
                list,
                format!("line {}: expected `rgb depth [focal]`, got {line:?}", n + 1),
            ));
        }
        // BTS's train lists start each path with '/', which its loader appends
        // to the data path as text: relative to the roots here too.
        let (rgb, depth) = (
            Path::new(cols[0].trim_start_matches('/')),
            cols[1].trim_start_matches('/'),
        );
        let id = stem_path(rgb);
        if depth == "None" {
            out.missing.push(Unpaired {
                id,
                path: PathBuf::from(cols[0]),
                reason: "the split file lists no ground truth for this image".into(),
            });
            continue;
        }
        match find_prediction(pred_root, rgb, Path::new(depth)) {
            Some(pred) => out.pairs.push(Pair {
                id,
                gt: gt_root.join(depth),
                pred,
            }),
            None => out.missing.push(Unpaired {
                id,
                path: gt_root.join(depth),
                reason: format!(
                    "no prediction for {} in {} (tried its path, the ground truth's path and BTS's flat names)",
                    cols[0],
                    pred_root.display()
                ),
            }),
        }
    }
    Ok(out)
}

/// Where a prediction for a split line may be: the rgb path mirrored (what
/// `p3d-tools infer` writes), the gt path mirrored, or BTS's flat names
/// (`rgb_00012.png`, `<drive>_<frame>.png`), each with any depth extension.
fn find_prediction(pred_root: &Path, rgb: &Path, depth: &Path) -> Option<PathBuf> {
    let mut bases = vec![rgb.with_extension(""), depth.with_extension("")];
    if let Some(name) = rgb.file_stem() {
        bases.push(PathBuf::from(name));
        let comps: Vec<_> = rgb.components().collect();
        if comps.len() > 1 {
            let drive = comps[1].as_os_str().to_string_lossy();
            bases.push(PathBuf::from(format!("{drive}_{}", name.to_string_lossy())));
        }
    }
    bases.iter().find_map(|b| {
        DEPTH_EXTENSIONS
            .iter()
            .map(|e| pred_root.join(b).with_extension(e))
            .find(|p| p.is_file())
    })
}

/// The pairs the front ends' inputs name: a pairs list (resolved under the
/// `gt` and `pred` roots where given), else the two paths ([`pair_paths`]).
/// None when neither is given, for the caller to say in its own words
/// (`--gt`/`--pred`, or Python's `gt=`/`pred=`).
pub fn pair_inputs(list: Option<&Path>, gt: Option<&Path>, pred: Option<&Path>) -> Option<Result<Pairing>> {
    match (list, gt, pred) {
        (Some(list), gt, pred) => Some(pair_from_list(list, gt, pred)),
        (None, Some(gt), Some(pred)) => Some(pair_paths(gt, pred)),
        _ => None,
    }
}

/// The pairs of a ground truth and a prediction given as two directories
/// (paired by [`pair_directories`]) or two files (one pair, its id the file's
/// last digits or its stem): the rule `eval`, `compare` and the Python
/// package share. A missing path is an I/O error naming it.
pub fn pair_paths(gt: &Path, pred: &Path) -> Result<Pairing> {
    for p in [gt, pred] {
        if !p.exists() {
            let missing = std::io::Error::new(std::io::ErrorKind::NotFound, "no such file or directory");
            return Err(Error::io(p, missing));
        }
    }
    match (gt.is_dir(), pred.is_dir()) {
        (true, true) => pair_directories(gt, pred),
        (false, false) => {
            let stem = gt
                .file_stem()
                .map(|s| s.to_string_lossy().into_owned())
                .unwrap_or_default();
            Ok(Pairing {
                pairs: vec![Pair {
                    id: last_digits(gt).unwrap_or(stem),
                    gt: gt.to_path_buf(),
                    pred: pred.to_path_buf(),
                }],
                ..Default::default()
            })
        }
        _ => Err(Error::Invalid(format!(
            "the ground truth {} and the predictions {} must both be files or both be directories",
            gt.display(),
            pred.display()
        ))),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn kitti_benchmark_names_pair_by_drive_frame_and_camera() {
        let key = |s: &str| kitti_benchmark_key(Path::new(s));
        let want = Some("2011_09_26_drive_0002_sync_0000000005_image_02".to_string());
        assert_eq!(
            key("2011_09_26_drive_0002_sync_groundtruth_depth_0000000005_image_02.png"),
            want
        );
        assert_eq!(
            key("2011_09_26_drive_0002_sync_image_0000000005_image_02.png"),
            want
        );
        assert_eq!(
            key("2011_09_26_drive_0002_sync_velodyne_raw_0000000005_image_02.png"),
            want
        );
        assert_eq!(
            key("val/2011_09_26_drive_0002_sync_image_0000000005_image_03.png").as_deref(),
            Some("val/2011_09_26_drive_0002_sync_0000000005_image_03")
        );
        assert_eq!(key("0000000005.png"), None);
        assert_eq!(key("rgb_00005.png"), None);
        assert_eq!(key("x_image_000000005_image_02.png"), None, "9-digit frame");
    }

    #[test]
    fn digits_in_stem() {
        assert_eq!(
            last_digits(Path::new("a/rgb_00012.png")).as_deref(),
            Some("00012")
        );
        assert_eq!(
            last_digits(Path::new("sync_depth_00012.png")).as_deref(),
            Some("00012")
        );
        assert_eq!(last_digits(Path::new("x2/frame.png")), None);
        assert_eq!(last_digits(Path::new("d0_v12b.npy")).as_deref(), Some("12"));
    }
}
