//! The P3Depth network on candle (in progress).
