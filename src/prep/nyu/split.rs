//! The official split of the labeled set and the conventions every layout
//! shares: how a frame is numbered and named, which depths and RGB format are
//! written, and the RGB frame itself.

/// Frames in the official labeled set.
pub const OFFICIAL_FRAMES: usize = 1449;
/// The focal length (pixels) that BTS-style split files put in their third column.
pub const FOCAL: &str = "518.8579";
/// Depth PNGs store millimetres.
pub const DEPTH_PNG_SCALE: f32 = 1000.0;

const TEST_1BASED: &str = include_str!("../../../fixtures/splits/nyu_labeled_test_1based.txt");
const TRAIN_1BASED: &str = include_str!("../../../fixtures/splits/nyu_labeled_train_1based.txt");

/// One half of the official split (`testNdxs` / `trainNdxs` of the toolbox's `splits.mat`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Split {
    Test,
    Train,
}

impl Split {
    pub fn name(self) -> &'static str {
        match self {
            Split::Test => "test",
            Split::Train => "train",
        }
    }

    /// The list that `--layout flat` writes for this split: `nyu_labeled_test.txt`.
    pub fn list_name(self) -> String {
        format!("nyu_labeled_{}.txt", self.name())
    }

    /// BTS's name for this split's list: `nyudepthv2_test_files_with_gt.txt`.
    pub fn bts_list_name(self) -> String {
        format!("nyudepthv2_{}_files_with_gt.txt", self.name())
    }
}

/// The official split as sorted 1-based frame indices: 654 test, 795 train frames,
/// together exactly `1..=1449`.
pub fn official_split(split: Split) -> Vec<usize> {
    let text = match split {
        Split::Test => TEST_1BASED,
        Split::Train => TRAIN_1BASED,
    };
    text.split_whitespace()
        .map(|t| {
            t.parse()
                .expect("the embedded split files hold one integer per line")
        })
        .collect()
}

/// The official split that 1-based frame `index` belongs to (`None` beyond 1449).
pub fn split_of(index: usize) -> Option<Split> {
    use std::sync::OnceLock;
    static TEST: OnceLock<std::collections::HashSet<usize>> = OnceLock::new();
    let test = TEST.get_or_init(|| official_split(Split::Test).into_iter().collect());
    match index {
        0 => None,
        i if i > OFFICIAL_FRAMES => None,
        i if test.contains(&i) => Some(Split::Test),
        _ => Some(Split::Train),
    }
}

/// The folder layout and conventions of [`extract`](crate::prep::nyu::extract::extract)'s output.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, clap::ValueEnum, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Layout {
    /// BTS's official_splits tree: {test,train}/SCENE_TYPE/rgb_NNNNN.jpg and
    /// sync_depth_NNNNN.png, raw depth truncated to mm, black boundary, BTS's lists
    Bts,
    /// One folder: rgb_NNNNN.png (whole frame), sync_depth_NNNNN.png (filled or raw,
    /// rounded to mm), nyu_labeled_{test,train}.txt
    Flat,
}

impl Layout {
    pub fn name(self) -> &'static str {
        match self {
            Layout::Bts => "bts",
            Layout::Flat => "flat",
        }
    }
}

/// The RGB file format of [`Layout::Bts`].
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, clap::ValueEnum, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum RgbFormat {
    /// JPEG as OpenCV's cv2.imwrite writes it (quality 95, 4:2:0, libjpeg-turbo): BTS's files
    Jpg,
    /// The same pixels (black boundary included) losslessly, as 8-bit RGB PNG
    Png,
}

impl RgbFormat {
    /// The flag value and file extension: `jpg` or `png`.
    pub fn name(self) -> &'static str {
        match self {
            RgbFormat::Jpg => "jpg",
            RgbFormat::Png => "png",
        }
    }
}

/// Which depth dataset to extract.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, clap::ValueEnum, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum DepthKind {
    /// `depths`: the toolbox's colorization fill, no holes.
    Filled,
    /// `rawDepths`: the projected Kinect depth, 0 where there was no measurement.
    Raw,
}

