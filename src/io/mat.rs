//! MAT-files, version 5 (MATLAB `save -v6` / `-v7`, `scipy.io.savemat`): a reader
//! and a small writer.
//!
//! Read: both byte orders (`IM` / `MI`); plain and zlib-compressed (`miCOMPRESSED`)
//! variables; numeric arrays of every real class (double, single, int8 .. uint64),
//! logical (uint8 storage with the logical flag), char (as a `String`), and structs
//! of any dimensions whose fields are any of these. A numeric array's values may be
//! stored in a smaller type than its class (MATLAB saves a double array of small
//! integers as uint8); they are converted to the class.
//!
//! Refused with the file and the reason: MAT v7.3 (HDF5), MAT v4 and anything that
//! is not a MAT-file, truncated or inconsistent files. Cell arrays, sparse and
//! complex arrays, objects and function handles are kept as
//! [`MatValue::Unsupported`] (the rest of the file is still read) and refused only
//! when asked for through [`MatFile::matrix`] or [`MatFile::field`].
//!
//! MATLAB stores arrays column-major; a [`Matrix`] holds them row-major (C order,
//! numpy's default): dims `[h, w]` -> `data[r * w + c]`, dims `[h, w, 3]` ->
//! `data[(r * w + c) * 3 + k]`. The reorder is done while decoding, in one pass.
//!
//! Nothing is allocated for a size the file has not backed with bytes: a
//! dimensions field must agree with the data actually stored before any buffer is
//! made, and a compressed element may declare at most 64 MiB (and no more than its
//! zlib stream can inflate to) before it is inflated.
//!
//! ```
//! use p3d_tools::io::mat::{read_mat, write_mat, MatData, Matrix, WriteValue};
//!
//! let dir = tempfile::tempdir()?;
//! let path = dir.path().join("a.mat");
//! let depth = Matrix::new(vec![2, 3], MatData::F32(vec![1.0, 2.0, 3.0, 4.0, 5.0, f32::NAN]))?;
//! write_mat(&path, &[("data", WriteValue::Struct(vec![("depth", &depth)]))], true)?;
//! let file = read_mat(&path)?;
//! let back = file.field("data", "depth")?;
//! assert_eq!((back.rows(), back.cols(), back.class_name()), (2, 3, "single"));
//! assert_eq!(back.to_f64()[1], 2.0); // row 0, column 1
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
use crate::error::{Error, Result};
use std::path::{Path, PathBuf};

// Data types (the "mi" types of the format).
const MI_INT8: u32 = 1;
const MI_UINT8: u32 = 2;
const MI_INT16: u32 = 3;
const MI_UINT16: u32 = 4;
const MI_INT32: u32 = 5;
const MI_UINT32: u32 = 6;
const MI_SINGLE: u32 = 7;
const MI_DOUBLE: u32 = 9;
const MI_INT64: u32 = 12;
const MI_UINT64: u32 = 13;
const MI_MATRIX: u32 = 14;
const MI_COMPRESSED: u32 = 15;
const MI_UTF8: u32 = 16;
const MI_UTF16: u32 = 17;
const MI_UTF32: u32 = 18;

// Array classes (the "mx" classes) and the array-flags bits.
const MX_STRUCT: u32 = 2;
const MX_CHAR: u32 = 4;
const FLAG_COMPLEX: u32 = 0x0800;
const FLAG_LOGICAL: u32 = 0x0200;

/// The most one variable may inflate to. An iBims-1 image is about 5 MiB.
const MAX_ELEMENT: usize = 64 << 20;
/// Deflate expands at most about 1032:1; a tag declaring more than that lies.
const DEFLATE_MAX_RATIO: usize = 1032;
/// Structs nested deeper than this are refused, so a crafted file cannot
/// exhaust the stack.
const MAX_NESTING: usize = 32;
const HDF5_SIGNATURE: &[u8] = b"\x89HDF\r\n\x1a\n";
const V73_REFUSAL: &str = "MAT v7.3 (HDF5) files are not read; save with -v7";

/// A MAT-file's variables, in file order.
#[derive(Clone, Debug, PartialEq)]
pub struct MatFile {
    pub path: PathBuf,
    pub vars: Vec<(String, MatValue)>,
}

#[derive(Clone, Debug, PartialEq)]
pub enum MatValue {
    Matrix(Matrix),
    Struct(MatStruct),
    Char(String),
    /// What it is ("cell array", "sparse array", "complex double array", ...);
    /// its content is skipped.
    Unsupported(String),
}

