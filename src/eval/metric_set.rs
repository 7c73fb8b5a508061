//! Which nine metrics a protocol reports: the papers' Eigen-style suite or the
//! KITTI benchmark devkit's. Both fill [`Metrics`] by position.
use crate::eval::metrics::{Metrics, METRIC_NAMES};
use serde::Serialize;

/// Which nine metrics a protocol reports: the Eigen-style suite of the papers'
/// code bases, or the KITTI benchmark devkit's own ([`crate::eval::kitti_devkit`]).
/// Both fill [`Metrics`] by position ([`Metrics::values`]); the names say what
/// each position holds.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum MetricSet {
    Eigen,
    KittiDevkit,
}

impl MetricSet {
    /// The metric names in position order (CSV columns, table columns, JSON keys).
    pub fn names(self) -> [&'static str; 9] {
        match self {
            MetricSet::Eigen => METRIC_NAMES,
            MetricSet::KittiDevkit => crate::eval::kitti_devkit::NAMES,
        }
    }

    /// The position of the metric that ranks images ("the worst images"):
    /// abs_rel, or the server's SILog.
    pub fn primary(self) -> usize {
        match self {
            MetricSet::Eigen => 0,
            MetricSet::KittiDevkit => 6,
        }
    }

    /// The dataset figure from the per-image values: their mean in f64, or the
    /// devkit's float32 `statMean`.
    pub fn mean<'a>(self, items: impl IntoIterator<Item = &'a Metrics>) -> Option<Metrics> {
        match self {
            MetricSet::Eigen => Metrics::mean(items),
            MetricSet::KittiDevkit => {
                let rows: Vec<[f32; 9]> = items.into_iter().map(|m| m.values().map(|v| v as f32)).collect();
                crate::eval::kitti_devkit::mean(&rows).map(|m| Metrics::from_values(m.map(f64::from)))
            }
        }
    }

    /// `{"name": value, ...}` in position order, NaN as null.
    pub fn json(self, m: &Metrics) -> serde_json::Value {
        let map: serde_json::Map<String, serde_json::Value> = self
            .names()
            .iter()
            .zip(m.values())
            .map(|(n, v)| {
                let v = if v.is_finite() {
                    serde_json::json!(v)
                } else {
                    serde_json::Value::Null
                };
                (n.to_string(), v)
            })
            .collect();
        serde_json::Value::Object(map)
    }
}
