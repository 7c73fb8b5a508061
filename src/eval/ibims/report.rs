//! The iBims-1 results as people and machines read them: a table with one
//! row per metric, the `--json` document (the script's names), one CSV row per
//! image (`--per-image`) and one per plane (`--per-plane`).
use super::dataset::{SetResult, PROTOCOL};
use super::{IbimsResult, IMAGE_NAMES, NAMES, UNITS};
use crate::error::{Error, Result};
use crate::eval::result::Failure;
use crate::io::write_atomically;
use serde_json::{json, Value};
use std::io::Write;
use std::path::Path;

/// Where the protocol's arithmetic comes from.
pub const REFERENCE: &str = "Ibims Evaluation Script v0.9 (Koch et al., evaluate_ibims.py + \
     evaluate_ibims_error_metrics.py, 2018-11-01)";

/// The percentile bootstrap interval of each of the 14 figures: images
/// resampled with replacement, each replicate's figures computed as the
/// script computes them (per-image nanmean, planes pooled over the drawn
/// images, so a plane follows its image).
#[derive(Clone, Debug, PartialEq)]
pub struct IbimsBootstrap {
    pub replicates: usize,
    pub ci: f64,
    pub seed: u64,
    pub bounds: [(f64, f64); 14],
}

impl IbimsResult {
    pub fn bootstrap(&self, replicates: usize, ci: f64, seed: u64) -> Option<IbimsBootstrap> {
        if self.images.is_empty() {
            return None;
        }
        let bounds = crate::eval::stats::bootstrap_ci(self.images.len(), replicates, ci, seed, |drawn| {
            self.mean_of(drawn)
        });
        Some(IbimsBootstrap {
            replicates,
            ci,
            seed,
            bounds,
        })
    }

    /// Which dtypes the images were scored in ("float32", "float64" or "mixed").
    pub fn work_dtype(&self) -> &'static str {
        let mut kinds = self.images.iter().map(|(_, s)| s.work_dtype);
        match kinds.next() {
            None => "none",
            Some(first) if kinds.all(|k| k == first) => first,
            Some(_) => "mixed",
        }
    }

    /// The JSON object of one set (the schema of `--json`).
    pub fn to_json(&self, failed: &[Failure], ci: Option<&IbimsBootstrap>) -> Value {
        let mean = self.mean();
        let metrics: serde_json::Map<String, Value> = NAMES
            .iter()
            .zip(mean)
            .map(|(n, v)| (n.to_string(), number(v)))
            .collect();
        let units: serde_json::Map<String, Value> = NAMES
            .iter()
            .zip(UNITS)
            .map(|(n, u)| (n.to_string(), json!(u)))
            .collect();
        let mut doc = json!({
            "protocol": PROTOCOL,
            "reference": REFERENCE,
            "dataset": "ibims",
            "work_dtype": self.work_dtype(),
            "images": self.images.len(),
            "planes": self.planes(),
            "planes_scored": self.images.iter().flat_map(|(_, s)| &s.planes).filter(|p| !p.pe_fla.is_nan()).count(),
            "valid_pixels": self.valid_pixels(),
            "metrics": metrics,
            "units": units,
            "failed": failed,
        });
        if let (Some(b), Value::Object(map)) = (ci, &mut doc) {
            let bounds: serde_json::Map<String, Value> = NAMES
                .iter()
                .zip(&b.bounds)
                .map(|(n, (lo, hi))| (n.to_string(), json!([number(*lo), number(*hi)])))
                .collect();
            map.insert("metrics_ci".into(), Value::Object(bounds));
            map.insert(
                "bootstrap".into(),
                json!({"n": b.replicates, "ci": b.ci, "seed": b.seed}),
            );
        }
        doc
    }
}

/// A finite number, or null for NaN (the script's nan).
fn number(v: f64) -> Value {
    if v.is_finite() {
        json!(v)
    } else {
        Value::Null
    }
}

/// The `--json` document: one set's object, or `{"sets": [{"name", ...}]}`.
pub fn json_document(sets: &[SetResult], failed: &[Failure], ci: &[Option<IbimsBootstrap>]) -> Value {
    let of_set = |name: &Option<String>| -> Vec<Failure> {
        failed.iter().filter(|f| &f.set == name).cloned().collect()
    };
    if let [only] = sets {
        if only.name.is_none() {
            return only.result.to_json(failed, ci[0].as_ref());
        }
    }
    let docs: Vec<Value> = sets
        .iter()
        .zip(ci)
        .map(|(s, b)| {
            let mut doc = s.result.to_json(&of_set(&s.name), b.as_ref());
            if let Value::Object(map) = &mut doc {
                map.insert("name".into(), json!(s.name));
            }
            doc
        })
        .collect();
    json!({ "sets": docs })
}

