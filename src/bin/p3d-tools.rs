//! The `p3d-tools` binary: parse the command line, dispatch to `cmd/`, map the
//! outcome to an exit status (0 ok, 1 some items failed, 2 error).
use clap::{CommandFactory, FromArgMatches, Parser, Subcommand};
use std::process::ExitCode;

#[path = "../cmd/mod.rs"]
mod cmd;

/// mimalloc keeps freed image-sized buffers for reuse instead of returning them
/// to the kernel (glibc's default), which made page faults a fifth of `eval`'s time.
#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

extern "C" {
    /// mimalloc's option setter (in the library libmimalloc-sys links).
    fn mi_option_set(option: std::ffi::c_int, value: std::ffi::c_long);
}

/// `mi_option_purge_delay`'s position in `mi_option_e`, the same (15) in mimalloc
/// 2 and in mimalloc 3, which libmimalloc-sys builds by default (its bindings skip
/// the option).
const MI_OPTION_PURGE_DELAY: std::ffi::c_int = 15;

/// Never hand freed memory back to the kernel: by default mimalloc purges it
/// after 10 ms, and the next image's buffers (or the next layer's activations)
/// fault it in again, and page faults are expensive on this project's VMs:
/// 21 835 page faults for one `infer` image, 6 063 without purging; 4 754 and
/// 630 for a 654-pair `eval`. Memory in use still peaks where it did; it is
/// only not returned before exit.
fn tune_allocator() {
    // SAFETY: sets an integer option before any thread starts.
    unsafe { mi_option_set(MI_OPTION_PURGE_DELAY, -1) }
}

/// Data preparation, evaluation and inference for monocular depth estimation
/// (P3Depth, CVPR 2022): numbers that match the published code bases.
#[derive(Parser, Debug)]
#[command(
    name = "p3d-tools",
    version,
    propagate_version = true,
    args_override_self = true
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Score predictions against ground truth (metrics under a named protocol).
    Eval(cmd::eval::EvalArgs),
    /// Compare two prediction sets: paired differences, intervals, p-values.
    Compare(cmd::compare::CompareArgs),
    /// Fill the holes of raw depth maps (NYU toolbox colorization, exact).
    Inpaint(cmd::inpaint::InpaintArgs),
    /// NYU Depth v2: extract the labeled set and its split; sync the raw dumps into BTS's training set.
    Nyu(cmd::nyu::NyuArgs),
    /// Resize RGB images and depth maps (depth never blends across holes).
    Resize(cmd::resize::ResizeArgs),
    /// Cut RGB images and depth maps to an evaluation crop (eigen-nyu, garg, kb, ...).
    Crop(cmd::crop::CropArgs),
    /// Predict depth with the P3Depth network (official test framing for NYU/KITTI).
    Infer(cmd::infer::InferArgs),
    /// Convert a .ckpt/.pth/.safetensors checkpoint to .safetensors.
    ConvertCheckpoint(cmd::convert_checkpoint::ConvertArgs),
    /// Normalize a zero-shot test set (ScanNet, SUN-RGBD, DIODE, ETH3D, iBims-1, NYU, KITTI) to one layout.
    Adapt(cmd::adapt::AdaptArgs),
    /// Back-project a depth map with its RGB to a coloured PLY point cloud.
    Pointcloud(cmd::pointcloud::PointcloudArgs),
    /// Colour-mapped depth, error maps, RGB | GT | prediction | error strips, iBims-1 boundaries and planes.
    Viz(cmd::viz::VizArgs),
    /// KITTI raw: Velodyne depth ground truth exactly as monodepth2 makes it (and its gt_depths.npz).
    Kitti(cmd::kitti::KittiArgs),
    /// Check KITTI depth-benchmark test predictions as the server does, and zip them for upload.
    KittiSubmission(cmd::kitti_submission::KittiSubmissionArgs),
    /// Print a shell completion script, e.g. `p3d-tools completions bash > /etc/bash_completion.d/p3d-tools`.
    Completions {
        /// The shell: bash, zsh, fish or powershell.
        #[arg(value_enum)]
        shell: clap_complete::Shell,
    },
    /// Write one man page per subcommand into DIR, e.g. `p3d-tools man /usr/local/share/man/man1`.
    Man {
        /// The folder for p3d-tools.1, p3d-tools-eval.1, ... (created if missing).
        dir: std::path::PathBuf,
    },
}

