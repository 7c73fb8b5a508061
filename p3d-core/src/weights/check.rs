//! Key normalisation (the `module.` and `net.` prefixes, the ignored entries) and the
//! strict check of a state dict against the schema, PyTorch `strict=True` style; the
//! backbone and MULTISCALE_ADJUSTMENT guessed from the keys.

use std::collections::{BTreeSet, HashMap};

use super::schema::schema;
use super::stored::StateDict;
use crate::config::{Backbone, P3DepthConfig};
use crate::error::{P3dError, Result, ShapeMismatch};

/// Strips the `module.` (DataParallel) and `net.` (Lightning module) prefixes.
pub fn canonical_key(key: &str) -> &str {
    let k = key.strip_prefix("module.").unwrap_or(key);
    k.strip_prefix("net.").unwrap_or(k)
}

/// True for state-dict entries the port ignores: `net.coords` (a cached coordinate
/// buffer) and BatchNorm `num_batches_tracked` counters.
pub fn is_ignored_key(canonical: &str) -> bool {
    canonical == "coords" || canonical.ends_with("num_batches_tracked")
}

/// Canonicalises the keys (see [`canonical_key`]) and drops the ignored entries.
pub fn canonicalize(sd: StateDict) -> StateDict {
    sd.into_iter()
        .filter_map(|(k, v)| {
            let c = canonical_key(&k).to_string();
            (!is_ignored_key(&c)).then_some((c, v))
        })
        .collect()
}

/// Compares a canonical state dict with the architecture, PyTorch `strict=True` style.
pub fn check_state_dict(sd: &StateDict, cfg: &P3DepthConfig) -> Result<()> {
    check_shapes(&sd.iter().map(|(k, t)| (k.as_str(), t.dims())).collect(), cfg)
}

/// [`check_state_dict`] on names and shapes.
pub(super) fn check_shapes(shapes: &HashMap<&str, &[usize]>, cfg: &P3DepthConfig) -> Result<()> {
    let spec = schema(cfg);
    let mut missing = Vec::new();
    let mut mismatched = Vec::new();
    for p in &spec {
        match shapes.get(p.key.as_str()) {
            None => missing.push(p.key.clone()),
            Some(dims) if *dims != p.shape.as_slice() => mismatched.push(ShapeMismatch {
                key: p.key.clone(),
                expected: p.shape.clone(),
                found: dims.to_vec(),
            }),
            Some(_) => {}
        }
    }
    let known: BTreeSet<&str> = spec.iter().map(|p| p.key.as_str()).collect();
    let mut unexpected: Vec<String> = shapes
        .keys()
        .filter(|k| !known.contains(*k))
        .map(|k| k.to_string())
        .collect();
    unexpected.sort();
    if missing.is_empty() && unexpected.is_empty() && mismatched.is_empty() {
        Ok(())
    } else {
        Err(P3dError::StateDictMismatch {
            missing,
            unexpected,
            shapes: mismatched,
        })
    }
}

/// Guesses the structural part of the configuration from a canonical state dict: the
/// backbone (from the number of layer2/layer3 blocks) and whether the lpg modules exist.
/// The numeric settings (MAX_DEPTH, ...) are not stored in weights and stay as in `base`.
pub fn infer_architecture(sd: &StateDict, base: &P3DepthConfig) -> P3DepthConfig {
    infer_from_keys(|k| sd.contains_key(k), sd.keys().map(String::as_str), base)
}

/// [`infer_architecture`] on the names alone.
pub(super) fn infer_from_keys<'a>(
    has: impl Fn(&str) -> bool,
    mut keys: impl Iterator<Item = &'a str>,
    base: &P3DepthConfig,
) -> P3DepthConfig {
    let count = |layer: &str| {
        (0..)
            .take_while(|i| has(&format!("encoder.{layer}.{i}.conv1.weight")))
            .count()
    };
    let backbone = match (count("layer2"), count("layer3")) {
        (4, 6) => Backbone::ResNet50,
        (4, 23) => Backbone::ResNet101,
        (8, 36) => Backbone::ResNet152,
        _ => base.backbone,
    };
    let multiscale = if keys.any(|k| k.starts_with("decoder.")) {
        has("decoder.lpg2.reduce_feat.weight")
    } else {
        base.multiscale_adjustment
    };
    P3DepthConfig {
        backbone,
        multiscale_adjustment: multiscale,
        ..base.clone()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keys_canonical() {
        assert_eq!(canonical_key("net.encoder.bn1.weight"), "encoder.bn1.weight");
        assert_eq!(
            canonical_key("module.net.encoder.bn1.weight"),
            "encoder.bn1.weight"
        );
        assert_eq!(canonical_key("module.encoder.bn1.weight"), "encoder.bn1.weight");
        assert_eq!(canonical_key("encoder.bn1.weight"), "encoder.bn1.weight");
        assert!(is_ignored_key("coords"));
        assert!(is_ignored_key("encoder.bn1.num_batches_tracked"));
    }
}
