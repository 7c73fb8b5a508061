//! What a front end asks to have scored: a dataset, a preset name and the
//! flags that override it. `eval`'s and `compare`'s command lines and the
//! Python package's keywords all fill in one [`ProtocolRequest`], so a preset
//! is bound to a dataset one way, whoever calls.
//!
//! ```
//! use p3d_tools::eval::protocol::{Dataset, Overrides};
//! use p3d_tools::eval::request::ProtocolRequest;
//!
//! let request = ProtocolRequest {
//!     protocol: Some("all".into()),
//!     depth_bands: Some("0,5,10".into()),
//!     ..ProtocolRequest::new(Dataset::Nyu)
//! };
//! let resolved = request.resolve(true)?;
//! assert!(resolved.configs.iter().any(|c| c.protocol.name == "bts"));
//! assert!(resolved.configs.iter().all(|c| c.bands.len() == 2));
//! assert_eq!(request.scales()?.0.png, 1000.0);
//! # Ok::<(), p3d_tools::Error>(())
//! ```
use crate::error::{Error, Result};
use crate::eval::metric_set::MetricSet;
use crate::eval::protocol::{parse_bands, presets_for, protocol, Dataset, EvalConfig, Overrides};
use crate::io::DepthScale;

/// A dataset, a preset and the overrides, as given (nothing resolved yet).
#[derive(Clone, Debug)]
pub struct ProtocolRequest {
    pub dataset: Dataset,
    /// The preset's name, or `all`; None: the dataset's default (p3depth;
    /// ibims for iBims-1).
    pub protocol: Option<String>,
    pub overrides: Overrides,
    /// Depth-band edges in metres as the command line takes them, e.g. "0,5,10".
    pub depth_bands: Option<String>,
    /// Ground-truth values per metre (PNG default: the dataset's; float files: 1).
    pub gt_scale: Option<f32>,
    /// Prediction values per metre (default: the ground truth's).
    pub pred_scale: Option<f32>,
}

/// The configurations a request resolves to, in preset order, and the
/// presets `all` left out for want of a configuration for the dataset.
#[derive(Clone, Debug)]
pub struct Resolved {
    pub configs: Vec<EvalConfig>,
    pub skipped: Vec<&'static str>,
    /// `all` was asked for (the JSON document then lists `skipped`).
    pub all: bool,
}

impl ProtocolRequest {
    /// The dataset's default preset, nothing overridden.
    pub fn new(dataset: Dataset) -> Self {
        ProtocolRequest {
            dataset,
            protocol: None,
            overrides: Overrides::default(),
            depth_bands: None,
            gt_scale: None,
            pred_scale: None,
        }
    }

    /// The preset's name: as given, or the dataset's default.
    pub fn name(&self) -> &str {
        match (&self.protocol, self.dataset) {
            (Some(p), _) => p,
            (None, Dataset::Ibims) => "ibims",
            (None, _) => "p3depth",
        }
    }

    /// Whether this is the iBims-1 protocol; it and its dataset go together.
    pub fn is_ibims(&self) -> Result<bool> {
        match (self.dataset == Dataset::Ibims, self.name() == "ibims") {
            (true, true) => Ok(true),
            (false, false) => Ok(false),
            (true, false) => Err(Error::Invalid(format!(
                "--dataset ibims is scored by the ibims protocol (the official script's metrics); to run \
                 --protocol {} on iBims-1, convert it first (p3d-tools adapt ibims) and evaluate the \
                 result with --dataset generic",
                self.name()
            ))),
            (false, true) => Err(Error::Invalid(
                "--protocol ibims scores the iBims-1 files: give --dataset ibims".into(),
            )),
        }
    }

    /// The preset(s) bound to the dataset with the overrides and the bands;
    /// `all` (where `allow_all`) is every preset with a configuration for the
    /// dataset, and at least one must have one.
    pub fn resolve(&self, allow_all: bool) -> Result<Resolved> {
        let all = allow_all && self.name() == "all";
        let (presets, skipped) = if all {
            let (run, skipped) = presets_for(self.dataset, &self.overrides);
            if run.is_empty() {
                return Err(Error::Invalid(format!(
                    "no preset has a configuration for dataset {}: pass --crop, --min-depth and --max-depth",
                    self.dataset.name()
                )));
            }
            (run, skipped)
        } else {
            (vec![protocol(self.name())?], Vec::new())
        };
        let mut configs = presets
            .into_iter()
            .map(|p| EvalConfig::resolve(p, self.dataset, self.overrides))
            .collect::<Result<Vec<_>>>()?;
        if let Some(text) = &self.depth_bands {
            let bands = parse_bands(text)?;
            if configs
                .iter()
                .any(|c| c.protocol.metric_set == MetricSet::KittiDevkit)
            {
                return Err(Error::Invalid(
                    "--depth-bands scores the papers' metrics per band; the kitti-devkit protocol reports \
                     the evaluation server's whole-image figures"
                        .into(),
                ));
            }
            for c in &mut configs {
                c.bands = bands.clone();
            }
        }
        Ok(Resolved {
            configs,
            skipped,
            all,
        })
    }

    /// The ground-truth and prediction scales. An explicit scale divides
    /// every format (a float file's values too); the dataset's PNG scale
    /// (1000, KITTI 256) only PNGs. A scale must be a positive number: zero
    /// would turn every depth into infinity and a wrong score.
    pub fn scales(&self) -> Result<(DepthScale, DepthScale)> {
        for (flag, v) in [("--gt-scale", self.gt_scale), ("--pred-scale", self.pred_scale)] {
            if let Some(v) = v {
                if !(v > 0.0) || !v.is_finite() {
                    return Err(Error::Invalid(format!(
                        "{flag} must be a positive number of stored values per metre, got {v}"
                    )));
                }
            }
        }
        let png = self.dataset.png_scale();
        let of = |explicit: Option<f32>| match explicit {
            Some(s) => DepthScale { png: s, float: s },
            None => DepthScale::png(png),
        };
        Ok((of(self.gt_scale), of(self.pred_scale.or(self.gt_scale))))
    }
}