/// A struct array. `elements` are in row-major order over `dims` (as a
/// [`Matrix`]'s data), each holding one value per field, in `fields` order.
#[derive(Clone, Debug, PartialEq)]
pub struct MatStruct {
    pub dims: Vec<usize>,
    pub fields: Vec<String>,
    pub elements: Vec<Vec<MatValue>>,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum MatClass {
    Double,
    Single,
    Int8,
    Uint8,
    Int16,
    Uint16,
    Int32,
    Uint32,
    Int64,
    Uint64,
    /// Stored as uint8 ([`MatData::U8`]), 0 or 1.
    Logical,
}

#[derive(Clone, Debug, PartialEq)]
pub enum MatData {
    F64(Vec<f64>),
    F32(Vec<f32>),
    I8(Vec<i8>),
    U8(Vec<u8>),
    I16(Vec<i16>),
    U16(Vec<u16>),
    I32(Vec<i32>),
    U32(Vec<u32>),
    I64(Vec<i64>),
    U64(Vec<u64>),
}

/// A real numeric or logical array. `data` is row-major (C order): dims
/// `[h, w]` -> `data[r * w + c]`; more dimensions likewise, the last fastest.
#[derive(Clone, Debug, PartialEq)]
pub struct Matrix {
    pub dims: Vec<usize>,
    pub class: MatClass,
    pub data: MatData,
}

/// Applies `$body` to the vector inside a [`MatData`], whatever its type.
macro_rules! each_data {
    ($data:expr, $v:ident => $body:expr) => {
        match $data {
            MatData::F64($v) => $body,
            MatData::F32($v) => $body,
            MatData::I8($v) => $body,
            MatData::U8($v) => $body,
            MatData::I16($v) => $body,
            MatData::U16($v) => $body,
            MatData::I32($v) => $body,
            MatData::U32($v) => $body,
            MatData::I64($v) => $body,
            MatData::U64($v) => $body,
        }
    };
}

/// Each class: its MATLAB name, its mx class code (logical is uint8's, with
/// the logical flag) and the data type the writer stores it in.
const CLASSES: [(MatClass, &str, u32, u32); 11] = [
    (MatClass::Double, "double", 6, MI_DOUBLE),
    (MatClass::Single, "single", 7, MI_SINGLE),
    (MatClass::Int8, "int8", 8, MI_INT8),
    (MatClass::Uint8, "uint8", 9, MI_UINT8),
    (MatClass::Int16, "int16", 10, MI_INT16),
    (MatClass::Uint16, "uint16", 11, MI_UINT16),
    (MatClass::Int32, "int32", 12, MI_INT32),
    (MatClass::Uint32, "uint32", 13, MI_UINT32),
    (MatClass::Int64, "int64", 14, MI_INT64),
    (MatClass::Uint64, "uint64", 15, MI_UINT64),
    (MatClass::Logical, "logical", 9, MI_UINT8),
];

impl MatClass {
    /// MATLAB's name of the class: "double", "single", "uint8", "logical", ...
    pub fn name(self) -> &'static str {
        self.entry().1
    }

    fn entry(self) -> (MatClass, &'static str, u32, u32) {
        CLASSES.into_iter().find(|c| c.0 == self).unwrap_or(CLASSES[0])
    }

    /// The class that holds `data` (U8 is uint8; set `class` to Logical after).
    fn of(data: &MatData) -> Self {
        match data {
            MatData::F64(_) => MatClass::Double,
            MatData::F32(_) => MatClass::Single,
            MatData::I8(_) => MatClass::Int8,
            MatData::U8(_) => MatClass::Uint8,
            MatData::I16(_) => MatClass::Int16,
            MatData::U16(_) => MatClass::Uint16,
            MatData::I32(_) => MatClass::Int32,
            MatData::U32(_) => MatClass::Uint32,
            MatData::I64(_) => MatClass::Int64,
            MatData::U64(_) => MatClass::Uint64,
        }
    }
}

impl Matrix {
    /// A matrix of `data` (row-major) with the class its type stands for
    /// (`U8` is uint8: set `class` to [`MatClass::Logical`] for a logical one).
    /// Err when the dims do not hold `data.len()` values.
    pub fn new(dims: Vec<usize>, data: MatData) -> Result<Self> {
        let class = MatClass::of(&data);
        let m = Matrix { dims, class, data };
        if checked_product(&m.dims) != Some(m.len()) {
            let why = format!("matrix dims {:?} do not hold {} values", m.dims, m.len());
            return Err(Error::Invalid(why));
        }
        Ok(m)
    }

    /// `dims[0]` (the height of an image).
    pub fn rows(&self) -> usize {
        self.dims.first().copied().unwrap_or(1)
    }

    /// `dims[1]` (the width of an image), as numpy's `shape[1]`: for a 3-D
    /// array `[h, w, c]` this is `w`, not `w * c`.
    pub fn cols(&self) -> usize {
        self.dims.get(1).copied().unwrap_or(1)
    }

    /// The number of values.
    pub fn len(&self) -> usize {
        each_data!(&self.data, v => v.len())
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The values as f64, row-major. Exact for every class except 64-bit
    /// integers beyond 2^53, which round to the nearest double.
    #[allow(clippy::unnecessary_cast)] // a no-op for F64 only
    pub fn to_f64(&self) -> Vec<f64> {
        each_data!(&self.data, v => v.iter().map(|&x| x as f64).collect())
    }

    /// The values as f32, row-major, when that is exact: single, the 8- and
    /// 16-bit integer classes and logical always; 32- and 64-bit integers when
    /// every value is representable. None for double: whether rounding to f32
    /// is acceptable is the caller's decision.
    pub fn to_f32(&self) -> Option<Vec<f32>> {
        // The round trip through i128 catches 2^63, which `as i64` would
        // saturate back onto i64::MAX.
        fn exact<T: Copy + Into<i128>>(v: &[T]) -> Option<Vec<f32>> {
            let wide: Vec<i128> = v.iter().map(|&x| x.into()).collect();
            wide.iter()
                .all(|&x| (x as f32) as i128 == x)
                .then(|| wide.iter().map(|&x| x as f32).collect())
        }
        match &self.data {
            MatData::F64(_) => None,
            MatData::F32(v) => Some(v.clone()),
            MatData::I8(v) => Some(v.iter().map(|&x| x as f32).collect()),
            MatData::U8(v) => Some(v.iter().map(|&x| x as f32).collect()),
            MatData::I16(v) => Some(v.iter().map(|&x| x as f32).collect()),
            MatData::U16(v) => Some(v.iter().map(|&x| x as f32).collect()),
            MatData::I32(v) => exact(v),
            MatData::U32(v) => exact(v),
            MatData::I64(v) => exact(v),
            MatData::U64(v) => exact(v),
        }
    }

    /// MATLAB's name of the class: "double", "single", "uint8", "logical", ...
    pub fn class_name(&self) -> &'static str {
        self.class.name()
    }
}

