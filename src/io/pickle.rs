//! A pickle reader that knows numpy arrays and nothing else, and the writer of
//! the one pickle numpy's `np.save` makes for a 1-D object array of numeric
//! arrays (`gt_depths.npz`, monodepth2's `export_gt_depth.py`, when its maps
//! differ in size).
//!
//! Why not a general unpickler: a pickle is a program, and `np.load(...,
//! allow_pickle=True)` runs whatever callable it names. This reader is a small
//! stack machine over the opcodes numpy's arrays need (protocols 2-5, no
//! out-of-band buffers); the only globals it accepts are
//! `numpy.core.multiarray._reconstruct` (or `numpy._core.multiarray`, numpy 2's
//! name), `numpy.ndarray` and `numpy.dtype`, each only in the call that
//! `ndarray.__reduce__` writes, and dtypes only numeric ones (bool, integers,
//! floats) or `object` for the outer array. Any other global, opcode or shape
//! is an error naming what was refused; nothing is ever called. Every length
//! is checked against the bytes that remain before anything is allocated, and
//! array data stays a range of the input until it is converted.
use std::cell::RefCell;
use std::collections::HashMap;
use std::ops::Range;
use std::rc::Rc;

/// A numeric dtype: kind (`b` bool, `i` signed, `u` unsigned, `f` float),
/// item size in bytes, and whether the data is big-endian.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct NumericDtype {
    pub kind: u8,
    pub size: usize,
    pub big_endian: bool,
}

impl NumericDtype {
    /// `'<f4'`, `'|u1'`, ...: numpy's `descr` strings.
    pub fn parse_descr(descr: &str) -> Option<Self> {
        let b = descr.as_bytes();
        if b.len() < 3 {
            return None;
        }
        let big_endian = match b[0] {
            b'<' | b'|' | b'=' => false,
            b'>' => true,
            _ => return None,
        };
        Self::parse_code(&descr[1..], big_endian)
    }

    /// `f4`, `i2`, `b1`, `u8`, ... with the byte order given apart.
    fn parse_code(code: &str, big_endian: bool) -> Option<Self> {
        let (kind, size) = code.split_at(1);
        let kind = kind.as_bytes()[0];
        let size: usize = size.parse().ok()?;
        let ok = match kind {
            b'b' => size == 1,
            b'i' | b'u' => matches!(size, 1 | 2 | 4 | 8),
            b'f' => matches!(size, 4 | 8),
            _ => false,
        };
        ok.then_some(NumericDtype {
            kind,
            size,
            big_endian: big_endian && size > 1,
        })
    }

    /// Element `k` of raw data as f64 (exact for every kind but 64-bit integers
    /// beyond 2^53, which depth maps never hold).
    pub fn value(&self, data: &[u8], k: usize) -> f64 {
        let s = &data[k * self.size..(k + 1) * self.size];
        let mut a = [0u8; 8];
        a[..self.size].copy_from_slice(s);
        if self.big_endian {
            a[..self.size].reverse();
        }
        match (self.kind, self.size) {
            (b'b', _) | (b'u', 1) => a[0] as f64,
            (b'i', 1) => a[0] as i8 as f64,
            (b'i', 2) => i16::from_le_bytes([a[0], a[1]]) as f64,
            (b'u', 2) => u16::from_le_bytes([a[0], a[1]]) as f64,
            (b'i', 4) => i32::from_le_bytes([a[0], a[1], a[2], a[3]]) as f64,
            (b'u', 4) => u32::from_le_bytes([a[0], a[1], a[2], a[3]]) as f64,
            (b'i', 8) => i64::from_le_bytes(a) as f64,
            (b'u', 8) => u64::from_le_bytes(a) as f64,
            (b'f', 4) => f32::from_le_bytes([a[0], a[1], a[2], a[3]]) as f64,
            _ => f64::from_le_bytes(a),
        }
    }
}

/// A numeric array read out of a pickle: shape, dtype, order and its bytes.
#[derive(Clone, Debug, PartialEq)]
pub struct NumericArray {
    pub shape: Vec<usize>,
    pub dtype: NumericDtype,
    pub fortran: bool,
    /// The raw data, `shape.product() * dtype.size` bytes.
    pub data: Vec<u8>,
}

