//! `DepthMap`: a row-major H x W grid of depths in metres (f32), and the
//! geometry every stage shares: [`crop`] (the Eigen, Garg and KITTI-benchmark
//! windows) and [`resize`] (depth by nearest neighbour, RGB by area or
//! bilinear, intrinsics scaled with the image).
//!
//! Zero means "no measurement", as in every dataset file format we read; the
//! validity rule (`> min` and `< max`) is applied explicitly by the protocol,
//! never hidden in arithmetic.
//!
//! ```
//! use p3d_tools::depth::crop::Crop;
//! use p3d_tools::DepthMap;
//!
//! let map = DepthMap::zeros(640, 480);
//! let eigen = Crop::EigenNyu.rect(map.height(), map.width())?; // rows 45:471, cols 41:601
//! let cut = map.crop(eigen)?;
//! assert_eq!((cut.height(), cut.width()), (426, 560));
//! # Ok::<(), p3d_tools::Error>(())
//! ```
use crate::error::{Error, Result};

pub mod crop;
pub mod resize;

#[derive(Clone, Debug, PartialEq)]
pub struct DepthMap {
    width: usize,
    height: usize,
    data: Vec<f32>,
}

/// A depth map borrowed from someone else's buffer, row-major H x W: a
/// [`DepthMap`]'s own ([`DepthMap::view`]) or, from the Python package, a
/// numpy array's, so that a float32 C-contiguous array is scored without
/// being copied.
#[derive(Clone, Copy, Debug)]
pub struct DepthView<'a> {
    width: usize,
    height: usize,
    data: &'a [f32],
}

impl<'a> DepthView<'a> {
    pub fn new(width: usize, height: usize, data: &'a [f32]) -> Result<Self> {
        if width.checked_mul(height) != Some(data.len()) {
            return Err(Error::Invalid(format!(
                "depth map of {width}x{height} needs {} values, got {}",
                width as u128 * height as u128,
                data.len()
            )));
        }
        Ok(DepthView { width, height, data })
    }

    pub fn width(&self) -> usize {
        self.width
    }
    pub fn height(&self) -> usize {
        self.height
    }
    /// (height, width), as [`DepthMap::shape`].
    pub fn shape(&self) -> (usize, usize) {
        (self.height, self.width)
    }
    pub fn data(&self) -> &'a [f32] {
        self.data
    }
    pub fn row(&self, row: usize) -> &'a [f32] {
        &self.data[row * self.width..(row + 1) * self.width]
    }

    /// An owned copy.
    pub fn to_map(&self) -> DepthMap {
        DepthMap {
            width: self.width,
            height: self.height,
            data: self.data.to_vec(),
        }
    }

    /// A copy of the window `rect` (which must lie inside the map).
    pub fn crop(&self, rect: Rect) -> Result<DepthMap> {
        if rect.bottom > self.height || rect.right > self.width {
            return Err(Error::Invalid(format!(
                "crop {rect} does not fit a {}x{} depth map",
                self.height, self.width
            )));
        }
        let mut data = Vec::with_capacity(rect.height() * rect.width());
        for r in rect.top..rect.bottom {
            data.extend_from_slice(&self.row(r)[rect.left..rect.right]);
        }
        DepthMap::new(rect.width(), rect.height(), data)
    }

    /// This map placed at (`top`, `left`) of a zero canvas of `height` x `width`.
    pub fn paste_into(&self, height: usize, width: usize, top: usize, left: usize) -> Result<DepthMap> {
        if top + self.height > height || left + self.width > width {
            return Err(Error::Invalid(format!(
                "a {}x{} map does not fit a {height}x{width} canvas at ({top}, {left})",
                self.height, self.width
            )));
        }
        let mut canvas = DepthMap::zeros(width, height);
        for r in 0..self.height {
            let dst = (top + r) * width + left;
            canvas.data[dst..dst + self.width].copy_from_slice(self.row(r));
        }
        Ok(canvas)
    }
}

impl<'a> From<&'a DepthMap> for DepthView<'a> {
    fn from(map: &'a DepthMap) -> Self {
        map.view()
    }
}

/// A half-open pixel window `rows top..bottom`, `cols left..right`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
pub struct Rect {
    pub top: usize,
    pub bottom: usize,
    pub left: usize,
    pub right: usize,
}

impl Rect {
    pub fn full(height: usize, width: usize) -> Self {
        Rect {
            top: 0,
            bottom: height,
            left: 0,
            right: width,
        }
    }
    pub fn height(&self) -> usize {
        self.bottom - self.top
    }
    pub fn width(&self) -> usize {
        self.right - self.left
    }
    pub fn contains(&self, row: usize, col: usize) -> bool {
        row >= self.top && row < self.bottom && col >= self.left && col < self.right
    }
    /// The intersection, or an empty rect at the origin if they do not overlap.
    pub fn intersect(&self, other: &Rect) -> Rect {
        let top = self.top.max(other.top);
        let left = self.left.max(other.left);
        let bottom = self.bottom.min(other.bottom).max(top);
        let right = self.right.min(other.right).max(left);
        Rect {
            top,
            bottom,
            left,
            right,
        }
    }
}

impl std::fmt::Display for Rect {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "rows {}:{}, cols {}:{}",
            self.top, self.bottom, self.left, self.right
        )
    }
}

impl DepthMap {
    pub fn new(width: usize, height: usize, data: Vec<f32>) -> Result<Self> {
        // Checked: sizes from a file header must not wrap (2^32 x 2^32 = 0).
        if width.checked_mul(height) != Some(data.len()) {
            return Err(Error::Invalid(format!(
                "depth map of {width}x{height} needs {} values, got {}",
                width as u128 * height as u128,
                data.len()
            )));
        }
        Ok(DepthMap { width, height, data })
    }

    pub fn zeros(width: usize, height: usize) -> Self {
        DepthMap {
            width,
            height,
            data: vec![0.0; width * height],
        }
    }

    pub fn width(&self) -> usize {
        self.width
    }
    pub fn height(&self) -> usize {
        self.height
    }
    /// (height, width), the order used in error messages and numpy shapes.
    pub fn shape(&self) -> (usize, usize) {
        (self.height, self.width)
    }
    pub fn data(&self) -> &[f32] {
        &self.data
    }
    pub fn data_mut(&mut self) -> &mut [f32] {
        &mut self.data
    }
    pub fn into_data(self) -> Vec<f32> {
        self.data
    }
    pub fn get(&self, row: usize, col: usize) -> f32 {
        self.data[row * self.width + col]
    }
    pub fn row(&self, row: usize) -> &[f32] {
        &self.data[row * self.width..(row + 1) * self.width]
    }

    /// The map borrowed as a view (what the scorer reads).
    pub fn view(&self) -> DepthView<'_> {
        DepthView {
            width: self.width,
            height: self.height,
            data: &self.data,
        }
    }

    /// A copy of the window `rect` (which must lie inside the map).
    pub fn crop(&self, rect: Rect) -> Result<DepthMap> {
        self.view().crop(rect)
    }

    /// This map placed at (`top`, `left`) of a zero canvas of `height` x `width`.
    pub fn paste_into(&self, height: usize, width: usize, top: usize, left: usize) -> Result<DepthMap> {
        self.view().paste_into(height, width, top, left)
    }
}
