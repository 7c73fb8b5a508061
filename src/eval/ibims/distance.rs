//! Exact Euclidean distance transform (being written).
