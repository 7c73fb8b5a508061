//! `p3d-tools nyu sync`: BTS's `sync` training set from NYU Depth v2's raw
//! Kinect dumps, as `utils/sync_project_frames_multi_threads.m` writes it.
use crate::cmd::Outcome;
use anyhow::{bail, Context, Result};
use clap::Args;
use p3d_tools::batch::{self, BatchFlags};
use p3d_tools::prep::inpaint::{FileFiller, FillOptions};
use p3d_tools::prep::nyu::raw::{
    parse_scene_list, plan, sync_frame, write_lists, RawSet, SyncOptions, SyncRgb, SyncStamp,
    BTS_SAMPLE_STEP, LIST_NAME,
};
use std::path::PathBuf;

pub const AFTER_HELP: &str = "\
Examples:
  # BTS's training scenes from the unpacked raw set (24,231 frames from 284 scenes):
  p3d-tools nyu sync --raw nyu_raw --out nyu/sync --scenes train_scenes.txt
  # The official archives read in place (a folder of .zip files, or one .zip):
  p3d-tools nyu sync --raw nyu_raw_zips --out nyu/sync --scenes train_scenes.txt
  # P3Depth's dense maps too (the toolbox fill of every frame, as `inpaint`):
  p3d-tools nyu sync --raw nyu_raw --out nyu/sync --completed nyu/train_completed
  # A Slurm array over scenes (task I of N owns every N-th scene):
  p3d-tools nyu sync --raw nyu_raw --out nyu/sync --shard $SLURM_ARRAY_TASK_ID/16

What it writes, as BTS's script does with the NYU toolbox (frames matched by
get_synched_frames, every --step-th matched depth frame from the first, the known
faulty frame d-1315166703.129542-2466101449.pgm skipped; project_depth_map's
undistortion, noise mask, z-buffer projection into the RGB camera and clamps, in
float64):
  OUT/SCENE/rgb_NNNNN.jpg          the undistorted RGB, JPEG quality 75 (MATLAB
                                   imwrite's default); .png with --rgb-format png
  OUT/SCENE/sync_depth_NNNNN.png   16-bit, uint16(depth_m * 1000): millimetres,
                                   rounded half away from zero, 0 = no depth
  OUT/nyudepthv2_train_files_with_gt.txt (or --list)  `/SCENE/rgb_NNNNN.jpg
      /SCENE/sync_depth_NNNNN.png 518.8579` per frame whose two files exist, scenes in
      list order; `inpaint --list`, `eval --pairs` and BTS-style loaders read it
  OUT/nyu_sync.json                --step and --rgb-format, so a rerun with others
                                   is refused
  COMPLETED/SCENE/sync_depth_NNNNN.png and COMPLETED/nyudepthv2_train_files_with_gt.txt
      with --completed: the frame filled as `p3d-tools inpaint` fills it (the same
      list lines: RGB from OUT, dense depth from COMPLETED)
NNNNN counts written frames of a scene from 0 (a skipped frame uses no number).

Input: --raw is a folder of scene folders (d-*.pgm, r-*.ppm, a-*.dump as the archives
unpack; other files are ignored) and/or .zip archives holding scene folders, or one
.zip. A scene is the folder that holds its files, in a zip at any depth.

Batches: scenes in parallel frame by frame, every file written atomically, existing
outputs skipped (rerun to resume; a SIGTERM leaves no partial file), a bad frame or
scene reported and passed over. The list is rewritten at the end of every run from
the files present for all selected scenes, so after the last shard of an array it
lists them all.

Exit status: 0 every frame written or present; 1 some scenes or frames failed (each
named on stderr with its file and reason); 2 bad arguments, --raw or --scenes
unreadable, or an --out made with other options.";

/// Make BTS's `sync` training set from NYU Depth v2's raw dumps (folders or zips).
#[derive(Args, Debug)]
#[command(after_help = AFTER_HELP)]
pub struct SyncArgs {
    /// The raw set: a folder of scene folders and/or .zip archives, or one .zip,
    /// e.g. --raw nyu_raw.
    #[arg(long, value_name = "DIR|ZIP")]
    raw: PathBuf,
    /// Output folder, one subfolder per scene (created if missing), e.g. --out nyu/sync.
    #[arg(long, value_name = "DIR")]
    out: PathBuf,
    /// Scene names, one a line (BTS's train_scenes.txt; `-` reads standard input);
    /// default every scene found under --raw, in name order, e.g. --scenes train_scenes.txt.
    #[arg(long, value_name = "FILE")]
    scenes: Option<PathBuf>,
    /// Keep every N-th matched depth frame, from the first (BTS's sample_step), e.g. --step 1
    /// for every frame.
    #[arg(long, value_name = "N", default_value_t = BTS_SAMPLE_STEP as u32,
          value_parser = clap::value_parser!(u32).range(1..))]
    step: u32,
    /// RGB file format: jpg (BTS's files, quality 75) or png (the same pixels, lossless),
    /// e.g. --rgb-format png.
    #[arg(long, value_enum, default_value = "jpg")]
    rgb_format: SyncRgb,
    /// Also write each frame's depth filled by the NYU toolbox's colorization (as
    /// `inpaint`) under DIR, with its own list, e.g. --completed nyu/train_completed.
    #[arg(long, value_name = "DIR")]
    completed: Option<PathBuf>,
    /// With --completed: keep depths of exactly 10 m (the projection's clamp) as
    /// measurements in the fill; the toolbox treats them as missing, as P3Depth's maps did.
    #[arg(long = "keep-10m", requires = "completed")]
    keep_ten_metres: bool,
    /// Where the list file goes (default OUT/nyudepthv2_train_files_with_gt.txt),
    /// e.g. --list train_files.txt.
    #[arg(long, value_name = "FILE")]
    list: Option<PathBuf>,
    #[command(flatten)]
    batch: BatchFlags,
}

