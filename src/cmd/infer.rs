//! `p3d-tools infer`: run P3Depth on images, with the official test framing.
use crate::cmd::Outcome;
use anyhow::{bail, Context, Result};
use clap::Args;
use p3d_core::{
    load_model_prepared, map_to_vec, offsets_to_vecs, Device, P3Depth, P3DepthConfig, PreparedStatus,
};
use p3d_tools::batch::{self, Done, Shard};
use p3d_tools::infer::{offsets_to_rgb, write_channels_npy, write_unit_png, Framing};
use p3d_tools::io::{read_rgb, write_atomically, write_depth, write_npy_f32, DepthFormat, DepthScale};
use p3d_tools::DepthMap;
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::time::Instant;

const AFTER_HELP: &str = "\
Examples:
  # NYU test images (480x640): Eigen crop in, 480x640 out with 0 outside the crop:
  p3d-tools infer --checkpoint p3depth_nyu.ckpt --input nyu/test --out pred/nyu --dataset nyu
  p3d-tools eval --dataset nyu --gt nyu/test --pred pred/nyu
  # A BTS split file (rgb paths relative to --root), KITTI-benchmark crop, 1/256 m PNGs:
  p3d-tools infer --checkpoint kitti.safetensors --input eigen_test_files_with_gt.txt --root kitti \\
      --out pred/kitti --dataset kitti
  # One image, float output, with confidence, offsets and planes saved too:
  p3d-tools infer --checkpoint w.pth --input room.jpg --out room.npy --save confidence,offsets,planes

Checkpoints: .ckpt (PyTorch Lightning), .pth (a state dict, plain or wrapped) and
.safetensors, with `net.`, `module.` or no key prefix; the backbone depth and the
multi-scale guidance are read from the weights. Extras (--save) are written at the
network's output resolution beside the output file, or under --extras-dir for a
batch: NAME.confidence.{png,npy}, NAME.offsets.{npy,png} (H x W x 2, normalised
grid units; colour wheel), NAME.planes.npy (H x W x 4: p q r s), NAME.init.EXT.
Batch mode loads the model once, skips existing outputs, and lists failures.
CUDA: build with `cargo build --release --features cuda` and pass --device cuda.";

