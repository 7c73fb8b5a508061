//! The frames of a KITTI split file: monodepth2's (`<date>/<drive> <frame> l|r`)
//! or BTS's (`<date>/<drive>/image_0C/data/<frame>.png <depth|None> <focal>`).
use crate::error::{Error, Result};
use std::path::{Path, PathBuf};

/// The camera side of a split line: `l` (image_02) or `r` (image_03).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Side {
    Left,
    Right,
}

impl Side {
    /// The camera monodepth2's dataset uses for the side (`KITTIRAWDataset.side_map`).
    pub fn camera(self) -> u8 {
        match self {
            Side::Left => 2,
            Side::Right => 3,
        }
    }
}

/// One frame of a split: `2011_09_26/2011_09_26_drive_0002_sync`, 69, l.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct RawFrame {
    /// `<date>/<drive>`, as the split writes it.
    pub folder: String,
    pub frame: u64,
    pub side: Side,
    /// The line (1-based), for messages.
    pub line: usize,
}

impl RawFrame {
    /// `<date>`: the calibration folder (monodepth2: `folder.split("/")[0]`).
    pub fn date(&self) -> &str {
        self.folder.split('/').next().unwrap_or("")
    }

    /// The scan: `<raw>/<folder>/velodyne_points/data/<frame:010>.bin`.
    pub fn scan_path(&self, raw: &Path) -> PathBuf {
        raw.join(&self.folder)
            .join("velodyne_points/data")
            .join(format!("{:010}.bin", self.frame))
    }

    /// `<date>/<drive>/<frame:010>` (the output's relative path without extension).
    pub fn id(&self) -> String {
        format!("{}/{:010}", self.folder, self.frame)
    }
}

/// Reads a split file of either format (decided per line).
pub fn read_split(path: &Path) -> Result<Vec<RawFrame>> {
    let text = crate::io::read_text(path)?;
    parse_split(&text, path)
}

pub fn parse_split(text: &str, path: &Path) -> Result<Vec<RawFrame>> {
    let mut out = Vec::new();
    for (n, line) in text.lines().enumerate() {
        let cols: Vec<&str> = line.split_whitespace().collect();
        if cols.is_empty() {
            continue;
        }
        let bad = |why: &str| {
            Error::format(
                path,
                format!(
                    "line {}: {why} in {line:?} (expected monodepth2's `<date>/<drive> <frame> l|r` \
                     or BTS's `<date>/<drive>/image_02/data/<frame>.png <depth> <focal>`)",
                    n + 1
                ),
            )
        };
        let frame = if cols.len() == 3 && matches!(cols[2], "l" | "r") {
            // monodepth2: folder, frame index, side.
            let index: u64 = cols[1].parse().map_err(|_| bad("the frame is not a number"))?;
            let side = if cols[2] == "l" { Side::Left } else { Side::Right };
            RawFrame {
                folder: cols[0].trim_end_matches('/').to_string(),
                frame: index,
                side,
                line: n + 1,
            }
        } else {
            // BTS: the image path names the drive, the camera and the frame.
            let parts: Vec<&str> = cols[0].split('/').collect();
            let Some(k) = parts.iter().position(|p| *p == "image_02" || *p == "image_03") else {
                return Err(bad("no image_02/image_03 in the first path"));
            };
            if k < 1 {
                return Err(bad("no <date>/<drive> before the camera folder"));
            }
            let stem = Path::new(parts[parts.len() - 1])
                .file_stem()
                .and_then(|s| s.to_str())
                .unwrap_or("");
            let index: u64 = stem
                .parse()
                .map_err(|_| bad("the image's file name is not a frame number"))?;
            RawFrame {
                folder: parts[..k].join("/"),
                frame: index,
                side: if parts[k] == "image_02" {
                    Side::Left
                } else {
                    Side::Right
                },
                line: n + 1,
            }
        };
        if frame.folder.is_empty() || frame.folder.split('/').any(|c| c == ".." || c.is_empty()) {
            return Err(bad("the drive folder is empty or climbs out of --raw"));
        }
        out.push(frame);
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn both_formats() {
        let p = Path::new("s.txt");
        let f = parse_split(
            "2011_09_26/2011_09_26_drive_0002_sync 0000000069 l\n\n\
             2011_09_26/2011_09_26_drive_0002_sync/image_03/data/0000000005.png None 721.5377\n",
            p,
        )
        .unwrap();
        assert_eq!(f[0].id(), "2011_09_26/2011_09_26_drive_0002_sync/0000000069");
        assert_eq!((f[0].side, f[0].date()), (Side::Left, "2011_09_26"));
        assert_eq!(f[1].frame, 5);
        assert_eq!(f[1].side.camera(), 3);
        assert_eq!(f[1].folder, "2011_09_26/2011_09_26_drive_0002_sync");
        assert!(parse_split("a/b x l\n", p)
            .unwrap_err()
            .to_string()
            .contains("line 1"));
        assert!(parse_split("../b 1 l\n", p).is_err());
    }
}
