//! DIODE (`<split>/{indoors,outdoor}/scene_*/scan_*/`): `<name>.png`
//! (1024x768 RGB), `<name>_depth.npy` (H x W x 1 float32 metres) and
//! `<name>_depth_mask.npy` (1 = valid; float, bool or uint8). A pixel is
//! invalid where the mask is 0 or the depth is not a positive finite number.
//! `--root` may be the dataset, a split or one of its `indoors`/`outdoor`
//! folders; `--diode-scenes` picks indoor (the default), outdoor or all scans. Ids are
//! `scene_*/scan_*/<name>` (the path below `indoors`/`outdoor`).
//! Intrinsics are DIODE's published fx = 886.81, fy = 927.06, cx = 512,
//! cy = 384 at 1024x768, scaled to the image's actual size.
use super::{read_rgb, Discovery, Frame, Item, Options};
use crate::depth::resize::Intrinsics;
use crate::error::{Error, Result};
use crate::io::read_depth;
use crate::io::DepthScale;
use crate::DepthMap;
use std::path::Path;

pub const INTRINSICS: Intrinsics = Intrinsics {
    fx: 886.81,
    fy: 927.06,
    cx: 512.0,
    cy: 384.0,
};
pub const INTRINSICS_SIZE: (usize, usize) = (1024, 768);

/// Which of DIODE's scans to take.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, clap::ValueEnum)]
pub enum Scenes {
    /// `indoors/` only (ZoeDepth's diode_indoor, 325 validation scans).
    #[default]
    Indoors,
    /// `outdoor/` only.
    Outdoor,
    /// Both (Marigold's data_diode_all, 771 validation scans).
    All,
}

impl Scenes {
    fn takes(self, kind: &str) -> bool {
        match self {
            Scenes::Indoors => kind == "indoors",
            Scenes::Outdoor => kind == "outdoor",
            Scenes::All => true,
        }
    }
}

/// What becomes of DIODE's `<name>_depth_mask.npy`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, clap::ValueEnum)]
pub enum MaskRule {
    /// Masked pixels are written as 0 (invalid): Marigold's DIODE loader,
    /// whose valid set is the mask.
    #[default]
    Apply,
    /// The depth is written as DIODE stores it and the mask beside it
    /// (`mask/<id>.png`): ZoeDepth's loader reads the mask and never uses it.
    Ignore,
}

const EXPECTED: &str = "expected DIODE scans <split>/indoors/scene_*/scan_*/<name>.png with <name>_depth.npy and <name>_depth_mask.npy";

pub fn discover(opts: &Options) -> Result<Discovery> {
    let root = &opts.root;
    let root_kind = super::folder_name(root);
    let files = crate::io::list_files(root, &["npy"])?;
    let mut d = Discovery::default();
    let mut left_out = 0usize;
    for rel in files {
        let rel = rel.to_string_lossy().replace('\\', "/");
        let Some(base) = rel.strip_suffix("_depth.npy") else {
            continue;
        };
        let parts: Vec<&str> = base.split('/').collect();
        // The indoors/outdoor folder: a component of the path or the root itself.
        let (kind, below) = match parts.iter().position(|p| *p == "indoors" || *p == "outdoor") {
            Some(i) => (parts[i].to_string(), parts[i + 1..].join("/")),
            None => match root_kind.as_deref() {
                Some(k @ ("indoors" | "outdoor")) => (k.to_string(), base.to_string()),
                _ => continue,
            },
        };
        if !opts.diode_scenes.takes(&kind) {
            left_out += 1;
            continue;
        }
        d.items.push(Item {
            id: below,
            rgb: root.join(format!("{base}.png")),
            depth: root.join(format!("{base}_depth.npy")),
            mask: Some(root.join(format!("{base}_depth_mask.npy"))),
            k: Some(INTRINSICS),
            k_size: Some(INTRINSICS_SIZE),
            ..Item::default()
        });
    }
    let (taken, other) = match opts.diode_scenes {
        Scenes::Indoors => ("indoor", "outdoor"),
        Scenes::Outdoor => ("outdoor", "indoor"),
        Scenes::All => ("", ""),
    };
    if d.items.is_empty() {
        let hint = if left_out > 0 {
            format!(" ({left_out} {other} scans were found: --diode-scenes all takes every scan)")
        } else {
            String::new()
        };
        return Err(Error::format(
            root,
            format!("no DIODE {taken} scan found{hint}; {EXPECTED}"),
        ));
    }
    if left_out > 0 {
        d.notes.push(format!(
            "{left_out} {other} scans left out (--diode-scenes all takes every scan)"
        ));
    }
    Ok(d)
}

