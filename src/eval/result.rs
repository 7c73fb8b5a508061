//! What scoring produces and every report reads: one image's score, one
//! protocol's scores over a dataset, and the items left out. These types sit
//! below both [`super::score`](mod@super::score) (which fills them) and [`super::report`] (which
//! prints them), so neither imports the other.
use crate::eval::metrics::Metrics;
use crate::eval::protocol::EvalConfig;
use serde::Serialize;
use std::path::PathBuf;

#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ImageScore {
    pub valid_pixels: usize,
    pub metrics: Metrics,
    /// The prediction's size when the protocol resized it (worth a note: it is
    /// rarely what the user meant).
    #[serde(skip)]
    pub resized_from: Option<(usize, usize)>,
    /// The crop was applied to a size it was not made for (numpy-clamped).
    #[serde(skip)]
    pub crop_off_size: bool,
    /// The ground truth's (height, width) as scored (after the protocol's window).
    #[serde(skip)]
    pub gt_size: (usize, usize),
    /// Why a metric is NaN where the protocol's reference gives NaN (the KITTI
    /// devkit), for stderr.
    #[serde(skip)]
    pub nan_reason: Option<String>,
    /// The mean of the valid ground truth, metres (the report's scene depth);
    /// computed where [`crate::eval::protocol::EvalConfig::scene_depth`] asks
    /// for it or bands are scored (the float32 one-pass path leaves it out).
    #[serde(skip)]
    pub mean_gt_depth: Option<f64>,
    /// Per `--depth-bands` band, in order: its valid pixels and metrics, or
    /// `None` where the image has no valid pixel in the band.
    #[serde(skip)]
    pub bands: Vec<Option<BandScore>>,
    /// The per-image scale of the protocol's scaling step (median scaling:
    /// median(gt) / median(pred), monodepth2's `ratio`); `None` without one.
    #[serde(skip)]
    pub scale: Option<f64>,
}

/// One image's metrics on the valid pixels whose ground truth lies in one
/// depth band, after the whole image's scaling.
#[derive(Clone, Debug, PartialEq)]
pub struct BandScore {
    pub valid_pixels: usize,
    pub metrics: Metrics,
}

/// One band's dataset figures: the mean over the images with pixels in it.
#[derive(Clone, Debug, PartialEq)]
pub struct BandMean {
    pub range: (f64, f64),
    pub images: usize,
    pub valid_pixels: usize,
    /// `None` where no image has a pixel in the band.
    pub metrics: Option<Metrics>,
}

/// Why one image could not be scored (the image is reported, not averaged).
pub type ScoreError = String;

/// An item left out of the mean, with the reason.
#[derive(Clone, Debug, Serialize)]
pub struct Failure {
    pub id: String,
    /// The prediction set (`eval --pred A --pred B`), when there are several.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub set: Option<String>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub protocol: Option<String>,
    pub gt: Option<PathBuf>,
    pub pred: Option<PathBuf>,
    pub reason: String,
}

/// One protocol's scores over the dataset.
#[derive(Clone, Debug)]
pub struct ProtocolResult {
    /// The prediction set's name, when `eval` scores several.
    pub set: Option<String>,
    pub config: EvalConfig,
    /// (image id, score), sorted by id.
    pub images: Vec<(String, ImageScore)>,
    /// Percentile bootstrap intervals of the means, when asked for.
    pub ci: Option<Bootstrap>,
}

/// `--bootstrap N --ci C --seed S` and the interval it gave for each metric.
#[derive(Clone, Debug, PartialEq)]
pub struct Bootstrap {
    pub replicates: usize,
    pub ci: f64,
    pub seed: u64,
    pub bounds: [(f64, f64); 9],
    /// Per band (as `ProtocolResult::band_means`), each metric's interval over
    /// the images with pixels in the band; NaN bounds where none has.
    pub band_bounds: Vec<[(f64, f64); 9]>,
}

impl ProtocolResult {
    pub fn new(config: EvalConfig) -> Self {
        ProtocolResult {
            set: None,
            config,
            images: Vec::new(),
            ci: None,
        }
    }

    /// Adds the percentile bootstrap interval of every metric's mean.
    pub fn bootstrap(&mut self, replicates: usize, ci: f64, seed: u64) {
        if self.images.is_empty() {
            return;
        }
        let rows: Vec<[f64; 9]> = self.images.iter().map(|(_, s)| s.metrics.values()).collect();
        let band_bounds = (0..self.config.bands.len())
            .map(|b| {
                let rows: Vec<[f64; 9]> = self
                    .images
                    .iter()
                    .filter_map(|(_, s)| s.bands.get(b)?.as_ref().map(|x| x.metrics.values()))
                    .collect();
                if rows.is_empty() {
                    [(f64::NAN, f64::NAN); 9]
                } else {
                    crate::eval::stats::bootstrap_mean_ci(&rows, replicates, ci, seed)
                }
            })
            .collect();
        self.ci = Some(Bootstrap {
            replicates,
            ci,
            seed,
            bounds: crate::eval::stats::bootstrap_mean_ci(&rows, replicates, ci, seed),
            band_bounds,
        });
    }

    /// Each `--depth-bands` band's figures, aggregated as the protocol
    /// aggregates the whole images, over the images with pixels in the band.
    pub fn band_means(&self) -> Vec<BandMean> {
        let set = self.config.protocol.metric_set;
        self.config
            .bands
            .iter()
            .enumerate()
            .map(|(b, &range)| {
                let scored: Vec<&BandScore> = self
                    .images
                    .iter()
                    .filter_map(|(_, s)| s.bands.get(b)?.as_ref())
                    .collect();
                BandMean {
                    range,
                    images: scored.len(),
                    valid_pixels: scored.iter().map(|x| x.valid_pixels).sum(),
                    metrics: set.mean(scored.iter().map(|x| &x.metrics)),
                }
            })
            .collect()
    }

    pub fn mean(&self) -> Option<Metrics> {
        let set = self.config.protocol.metric_set;
        set.mean(self.images.iter().map(|(_, s)| &s.metrics))
    }
    pub fn valid_pixels(&self) -> usize {
        self.images.iter().map(|(_, s)| s.valid_pixels).sum()
    }
}
