//! The official NYU Depth v2 labeled set, `nyu_depth_v2_labeled.mat`, and its
//! official train/test split; and, in [`raw`], the training set BTS made from
//! the raw Kinect dumps (`nyu sync`).
//!
//! The file is MATLAB v7.3, i.e. HDF5 behind a 512-byte user block. MATLAB
//! stores arrays column-major and HDF5 row-major, so HDF5 sees every MATLAB
//! dimension reversed:
//!
//! | dataset | MATLAB | HDF5 shape | HDF5 element | content |
//! |---|---|---|---|---|
//! | `images` | 480 x 640 x 3 x N uint8 | N x 3 x 640 x 480 | `[k][ch][col][row]` | RGB |
//! | `depths` | 480 x 640 x N single | N x 640 x 480 | `[k][col][row]` | metres, holes filled by the toolbox |
//! | `rawDepths` | 480 x 640 x N single | N x 640 x 480 | `[k][col][row]` | metres, 0 = no measurement |
//!
//! [`LabeledSet`] reads one frame at a time (the file is 2.8 GB) and returns it
//! row-major, 480 rows x 640 columns: MATLAB's `images(r, c, :, k)` is pixel
//! (row r, col c) of frame k. Frame indices in this module are MATLAB's, 1-based,
//! as in `splits.mat`; [`Numbering`] decides the number in the file names.
//!
//! `sceneTypes` (and `scenes`) are MATLAB cells, 1 x N in HDF5: object
//! references to `uint16` char columns (`kitchen`, `living_room`, ...).
//!
//! [`extract`](fn@extract) writes one frame's two files for a list of frames, in parallel,
//! each file atomically, skipping files that already exist, in one of two layouts:
//!
//! - [`Layout::Bts`], BTS's `utils/extract_official_train_test_set_from_mat.py`,
//!   the `official_splits/` tree that BTS, AdaBins, ZoeDepth and P3Depth evaluate
//!   on: `{test,train}/{sceneType}/rgb_%05d.jpg` (the frame with a black boundary,
//!   JPEG as OpenCV writes it) and `sync_depth_%05d.png` (`rawDepths` x 1000
//!   truncated to uint16), 0-based numbers, and the lists
//!   `nyudepthv2_{test,train}_files_with_gt.txt` ([`write_bts_list`]);
//! - [`Layout::Flat`]: `rgb_%05d.png` (the whole frame) and `sync_depth_%05d.png`
//!   (`round(metres * 1000)` of `depths` or `rawDepths`) in one folder, and
//!   `nyu_labeled_{test,train}.txt` ([`write_list`]).
//!
//! The modules, in the order a frame passes through them: [`split`] (the
//! official split and the naming conventions), [`labeled`] (reading the file),
//! [`bts`] (BTS's quirks, copied here in one place) and [`extract`](mod@extract) (writing
//! the trees).
pub mod bts;
pub mod extract;
pub mod labeled;
pub mod raw;
pub mod split;

pub use bts::{
    black_boundary, bts_depth_mm, bts_list_lines, numpy_astype_u16, write_bts_list, BtsEntry, BTS_KEPT_COLS,
    BTS_KEPT_ROWS,
};
pub use extract::{
    bts_target, extract, flat_targets, write_list, write_rgb_png, Encoding, ExtractStamp, FrameResult,
    FrameStatus, Target,
};
pub use labeled::{hdf5_version, LabeledSet, MAX_FRAME_PIXELS};
pub use split::{
    official_split, split_of, DepthKind, Layout, Numbering, Rgb, RgbFormat, Split, DEPTH_PNG_SCALE, FOCAL,
    OFFICIAL_FRAMES,
};
