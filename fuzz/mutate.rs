//! The deterministic mutation driver behind the fuzz targets (`harness.rs`):
//! iteration `i` of a target is a pure function of (seeds, i), a deterministic
//! schedule over every seed first (truncations, bit flips over the header,
//! interesting bytes, oversize integer fields, hostile numbers in text), then
//! stacked random mutations and splices from a generator seeded by `i`.
#![allow(dead_code)]

/// Separates the files of a multi-file input (adapter layouts): the bytes
/// before the first separator are file 0, and so on.
pub const SEP: &[u8] = b"\n\x00--p3d-fuzz-file--\x00\n";

/// splitmix64: small, fast, and the same on every machine.
pub struct Rng(u64);

impl Rng {
    pub fn new(seed: u64) -> Self {
        Rng(seed)
    }
    pub fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    pub fn below(&mut self, n: usize) -> usize {
        if n == 0 {
            0
        } else {
            (self.next() % n as u64) as usize
        }
    }
}

pub fn fnv64(bytes: &[u8]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for &b in bytes {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0100_0000_01b3);
    }
    h
}

const INTERESTING8: [u8; 10] = [0, 1, 0x7f, 0x80, 0xff, b'0', b'9', b'-', b'\n', b' '];
/// Oversize and boundary integers written over 4- and 8-byte fields.
const INTERESTING32: [u32; 6] = [0xFFFF_FFFF, 0x7FFF_FFFF, 0x8000_0000, 0x4000_0000, 0x0001_0000, 0];
const INTERESTING64: [u64; 4] = [u64::MAX, 1 << 62, 1 << 40, 0x7FFF_FFFF_FFFF_FFFF];
/// What a hostile text file puts where a number belongs.
const HOSTILE_NUMBERS: [&str; 12] = [
    "0",
    "-1",
    "4294967296",
    "99999999999999999999",
    "18446744073709551616",
    "1e308",
    "-1e308",
    "nan",
    "inf",
    "-0",
    "1e-320",
    "100000000000",
];

/// Header bytes covered by the deterministic flips and field overwrites.
const HEAD: usize = 256;
/// Truncation lengths tried per seed (every length when the seed is shorter).
const TRUNCATIONS: usize = 16384;

/// Byte ranges of decimal-number tokens in a (text) seed.
fn number_tokens(s: &[u8]) -> Vec<(usize, usize)> {
    let mut out = Vec::new();
    let mut i = 0;
    while i < s.len() {
        if s[i].is_ascii_digit() {
            let start = if i > 0 && s[i - 1] == b'-' { i - 1 } else { i };
            while i < s.len() && (s[i].is_ascii_digit() || s[i] == b'.' || s[i] == b'e') {
                i += 1;
            }
            out.push((start, i));
        } else {
            i += 1;
        }
    }
    out.truncate(256);
    out
}

fn det_count(seed: &[u8]) -> u64 {
    let l = seed.len();
    let h = l.min(HEAD);
    let trunc = l.min(TRUNCATIONS) + 1;
    let flips = h * 8;
    let bytes = h * INTERESTING8.len();
    let f32s = h.saturating_sub(3) * INTERESTING32.len() * 2;
    let f64s = h.saturating_sub(7) * INTERESTING64.len() * 2;
    let nums = number_tokens(seed).len() * HOSTILE_NUMBERS.len();
    (trunc + flips + bytes + f32s + f64s + nums) as u64
}

/// The deterministic schedule's `j`-th input for one seed.
fn det_input(seed: &[u8], mut j: usize) -> Vec<u8> {
    let l = seed.len();
    let h = l.min(HEAD);
    let trunc = l.min(TRUNCATIONS) + 1;
    if j < trunc {
        let len = if l <= TRUNCATIONS { j } else { j * l / TRUNCATIONS };
        return seed[..len].to_vec();
    }
    j -= trunc;
    let mut s = seed.to_vec();
    if j < h * 8 {
        s[j / 8] ^= 1 << (j % 8);
        return s;
    }
    j -= h * 8;
    if j < h * INTERESTING8.len() {
        s[j / INTERESTING8.len()] = INTERESTING8[j % INTERESTING8.len()];
        return s;
    }
    j -= h * INTERESTING8.len();
    let n32 = h.saturating_sub(3) * INTERESTING32.len() * 2;
    if j < n32 {
        let (pos, k) = (j / (INTERESTING32.len() * 2), j % (INTERESTING32.len() * 2));
        let v = INTERESTING32[k / 2];
        let b = if k % 2 == 0 {
            v.to_le_bytes()
        } else {
            v.to_be_bytes()
        };
        s[pos..pos + 4].copy_from_slice(&b);
        return s;
    }
    j -= n32;
    let n64 = h.saturating_sub(7) * INTERESTING64.len() * 2;
    if j < n64 {
        let (pos, k) = (j / (INTERESTING64.len() * 2), j % (INTERESTING64.len() * 2));
        let v = INTERESTING64[k / 2];
        let b = if k % 2 == 0 {
            v.to_le_bytes()
        } else {
            v.to_be_bytes()
        };
        s[pos..pos + 8].copy_from_slice(&b);
        return s;
    }
    j -= n64;
    let tokens = number_tokens(seed);
    let (t, k) = (j / HOSTILE_NUMBERS.len(), j % HOSTILE_NUMBERS.len());
    let (a, b) = tokens[t];
    let mut out = seed[..a].to_vec();
    out.extend_from_slice(HOSTILE_NUMBERS[k].as_bytes());
    out.extend_from_slice(&seed[b..]);
    out
}

