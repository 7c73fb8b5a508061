//! The iBims-1 files as they come: `imagelist.txt`, one `NAME.mat` per image
//! (MAT v5, a 1x1 struct `data`), and predictions as `NAME_results.mat`
//! (`pred_depths`) or any depth file `eval` reads.
use super::planes::Calib;
use crate::error::{Error, Result};
use crate::io::mat::{read_mat, MatClass, MatFile, Matrix};
use std::path::{Path, PathBuf};

/// A depth array in the dtype it was stored in: the script's arithmetic
/// follows it (float32 only when ground truth and prediction are both single).
#[derive(Clone, Debug, PartialEq)]
pub enum Depth {
    F32(Vec<f32>),
    F64(Vec<f64>),
}

impl Depth {
    pub fn len(&self) -> usize {
        match self {
            Depth::F32(v) => v.len(),
            Depth::F64(v) => v.len(),
        }
    }
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
    pub fn get(&self, i: usize) -> f64 {
        match self {
            Depth::F32(v) => v[i] as f64,
            Depth::F64(v) => v[i],
        }
    }
    pub fn dtype(&self) -> &'static str {
        match self {
            Depth::F32(_) => "float32",
            Depth::F64(_) => "float64",
        }
    }
    /// As float32, as the DBE's `astype('f')` (a float64 array is rounded).
    pub fn to_f32(&self) -> Vec<f32> {
        match self {
            Depth::F32(v) => v.clone(),
            Depth::F64(v) => v.iter().map(|&x| x as f32).collect(),
        }
    }
    /// The script's `pred[np.isnan(pred)] = 0`.
    fn nan_to_zero(&mut self) {
        match self {
            Depth::F32(v) => v.iter_mut().filter(|x| x.is_nan()).for_each(|x| *x = 0.0),
            Depth::F64(v) => v.iter_mut().filter(|x| x.is_nan()).for_each(|x| *x = 0.0),
        }
    }
}

/// The three kinds of annotated planes, in the script's order.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum PlaneKind {
    Wall,
    Table,
    Floor,
}

impl PlaneKind {
    pub const ALL: [PlaneKind; 3] = [PlaneKind::Wall, PlaneKind::Table, PlaneKind::Floor];
    pub fn name(self) -> &'static str {
        match self {
            PlaneKind::Wall => "wall",
            PlaneKind::Table => "table",
            PlaneKind::Floor => "floor",
        }
    }
}

/// One plane type's annotation: the label image (0 = none, j = row j of the
/// table, 1-based) and each row's normal (columns 4..6).
#[derive(Clone, Debug, PartialEq)]
pub struct PlaneTable {
    pub kind: PlaneKind,
    pub labels: Vec<u32>,
    pub normals: Vec<[f64; 3]>,
}

/// One iBims-1 image with what the script reads of it.
#[derive(Clone, Debug, PartialEq)]
pub struct Scene {
    pub name: String,
    pub path: PathBuf,
    pub height: usize,
    pub width: usize,
    /// z-depth in metres, 0 = no measurement.
    pub depth: Depth,
    /// The ground-truth depth-boundary pixels.
    pub edges: Vec<bool>,
    /// mask_transp x mask_invalid: usable pixels (1 in both masks).
    pub usable: Vec<bool>,
    /// `calib` as stored (MATLAB layout, row-major here).
    pub calib_matlab: [f64; 9],
    pub calib: Calib,
    /// The plane tables that are non-empty, in the order wall, table, floor.
    pub planes: Vec<PlaneTable>,
}

/// The struct holding the image's fields.
const STRUCT: &str = "data";

impl Scene {
    /// Reads `NAME.mat`: every field the script uses must be there, of the
    /// depth's size, with 0/1 masks and edges.
    pub fn read(path: &Path) -> Result<Scene> {
        Scene::from_mat(&read_mat(path)?)
    }

