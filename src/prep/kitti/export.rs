//! From the raw tree to maps: one split frame's depth, with the calibration of
//! each date read once, and the sparse form the maps are kept in until the
//! `gt_depths.npz` is written.
use super::calib::Projection;
use super::split::RawFrame;
use super::velodyne::{depth_from_scan, VelodyneDepth};
use crate::error::{Error, Result};
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::Mutex;

/// Which camera a frame is projected into.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Camera {
    /// Always this one (2 or 3). monodepth2's `export_gt_depth.py` uses 2 for
    /// every line, reading the side token and ignoring it.
    Fixed(u8),
    /// The split line's side: l -> 2, r -> 3 (monodepth2's training-time
    /// `KITTIRAWDataset.get_depth`).
    Side,
}

/// `generate_depth_map`'s arguments beyond the files.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct VelodyneOptions {
    pub camera: Camera,
    /// Depth = the point's Velodyne x instead of its projective depth
    /// (`vel_depth=True`, what `export_gt_depth.py` passes).
    pub vel_depth: bool,
}

impl VelodyneOptions {
    /// What `export_gt_depth.py --split eigen` computes: camera 2, `vel_depth=True`.
    pub const EXPORT_GT_DEPTH: VelodyneOptions = VelodyneOptions {
        camera: Camera::Fixed(2),
        vel_depth: true,
    };
}

/// Reads each date's calibration once per camera, for all workers.
#[derive(Default)]
pub struct RawTree {
    root: PathBuf,
    projections: Mutex<HashMap<(String, u8), std::result::Result<Projection, String>>>,
}

impl RawTree {
    pub fn new(root: &Path) -> Self {
        RawTree {
            root: root.to_path_buf(),
            projections: Default::default(),
        }
    }

    fn projection(&self, date: &str, cam: u8) -> Result<Projection> {
        let key = (date.to_string(), cam);
        if let Some(p) = self
            .projections
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .get(&key)
        {
            return p.clone().map_err(Error::Invalid);
        }
        let dir = self.root.join(date);
        let p = Projection::from_calib_dir(&dir, cam).map_err(|e| e.to_string());
        self.projections
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .insert(key, p.clone());
        p.map_err(Error::Invalid)
    }

    /// The depth of one split frame, as `generate_depth_map` gives it.
    pub fn depth(&self, frame: &RawFrame, opts: &VelodyneOptions) -> Result<VelodyneDepth> {
        let drive = self.root.join(&frame.folder);
        if !drive.is_dir() {
            return Err(Error::format(
                &drive,
                format!(
                    "the drive folder of split line {} does not exist under --raw",
                    frame.line
                ),
            ));
        }
        let cam = match opts.camera {
            Camera::Fixed(c) => c,
            Camera::Side => frame.side.camera(),
        };
        let proj = self.projection(frame.date(), cam)?;
        depth_from_scan(&frame.scan_path(&self.root), &proj, opts.vel_depth)
    }
}

/// A map as float32 non-zeros (about 0.6 % of a KITTI frame's pixels), kept
/// for the `.npz` while the batch runs.
#[derive(Clone, Debug, PartialEq)]
pub struct SparseMap {
    pub height: usize,
    pub width: usize,
    pub entries: Vec<(u32, f32)>,
}

impl SparseMap {
    /// The float64 map rounded to float32 (`gt_depth.astype(np.float32)`).
    pub fn from_depth(d: &VelodyneDepth) -> Self {
        SparseMap {
            height: d.height,
            width: d.width,
            entries: d
                .depth
                .iter()
                .enumerate()
                .filter(|(_, v)| **v != 0.0)
                .map(|(i, v)| (i as u32, *v as f32))
                .collect(),
        }
    }

    pub fn dense(&self) -> Vec<f32> {
        let mut out = vec![0.0f32; self.height * self.width];
        for &(i, v) in &self.entries {
            out[i as usize] = v;
        }
        out
    }
}

/// `np.savez_compressed(path, data=np.array(maps))` (export_gt_depth.py), atomically.
pub fn write_gt_depths_npz(path: &Path, maps: &[SparseMap]) -> Result<()> {
    let shapes: Vec<[usize; 2]> = maps.iter().map(|m| [m.height, m.width]).collect();
    crate::io::write_atomically(path, |f| {
        crate::io::write_npz_maps(f, "data", &shapes, |k| maps[k].dense())
    })
}
