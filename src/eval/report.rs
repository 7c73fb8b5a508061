//! Evaluation results and their renderings: an aligned table for people,
//! JSON and per-image CSV for machines, and a per-scene summary (CSV or
//! Parquet through the `parquet` crate).
use crate::error::{Error, Result};
use crate::eval::kitti_devkit::SERVER_COLUMNS;
use crate::eval::metric_set::MetricSet;
use crate::eval::metrics::Metrics;
use crate::eval::request::Resolved;
use crate::eval::result::{Failure, ImageScore, ProtocolResult};
use crate::io::write_atomically;
use serde_json::{json, Value};
use std::collections::BTreeMap;
use std::io::Write;
use std::path::Path;

impl ProtocolResult {
    /// The JSON object of one protocol (the schema of `--json`).
    pub fn to_json(&self, failed: &[Failure]) -> Value {
        let c = &self.config;
        let set = c.protocol.metric_set;
        let failed: Vec<&Failure> = failed
            .iter()
            .filter(|f| f.protocol.as_deref().is_none_or(|p| p == c.protocol.name))
            .collect();
        let mut doc = json!({
            "protocol": c.protocol.name,
            "reference": c.protocol.reference,
            "dataset": c.dataset.name(),
            "split": c.split.name(),
            // min_depth: valid ground truth exceeds it; max_depth: the cap;
            // gt_cap: valid ground truth is below it (null: no cap); pred_clip:
            // the range the prediction is clipped to where the protocol clips.
            "min_depth": c.gt_min,
            "max_depth": finite_or_null(c.max_depth),
            "gt_cap": finite_or_null(c.gt_max),
            "pred_clip": [c.min_depth, finite_or_null(c.max_depth)],
            "scale": c.protocol.scaling.name(),
            "crop": c.crop.name(),
            "gt_window": c.window.name(),
            "resize": c.protocol.resize,
            "defaults_from": c.source,
            "images": self.images.len(),
            "valid_pixels": self.valid_pixels(),
            // NaN (the devkit's) as null, as serde_json writes a non-finite f64.
            "metrics": self.mean().map_or(Value::Null, |m| set.json(&m)),
            "failed": failed,
        });
        if let (MetricSet::KittiDevkit, Some(m), Value::Object(map)) = (set, self.mean(), &mut doc) {
            let v = m.values();
            let server: serde_json::Map<String, Value> = SERVER_COLUMNS
                .iter()
                .map(|(name, i, factor)| (name.to_string(), finite_or_null(v[*i] * factor)))
                .collect();
            map.insert("server".into(), Value::Object(server));
        }
        if let (Some(n), Value::Object(map)) = (c.alignment_max_res, &mut doc) {
            map.insert("alignment_max_res".into(), json!(n));
        }
        if let (false, Value::Object(map)) = (c.bands.is_empty(), &mut doc) {
            let bands: Vec<Value> = self
                .band_means()
                .iter()
                .enumerate()
                .map(|(k, b)| {
                    let mut band = json!({
                        "range": [b.range.0, b.range.1],
                        "images": b.images,
                        "valid_pixels": b.valid_pixels,
                        "metrics": b.metrics.as_ref().map_or(Value::Null, |m| set.json(m)),
                    });
                    if let (Some(ci), Value::Object(bm)) =
                        (self.ci.as_ref().and_then(|x| x.band_bounds.get(k)), &mut band)
                    {
                        let ci: serde_json::Map<String, Value> = set
                            .names()
                            .iter()
                            .zip(ci)
                            .map(|(m, (lo, hi))| {
                                (m.to_string(), json!([finite_or_null(*lo), finite_or_null(*hi)]))
                            })
                            .collect();
                        bm.insert("metrics_ci".into(), Value::Object(ci));
                    }
                    band
                })
                .collect();
            map.insert("bands".into(), json!(bands));
        }
        if let (Some(b), Value::Object(map)) = (&self.ci, &mut doc) {
            let ci: serde_json::Map<String, Value> = set
                .names()
                .iter()
                .zip(&b.bounds)
                .map(|(m, (lo, hi))| (m.to_string(), json!([lo, hi])))
                .collect();
            map.insert("metrics_ci".into(), Value::Object(ci));
            map.insert(
                "bootstrap".into(),
                json!({"n": b.replicates, "ci": b.ci, "seed": b.seed}),
            );
        }
        doc
    }
}

