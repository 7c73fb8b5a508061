//! The fuzz targets of the data-preparation readers (NYU raw dumps, KITTI's
//! `.npz`), apart from `harness.rs` so that each file stays readable.
use super::{exec_file, fixture};
use std::path::Path;

// ---------------------------------------------------------------------------
// NYU raw dumps (`nyu sync`): the PGM/PPM readers, the scene listing and
// frame matching, and zip archives of scene folders read in place.

/// A small Kinect-style PGM (16-bit little-endian, one-line header) and PPM.
pub(super) fn small_pgm(w: usize, h: usize) -> Vec<u8> {
    let mut b = format!("P5 {w} {h} 65535\n").into_bytes();
    for k in 0..w * h {
        b.extend_from_slice(&((600 + 37 * k as u16) % 2048).to_le_bytes());
    }
    b
}

pub(super) fn small_ppm(w: usize, h: usize) -> Vec<u8> {
    let mut b = format!("P6\n# comment\n{w} {h}\n255\n").into_bytes();
    b.extend((0..w * h * 3).map(|k| (k * 7) as u8));
    b
}

pub(super) fn seeds_pnm(_: &Path) -> Vec<Vec<u8>> {
    vec![
        small_pgm(5, 3),
        small_ppm(4, 3),
        b"P5\t2 2\r1023\n\x01\x00\x02\x00\x03\x00\x04\x00".to_vec(),
    ]
}

pub(super) fn exec_pnm(_: &Path, data: &[u8]) -> bool {
    use p3d_tools::io::pnm::{decode_pgm16, decode_ppm8, ByteOrder};
    let a = decode_pgm16(data, ByteOrder::Little).is_ok();
    let b = decode_pgm16(data, ByteOrder::Big).is_ok();
    let c = decode_ppm8(data).is_ok();
    a || b || c
}

pub(super) fn seeds_raw_listing(_: &Path) -> Vec<Vec<u8>> {
    vec![
        fixture("nyu_raw/sync/bedroom_0901/frames.txt")
            .split(|&b| b == b' ' || b == b'\n')
            .flat_map(|n| n.iter().copied().chain([b'\n']))
            .collect(),
        b"d-1315166703.129542-2466101449.pgm\nr-1.5-1.ppm\nr-1.5-2.ppm\nd-0.0-0.pgm\nINDEX.txt\n".to_vec(),
        fixture("nyu_raw/scenes.txt"),
    ]
}

pub(super) fn exec_raw_listing(_: &Path, data: &[u8]) -> bool {
    use p3d_tools::prep::nyu::raw::{bts_sample, parse_scene_list, synched_frames};
    let text = String::from_utf8_lossy(data);
    let names: Vec<&str> = text.lines().collect();
    let a = match synched_frames(&names) {
        Ok(frames) => {
            let sampled = bts_sample(&frames, 7);
            assert!(sampled.len() <= frames.len().div_ceil(7));
            assert!(frames
                .iter()
                .all(|f| f.depth.starts_with('d') && f.rgb.starts_with('r')));
            true
        }
        Err(_) => false,
    };
    let b = parse_scene_list(&text).is_ok();
    a || b
}

pub(super) fn seeds_raw_zip(dir: &Path) -> Vec<Vec<u8>> {
    let path = dir.join("seed.zip");
    let mut w = zip::ZipWriter::new(std::fs::File::create(&path).unwrap());
    let deflated =
        zip::write::SimpleFileOptions::default().compression_method(zip::CompressionMethod::Deflated);
    let stored = zip::write::SimpleFileOptions::default().compression_method(zip::CompressionMethod::Stored);
    use std::io::Write;
    let files: [(&str, Vec<u8>, zip::write::SimpleFileOptions); 4] = [
        ("bedroom_0001/d-10.0-1.pgm", small_pgm(8, 6), deflated),
        ("bedroom_0001/r-10.1-2.ppm", small_ppm(8, 6), stored),
        ("bedroom_0001/a-10.0-0.dump", vec![0; 12], stored),
        ("top/kitchen_0002/d-11.0-1.pgm", small_pgm(4, 4), deflated),
    ];
    for (name, bytes, opts) in files {
        w.start_file(name, opts).unwrap();
        w.write_all(&bytes).unwrap();
    }
    w.finish().unwrap();
    vec![std::fs::read(&path).unwrap()]
}

