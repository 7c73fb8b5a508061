//! Colour-mapped depth, error maps and strips (in progress).