impl MatValue {
    /// What the value is, for messages: "a uint8 480x640 matrix", "a 1x1 struct", ...
    pub fn describe(&self) -> String {
        let dims = |d: &[usize]| d.iter().map(|x| x.to_string()).collect::<Vec<_>>().join("x");
        match self {
            MatValue::Matrix(m) => format!("a {} {} matrix", m.class_name(), dims(&m.dims)),
            MatValue::Struct(s) => format!("a {} struct", dims(&s.dims)),
            MatValue::Char(_) => "a char array".to_string(),
            MatValue::Unsupported(what) => format!("a {what} (not read)"),
        }
    }
}

impl MatFile {
    /// The variable `name`; Err names the file and lists the variables present.
    pub fn var(&self, name: &str) -> Result<&MatValue> {
        match self.vars.iter().find(|(n, _)| n == name) {
            Some((_, v)) => Ok(v),
            None => {
                let present = list(self.vars.iter().map(|(n, _)| n));
                let why = format!("no variable '{name}' (variables: {present})");
                Err(Error::format(&self.path, why))
            }
        }
    }

    /// The variable `name`, which must be a numeric or logical matrix.
    pub fn matrix(&self, name: &str) -> Result<&Matrix> {
        match self.var(name)? {
            MatValue::Matrix(m) => Ok(m),
            other => {
                let why = format!("variable '{name}' is {}, not a matrix", other.describe());
                Err(Error::format(&self.path, why))
            }
        }
    }

    /// A field of a 1x1 struct variable: `data.depth` -> `file.field("data", "depth")`.
    /// Err names the file, the variable and the field (and the fields present).
    pub fn field(&self, var: &str, field: &str) -> Result<&Matrix> {
        let fail =
            |why: String| Error::format(&self.path, format!("variable '{var}', field '{field}': {why}"));
        let s = match self.var(var)? {
            MatValue::Struct(s) if s.elements.len() == 1 => s,
            other => return Err(fail(format!("it is {}, not a 1x1 struct", other.describe()))),
        };
        let Some(i) = s.fields.iter().position(|f| f == field) else {
            return Err(fail(format!("no such field (fields: {})", list(&s.fields))));
        };
        match s.elements[0].get(i) {
            Some(MatValue::Matrix(m)) => Ok(m),
            Some(other) => Err(fail(format!("it is {}, not a matrix", other.describe()))),
            None => Err(fail("the field has no value".to_string())),
        }
    }
}

fn list<S: AsRef<str>>(names: impl IntoIterator<Item = S>) -> String {
    let all: Vec<String> = names.into_iter().map(|s| s.as_ref().to_string()).collect();
    if all.is_empty() {
        "none".to_string()
    } else {
        all.join(", ")
    }
}

fn checked_product(dims: &[usize]) -> Option<usize> {
    dims.iter().try_fold(1usize, |a, &d| a.checked_mul(d))
}

/// Reads a MAT-file v5. Errors name the file: [`Error::io`] when it cannot be
/// read, [`Error::format`] with the reason when its content is refused.
pub fn read_mat(path: &Path) -> Result<MatFile> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    let vars = parse(&bytes).map_err(|reason| Error::format(path, reason))?;
    Ok(MatFile {
        path: path.to_path_buf(),
        vars,
    })
}

/// Parse errors are reasons; [`read_mat`] adds the path.
type Parse<T> = std::result::Result<T, String>;

fn parse(buf: &[u8]) -> Parse<Vec<(String, MatValue)>> {
    // v7.3 is HDF5 behind a 512-byte MAT header; plain HDF5 starts with the signature.
    if buf.starts_with(b"MATLAB 7.3")
        || buf.starts_with(HDF5_SIGNATURE)
        || buf.get(512..520) == Some(HDF5_SIGNATURE)
    {
        return Err(V73_REFUSAL.to_string());
    }
    if buf.len() < 128 {
        let n = buf.len();
        return Err(if buf.starts_with(b"MATLAB") {
            format!("truncated: {n} bytes, shorter than the 128-byte MAT-file header")
        } else {
            format!("not a MAT-file ({n} bytes, shorter than a 128-byte MAT v5 header)")
        });
    }
    let big = match &buf[126..128] {
        b"IM" => false,
        b"MI" => true,
        _ => {
            return Err("not a MAT-file v5: no 'IM' or 'MI' endian indicator at byte 126 \
                        (MAT v4 files and other formats are not read)"
                .to_string())
        }
    };
    let version = if big {
        u16::from_be_bytes([buf[124], buf[125]])
    } else {
        u16::from_le_bytes([buf[124], buf[125]])
    };
    match version {
        0x0100 => {}
        0x0200 => return Err(V73_REFUSAL.to_string()),
        v => return Err(format!("unknown MAT-file version 0x{v:04x} (MAT v5 is 0x0100)")),
    }
    let mut cursor = Cursor {
        pos: 128,
        ..Cursor::new(buf, big)
    };
    let mut vars = Vec::new();
    while cursor.pos < buf.len() {
        let at = cursor.pos;
        let context = |r: String| format!("variable {} (at byte {at}): {r}", vars.len() + 1);
        let e = cursor.next().map_err(context)?;
        let var = match e.ty {
            MI_MATRIX => matrix(&e, big, 0),
            MI_COMPRESSED => inflate(e.data, big).and_then(|inner| {
                let e = Cursor::new(&inner, big).next()?;
                if e.ty != MI_MATRIX {
                    return Err(format!("compressed data type {}, not miMATRIX", e.ty));
                }
                matrix(&e, big, 0)
            }),
            t => Err(format!("data type {t} (a variable is miMATRIX or miCOMPRESSED)")),
        };
        vars.push(var.map_err(context)?);
    }
    Ok(vars)
}