impl NumericArray {
    /// The values as f32 in C (row-major) order.
    pub fn to_f32_c_order(&self) -> Vec<f32> {
        let n: usize = self.shape.iter().product();
        let mut out = vec![0.0f32; n];
        if self.fortran && self.shape.len() >= 2 {
            // Fortran order: the first axis varies fastest.
            let mut strides = vec![1usize; self.shape.len()];
            for d in 1..self.shape.len() {
                strides[d] = strides[d - 1] * self.shape[d - 1];
            }
            let mut idx = vec![0usize; self.shape.len()];
            for o in out.iter_mut() {
                let f: usize = idx.iter().zip(&strides).map(|(i, s)| i * s).sum();
                *o = self.dtype.value(&self.data, f) as f32;
                for d in (0..idx.len()).rev() {
                    idx[d] += 1;
                    if idx[d] < self.shape[d] {
                        break;
                    }
                    idx[d] = 0;
                }
            }
        } else {
            for (k, o) in out.iter_mut().enumerate() {
                *o = self.dtype.value(&self.data, k) as f32;
            }
        }
        out
    }
}

#[derive(Clone, Debug)]
enum Global {
    Reconstruct,
    NdArray,
    Dtype,
}

/// A value on the machine's stack. Tuples, strings and arrays are shared (`Rc`),
/// so that DUP and memo GETs are O(1): a pickle that duplicates and nests a
/// value n times must not take 2^n memory.
#[derive(Clone, Debug)]
enum Value {
    Mark,
    None,
    Bool(bool),
    Int(i64),
    Str(Rc<str>),
    Bytes(Range<usize>),
    Tuple(Rc<Vec<Value>>),
    /// An index into the list arena (lists are mutable and may be memoized).
    List(usize),
    Global(Global),
    /// A dtype: `numpy.dtype(code, False, True)`, then BUILD sets its byte order.
    /// BUILD changes an object in place (as Python's does), so every reference to
    /// it, memoized ones included, sees the result: shared and mutable.
    Dtype(Rc<RefCell<DtypeValue>>),
    /// `_reconstruct(ndarray, (0,), b'b')`: `None` until its BUILD.
    Array(Rc<RefCell<Option<ArrayValue>>>),
}

#[derive(Clone, Debug)]
struct DtypeValue {
    code: Rc<str>,
    order: Option<u8>,
}

#[derive(Clone, Debug)]
enum ArrayValue {
    Numeric {
        shape: Vec<usize>,
        dtype: NumericDtype,
        fortran: bool,
        data: Range<usize>,
    },
    /// A 1-D object array: its items are the list's (the count checked at BUILD).
    Object { list: usize },
}

/// What a numpy pickle held: one array of numbers, or a (1-D) object array of them.
#[derive(Clone, Debug, PartialEq)]
pub enum PickledArray {
    Numeric(NumericArray),
    Objects(Vec<NumericArray>),
}

/// Reads the pickle numpy writes for an object array (`.npy` with descr `|O`).
/// `Err` says what was refused or where the pickle is damaged.
pub fn read_numpy_pickle(bytes: &[u8]) -> Result<PickledArray, String> {
    Machine::new(bytes).run()
}

struct Machine<'a> {
    b: &'a [u8],
    pos: usize,
    stack: Vec<Value>,
    memo: HashMap<u32, Value>,
    lists: Vec<Vec<Value>>,
    next_memo: u32,
}

const REFUSED: &str = "only numpy arrays of numeric dtypes (and object arrays of them) are read";

impl<'a> Machine<'a> {
    fn new(b: &'a [u8]) -> Self {
        Machine {
            b,
            pos: 0,
            stack: Vec::new(),
            memo: HashMap::new(),
            lists: Vec::new(),
            next_memo: 0,
        }
    }

    fn take(&mut self, n: usize) -> Result<Range<usize>, String> {
        if n > self.b.len() - self.pos {
            return Err(format!(
                "truncated pickle: {n} bytes wanted at offset {}, {} left",
                self.pos,
                self.b.len() - self.pos
            ));
        }
        let r = self.pos..self.pos + n;
        self.pos += n;
        Ok(r)
    }

    fn uint(&mut self, n: usize) -> Result<u64, String> {
        let r = self.take(n)?;
        let mut a = [0u8; 8];
        a[..n].copy_from_slice(&self.b[r]);
        Ok(u64::from_le_bytes(a))
    }

    fn len(&mut self, n: usize) -> Result<usize, String> {
        let v = self.uint(n)?;
        if v > (self.b.len() - self.pos) as u64 {
            return Err(format!(
                "a length of {v} at offset {} runs past the end of the pickle",
                self.pos
            ));
        }
        Ok(v as usize)
    }

