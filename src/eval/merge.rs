//! Per-image scores as a set keyed by image id, so that results computed in
//! pieces (torch.distributed ranks, Slurm array tasks, Python `Evaluator`s)
//! merge into exactly the document one run over all images gives.
//!
//! Why a set and not a list: the dataset figure is a float sum, and a float
//! sum depends on its order. Keeping the scores in id order (the order the
//! CLI's pairing sorts them in) makes the mean a function of the set of
//! (id, score) alone, whatever order the pieces arrived in. A
//! `DistributedSampler` pads the last batch by repeating images, so the same
//! id may arrive twice: counted once when its scores are the same bits,
//! refused when they differ (two different images under one name, or two
//! different settings).
//!
//! The same logic serves both front ends: Python's `Evaluator.merge` and its
//! state (`to_bytes`/`from_bytes`), and `eval --from-scores` (the per-image
//! CSVs of several shards, [`read_per_image_csv`]).
use crate::error::{Error, Result};
use crate::eval::metrics::Metrics;
use crate::eval::protocol::EvalConfig;
use crate::eval::result::{BandScore, ImageScore, ProtocolResult};
use std::collections::BTreeMap;
use std::path::Path;

/// One score per config, for every image id.
#[derive(Clone, Debug, Default)]
pub struct ScoreSet {
    /// How many configs each image carries a score for (`--protocol all`: several).
    configs: usize,
    /// Sorted by id (byte order, as `pairs` sorts), which is the summation order.
    images: BTreeMap<String, Vec<ImageScore>>,
    /// How many insertions were duplicates with identical scores (the sampler's padding).
    duplicates: usize,
}

/// What [`ScoreSet::insert`] did with an id.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Inserted {
    New,
    /// The id was there with the same scores, bit for bit: counted once.
    Duplicate,
}

/// The same bits: NaN (the devkit's) equals NaN, 0.0 is not -0.0.
fn same_metrics(a: &Metrics, b: &Metrics) -> bool {
    a.values()
        .iter()
        .zip(b.values())
        .all(|(x, y)| x.to_bits() == y.to_bits())
}

fn same_option(a: Option<f64>, b: Option<f64>) -> bool {
    a.map(f64::to_bits) == b.map(f64::to_bits)
}

/// Whether two scores of one id are the same measurement: every figure a
/// report reads (metrics, pixel counts, bands, the scaling ratio, the scene
/// depth), compared as bits. A score read back from a CSV carries no ratio
/// or scene depth; those compare equal to anything absent.
pub fn same_score(a: &ImageScore, b: &ImageScore) -> bool {
    let opt = |x: Option<f64>, y: Option<f64>| x.is_none() || y.is_none() || same_option(x, y);
    a.valid_pixels == b.valid_pixels
        && same_metrics(&a.metrics, &b.metrics)
        && a.bands.len() == b.bands.len()
        && a.bands.iter().zip(&b.bands).all(|(x, y)| match (x, y) {
            (None, None) => true,
            (Some(x), Some(y)) => x.valid_pixels == y.valid_pixels && same_metrics(&x.metrics, &y.metrics),
            _ => false,
        })
        && opt(a.scale, b.scale)
        && opt(a.mean_gt_depth, b.mean_gt_depth)
}

impl ScoreSet {
    pub fn new(configs: usize) -> Self {
        ScoreSet {
            configs,
            ..Default::default()
        }
    }

    pub fn configs(&self) -> usize {
        self.configs
    }

    pub fn len(&self) -> usize {
        self.images.len()
    }

    pub fn is_empty(&self) -> bool {
        self.images.is_empty()
    }

    /// Identical duplicates seen so far (each counted once).
    pub fn duplicates(&self) -> usize {
        self.duplicates
    }

    pub fn contains(&self, id: &str) -> bool {
        self.images.contains_key(id)
    }

    /// (id, scores) in id order.
    pub fn iter(&self) -> impl Iterator<Item = (&String, &Vec<ImageScore>)> {
        self.images.iter()
    }

    /// Checks that `scores` may join under `id` (one per config; an id
    /// already here only with the same bits), without changing the set.
    pub fn check(&self, id: &str, scores: &[ImageScore]) -> Result<Inserted> {
        if scores.len() != self.configs {
            return Err(Error::Invalid(format!(
                "image {id}: {} score(s) for {} protocol(s)",
                scores.len(),
                self.configs
            )));
        }
        match self.images.get(id) {
            None => Ok(Inserted::New),
            Some(old) if old.iter().zip(scores).all(|(a, b)| same_score(a, b)) => Ok(Inserted::Duplicate),
            Some(old) => {
                let (a, b) = old
                    .iter()
                    .zip(scores)
                    .find(|(a, b)| !same_score(a, b))
                    .expect("a score differs");
                Err(Error::Invalid(format!(
                    "image {id} is given twice with different scores (abs_rel {} and {}, valid pixels {} and {}): \
                     two images share the id, or they were scored under different settings; a sampler's \
                     padding repeats an image with the same scores, which is counted once",
                    a.metrics.abs_rel, b.metrics.abs_rel, a.valid_pixels, b.valid_pixels
                )))
            }
        }
    }

