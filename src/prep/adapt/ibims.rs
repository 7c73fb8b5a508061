//! iBims-1 (Koch et al. 2018): one `NAME.mat` per image (MAT v5, a 1x1
//! struct `data`) and `imagelist.txt`, the names one a line:
//!
//! ```text
//! ROOT/NAME.mat          data.rgb uint8 H x W x 3, data.depth single/double metres (0 = missing),
//!                        data.calib 3x3 MATLAB layout [[fx,0,0],[0,fy,0],[cx,cy,1]] (1-based cx, cy),
//!                        data.mask_invalid, data.mask_transp H x W (1 = usable)
//! ROOT/imagelist.txt     or in ROOT's parent; without one, every NAME.mat of ROOT
//! ```
//!
//! `--root` may also be the folder above `gt/` (the layout of the evaluation
//! script's working folder). Ids are the names (`corridor_01`): every iBims-1
//! image is a scene of its own. Pixels the dataset marks invalid or
//! transparent (`mask_invalid == 0` or `mask_transp == 0`) are written as 0
//! by default, the valid set of the official script; `--ibims-mask ignore`
//! keeps their depth and writes the usable mask beside it (`mask/<id>.png`).
//! Depth that is not a positive finite number is 0 either way.
use super::{Discovery, Frame, Item, Options};
use crate::depth::resize::Intrinsics;
use crate::error::{Error, Result};
use crate::eval::ibims::scene::image_list;
use crate::io::mat::{read_mat, MatClass, MatData, MatFile, Matrix};
use crate::DepthMap;
use image::RgbImage;
use rayon::prelude::*;
use std::path::{Path, PathBuf};

/// What becomes of the pixels `mask_invalid` and `mask_transp` rule out.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, clap::ValueEnum)]
pub enum MaskRule {
    /// Written as 0 (no ground truth): the official script's valid set
    /// multiplies both masks into the depth.
    #[default]
    Apply,
    /// The depth as stored (behind glass: the laser's reading of what lies
    /// beyond it), the usable mask written beside it as `mask/<id>.png`.
    Ignore,
}

/// The struct every iBims-1 file holds its fields in.
const STRUCT: &str = "data";

const EXPECTED: &str = "expected iBims-1 files NAME.mat (a struct `data` with rgb, depth, calib, mask_invalid, mask_transp) with imagelist.txt beside them or in the parent folder";

/// The folder holding the `.mat` files: `root`, or `root/gt` when `root`
/// has none itself.
fn mat_folder(root: &Path) -> PathBuf {
    let has_mat = |dir: &Path| {
        super::files_with(dir, &["mat"]).is_ok_and(|f| f.iter().any(|n| !n.ends_with("_results.mat")))
    };
    let gt = root.join("gt");
    if !has_mat(root) && gt.is_dir() && has_mat(&gt) {
        gt
    } else {
        root.to_path_buf()
    }
}

pub fn discover(opts: &Options) -> Result<Discovery> {
    let dir = mat_folder(&opts.root);
    let (names, _) = image_list(&dir).map_err(|e| Error::Invalid(format!("{e}; {EXPECTED}")))?;
    // The intrinsics (and the size) are inside each file; they are read here
    // so that a rerun, which skips the written frames, can still write their
    // manifest rows. A file that fails is left without them: its load names
    // the file and the field.
    let items = names
        .par_iter()
        .map(|name| {
            let name = name.strip_suffix(".mat").unwrap_or(name);
            let path = dir.join(format!("{name}.mat"));
            let calib = read_mat(&path)
                .map_err(|e| e.to_string())
                .and_then(|mat| Ok((intrinsics(&mat)?, depth_size(&mat)?)));
            let (k, size) = match calib {
                Ok((k, size)) => (Some(k), Some(size)),
                Err(_) => (None, None),
            };
            Item {
                id: name.to_string(),
                rgb: path.clone(),
                depth: path,
                k,
                k_size: size,
                ..Item::default()
            }
        })
        .collect();
    Ok(Discovery {
        items,
        ..Discovery::default()
    })
}

/// The native size of an item, as discovery read it from its file.
pub fn native_size(item: &Item) -> std::result::Result<(usize, usize), String> {
    item.k_size.ok_or_else(|| {
        format!(
            "{}: cannot read `{STRUCT}.depth` and `{STRUCT}.calib`",
            item.depth.display()
        )
    })
}