    fn text(&mut self, n: usize) -> Result<Rc<str>, String> {
        let r = self.take(n)?;
        std::str::from_utf8(&self.b[r])
            .map(Rc::from)
            .map_err(|_| "a string in the pickle is not UTF-8".to_string())
    }

    fn line(&mut self) -> Result<Rc<str>, String> {
        let rest = &self.b[self.pos..];
        let Some(end) = rest.iter().position(|&c| c == b'\n') else {
            return Err("truncated pickle: a GLOBAL's name has no end of line".into());
        };
        let s = self.text(end)?;
        self.pos += 1;
        Ok(s)
    }

    fn pop(&mut self) -> Result<Value, String> {
        match self.stack.pop() {
            Some(Value::Mark) | None => {
                Err(format!("damaged pickle: stack underflow at offset {}", self.pos))
            }
            Some(v) => Ok(v),
        }
    }

    fn pop_mark(&mut self) -> Result<Vec<Value>, String> {
        let Some(k) = self.stack.iter().rposition(|v| matches!(v, Value::Mark)) else {
            return Err(format!("damaged pickle: no MARK at offset {}", self.pos));
        };
        let items = self.stack.split_off(k + 1);
        self.stack.pop();
        Ok(items)
    }

    fn memo_put(&mut self, key: u32) -> Result<(), String> {
        let v = self
            .stack
            .last()
            .cloned()
            .ok_or("damaged pickle: memoizing an empty stack")?;
        if matches!(v, Value::Mark) {
            return Err("damaged pickle: memoizing a MARK".into());
        }
        self.memo.insert(key, v);
        Ok(())
    }

    fn memo_get(&mut self, key: u32) -> Result<(), String> {
        let v = self
            .memo
            .get(&key)
            .cloned()
            .ok_or_else(|| format!("damaged pickle: memo {key} was never set"))?;
        self.stack.push(v);
        Ok(())
    }

    fn global(module: &str, name: &str) -> Result<Global, String> {
        match (module, name) {
            ("numpy.core.multiarray" | "numpy._core.multiarray", "_reconstruct") => Ok(Global::Reconstruct),
            ("numpy", "ndarray") => Ok(Global::NdArray),
            ("numpy", "dtype") => Ok(Global::Dtype),
            _ => Err(format!(
                "refused: the pickle asks for the global {module}.{name}; {REFUSED}"
            )),
        }
    }