impl DepthKind {
    /// The flag value: `filled` or `raw`.
    pub fn name(self) -> &'static str {
        match self {
            DepthKind::Filled => "filled",
            DepthKind::Raw => "raw",
        }
    }

    /// The dataset's name in the .mat file.
    pub fn dataset(self) -> &'static str {
        match self {
            DepthKind::Filled => "depths",
            DepthKind::Raw => "rawDepths",
        }
    }
}

/// How a 1-based frame index becomes the number in `rgb_%05d.png`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, clap::ValueEnum, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Numbering {
    /// 0-based: frame k is `rgb_{k-1}`, as BTS names its files and lists them
    /// in nyudepthv2_test_files_with_gt.txt
    // (BTS's utils/extract_official_train_test_set_from_mat.py writes frame
    // `i + 1` of splits.mat as `rgb_%05d % i`; every code base that reuses its
    // split files, P3Depth's included, expects these names.)
    Bts,
    /// 1-based: frame k is `rgb_{k}`, MATLAB's index and the number in splits.mat
    Matlab,
}

impl Numbering {
    /// The flag value: `bts` or `matlab`.
    pub fn name(self) -> &'static str {
        match self {
            Numbering::Bts => "bts",
            Numbering::Matlab => "matlab",
        }
    }

    /// The number in the file names of 1-based frame `index`.
    pub fn file_number(self, index: usize) -> usize {
        match self {
            Numbering::Bts => index - 1,
            Numbering::Matlab => index,
        }
    }

    pub fn rgb_name(self, index: usize) -> String {
        format!("rgb_{:05}.png", self.file_number(index))
    }

    pub fn depth_name(self, index: usize) -> String {
        format!("sync_depth_{:05}.png", self.file_number(index))
    }

    /// One line of a BTS-style split file: `rgb_00000.png sync_depth_00000.png 518.8579`.
    pub fn list_line(self, index: usize) -> String {
        format!("{} {} {FOCAL}", self.rgb_name(index), self.depth_name(index))
    }
}

/// An 8-bit RGB frame, row-major, `width * height * 3` bytes (R, G, B per pixel).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Rgb {
    pub width: usize,
    pub height: usize,
    pub data: Vec<u8>,
}

impl Rgb {
    pub fn pixel(&self, row: usize, col: usize) -> [u8; 3] {
        let i = (row * self.width + col) * 3;
        [self.data[i], self.data[i + 1], self.data[i + 2]]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn official_split_is_the_toolbox_split() {
        let test = official_split(Split::Test);
        let train = official_split(Split::Train);
        assert_eq!((test.len(), train.len()), (654, 795));
        assert!(test.windows(2).all(|w| w[0] < w[1]));
        assert!(train.windows(2).all(|w| w[0] < w[1]));
        let mut all: Vec<usize> = test.iter().chain(&train).copied().collect();
        all.sort_unstable();
        assert_eq!(all, (1..=OFFICIAL_FRAMES).collect::<Vec<_>>());
        assert_eq!(&test[..5], &[1, 2, 9, 14, 15]);
    }

    #[test]
    fn numbering() {
        assert_eq!(Numbering::Bts.rgb_name(1), "rgb_00000.png");
        assert_eq!(Numbering::Matlab.depth_name(1449), "sync_depth_01449.png");
        assert_eq!(
            Numbering::Bts.list_line(46),
            "rgb_00045.png sync_depth_00045.png 518.8579"
        );
    }

    #[test]
    fn split_of_follows_the_official_split() {
        assert_eq!(split_of(1), Some(Split::Test));
        assert_eq!(split_of(3), Some(Split::Train));
        let test = official_split(Split::Test);
        let counted = (1..=OFFICIAL_FRAMES)
            .filter(|&i| split_of(i) == Some(Split::Test))
            .collect::<Vec<_>>();
        assert_eq!(counted, test);
        assert_eq!(split_of(0), None);
        assert_eq!(split_of(1450), None);
    }
}