fn finite_or_null(v: f64) -> Value {
    if v.is_finite() {
        json!(v)
    } else {
        Value::Null
    }
}

/// The `--json` document: one protocol's object, or for several
/// `{"protocol": "all", ..., "results": [...], "failed": [...]}`.
pub fn json_document(results: &[ProtocolResult], failed: &[Failure]) -> Value {
    if results.iter().any(|r| r.set.is_some()) {
        return sets_document(results, failed);
    }
    if let [only] = results {
        return only.to_json(failed);
    }
    let first = &results[0].config;
    json!({
        "protocol": "all",
        "dataset": first.dataset.name(),
        "split": first.split.name(),
        "results": results.iter().map(|r| r.to_json(failed)).collect::<Vec<_>>(),
        "failed": failed,
    })
}

/// [`json_document`] of a request's results; with `--protocol all` (or
/// Python's `protocol="all"`) also `skipped`, the presets left out for want
/// of a configuration for the dataset.
pub fn request_document(resolved: &Resolved, results: &[ProtocolResult], failed: &[Failure]) -> Value {
    let mut doc = json_document(results, failed);
    if let (true, Value::Object(map)) = (resolved.all, &mut doc) {
        map.insert("skipped".into(), json!(resolved.skipped));
    }
    doc
}

/// Several prediction sets: `{"sets": [{"name": A, ...that set's document},
/// ...]}`, each set's document as [`json_document`] gives it for one set.
fn sets_document(results: &[ProtocolResult], failed: &[Failure]) -> Value {
    let mut names: Vec<&str> = Vec::new();
    for r in results {
        let name = r.set.as_deref().unwrap_or("");
        if !names.contains(&name) {
            names.push(name);
        }
    }
    let sets: Vec<Value> = names
        .iter()
        .map(|name| {
            let of_set = |set: &Option<String>| set.as_deref().unwrap_or("") == *name;
            let rs: Vec<ProtocolResult> = results
                .iter()
                .filter(|r| of_set(&r.set))
                .map(|r| ProtocolResult {
                    set: None,
                    ..r.clone()
                })
                .collect();
            let fs: Vec<Failure> = failed.iter().filter(|f| of_set(&f.set)).cloned().collect();
            let mut doc = json_document(&rs, &fs);
            if let Value::Object(map) = &mut doc {
                map.insert("name".into(), json!(name));
            }
            doc
        })
        .collect();
    json!({ "sets": sets })
}

/// Human table: one row per protocol (and prediction set), metrics to 4 decimals.
pub fn table(results: &[ProtocolResult]) -> String {
    let with_sets = results.iter().any(|r| r.set.is_some());
    let mut header = vec!["protocol", "scale", "crop", "cap_m", "images", "valid_px"];
    if with_sets {
        header.insert(0, "set");
    }
    header.extend(metric_set(results).names());
    let mut rows: Vec<Vec<String>> = vec![header.iter().map(|s| s.to_string()).collect()];
    for r in results {
        let c = &r.config;
        let mut row: Vec<String> = r.set.iter().cloned().collect();
        row.extend([
            c.protocol.name.to_string(),
            c.protocol.scaling.name().to_string(),
            c.crop.name().to_string(),
            caps(c),
            r.images.len().to_string(),
            r.valid_pixels().to_string(),
        ]);
        match (r.mean(), &r.ci) {
            (Some(m), Some(b)) => row.extend(
                m.values()
                    .iter()
                    .zip(&b.bounds)
                    .map(|(v, (lo, hi))| format!("{v:.4} [{lo:.4}, {hi:.4}]")),
            ),
            (Some(m), None) => row.extend(m.values().iter().map(|v| format!("{v:.4}"))),
            (None, _) => row.extend(std::iter::repeat_n("-".to_string(), 9)),
        }
        rows.push(row);
        // One row per depth band under its protocol: the band in the crop
        // column's place, its image count and pixels.
        for (k, band) in r.band_means().iter().enumerate() {
            let mut row: Vec<String> = r.set.iter().map(|_| String::new()).collect();
            row.extend([
                String::new(),
                String::new(),
                format!("gt in {}", band_name(band.range)),
                String::new(),
                band.images.to_string(),
                band.valid_pixels.to_string(),
            ]);
            let bounds = r.ci.as_ref().and_then(|b| b.band_bounds.get(k));
            match (&band.metrics, bounds) {
                (Some(m), Some(b)) => row.extend(
                    m.values()
                        .iter()
                        .zip(b)
                        .map(|(v, (lo, hi))| format!("{v:.4} [{lo:.4}, {hi:.4}]")),
                ),
                (Some(m), None) => row.extend(m.values().iter().map(|v| format!("{v:.4}"))),
                (None, _) => row.extend(std::iter::repeat_n("-".to_string(), 9)),
            }
            rows.push(row);
        }
    }
    align(&rows, if with_sets { 4 } else { 3 })
}