    fn run(mut self) -> Result<PickledArray, String> {
        loop {
            let op = self.b.get(self.pos).copied().ok_or("truncated pickle: no STOP")?;
            self.pos += 1;
            match op {
                0x80 => {
                    let v = self.uint(1)?;
                    if !(2..=5).contains(&v) {
                        return Err(format!("unsupported pickle protocol {v}"));
                    }
                }
                0x95 => {
                    self.uint(8)?; // FRAME: a length hint only
                }
                b'.' => return self.finish(),
                b'(' => self.stack.push(Value::Mark),
                b'0' => {
                    self.pop()?;
                }
                b'1' => {
                    self.pop_mark()?;
                }
                b'2' => {
                    let v = self.pop()?;
                    self.stack.push(v.clone());
                    self.stack.push(v);
                }
                b'N' => self.stack.push(Value::None),
                0x88 => self.stack.push(Value::Bool(true)),
                0x89 => self.stack.push(Value::Bool(false)),
                b'J' => {
                    let v = self.uint(4)? as u32 as i32;
                    self.stack.push(Value::Int(v as i64));
                }
                b'K' => {
                    let v = self.uint(1)?;
                    self.stack.push(Value::Int(v as i64));
                }
                b'M' => {
                    let v = self.uint(2)?;
                    self.stack.push(Value::Int(v as i64));
                }
                0x8a => {
                    // LONG1: little-endian two's complement, up to 8 bytes here.
                    let n = self.uint(1)? as usize;
                    if n > 8 {
                        return Err("refused: an integer longer than 64 bits".into());
                    }
                    let r = self.take(n)?;
                    let mut a = [0u8; 8];
                    a[..n].copy_from_slice(&self.b[r]);
                    if n > 0 && n < 8 && self.b[self.pos - 1] & 0x80 != 0 {
                        a[n..].fill(0xff);
                    }
                    self.stack.push(Value::Int(i64::from_le_bytes(a)));
                }
                0x8c => {
                    let n = self.len(1)?;
                    let s = self.text(n)?;
                    self.stack.push(Value::Str(s));
                }
                b'X' => {
                    let n = self.len(4)?;
                    let s = self.text(n)?;
                    self.stack.push(Value::Str(s));
                }
                0x8d => {
                    let n = self.len(8)?;
                    let s = self.text(n)?;
                    self.stack.push(Value::Str(s));
                }
                // SHORT_BINBYTES, BINBYTES, BINBYTES8; SHORT_BINSTRING, BINSTRING
                // (Python 2 strings, which numpy loads as bytes).
                b'C' | b'U' => {
                    let n = self.len(1)?;
                    let r = self.take(n)?;
                    self.stack.push(Value::Bytes(r));
                }
                b'B' | b'T' => {
                    let n = self.len(4)?;
                    let r = self.take(n)?;
                    self.stack.push(Value::Bytes(r));
                }
                0x8e => {
                    let n = self.len(8)?;
                    let r = self.take(n)?;
                    self.stack.push(Value::Bytes(r));
                }
                b')' => self.stack.push(Value::Tuple(Rc::new(Vec::new()))),
                b't' => {
                    let items = self.pop_mark()?;
                    self.stack.push(Value::Tuple(Rc::new(items)));
                }
                0x85..=0x87 => {
                    let n = (op - 0x84) as usize;
                    let mut items = Vec::with_capacity(n);
                    for _ in 0..n {
                        items.push(self.pop()?);
                    }
                    items.reverse();
                    self.stack.push(Value::Tuple(Rc::new(items)));
                }
                b']' => {
                    self.lists.push(Vec::new());
                    self.stack.push(Value::List(self.lists.len() - 1));
                }
                b'l' => {
                    let items = self.pop_mark()?;
                    self.lists.push(items);
                    self.stack.push(Value::List(self.lists.len() - 1));
                }
                b'a' => {
                    let v = self.pop()?;
                    let Some(Value::List(l)) = self.stack.last() else {
                        return Err("damaged pickle: APPEND to something not a list".into());
                    };
                    let l = *l;
                    self.lists[l].push(v);
                }
                b'e' => {
                    let items = self.pop_mark()?;
                    let Some(Value::List(l)) = self.stack.last() else {
                        return Err("damaged pickle: APPENDS to something not a list".into());
                    };
                    let l = *l;
                    self.lists[l].extend(items);
                }
                b'c' => {
                    let module = self.line()?;
                    let name = self.line()?;
                    let g = Self::global(&module, &name)?;
                    self.stack.push(Value::Global(g));
                }
                0x93 => {
                    let name = self.pop()?;
                    let module = self.pop()?;
                    let (Value::Str(module), Value::Str(name)) = (module, name) else {
                        return Err("damaged pickle: STACK_GLOBAL without two strings".into());
                    };
                    let g = Self::global(&module, &name)?;
                    self.stack.push(Value::Global(g));
                }
                b'q' => {
                    let k = self.uint(1)? as u32;
                    self.memo_put(k)?;
                }
                b'r' => {
                    let k = self.uint(4)? as u32;
                    self.memo_put(k)?;
                }
                0x94 => {
                    let k = self.next_memo;
                    self.next_memo += 1;
                    self.memo_put(k)?;
                }
                b'h' => {
                    let k = self.uint(1)? as u32;
                    self.memo_get(k)?;
                }
                b'j' => {
                    let k = self.uint(4)? as u32;
                    self.memo_get(k)?;
                }
                b'R' => {
                    let args = self.pop()?;
                    let f = self.pop()?;
                    let v = self.reduce(f, args)?;
                    self.stack.push(v);
                }
                b'b' => {
                    let state = self.pop()?;
                    let obj = self.pop()?;
                    let v = self.build(obj, state)?;
                    self.stack.push(v);
                }
                other => {
                    return Err(format!(
                        "refused: pickle opcode 0x{other:02x} at offset {} is not one numpy arrays use; {REFUSED}",
                        self.pos - 1
                    ))
                }
            }
        }
    }

