//! Model configuration, mirroring the official yaml (`configs/models/*.yaml` and the
//! dataset yaml's `DATA.MAX_DEPTH`).

use crate::error::{P3dError, Result};

/// Smallest input height/width the network accepts (the encoder's stride).
pub const MIN_INPUT_SIZE: usize = 32;

/// ResNet encoder depth (`MODEL.BACKBONE: resnet50 | resnet101 | resnet152`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Backbone {
    ResNet50,
    ResNet101,
    ResNet152,
}

impl Backbone {
    /// Bottleneck blocks per stage (torchvision's table).
    pub fn blocks(self) -> [usize; 4] {
        match self {
            Backbone::ResNet50 => [3, 4, 6, 3],
            Backbone::ResNet101 => [3, 4, 23, 3],
            Backbone::ResNet152 => [3, 8, 36, 3],
        }
    }

    /// Parses `50`, `101`, `152`, `resnet101`, ...
    pub fn parse(s: &str) -> Result<Self> {
        let d = s.trim().trim_start_matches("resnet");
        match d {
            "50" => Ok(Backbone::ResNet50),
            "101" => Ok(Backbone::ResNet101),
            "152" => Ok(Backbone::ResNet152),
            _ => Err(P3dError::Config(format!(
                "unsupported backbone {s:?} (expected resnet50, resnet101 or resnet152)"
            ))),
        }
    }

    pub fn depth(self) -> usize {
        match self {
            Backbone::ResNet50 => 50,
            Backbone::ResNet101 => 101,
            Backbone::ResNet152 => 152,
        }
    }
}

impl std::fmt::Display for Backbone {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "resnet{}", self.depth())
    }
}

/// `MODEL.USE_CONFIDENCE` as the official code defines it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Confidence {
    /// 0: `depth_final = depth_init + depth_offset` (no confidence).
    None,
    /// 1: `depth_final = (1-c) depth_init + c depth_offset` with `c = seed_map`.
    Seed,
    /// 2: as 1 with `c = grid_sample(seed_map, ocoords)` (the offset seed map).
    OffsetSeed,
}

impl Confidence {
    pub fn from_code(code: u32) -> Result<Self> {
        match code {
            0 => Ok(Confidence::None),
            1 => Ok(Confidence::Seed),
            2 => Ok(Confidence::OffsetSeed),
            // The official code raises 'The specified confidence is not implemented.'
            c => Err(P3dError::Config(format!(
                "USE_CONFIDENCE {c} is not implemented (0, 1 or 2)"
            ))),
        }
    }

    pub fn code(self) -> u32 {
        match self {
            Confidence::None => 0,
            Confidence::Seed => 1,
            Confidence::OffsetSeed => 2,
        }
    }
}

/// The P3Depth (`StructRankNetPQRS`, PQRS and OFFSET on) configuration.
#[derive(Debug, Clone, PartialEq)]
pub struct P3DepthConfig {
    /// `MODEL.BACKBONE`.
    pub backbone: Backbone,
    /// `DATA.MAX_DEPTH` (NYU 10, KITTI 80): disparities are clamped to >= 1/MAX_DEPTH.
    pub max_depth: f64,
    /// `MODEL.ITERATIVE_REFINEMENT`: number of offset refinement steps.
    pub iterative_refinement: usize,
    /// `MODEL.OFFSET_THRESHOLD`: offsets are `tanh(.) * threshold`, in [0.1, 1.0].
    pub offset_threshold: f64,
    /// `MODEL.USE_CONFIDENCE`.
    pub use_confidence: Confidence,
    /// `MODEL.MULTISCALE_ADJUSTMENT`: the lpg5/4/3/2 planar guidance before the depth head.
    pub multiscale_adjustment: bool,
}

impl Default for P3DepthConfig {
    /// The released NYU model: `StructRankNetPQRS_res101.yaml` + `NYU_Depth_v2.yaml`.
    fn default() -> Self {
        Self::nyu()
    }
}

impl P3DepthConfig {
    /// ResNet-101, MAX_DEPTH 10, 3 refinement steps, threshold 0.1, confidence 1, multiscale.
    pub fn nyu() -> Self {
        Self {
            backbone: Backbone::ResNet101,
            max_depth: 10.0,
            iterative_refinement: 3,
            offset_threshold: 0.1,
            use_confidence: Confidence::Seed,
            multiscale_adjustment: true,
        }
    }

    /// As [`P3DepthConfig::nyu`] with KITTI's MAX_DEPTH 80.
    pub fn kitti() -> Self {
        Self {
            max_depth: 80.0,
            ..Self::nyu()
        }
    }

    /// Checks the values the official code rejects.
    pub fn validate(&self) -> Result<()> {
        if !(0.1..=1.0).contains(&self.offset_threshold) {
            return Err(P3dError::Config(format!(
                "OFFSET_THRESHOLD {} must be between 0.1 and 1.0",
                self.offset_threshold
            )));
        }
        if !(self.max_depth.is_finite() && self.max_depth > 0.0) {
            return Err(P3dError::Config(format!(
                "MAX_DEPTH {} must be a positive number",
                self.max_depth
            )));
        }
        Ok(())
    }
}