/// Iteration `i` of a target with these seeds.
pub fn input(seeds: &[Vec<u8>], i: u64) -> Vec<u8> {
    let mut left = i;
    for seed in seeds {
        let n = det_count(seed);
        if left < n {
            return det_input(seed, left as usize);
        }
        left -= n;
    }
    havoc(seeds, i)
}

/// Iterations in the deterministic schedule.
pub fn det_total(seeds: &[Vec<u8>]) -> u64 {
    seeds.iter().map(|s| det_count(s)).sum()
}

fn havoc(seeds: &[Vec<u8>], i: u64) -> Vec<u8> {
    let mut r = Rng::new(i ^ 0x5EED_F0F0_1234_5678);
    let mut s = seeds[r.below(seeds.len())].clone();
    let cap = seeds.iter().map(Vec::len).max().unwrap_or(0) * 2 + 4096;
    let rounds = 1 << (1 + r.below(4));
    for _ in 0..rounds {
        let l = s.len();
        match r.below(12) {
            0 if l > 0 => {
                let p = r.below(l);
                s[p] ^= 1 << r.below(8);
            }
            1 if l > 0 => {
                let p = r.below(l);
                s[p] = r.next() as u8;
            }
            2 if l > 0 => {
                let p = r.below(l);
                s[p] = INTERESTING8[r.below(INTERESTING8.len())];
            }
            3 if l >= 8 => {
                let p = r.below(l - 7);
                if r.below(2) == 0 {
                    let v = INTERESTING32[r.below(INTERESTING32.len())];
                    let b = if r.below(2) == 0 {
                        v.to_le_bytes()
                    } else {
                        v.to_be_bytes()
                    };
                    s[p..p + 4].copy_from_slice(&b);
                } else {
                    let v = INTERESTING64[r.below(INTERESTING64.len())];
                    let b = if r.below(2) == 0 {
                        v.to_le_bytes()
                    } else {
                        v.to_be_bytes()
                    };
                    s[p..p + 8].copy_from_slice(&b);
                }
            }
            4 if l > 1 => {
                let p = r.below(l);
                let n = 1 + r.below((l - p).min(64));
                s.drain(p..p + n);
            }
            5 if l > 1 => {
                let p = r.below(l);
                let n = 1 + r.below((l - p).min(64));
                let block = s[p..p + n].to_vec();
                let at = r.below(l + 1);
                s.splice(at..at, block);
            }
            6 => {
                let at = r.below(l + 1);
                let n = 1 + r.below(16);
                let block: Vec<u8> = (0..n).map(|_| r.next() as u8).collect();
                s.splice(at..at, block);
            }
            7 => {
                let other = &seeds[r.below(seeds.len())];
                let (a, b) = (r.below(l + 1), r.below(other.len() + 1));
                s.truncate(a);
                s.extend_from_slice(&other[b..]);
            }
            8 if l > 0 => s.truncate(r.below(l)),
            9 => {
                let tokens = number_tokens(&s);
                if !tokens.is_empty() {
                    let (a, b) = tokens[r.below(tokens.len())];
                    let v = HOSTILE_NUMBERS[r.below(HOSTILE_NUMBERS.len())].as_bytes();
                    s.splice(a..b, v.iter().copied());
                }
            }
            10 if l > 0 => {
                let p = r.below(l);
                s[p] = s[p].wrapping_add((r.below(33) as u8).wrapping_sub(16));
            }
            11 => {
                let other = &seeds[r.below(seeds.len())];
                if !other.is_empty() && l > 0 {
                    let b = r.below(other.len());
                    let n = 1 + r.below((other.len() - b).min(128));
                    let a = r.below(l);
                    let end = (a + n).min(l);
                    s.splice(a..end, other[b..b + n].iter().copied());
                }
            }
            _ => {}
        }
        s.truncate(cap);
    }
    s
}

/// Splits a multi-file input at [`SEP`] into `n` files (missing ones empty).
pub fn split_files(input: &[u8], n: usize) -> Vec<&[u8]> {
    let mut out = Vec::with_capacity(n);
    let mut rest = input;
    while out.len() + 1 < n {
        match rest.windows(SEP.len()).position(|w| w == SEP) {
            Some(p) => {
                out.push(&rest[..p]);
                rest = &rest[p + SEP.len()..];
            }
            None => break,
        }
    }
    out.push(rest);
    while out.len() < n {
        out.push(&[]);
    }
    out
}

pub fn join_files(files: &[&[u8]]) -> Vec<u8> {
    let mut out = Vec::new();
    for (k, f) in files.iter().enumerate() {
        if k > 0 {
            out.extend_from_slice(SEP);
        }
        out.extend_from_slice(f);
    }
    out
}
