//! Depth file formats: round trips, and refusals that name the file and the
//! reason instead of panicking.
use p3d_tools::io::{read_depth, write_depth, DepthScale};
use p3d_tools::DepthMap;
use std::path::Path;

const MM: DepthScale = DepthScale {
    png: 1000.0,
    float: 1.0,
};

fn sample() -> DepthMap {
    let (w, h) = (7, 5);
    let data = (0..w * h)
        .map(|i| if i % 6 == 0 { 0.0 } else { 0.25 + i as f32 * 0.137 })
        .collect();
    DepthMap::new(w, h, data).unwrap()
}

#[test]
fn float_formats_round_trip_exactly() {
    let dir = tempfile::tempdir().unwrap();
    for ext in ["exr", "npy", "pfm"] {
        let path = dir.path().join(format!("d.{ext}"));
        write_depth(&path, &sample(), MM).unwrap();
        assert_eq!(read_depth(&path, MM).unwrap(), sample(), "{ext}");
    }
}

#[test]
fn png_round_trips_to_the_millimetre_and_clamps() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("d.png");
    let mut map = sample();
    map.data_mut()[1] = 70.0; // beyond 65.535 m at 1000 per metre
    map.data_mut()[2] = f32::NAN; // stored as 0 = no measurement
    map.data_mut()[3] = -1.0;
    write_depth(&path, &map, MM).unwrap();
    let back = read_depth(&path, MM).unwrap();
    assert_eq!(back.shape(), map.shape());
    assert_eq!(back.data()[1], 65.535);
    assert_eq!(back.data()[2], 0.0);
    assert_eq!(back.data()[3], 0.0);
    for (i, (a, b)) in map.data().iter().zip(back.data()).enumerate().skip(4) {
        assert!((a - b).abs() <= 0.0005 + 1e-6, "pixel {i}: {a} vs {b}");
    }
    // KITTI scale: 1/256 m steps, exactly representable.
    let kitti = DepthScale::png(256.0);
    let m = DepthMap::new(2, 1, vec![12.5, 0.00390625]).unwrap();
    write_depth(&path, &m, kitti).unwrap();
    assert_eq!(read_depth(&path, kitti).unwrap(), m);
}

/// A Fortran-ordered float32 .npy written byte by byte (numpy's layout).
fn fortran_npy(path: &Path) {
    let mut header = "{'descr': '<f4', 'fortran_order': True, 'shape': (2, 3), }".to_string();
    while !(10 + header.len() + 1).is_multiple_of(64) {
        header.push(' ');
    }
    header.push('\n');
    let mut bytes = b"\x93NUMPY\x01\x00".to_vec();
    bytes.extend((header.len() as u16).to_le_bytes());
    bytes.extend(header.as_bytes());
    // Column-major storage of [[1, 2, 3], [4, 5, 6]].
    for v in [1f32, 4., 2., 5., 3., 6.] {
        bytes.extend(v.to_le_bytes());
    }
    std::fs::write(path, bytes).unwrap();
}

#[test]
fn npy_fortran_order_and_float64() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("f.npy");
    fortran_npy(&path);
    let m = read_depth(&path, MM).unwrap();
    assert_eq!(m.shape(), (2, 3));
    assert_eq!(m.data(), &[1., 2., 3., 4., 5., 6.]);
    let (shape, v) = p3d_tools::io::read_npy_f64(&path).unwrap();
    assert_eq!((shape, v), (vec![2, 3], vec![1., 2., 3., 4., 5., 6.]));
}

fn refused(path: &Path, needle: &str) {
    let err = read_depth(path, MM).expect_err("must refuse").to_string();
    assert!(
        err.contains(&path.display().to_string()),
        "error names the file: {err}"
    );
    assert!(
        err.to_lowercase().contains(&needle.to_lowercase()),
        "error says {needle:?}: {err}"
    );
}