pub fn run(args: SyncArgs) -> Result<Outcome> {
    if args.completed.as_ref().is_some_and(|c| c == &args.out) {
        bail!("--completed must be another folder than --out: both hold SCENE/sync_depth_NNNNN.png");
    }
    let set = RawSet::discover(&args.raw).map_err(anyhow::Error::msg)?;
    let scenes = match &args.scenes {
        Some(file) => {
            let text = p3d_tools::io::read_text(file)?;
            let names =
                parse_scene_list(&text).map_err(|why| anyhow::anyhow!("{}: {why}", file.display()))?;
            if names.is_empty() {
                bail!("{}: the scene list is empty", file.display());
            }
            names
        }
        None => {
            if set.scenes.is_empty() {
                bail!(
                    "{}: no scene folders or zip archives with scene folders in it",
                    args.raw.display()
                );
            }
            set.scenes.keys().cloned().collect()
        }
    };
    batch::check_output_dir(&args.out)?;
    if let Some(c) = &args.completed {
        batch::check_output_dir(c)?;
    }
    let opts = SyncOptions {
        step: args.step as usize,
        rgb: args.rgb_format,
        completed: args.completed.clone(),
        filler: FileFiller::new(FillOptions {
            keep_ten_metres: args.keep_ten_metres,
            ..FillOptions::default()
        }),
        overwrite: args.batch.overwrite,
    };
    SyncStamp {
        step: opts.step,
        rgb_format: opts.rgb,
    }
    .check_or_write(&args.out, opts.overwrite)?;

    // Whole scenes per shard; the list covers every selected scene.
    // Every scene is matched once; this run's shard takes its scenes' share.
    let (all_jobs, all_failures) = plan(&set, &scenes, opts.step);
    let mine: std::collections::HashSet<String> = args.batch.prepare(scenes.clone()).into_iter().collect();
    let jobs: Vec<_> = all_jobs
        .iter()
        .filter(|j| mine.contains(&j.scene))
        .cloned()
        .collect();
    let scene_failures: Vec<_> = all_failures
        .into_iter()
        .filter(|(s, _)| mine.contains(s))
        .collect();
    let mut report = batch::run(
        &jobs,
        |j| format!("{}/{}", j.scene, j.frame.frame.depth),
        "nyu sync",
        args.batch.quiet,
        |job| sync_frame(&set, job, &args.out, &opts),
    );
    let mut failed = scene_failures;
    failed.append(&mut report.failed);
    report.failed = failed;

    let list = args.list.clone().unwrap_or_else(|| args.out.join(LIST_NAME));
    let (lines, completed_lines) = write_lists(&all_jobs, &args.out, &list, &opts)
        .with_context(|| format!("writing {}", list.display()))?;
    report.print("nyu sync");
    if let Some(note) = opts.filler.ten_metre_note("nyu sync") {
        eprintln!("{note}");
    }
    eprintln!(
        "nyu sync: {} scene(s) in this run, {} frame(s); {} listed in {}{}",
        mine.len(),
        jobs.len(),
        lines,
        list.display(),
        match &opts.completed {
            Some(c) => format!(", {completed_lines} in {}", c.join(LIST_NAME).display()),
            None => String::new(),
        }
    );
    Ok(if report.failed.is_empty() {
        Outcome::Success
    } else {
        Outcome::SomeFailed
    })
}
