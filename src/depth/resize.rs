//! Resizing and cropping of RGB images and depth maps, and the intrinsics that
//! go with them.
//!
//! Depth is resized by nearest neighbour with the centre-aligned rule
//! `src = floor((dst + 0.5) * in / out)` (PyTorch's `nearest-exact`), so a
//! valid depth never blends with a hole or with the other side of an edge.
//! RGB is resized by area averaging (exact pixel-overlap weights, OpenCV's
//! INTER_AREA for downscaling) or bilinearly.
use crate::depth::{DepthMap, DepthView, Rect};
use crate::error::{Error, Result};
use image::RgbImage;

/// Pinhole intrinsics in pixels.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Intrinsics {
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
}

impl Intrinsics {
    /// After resizing by (sx, sy) = (new_w / old_w, new_h / old_h): all four
    /// scale with the image (the convention of the NYU/ScanNet tooling).
    pub fn scaled(&self, sx: f64, sy: f64) -> Self {
        Intrinsics {
            fx: self.fx * sx,
            fy: self.fy * sy,
            cx: self.cx * sx,
            cy: self.cy * sy,
        }
    }
    /// After cutting the window `rect`: the principal point moves.
    pub fn cropped(&self, rect: Rect) -> Self {
        Intrinsics {
            cx: self.cx - rect.left as f64,
            cy: self.cy - rect.top as f64,
            ..*self
        }
    }
}

impl std::str::FromStr for Intrinsics {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, String> {
        let v: Vec<f64> = s
            .split(',')
            .map(|x| x.trim().parse::<f64>())
            .collect::<std::result::Result<_, _>>()
            .map_err(|_| {
                format!("intrinsics are fx,fy,cx,cy in pixels, e.g. 518.86,519.47,325.58,253.74; got {s:?}")
            })?;
        match v.as_slice() {
            [fx, fy, cx, cy] => Ok(Intrinsics {
                fx: *fx,
                fy: *fy,
                cx: *cx,
                cy: *cy,
            }),
            _ => Err(format!("intrinsics are four numbers fx,fy,cx,cy; got {s:?}")),
        }
    }
}

/// `WxH`, e.g. `640x480`.
pub fn parse_size(s: &str) -> std::result::Result<(usize, usize), String> {
    let bad = || format!("a size is WIDTHxHEIGHT, e.g. 640x480; got {s:?}");
    let (w, h) = s.split_once(['x', 'X']).ok_or_else(bad)?;
    let (w, h): (usize, usize) = (w.parse().map_err(|_| bad())?, h.parse().map_err(|_| bad())?);
    if w == 0 || h == 0 {
        return Err(bad());
    }
    Ok((w, h))
}

fn nearest_index(dst: usize, src_len: usize, dst_len: usize) -> usize {
    (((dst as f64 + 0.5) * src_len as f64 / dst_len as f64) as usize).min(src_len - 1)
}