#[test]
fn bad_files_are_refused_with_the_file_and_the_reason() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    refused(&d.join("missing.png"), "no such file");
    std::fs::write(d.join("x.tiff"), b"II*").unwrap();
    refused(&d.join("x.tiff"), "unsupported depth file extension");
    std::fs::write(d.join("noext"), b"").unwrap();
    refused(&d.join("noext"), "no file extension");
    std::fs::write(d.join("bad.png"), b"\x89PNG\r\n\x1a\n garbage").unwrap();
    refused(&d.join("bad.png"), "PNG");
    std::fs::write(d.join("bad.exr"), b"v/1\x01 not exr").unwrap();
    refused(&d.join("bad.exr"), "EXR");
    std::fs::write(d.join("short.pfm"), b"Pf\n4 4\n-1.0\n\x00\x00").unwrap();
    refused(&d.join("short.pfm"), "truncated");
    std::fs::write(
        d.join("colour.pfm"),
        b"PF\n1 1\n-1.0\n\x00\x00\x00\x00\x00\x00\x00\x00\x00\x00\x00\x00",
    )
    .unwrap();
    refused(&d.join("colour.pfm"), "grayscale");
    std::fs::write(d.join("empty.npy"), b"").unwrap();
    refused(&d.join("empty.npy"), "npy");
    // Integer dtype and a 3-channel shape.
    let ints = d.join("ints.npy");
    let mut w = Vec::new();
    {
        use npyz::WriterBuilder;
        let mut wr = npyz::WriteOptions::new()
            .default_dtype()
            .shape(&[2, 2])
            .writer(&mut w)
            .begin_nd()
            .unwrap();
        wr.extend([1i32, 2, 3, 4]).unwrap();
        wr.finish().unwrap();
    }
    std::fs::write(&ints, &w).unwrap();
    refused(&ints, "dtype");
    let rgb = d.join("rgb.npy");
    let f = std::fs::File::create(&rgb).unwrap();
    p3d_tools::io::write_npy_f32(f, &[2, 2, 3], vec![1.0; 12]).unwrap();
    refused(&rgb, "H x W");
}

#[test]
fn a_failed_write_leaves_no_file() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("out.xyz");
    assert!(write_depth(&path, &sample(), MM).is_err());
    assert!(
        std::fs::read_dir(dir.path()).unwrap().next().is_none(),
        "nothing written"
    );
}

#[test]
fn header_sizes_that_wrap_around_are_refused() {
    // 2^32 x 2^32 x 4 bytes wraps to 0 in usize: once read as an empty map.
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("wrap.pfm");
    std::fs::write(&path, b"Pf\n4294967296 4294967296\n-1.0\n").unwrap();
    refused(&path, "too large");
    assert!(DepthMap::new(1 << 32, 1 << 32, Vec::new()).is_err());
    let raw = dir.path().join("wrap.raw");
    std::fs::write(&raw, b"").unwrap();
    assert!(p3d_tools::prep::adapt::eth3d::read_raw_f32(&raw, 1 << 31, 1 << 33).is_err());
}

#[test]
fn every_png_filter_decodes_to_the_stored_values() {
    // The reader decodes row by row; the values must be the stored integers
    // whatever filter the writer chose. (The png crate writes no interlaced
    // files; those are decoded as a whole frame, as before.)
    let dir = tempfile::tempdir().unwrap();
    let (w, h) = (37u32, 23u32);
    let values: Vec<u16> = (0..w * h).map(|i| ((i * 7919) % 65536) as u16).collect();
    let bytes: Vec<u8> = values.iter().flat_map(|v| v.to_be_bytes()).collect();
    let filters = [
        png::Filter::NoFilter,
        png::Filter::Sub,
        png::Filter::Up,
        png::Filter::Avg,
        png::Filter::Paeth,
        png::Filter::Adaptive,
    ];
    for (k, filter) in filters.iter().enumerate() {
        let path = dir.path().join(format!("d{k}.png"));
        let mut enc = png::Encoder::new(std::fs::File::create(&path).unwrap(), w, h);
        enc.set_color(png::ColorType::Grayscale);
        enc.set_depth(png::BitDepth::Sixteen);
        enc.set_filter(*filter);
        enc.write_header().unwrap().write_image_data(&bytes).unwrap();
        let map = read_depth(&path, DepthScale::png(1.0)).unwrap();
        assert_eq!(map.shape(), (h as usize, w as usize));
        let got: Vec<u16> = map.data().iter().map(|&v| v as u16).collect();
        assert_eq!(got, values, "filter {filter:?}");
    }
    // A file whose image data stops after a few rows is refused.
    let whole = std::fs::read(dir.path().join("d4.png")).unwrap();
    let cut = dir.path().join("cut.png");
    std::fs::write(&cut, &whole[..whole.len() / 2]).unwrap();
    assert!(read_depth(&cut, DepthScale::png(1.0)).is_err());
}
