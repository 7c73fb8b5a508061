//! Batch work the way every batch command does it: a list of items, sharded
//! for clusters (`--shard I/N`), run in parallel with rayon, finished outputs
//! skipped on a rerun, a progress bar on a terminal, and a failure summary.
use crate::error::{Error, Result};
use rayon::prelude::*;
use std::path::Path;
use std::str::FromStr;

/// `--shard I/N`: item k belongs to shard `k % N`; I counts from 0 (Slurm's
/// `$SLURM_ARRAY_TASK_ID` with `--array=0-(N-1)`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Shard {
    pub index: usize,
    pub count: usize,
}

impl FromStr for Shard {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, String> {
        let bad = || format!("--shard takes I/N with 0 <= I < N, e.g. 0/4; got {s:?}");
        let (i, n) = s.split_once('/').ok_or_else(bad)?;
        let (index, count): (usize, usize) = (
            i.trim().parse().map_err(|_| bad())?,
            n.trim().parse().map_err(|_| bad())?,
        );
        if count == 0 || index >= count {
            return Err(bad());
        }
        Ok(Shard { index, count })
    }
}

impl Shard {
    pub fn select<T>(self, items: Vec<T>) -> Vec<T> {
        items
            .into_iter()
            .enumerate()
            .filter(|(k, _)| k % self.count == self.index)
            .map(|(_, t)| t)
            .collect()
    }
}

/// The flags every batch command shares (`#[command(flatten)]` them).
#[derive(clap::Args, Clone, Copy, Debug, Default)]
pub struct BatchFlags {
    /// Process only every N-th item starting at I (0-based), e.g. --shard 0/4 on Slurm
    /// array task 0 of 4.
    #[arg(long, value_name = "I/N")]
    pub shard: Option<Shard>,
    /// Recompute outputs that already exist (a rerun skips them by default).
    #[arg(long)]
    pub overwrite: bool,
    /// Items processed in parallel (default: all cores), e.g. -j 2.
    #[arg(short = 'j', long, value_name = "N")]
    pub jobs: Option<usize>,
    /// No progress bar or progress lines.
    #[arg(short, long)]
    pub quiet: bool,
}

impl BatchFlags {
    /// Applies `-j` to the thread pool and `--shard` to the items.
    pub fn prepare<T>(&self, items: Vec<T>) -> Vec<T> {
        set_threads(self.jobs);
        match self.shard {
            Some(shard) => shard.select(items),
            None => items,
        }
    }
}

/// What one item's work came to.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Done {
    Written,
    /// The output was already there (a rerun resumes).
    Skipped,
}

#[derive(Debug, Default)]
pub struct BatchReport {
    pub written: usize,
    pub skipped: usize,
    /// (item id, reason), in input order.
    pub failed: Vec<(String, String)>,
}

impl BatchReport {
    /// Prints the summary on stderr: counts, then every failure.
    pub fn print(&self, what: &str) {
        eprintln!(
            "{what}: {} written, {} skipped (already there), {} failed",
            self.written,
            self.skipped,
            self.failed.len()
        );
        for (id, reason) in &self.failed {
            eprintln!("failed: {id}: {reason}");
        }
    }
}

/// Sets the rayon pool size once (`-j N`); later calls are ignored.
pub fn set_threads(jobs: Option<usize>) {
    if let Some(n) = jobs {
        rayon::ThreadPoolBuilder::new()
            .num_threads(n.max(1))
            .build_global()
            .ok();
    }
}

/// Runs `work` on every item in parallel; a failing item does not stop the rest.
pub fn run<T, F>(
    items: &[T],
    id: impl Fn(&T) -> String + Sync,
    what: &str,
    quiet: bool,
    work: F,
) -> BatchReport
where
    T: Sync,
    F: Fn(&T) -> std::result::Result<Done, String> + Sync,
{
    run_inner(items, id, what, quiet, true, work)
}

/// As [`run`], one item at a time (for work that is parallel inside, such as
/// a network forward pass, where concurrent items would only multiply memory).
pub fn run_sequential<T, F>(
    items: &[T],
    id: impl Fn(&T) -> String + Sync,
    what: &str,
    quiet: bool,
    work: F,
) -> BatchReport
where
    T: Sync,
    F: Fn(&T) -> std::result::Result<Done, String> + Sync,
{
    run_inner(items, id, what, quiet, false, work)
}

fn run_inner<T, F>(
    items: &[T],
    id: impl Fn(&T) -> String + Sync,
    what: &str,
    quiet: bool,
    parallel: bool,
    work: F,
) -> BatchReport
where
    T: Sync,
    F: Fn(&T) -> std::result::Result<Done, String> + Sync,
{
    let bar = crate::progress::bar(items.len(), what, quiet);
    let one = |item: &T| {
        let r = work(item);
        bar.inc(1);
        r
    };
    let outcomes: Vec<std::result::Result<Done, String>> = if parallel {
        items.par_iter().map(one).collect()
    } else {
        items.iter().map(one).collect()
    };
    bar.finish_and_clear();
    let mut report = BatchReport::default();
    for (item, r) in items.iter().zip(outcomes) {
        match r {
            Ok(Done::Written) => report.written += 1,
            Ok(Done::Skipped) => report.skipped += 1,
            Err(reason) => report.failed.push((id(item), reason)),
        }
    }
    report
}

