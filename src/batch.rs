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
    /// (item id, reason), in input order; after a full disk, the items not
    /// attempted are here too, with the reason [`NOT_ATTEMPTED`].
    pub failed: Vec<(String, String)>,
    /// The ids written, in input order (listed when the disk filled up).
    pub written_ids: Vec<String>,
    /// The item whose output met a full disk ("no space left on device"):
    /// the batch stopped there, as every later item would fail the same way.
    pub disk_full: Option<String>,
}

/// The reason given for the items a batch did not try after the disk filled up.
pub const NOT_ATTEMPTED: &str = "not attempted: the disk is full (no space left on device)";

/// Whether a failure is a full disk or an exhausted quota (`ENOSPC`, `EDQUOT`,
/// `io::ErrorKind::StorageFull`/`QuotaExceeded`), judged from the message the
/// item's error carries ("No space left on device (os error 28)").
pub fn is_disk_full(reason: &str) -> bool {
    [
        "No space left on device",
        "(os error 28)",
        "Disk quota exceeded",
        "(os error 122)",
        "no storage space",
        "quota exceeded",
    ]
    .iter()
    .any(|m| reason.contains(m))
}

impl BatchReport {
    /// Prints the summary on stderr: counts, then every failure; after a full
    /// disk, also what was written and what was not.
    pub fn print(&self, what: &str) {
        let not_attempted = self.failed.iter().filter(|(_, r)| r == NOT_ATTEMPTED).count();
        eprintln!(
            "{what}: {} written, {} skipped (already there), {} failed{}",
            self.written,
            self.skipped,
            self.failed.len() - not_attempted,
            if not_attempted > 0 {
                format!(", {not_attempted} not attempted")
            } else {
                String::new()
            }
        );
        if let Some(id) = &self.disk_full {
            eprintln!(
                "{what}: stopped at {id}: no space left on device; free space and rerun \
                 (outputs already written are skipped)"
            );
            for id in &self.written_ids {
                eprintln!("written: {id}");
            }
        }
        for (id, reason) in &self.failed {
            if reason == NOT_ATTEMPTED || self.disk_full.is_some() {
                eprintln!("not written: {id}: {reason}");
            } else {
                eprintln!("failed: {id}: {reason}");
            }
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
    // After a full disk no item starts (those running finish): `None`.
    let full = std::sync::atomic::AtomicBool::new(false);
    let one = |item: &T| {
        if full.load(std::sync::atomic::Ordering::SeqCst) {
            return None;
        }
        let r = work(item);
        if r.as_ref().is_err_and(|reason| is_disk_full(reason)) {
            full.store(true, std::sync::atomic::Ordering::SeqCst);
        }
        bar.inc(1);
        Some(r)
    };
    let outcomes: Vec<Option<std::result::Result<Done, String>>> = if parallel {
        items.par_iter().map(one).collect()
    } else {
        items.iter().map(one).collect()
    };
    bar.finish_and_clear();
    let mut report = BatchReport::default();
    for (item, r) in items.iter().zip(outcomes) {
        match r {
            Some(Ok(Done::Written)) => {
                report.written += 1;
                report.written_ids.push(id(item));
            }
            Some(Ok(Done::Skipped)) => report.skipped += 1,
            Some(Err(reason)) => {
                if report.disk_full.is_none() && is_disk_full(&reason) {
                    report.disk_full = Some(id(item));
                }
                report.failed.push((id(item), reason));
            }
            None => report.failed.push((id(item), NOT_ATTEMPTED.to_string())),
        }
    }
    report
}

/// Checks, before any work, that every output can be written where asked:
/// an output path that is a directory, an output that is its own input
/// (`(input, output)` pairs; the input is never touched), and an output folder
/// that cannot be written to (read-only, no permission) are errors naming the
/// path. Each distinct folder (or its nearest existing ancestor, which the
/// batch would create the rest under) is probed once with a temporary file.
pub fn check_outputs<'a>(pairs: impl IntoIterator<Item = (Option<&'a Path>, &'a Path)>) -> Result<()> {
    let mut probed = std::collections::HashSet::new();
    for (input, output) in pairs {
        if output.is_dir() {
            return Err(Error::format(
                output,
                "the output path is a directory; give a file name (nothing was written)",
            ));
        }
        if let Some(input) = input {
            if same_file(input, output) {
                return Err(Error::format(
                    output,
                    format!(
                        "the output is the input file {}; write to another path (the input is left untouched)",
                        input.display()
                    ),
                ));
            }
        }
        let mut dir = match output.parent() {
            Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
            _ => std::path::PathBuf::from("."),
        };
        while !dir.exists() {
            match dir.parent() {
                Some(p) if !p.as_os_str().is_empty() => dir = p.to_path_buf(),
                _ => {
                    dir = std::path::PathBuf::from(".");
                    break;
                }
            }
        }
        if probed.insert(dir.clone()) {
            check_writable(&dir)?;
        }
    }
    Ok(())
}

/// [`check_outputs`] for a command that writes a tree under `dir`: `dir` must
/// be a directory (or not exist yet) that can be written to.
pub fn check_output_dir(dir: &Path) -> Result<()> {
    if dir.exists() && !dir.is_dir() {
        return Err(Error::format(dir, "the output folder is a file, not a directory"));
    }
    let probe = dir.join(".p3d-probe");
    check_outputs([(None, probe.as_path())])
}

/// Whether `dir` (an existing folder) accepts a new file.
pub fn check_writable(dir: &Path) -> Result<()> {
    if !dir.is_dir() {
        return Err(Error::format(dir, "the output folder is a file, not a directory"));
    }
    tempfile::Builder::new()
        .prefix(".p3d-probe-")
        .tempfile_in(dir)
        .map(drop)
        .map_err(|e| {
            Error::format(
                dir,
                format!("the output folder is not writable ({e}); nothing was written"),
            )
        })
}

/// Whether two paths name the same existing file (hard links and symlinks included).
fn same_file(a: &Path, b: &Path) -> bool {
    let (Ok(ma), Ok(mb)) = (std::fs::metadata(a), std::fs::metadata(b)) else {
        return false;
    };
    #[cfg(unix)]
    {
        use std::os::unix::fs::MetadataExt;
        ma.dev() == mb.dev() && ma.ino() == mb.ino()
    }
    #[cfg(not(unix))]
    {
        let _ = (ma, mb);
        a.canonicalize().ok() == b.canonicalize().ok()
    }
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
                // BTS's train lists start each path with '/', which its loader
                // appends to the data path as text: relative to --root here too.
                id: stem(rgb.trim_start_matches('/')),
                rgb: rgb.trim_start_matches('/').to_string(),
                depth: (*depth != "None").then(|| depth.trim_start_matches('/').to_string()),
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
    check_outputs(pairs.iter().map(|(i, o)| (Some(i.as_path()), o.as_path())))?;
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
    fn a_full_disk_stops_the_batch_at_once() {
        let items: Vec<usize> = (0..10).collect();
        let tried = std::sync::atomic::AtomicUsize::new(0);
        let report = run_sequential(
            &items,
            |k| format!("item{k}"),
            "test",
            true,
            |&k| {
                tried.fetch_add(1, std::sync::atomic::Ordering::SeqCst);
                match k {
                    1 => Err("bad input".to_string()),
                    4 => Err(format!(
                        "out/{k}.png: {}",
                        std::io::Error::from(std::io::ErrorKind::StorageFull)
                    )),
                    _ => Ok(Done::Written),
                }
            },
        );
        assert_eq!(tried.into_inner(), 5, "nothing is tried after the full disk");
        assert_eq!(report.written_ids, ["item0", "item2", "item3"]);
        assert_eq!(report.disk_full.as_deref(), Some("item4"));
        assert_eq!(report.failed.len(), 7);
        assert!(report.failed[2..].iter().skip(1).all(|(_, r)| r == NOT_ATTEMPTED));
        assert!(is_disk_full("x: No space left on device (os error 28)"));
        assert!(is_disk_full("x: Disk quota exceeded (os error 122)"));
        assert!(!is_disk_full("x: Permission denied (os error 13)"));
    }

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