/// One data element: its type and its bytes (padding excluded).
struct Element<'a> {
    ty: u32,
    data: &'a [u8],
}

struct Cursor<'a> {
    buf: &'a [u8],
    pos: usize,
    big: bool,
}

/// A 4-byte word in the file's byte order.
fn word(b: &[u8], big: bool) -> u32 {
    let b = [b[0], b[1], b[2], b[3]];
    if big {
        u32::from_be_bytes(b)
    } else {
        u32::from_le_bytes(b)
    }
}

impl<'a> Cursor<'a> {
    fn new(buf: &'a [u8], big: bool) -> Self {
        Cursor { buf, pos: 0, big }
    }

    fn u32(&self, b: &[u8]) -> u32 {
        word(b, self.big)
    }

    /// The next element: an 8-byte tag (type, byte count) then the data padded
    /// to 8 bytes, or a small element (count and type in 4 bytes, up to 4 data
    /// bytes). A compressed element is not padded.
    fn next(&mut self) -> Parse<Element<'a>> {
        let at = self.pos;
        let rest = &self.buf[at.min(self.buf.len())..];
        if rest.len() < 8 {
            let left = rest.len();
            return Err(format!("truncated: {left} bytes at byte {at}, for an 8-byte tag"));
        }
        let word = self.u32(&rest[..4]);
        if word >> 16 != 0 {
            let (ty, n) = (word & 0xffff, (word >> 16) as usize);
            if n > 4 {
                return Err(format!("small element at byte {at} of {n} bytes (at most 4)"));
            }
            self.pos += 8;
            return Ok(Element {
                ty,
                data: &rest[4..4 + n],
            });
        }
        let n = self.u32(&rest[4..8]) as usize;
        let present = rest.len() - 8;
        if n > present {
            let why = format!("truncated: the element at byte {at} needs {n} bytes, {present} left");
            return Err(why);
        }
        // The last element's padding may be missing; that loses nothing.
        let padded = if word == MI_COMPRESSED {
            n
        } else {
            n.next_multiple_of(8)
        };
        self.pos += 8 + padded.min(present);
        Ok(Element {
            ty: word,
            data: &rest[8..8 + n],
        })
    }

    fn expect(&mut self, what: &str, types: &[u32]) -> Parse<Element<'a>> {
        let e = self.next().map_err(|r| format!("{what}: {r}"))?;
        if !types.contains(&e.ty) {
            return Err(format!("{what}: data type {}, expected {types:?}", e.ty));
        }
        Ok(e)
    }

    fn i32s(&self, e: &Element) -> Vec<i32> {
        e.data.chunks_exact(4).map(|c| self.u32(c) as i32).collect()
    }
}

/// Inflates one miCOMPRESSED element: the zlib stream holds one whole element.
/// Its tag is inflated first, so the size is checked before the buffer is made.
fn inflate(z: &[u8], big: bool) -> Parse<Vec<u8>> {
    use flate2::{Decompress, FlushDecompress, Status};
    let zerr = |e: flate2::DecompressError| format!("corrupt zlib stream in a compressed element: {e}");
    let mut d = Decompress::new(true);
    let mut tag = [0u8; 8];
    d.decompress(z, &mut tag, FlushDecompress::None).map_err(zerr)?;
    if d.total_out() < 8 {
        return Err("truncated: a compressed element ends within its first tag".to_string());
    }
    // A small element (size in the first word) cannot hold an array.
    let small = word(&tag[..4], big) >> 16 != 0;
    let total = 8 + if small { 0 } else { word(&tag[4..], big) as usize };
    let cap = MAX_ELEMENT.min(z.len().saturating_mul(DEFLATE_MAX_RATIO).saturating_add(64));
    if total > cap {
        let (n, cap) = (z.len(), MAX_ELEMENT);
        return Err(format!(
            "a compressed element declares {total} bytes: more than its {n}-byte zlib \
            stream can inflate to, or the limit of {cap} bytes"
        ));
    }
    let mut out = Vec::with_capacity(total);
    out.extend_from_slice(&tag);
    while out.len() < total {
        let (len, used) = (out.len(), d.total_in());
        let rest = z.get(used as usize..).unwrap_or(&[]);
        let status = d
            .decompress_vec(rest, &mut out, FlushDecompress::Finish)
            .map_err(zerr)?;
        if status == Status::StreamEnd || (out.len() == len && d.total_in() == used) {
            break;
        }
    }
    if out.len() < total {
        let n = out.len();
        return Err(format!("truncated: inflates to {n} bytes, not {total}"));
    }
    out.truncate(total);
    Ok(out)
}