/// On SIGINT, SIGTERM or SIGHUP: delete the temporary files being written,
/// then end by the signal's default action (so shells and make see 130, 143),
/// leaving only whole outputs.
fn remove_temporaries_on_signals() {
    use signal_hook::consts::{SIGHUP, SIGINT, SIGTERM};
    let Ok(mut signals) = signal_hook::iterator::Signals::new([SIGINT, SIGTERM, SIGHUP]) else {
        return; // no handler: the default action, as before
    };
    std::thread::spawn(move || {
        if let Some(signal) = signals.forever().next() {
            let _held = p3d_tools::io::remove_in_flight();
            let _ = signal_hook::low_level::emulate_default_handler(signal);
            std::process::exit(128 + signal);
        }
    });
}

fn main() -> ExitCode {
    tune_allocator();
    remove_temporaries_on_signals();
    // `--version` also names the HDF5 library `nyu extract` reads with, asked of
    // the library itself; only then, so that no other command starts HDF5 here.
    let mut command = Cli::command();
    if std::env::args_os().skip(1).any(|a| a == "--version") {
        let (major, minor, release) = p3d_tools::prep::nyu::hdf5_version();
        command = command.long_version(format!(
            "{}\nHDF5 {major}.{minor}.{release} (built from hdf5-metno-src, linked statically)",
            env!("CARGO_PKG_VERSION")
        ));
    }
    let cli = Cli::from_arg_matches(&command.get_matches()).unwrap_or_else(|e| e.exit());
    let outcome = match cli.command {
        Command::Eval(args) => cmd::eval::run(args),
        Command::Compare(args) => cmd::compare::run(args),
        Command::Inpaint(args) => cmd::inpaint::run(args),
        Command::Nyu(args) => cmd::nyu::run(args),
        Command::Resize(args) => cmd::resize::run(args),
        Command::Crop(args) => cmd::crop::run(args),
        Command::Infer(args) => cmd::infer::run(args),
        Command::ConvertCheckpoint(args) => cmd::convert_checkpoint::run(args),
        Command::Adapt(args) => cmd::adapt::run(args),
        Command::Pointcloud(args) => cmd::pointcloud::run(args),
        Command::Viz(args) => cmd::viz::run(args),
        Command::KittiSubmission(args) => cmd::kitti_submission::run(args),
        Command::Kitti(args) => cmd::kitti::run(args),
        Command::Completions { shell } => {
            clap_complete::generate(shell, &mut Cli::command(), "p3d-tools", &mut std::io::stdout());
            Ok(cmd::Outcome::Success)
        }
        Command::Man { dir } => write_man_pages(&dir),
    };
    // The exit-status convention (README): 0 all done; 1 finished but some items
    // failed (listed); 2 bad arguments or unreadable required input (clap's usage
    // errors exit 2 too); SIGINT/SIGTERM end the process by their default action,
    // which shells and make report as 130/143, and atomic writes leave no partial file.
    match outcome {
        Ok(cmd::Outcome::Success) => ExitCode::SUCCESS,
        Ok(cmd::Outcome::SomeFailed) => ExitCode::from(1),
        Ok(cmd::Outcome::Exit(code)) => ExitCode::from(code),
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::from(2)
        }
    }
}

/// `p3d-tools man DIR`: p3d-tools.1 and one page per subcommand (and nested
/// subcommand), e.g. p3d-tools-viz-strip.1.
fn write_man_pages(dir: &std::path::Path) -> anyhow::Result<cmd::Outcome> {
    use anyhow::Context;
    std::fs::create_dir_all(dir).with_context(|| format!("{}: cannot create the folder", dir.display()))?;
    fn write(cmd: clap::Command, name: String, dir: &std::path::Path) -> anyhow::Result<()> {
        let cmd = cmd.name(name.clone());
        let path = dir.join(format!("{name}.1"));
        p3d_tools::io::write_atomically(&path, |f| {
            clap_mangen::Man::new(cmd.clone()).render(f)?;
            Ok(())
        })
        .with_context(|| format!("writing {}", path.display()))?;
        for sub in cmd.get_subcommands().filter(|s| s.get_name() != "help") {
            write(sub.clone(), format!("{name}-{}", sub.get_name()), dir)?;
        }
        Ok(())
    }
    let mut top = Cli::command();
    top.build();
    write(top, "p3d-tools".into(), dir)?;
    Ok(cmd::Outcome::Success)
}