/// Nearest-neighbour depth resize (never averages; holes stay holes).
pub fn resize_depth(map: &DepthMap, width: usize, height: usize) -> DepthMap {
    let cols: Vec<usize> = (0..width).map(|x| nearest_index(x, map.width(), width)).collect();
    let mut data = Vec::with_capacity(width * height);
    for y in 0..height {
        let row = map.row(nearest_index(y, map.height(), height));
        data.extend(cols.iter().map(|&c| row[c]));
    }
    DepthMap::new(width, height, data).expect("sizes agree")
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum RgbFilter {
    /// Area averaging (best for downscaling, e.g. 1296x968 -> 640x480).
    Area,
    /// Bilinear interpolation (align_corners=False).
    Bilinear,
}

pub fn resize_rgb(img: &RgbImage, width: usize, height: usize, filter: RgbFilter) -> RgbImage {
    match filter {
        RgbFilter::Bilinear => bilinear(img, width, height),
        RgbFilter::Area => area(img, width, height),
    }
}

/// For each output index, the (source index, weight) pairs of the pixel-area overlap.
fn area_weights(src: usize, dst: usize) -> Vec<Vec<(usize, f32)>> {
    let scale = src as f64 / dst as f64;
    (0..dst)
        .map(|d| {
            let (lo, hi) = (d as f64 * scale, (d + 1) as f64 * scale);
            let mut w = Vec::new();
            let mut s = lo.floor() as usize;
            while (s as f64) < hi && s < src {
                let overlap = (hi.min(s as f64 + 1.0) - lo.max(s as f64)) / scale;
                if overlap > 1e-12 {
                    w.push((s, overlap as f32));
                }
                s += 1;
            }
            w
        })
        .collect()
}

fn area(img: &RgbImage, width: usize, height: usize) -> RgbImage {
    let (sw, sh) = (img.width() as usize, img.height() as usize);
    let (wx, wy) = (area_weights(sw, width), area_weights(sh, height));
    let src = img.as_raw();
    // Horizontal pass into f32, then vertical.
    let mut tmp = vec![0f32; sh * width * 3];
    for y in 0..sh {
        for (x, ws) in wx.iter().enumerate() {
            for &(s, w) in ws {
                for c in 0..3 {
                    tmp[(y * width + x) * 3 + c] += w * src[(y * sw + s) * 3 + c] as f32;
                }
            }
        }
    }
    let mut out = vec![0u8; width * height * 3];
    for (y, ws) in wy.iter().enumerate() {
        for x in 0..width {
            for c in 0..3 {
                let v: f32 = ws.iter().map(|&(s, w)| w * tmp[(s * width + x) * 3 + c]).sum();
                out[(y * width + x) * 3 + c] = v.round().clamp(0.0, 255.0) as u8;
            }
        }
    }
    RgbImage::from_raw(width as u32, height as u32, out).expect("sizes agree")
}

fn bilinear(img: &RgbImage, width: usize, height: usize) -> RgbImage {
    let (sw, sh) = (img.width() as usize, img.height() as usize);
    let src = img.as_raw();
    let coord = |d: usize, s: usize, dl: usize| {
        let x = ((d as f64 + 0.5) * s as f64 / dl as f64 - 0.5).max(0.0);
        let x0 = (x.floor() as usize).min(s - 1);
        (x0, (x0 + 1).min(s - 1), (x - x0 as f64) as f32)
    };
    let xs: Vec<_> = (0..width).map(|x| coord(x, sw, width)).collect();
    let mut out = vec![0u8; width * height * 3];
    for y in 0..height {
        let (y0, y1, fy) = coord(y, sh, height);
        for (x, &(x0, x1, fx)) in xs.iter().enumerate() {
            for c in 0..3 {
                let p = |yy: usize, xx: usize| src[(yy * sw + xx) * 3 + c] as f32;
                let top = p(y0, x0) * (1.0 - fx) + p(y0, x1) * fx;
                let bot = p(y1, x0) * (1.0 - fx) + p(y1, x1) * fx;
                out[(y * width + x) * 3 + c] = (top * (1.0 - fy) + bot * fy).round().clamp(0.0, 255.0) as u8;
            }
        }
    }
    RgbImage::from_raw(width as u32, height as u32, out).expect("sizes agree")
}

pub fn crop_rgb(img: &RgbImage, rect: Rect) -> Result<RgbImage> {
    if rect.bottom > img.height() as usize || rect.right > img.width() as usize {
        return Err(Error::Invalid(format!(
            "crop {rect} does not fit a {}x{} image",
            img.height(),
            img.width()
        )));
    }
    Ok(image::imageops::crop_imm(
        img,
        rect.left as u32,
        rect.top as u32,
        rect.width() as u32,
        rect.height() as u32,
    )
    .to_image())
}

/// One axis of a bilinear resize: for each output index the two source
/// indices and their weights.
fn linear_taps(src: usize, dst: usize, align_corners: bool) -> Vec<(usize, usize, f32, f32)> {
    (0..dst)
        .map(|d| {
            let (i0, frac) = if align_corners {
                // torch F.interpolate(align_corners=True): src = d * (in-1)/(out-1), in float.
                let scale = if dst > 1 {
                    (src - 1) as f32 / (dst - 1) as f32
                } else {
                    0.0
                };
                let x = scale * d as f32;
                let i0 = (x as usize).min(src - 1);
                (i0, x - i0 as f32)
            } else {
                // cv2.resize INTER_LINEAR: src = (d + 0.5) * in/out - 0.5, clamped to the edges.
                let x = ((d as f64 + 0.5) * (src as f64 / dst as f64) - 0.5) as f32;
                let i0 = x.floor();
                if i0 < 0.0 {
                    (0, 0.0)
                } else if i0 as usize >= src - 1 {
                    (src - 1, 0.0)
                } else {
                    (i0 as usize, x - i0)
                }
            };
            let i1 = (i0 + 1).min(src - 1);
            (i0, i1, 1.0 - frac, frac)
        })
        .collect()
}

fn bilinear_depth(map: DepthView<'_>, width: usize, height: usize, align_corners: bool) -> DepthMap {
    let xs = linear_taps(map.width(), width, align_corners);
    let ys = linear_taps(map.height(), height, align_corners);
    let mut data = Vec::with_capacity(width * height);
    for &(y0, y1, wy0, wy1) in &ys {
        let (r0, r1) = (map.row(y0), map.row(y1));
        data.extend(xs.iter().map(|&(x0, x1, wx0, wx1)| {
            let top = r0[x0] * wx0 + r0[x1] * wx1;
            let bottom = r1[x0] * wx0 + r1[x1] * wx1;
            top * wy0 + bottom * wy1
        }));
    }
    DepthMap::new(width, height, data).expect("sizes agree")
}

/// `torch.nn.functional.interpolate(mode="bilinear", align_corners=True)` of
/// a float32 map (what ZoeDepth's `compute_metrics` does to a prediction whose
/// size differs from the ground truth). Holes are blended like any value.
pub fn resize_bilinear_align_corners<'a>(
    map: impl Into<DepthView<'a>>,
    width: usize,
    height: usize,
) -> DepthMap {
    bilinear_depth(map.into(), width, height, true)
}