/// One miMATRIX element: (name, value). Errors inside a named variable say which.
fn matrix(e: &Element, big: bool, depth: usize) -> Parse<(String, MatValue)> {
    if e.data.is_empty() {
        // MATLAB writes an empty array (in a cell or a struct) as a bare tag.
        let empty = Matrix {
            dims: vec![0, 0],
            class: MatClass::Double,
            data: MatData::F64(Vec::new()),
        };
        return Ok((String::new(), MatValue::Matrix(empty)));
    }
    if depth > MAX_NESTING {
        return Err(format!("structs nested more than {MAX_NESTING} deep"));
    }
    let mut c = Cursor::new(e.data, big);
    let flags = c.expect("array flags", &[MI_UINT32])?;
    if flags.data.len() < 4 {
        return Err("array flags: fewer than 4 bytes".to_string());
    }
    let flags = c.u32(flags.data);
    let dims_e = c.expect("dimensions", &[MI_INT32])?;
    let dims = c.i32s(&dims_e);
    if dims.is_empty() || dims.iter().any(|&d| d < 0) {
        return Err(format!("bad dimensions {dims:?}"));
    }
    let dims: Vec<usize> = dims.into_iter().map(|d| d as usize).collect();
    let name_e = c.expect("array name", &[MI_INT8, MI_UINT8])?;
    let name_bytes = name_e.data.split(|&b| b == 0).next().unwrap_or(&[]);
    let name = String::from_utf8_lossy(name_bytes).into_owned();
    let label = if name.is_empty() {
        String::new()
    } else {
        format!("'{name}': ")
    };
    let value = array(&mut c, flags, dims, big, depth).map_err(|r| format!("{label}{r}"))?;
    Ok((name, value))
}

/// The part of a miMATRIX after its name, by class.
fn array(c: &mut Cursor, flags: u32, dims: Vec<usize>, big: bool, depth: usize) -> Parse<MatValue> {
    let code = flags & 0xff;
    // Logical is uint8's code with the logical flag.
    let logical = code == 9 && flags & FLAG_LOGICAL != 0;
    let class = CLASSES
        .iter()
        .find(|c| c.2 == code && logical == (c.0 == MatClass::Logical));
    let complex = flags & FLAG_COMPLEX != 0;
    let unsupported = |what: &str| Ok(MatValue::Unsupported(what.to_string()));
    match (code, class) {
        (1, _) => unsupported("cell array"),
        (3, _) => unsupported("MATLAB object"),
        (5, _) => unsupported("sparse array"),
        (16, _) => unsupported("function handle"),
        (17, _) => unsupported("opaque object (a MATLAB class instance: string, table, ...)"),
        (MX_STRUCT, _) => structure(c, dims, big, depth).map(MatValue::Struct),
        (MX_CHAR, _) if complex => unsupported("complex char array"),
        (MX_CHAR, _) => chars(c, &dims).map(MatValue::Char),
        (_, Some(&(_, name, ..))) if complex => unsupported(&format!("complex {name} array")),
        (_, Some(&(class, ..))) => numeric(c, dims, class).map(MatValue::Matrix),
        (_, None) => Err(format!("unknown array class {code}")),
    }
}

/// The real part: checked against the dims, then decoded to the class, row-major.
fn numeric(c: &mut Cursor, dims: Vec<usize>, class: MatClass) -> Parse<Matrix> {
    let re = c.next().map_err(|r| format!("real part: {r}"))?;
    check_count(&re, &dims)?;
    let (ty, b, big) = (re.ty, re.data, c.big);
    let data = match class {
        MatClass::Double => MatData::F64(convert(ty, b, &dims, big)?),
        MatClass::Single => MatData::F32(convert(ty, b, &dims, big)?),
        MatClass::Int8 => MatData::I8(convert(ty, b, &dims, big)?),
        MatClass::Uint8 | MatClass::Logical => MatData::U8(convert(ty, b, &dims, big)?),
        MatClass::Int16 => MatData::I16(convert(ty, b, &dims, big)?),
        MatClass::Uint16 => MatData::U16(convert(ty, b, &dims, big)?),
        MatClass::Int32 => MatData::I32(convert(ty, b, &dims, big)?),
        MatClass::Uint32 => MatData::U32(convert(ty, b, &dims, big)?),
        MatClass::Int64 => MatData::I64(convert(ty, b, &dims, big)?),
        MatClass::Uint64 => MatData::U64(convert(ty, b, &dims, big)?),
    };
    Ok(Matrix { dims, class, data })
}

fn mi_size(ty: u32) -> Option<usize> {
    Some(match ty {
        MI_INT8 | MI_UINT8 | MI_UTF8 => 1,
        MI_INT16 | MI_UINT16 | MI_UTF16 => 2,
        MI_INT32 | MI_UINT32 | MI_SINGLE | MI_UTF32 => 4,
        MI_DOUBLE | MI_INT64 | MI_UINT64 => 8,
        _ => return None,
    })
}

/// The data must hold exactly the number of values the dims declare: this is
/// the check that keeps a lying dims field from sizing any buffer.
fn check_count(e: &Element, dims: &[usize]) -> Parse<()> {
    let size = mi_size(e.ty).ok_or_else(|| format!("values stored as data type {}", e.ty))?;
    let stored = e.data.len() / size;
    if stored * size != e.data.len() || checked_product(dims) != Some(stored) {
        return Err(format!("the dimensions {dims:?} do not match {stored} values"));
    }
    Ok(())
}