    /// The two calls numpy's arrays make: `_reconstruct(ndarray, (0,), b'b')` and
    /// `dtype(code, False, True)`.
    fn reduce(&self, f: Value, args: Value) -> Result<Value, String> {
        let Value::Tuple(args) = args else {
            return Err("damaged pickle: REDUCE arguments are not a tuple".into());
        };
        match f {
            Value::Global(Global::Reconstruct) => match args.as_slice() {
                [Value::Global(Global::NdArray), Value::Tuple(_), Value::Bytes(_)] => {
                    Ok(Value::Array(Rc::new(RefCell::new(None))))
                }
                _ => Err(format!(
                    "refused: _reconstruct called with other arguments than an ndarray's; {REFUSED}"
                )),
            },
            Value::Global(Global::Dtype) => match args.as_slice() {
                [Value::Str(code), Value::Bool(_), Value::Bool(_)] => {
                    if &**code != "O8" && NumericDtype::parse_code(code, false).is_none() {
                        return Err(format!("refused: dtype {code:?} is not numeric; {REFUSED}"));
                    }
                    Ok(Value::Dtype(Rc::new(RefCell::new(DtypeValue {
                        code: code.clone(),
                        order: None,
                    }))))
                }
                _ => Err(format!(
                    "refused: numpy.dtype called with unexpected arguments; {REFUSED}"
                )),
            },
            Value::Global(Global::NdArray) => {
                Err(format!("refused: numpy.ndarray called directly; {REFUSED}"))
            }
            _ => Err(format!(
                "refused: REDUCE of something that is not an accepted global; {REFUSED}"
            )),
        }
    }

    fn int(v: &Value) -> Option<i64> {
        match v {
            Value::Int(i) => Some(*i),
            Value::Bool(b) => Some(*b as i64),
            _ => None,
        }
    }

    fn build(&self, obj: Value, state: Value) -> Result<Value, String> {
        let Value::Tuple(st) = state else {
            return Err("damaged pickle: BUILD state is not a tuple".into());
        };
        match &obj {
            Value::Dtype(d) => {
                // (version, byteorder, subarray, names, fields, elsize, alignment, flags)
                let order = match st.get(1) {
                    Some(Value::Str(s)) if matches!(&**s, "<" | ">" | "|" | "=") => s.as_bytes()[0],
                    _ => return Err("refused: a dtype state without a byte order".into()),
                };
                if !matches!(st.get(2), Some(Value::None)) || !matches!(st.get(3), Some(Value::None)) {
                    return Err(format!("refused: a structured or sub-array dtype; {REFUSED}"));
                }
                let mut d = d
                    .try_borrow_mut()
                    .map_err(|_| "damaged pickle: a dtype built inside itself")?;
                if d.order.is_some() {
                    return Err("damaged pickle: a dtype built twice".into());
                }
                d.order = Some(order);
            }
            Value::Array(a) => {
                if a.try_borrow()
                    .map_err(|_| "damaged pickle: an array built inside itself")?
                    .is_some()
                {
                    return Err("damaged pickle: an array built twice".into());
                }
                let built = self.array_state(&st)?;
                *a.try_borrow_mut()
                    .map_err(|_| "damaged pickle: an array built inside itself")? = Some(built);
            }
            _ => {
                return Err(format!(
                    "refused: BUILD of something that is not a numpy array or dtype; {REFUSED}"
                ))
            }
        }
        Ok(obj)
    }

