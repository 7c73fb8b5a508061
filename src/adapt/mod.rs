//! Zero-shot dataset adapters (in progress).
