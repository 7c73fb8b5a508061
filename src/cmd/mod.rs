//! One module per subcommand: its arguments (with the `--help` text) and `run`.
pub mod adapt;
pub mod compare;
pub mod convert_checkpoint;
pub mod crop;
pub mod eval;
pub mod infer;
pub mod inpaint;
pub mod kitti;
pub mod kitti_submission;
pub mod nyu;
pub mod nyu_sync;
pub mod pointcloud;
pub mod resize;
pub mod viz;

/// Exit status of a command that ran to its end.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Outcome {
    /// Everything succeeded (exit 0).
    Success,
    /// Results were written but some items failed (exit 1).
    SomeFailed,
    /// A supervised child already said what went wrong: exit with its status.
    Exit(u8),
}