/// A band as people read it: `[0, 5) m`.
pub fn band_name((a, b): (f64, f64)) -> String {
    format!("[{a}, {b}) m")
}

/// A band as a column suffix: `0-5`.
pub fn band_key((a, b): (f64, f64)) -> String {
    format!("{a}-{b}")
}

/// The metrics of a run: every protocol of one run reports the same set
/// (`--protocol all` runs the papers' presets only).
pub fn metric_set(results: &[ProtocolResult]) -> MetricSet {
    results
        .first()
        .map_or(MetricSet::Eigen, |r| r.config.protocol.metric_set)
}

/// The caps for the table: `1e-3-80`, plus the ground-truth range where it differs.
fn caps(c: &crate::eval::protocol::EvalConfig) -> String {
    let mut s = format!("{}-{}", c.min_depth, c.max_depth);
    if (c.gt_min, c.gt_max) != (c.min_depth, c.max_depth) {
        s += &format!(" (gt {}-{})", c.gt_min, c.gt_max);
    }
    s
}

/// A people's table: columns before `text_columns` left-aligned, the numbers
/// right-aligned, two spaces apart (every table the commands print).
pub fn align(rows: &[Vec<String>], text_columns: usize) -> String {
    let ncol = rows[0].len();
    let width: Vec<usize> = (0..ncol)
        .map(|i| rows.iter().map(|r| r[i].chars().count()).max().unwrap_or(0))
        .collect();
    let mut out = String::new();
    for row in rows {
        let cells: Vec<String> = row
            .iter()
            .enumerate()
            .map(|(i, cell)| {
                if i < text_columns {
                    format!("{cell:<w$}", w = width[i])
                } else {
                    format!("{cell:>w$}", w = width[i])
                }
            })
            .collect();
        out.push_str(cells.join("  ").trim_end());
        out.push('\n');
    }
    out
}

/// One CSV row per (protocol, image), full precision; `-` writes to stdout.
pub fn write_per_image_csv(path: &Path, results: &[ProtocolResult]) -> Result<()> {
    if crate::io::is_stdio(path) {
        return per_image_rows(&mut std::io::stdout().lock(), results).map_err(|e| Error::io("<stdout>", e));
    }
    write_atomically(path, |out| per_image_rows(out, results))
}