/// Predict depth with the P3Depth network.
#[derive(Args, Debug)]
#[command(after_help = AFTER_HELP)]
pub struct InferArgs {
    /// Weights: .ckpt, .pth or .safetensors trained with the official code.
    #[arg(long, value_name = "W")]
    checkpoint: PathBuf,
    /// An image, a directory of images, or a list (BTS split file or CSV with an rgb
    /// column; `-` reads it from standard input), e.g. --input nyu/test.
    #[arg(long, value_name = "IMG|DIR|LIST|-")]
    input: PathBuf,
    /// Output file (one image) or directory (mirrors the input paths).
    #[arg(long, value_name = "FILE|DIR")]
    out: PathBuf,
    /// Framing of the official test scripts: nyu, kitti, or none (the whole image).
    #[arg(long, value_enum, default_value = "none")]
    dataset: Framing,
    /// For a list: the folder its paths are relative to (default: the list's folder;
    /// for `--input -`, the current one), e.g. --root kitti.
    #[arg(long, value_name = "DIR")]
    root: Option<PathBuf>,
    /// MAX_DEPTH of the model (default: nyu/none 10, kitti 80).
    #[arg(long, value_name = "M")]
    max_depth: Option<f64>,
    /// ITERATIVE_REFINEMENT steps of the offset field.
    #[arg(long, default_value_t = 3, value_name = "N")]
    refinement_steps: usize,
    /// Output format for directories and lists (a single --out file uses its extension).
    #[arg(long, value_enum, default_value = "png")]
    format: DepthFormat,
    /// PNG values per metre (default: kitti 256, else 1000).
    #[arg(long, value_name = "S")]
    depth_scale: Option<f32>,
    /// Extra outputs, comma-separated: confidence, offsets, planes, init.
    #[arg(long, value_delimiter = ',', value_name = "LIST")]
    save: Vec<Extra>,
    /// Where batch extras go (default: OUT_extras beside OUT).
    #[arg(long, value_name = "DIR")]
    extras_dir: Option<PathBuf>,
    /// cpu, or cuda (needs a build with --features cuda).
    #[arg(long, default_value = "cpu", value_name = "DEV")]
    device: String,
    /// Where the prepared weights (split and packed for AMX, or without AMX the float32
    /// Winograd filters and 1x1 weights) are kept for the next run, or `off`, e.g. --prepared-cache
    /// /scratch/p3d. Default: $P3D_CACHE_DIR, else $XDG_CACHE_HOME/p3d-tools, else
    /// ~/.cache/p3d-tools (P3D_CACHE=off: none). The first run on a checkpoint writes
    /// about its size there (1.2x with AMX, 1.55x without), later runs map that file
    /// instead of preparing (0.3-0.4 s sooner to the first depth map, same results); the
    /// 2 most recently used files are kept.
    #[arg(long, value_name = "DIR|off")]
    prepared_cache: Option<PathBuf>,
    /// Process only every N-th item starting at I (0-based), e.g. --shard 1/4.
    #[arg(long, value_name = "I/N")]
    shard: Option<Shard>,
    /// Recompute outputs that already exist.
    #[arg(long)]
    overwrite: bool,
    /// When done, print what each phase cost (loading the weights, decoding and
    /// framing, each forward, writing, the whole command: wall and CPU seconds, minor
    /// page faults) to standard error as one JSON line, e.g. --timings 2> times.json.
    /// With P3D_PROFILE=1 in the environment, each forward's wall seconds per stage
    /// too ("stages", one object per forward).
    #[arg(long)]
    timings: bool,
    /// Run the forward N times on each image and write its output once (the same
    /// depth each time): with --timings, the first forward against the steady-state
    /// ones of the same process, e.g. --repeat 3 --timings.
    #[arg(long, default_value_t = 1, value_name = "N", value_parser = clap::value_parser!(u32).range(1..))]
    repeat: u32,
    /// No progress bar or progress lines.
    #[arg(short, long)]
    quiet: bool,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
enum Extra {
    Confidence,
    Offsets,
    Planes,
    Init,
}

const IMAGE_EXTENSIONS: [&str; 3] = ["png", "jpg", "jpeg"];

/// What each phase cost, for `--timings`. What a one-image run spends around its forward
/// is `total.wall_s` minus the forward's `wall_s`, free of the forward's own run-to-run
/// spread; the first forward's extra page faults show against the later ones'.
#[derive(Default, serde::Serialize)]
struct Timings {
    load: Usage,
    decode: Usage,
    /// One entry per forward, in order (`--repeat` forwards per image).
    forwards: Vec<Usage>,
    /// With `P3D_PROFILE=1`: per forward, the wall seconds of each stage of the network
    /// (`p3d_core::profile`), to see where a first forward loses its time.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    stages: Vec<std::collections::BTreeMap<String, f64>>,
    write: Usage,
    /// From the start of the command to its end (process start and exit excluded).
    total: Usage,
}

/// Wall and CPU seconds (all threads) and minor page faults of one phase.
#[derive(Clone, Copy, Default, serde::Serialize)]
struct Usage {
    wall_s: f64,
    user_s: f64,
    sys_s: f64,
    minor_faults: u64,
}

impl std::ops::AddAssign for Usage {
    fn add_assign(&mut self, o: Usage) {
        self.wall_s += o.wall_s;
        self.user_s += o.user_s;
        self.sys_s += o.sys_s;
        self.minor_faults += o.minor_faults;
    }
}

/// The start of a phase.
struct Clock(Instant, Usage);

impl Clock {
    fn start() -> Self {
        Clock(Instant::now(), process_usage())
    }
    fn stop(&self) -> Usage {
        let now = process_usage();
        Usage {
            wall_s: self.0.elapsed().as_secs_f64(),
            user_s: now.user_s - self.1.user_s,
            sys_s: now.sys_s - self.1.sys_s,
            minor_faults: now.minor_faults - self.1.minor_faults,
        }
    }
}

/// CPU seconds and minor faults of this process so far (zero where not available).
fn process_usage() -> Usage {
    #[cfg(unix)]
    {
        // SAFETY: getrusage only fills the zeroed struct it is given.
        let mut ru: libc::rusage = unsafe { std::mem::zeroed() };
        if unsafe { libc::getrusage(libc::RUSAGE_SELF, &mut ru) } == 0 {
            let secs = |t: libc::timeval| t.tv_sec as f64 + t.tv_usec as f64 * 1e-6;
            return Usage {
                wall_s: 0.0,
                user_s: secs(ru.ru_utime),
                sys_s: secs(ru.ru_stime),
                minor_faults: ru.ru_minflt as u64,
            };
        }
    }
    Usage::default()
}

struct Job {
    input: PathBuf,
    output: PathBuf,
    /// Extras are written as `extras_stem.confidence.png` etc.
    extras_stem: PathBuf,
}

pub fn run(args: InferArgs) -> Result<Outcome> {
    let started = Clock::start();
    let device = match args.device.as_str() {
        "cpu" => Device::Cpu,
        "cuda" => cuda_device()?,
        other => bail!("--device is cpu or cuda, got {other:?}"),
    };
    let mut cfg = match args.dataset {
        Framing::Kitti => P3DepthConfig::kitti(),
        _ => P3DepthConfig::nyu(),
    };
    cfg.max_depth = args.max_depth.unwrap_or(args.dataset.max_depth());
    cfg.iterative_refinement = args.refinement_steps;
    let jobs = plan(&args)?;
    if jobs.len() == 1 {
        no_transparent_huge_pages();
    }
    batch::check_outputs(jobs.iter().map(|j| (Some(j.input.as_path()), j.output.as_path())))?;
    let cache = match &args.prepared_cache {
        Some(d) if d.as_os_str() == "off" => None,
        Some(d) => Some(d.clone()),
        None => p3d_core::prepared::default_dir(),
    };
    let load = Clock::start();
    let (model, prepared) = load_model_prepared(&args.checkpoint, &cfg, &device, cache.as_deref())
        .with_context(|| format!("loading {}", args.checkpoint.display()))?;
    let timings = Mutex::new(Timings {
        load: load.stop(),
        ..Timings::default()
    });
    match prepared {
        Some(PreparedStatus::Written(p)) if !args.quiet => {
            eprintln!(
                "prepared weights written to {} (later runs map them)",
                p.display()
            )
        }
        Some(PreparedStatus::NotWritten(why)) => {
            eprintln!("warning: prepared weights not kept: {why} (--prepared-cache DIR or off to choose)")
        }
        _ => {}
    }
    let scale = DepthScale::png(args.depth_scale.unwrap_or(args.dataset.png_scale()));
    let report = batch::run_sequential(
        &jobs,
        |j| j.input.display().to_string(),
        "infer",
        args.quiet,
        |job| {
            if job.output.exists() && !args.overwrite {
                return Ok(Done::Skipped);
            }
            predict(&model, &args, job, scale, &timings).map_err(|e| format!("{e:#}"))?;
            Ok(Done::Written)
        },
    );
    if jobs.len() > 1 || !report.failed.is_empty() {
        report.print("infer");
    }
    if args.timings {
        let mut t = timings.into_inner().unwrap_or_else(|e| e.into_inner());
        t.total = started.stop();
        eprintln!("{}", serde_json::to_string(&t)?);
    }
    if jobs.len() == 1 && !report.failed.is_empty() {
        bail!("{}", report.failed[0].1);
    }
    Ok(if report.failed.is_empty() {
        Outcome::Success
    } else {
        Outcome::SomeFailed
    })
}

/// For a single image: the weights and activations are a few hundred MB of
/// fresh memory, and with transparent huge pages the kernel zeroes (and, memory
/// being fragmented, compacts) 2 MB at each fault: a one-image run spent
/// 1.5-2.8 s of system time there, against 0.5-0.7 s with them off for this
/// process (measured on this project's VMs). With the weights mapped from the
/// prepared file only the activations are fresh, and huge pages still cost
/// more: the first forward's system time 0.48-0.54 s with them, 0.12-0.25 s
/// without (6 alternating pairs, AVX2 VM, session 24). A batch keeps them: once the
/// memory is faulted in, huge pages make each later forward faster (median
/// 2.28 s against 2.65 s without, 9 forwards each).
fn no_transparent_huge_pages() {
    #[cfg(target_os = "linux")]
    // SAFETY: prctl with PR_SET_THP_DISABLE takes plain integers and only
    // changes this process's paging policy.
    unsafe {
        libc::prctl(libc::PR_SET_THP_DISABLE, 1, 0, 0, 0);
    }
}

#[cfg(feature = "cuda")]
fn cuda_device() -> Result<Device> {
    Ok(Device::new_cuda(0)?)
}

#[cfg(not(feature = "cuda"))]
fn cuda_device() -> Result<Device> {
    bail!("this p3d-tools was built without CUDA; rebuild with `cargo build --release --features cuda`")
}

/// Inputs and where each one's outputs go.
fn plan(args: &InferArgs) -> Result<Vec<Job>> {
    let input = &args.input;
    let ext = args.format.extension();
    let extras_root = args.extras_dir.clone().unwrap_or_else(|| {
        let name = args
            .out
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        args.out.with_file_name(format!("{name}_extras"))
    });
    let batch_job = |src: PathBuf, rel: &Path| Job {
        input: src,
        output: args.out.join(rel).with_extension(ext),
        extras_stem: extras_root.join(rel).with_extension(""),
    };
    let mut jobs = if input.is_dir() {
        let files = p3d_tools::io::list_files(input, &IMAGE_EXTENSIONS)?;
        if files.is_empty() {
            bail!("{}: no .png or .jpg images in this directory", input.display());
        }
        files.iter().map(|rel| batch_job(input.join(rel), rel)).collect()
    } else if is_list(input) {
        let items = batch::read_list(input)?;
        let root = args
            .root
            .clone()
            .unwrap_or_else(|| input.parent().unwrap_or(Path::new(".")).to_path_buf());
        items
            .iter()
            .map(|it| batch_job(root.join(&it.rgb), Path::new(&it.rgb)))
            .collect()
    } else if input.is_file() {
        let output = if args.out.is_dir() {
            args.out
                .join(input.file_stem().unwrap_or_default())
                .with_extension(ext)
        } else {
            DepthFormat::from_path(&args.out)?;
            args.out.clone()
        };
        vec![Job {
            input: input.clone(),
            extras_stem: output.with_extension(""),
            output,
        }]
    } else {
        bail!("{}: no such file or directory", input.display());
    };
    if let Some(shard) = args.shard {
        jobs = shard.select(jobs);
    }
    Ok(jobs)
}

fn is_list(path: &Path) -> bool {
    if p3d_tools::io::is_stdio(path) {
        return true;
    }
    let ext = path
        .extension()
        .and_then(|e| e.to_str())
        .map(|e| e.to_ascii_lowercase());
    path.is_file() && matches!(ext.as_deref(), Some("txt" | "csv"))
}

fn predict(
    model: &P3Depth,
    args: &InferArgs,
    job: &Job,
    scale: DepthScale,
    timings: &Mutex<Timings>,
) -> Result<()> {
    let clock = Clock::start();
    let rgb = read_rgb(&job.input)?;
    let place = args
        .dataset
        .placement(rgb.height() as usize, rgb.width() as usize)
        .with_context(|| job.input.display().to_string())?;
    let cut = place.cut(&rgb)?;
    let decode = clock.stop();
    let mut forwards = Vec::with_capacity(args.repeat as usize);
    let mut stages = Vec::new();
    let mut result = None;
    for _ in 0..args.repeat {
        let clock = Clock::start();
        let out = model
            .infer_rgb8(cut.as_raw(), cut.height() as usize, cut.width() as usize)
            .with_context(|| job.input.display().to_string())?;
        // The forward is done once depth_final is on the host (on CUDA it runs
        // asynchronously until then).
        let depth = map_to_vec(&out.depth_final)?;
        forwards.push(clock.stop());
        if p3d_core::profile::enabled() {
            let stage = p3d_core::profile::take()
                .into_iter()
                .map(|(name, (secs, _))| (name, secs));
            stages.push(stage.collect());
        }
        result = Some((out, depth));
    }
    let (out, (h, w, depth)) = result.expect("--repeat is at least 1");
    let clock = Clock::start();
    let depth = place.place(&DepthMap::new(w, h, depth)?)?;
    write_depth(&job.output, &depth, scale)?;

    let stem = job.extras_stem.to_string_lossy().into_owned();
    let path = |suffix: &str| PathBuf::from(format!("{stem}.{suffix}"));
    for extra in &args.save {
        match extra {
            Extra::Confidence => {
                let Some(conf) = &out.confidence else {
                    bail!("--save confidence: this model fuses without a confidence (USE_CONFIDENCE 0)");
                };
                let (h, w, c) = map_to_vec(conf)?;
                write_unit_png(&path("confidence.png"), &c, w, h)?;
                write_atomically(&path("confidence.npy"), |f| {
                    write_npy_f32(f, &[h, w], c.iter().copied())
                })?;
            }
            Extra::Offsets => {
                let (h, w, dx, dy) = offsets_to_vecs(&out.offset_refined)?;
                write_channels_npy(&path("offsets.npy"), &[&dx, &dy], w, h)?;
                let max_len = model.config().offset_threshold as f32;
                let img = offsets_to_rgb(&dx, &dy, w, h, max_len);
                p3d_tools::io::write_rgb(&path("offsets.png"), &img)?;
            }
            Extra::Planes => {
                let maps: Vec<(usize, usize, Vec<f32>)> = [&out.p, &out.q, &out.r, &out.s]
                    .iter()
                    .map(|t| map_to_vec(t))
                    .collect::<Result<_, _>>()?;
                let (h, w) = (maps[0].0, maps[0].1);
                let chans: Vec<&[f32]> = maps.iter().map(|m| m.2.as_slice()).collect();
                write_channels_npy(&path("planes.npy"), &chans, w, h)?;
            }
            Extra::Init => {
                let (h, w, d) = map_to_vec(&out.depth_init)?;
                let ext = job.output.extension().and_then(|e| e.to_str()).unwrap_or("png");
                write_depth(&path(&format!("init.{ext}")), &DepthMap::new(w, h, d)?, scale)?;
            }
        }
    }
    let mut t = timings.lock().unwrap_or_else(|e| e.into_inner());
    t.decode += decode;
    t.forwards.extend(forwards);
    t.stages.extend(stages);
    t.write += clock.stop();
    Ok(())
}