pub fn load(opts: &Options, item: &Item) -> std::result::Result<Frame, String> {
    let path = &item.depth;
    let mat = read_mat(path).map_err(|e| e.to_string())?;
    let (w, h) = depth_size(&mat)?;
    intrinsics(&mat)?;
    let depth_m = mat.field(STRUCT, "depth").map_err(|e| e.to_string())?;
    let mut depth = depth_m.to_f64();
    let usable = usable_mask(&mat, (w, h))?;
    let apply = opts.ibims_mask == MaskRule::Apply;
    for (v, &ok) in depth.iter_mut().zip(&usable) {
        if !(v.is_finite() && *v > 0.0) || (apply && !ok) {
            *v = 0.0;
        }
    }
    let depth =
        DepthMap::new(w, h, depth.into_iter().map(|v| v as f32).collect()).map_err(|e| e.to_string())?;
    let mask = (!apply).then(|| {
        let ones = usable.iter().map(|&u| f32::from(u8::from(u))).collect();
        DepthMap::new(w, h, ones).expect("sizes checked")
    });
    Ok(Frame {
        rgb: rgb_of(&mat, (w, h))?,
        depth,
        mask,
    })
}

fn field<'a>(mat: &'a MatFile, name: &str) -> std::result::Result<&'a Matrix, String> {
    mat.field(STRUCT, name).map_err(|e| e.to_string())
}

fn dims_text(dims: &[usize]) -> String {
    dims.iter().map(|d| d.to_string()).collect::<Vec<_>>().join("x")
}

fn bad(mat: &MatFile, name: &str, why: String) -> String {
    format!("{}: field `{name}` of `{STRUCT}` {why}", mat.path.display())
}

/// (width, height) of `data.depth`, which must be a 2-D single or double array.
fn depth_size(mat: &MatFile) -> std::result::Result<(usize, usize), String> {
    let m = field(mat, "depth")?;
    if !matches!(m.class, MatClass::Single | MatClass::Double) {
        return Err(bad(
            mat,
            "depth",
            format!("is {}; depth must be single or double (metres)", m.class_name()),
        ));
    }
    match m.dims[..] {
        [h, w] if h > 0 && w > 0 => Ok((w, h)),
        _ => Err(bad(
            mat,
            "depth",
            format!("is {}; expected an H x W array", dims_text(&m.dims)),
        )),
    }
}

/// The intrinsics in the 0-based pixel-centre convention.
fn intrinsics(mat: &MatFile) -> std::result::Result<Intrinsics, String> {
    let m = field(mat, "calib")?;
    if m.dims != [3, 3] {
        return Err(bad(
            mat,
            "calib",
            format!("is {}; expected 3x3", dims_text(&m.dims)),
        ));
    }
    let c = m.to_f64();
    // MATLAB layout, the transpose of K: fx at (0,0), fy at (1,1), the
    // principal point in the last row, in MATLAB's 1-based pixel coordinates
    // (the script back-projects columns 1..W), hence the -1.
    let k = Intrinsics {
        fx: c[0],
        fy: c[4],
        cx: c[6] - 1.0,
        cy: c[7] - 1.0,
    };
    if !(k.fx > 0.0
        && k.fy > 0.0
        && k.fx.is_finite()
        && k.fy.is_finite()
        && k.cx.is_finite()
        && k.cy.is_finite())
    {
        return Err(bad(
            mat,
            "calib",
            format!(
                "gives fx = {}, fy = {}, cx = {}, cy = {}; expected positive focal lengths in [[fx,0,0],[0,fy,0],[cx,cy,1]]",
                c[0], c[4], c[6], c[7]
            ),
        ));
    }
    Ok(k)
}

/// mask_invalid x mask_transp: true where both are nonzero.
fn usable_mask(mat: &MatFile, (w, h): (usize, usize)) -> std::result::Result<Vec<bool>, String> {
    let mut usable = vec![true; w * h];
    for name in ["mask_invalid", "mask_transp"] {
        let m = field(mat, name)?;
        if m.dims != [h, w] {
            return Err(bad(
                mat,
                name,
                format!("is {}, but `depth` is {h}x{w}", dims_text(&m.dims)),
            ));
        }
        for (u, v) in usable.iter_mut().zip(m.to_f64()) {
            *u &= v != 0.0;
        }
    }
    Ok(usable)
}

/// `data.rgb`, uint8 H x W x 3 of the depth's size.
fn rgb_of(mat: &MatFile, (w, h): (usize, usize)) -> std::result::Result<RgbImage, String> {
    let m = field(mat, "rgb")?;
    let MatData::U8(bytes) = &m.data else {
        return Err(bad(
            mat,
            "rgb",
            format!("is {}; expected uint8 H x W x 3", m.class_name()),
        ));
    };
    if m.dims != [h, w, 3] {
        return Err(bad(
            mat,
            "rgb",
            format!(
                "is {}, but `depth` is {h}x{w} (expected {h}x{w}x3)",
                dims_text(&m.dims)
            ),
        ));
    }
    // Row-major H x W x 3 is exactly the image buffer's layout.
    RgbImage::from_raw(w as u32, h as u32, bytes.clone())
        .ok_or_else(|| bad(mat, "rgb", "is truncated".into()))
}