fn per_image_rows(out: &mut dyn Write, results: &[ProtocolResult]) -> std::io::Result<()> {
    {
        let mut w = csv::Writer::from_writer(out);
        let with_sets = results.iter().any(|r| r.set.is_some());
        let mut header = vec!["id", "protocol", "valid_pixels"];
        if with_sets {
            header.insert(0, "set");
        }
        let names = metric_set(results).names();
        header.extend(names);
        // Per band: its valid pixels and metrics, `name@a-b` (empty where the
        // image has no pixel in the band).
        let bands = results.first().map_or(&[][..], |r| &r.config.bands[..]);
        let band_columns: Vec<String> = bands
            .iter()
            .flat_map(|&b| {
                let key = band_key(b);
                std::iter::once(format!("valid_pixels@{key}"))
                    .chain(names.iter().map(move |n| format!("{n}@{key}")))
            })
            .collect();
        header.extend(band_columns.iter().map(String::as_str));
        w.write_record(&header)?;
        for r in results {
            for (id, s) in &r.images {
                let mut rec: Vec<String> = r.set.iter().cloned().collect();
                rec.extend([
                    id.clone(),
                    r.config.protocol.name.to_string(),
                    s.valid_pixels.to_string(),
                ]);
                rec.extend(s.metrics.values().iter().map(|v| v.to_string()));
                for k in 0..bands.len() {
                    match s.bands.get(k).and_then(Option::as_ref) {
                        Some(b) => {
                            rec.push(b.valid_pixels.to_string());
                            rec.extend(b.metrics.values().iter().map(|v| v.to_string()));
                        }
                        None => rec.extend(std::iter::repeat_n(String::new(), 10)),
                    }
                }
                w.write_record(&rec)?;
            }
        }
        w.flush()
    }
}

/// Per-scene means (scene = first path component of the id), per protocol.
#[derive(Clone, Debug, PartialEq)]
pub struct SceneRow {
    /// The prediction set, when `eval` scores several.
    pub set: Option<String>,
    pub protocol: String,
    pub scene: String,
    pub images: usize,
    pub valid_pixels: usize,
    pub metrics: Metrics,
}

pub fn scene_summary(results: &[ProtocolResult]) -> Vec<SceneRow> {
    let mut rows = Vec::new();
    for r in results {
        let mut groups: BTreeMap<&str, Vec<&ImageScore>> = BTreeMap::new();
        for (id, s) in &r.images {
            let scene = id.split_once('/').map_or("", |(scene, _)| scene);
            groups.entry(scene).or_default().push(s);
        }
        for (scene, scores) in groups {
            rows.push(SceneRow {
                set: r.set.clone(),
                protocol: r.config.protocol.name.to_string(),
                scene: if scene.is_empty() {
                    "(root)".into()
                } else {
                    scene.to_string()
                },
                images: scores.len(),
                valid_pixels: scores.iter().map(|s| s.valid_pixels).sum(),
                metrics: r
                    .config
                    .protocol
                    .metric_set
                    .mean(scores.iter().map(|s| &s.metrics))
                    .unwrap_or_default(),
            });
        }
    }
    rows
}

/// Writes the per-scene summary as `.csv` or `.parquet` (by extension).
pub fn write_summary(path: &Path, results: &[ProtocolResult]) -> Result<()> {
    let rows = scene_summary(results);
    let names = metric_set(results).names();
    let ext = path
        .extension()
        .and_then(|e| e.to_str())
        .map(|e| e.to_ascii_lowercase());
    match ext.as_deref() {
        Some("csv") => write_atomically(path, |out| {
            let mut w = csv::Writer::from_writer(out);
            let with_sets = rows.iter().any(|r| r.set.is_some());
            let mut header = vec!["protocol", "scene", "images", "valid_pixels"];
            if with_sets {
                header.insert(0, "set");
            }
            header.extend(names);
            w.write_record(&header)?;
            for r in &rows {
                let mut rec: Vec<String> = r.set.iter().cloned().collect();
                rec.extend([
                    r.protocol.clone(),
                    r.scene.clone(),
                    r.images.to_string(),
                    r.valid_pixels.to_string(),
                ]);
                rec.extend(r.metrics.values().iter().map(|v| v.to_string()));
                w.write_record(&rec)?;
            }
            w.flush()
        }),
        Some("parquet") => write_parquet(path, &rows, names),
        _ => Err(Error::format(
            path,
            "--summary needs a .csv or .parquet file name",
        )),
    }
}

