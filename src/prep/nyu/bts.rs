//! BTS's conventions for the labeled set (`utils/extract_official_train_test_set_from_mat.py`
//! and its shipped lists), quirks included, in one place: the black boundary,
//! the uint16 cast of the depth, and the order of the test list.
use crate::error::Result;
use crate::io::write_atomically;
use crate::prep::nyu::split::{Rgb, RgbFormat, FOCAL};
use std::io::Write;
use std::path::Path;

/// The pixels BTS keeps of each frame, rows 7..474 and columns 7..632 (its
/// `image_black_boundary[7:474, 7:632, :] = image[7:474, 7:632, :]`); the rest
/// is set to 0. On frames smaller than 480 x 640 the ranges are clipped.
pub const BTS_KEPT_ROWS: std::ops::Range<usize> = 7..474;
pub const BTS_KEPT_COLS: std::ops::Range<usize> = 7..632;

/// Sets every pixel outside [`BTS_KEPT_ROWS`] x [`BTS_KEPT_COLS`] to black.
pub fn black_boundary(rgb: &mut Rgb) {
    let (w, h) = (rgb.width, rgb.height);
    let cols = BTS_KEPT_COLS.start.min(w)..BTS_KEPT_COLS.end.min(w);
    for (row, line) in rgb.data.chunks_exact_mut(w * 3).enumerate().take(h) {
        if BTS_KEPT_ROWS.contains(&row) {
            line[..cols.start * 3].fill(0);
            line[cols.end * 3..].fill(0);
        } else {
            line.fill(0);
        }
    }
}

/// One depth value as BTS stores it: `(depth_raw * 1000.0).astype(np.uint16)`.
/// The product is taken in the dataset's precision (`single`: float32 for the
/// real file, since numpy keeps float32 when a float32 array meets a Python
/// float; 30 pixels of the golden file differ from a float64 product), then
/// cast by [`numpy_astype_u16`].
pub fn bts_depth_mm(metres: f64, single: bool) -> u16 {
    let mm = if single {
        f64::from(metres as f32 * 1000.0f32)
    } else {
        metres * 1000.0
    };
    numpy_astype_u16(mm)
}

/// numpy's `astype(np.uint16)` of a float on x86-64 (numpy 1.26 and 2.x alike,
/// checked): in range it truncates toward zero (1234.99 -> 1234, -0.7 -> 0).
/// Out of range C leaves the cast undefined and numpy inherits what the compiler
/// emits, a truncating conversion to int32 of which the low 16 bits are kept: so
/// 70000.0 -> 4464 (wraps mod 65536), -1.5 -> 65535, and NaN, +-inf and
/// |v| >= 2^31 (int32's "indefinite" 0x80000000) -> 0. The faithful mode copies
/// that quirk here, in one place; the real `rawDepths` (0 to ~10 m) never reach it.
pub fn numpy_astype_u16(v: f64) -> u16 {
    if v.is_nan() || v.abs() >= 2_147_483_648.0 {
        0
    } else {
        (v as i32) as u16
    }
}

/// One frame of a BTS list: the 1-based frame and its scene folder.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct BtsEntry {
    pub index: usize,
    pub scene: String,
}

/// Lines of BTS's shipped `nyudepthv2_test_files_with_gt.txt` that are out of
/// path order, as (scene folder, 0-based frame, the frame it directly follows): the file is sorted by path except these 19 lines (e.g.
/// `bathroom/rgb_00669.jpg` comes after `bathroom/rgb_00696.jpg`), for no rule
/// we know of. The faithful order copies them; applied in this order, they turn
/// the sorted list of the complete file into BTS's, line for line.
const BTS_TEST_LIST_DISORDER: [(&str, usize, usize); 19] = [
    ("bathroom", 669, 696),
    ("bedroom", 179, 279),
    ("bedroom", 536, 280),
    ("bedroom", 960, 536),
    ("bedroom", 1000, 960),
    ("bedroom", 1052, 1000),
    ("bedroom", 1092, 1052),
    ("bedroom", 1122, 1092),
    ("bedroom", 1150, 1122),
    ("dining_room", 1386, 1410),
    ("kitchen", 198, 570),
    ("kitchen", 776, 758),
    ("kitchen", 811, 776),
    ("kitchen", 844, 811),
    ("living_room", 582, 1207),
    ("living_room", 1247, 1208),
    ("living_room", 1277, 1247),
    ("living_room", 1302, 1277),
    ("office", 37, 637),
];

/// The lines of a BTS list in BTS's order: `scene/rgb_%05d.jpg
/// scene/sync_depth_%05d.png 518.8579` (0-based numbers; `.png` RGB names with
/// [`RgbFormat::Png`]), sorted by path as BTS's lists are, with the shipped test
/// list's out-of-order lines (`BTS_TEST_LIST_DISORDER`) moved where BTS has
/// them when both frames of a pair are listed in BTS's scene for them.
pub fn bts_list_lines(entries: &[BtsEntry], rgb: RgbFormat) -> Vec<String> {
    let mut rows: Vec<(String, usize, String)> = entries
        .iter()
        .map(|e| {
            let n = e.index - 1;
            let line = format!(
                "{s}/rgb_{n:05}.{ext} {s}/sync_depth_{n:05}.png {FOCAL}",
                s = e.scene,
                ext = rgb.name()
            );
            (line, n, e.scene.clone())
        })
        .collect();
    rows.sort();
    rows.dedup();
    // Only where both frames carry the scene they have in BTS's list (the
    // real file's sceneTypes): other files are plainly sorted.
    for (scene, moved, after) in BTS_TEST_LIST_DISORDER {
        let Some(from) = rows.iter().position(|r| r.1 == moved && r.2 == scene) else {
            continue;
        };
        let Some(anchor) = rows.iter().position(|r| r.1 == after && r.2 == scene) else {
            continue;
        };
        let row = rows.remove(from);
        let anchor = if anchor > from { anchor - 1 } else { anchor };
        rows.insert(anchor + 1, row);
    }
    rows.into_iter().map(|r| r.0).collect()
}