    /// Adds one image's scores; see [`ScoreSet::check`].
    pub fn insert(&mut self, id: String, scores: Vec<ImageScore>) -> Result<Inserted> {
        let how = self.check(&id, &scores)?;
        match how {
            Inserted::New => {
                self.images.insert(id, scores);
            }
            Inserted::Duplicate => self.duplicates += 1,
        }
        Ok(how)
    }

    /// All of `other`'s images, or none of them if one conflicts (the error
    /// names it).
    pub fn merge(&mut self, other: &ScoreSet) -> Result<()> {
        if other.configs != self.configs {
            return Err(Error::Invalid(format!(
                "cannot merge scores of {} protocol(s) into scores of {}",
                other.configs, self.configs
            )));
        }
        for (id, s) in &other.images {
            self.check(id, s)?;
        }
        for (id, s) in &other.images {
            self.insert(id.clone(), s.clone())?;
        }
        self.duplicates += other.duplicates;
        Ok(())
    }

    /// One [`ProtocolResult`] per config, images in id order.
    pub fn results(&self, configs: &[EvalConfig]) -> Vec<ProtocolResult> {
        assert_eq!(configs.len(), self.configs, "one config per score");
        configs
            .iter()
            .enumerate()
            .map(|(k, c)| ProtocolResult {
                images: self
                    .images
                    .iter()
                    .map(|(id, s)| (id.clone(), s[k].clone()))
                    .collect(),
                ..ProtocolResult::new(c.clone())
            })
            .collect()
    }

    /// [`ScoreSet::results`] summed in the order of `ids` (a `--pairs` list's
    /// order, which the CLI keeps), every id of the set exactly once: a
    /// merge then gives the bits of one run over that list.
    pub fn results_in(&self, configs: &[EvalConfig], ids: &[&str]) -> Result<Vec<ProtocolResult>> {
        assert_eq!(configs.len(), self.configs, "one config per score");
        let mut order = Vec::with_capacity(ids.len());
        let mut seen = std::collections::HashSet::new();
        for id in ids {
            let s = self
                .images
                .get(*id)
                .ok_or_else(|| Error::Invalid(format!("image {id} has no scores")))?;
            if seen.insert(*id) {
                order.push((*id, s));
            }
        }
        if let Some(extra) = self.images.keys().find(|k| !seen.contains(k.as_str())) {
            return Err(Error::Invalid(format!(
                "image {extra} has scores but is not in the pairing ({} more such)",
                self.images.len() - seen.len() - 1
            )));
        }
        Ok(configs
            .iter()
            .enumerate()
            .map(|(k, c)| ProtocolResult {
                images: order
                    .iter()
                    .map(|(id, s)| (id.to_string(), s[k].clone()))
                    .collect(),
                ..ProtocolResult::new(c.clone())
            })
            .collect())
    }

    /// The compact state for transport between processes: every field a
    /// score carries, floats as their bits (little-endian), so that
    /// [`ScoreSet::from_bytes`] gives back the same set bit for bit.
    pub fn to_bytes(&self) -> Vec<u8> {
        let mut w = Vec::with_capacity(16 + self.images.len() * self.configs * 112);
        w.extend_from_slice(MAGIC);
        put_u64(&mut w, self.configs as u64);
        put_u64(&mut w, self.images.len() as u64);
        put_u64(&mut w, self.duplicates as u64);
        for (id, scores) in &self.images {
            put_str(&mut w, id);
            for s in scores {
                put_u64(&mut w, s.valid_pixels as u64);
                s.metrics.values().iter().for_each(|v| put_f64(&mut w, *v));
                put_u64(&mut w, s.bands.len() as u64);
                for b in &s.bands {
                    match b {
                        None => w.push(0),
                        Some(b) => {
                            w.push(1);
                            put_u64(&mut w, b.valid_pixels as u64);
                            b.metrics.values().iter().for_each(|v| put_f64(&mut w, *v));
                        }
                    }
                }
                put_opt_f64(&mut w, s.scale);
                put_opt_f64(&mut w, s.mean_gt_depth);
                put_u64(&mut w, s.gt_size.0 as u64);
                put_u64(&mut w, s.gt_size.1 as u64);
                match s.resized_from {
                    None => w.push(0),
                    Some((h, wd)) => {
                        w.push(1);
                        put_u64(&mut w, h as u64);
                        put_u64(&mut w, wd as u64);
                    }
                }
                w.push(s.crop_off_size as u8);
                match &s.nan_reason {
                    None => w.push(0),
                    Some(r) => {
                        w.push(1);
                        put_str(&mut w, r);
                    }
                }
            }
        }
        w
    }

