//! Back-projection to coloured point clouds (in progress).