/// `cv2.resize(x, (width, height))` with the default INTER_LINEAR on a float32
/// map: half-pixel centres, edges clamped (monodepth2 resizes its disparities so).
/// This is OpenCV's own code path; pip's `opencv-python` wheels route float32
/// bilinear resizes through Intel IPP, whose weights differ from it by ~1e-5.
pub fn resize_bilinear_cv2<'a>(map: impl Into<DepthView<'a>>, width: usize, height: usize) -> DepthMap {
    bilinear_depth(map.into(), width, height, false)
}

/// `cv2.resize(x, (width, height))` (INTER_LINEAR, float32) as pip's `opencv-python`
/// wheels compute it: through Intel IPP, which OpenCV uses by default wherever it is
/// built in (`cv2.ipp.useIPP()` is True). What monodepth2's evaluate_depth.py gets.
///
/// Measured against OpenCV 5.1 with IPP on (bit for bit on random maps at 192x640 ->
/// 375x1242 / 370x1224, 352x1216 -> 375x1242, 375x1242 -> 192x640, 10x12 -> 7x9;
/// an exact halving, 480x640 -> 240x320, differs at 5 % of the pixels by an ulp):
/// the source coordinate `(d + 0.5) * in/out - 0.5` in float64, its fraction rounded
/// once to float32 (OpenCV's own path rounds the coordinate first, hence ~1e-5 apart),
/// edges clamped, and each lerp a fused multiply-add in float32, rows first:
/// `top = fma(b - a, fx, a)`, `bottom = fma(d - c, fx, c)`, `fma(bottom - top, fy, top)`.
pub fn resize_bilinear_cv2_ipp<'a>(map: impl Into<DepthView<'a>>, width: usize, height: usize) -> DepthMap {
    let map = map.into();
    let taps = |src: usize, dst: usize| -> Vec<(usize, usize, f32)> {
        (0..dst)
            .map(|d| {
                let x = (d as f64 + 0.5) * (src as f64 / dst as f64) - 0.5;
                let i = x.floor();
                if i < 0.0 {
                    (0, 0, 0.0)
                } else if i as usize >= src - 1 {
                    (src - 1, src - 1, 0.0)
                } else {
                    (i as usize, i as usize + 1, (x - i) as f32)
                }
            })
            .collect()
    };
    let (xs, ys) = (taps(map.width(), width), taps(map.height(), height));
    let mut data = Vec::with_capacity(width * height);
    for &(y0, y1, fy) in &ys {
        let (r0, r1) = (map.row(y0), map.row(y1));
        data.extend(xs.iter().map(|&(x0, x1, fx)| {
            let top = (r0[x1] - r0[x0]).mul_add(fx, r0[x0]);
            let bottom = (r1[x1] - r1[x0]).mul_add(fx, r1[x0]);
            (bottom - top).mul_add(fy, top)
        }));
    }
    DepthMap::new(width, height, data).expect("sizes agree")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nearest_depth_keeps_values_and_holes() {
        // 4x2 -> 2x1: picks columns 1 and 3 of row 1 (centre-aligned).
        let m = DepthMap::new(4, 2, vec![1., 2., 3., 4., 5., 0., 7., 8.]).unwrap();
        let r = resize_depth(&m, 2, 1);
        assert_eq!(r.data(), &[0., 8.]);
        // Upscale 2x: every source value repeated, no new values.
        let up = resize_depth(&m, 8, 4);
        assert!(up.data().iter().all(|v| m.data().contains(v)));
        assert_eq!(up.get(3, 7), 8.0);
    }

    #[test]
    fn area_averages_exactly() {
        let img = RgbImage::from_raw(2, 2, vec![0, 0, 0, 100, 100, 100, 200, 200, 200, 40, 40, 40]).unwrap();
        let r = resize_rgb(&img, 1, 1, RgbFilter::Area);
        assert_eq!(r.as_raw(), &vec![85u8, 85, 85]);
        // Identity size changes nothing, for both filters.
        for f in [RgbFilter::Area, RgbFilter::Bilinear] {
            assert_eq!(resize_rgb(&img, 2, 2, f), img);
        }
    }

    /// OpenCV 5.1 (pip opencv-python-headless, IPP on): `cv2.resize(s, (7, 5))` of the
    /// 3x4 map below, as float32 bits; 11 of its 35 values differ from OpenCV's own path.
    #[test]
    fn ipp_resize_matches_pips_opencv() {
        let mut src: Vec<f32> = (0..12).map(|i| i as f32 * 0.37 + 0.1).collect();
        src[6] = 7.25;
        let m = DepthMap::new(4, 3, src).unwrap();
        let want: [u32; 35] = [
            0x3dcccccd, 0x3e6db6dc, 0x3ee31bcb, 0x3f27ae15, 0x3f5dce44, 0x3f89f739, 0x3f9ae148, 0x3f3126ea,
            0x3f52fb07, 0x3f848d9b, 0x400ee97a, 0x40528858, 0x4017f1f5, 0x3fe6a7f0, 0x3fca3d71, 0x3fdb2780,
            0x3ff63797, 0x40933334, 0x40dd93c0, 0x408a31bd, 0x402c28f6, 0x401df3b6, 0x402668be, 0x4033f0c9,
            0x408049ba, 0x40a21929, 0x4084cdf8, 0x4064fdf4, 0x4043d70a, 0x404c4c11, 0x4059d41d, 0x40675c28,
            0x4074e435, 0x40813620, 0x408570a4,
        ];
        let got: Vec<u32> = resize_bilinear_cv2_ipp(&m, 7, 5)
            .data()
            .iter()
            .map(|v| v.to_bits())
            .collect();
        assert_eq!(got, want);
    }

    #[test]
    fn intrinsics_follow_resize_and_crop() {
        let k: Intrinsics = "518.8579,519.4696,325.5824,253.7362".parse().unwrap();
        let s = k.scaled(0.5, 0.5);
        assert_eq!((s.fx, s.cx), (518.8579 / 2.0, 325.5824 / 2.0));
        let c = k.cropped(Rect {
            top: 45,
            bottom: 471,
            left: 41,
            right: 601,
        });
        assert_eq!((c.cx, c.cy, c.fx), (325.5824 - 41.0, 253.7362 - 45.0, 518.8579));
        assert!("1,2,3".parse::<Intrinsics>().is_err());
        assert_eq!(parse_size("640x480"), Ok((640, 480)));
        assert!(parse_size("640").is_err());
    }

    #[test]
    fn bilinear_depth_resizes_follow_torch_and_opencv() {
        // torch: interpolate([[0, 4], [8, 12]], (3, 3), bilinear, align_corners=True).
        let m = DepthMap::new(2, 2, vec![0.0, 4.0, 8.0, 12.0]).unwrap();
        let t = resize_bilinear_align_corners(&m, 3, 3);
        assert_eq!(t.data(), &[0.0, 2.0, 4.0, 4.0, 6.0, 8.0, 8.0, 10.0, 12.0]);
        // cv2.resize(np.float32([[0, 4]]), (4, 1)) == [[0, 1, 3, 4]].
        let row = DepthMap::new(2, 1, vec![0.0, 4.0]).unwrap();
        assert_eq!(resize_bilinear_cv2(&row, 4, 1).data(), &[0.0, 1.0, 3.0, 4.0]);
        // cv2 downscale 4 -> 2 samples at 0.5 and 2.5.
        let row = DepthMap::new(4, 1, vec![0.0, 2.0, 4.0, 6.0]).unwrap();
        assert_eq!(resize_bilinear_cv2(&row, 2, 1).data(), &[1.0, 5.0]);
        // Same size: identity for both.
        assert_eq!(resize_bilinear_cv2(&m, 2, 2), m);
        assert_eq!(resize_bilinear_align_corners(&m, 2, 2), m);
    }
}