    /// Reads [`ScoreSet::to_bytes`]'s state. Every count is checked against
    /// the bytes left before anything is allocated for it; `what` names the
    /// source in the error.
    pub fn from_bytes(bytes: &[u8], what: &str) -> Result<Self> {
        let bad = |why: &str| Error::Invalid(format!("{what}: not a p3d-tools score state ({why})"));
        let mut r = Reader { bytes, at: 0 };
        if r.take(MAGIC.len()).ok_or_else(|| bad("too short"))? != MAGIC {
            return Err(bad("wrong header"));
        }
        let configs = r.count(1).ok_or_else(|| bad("truncated"))?;
        // An image holds at least its id's length and per config 90 bytes.
        let n = r
            .count(8 + 90 * configs.max(1))
            .ok_or_else(|| bad("image count past the end"))?;
        let duplicates = r.u64().ok_or_else(|| bad("truncated"))? as usize;
        let mut set = ScoreSet::new(configs);
        set.duplicates = duplicates;
        for _ in 0..n {
            let id = r.string().ok_or_else(|| bad("truncated id"))?;
            let mut scores = Vec::with_capacity(configs);
            for _ in 0..configs {
                scores.push(
                    r.score()
                        .ok_or_else(|| bad(&format!("truncated score of image {id}")))?,
                );
            }
            // The writer's id order, strictly: one byte form per set (a
            // repeated id is refused here too).
            if set.images.keys().next_back().is_some_and(|last| *last >= id) {
                return Err(bad(&format!("image {id} out of order or twice")));
            }
            set.images.insert(id, scores);
        }
        if r.at != bytes.len() {
            return Err(bad("bytes after the end"));
        }
        Ok(set)
    }
}

const MAGIC: &[u8] = b"p3d-scores-v1\n";

fn put_u64(w: &mut Vec<u8>, v: u64) {
    w.extend_from_slice(&v.to_le_bytes());
}
fn put_f64(w: &mut Vec<u8>, v: f64) {
    put_u64(w, v.to_bits());
}
fn put_opt_f64(w: &mut Vec<u8>, v: Option<f64>) {
    match v {
        None => w.push(0),
        Some(v) => {
            w.push(1);
            put_f64(w, v);
        }
    }
}
fn put_str(w: &mut Vec<u8>, s: &str) {
    put_u64(w, s.len() as u64);
    w.extend_from_slice(s.as_bytes());
}

struct Reader<'a> {
    bytes: &'a [u8],
    at: usize,
}

impl<'a> Reader<'a> {
    fn take(&mut self, n: usize) -> Option<&'a [u8]> {
        let end = self.at.checked_add(n)?;
        let s = self.bytes.get(self.at..end)?;
        self.at = end;
        Some(s)
    }
    fn u8(&mut self) -> Option<u8> {
        Some(self.take(1)?[0])
    }
    fn u64(&mut self) -> Option<u64> {
        Some(u64::from_le_bytes(self.take(8)?.try_into().ok()?))
    }
    fn f64(&mut self) -> Option<f64> {
        Some(f64::from_bits(self.u64()?))
    }
    /// A count of items of at least `each` bytes, refused if they cannot fit.
    fn count(&mut self, each: usize) -> Option<usize> {
        let n = usize::try_from(self.u64()?).ok()?;
        (n.checked_mul(each)? <= self.bytes.len() - self.at).then_some(n)
    }
    fn string(&mut self) -> Option<String> {
        let n = self.count(1)?;
        String::from_utf8(self.take(n)?.to_vec()).ok()
    }
    fn flag(&mut self) -> Option<bool> {
        match self.u8()? {
            0 => Some(false),
            1 => Some(true),
            _ => None,
        }
    }
    fn metrics(&mut self) -> Option<Metrics> {
        let mut v = [0.0; 9];
        for x in &mut v {
            *x = self.f64()?;
        }
        Some(Metrics::from_values(v))
    }
    fn opt_f64(&mut self) -> Option<Option<f64>> {
        Some(if self.flag()? { Some(self.f64()?) } else { None })
    }
    fn score(&mut self) -> Option<ImageScore> {
        let valid_pixels = self.u64()? as usize;
        let metrics = self.metrics()?;
        // At least a byte a band was checked; grown as read, not reserved
        // (a band takes 80 bytes in memory).
        let nb = self.count(1)?;
        let mut bands = Vec::new();
        for _ in 0..nb {
            bands.push(if self.flag()? {
                Some(BandScore {
                    valid_pixels: self.u64()? as usize,
                    metrics: self.metrics()?,
                })
            } else {
                None
            });
        }
        let scale = self.opt_f64()?;
        let mean_gt_depth = self.opt_f64()?;
        let gt_size = (self.u64()? as usize, self.u64()? as usize);
        let resized_from = if self.flag()? {
            Some((self.u64()? as usize, self.u64()? as usize))
        } else {
            None
        };
        let crop_off_size = self.flag()?;
        let nan_reason = if self.flag()? { Some(self.string()?) } else { None };
        Some(ImageScore {
            valid_pixels,
            metrics,
            resized_from,
            crop_off_size,
            gt_size,
            nan_reason,
            mean_gt_depth,
            bands,
            scale,
        })
    }
}

