//! scikit-image's Canny edge detector, as the iBims-1 script calls it (being written).
