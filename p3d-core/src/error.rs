//! Errors of the model crate.

use std::path::PathBuf;

/// A tensor whose shape differs from what the architecture expects.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ShapeMismatch {
    pub key: String,
    pub expected: Vec<usize>,
    pub found: Vec<usize>,
}

#[derive(Debug, thiserror::Error)]
pub enum P3dError {
    #[error(transparent)]
    Candle(#[from] candle_core::Error),

    #[error("invalid configuration: {0}")]
    Config(String),

    /// A weights file that could not be read (truncated, not a checkpoint, unknown format).
    #[error("cannot read weights from {path}: {reason}")]
    WeightsFile { path: PathBuf, reason: String },

    /// The state dict does not fit the configured architecture.
    #[error("{}", describe_mismatch(.missing, .unexpected, .shapes))]
    StateDictMismatch {
        missing: Vec<String>,
        unexpected: Vec<String>,
        shapes: Vec<ShapeMismatch>,
    },

    #[error("image {h}x{w} is too small for the network: height and width must be at least {min}")]
    ImageTooSmall { h: usize, w: usize, min: usize },

    #[error("invalid input: {0}")]
    Input(String),

    #[error("{context}: {source}")]
    Io {
        context: String,
        #[source]
        source: std::io::Error,
    },
}

pub type Result<T> = std::result::Result<T, P3dError>;

fn list(keys: &[String], limit: usize) -> String {
    let mut s = keys
        .iter()
        .take(limit)
        .map(|k| k.as_str())
        .collect::<Vec<_>>()
        .join(", ");
    if keys.len() > limit {
        s.push_str(&format!(", ... ({} more)", keys.len() - limit));
    }
    s
}

fn describe_mismatch(missing: &[String], unexpected: &[String], shapes: &[ShapeMismatch]) -> String {
    let mut parts = vec!["state dict does not match the model".to_string()];
    if !shapes.is_empty() {
        let s: Vec<String> = shapes
            .iter()
            .take(20)
            .map(|m| {
                format!(
                    "{}: checkpoint has {:?}, model expects {:?}",
                    m.key, m.found, m.expected
                )
            })
            .collect();
        let more = if shapes.len() > 20 {
            format!(" ... ({} more)", shapes.len() - 20)
        } else {
            String::new()
        };
        parts.push(format!("size mismatch for {}{more}", s.join("; ")));
    }
    if !missing.is_empty() {
        parts.push(format!("{} missing key(s): {}", missing.len(), list(missing, 20)));
    }
    if !unexpected.is_empty() {
        parts.push(format!(
            "{} unexpected key(s): {}",
            unexpected.len(),
            list(unexpected, 20)
        ));
    }
    parts.join("; ")
}