/// The people's table: one row per metric (its printed name and unit), one
/// column per set, with the interval under `--bootstrap`. Values as the script
/// prints them: the shortest text that reads back to the value (float32 for
/// the per-image figures, float64 for the pooled plane errors), so the digits
/// can be set beside the script's own printout.
pub fn table(sets: &[SetResult], ci: &[Option<IbimsBootstrap>]) -> String {
    let means: Vec<[f64; 14]> = sets.iter().map(|s| s.result.mean()).collect();
    let mut grid: Vec<Vec<String>> = Vec::new();
    let mut header = vec!["metric".to_string(), "unit".to_string()];
    for (s, b) in sets.iter().zip(ci) {
        header.push(s.name.clone().unwrap_or_else(|| "value".into()));
        if let Some(b) = b {
            header.push(format!("{}% interval", b.ci));
        }
    }
    grid.push(header);
    for (k, name) in NAMES.iter().enumerate() {
        let per_image = !name.starts_with("pe_");
        let num = |v: f64| {
            if v.is_nan() {
                "nan".to_string()
            } else if per_image {
                (v as f32).to_string()
            } else {
                v.to_string()
            }
        };
        let mut row = vec![name.to_string(), UNITS[k].to_string()];
        for (m, b) in means.iter().zip(ci) {
            row.push(num(m[k]));
            if let Some(b) = b {
                let (lo, hi) = b.bounds[k];
                row.push(format!("[{}, {}]", num(lo), num(hi)));
            }
        }
        grid.push(row);
    }
    crate::eval::report::align(&grid, 2)
}

fn csv_to(path: &Path, rows: impl FnOnce(&mut csv::Writer<&mut dyn Write>) -> csv::Result<()>) -> Result<()> {
    let write = |out: &mut dyn Write| -> std::io::Result<()> {
        let mut w = csv::Writer::from_writer(out);
        rows(&mut w).map_err(std::io::Error::other)?;
        w.flush()
    };
    if crate::io::is_stdio(path) {
        return write(&mut std::io::stdout().lock()).map_err(|e| Error::io("<stdout>", e));
    }
    write_atomically(path, |out| write(out))
}

/// Full precision of a float32 per-image value ("nan" for NaN), as the
/// shortest text that reads back to the same float32.
fn f32_text(v: f32) -> String {
    if v.is_nan() {
        "nan".into()
    } else {
        v.to_string()
    }
}

/// One row per (set, image): valid pixels, work dtype, Canny edge pixels and
/// the 12 per-image values, named as the script names them.
pub fn write_per_image_csv(path: &Path, sets: &[SetResult]) -> Result<()> {
    let with_sets = sets.iter().any(|s| s.name.is_some());
    csv_to(path, |w| {
        let mut header: Vec<&str> = Vec::new();
        if with_sets {
            header.push("set");
        }
        header.extend(["image", "valid_pixels", "work_dtype", "canny_edges"]);
        header.extend(IMAGE_NAMES);
        w.write_record(&header)?;
        for s in sets {
            for (id, score) in &s.result.images {
                let mut rec: Vec<String> = s.name.iter().cloned().collect();
                rec.extend([
                    id.clone(),
                    score.valid_pixels.to_string(),
                    score.work_dtype.into(),
                    score.canny_edges.to_string(),
                ]);
                rec.extend(score.values.iter().map(|&v| f32_text(v)));
                w.write_record(&rec)?;
            }
        }
        Ok(())
    })
}

/// One row per (set, image, plane) in the script's order: the plane's kind,
/// label, valid pixels and its two errors ("nan" under the 5 % rule).
pub fn write_per_plane_csv(path: &Path, sets: &[SetResult]) -> Result<()> {
    let with_sets = sets.iter().any(|s| s.name.is_some());
    csv_to(path, |w| {
        let mut header: Vec<&str> = Vec::new();
        if with_sets {
            header.push("set");
        }
        header.extend(["image", "kind", "label", "valid_pixels", "pe_fla", "pe_ori"]);
        w.write_record(&header)?;
        let text = |v: f64| {
            if v.is_nan() {
                "nan".to_string()
            } else {
                v.to_string()
            }
        };
        for s in sets {
            for (id, score) in &s.result.images {
                for p in &score.planes {
                    let mut rec: Vec<String> = s.name.iter().cloned().collect();
                    rec.extend([
                        id.clone(),
                        p.kind.name().into(),
                        p.label.to_string(),
                        p.valid_pixels.to_string(),
                        text(p.pe_fla),
                        text(p.pe_ori),
                    ]);
                    w.write_record(&rec)?;
                }
            }
        }
        Ok(())
    })
}