    /// [`Scene::read`] of a file already decoded (`viz edges` also takes
    /// its RGB from it).
    pub fn from_mat(mat: &MatFile) -> Result<Scene> {
        let path = mat.path.as_path();
        let name = path
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default();
        let field = |f: &str| mat.field(STRUCT, f);
        let depth_m = field("depth")?;
        let (height, width) = two_d(path, "depth", depth_m)?;
        let depth = depth_of(path, &format!("{STRUCT}.depth"), depth_m)?;
        let same_size = |f: &str| -> Result<&Matrix> {
            let m = field(f)?;
            let shape = two_d(path, f, m)?;
            if shape != (height, width) {
                return Err(Error::format(
                    path,
                    format!(
                        "field `{f}` of `{STRUCT}` is {}x{}, but `depth` is {height}x{width}",
                        shape.0, shape.1
                    ),
                ));
            }
            Ok(m)
        };
        let binary = |f: &str| -> Result<Vec<bool>> {
            let m = same_size(f)?;
            let v = m.to_f64();
            if let Some(bad) = v.iter().find(|&&x| x != 0.0 && x != 1.0) {
                // The script computes `1 - edges` on uint8 and multiplies the
                // masks into the depth: anything but 0/1 gives wrong numbers.
                return Err(Error::format(
                    path,
                    format!(
                        "field `{f}` of `{STRUCT}` must hold 0 and 1 only (found {bad}); a 0/255 mask \
                         would wrap in the script's `1 - edges` and scale the masked depth"
                    ),
                ));
            }
            Ok(v.into_iter().map(|x| x == 1.0).collect())
        };
        let edges = binary("edges")?;
        let invalid = binary("mask_invalid")?;
        let transp = binary("mask_transp")?;
        let usable = invalid.iter().zip(&transp).map(|(a, b)| *a && *b).collect();
        let calib_m = field("calib")?;
        if calib_m.dims != [3, 3] {
            return Err(Error::format(
                path,
                format!(
                    "field `calib` of `{STRUCT}` must be 3x3, got {}",
                    dims_text(&calib_m.dims)
                ),
            ));
        }
        let calib_matlab: [f64; 9] = calib_m.to_f64().try_into().expect("3x3");
        let mut planes = Vec::new();
        for kind in PlaneKind::ALL {
            let table_field = format!("mask_{}_paras", kind.name());
            let table = field(&table_field)?;
            if table.is_empty() {
                continue; // the script's `paras.size > 0`
            }
            let (rows, cols) = two_d(path, &table_field, table)?;
            if cols < 7 {
                return Err(Error::format(
                    path,
                    format!("field `{table_field}` of `{STRUCT}` has {cols} columns; the plane normal is columns 5-7"),
                ));
            }
            let t = table.to_f64();
            let normals = (0..rows)
                .map(|r| [t[r * cols + 4], t[r * cols + 5], t[r * cols + 6]])
                .collect();
            let label_field = format!("mask_{}", kind.name());
            let labels = same_size(&label_field)?
                .to_f64()
                .into_iter()
                // A label that is no whole row number matches no row.
                .map(|x| {
                    if x >= 1.0 && x.fract() == 0.0 && x <= u32::MAX as f64 {
                        x as u32
                    } else {
                        0
                    }
                })
                .collect();
            planes.push(PlaneTable {
                kind,
                labels,
                normals,
            });
        }
        Ok(Scene {
            name,
            path: path.to_path_buf(),
            height,
            width,
            depth,
            edges,
            usable,
            calib: Calib::from_matlab(&calib_matlab),
            calib_matlab,
            planes,
        })
    }
}

fn dims_text(dims: &[usize]) -> String {
    dims.iter().map(|d| d.to_string()).collect::<Vec<_>>().join("x")
}

fn two_d(path: &Path, what: &str, m: &Matrix) -> Result<(usize, usize)> {
    match m.dims[..] {
        [h, w] => Ok((h, w)),
        _ => Err(Error::format(
            path,
            format!("`{what}` must be a 2-D array, got {}", dims_text(&m.dims)),
        )),
    }
}

fn depth_of(path: &Path, what: &str, m: &Matrix) -> Result<Depth> {
    match m.class {
        MatClass::Single => Ok(Depth::F32(m.to_f32().expect("single is float32"))),
        MatClass::Double => Ok(Depth::F64(m.to_f64())),
        _ => Err(Error::format(
            path,
            format!(
                "`{what}` is {}; depth must be single or double (metres)",
                m.class_name()
            ),
        )),
    }
}

/// The prediction variable of `NAME_results.mat`.
pub const PRED_VAR: &str = "pred_depths";

