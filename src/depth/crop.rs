//! Evaluation crops, each with the pixel bounds its reference code computes.
use crate::depth::Rect;
use crate::error::{Error, Result};

/// The KITTI-benchmark (kb) window that BTS/AdaBins/ZoeDepth/P3Depth predict.
pub const KB_HEIGHT: usize = 352;
pub const KB_WIDTH: usize = 1216;

#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Crop {
    /// NYU Eigen crop as BTS/AdaBins/ZoeDepth/P3Depth code it: rows 45:471, cols 41:601 of 480x640.
    EigenNyu,
    /// The NYU toolbox's crop (MATLAB 45:471 / 41:601, 1-based inclusive): rows 44:471, cols 40:601.
    EigenNyuToolbox,
    /// Garg et al. KITTI crop, as fractions of the image size.
    Garg,
    /// Eigen et al. KITTI crop, as fractions of the image size.
    EigenKitti,
    /// The KITTI-benchmark window: 352x1216 at top = H-352, left = (W-1216)/2.
    Kb,
    /// The whole image.
    None,
}

impl Crop {
    pub fn name(self) -> &'static str {
        match self {
            Crop::EigenNyu => "eigen-nyu",
            Crop::EigenNyuToolbox => "eigen-nyu-toolbox",
            Crop::Garg => "garg",
            Crop::EigenKitti => "eigen-kitti",
            Crop::Kb => "kb",
            Crop::None => "none",
        }
    }

    /// The crop window for an image of `height` x `width`.
    pub fn rect(self, height: usize, width: usize) -> Result<Rect> {
        // The reference code truncates `fraction * size` with int() (np.int32
        // in monodepth2); both floor for these positive values.
        let frac = |f: f64, n: usize| (f * n as f64) as usize;
        let rect = match self {
            Crop::EigenNyu => fixed(height, width, 45, 471, 41, 601)?,
            Crop::EigenNyuToolbox => fixed(height, width, 44, 471, 40, 601)?,
            Crop::Garg => Rect {
                top: frac(0.40810811, height),
                bottom: frac(0.99189189, height),
                left: frac(0.03594771, width),
                right: frac(0.96405229, width),
            },
            Crop::EigenKitti => Rect {
                top: frac(0.3324324, height),
                bottom: frac(0.91351351, height),
                left: frac(0.0359477, width),
                right: frac(0.96405229, width),
            },
            Crop::Kb => kb_window(height, width)?,
            Crop::None => Rect::full(height, width),
        };
        Ok(rect)
    }
}

impl Crop {
    /// The crop window as the reference evaluation code computes it on any
    /// image size. Quirk: every code base writes the NYU crop as
    /// `eval_mask[45:471, 41:601] = 1`, and numpy slicing clamps those bounds
    /// to the image, so on a frame other than 480x640 (ZoeDepth's DIODE and
    /// SUN RGB-D configs) the crop is the clamped window, not an error.
    /// Returns the rect and whether the crop met a size it was not made for.
    pub fn eval_rect(self, height: usize, width: usize) -> Result<(Rect, bool)> {
        let slice = |top: usize, bottom: usize, left: usize, right: usize| {
            let (b, r) = (bottom.min(height), right.min(width));
            Rect {
                top: top.min(b),
                bottom: b,
                left: left.min(r),
                right: r,
            }
        };
        let off_size = (height, width) != (480, 640);
        Ok(match self {
            Crop::EigenNyu => (slice(45, 471, 41, 601), off_size),
            Crop::EigenNyuToolbox => (slice(44, 471, 40, 601), off_size),
            _ => (self.rect(height, width)?, false),
        })
    }

    /// The size of a fixed window (kb 352x1216, the NYU Eigen crop 426x560).
    pub fn window_size(self) -> Option<(usize, usize)> {
        match self {
            Crop::Kb => Some((KB_HEIGHT, KB_WIDTH)),
            Crop::EigenNyu => Some((426, 560)),
            Crop::EigenNyuToolbox => Some((427, 561)),
            _ => None,
        }
    }
}