/// Conversions from a stored type to a class's type, as MATLAB does on load
/// (the stored values fit the class when MATLAB wrote them).
trait Elem: Copy + Default {
    fn from_i64(v: i64) -> Self;
    fn from_u64(v: u64) -> Self;
    fn from_f32(v: f32) -> Self;
    fn from_f64(v: f64) -> Self;
}

macro_rules! elem {
    ($($t:ty),*) => {$(
        impl Elem for $t {
            fn from_i64(v: i64) -> Self { v as $t }
            fn from_u64(v: u64) -> Self { v as $t }
            fn from_f32(v: f32) -> Self { v as $t }
            fn from_f64(v: f64) -> Self { v as $t }
        }
    )*};
}
elem!(f64, f32, i8, u8, i16, u16, i32, u32, i64, u64);

/// Decodes column-major values of stored type `ty` into row-major values of T.
/// One loop per (stored type, byte order), so the inner loop has no branch.
fn convert<T: Elem>(ty: u32, b: &[u8], dims: &[usize], big: bool) -> Parse<Vec<T>> {
    macro_rules! go {
        ($n:literal, $s:ty, $from:ident) => {
            if big {
                gather::<T, $n>(b, dims, |x| T::$from(<$s>::from_be_bytes(x) as _))
            } else {
                gather::<T, $n>(b, dims, |x| T::$from(<$s>::from_le_bytes(x) as _))
            }
        };
    }
    Ok(match ty {
        MI_INT8 => go!(1, i8, from_i64),
        MI_UINT8 | MI_UTF8 => go!(1, u8, from_i64),
        MI_INT16 => go!(2, i16, from_i64),
        MI_UINT16 | MI_UTF16 => go!(2, u16, from_i64),
        MI_INT32 => go!(4, i32, from_i64),
        MI_UINT32 | MI_UTF32 => go!(4, u32, from_i64),
        MI_INT64 => go!(8, i64, from_i64),
        MI_UINT64 => go!(8, u64, from_u64),
        MI_SINGLE => go!(4, f32, from_f32),
        MI_DOUBLE => go!(8, f64, from_f64),
        t => return Err(format!("values stored as data type {t}")),
    })
}

/// Column-major values (N bytes each) to row-major, in one pass, tile by tile:
/// a run of consecutive stored values (one cache line) goes to as many rows,
/// so reads and writes both stay within a few cache lines.
fn gather<T: Copy + Default, const N: usize>(b: &[u8], dims: &[usize], f: impl Fn([u8; N]) -> T) -> Vec<T> {
    // A tile's column is one cache line of the stored values.
    let tile = (64 / N).max(8);
    let decode = |c: &[u8]| {
        let mut x = [0u8; N];
        x.copy_from_slice(c);
        f(x)
    };
    let n = b.len() / N;
    let dims: Vec<usize> = dims.iter().copied().filter(|&d| d != 1).collect();
    if dims.len() <= 1 || n == 0 {
        return b.chunks_exact(N).map(decode).collect();
    }
    // The array as d0 x rest: a value's column-major offset is i0 + d0 * J, J
    // the column-major offset of its other indices; its row-major one is
    // i0 * rest + j, j theirs in row-major order. `from[j]` = d0 * J.
    let (d0, rest) = (dims[0], n / dims[0]);
    let mut from = Vec::with_capacity(rest);
    col_major_offsets(&dims[1..], rest, |j| from.push(j * d0));
    let mut out = vec![T::default(); n];
    for i0 in (0..d0).step_by(tile) {
        let i1 = (i0 + tile).min(d0);
        for (j, &base) in from.iter().enumerate() {
            let column = &b[(base + i0) * N..(base + i1) * N];
            for (k, c) in column.chunks_exact(N).enumerate() {
                out[(i0 + k) * rest + j] = decode(c);
            }
        }
    }
    out
}

/// Calls `visit` with the column-major offset of each of the `n` values of an
/// array of `dims`, in row-major order. `n` is the product of `dims`.
fn col_major_offsets(dims: &[usize], n: usize, mut visit: impl FnMut(usize)) {
    // Singleton dimensions change nothing; with at most one dimension left the
    // two orders are the same.
    let dims: Vec<usize> = dims.iter().copied().filter(|&d| d != 1).collect();
    if dims.len() <= 1 || n == 0 {
        (0..n).for_each(visit);
        return;
    }
    let nd = dims.len();
    let mut stride = vec![1usize; nd];
    for k in 1..nd {
        stride[k] = stride[k - 1] * dims[k - 1];
    }
    let (last, last_stride) = (dims[nd - 1], stride[nd - 1]);
    // An odometer over all dimensions but the last, the last of them fastest;
    // `base` is its column-major offset.
    let mut idx = vec![0usize; nd - 1];
    let mut base = 0usize;
    for _ in 0..n / last {
        for j in 0..last {
            visit(base + j * last_stride);
        }
        for k in (0..nd - 1).rev() {
            idx[k] += 1;
            base += stride[k];
            if idx[k] < dims[k] {
                break;
            }
            base -= stride[k] * dims[k];
            idx[k] = 0;
        }
    }
}