/// Reads a prediction: `pred_depths` of a `.mat` in its own dtype, a `.npy`
/// in float64 when it is float64, any other depth file as float32 metres
/// (PNG divided by `png_scale`). NaN becomes 0, "no prediction", as the script
/// does on loading.
pub fn read_prediction(path: &Path, png_scale: f32) -> Result<(usize, usize, Depth)> {
    let ext = path
        .extension()
        .and_then(|e| e.to_str())
        .map(|e| e.to_ascii_lowercase());
    let (h, w, mut depth) = match ext.as_deref() {
        Some("mat") => {
            let mat: MatFile = read_mat(path)?;
            let m = mat.matrix(PRED_VAR)?;
            let (h, w) = two_d(path, PRED_VAR, m)?;
            (h, w, depth_of(path, PRED_VAR, m)?)
        }
        Some("npy") => {
            let (shape, values, is_f64) = crate::io::read_npy_float(path)?;
            let (h, w) = match shape[..] {
                [h, w] | [h, w, 1] => (h, w),
                _ => {
                    return Err(Error::format(
                        path,
                        format!("expected an H x W array, got {shape:?}"),
                    ))
                }
            };
            let depth = if is_f64 {
                Depth::F64(values)
            } else {
                Depth::F32(values.into_iter().map(|v| v as f32).collect())
            };
            (h, w, depth)
        }
        _ => {
            let map = crate::io::read_depth(path, crate::io::DepthScale::png(png_scale))?;
            (map.height(), map.width(), Depth::F32(map.data().to_vec()))
        }
    };
    depth.nan_to_zero();
    Ok((h, w, depth))
}

/// Where the image names came from: the list file, or the folder's `.mat`
/// files when there is no list.
#[derive(Clone, Debug, PartialEq)]
pub enum ListSource {
    File(PathBuf),
    /// No `imagelist.txt`: the folder's `NAME.mat` in byte order of the names
    /// (the means' float32 sums then run in that order).
    Folder,
}

/// The image names of a ground-truth folder, in the order of the dataset
/// means: `imagelist.txt` in the folder, else in its parent (the script reads
/// it from its working folder; a copy often keeps the `.mat` files in a
/// subfolder), each line stripped, blank lines skipped; without either, every
/// `NAME.mat` of the folder that is no `NAME_results.mat`, sorted.
pub fn image_list(dir: &Path) -> Result<(Vec<String>, ListSource)> {
    let candidates = [
        Some(dir.join("imagelist.txt")),
        dir.parent().map(|p| p.join("imagelist.txt")),
    ];
    if let Some(list) = candidates.into_iter().flatten().find(|p| p.is_file()) {
        let text = std::fs::read_to_string(&list).map_err(|e| Error::io(&list, e))?;
        let names: Vec<String> = text
            .lines()
            .map(str::trim)
            .filter(|l| !l.is_empty())
            .map(str::to_string)
            .collect();
        if names.is_empty() {
            return Err(Error::format(&list, "no image names"));
        }
        return Ok((names, ListSource::File(list)));
    }
    let entries = std::fs::read_dir(dir).map_err(|e| Error::io(dir, e))?;
    let mut names: Vec<String> = entries
        .filter_map(|e| e.ok())
        .filter_map(|e| e.file_name().into_string().ok())
        .filter_map(|f| f.strip_suffix(".mat").map(str::to_string))
        .filter(|n| !n.ends_with("_results"))
        .collect();
    names.sort();
    if names.is_empty() {
        return Err(Error::format(
            dir,
            "no imagelist.txt (here or in the parent folder) and no NAME.mat: not an iBims-1 folder",
        ));
    }
    Ok((names, ListSource::Folder))
}

/// The prediction of image `name` in `dir`: `NAME_results.mat`, else
/// `NAME.{mat,exr,npy,pfm,png}` (the first that exists).
pub fn find_prediction(dir: &Path, name: &str) -> Option<PathBuf> {
    std::iter::once(format!("{name}_results.mat"))
        .chain(["mat", "exr", "npy", "pfm", "png"].map(|e| format!("{name}.{e}")))
        .map(|f| dir.join(f))
        .find(|p| p.is_file())
}
