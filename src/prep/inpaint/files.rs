//! Frames filled from their files, the one way `p3d-tools inpaint` and
//! `nyu sync --completed` both do it: the RGB and the raw depth decoded once,
//! the fill, the result written atomically in the output's format.
use super::{ten_metre_pixels, FillOptions, FillSolver};
use crate::io::{read_depth, read_rgb, write_depth, DepthScale};
use crate::DepthMap;
use std::collections::HashMap;
use std::path::Path;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};

/// Fills frames from files with one set of options: one solver (ordering and
/// symbolic analysis) per image size, shared by every worker, and the count of
/// the pixels at exactly 10 m that the toolbox's rule met.
#[derive(Default)]
pub struct FileFiller {
    pub opts: FillOptions,
    solvers: Mutex<HashMap<(usize, usize), Arc<FillSolver>>>,
    ten_metre_pixels: AtomicUsize,
    ten_metre_frames: AtomicUsize,
}

impl FileFiller {
    pub fn new(opts: FillOptions) -> Self {
        FileFiller {
            opts,
            ..Default::default()
        }
    }

    fn solver(&self, width: usize, height: usize) -> Result<Arc<FillSolver>, String> {
        let mut map = self.solvers.lock().unwrap_or_else(|e| e.into_inner());
        if let Some(s) = map.get(&(width, height)) {
            return Ok(s.clone());
        }
        let s = Arc::new(FillSolver::new(width, height).map_err(|e| e.to_string())?);
        map.insert((width, height), s.clone());
        Ok(s)
    }

    /// Decodes both inputs once, fills, writes `out` atomically (`.png` at
    /// `scale`, `.exr`/`.npy` in metres). `parallel`: the fill's own threads
    /// (one frame), else this thread only (frames in parallel). Errors name
    /// the file.
    pub fn fill(
        &self,
        rgb_path: &Path,
        depth_path: &Path,
        out: &Path,
        scale: DepthScale,
        parallel: bool,
    ) -> Result<(), String> {
        let rgb = read_rgb(rgb_path).map_err(|e| e.to_string())?;
        let raw = read_depth(depth_path, scale).map_err(|e| e.to_string())?;
        let tens = ten_metre_pixels(raw.data());
        if tens > 0 {
            self.ten_metre_pixels.fetch_add(tens, Ordering::Relaxed);
            self.ten_metre_frames.fetch_add(1, Ordering::Relaxed);
        }
        let (w, h) = (raw.width(), raw.height());
        if (rgb.width() as usize, rgb.height() as usize) != (w, h) {
            return Err(format!(
                "{}: RGB is {}x{} but the depth {} is {h}x{w}",
                rgb_path.display(),
                rgb.height(),
                rgb.width(),
                depth_path.display()
            ));
        }
        let solver = self.solver(w, h)?;
        let filled = if parallel {
            solver.fill(rgb.as_raw(), raw.data(), &self.opts)
        } else {
            solver.fill_sequential(rgb.as_raw(), raw.data(), &self.opts)
        };
        let filled = filled.map_err(|e| format!("{}: {e}", depth_path.display()))?;
        let map =
            DepthMap::new(w, h, filled.into_iter().map(|v| v as f32).collect()).map_err(|e| e.to_string())?;
        write_depth(out, &map, scale).map_err(|e| e.to_string())
    }

    /// What the toolbox's 10 m rule did to the frames filled so far, for
    /// stderr (`what`: the command's name); `None` when no pixel was at 10 m.
    pub fn ten_metre_note(&self, what: &str) -> Option<String> {
        let pixels = self.ten_metre_pixels.load(Ordering::Relaxed);
        let frames = self.ten_metre_frames.load(Ordering::Relaxed);
        if pixels == 0 {
            return None;
        }
        Some(if self.opts.keep_ten_metres {
            format!("{what}: kept {pixels} pixel(s) at exactly 10 m in {frames} frame(s) as measurements (--keep-10m)")
        } else {
            format!(
                "{what}: the toolbox's rule treated {pixels} pixel(s) at exactly 10 m in {frames} frame(s) as \
                 missing (NYU's clamp value; a real depth on KITTI, 2560/256); --keep-10m keeps them"
            )
        })
    }
}