/// Writes a BTS list ([`bts_list_lines`]) atomically, every line ending in a
/// newline as in the golden lists (BTS's shipped test list lacks the final one).
pub fn write_bts_list(path: &Path, entries: &[BtsEntry], rgb: RgbFormat) -> Result<()> {
    let lines = bts_list_lines(entries, rgb);
    write_atomically(path, |file| {
        for line in &lines {
            writeln!(file, "{line}")?;
        }
        Ok(())
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn astype_u16_truncates_and_wraps_like_numpy() {
        // Values from numpy 1.26.4 / 2.4 on x86-64: np.array([...]).astype(np.uint16).
        let cases = [
            (1234.99, 1234),
            (0.999, 0),
            (-0.7, 0),
            (65535.9, 65535),
            (65536.0, 0),
            (70000.0, 4464),
            (-1.5, 65535),
            (3e9, 0),
            (f64::NAN, 0),
            (f64::INFINITY, 0),
            (f64::NEG_INFINITY, 0),
        ];
        for (v, want) in cases {
            assert_eq!(numpy_astype_u16(v), want, "{v}");
        }
    }

    #[test]
    fn bts_depth_multiplies_in_the_file_precision() {
        // 0.7f32 * 1000 rounds to 700 in float32 but is 699.99998... in float64
        // (numpy: 700 for the float32 array, 699 after .astype(np.float64)).
        let m = f64::from(0.7f32);
        assert_eq!(bts_depth_mm(m, true), 700);
        assert_eq!(bts_depth_mm(m, false), 699);
        assert_eq!(bts_depth_mm(0.0, true), 0);
        assert_eq!(bts_depth_mm(2.5, true), 2500);
    }

    #[test]
    fn black_boundary_keeps_rows_7_to_473_and_cols_7_to_631() {
        let (w, h) = (640, 480);
        let mut rgb = Rgb {
            width: w,
            height: h,
            data: vec![200; w * h * 3],
        };
        black_boundary(&mut rgb);
        for (row, col, kept) in [
            (6, 100, false),
            (7, 7, true),
            (473, 631, true),
            (474, 100, false),
            (100, 6, false),
            (100, 632, false),
            (0, 0, false),
            (479, 639, false),
        ] {
            let want = if kept { [200; 3] } else { [0; 3] };
            assert_eq!(rgb.pixel(row, col), want, "row {row} col {col}");
        }
        let kept = rgb.data.iter().filter(|&&v| v == 200).count();
        assert_eq!(kept, (474 - 7) * (632 - 7) * 3);
        // A frame smaller than the boundary is all black, not a panic.
        let mut tiny = Rgb {
            width: 4,
            height: 3,
            data: vec![9; 36],
        };
        black_boundary(&mut tiny);
        assert!(tiny.data.iter().all(|&v| v == 0));
    }

    #[test]
    fn bts_list_is_sorted_by_path_with_the_shipped_disorder() {
        let e = |index, scene: &str| BtsEntry {
            index,
            scene: scene.into(),
        };
        let entries = [
            e(6, "living_room"),
            e(4, "kitchen"),
            e(1, "office_kitchen"),
            e(2, "office"),
        ];
        assert_eq!(
            bts_list_lines(&entries, RgbFormat::Jpg),
            [
                "kitchen/rgb_00003.jpg kitchen/sync_depth_00003.png 518.8579",
                "living_room/rgb_00005.jpg living_room/sync_depth_00005.png 518.8579",
                "office/rgb_00001.jpg office/sync_depth_00001.png 518.8579",
                "office_kitchen/rgb_00000.jpg office_kitchen/sync_depth_00000.png 518.8579",
            ]
        );
        // bathroom 669 follows 696 as in BTS's file, when both are there and in one scene.
        let names = |entries: &[BtsEntry]| -> Vec<String> {
            bts_list_lines(entries, RgbFormat::Png)
                .iter()
                .map(|l| l.split(' ').next().unwrap().to_string())
                .collect()
        };
        let three = [e(670, "bathroom"), e(697, "bathroom"), e(698, "bathroom")];
        assert_eq!(
            names(&three),
            [
                "bathroom/rgb_00696.png",
                "bathroom/rgb_00669.png",
                "bathroom/rgb_00697.png"
            ]
        );
        let other_scene = [e(670, "bathroom"), e(697, "kitchen")];
        assert_eq!(
            names(&other_scene),
            ["bathroom/rgb_00669.png", "kitchen/rgb_00696.png"]
        );
    }
}