    /// An array's state: (version, shape, dtype, is_fortran, data).
    fn array_state(&self, st: &[Value]) -> Result<ArrayValue, String> {
        let (shape, dtype, fortran, data) = match st {
            [_, s, d, f, data] => (s, d, f, data),
            [s, d, f, data] => (s, d, f, data),
            _ => return Err("damaged pickle: an array state of the wrong length".into()),
        };
        let Value::Tuple(dims) = shape else {
            return Err("damaged pickle: an array shape is not a tuple".into());
        };
        let shape: Vec<usize> = dims
            .iter()
            .map(|d| Self::int(d).and_then(|i| usize::try_from(i).ok()))
            .collect::<Option<_>>()
            .ok_or("damaged pickle: an array dimension is not a non-negative integer")?;
        let count = shape
            .iter()
            .try_fold(1usize, |a, &d| a.checked_mul(d))
            .ok_or("damaged pickle: the array's shape overflows")?;
        let fortran = matches!(fortran, Value::Bool(true)) || Self::int(fortran) == Some(1);
        let Value::Dtype(d) = dtype else {
            return Err("damaged pickle: an array without a dtype".into());
        };
        let d = d
            .try_borrow()
            .map_err(|_| "damaged pickle: a dtype in use")?
            .clone();
        let Some(order) = d.order else {
            return Err("damaged pickle: an array whose dtype was never built".into());
        };
        if &*d.code == "O8" {
            let Value::List(l) = data else {
                return Err("damaged pickle: an object array whose items are not a list".into());
            };
            if shape.len() != 1 || self.lists[*l].len() != count {
                return Err(format!(
                    "damaged pickle: an object array of shape {shape:?} holds {} items (only 1-D object arrays are read)",
                    self.lists[*l].len()
                ));
            }
            return Ok(ArrayValue::Object { list: *l });
        }
        let dtype = NumericDtype::parse_code(&d.code, order == b'>')
            .ok_or_else(|| format!("refused: dtype {:?}; {REFUSED}", d.code))?;
        let Value::Bytes(data) = data else {
            return Err("refused: numeric array data that is not bytes".into());
        };
        if count.checked_mul(dtype.size) != Some(data.len()) {
            return Err(format!(
                "damaged pickle: an array of shape {shape:?} needs {} bytes, the data has {}",
                count.saturating_mul(dtype.size),
                data.len()
            ));
        }
        Ok(ArrayValue::Numeric {
            shape,
            dtype,
            fortran,
            data: data.clone(),
        })
    }

    fn numeric(&self, v: &Value) -> Result<NumericArray, String> {
        let Value::Array(a) = v else {
            return Err(format!(
                "refused: an object array item that is not a numpy array; {REFUSED}"
            ));
        };
        let a = a.try_borrow().map_err(|_| "damaged pickle: an array in use")?;
        match a.as_ref() {
            Some(ArrayValue::Numeric {
                shape,
                dtype,
                fortran,
                data,
            }) => Ok(NumericArray {
                shape: shape.clone(),
                dtype: *dtype,
                fortran: *fortran,
                data: self.b[data.clone()].to_vec(),
            }),
            Some(ArrayValue::Object { .. }) => Err(format!(
                "refused: an object array inside an object array; {REFUSED}"
            )),
            None => Err("damaged pickle: an array that was never built".into()),
        }
    }

    fn finish(mut self) -> Result<PickledArray, String> {
        let top = self.pop()?;
        let Value::Array(a) = &top else {
            return Err(format!(
                "refused: the pickle's result is not a numpy array; {REFUSED}"
            ));
        };
        let list = match a
            .try_borrow()
            .map_err(|_| "damaged pickle: an array in use")?
            .as_ref()
        {
            Some(ArrayValue::Object { list }) => Some(*list),
            Some(ArrayValue::Numeric { .. }) => None,
            None => return Err("damaged pickle: the result array was never built".into()),
        };
        match list {
            None => Ok(PickledArray::Numeric(self.numeric(&top)?)),
            Some(l) => Ok(PickledArray::Objects(
                self.lists[l]
                    .iter()
                    .map(|v| self.numeric(v))
                    .collect::<Result<_, _>>()?,
            )),
        }
    }
}