pub(super) fn exec_raw_zip(dir: &Path, data: &[u8]) -> bool {
    use p3d_tools::io::pnm::{decode_pgm16, decode_ppm8, ByteOrder};
    use p3d_tools::prep::nyu::raw::{plan, RawSet};
    let p = exec_file(dir, "input.zip", data);
    let Ok(set) = RawSet::discover(&p) else {
        return false;
    };
    for scene in set.scenes.values() {
        for name in scene.file_names() {
            if let Ok(bytes) = scene.read(name) {
                let _ = decode_pgm16(&bytes, ByteOrder::Little);
                let _ = decode_ppm8(&bytes);
            }
        }
    }
    let names: Vec<String> = set.scenes.keys().cloned().collect();
    let _ = plan(&set, &names, 7);
    true
}

// ---------------------------------------------------------------------------
// KITTI raw (issue 37): `.npz` archives (zip + .npy) and numpy's object-array
// pickle, as `eval --gt gt_depths.npz` reads them.

/// numpy's own archives (fixtures/npz: stored and deflated members, its
/// protocol-4 object pickle, a plain and a big-endian Fortran stack) and ours.
pub(super) fn seeds_npz(_: &Path) -> Vec<Vec<u8>> {
    let mut ours = Vec::new();
    let shapes = [[2usize, 3usize], [3, 2]];
    p3d_tools::io::write_npz_maps(&mut ours, "data", &shapes, |k| {
        (0..6).map(|i| (i + k) as f32 * 0.5).collect()
    })
    .expect("write a seed npz");
    vec![
        fixture("npz/object_stored.npz"),
        fixture("npz/object_deflated.npz"),
        fixture("npz/uniform_stored.npz"),
        fixture("npz/fortran_f8_stored.npz"),
        ours,
    ]
}

pub(super) fn exec_npz(dir: &Path, data: &[u8]) -> bool {
    let p = exec_file(dir, "input.npz", data);
    p3d_tools::io::read_npz_maps(&p, None).is_ok()
}

/// The pickles themselves (past the zip's CRC, which stops most mutations of a
/// whole archive): numpy's protocol 4 (the .npy body of a stored member) and
/// the protocol 3 our writer makes.
pub(super) fn seeds_numpy_pickle(_: &Path) -> Vec<Vec<u8>> {
    let npy_body = |npz: &[u8]| -> Vec<u8> {
        // A stored member: the .npy starts at its magic (numpy writes zip64 local
        // headers, whose sizes are in an extra field) and ends where the data
        // descriptor or the central directory begins.
        let find = |pat: &[u8], from: usize| {
            npz[from..]
                .windows(pat.len())
                .position(|w| w == pat)
                .map(|p| p + from)
        };
        let start = find(b"\x93NUMPY", 0).expect("a .npy member");
        let hlen = u16::from_le_bytes([npz[start + 8], npz[start + 9]]) as usize;
        let body = start + 10 + hlen;
        let end = [find(b"PK\x07\x08", body), find(b"PK\x01\x02", body)]
            .into_iter()
            .flatten()
            .min()
            .expect("the member's end");
        npz[body..end].to_vec()
    };
    let mut ours = Vec::new();
    p3d_tools::io::pickle::write_object_array_f32(&mut ours, &[[2, 2], [1, 3]], |k| {
        vec![k as f32 + 0.25; 4 - k]
    })
    .expect("write a seed pickle");
    vec![npy_body(&fixture("npz/object_stored.npz")), ours]
}

pub(super) fn exec_numpy_pickle(_: &Path, data: &[u8]) -> bool {
    match p3d_tools::io::pickle::read_numpy_pickle(data) {
        Ok(p3d_tools::io::pickle::PickledArray::Objects(items)) => {
            // Convert as the reader's callers do (every size was checked).
            items.iter().for_each(|a| drop(a.to_f32_c_order()));
            true
        }
        Ok(p3d_tools::io::pickle::PickledArray::Numeric(a)) => {
            drop(a.to_f32_c_order());
            true
        }
        Err(_) => false,
    }
}