/// Reads `eval --per-image` CSVs (one per shard) back into one set for
/// `configs`, as written by [`crate::eval::report::write_per_image_csv`]
/// (floats in Rust's shortest round-trip form, so they read back to the same
/// bits). The header must carry the configs' metric names and bands; every
/// row's protocol must be one of the configs; an id in two files, or twice
/// in one, is an error naming the files and the id.
pub fn read_per_image_csv(paths: &[&Path], configs: &[EvalConfig]) -> Result<ScoreSet> {
    let names = configs[0].protocol.metric_set.names();
    let bands = &configs[0].bands;
    let mut expected: Vec<String> = vec!["id".into(), "protocol".into(), "valid_pixels".into()];
    expected.extend(names.iter().map(|n| n.to_string()));
    for &b in bands {
        let key = crate::eval::report::band_key(b);
        expected.push(format!("valid_pixels@{key}"));
        expected.extend(names.iter().map(|n| format!("{n}@{key}")));
    }
    // id -> (file it came from, one score slot per config)
    let mut rows: BTreeMap<String, (usize, Vec<Option<ImageScore>>)> = BTreeMap::new();
    let mut set = ScoreSet::new(configs.len());
    for (f, path) in paths.iter().enumerate() {
        let file = std::fs::File::open(path).map_err(|e| Error::io(path, e))?;
        let mut r = csv::Reader::from_reader(std::io::BufReader::new(file));
        let header: Vec<String> = r
            .headers()
            .map_err(|e| Error::format(path, format!("reading the CSV header: {e}")))?
            .iter()
            .map(str::to_string)
            .collect();
        if header != expected {
            return Err(Error::format(
                path,
                format!(
                    "not a per-image CSV of these settings: its columns are {} but --per-image writes {} \
                     (give the --dataset, --protocol and --depth-bands the shards were scored with)",
                    header.join(","),
                    expected.join(",")
                ),
            ));
        }
        let mut in_this_file: BTreeMap<(String, String), ()> = BTreeMap::new();
        for (line, rec) in r.records().enumerate() {
            let line = line + 2;
            let rec = rec.map_err(|e| Error::format(path, format!("line {line}: {e}")))?;
            let bad = |why: String| Error::format(path, format!("line {line}: {why}"));
            let field = |k: usize| rec.get(k).unwrap_or("");
            let (id, protocol) = (field(0).to_string(), field(1));
            let k = configs
                .iter()
                .position(|c| c.protocol.name == protocol)
                .ok_or_else(|| {
                    bad(format!(
                        "protocol {protocol:?} is not among the ones asked for ({})",
                        configs
                            .iter()
                            .map(|c| c.protocol.name)
                            .collect::<Vec<_>>()
                            .join(", ")
                    ))
                })?;
            if in_this_file
                .insert((id.clone(), protocol.to_string()), ())
                .is_some()
            {
                return Err(bad(format!("image {id} ({protocol}) appears twice in this file")));
            }
            let count = |k: usize| -> Result<usize> {
                field(k).parse().map_err(|_| {
                    bad(format!(
                        "column {}: {:?} is not a pixel count",
                        expected[k],
                        field(k)
                    ))
                })
            };
            let metrics_at = |at: usize| -> Result<Metrics> {
                let mut v = [0.0; 9];
                for (j, x) in v.iter_mut().enumerate() {
                    *x = field(at + j).parse().map_err(|_| {
                        bad(format!(
                            "column {}: {:?} is not a number",
                            expected[at + j],
                            field(at + j)
                        ))
                    })?;
                }
                Ok(Metrics::from_values(v))
            };
            let mut score = ImageScore {
                valid_pixels: count(2)?,
                metrics: metrics_at(3)?,
                resized_from: None,
                crop_off_size: false,
                gt_size: (0, 0),
                nan_reason: None,
                mean_gt_depth: None,
                bands: Vec::with_capacity(bands.len()),
                scale: None,
            };
            for b in 0..bands.len() {
                let at = 12 + 10 * b;
                score.bands.push(if field(at).is_empty() {
                    None
                } else {
                    Some(BandScore {
                        valid_pixels: count(at)?,
                        metrics: metrics_at(at + 1)?,
                    })
                });
            }
            // Shards are disjoint by construction (`--shard I/N`), so an id in
            // two files is a shard given twice or two lists that overlap: an
            // error that names both, whatever the scores.
            let entry = rows
                .entry(id.clone())
                .or_insert_with(|| (f, vec![None; configs.len()]));
            if entry.0 != f {
                return Err(Error::Invalid(format!(
                    "image {id} is in both {} and {}: each image must be in one shard's scores",
                    paths[entry.0].display(),
                    path.display()
                )));
            }
            entry.1[k] = Some(score);
        }
    }
    for (id, (f, scores)) in rows {
        if let Some(k) = scores.iter().position(Option::is_none) {
            return Err(Error::format(
                paths[f],
                format!("image {id} has no row for protocol {}", configs[k].protocol.name),
            ));
        }
        set.images
            .insert(id, scores.into_iter().map(Option::unwrap).collect());
    }
    Ok(set)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn score(v: f64) -> ImageScore {
        ImageScore {
            valid_pixels: 10,
            metrics: Metrics::from_values([v; 9]),
            resized_from: None,
            crop_off_size: false,
            gt_size: (4, 5),
            nan_reason: Some("why".into()),
            mean_gt_depth: Some(2.5),
            bands: vec![
                None,
                Some(BandScore {
                    valid_pixels: 3,
                    metrics: Metrics::from_values([f64::NAN; 9]),
                }),
            ],
            scale: Some(1.25),
        }
    }

    #[test]
    fn bytes_round_trip_bit_for_bit() {
        let mut s = ScoreSet::new(1);
        s.insert("b".into(), vec![score(0.1)]).unwrap();
        s.insert("a".into(), vec![score(f64::NAN)]).unwrap();
        let back = ScoreSet::from_bytes(&s.to_bytes(), "test").unwrap();
        assert_eq!(back.to_bytes(), s.to_bytes());
        assert_eq!(
            back.iter().map(|(id, _)| id.as_str()).collect::<Vec<_>>(),
            ["a", "b"]
        );
    }

    #[test]
    fn truncated_or_forged_state_is_refused_not_allocated() {
        let mut s = ScoreSet::new(1);
        s.insert("a".into(), vec![score(0.1)]).unwrap();
        let bytes = s.to_bytes();
        for cut in 0..bytes.len() {
            assert!(ScoreSet::from_bytes(&bytes[..cut], "t").is_err());
        }
        let mut huge = bytes.clone();
        huge[MAGIC.len() + 8..MAGIC.len() + 16].copy_from_slice(&u64::MAX.to_le_bytes());
        assert!(ScoreSet::from_bytes(&huge, "t").is_err());
    }

    #[test]
    fn identical_duplicates_count_once_and_different_ones_are_refused() {
        let mut s = ScoreSet::new(1);
        assert_eq!(
            s.insert("a".into(), vec![score(f64::NAN)]).unwrap(),
            Inserted::New
        );
        assert_eq!(
            s.insert("a".into(), vec![score(f64::NAN)]).unwrap(),
            Inserted::Duplicate
        );
        assert_eq!(s.len(), 1);
        let err = s.insert("a".into(), vec![score(0.2)]).unwrap_err().to_string();
        assert!(
            err.contains("image a is given twice with different scores"),
            "{err}"
        );
    }

    #[test]
    fn merge_is_all_or_nothing() {
        let mut a = ScoreSet::new(1);
        a.insert("x".into(), vec![score(0.1)]).unwrap();
        let mut b = ScoreSet::new(1);
        b.insert("w".into(), vec![score(0.3)]).unwrap();
        b.insert("x".into(), vec![score(0.2)]).unwrap();
        assert!(a.merge(&b).is_err());
        assert_eq!(a.len(), 1);
    }
}