pub fn load(opts: &Options, item: &Item) -> std::result::Result<Frame, String> {
    let mut depth = read_depth(&item.depth, DepthScale::png(1.0)).map_err(|e| e.to_string())?;
    let mask_path = item.mask.as_ref().expect("discovery sets the mask");
    let mask = read_mask(mask_path)?;
    if mask.len() != depth.data().len() {
        return Err(format!(
            "{}: the mask has {} values, the depth {}x{}",
            mask_path.display(),
            mask.len(),
            depth.height(),
            depth.width()
        ));
    }
    let apply = opts.diode_mask == MaskRule::Apply;
    for (v, &m) in depth.data_mut().iter_mut().zip(&mask) {
        if (apply && !m) || !v.is_finite() || *v <= 0.0 {
            *v = 0.0;
        }
    }
    let kept_mask = (!apply).then(|| {
        let ones = mask.iter().map(|&m| f32::from(u8::from(m))).collect();
        DepthMap::new(depth.width(), depth.height(), ones).expect("sizes checked")
    });
    let rgb = read_rgb(&item.rgb)?;
    Ok(Frame {
        rgb,
        depth,
        mask: kept_mask,
    })
}

/// A validity mask from `.npy`: nonzero = valid. float32/64, bool or uint8,
/// H x W or H x W x 1, C or Fortran order.
pub fn read_mask(path: &Path) -> std::result::Result<Vec<bool>, String> {
    let bytes = std::fs::read(path).map_err(|e| format!("{}: {e}", path.display()))?;
    let bad = |e: std::io::Error| format!("{}: not a readable .npy mask: {e}", path.display());
    let bad_header = |r: String| format!("{}: not a readable .npy mask: {r}", path.display());
    crate::io::npy_check_header(&bytes).map_err(bad_header)?;
    let npy = npyz::NpyFile::new(&bytes[..]).map_err(bad)?;
    let shape: Vec<usize> = npy.shape().iter().map(|&d| d as usize).collect();
    crate::io::npy_check_shape(&shape, bytes.len()).map_err(bad_header)?;
    let fortran = npy.order() == npyz::Order::Fortran;
    let descr = npy.dtype().descr();
    let values: Vec<bool> = match descr.trim_matches('\'') {
        "<f4" | ">f4" => npy
            .into_vec::<f32>()
            .map_err(bad)?
            .into_iter()
            .map(|v| v != 0.0)
            .collect(),
        "<f8" | ">f8" => npy
            .into_vec::<f64>()
            .map_err(bad)?
            .into_iter()
            .map(|v| v != 0.0)
            .collect(),
        "|b1" => npy.into_vec::<bool>().map_err(bad)?,
        "|u1" => npy
            .into_vec::<u8>()
            .map_err(bad)?
            .into_iter()
            .map(|v| v != 0)
            .collect(),
        other => {
            return Err(format!(
                "{}: unsupported mask dtype {other} (expected float32/64, bool or uint8)",
                path.display()
            ))
        }
    };
    let (h, w) = match shape.as_slice() {
        [h, w] | [h, w, 1] => (*h, *w),
        _ => {
            return Err(format!(
                "{}: a mask must be H x W or H x W x 1, not {shape:?}",
                path.display()
            ))
        }
    };
    if values.len() != h * w {
        return Err(format!("{}: truncated mask", path.display()));
    }
    if !fortran {
        return Ok(values);
    }
    let mut out = vec![false; values.len()];
    for c in 0..w {
        for r in 0..h {
            out[r * w + c] = values[c * h + r];
        }
    }
    Ok(out)
}