/// A char array as text: rows joined by newlines (a 1xN array is one line).
fn chars(c: &mut Cursor, dims: &[usize]) -> Parse<String> {
    let e = c.next().map_err(|r| format!("char data: {r}"))?;
    if e.ty == MI_UTF8 {
        // UTF-8 counts bytes, not characters: it cannot be checked against the dims.
        return Ok(String::from_utf8_lossy(e.data).into_owned());
    }
    check_count(&e, dims)?;
    let units: Vec<u32> = convert(e.ty, e.data, dims, c.big)?;
    let rows = dims.first().copied().unwrap_or(1).max(1);
    let per_row = units.len() / rows;
    let mut text = String::with_capacity(units.len() + rows);
    for (r, row) in units.chunks(per_row.max(1)).enumerate() {
        if r > 0 {
            text.push('\n');
        }
        if matches!(e.ty, MI_UINT16 | MI_UTF16 | MI_INT16) {
            let row = row.iter().map(|&u| u as u16);
            text.extend(char::decode_utf16(row).map(|ch| ch.unwrap_or(char::REPLACEMENT_CHARACTER)));
        } else {
            let ch = |&u: &u32| char::from_u32(u).unwrap_or(char::REPLACEMENT_CHARACTER);
            text.extend(row.iter().map(ch));
        }
    }
    Ok(text)
}

/// A struct: the field-name length, the names (NUL-padded, concatenated), then
/// one miMATRIX per field per element, elements column-major.
fn structure(c: &mut Cursor, dims: Vec<usize>, big: bool, depth: usize) -> Parse<MatStruct> {
    let len_e = c.expect("field name length", &[MI_INT32])?;
    let name_len = match c.i32s(&len_e)[..] {
        [n] if (0..=4096).contains(&n) => n as usize,
        _ => return Err("bad field name length".to_string()),
    };
    let names_e = c.expect("field names", &[MI_INT8, MI_UINT8])?;
    let fields: Vec<String> = match name_len {
        0 if names_e.data.is_empty() => Vec::new(),
        n if n > 0 && names_e.data.len() % n == 0 => names_e
            .data
            .chunks(n)
            .map(|f| String::from_utf8_lossy(f.split(|&b| b == 0).next().unwrap_or(&[])).into_owned())
            .collect(),
        n => return Err(format!("{n}-byte field names in {} bytes", names_e.data.len())),
    };
    let count = checked_product(&dims).ok_or("struct dimensions overflow")?;
    // Every field of every element takes at least an 8-byte tag; a struct
    // without fields takes nothing, so its element count is capped instead.
    let left = c.buf.len().saturating_sub(c.pos);
    let needed = count.checked_mul(fields.len()).and_then(|x| x.checked_mul(8));
    if needed.is_none_or(|x| x > left) || (fields.is_empty() && count > 1 << 16) {
        let f = fields.len();
        let why = format!("a {dims:?} struct of {f} fields does not fit in {left} bytes");
        return Err(why);
    }
    let mut stored = Vec::with_capacity(count);
    for _ in 0..count {
        let mut values = Vec::with_capacity(fields.len());
        for f in &fields {
            let e = c.expect(&format!("field '{f}'"), &[MI_MATRIX])?;
            let (_, v) = matrix(&e, big, depth + 1).map_err(|r| format!("field '{f}': {r}"))?;
            values.push(v);
        }
        stored.push(Some(values));
    }
    let mut elements = Vec::with_capacity(count);
    col_major_offsets(&dims, count, |i| {
        elements.push(stored[i].take().unwrap_or_default())
    });
    Ok(MatStruct {
        dims,
        fields,
        elements,
    })
}

/// What [`write_mat`] writes: a numeric matrix, or a 1x1 struct of them.
#[derive(Clone, Debug)]
pub enum WriteValue<'a> {
    Matrix(&'a Matrix),
    Struct(Vec<(&'a str, &'a Matrix)>),
}

/// Writes a MAT-file v5 (little-endian), each variable zlib-compressed when
/// `compress` (as `save -v7`), else plain (as `save -v6`). Matrices are given
/// row-major and written column-major; dims of fewer than two are written as
/// `[1, n]` (a row vector). Names must be MATLAB identifiers (a letter, then
/// letters, digits, `_`; at most 63). The file is written atomically.
pub fn write_mat(path: &Path, vars: &[(&str, WriteValue)], compress: bool) -> Result<()> {
    let at = path.display();
    let refuse = |name: &str, why: String| Error::Invalid(format!("{at}: variable '{name}': {why}"));
    let mut out = Vec::with_capacity(128);
    let os = std::env::consts::OS;
    let text = format!("MATLAB 5.0 MAT-file, Platform: {os}, Created by: p3d-tools");
    out.extend_from_slice(format!("{text:<116.116}").as_bytes()); // 116 bytes of text
    out.extend_from_slice(&[0; 8]); // no subsystem data
    out.extend_from_slice(&0x0100u16.to_le_bytes());
    out.extend_from_slice(b"IM");
    for (name, value) in vars {
        identifier(name).map_err(|w| refuse(name, w))?;
        let element = match value {
            WriteValue::Matrix(m) => matrix_element(name, m),
            WriteValue::Struct(fields) => struct_element(name, fields),
        }
        .map_err(|w| refuse(name, w))?;
        if compress {
            use std::io::Write;
            let mut z = flate2::write::ZlibEncoder::new(Vec::new(), flate2::Compression::default());
            let zipped = z
                .write_all(&element)
                .and_then(|_| z.finish())
                .map_err(|e| Error::io(path, e))?;
            let len = u32::try_from(zipped.len()).map_err(|_| refuse(name, "over 4 GiB".into()))?;
            out.extend_from_slice(&MI_COMPRESSED.to_le_bytes());
            out.extend_from_slice(&len.to_le_bytes());
            out.extend_from_slice(&zipped);
        } else {
            out.extend_from_slice(&element);
        }
    }
    crate::io::write_atomically(path, |w| std::io::Write::write_all(w, &out))
}