fn fixed(height: usize, width: usize, top: usize, bottom: usize, left: usize, right: usize) -> Result<Rect> {
    if height < bottom || width < right {
        return Err(Error::Invalid(format!(
            "the NYU Eigen crop (rows {top}:{bottom}, cols {left}:{right}) needs a 480x640 image, got {height}x{width}"
        )));
    }
    Ok(Rect {
        top,
        bottom,
        left,
        right,
    })
}

/// top = H - 352, left = (W - 1216) / 2 (integer division), as BTS computes it.
pub fn kb_window(height: usize, width: usize) -> Result<Rect> {
    if height < KB_HEIGHT || width < KB_WIDTH {
        return Err(Error::Invalid(format!(
            "the KITTI-benchmark crop needs at least {KB_HEIGHT}x{KB_WIDTH}, got {height}x{width}"
        )));
    }
    let top = height - KB_HEIGHT;
    let left = (width - KB_WIDTH) / 2;
    Ok(Rect {
        top,
        bottom: top + KB_HEIGHT,
        left,
        right: left + KB_WIDTH,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn r(top: usize, bottom: usize, left: usize, right: usize) -> Rect {
        Rect {
            top,
            bottom,
            left,
            right,
        }
    }

    #[test]
    fn nyu_crops_on_480x640() {
        assert_eq!(Crop::EigenNyu.rect(480, 640).unwrap(), r(45, 471, 41, 601));
        assert_eq!(Crop::EigenNyuToolbox.rect(480, 640).unwrap(), r(44, 471, 40, 601));
        assert_eq!(Crop::EigenNyu.rect(480, 640).unwrap().height(), 426);
        assert_eq!(Crop::EigenNyu.rect(480, 640).unwrap().width(), 560);
        assert!(Crop::EigenNyu.rect(426, 560).is_err());
        // The evaluation crop clamps like numpy slicing.
        assert_eq!(
            Crop::EigenNyu.eval_rect(480, 640).unwrap(),
            (r(45, 471, 41, 601), false)
        );
        assert_eq!(
            Crop::EigenNyu.eval_rect(768, 1024).unwrap(),
            (r(45, 471, 41, 601), true)
        );
        assert_eq!(
            Crop::EigenNyu.eval_rect(426, 560).unwrap(),
            (r(45, 426, 41, 560), true)
        );
        assert_eq!(Crop::EigenNyu.eval_rect(40, 30).unwrap().0.height(), 0);
    }

    #[test]
    fn kitti_crops_on_full_frames() {
        // The common KITTI raw sizes: 375x1242 (2011_09_26), 370x1226, 374x1238, 376x1241.
        assert_eq!(Crop::Garg.rect(375, 1242).unwrap(), r(153, 371, 44, 1197));
        assert_eq!(Crop::EigenKitti.rect(375, 1242).unwrap(), r(124, 342, 44, 1197));
        assert_eq!(Crop::Garg.rect(370, 1226).unwrap(), r(151, 366, 44, 1181));
        assert_eq!(Crop::Kb.rect(375, 1242).unwrap(), r(23, 375, 13, 1229));
        assert_eq!(Crop::Kb.rect(370, 1226).unwrap(), r(18, 370, 5, 1221));
        assert_eq!(Crop::Kb.rect(376, 1241).unwrap(), r(24, 376, 12, 1228));
    }

    #[test]
    fn kitti_crops_on_kb_frames() {
        assert_eq!(Crop::Garg.rect(352, 1216).unwrap(), r(143, 349, 43, 1172));
        assert_eq!(Crop::EigenKitti.rect(352, 1216).unwrap(), r(117, 321, 43, 1172));
        assert_eq!(Crop::Kb.rect(352, 1216).unwrap(), r(0, 352, 0, 1216));
        assert!(Crop::Kb.rect(351, 1216).is_err());
    }
}
