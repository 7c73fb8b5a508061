//! `p3d-tools kitti-submission`: check a folder of KITTI test predictions as
//! the benchmark server does, and zip it for upload.
use crate::cmd::Outcome;
use anyhow::{bail, Context, Result};
use clap::Args;
use p3d_tools::submission::{self, Check, Names, Problem};
use std::io::Write;
use std::path::{Path, PathBuf};

/// How many file names each kind of problem lists on stderr (`--json` lists all).
const SHOWN: usize = 5;

const AFTER_HELP: &str = "\
Examples:
  p3d-tools kitti-submission pred/kitti_test --out submission.zip
  p3d-tools kitti-submission pred/kitti_test                  # check only, write nothing
  p3d-tools kitti-submission pred/val_selection --names any   # 1000 val_selection_cropped frames
  p3d-tools kitti-submission pred/kitti_test --out submission.zip --json - | jq .problems.saturated

What the KITTI depth-prediction server checks, checked here first:
  --names test: exactly the 500 files 0000000000.png .. 0000000499.png (problems: missing,
  unexpected; names starting with '.' are passed over); --names any: every *.png, other files
  are left out. Each file a 16-bit (not-16-bit) single-channel grayscale (not-grayscale) PNG of
  1216x352 (wrong-size), value = depth x 256 with 0 = no prediction; a file that cannot be
  read as a PNG is unreadable; every pixel 0 is all-zero; pixels at 65535 are saturated (the
  server's range ends at 255.99 m: the prediction was clipped).

Exit status: 0 all fine (and the zip written); 1 problems found: each kind with its count and
its first files on stderr, and no zip written, not even part of one; 2 bad arguments or a
PRED_DIR that cannot be read. The zip holds the files at its root, stored, in name order; it
is written to a temporary file beside --out and renamed when complete.";

/// Check KITTI depth-prediction test results as the benchmark server does, and zip them.
#[derive(Args, Debug)]
#[command(after_help = AFTER_HELP)]
pub struct KittiSubmissionArgs {
    /// The folder of prediction PNGs, e.g. pred/kitti_test (its top level is read).
    pred_dir: PathBuf,
    /// The zip to write when nothing is wrong, e.g. --out submission.zip (outside PRED_DIR);
    /// without it, only check.
    #[arg(long, value_name = "FILE.zip")]
    out: Option<PathBuf>,
    /// Which names PRED_DIR must hold: `test`, the 500 test-set names, or `any` *.png (the
    /// per-file checks only), e.g. --names any.
    #[arg(long, value_enum, default_value_t = Names::Test)]
    names: Names,
    /// Write the report as one JSON object to a file, or `-` for stdout (the summary then
    /// goes to stderr), e.g. --json - | jq .problems.
    #[arg(long, value_name = "FILE|-")]
    json: Option<String>,
    /// Files checked in parallel (default: all cores), e.g. -j 4.
    #[arg(short = 'j', long, value_name = "N")]
    jobs: Option<usize>,
    /// No progress bar or progress lines.
    #[arg(short, long)]
    quiet: bool,
}

pub fn run(args: KittiSubmissionArgs) -> Result<Outcome> {
    let json_file = args.json.as_deref().filter(|j| *j != "-").map(Path::new);
    if let Some(out) = &args.out {
        if !out.extension().is_some_and(|e| e.eq_ignore_ascii_case("zip")) {
            bail!("{}: --out must name a .zip file", out.display());
        }
        if inside(out, &args.pred_dir) {
            bail!(
                "{}: write the zip outside PRED_DIR {} (it would be one of the files checked)",
                out.display(),
                args.pred_dir.display()
            );
        }
    }
    // Before any work: the outputs can be written where asked.
    let outputs: Vec<&Path> = args.out.as_deref().into_iter().chain(json_file).collect();
    p3d_tools::batch::check_outputs(outputs.iter().map(|o| (Some(args.pred_dir.as_path()), *o)))?;
    p3d_tools::batch::set_threads(args.jobs);

    let check = submission::check_dir(&args.pred_dir, args.names, args.quiet)?;
    let zip = match (&args.out, check.is_ok()) {
        (Some(out), true) => {
            let bytes = submission::write_zip(&check, out, args.quiet)
                .with_context(|| format!("writing {}", out.display()))?;
            Some((out, bytes))
        }
        _ => None,
    };

    let to_stdout = args.json.as_deref() == Some("-");
    if let Some(target) = &args.json {
        let mut doc = check.to_json();
        if let serde_json::Value::Object(map) = &mut doc {
            map.insert(
                "zip".into(),
                match zip {
                    Some((out, bytes)) => serde_json::json!({
                        "path": out.display().to_string(),
                        "bytes": bytes,
                        "entries": check.files.len(),
                    }),
                    None => serde_json::Value::Null,
                },
            );
        }
        write_json(target, &doc)?;
    }
    if !check.is_ok() {
        eprint!("{}", problems_text(&check));
        return Ok(Outcome::SomeFailed);
    }
    let ignored = match check.ignored.len() {
        0 => String::new(),
        n => format!(" ({n} non-PNG entries left out)"),
    };
    let line = match zip {
        Some((out, bytes)) => format!(
            "kitti-submission: {} files checked, no problems{ignored} -> {} ({} entries, {bytes} bytes)",
            check.files.len(),
            out.display(),
            check.files.len()
        ),
        None => format!(
            "kitti-submission: {} files checked, no problems{ignored} (no --out: nothing written)",
            check.files.len()
        ),
    };
    if to_stdout {
        eprintln!("{line}");
    } else {
        println!("{line}");
    }
    Ok(Outcome::Success)
}

/// The error message: every kind found, its count and its first files.
fn problems_text(check: &Check) -> String {
    let mut text = format!(
        "error: {}: {} problem{} found, no zip written:\n",
        check.dir.display(),
        check.problem_count(),
        if check.problem_count() == 1 { "" } else { "s" }
    );
    for kind in Problem::ALL {
        let Some(found) = check.problems.get(&kind) else {
            continue;
        };
        let first: Vec<String> = found
            .iter()
            .take(SHOWN)
            .map(|f| match &f.detail {
                Some(d) => format!("{} ({d})", f.file),
                None => f.file.clone(),
            })
            .collect();
        let more = match found.len().saturating_sub(SHOWN) {
            0 => String::new(),
            n => format!(", and {n} more (--json lists all)"),
        };
        text += &format!(
            "  {}, {} file{} ({}):\n    {}{more}\n",
            kind.key(),
            found.len(),
            if found.len() == 1 { "" } else { "s" },
            kind.meaning(),
            first.join(", ")
        );
    }
    text
}

/// Whether `file` would land in the folder `dir` (compared as absolute paths).
fn inside(file: &Path, dir: &Path) -> bool {
    let parent = match file.parent() {
        Some(p) if !p.as_os_str().is_empty() => p,
        _ => Path::new("."),
    };
    match (parent.canonicalize(), dir.canonicalize()) {
        (Ok(a), Ok(b)) => a == b,
        _ => false,
    }
}

fn write_json(target: &str, doc: &serde_json::Value) -> Result<()> {
    let text = serde_json::to_string_pretty(doc)?;
    if target == "-" {
        writeln!(std::io::stdout().lock(), "{text}").context("writing --json to stdout")?;
    } else {
        p3d_tools::io::write_atomically(Path::new(target), |f| writeln!(f, "{text}"))
            .context("writing --json")?;
    }
    Ok(())
}