/// The pickle of a 1-D object array of float32 C-order arrays, as numpy's
/// `ndarray.__reduce__` lays it out (protocol 3, which every Python 3 reads;
/// globals by the text GLOBAL opcode and no memo, which any unpickler takes).
///
/// The module is `numpy.core.multiarray`, the name numpy 1.x has and numpy 2
/// still resolves; numpy 2 itself writes `numpy._core.multiarray`, which
/// numpy < 1.26 cannot load, and monodepth2's environments are mostly numpy 1.
pub fn write_object_array_f32<W: std::io::Write>(
    out: &mut W,
    shapes: &[[usize; 2]],
    mut values: impl FnMut(usize) -> Vec<f32>,
) -> std::io::Result<()> {
    fn int(out: &mut Vec<u8>, v: usize) {
        if v < 256 {
            out.extend_from_slice(&[b'K', v as u8]);
        } else if v < 65536 {
            out.push(b'M');
            out.extend_from_slice(&(v as u16).to_le_bytes());
        } else {
            out.push(b'J');
            out.extend_from_slice(&(v as i32).to_le_bytes());
        }
    }
    fn empty_array(out: &mut Vec<u8>) {
        out.extend_from_slice(b"cnumpy.core.multiarray\n_reconstruct\ncnumpy\nndarray\n");
        out.extend_from_slice(&[b'K', 0, 0x85, b'C', 1, b'b', 0x87, b'R']);
    }
    fn dtype(out: &mut Vec<u8>, code: &str, order: &str, flags: usize) {
        out.extend_from_slice(b"cnumpy\ndtype\n");
        out.push(0x8c);
        out.push(code.len() as u8);
        out.extend_from_slice(code.as_bytes());
        out.extend_from_slice(&[0x89, 0x88, 0x87, b'R', b'(', b'K', 3, 0x8c, 1]);
        out.extend_from_slice(order.as_bytes());
        out.extend_from_slice(b"NNN");
        out.push(b'J');
        out.extend_from_slice(&(-1i32).to_le_bytes());
        out.push(b'J');
        out.extend_from_slice(&(-1i32).to_le_bytes());
        int(out, flags);
        out.extend_from_slice(b"tb");
    }
    let mut head = vec![0x80, 3];
    empty_array(&mut head);
    head.extend_from_slice(b"(K\x01");
    int(&mut head, shapes.len());
    head.push(0x85);
    dtype(&mut head, "O8", "|", 63);
    head.push(0x89);
    head.push(b']');
    out.write_all(&head)?;
    for (k, shape) in shapes.iter().enumerate() {
        let v = values(k);
        if v.len() != shape[0] * shape[1] || v.len() * 4 > u32::MAX as usize {
            return Err(std::io::Error::other(format!(
                "array {k}: {} values for shape {shape:?} (or over 4 GiB)",
                v.len()
            )));
        }
        let mut item = Vec::with_capacity(128);
        empty_array(&mut item);
        item.extend_from_slice(b"(K\x01(");
        for &d in shape.iter() {
            int(&mut item, d);
        }
        item.push(b't');
        dtype(&mut item, "f4", "<", 0);
        item.push(0x89);
        item.push(b'B');
        item.extend_from_slice(&((v.len() * 4) as u32).to_le_bytes());
        out.write_all(&item)?;
        let mut bytes = Vec::with_capacity(v.len() * 4);
        for x in &v {
            bytes.extend_from_slice(&x.to_le_bytes());
        }
        out.write_all(&bytes)?;
        out.write_all(b"tba")?;
    }
    out.write_all(b"tb.")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn what_we_write_reads_back() {
        let a = [1.0f32, 2.0, 3.0, 4.0, 5.0, 6.0];
        let b = [7.5f32; 4];
        let mut p = Vec::new();
        write_object_array_f32(&mut p, &[[2, 3], [1, 4]], |k| {
            if k == 0 {
                a.to_vec()
            } else {
                b.to_vec()
            }
        })
        .unwrap();
        let PickledArray::Objects(items) = read_numpy_pickle(&p).unwrap() else {
            panic!("not an object array")
        };
        assert_eq!(items.len(), 2);
        assert_eq!(items[0].shape, [2, 3]);
        assert_eq!(items[0].to_f32_c_order(), a);
        assert_eq!(items[1].to_f32_c_order(), b);
    }

    #[test]
    fn other_globals_are_refused() {
        let evil = b"\x80\x03cos\nsystem\nX\x02\x00\x00\x00ls\x85R.";
        let e = read_numpy_pickle(evil).unwrap_err();
        assert!(e.contains("os.system") && e.contains("refused"), "{e}");
        let evil = b"\x80\x04\x8c\x08builtins\x94\x8c\x04eval\x94\x93.";
        assert!(read_numpy_pickle(evil).unwrap_err().contains("builtins.eval"));
        // An accepted global called in another way.
        let odd = b"\x80\x03cnumpy\ndtype\nX\x01\x00\x00\x00O\x85R.";
        assert!(read_numpy_pickle(odd).unwrap_err().contains("refused"));
        assert!(
            read_numpy_pickle(b"\x80\x03cnumpy\ndtype\nX\x02\x00\x00\x00U8\x89\x88\x87R.")
                .unwrap_err()
                .contains("not numeric")
        );
    }

    #[test]
    fn fortran_order_is_transposed() {
        let a = NumericArray {
            shape: vec![2, 3],
            dtype: NumericDtype::parse_descr("<f4").unwrap(),
            fortran: true,
            data: [1.0f32, 4.0, 2.0, 5.0, 3.0, 6.0]
                .iter()
                .flat_map(|v| v.to_le_bytes())
                .collect(),
        };
        assert_eq!(a.to_f32_c_order(), [1.0, 2.0, 3.0, 4.0, 5.0, 6.0]);
    }
}
