//! KITTI raw data: the Velodyne ground truth as monodepth2 makes it.
//!
//! - [`calib`]: `calib_cam_to_cam.txt` / `calib_velo_to_cam.txt` as
//!   `kitti_utils.read_calib_file` reads them, and the projection matrix;
//! - [`velodyne`]: `generate_depth_map` on a `.bin` scan (its quirks kept);
//! - [`split`]: the frames of a monodepth2 or BTS split file;
//! - [`export`]: one frame from the raw tree to its map, and the maps to
//!   `gt_depths.npz` as `export_gt_depth.py` writes it.
//!
//! The completed (dense) maps P3Depth trains on are `inpaint`'s work
//! ([`crate::prep::inpaint`]); only their paths are KITTI's, see
//! [`completed_path`].
pub mod calib;
pub mod export;
pub mod split;
pub mod velodyne;

pub use calib::Projection;
pub use split::{read_split, RawFrame, Side};
pub use velodyne::{generate_depth_map, read_scan, VelodyneDepth};

/// Where P3Depth's KITTI loader reads the completed map of an annotated one:
/// the path with its `groundtruth` component replaced by `completed`
/// (`.../proj_depth/groundtruth/image_02/X.png` -> `.../proj_depth/completed/image_02/X.png`).
/// `None` where no component is `groundtruth`.
pub fn completed_path(depth: &str) -> Option<String> {
    let parts: Vec<&str> = depth.split('/').collect();
    let k = parts.iter().rposition(|p| *p == "groundtruth")?;
    let mut out: Vec<&str> = parts.clone();
    out[k] = "completed";
    Some(out.join("/"))
}

#[cfg(test)]
mod tests {
    #[test]
    fn completed_paths_replace_the_groundtruth_folder() {
        assert_eq!(
            super::completed_path(
                "2011_09_26_drive_0001_sync/proj_depth/groundtruth/image_02/0000000005.png"
            )
            .as_deref(),
            Some("2011_09_26_drive_0001_sync/proj_depth/completed/image_02/0000000005.png")
        );
        assert_eq!(super::completed_path("a/b.png"), None);
    }
}