/// The summary as Parquet, through the `parquet` crate's column writers (no Arrow):
/// strings as UTF-8 byte arrays, counts as unsigned 64-bit integers, metrics as
/// doubles, one row group, gzip pages (the flate2 the project already builds).
fn write_parquet(path: &Path, rows: &[SceneRow], names: [&str; 9]) -> Result<()> {
    use parquet::basic::{Compression, GzipLevel};
    use parquet::data_type::{ByteArray, ByteArrayType, DoubleType, Int64Type};
    use parquet::file::properties::WriterProperties;
    use parquet::file::writer::SerializedFileWriter;
    use parquet::schema::parser::parse_message_type;

    enum Values {
        Text(Vec<ByteArray>),
        Count(Vec<i64>),
        Metric(Vec<f64>),
    }
    let text =
        |f: &dyn Fn(&SceneRow) -> &str| Values::Text(rows.iter().map(|r| ByteArray::from(f(r))).collect());
    let mut columns: Vec<(String, Values)> = Vec::new();
    if rows.iter().any(|r| r.set.is_some()) {
        columns.push(("set".into(), text(&|r| r.set.as_deref().unwrap_or(""))));
    }
    columns.push(("protocol".into(), text(&|r| r.protocol.as_str())));
    columns.push(("scene".into(), text(&|r| r.scene.as_str())));
    columns.push((
        "images".into(),
        Values::Count(rows.iter().map(|r| r.images as i64).collect()),
    ));
    columns.push((
        "valid_pixels".into(),
        Values::Count(rows.iter().map(|r| r.valid_pixels as i64).collect()),
    ));
    for (i, name) in names.iter().enumerate() {
        columns.push((
            (*name).to_string(),
            Values::Metric(rows.iter().map(|r| r.metrics.values()[i]).collect()),
        ));
    }
    let fields: Vec<String> = columns
        .iter()
        .map(|(name, v)| match v {
            Values::Text(_) => format!("REQUIRED BYTE_ARRAY {name} (STRING);"),
            Values::Count(_) => format!("REQUIRED INT64 {name} (INTEGER(64,false));"),
            Values::Metric(_) => format!("REQUIRED DOUBLE {name};"),
        })
        .collect();
    let schema = parse_message_type(&format!("message summary {{ {} }}", fields.join(" ")))
        .map_err(|e| Error::Invalid(format!("summary schema: {e}")))?;
    let props = WriterProperties::builder()
        .set_compression(Compression::GZIP(GzipLevel::default()))
        .set_created_by(format!("p3d-tools {}", env!("CARGO_PKG_VERSION")))
        .build();

    let mut err = None;
    write_atomically(path, |out| {
        let written = (|| -> parquet::errors::Result<()> {
            let mut file = SerializedFileWriter::new(out, schema.into(), props.into())?;
            let mut group = file.next_row_group()?;
            for (_, values) in &columns {
                let mut col = group.next_column()?.expect("one writer per schema column");
                match values {
                    Values::Text(v) => col.typed::<ByteArrayType>().write_batch(v, None, None)?,
                    Values::Count(v) => col.typed::<Int64Type>().write_batch(v, None, None)?,
                    Values::Metric(v) => col.typed::<DoubleType>().write_batch(v, None, None)?,
                };
                col.close()?;
            }
            group.close()?;
            file.close()?;
            Ok(())
        })();
        written.map_err(|e| {
            err = Some(e.to_string());
            std::io::Error::other("parquet")
        })
    })
    .map_err(|e| match err {
        Some(msg) => Error::format(path, format!("writing Parquet: {msg}")),
        None => e,
    })
}

/// Writes `--json` to a file (atomically) or to stdout for `-`.
pub fn write_json(target: &str, doc: &Value) -> Result<()> {
    let text = serde_json::to_string_pretty(doc).expect("JSON of plain values");
    if target == "-" {
        let mut out = std::io::stdout().lock();
        writeln!(out, "{text}").map_err(|e| Error::io("<stdout>", e))
    } else {
        write_atomically(Path::new(target), |f| writeln!(f, "{text}"))
    }
}
