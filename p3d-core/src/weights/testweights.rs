//! The deterministic test weights `p3d-testweights-v1`: every parameter but the BatchNorm
//! tensors generated from its key (FNV-1a seed, SplitMix64 stream), so that the golden files
//! need to carry only the BatchNorm statistics.

use std::collections::HashMap;
use std::path::Path;

use candle_core::{Device, Tensor};

use super::check::canonical_key;
use super::file::read_state_dict;
use super::schema::schema;
use super::stored::StateDict;
use crate::config::P3DepthConfig;
use crate::error::{P3dError, Result, ShapeMismatch};
use crate::hash::fnv1a64;

/// Name of the deterministic test-weight spec.
pub const TESTWEIGHTS_SPEC: &str = "p3d-testweights-v1";

/// The spec's value stream for `key` (with its `net.` prefix): element i (0-based) is
/// `2u - 1` from SplitMix64 at counter i+1.
pub fn testweights_stream(key: &str, numel: usize) -> Vec<f64> {
    let seed = fnv1a64(key.as_bytes());
    (1..=numel as u64)
        .map(|i| {
            let mut z = seed.wrapping_add(i.wrapping_mul(0x9E3779B97F4A7C15));
            z = (z ^ (z >> 30)).wrapping_mul(0xBF58476D1CE4E5B9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94D049BB133111EB);
            z ^= z >> 31;
            let u = (z >> 11) as f64 * (1.0f64 / (1u64 << 53) as f64);
            2.0 * u - 1.0
        })
        .collect()
}

/// Generates one tensor of the spec: 4-D `x*sqrt(3/fan_in)`, 1-D `0.05*x`.
pub fn testweights_tensor(key: &str, shape: &[usize]) -> Result<Tensor> {
    let numel: usize = shape.iter().product();
    let xs = testweights_stream(key, numel);
    let vals: Vec<f32> = match shape.len() {
        4 => {
            let fan_in = (shape[1] * shape[2] * shape[3]) as f64;
            let a = (3.0 / fan_in).sqrt();
            xs.iter().map(|x| (x * a) as f32).collect()
        }
        1 => xs.iter().map(|x| (0.05 * x) as f32).collect(),
        r => {
            return Err(P3dError::Config(format!(
                "{TESTWEIGHTS_SPEC}: no rule for a {r}-D tensor ({key})"
            )))
        }
    };
    Ok(Tensor::from_vec(vals, shape, &Device::Cpu)?)
}

/// The deterministic test weights `p3d-testweights-v1` for `cfg` (canonical keys).
///
/// Tensors present in `explicit` (canonical or `net.`-prefixed keys; the golden file's
/// BatchNorm tensors and `decoder.outconv_depth.adapt_conv.3.bias`) are taken from it;
/// every other parameter is generated from its official key (with the `net.` prefix). The
/// BatchNorm tensors cannot be generated and must be in `explicit`.
pub fn testweights_v1(cfg: &P3DepthConfig, explicit: &StateDict) -> Result<StateDict> {
    let explicit: HashMap<&str, &Tensor> = explicit.iter().map(|(k, v)| (canonical_key(k), v)).collect();
    let mut out = StateDict::new();
    let mut missing = Vec::new();
    let mut shapes = Vec::new();
    for p in schema(cfg) {
        if let Some(t) = explicit.get(p.key.as_str()) {
            if t.dims() != p.shape.as_slice() {
                shapes.push(ShapeMismatch {
                    key: p.key.clone(),
                    expected: p.shape.clone(),
                    found: t.dims().to_vec(),
                });
                continue;
            }
            out.insert(p.key.clone(), (*t).clone());
        } else if p.kind.is_batchnorm() {
            missing.push(p.key.clone());
        } else {
            let t = testweights_tensor(&format!("net.{}", p.key), &p.shape)?;
            out.insert(p.key, t);
        }
    }
    if !missing.is_empty() || !shapes.is_empty() {
        return Err(P3dError::StateDictMismatch {
            missing,
            unexpected: vec![],
            shapes,
        });
    }
    Ok(out)
}

/// Reads the `weights.*` tensors of a golden file (such as `p3depth_forward.safetensors`)
/// and completes them with [`testweights_v1`].
pub fn testweights_from_file(path: impl AsRef<Path>, cfg: &P3DepthConfig) -> Result<StateDict> {
    let sd = read_state_dict(path)?;
    let explicit: StateDict = sd
        .into_iter()
        .filter_map(|(k, v)| k.strip_prefix("weights.").map(|k| (k.to_string(), v)))
        .collect();
    testweights_v1(cfg, &explicit)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn splitmix_in_range() {
        let xs = testweights_stream("net.encoder.conv1.weight", 1000);
        assert!(xs.iter().all(|x| (-1.0..1.0).contains(x)));
        let mean: f64 = xs.iter().sum::<f64>() / 1000.0;
        assert!(mean.abs() < 0.1);
    }
}
