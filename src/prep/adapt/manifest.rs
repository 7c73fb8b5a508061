//! Reading the adapt layout's `manifest.csv` (written by [`super::run`]): what
//! `pointcloud --manifest` and other consumers of an adapted set read back.
use crate::depth::resize::Intrinsics;
use crate::error::{Error, Result};
use std::path::{Path, PathBuf};

/// One row of an adapt-layout `manifest.csv`
/// (`id,rgb,depth,fx,fy,cx,cy,depth_scale,max_depth,source`), with its paths
/// resolved against the CSV's folder.
#[derive(Clone, Debug, PartialEq)]
pub struct ManifestRow {
    pub id: String,
    pub rgb: PathBuf,
    pub depth: PathBuf,
    pub intrinsics: Intrinsics,
    /// PNG values per metre for this frame, if the manifest gives one.
    pub depth_scale: Option<f32>,
    /// The dataset's depth cap, if the manifest gives one.
    pub max_depth: Option<f32>,
}

/// Reads a manifest CSV. Required columns: `id, rgb, depth, fx, fy, cx, cy`;
/// `depth_scale` and `max_depth` are used when present and non-empty; other
/// columns (`source`, ...) are ignored. Errors name the file and the line.
pub fn read_manifest(path: &Path) -> Result<Vec<ManifestRow>> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    let base = path.parent().unwrap_or(Path::new(""));
    let mut rdr = csv::ReaderBuilder::new()
        .trim(csv::Trim::All)
        .from_reader(text.as_bytes());
    let headers = rdr
        .headers()
        .map_err(|e| Error::format(path, e.to_string()))?
        .clone();
    let col = |n: &str| headers.iter().position(|h| h == n);
    let mut required = Vec::new();
    for name in ["id", "rgb", "depth", "fx", "fy", "cx", "cy"] {
        match col(name) {
            Some(i) => required.push(i),
            None => {
                return Err(Error::format(
                    path,
                    format!("a manifest needs the columns id,rgb,depth,fx,fy,cx,cy; `{name}` is missing"),
                ))
            }
        }
    }
    let (ci_scale, ci_max) = (col("depth_scale"), col("max_depth"));
    let mut rows = Vec::new();
    for (n, rec) in rdr.records().enumerate() {
        let line = n + 2;
        let rec = rec.map_err(|e| Error::format(path, format!("line {line}: {e}")))?;
        let get = |i: usize| rec.get(i).unwrap_or("");
        let num = |name: &str, i: usize| -> Result<f64> {
            get(i).parse::<f64>().map_err(|_| {
                Error::format(path, format!("line {line}: {name} is not a number: {:?}", get(i)))
            })
        };
        let opt = |name: &str, ci: Option<usize>| -> Result<Option<f32>> {
            match ci.map(get).filter(|s| !s.is_empty()) {
                None => Ok(None),
                Some(s) => s
                    .parse::<f32>()
                    .map(Some)
                    .map_err(|_| Error::format(path, format!("line {line}: {name} is not a number: {s:?}"))),
            }
        };
        rows.push(ManifestRow {
            id: get(required[0]).to_string(),
            rgb: base.join(get(required[1])),
            depth: base.join(get(required[2])),
            intrinsics: Intrinsics {
                fx: num("fx", required[3])?,
                fy: num("fy", required[4])?,
                cx: num("cx", required[5])?,
                cy: num("cy", required[6])?,
            },
            depth_scale: opt("depth_scale", ci_scale)?,
            max_depth: opt("max_depth", ci_max)?,
        });
    }
    Ok(rows)
}