fn identifier(name: &str) -> Parse<()> {
    let mut chars = name.chars();
    let ok = chars.next().is_some_and(|c| c.is_ascii_alphabetic())
        && chars.all(|c| c.is_ascii_alphanumeric() || c == '_')
        && name.len() <= 63;
    if ok {
        Ok(())
    } else {
        Err(format!("'{name}' is not a MATLAB name"))
    }
}

/// One element, little-endian: small (in 8 bytes) when it holds 4 bytes or fewer.
fn put(out: &mut Vec<u8>, ty: u32, data: &[u8]) -> Parse<()> {
    if data.len() <= 4 {
        out.extend_from_slice(&(((data.len() as u32) << 16) | ty).to_le_bytes());
        out.extend_from_slice(data);
        out.resize(out.len() + 4 - data.len(), 0);
    } else {
        let len = u32::try_from(data.len()).map_err(|_| "an element over 4 GiB".to_string())?;
        out.extend_from_slice(&ty.to_le_bytes());
        out.extend_from_slice(&len.to_le_bytes());
        out.extend_from_slice(data);
        out.resize(out.len().next_multiple_of(8), 0);
    }
    Ok(())
}

/// The miMATRIX tag around `body`.
fn wrap(body: Vec<u8>) -> Parse<Vec<u8>> {
    let len = u32::try_from(body.len()).map_err(|_| "an array over 4 GiB".to_string())?;
    let mut out = Vec::with_capacity(body.len() + 8);
    out.extend_from_slice(&MI_MATRIX.to_le_bytes());
    out.extend_from_slice(&len.to_le_bytes());
    out.extend_from_slice(&body);
    Ok(out)
}

/// Flags, dims and name: the head of every miMATRIX.
fn head(out: &mut Vec<u8>, flags: u32, dims: &[usize], name: &str) -> Parse<()> {
    let mut flag_bytes = flags.to_le_bytes().to_vec();
    flag_bytes.extend_from_slice(&[0; 4]);
    put(out, MI_UINT32, &flag_bytes)?;
    let dims: Vec<usize> = match dims {
        [] => vec![1, 1],
        [n] => vec![1, *n],
        d => d.to_vec(),
    };
    let mut dim_bytes = Vec::with_capacity(4 * dims.len());
    for d in dims {
        let d = i32::try_from(d).map_err(|_| format!("dimension {d} over the format's 2^31 - 1"))?;
        dim_bytes.extend_from_slice(&d.to_le_bytes());
    }
    put(out, MI_INT32, &dim_bytes)?;
    put(out, MI_INT8, name.as_bytes())
}

fn matrix_element(name: &str, m: &Matrix) -> Parse<Vec<u8>> {
    let logical = m.class == MatClass::Logical;
    if MatClass::of(&m.data) != m.class && !(logical && matches!(m.data, MatData::U8(_))) {
        let data = MatClass::of(&m.data);
        return Err(format!("class {} with {data:?} data", m.class_name()));
    }
    if checked_product(&m.dims) != Some(m.len()) {
        return Err(format!("dims {:?} do not hold {} values", m.dims, m.len()));
    }
    let (_, _, code, ty) = m.class.entry();
    let mut body = Vec::new();
    let flags = code | if logical { FLAG_LOGICAL } else { 0 };
    head(&mut body, flags, &m.dims, name)?;
    let bytes = each_data!(&m.data, v => column_major_bytes(v, &m.dims, |x| x.to_le_bytes()));
    put(&mut body, ty, &bytes)?;
    wrap(body)
}

/// Row-major values to column-major bytes.
fn column_major_bytes<T: Copy, const N: usize>(v: &[T], dims: &[usize], f: impl Fn(T) -> [u8; N]) -> Vec<u8> {
    let mut out = vec![0u8; v.len() * N];
    let mut k = 0;
    col_major_offsets(dims, v.len(), |i| {
        out[i * N..i * N + N].copy_from_slice(&f(v[k]));
        k += 1;
    });
    out
}

fn struct_element(name: &str, fields: &[(&str, &Matrix)]) -> Parse<Vec<u8>> {
    let mut body = Vec::new();
    head(&mut body, MX_STRUCT, &[1, 1], name)?;
    let len = fields.iter().map(|(f, _)| f.len()).max().unwrap_or(0) + 1;
    put(&mut body, MI_INT32, &(len as i32).to_le_bytes())?;
    let mut names = vec![0u8; len * fields.len()];
    for (i, (f, _)) in fields.iter().enumerate() {
        identifier(f).map_err(|w| format!("field {w}"))?;
        if fields[..i].iter().any(|(g, _)| g == f) {
            return Err(format!("field '{f}' given twice"));
        }
        names[i * len..i * len + f.len()].copy_from_slice(f.as_bytes());
    }
    put(&mut body, MI_INT8, &names)?;
    for (f, m) in fields {
        body.extend_from_slice(&matrix_element("", m).map_err(|w| format!("field '{f}': {w}"))?);
    }
    wrap(body)
}