/// One line of a BTS split file (`rgb depth [focal]`) or of a manifest CSV.
#[derive(Clone, Debug, PartialEq)]
pub struct ListItem {
    pub id: String,
    pub rgb: String,
    /// `None` where a split file says `None` (KITTI frames without ground truth).
    pub depth: Option<String>,
    pub focal: Option<f64>,
}

/// Reads a BTS split file or a CSV with a header naming `rgb` and `depth`
/// columns (and optionally `id`, `focal`/`fx`).
pub fn read_list(path: &Path) -> Result<Vec<ListItem>> {
    let text = crate::io::read_text(path)?;
    let first = text.lines().find(|l| !l.trim().is_empty()).unwrap_or("");
    let stem = |p: &str| {
        Path::new(p)
            .with_extension("")
            .to_string_lossy()
            .replace('\\', "/")
    };
    if first.contains(',') {
        let mut rdr = csv::ReaderBuilder::new()
            .trim(csv::Trim::All)
            .from_reader(text.as_bytes());
        let headers = rdr
            .headers()
            .map_err(|e| Error::format(path, e.to_string()))?
            .clone();
        let col = |n: &str| headers.iter().position(|h| h == n);
        let (Some(ci_rgb), Some(ci_depth)) = (col("rgb"), col("depth")) else {
            return Err(Error::format(
                path,
                "a manifest CSV needs `rgb` and `depth` columns",
            ));
        };
        let (ci_id, ci_focal) = (col("id"), col("focal").or(col("fx")));
        let mut out = Vec::new();
        for (n, rec) in rdr.records().enumerate() {
            let rec = rec.map_err(|e| Error::format(path, format!("line {}: {e}", n + 2)))?;
            let rgb = rec.get(ci_rgb).unwrap_or("").to_string();
            let depth = rec
                .get(ci_depth)
                .filter(|d| !d.is_empty() && *d != "None")
                .map(str::to_string);
            out.push(ListItem {
                id: ci_id
                    .and_then(|i| rec.get(i))
                    .map(str::to_string)
                    .unwrap_or_else(|| stem(&rgb)),
                focal: ci_focal.and_then(|i| rec.get(i)).and_then(|f| f.parse().ok()),
                rgb,
                depth,
            });
        }
        return Ok(out);
    }
    let mut out = Vec::new();
    for (n, line) in text.lines().enumerate() {
        let cols: Vec<&str> = line.split_whitespace().collect();
        match cols.as_slice() {
            [] => continue,
            [rgb, depth, rest @ ..] => out.push(ListItem {
                id: stem(rgb),
                rgb: rgb.to_string(),
                depth: (*depth != "None").then(|| depth.to_string()),
                focal: rest.first().and_then(|f| f.parse().ok()),
            }),
            _ => {
                return Err(Error::format(
                    path,
                    format!("line {}: expected `rgb depth [focal]`, got {line:?}", n + 1),
                ))
            }
        }
    }
    Ok(out)
}

/// Image and depth extensions that tree-walking commands pick up.
pub const PICTURE_EXTENSIONS: [&str; 7] = ["png", "jpg", "jpeg", "npy", "exr", "pfm", "bmp"];

/// Applies `work(input, output)` to one file, or to every file of a tree whose
/// extension is one of `extensions`, mirroring it under `output` (with the
/// extension replaced by `out_ext` when given). Existing outputs are skipped
/// unless `--overwrite`. Fatal only when `input` itself cannot be listed.
pub fn map_tree<F>(
    input: &Path,
    output: &Path,
    extensions: &[&str],
    out_ext: Option<&str>,
    flags: &BatchFlags,
    what: &str,
    work: F,
) -> Result<BatchReport>
where
    F: Fn(&Path, &Path) -> std::result::Result<(), String> + Sync,
{
    let target = |p: std::path::PathBuf| match out_ext {
        Some(ext) => p.with_extension(ext),
        None => p,
    };
    let pairs: Vec<(std::path::PathBuf, std::path::PathBuf)> = if input.is_dir() {
        let files = crate::io::list_files(input, extensions)?;
        if files.is_empty() {
            return Err(Error::format(
                input,
                format!(
                    "no files with extension {} in this directory",
                    extensions.join(", ")
                ),
            ));
        }
        files
            .into_iter()
            .map(|rel| (input.join(&rel), target(output.join(&rel))))
            .collect()
    } else if input.is_file() {
        let out = if output.is_dir() {
            target(output.join(input.file_name().unwrap_or_default()))
        } else {
            output.to_path_buf()
        };
        vec![(input.to_path_buf(), out)]
    } else {
        return Err(Error::io(input, std::io::ErrorKind::NotFound.into()));
    };
    let pairs = flags.prepare(pairs);
    let (overwrite, quiet) = (flags.overwrite, flags.quiet);
    Ok(run(
        &pairs,
        |(i, _)| i.display().to_string(),
        what,
        quiet,
        |(i, o)| {
            if o.exists() && !overwrite {
                return Ok(Done::Skipped);
            }
            work(i, o).map(|_| Done::Written)
        },
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shards_partition_the_items() {
        let s: Shard = "1/3".parse().unwrap();
        assert_eq!(s.select((0..10).collect()), vec![1, 4, 7]);
        assert!("3/3".parse::<Shard>().is_err());
        assert!("1".parse::<Shard>().is_err());
        assert!("0/0".parse::<Shard>().is_err());
        let all: Vec<usize> = (0..4)
            .flat_map(|i| Shard { index: i, count: 4 }.select((0..10).collect()))
            .collect();
        assert_eq!(all.len(), 10);
    }
}
