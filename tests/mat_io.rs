//! MAT-file v5 reading (`io::mat`): the iBims-1 golden files, the writer's
//! round trip, a hand-built big-endian file, and the files it must refuse.
use p3d_tools::io::mat::{read_mat, write_mat, MatClass, MatData, MatFile, MatValue, Matrix, WriteValue};
use std::path::{Path, PathBuf};

fn golden() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures/ibims")
}

fn read(path: &Path) -> MatFile {
    read_mat(path).unwrap_or_else(|e| panic!("{e}"))
}

fn err(path: &Path) -> String {
    match read_mat(path) {
        Ok(f) => panic!("{} read, {} variables", path.display(), f.vars.len()),
        Err(e) => e.to_string(),
    }
}

fn data_field<'a>(f: &'a MatFile, name: &str) -> &'a Matrix {
    f.field("data", name).unwrap_or_else(|e| panic!("{e}"))
}

const FIELDS: [&str; 12] = [
    "rgb",
    "depth",
    "edges",
    "calib",
    "mask_invalid",
    "mask_transp",
    "mask_wall",
    "mask_wall_paras",
    "mask_table",
    "mask_table_paras",
    "mask_floor",
    "mask_floor_paras",
];

/// Per scene: depth class, GT edge pixels (the golden README's table), and a
/// checksum of depth and of rgb, both sum(value * row-major index), obtained
/// with scipy.io.loadmat + numpy (math.fsum for depth; depth values are
/// multiples of 1/1024, so the sum is exact in f64 in any order).
const GT: [(&str, MatClass, u64, f64, u64); 3] = [
    (
        "synth_office_01",
        MatClass::Single,
        1779,
        132844229274.42578,
        43166107582692,
    ),
    (
        "synth_meeting_02",
        MatClass::Single,
        1620,
        147593683874.04297,
        44935285983740,
    ),
    (
        "synth_storage_03",
        MatClass::Double,
        2399,
        149667619989.31934,
        46588472630063,
    ),
];

#[test]
fn golden_ground_truth_files() {
    for (scene, depth_class, edge_px, depth_sum, rgb_sum) in GT {
        let f = read(&golden().join("gt").join(format!("{scene}.mat")));
        let names: Vec<&str> = f.vars.iter().map(|(n, _)| n.as_str()).collect();
        assert_eq!(names, ["data"], "{scene}");
        let MatValue::Struct(s) = f.var("data").unwrap() else {
            panic!("{scene}: data is not a struct")
        };
        assert_eq!(
            (s.dims.as_slice(), s.fields.as_slice()),
            (&[1, 1][..], &FIELDS.map(String::from)[..])
        );
        let field = |name: &str| data_field(&f, name);
        let hw = [480, 640];

        let rgb = field("rgb");
        assert_eq!(
            (rgb.dims.as_slice(), rgb.class),
            (&[480, 640, 3][..], MatClass::Uint8)
        );
        let MatData::U8(px) = &rgb.data else { panic!() };
        assert_eq!(
            px.iter()
                .enumerate()
                .map(|(i, &v)| i as u64 * v as u64)
                .sum::<u64>(),
            rgb_sum,
            "{scene} rgb"
        );

        let depth = field("depth");
        assert_eq!(
            (depth.dims.as_slice(), depth.class),
            (&hw[..], depth_class),
            "{scene}"
        );
        assert_eq!(depth.to_f32().is_some(), depth_class == MatClass::Single);
        let d = depth.to_f64();
        // Metres in steps of 1/1024, 0 = no measurement.
        assert!(
            d.iter()
                .all(|&v| (0.0..20.0).contains(&v) && (v * 1024.0).fract() == 0.0),
            "{scene}"
        );
        let weighted: f64 = d.iter().enumerate().map(|(i, &v)| i as f64 * v).sum();
        assert_eq!(weighted, depth_sum, "{scene} depth checksum");

        let edges = field("edges");
        assert_eq!(edges.dims, hw);
        assert!(
            matches!(edges.class, MatClass::Logical | MatClass::Uint8),
            "{scene}"
        );
        let e = edges.to_f64();
        assert!(e.iter().all(|&v| v == 0.0 || v == 1.0));
        assert_eq!(e.iter().sum::<f64>(), edge_px as f64, "{scene} edge pixels");

        // MATLAB's layout of K transposed: [[fx,0,0],[0,fy,0],[cx,cy,1]]; in
        // row-major order cx, cy are data[6], data[7] (column-major would put them at 2, 5).
        let calib = field("calib");
        assert_eq!(
            (calib.dims.as_slice(), calib.class),
            (&[3, 3][..], MatClass::Double)
        );
        let k = calib.to_f64();
        assert_eq!(
            [k[1], k[2], k[3], k[5], k[8]],
            [0.0, 0.0, 0.0, 0.0, 1.0],
            "{scene} calib {k:?}"
        );
        assert!(k[0] > 400.0 && k[4] > 400.0 && (k[6] - 320.0).abs() < 10.0 && (k[7] - 240.0).abs() < 10.0);

        for m in ["mask_invalid", "mask_transp"] {
            let mask = field(m);
            assert_eq!(mask.dims, hw);
            assert!(mask.to_f64().iter().all(|&v| v == 0.0 || v == 1.0), "{scene} {m}");
        }
        for plane in ["wall", "table", "floor"] {
            let labels = field(&format!("mask_{plane}"));
            let paras = field(&format!("mask_{plane}_paras"));
            assert_eq!(labels.dims, hw);
            assert_eq!(paras.class, MatClass::Double);
            assert!(
                paras.dims == [paras.rows(), 7] || paras.dims == [0, 0],
                "{scene} {plane} {:?}",
                paras.dims
            );
            // Label j is row j of the table: the largest label is the row count.
            let top = labels.to_f64().into_iter().fold(0.0, f64::max);
            assert_eq!(
                top as usize,
                if paras.is_empty() { 0 } else { paras.rows() },
                "{scene} {plane}"
            );
            // Columns 4..6 are unit plane normals (row-major: one plane per row).
            for row in paras.to_f64().chunks(7) {
                let n = (row[4] * row[4] + row[5] * row[5] + row[6] * row[6]).sqrt();
                assert!((n - 1.0).abs() < 1e-9, "{scene} {plane} normal {row:?}");
            }
        }
    }
}

/// Per file: NaN count and sum(value * row-major index) over the others, from
/// scipy.io.loadmat + numpy (math.fsum; the sum here is sequential, so 1e-10 relative).
const PRED: [(&str, usize, f64); 21] = [
    ("pred_blurred/synth_meeting_02", 0, 148432798484.40625),
    ("pred_blurred/synth_office_01", 0, 133252009506.10938),
    ("pred_blurred/synth_storage_03", 0, 151026390270.60938),
    ("pred_constant/synth_meeting_02", 0, 181462449300.0),
    ("pred_constant/synth_office_01", 0, 141465139500.0),
    ("pred_constant/synth_storage_03", 0, 193212811050.0),
    ("pred_holes/synth_meeting_02", 17362, 138975307094.3164),
    ("pred_holes/synth_office_01", 17007, 127733485800.59375),
    ("pred_holes/synth_storage_03", 15580, 141129910497.29688),
    ("pred_near_perfect/synth_meeting_02", 0, 148418126102.4375),
    ("pred_near_perfect/synth_office_01", 0, 133233459634.54297),
    ("pred_near_perfect/synth_storage_03", 0, 151015299200.11328),
    ("pred_noisy/synth_meeting_02", 0, 148185298361.4375),
    ("pred_noisy/synth_office_01", 0, 134431871957.48438),
    ("pred_noisy/synth_storage_03", 0, 149818654438.60156),
    ("pred_noisy_f64/synth_meeting_02", 0, 148185298361.4375),
    ("pred_noisy_f64/synth_office_01", 0, 134431871957.48438),
    ("pred_noisy_f64/synth_storage_03", 0, 149818654438.60156),
    ("pred_scaled_shifted/synth_meeting_02", 0, 142327291802.08203),
    ("pred_scaled_shifted/synth_office_01", 0, 130179391369.72656),
    ("pred_scaled_shifted/synth_storage_03", 0, 144405157639.8086),
];

#[test]
fn golden_prediction_files() {
    for (name, nans, sum) in PRED {
        let f = read(&golden().join(format!("{name}_results.mat")));
        let p = f.matrix("pred_depths").unwrap();
        let double = name.starts_with("pred_noisy_f64/");
        let class = if double {
            MatClass::Double
        } else {
            MatClass::Single
        };
        assert_eq!((p.dims.as_slice(), p.class), (&[480, 640][..], class), "{name}");
        let v = p.to_f64();
        assert_eq!(v.iter().filter(|x| x.is_nan()).count(), nans, "{name}: NaN kept");
        let weighted: f64 = v
            .iter()
            .enumerate()
            .filter(|(_, x)| !x.is_nan())
            .map(|(i, &x)| i as f64 * x)
            .sum();
        assert!(
            ((weighted - sum) / sum).abs() < 1e-10,
            "{name}: {weighted} vs {sum}"
        );
        if double {
            // The f64 case holds the float32 case's values, widened.
            let single = read(&golden().join(name.replace("_f64", "") + "_results.mat"));
            assert_eq!(single.matrix("pred_depths").unwrap().to_f64(), v);
        }
    }
}

fn every_class() -> Vec<Matrix> {
    let m = |dims: Vec<usize>, data| Matrix::new(dims, data).unwrap();
    let mut logical = m(vec![2, 2], MatData::U8(vec![1, 0, 0, 1]));
    logical.class = MatClass::Logical;
    vec![
        m(
            vec![2, 3],
            MatData::F64(vec![1.5, -2.0, f64::NAN, f64::INFINITY, 1e-300, 6.0]),
        ),
        m(
            vec![3, 2],
            MatData::F32(vec![1.0, f32::NAN, -0.0, 4.25, f32::MAX, 6.0]),
        ),
        m(vec![2, 3, 2], MatData::U8((0..12).collect())),
        m(vec![1, 3], MatData::I8(vec![-128, 0, 127])),
        m(vec![3, 1], MatData::I16(vec![i16::MIN, 1, i16::MAX])),
        m(vec![2, 1], MatData::U16(vec![0, u16::MAX])),
        m(vec![2, 2], MatData::I32(vec![i32::MIN, -1, 1, i32::MAX])),
        m(vec![1, 1], MatData::U32(vec![u32::MAX])),
        m(vec![2, 2], MatData::I64(vec![i64::MIN, -1, 1, i64::MAX])),
        m(vec![1, 2], MatData::U64(vec![u64::MAX, 3])),
        m(vec![0, 0], MatData::F64(vec![])),
        m(vec![0, 7], MatData::F64(vec![])),
        logical,
    ]
}

/// Equality with NaN equal to NaN (bit patterns).
fn same(a: &Matrix, b: &Matrix) -> bool {
    let data = match (&a.data, &b.data) {
        (MatData::F64(x), MatData::F64(y)) => x.iter().map(|v| v.to_bits()).eq(y.iter().map(|v| v.to_bits())),
        (MatData::F32(x), MatData::F32(y)) => x.iter().map(|v| v.to_bits()).eq(y.iter().map(|v| v.to_bits())),
        (x, y) => x == y,
    };
    a.dims == b.dims && a.class == b.class && data
}

#[test]
fn write_then_read_every_class_compressed_and_not() {
    let dir = tempfile::tempdir().unwrap();
    let all = every_class();
    let names: Vec<String> = (0..all.len()).map(|i| format!("v{i}")).collect();
    let mut vars: Vec<(&str, WriteValue)> = names
        .iter()
        .zip(&all)
        .map(|(n, m)| (n.as_str(), WriteValue::Matrix(m)))
        .collect();
    let fields = vec![
        ("depth", &all[1]),
        ("calib", &all[0]),
        ("edges", &all[12]),
        ("paras", &all[10]),
    ];
    vars.push(("data", WriteValue::Struct(fields)));
    for compress in [false, true] {
        let path = dir.path().join(format!("all_{compress}.mat"));
        write_mat(&path, &vars, compress).unwrap();
        let f = read(&path);
        assert_eq!(f.vars.len(), all.len() + 1);
        for (name, m) in names.iter().zip(&all) {
            assert!(
                same(f.matrix(name).unwrap(), m),
                "{name} ({compress}): {:?} vs {m:?}",
                f.matrix(name)
            );
        }
        for (field, i) in [("depth", 1), ("calib", 0), ("edges", 12), ("paras", 10)] {
            assert!(
                same(f.field("data", field).unwrap(), &all[i]),
                "data.{field} ({compress})"
            );
        }
        // Row-major in, row-major out: the 2x3x2 uint8 array's [1][2][0] is 1*6 + 2*2 + 0.
        assert_eq!(f.matrix("v2").unwrap().to_f64()[6 + 4], 10.0);
    }
}

#[test]
fn written_files_are_laid_out_column_major() {
    // A 2x3 double [[1,2,3],[4,5,6]], plain: its data element is the last 48 bytes.
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("x.mat");
    let m = Matrix::new(vec![2, 3], MatData::F64(vec![1.0, 2.0, 3.0, 4.0, 5.0, 6.0])).unwrap();
    write_mat(&path, &[("x", WriteValue::Matrix(&m))], false).unwrap();
    let bytes = std::fs::read(&path).unwrap();
    assert_eq!(&bytes[..10], b"MATLAB 5.0");
    assert_eq!(&bytes[124..128], &[0, 1, b'I', b'M']);
    let stored: Vec<f64> = bytes[bytes.len() - 48..]
        .chunks(8)
        .map(|c| f64::from_le_bytes(c.try_into().unwrap()))
        .collect();
    assert_eq!(stored, [1.0, 4.0, 2.0, 5.0, 3.0, 6.0]);
}

/// A big-endian MAT v5 file built by hand.
struct BigEndian(Vec<u8>);

impl BigEndian {
    fn new() -> Self {
        let mut h = format!("{:<116}", "MATLAB 5.0 MAT-file, big-endian by hand").into_bytes();
        h.extend_from_slice(&[0; 8]);
        h.extend_from_slice(&[0x01, 0x00, b'M', b'I']);
        BigEndian(h)
    }

    fn element(ty: u32, data: &[u8]) -> Vec<u8> {
        let mut e = ty.to_be_bytes().to_vec();
        e.extend_from_slice(&(data.len() as u32).to_be_bytes());
        e.extend_from_slice(data);
        e.resize(e.len().next_multiple_of(8), 0);
        e
    }

    /// miMATRIX: flags (class), dims, name (small element), then `rest`.
    fn matrix(flags: u32, dims: &[i32], name: &str, rest: &[Vec<u8>]) -> Vec<u8> {
        let mut body = Self::element(6, &[flags.to_be_bytes(), [0; 4]].concat());
        body.extend(Self::element(
            5,
            &dims.iter().flat_map(|d| d.to_be_bytes()).collect::<Vec<_>>(),
        ));
        // The name as a small element: byte count and type in one 4-byte word.
        body.extend_from_slice(&(((name.len() as u32) << 16) | 1).to_be_bytes());
        body.extend_from_slice(&format!("{name:\0<4}").as_bytes()[..4]);
        rest.iter().for_each(|r| body.extend_from_slice(r));
        Self::element(14, &body)
    }
}

#[test]
fn big_endian_file() {
    // 2x3 double [[1,2,3],[4,5,6]] stored column-major; 2x2 int16 stored as int8;
    // a 1x1 struct with a uint16 field, zlib-compressed; a 1x2 char.
    let dbl = BigEndian::element(
        9,
        &[1.0f64, 4.0, 2.0, 5.0, 3.0, 6.0]
            .iter()
            .flat_map(|v| v.to_be_bytes())
            .collect::<Vec<_>>(),
    );
    let mut file = BigEndian::new();
    file.0.extend(BigEndian::matrix(6, &[2, 3], "a", &[dbl]));
    file.0.extend(BigEndian::matrix(
        10,
        &[2, 2],
        "b",
        &[BigEndian::element(1, &[0xff, 2, 3, 0x80])],
    ));
    let field = BigEndian::matrix(
        11,
        &[1, 2],
        "",
        &[BigEndian::element(4, &[0x12, 0x34, 0xab, 0xcd])],
    );
    let s = BigEndian::matrix(
        2,
        &[1, 1],
        "s",
        &[
            ((4u32 << 16) | 5)
                .to_be_bytes()
                .into_iter()
                .chain(4i32.to_be_bytes())
                .collect(),
            BigEndian::element(1, b"val\0"),
            field,
        ],
    );
    let mut z = flate2::write::ZlibEncoder::new(Vec::new(), flate2::Compression::fast());
    std::io::Write::write_all(&mut z, &s).unwrap();
    let z = z.finish().unwrap();
    file.0.extend_from_slice(&15u32.to_be_bytes());
    file.0.extend_from_slice(&(z.len() as u32).to_be_bytes());
    file.0.extend_from_slice(&z);
    file.0.extend(BigEndian::matrix(
        4,
        &[1, 2],
        "c",
        &[BigEndian::element(17, &[0, b'h', 0, b'i'])],
    ));

    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("be.mat");
    std::fs::write(&path, &file.0).unwrap();
    let f = read(&path);
    assert_eq!(
        f.matrix("a").unwrap().data,
        MatData::F64(vec![1.0, 2.0, 3.0, 4.0, 5.0, 6.0])
    );
    let b = f.matrix("b").unwrap();
    assert_eq!(
        (b.class, &b.data),
        (MatClass::Int16, &MatData::I16(vec![-1, 3, 2, -128]))
    );
    assert_eq!(
        f.field("s", "val").unwrap().data,
        MatData::U16(vec![0x1234, 0xabcd])
    );
    assert_eq!(f.var("c").unwrap(), &MatValue::Char("hi".into()));
}

#[test]
fn unsupported_values_are_kept_and_refused_when_asked_for() {
    let mut file = BigEndian::new();
    let re = BigEndian::element(9, &1.0f64.to_be_bytes());
    file.0.extend(BigEndian::matrix(
        6 | 0x0800,
        &[1, 1],
        "z",
        &[re.clone(), re.clone()],
    ));
    file.0.extend(BigEndian::matrix(
        1,
        &[1, 1],
        "cell",
        &[BigEndian::matrix(6, &[1, 1], "", std::slice::from_ref(&re))],
    ));
    file.0.extend(BigEndian::matrix(5, &[1, 1], "sp", &[]));
    file.0.extend(BigEndian::matrix(6, &[1, 1], "ok", &[re]));
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("u.mat");
    std::fs::write(&path, &file.0).unwrap();
    let f = read(&path);
    assert_eq!(
        f.var("z").unwrap(),
        &MatValue::Unsupported("complex double array".into())
    );
    assert_eq!(
        f.var("cell").unwrap(),
        &MatValue::Unsupported("cell array".into())
    );
    assert_eq!(
        f.var("sp").unwrap(),
        &MatValue::Unsupported("sparse array".into())
    );
    assert_eq!(f.matrix("ok").unwrap().to_f64(), [1.0]);
    let e = f.matrix("sp").unwrap_err().to_string();
    assert!(
        e.contains("u.mat") && e.contains("'sp'") && e.contains("sparse"),
        "{e}"
    );
}

#[test]
fn missing_variable_and_field_name_the_file_and_what_is_present() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("gt.mat");
    let m = Matrix::new(vec![1, 1], MatData::F32(vec![1.0])).unwrap();
    write_mat(
        &path,
        &[
            ("data", WriteValue::Struct(vec![("depth", &m), ("rgb", &m)])),
            ("x", WriteValue::Matrix(&m)),
        ],
        true,
    )
    .unwrap();
    let f = read(&path);
    let e = f.field("data", "edges").unwrap_err().to_string();
    assert!(
        e.contains("gt.mat") && e.contains("'data'") && e.contains("'edges'") && e.contains("depth, rgb"),
        "{e}"
    );
    let e = f.var("pred_depths").unwrap_err().to_string();
    assert!(
        e.contains("gt.mat") && e.contains("'pred_depths'") && e.contains("data, x"),
        "{e}"
    );
    let e = f.matrix("data").unwrap_err().to_string();
    assert!(e.contains("struct"), "{e}");
    let e = f.field("x", "depth").unwrap_err().to_string();
    assert!(e.contains("not a 1x1 struct"), "{e}");
}

#[test]
fn truncated_files_are_refused_at_every_length() {
    let dir = tempfile::tempdir().unwrap();
    let gt = std::fs::read(golden().join("gt/synth_office_01.mat")).unwrap();
    let path = dir.path().join("cut.mat");
    for len in [0, 10, 127, 128 + 4, 128 + 8, 1000, gt.len() / 2, gt.len() - 1] {
        std::fs::write(&path, &gt[..len]).unwrap();
        let e = err(&path);
        assert!(
            e.contains("cut.mat") && (e.contains("truncated") || len < 128),
            "{len}: {e}"
        );
    }
    // A small plain file cut at every byte, and every byte of it changed: no panic.
    let all = every_class();
    let plain = dir.path().join("plain.mat");
    let fields: Vec<(&str, &Matrix)> = vec![("a", &all[0]), ("b", &all[2])];
    write_mat(
        &plain,
        &[
            ("m", WriteValue::Matrix(&all[1])),
            ("s", WriteValue::Struct(fields)),
        ],
        false,
    )
    .unwrap();
    let bytes = std::fs::read(&plain).unwrap();
    write_mat(&plain, &[("m", WriteValue::Matrix(&all[1]))], false).unwrap();
    let first_end = std::fs::metadata(&plain).unwrap().len() as usize;
    for len in 128..bytes.len() {
        std::fs::write(&path, &bytes[..len]).unwrap();
        // Only a cut between two variables leaves a whole file (of the first).
        if let Ok(f) = read_mat(&path) {
            assert!(
                len == first_end && f.vars.len() == 1 || len == 128 && f.vars.is_empty(),
                "{len}"
            );
        }
    }
    for i in 128..bytes.len() {
        let mut b = bytes.clone();
        b[i] ^= 0xa5;
        std::fs::write(&path, &b).unwrap();
        let _ = read_mat(&path);
    }
}

#[test]
fn garbage_v4_and_v73_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("bad.mat");
    std::fs::write(
        &path,
        (0..4000u32).map(|i| (i * 7919 % 251) as u8).collect::<Vec<_>>(),
    )
    .unwrap();
    assert!(err(&path).contains("not a MAT-file"), "{}", err(&path));
    // MAT v4: a 20-byte header (type 0 = double little-endian, 1 x 1, no imaginary part, name length 2).
    let v4: Vec<u8> = [0i32, 1, 1, 0, 2]
        .iter()
        .flat_map(|v| v.to_le_bytes())
        .chain(*b"x\0")
        .chain(1.0f64.to_le_bytes())
        .collect();
    std::fs::write(&path, v4).unwrap();
    assert!(err(&path).contains("not a MAT-file"), "{}", err(&path));
    // v7.3: the 128-byte MAT header (version 0x0200) in a 512-byte user block, then HDF5.
    let mut v73 = format!(
        "{:<116}",
        "MATLAB 7.3 MAT-file, Platform: GLNXA64, HDF5 schema 1.00 ."
    )
    .into_bytes();
    v73.extend_from_slice(&[0; 8]);
    v73.extend_from_slice(&[0x00, 0x02, b'I', b'M']);
    v73.resize(512, 0);
    v73.extend_from_slice(b"\x89HDF\r\n\x1a\n");
    v73.resize(2048, 0);
    std::fs::write(&path, &v73).unwrap();
    let e = err(&path);
    assert!(
        e.contains("bad.mat") && e.contains("MAT v7.3 (HDF5) files are not read; save with -v7"),
        "{e}"
    );
    // The version word (0x0200) alone says so too.
    v73[..10].copy_from_slice(b"MATLAB 5.0");
    v73[512..520].fill(0);
    std::fs::write(&path, &v73).unwrap();
    assert!(err(&path).contains("MAT v7.3"));
}

#[test]
fn lying_sizes_are_refused_without_allocating_them() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("lie.mat");
    let write = |bytes: &[u8]| std::fs::write(&path, bytes).unwrap();
    let one = BigEndian::element(9, &1.0f64.to_be_bytes());
    // Dims of 2^31-1 x 2^31-1 over one stored value.
    let mut f = BigEndian::new();
    f.0.extend(BigEndian::matrix(6, &[i32::MAX, i32::MAX], "x", &[one]));
    write(&f.0);
    assert!(err(&path).contains("do not match"), "{}", err(&path));
    // A struct of 2^31-1 x 2^31-1 elements with one field, and no bytes for them.
    let mut f = BigEndian::new();
    let len_name = ((4u32 << 16) | 5)
        .to_be_bytes()
        .into_iter()
        .chain(4i32.to_be_bytes())
        .collect();
    f.0.extend(BigEndian::matrix(
        2,
        &[i32::MAX, i32::MAX],
        "s",
        &[len_name, BigEndian::element(1, b"val\0")],
    ));
    write(&f.0);
    assert!(err(&path).contains("does not fit"), "{}", err(&path));
    // An element tag declaring 4 GiB in a small file.
    let mut f = BigEndian::new();
    f.0.extend_from_slice(&14u32.to_be_bytes());
    f.0.extend_from_slice(&u32::MAX.to_be_bytes());
    f.0.extend_from_slice(&[0; 64]);
    write(&f.0);
    assert!(err(&path).contains("truncated"), "{}", err(&path));
    // A compressed element whose inner tag declares 4 GiB: refused before inflating.
    let mut inner = 14u32.to_be_bytes().to_vec();
    inner.extend_from_slice(&(u32::MAX - 8).to_be_bytes());
    inner.extend_from_slice(&[0; 256]);
    let mut z = flate2::write::ZlibEncoder::new(Vec::new(), flate2::Compression::fast());
    std::io::Write::write_all(&mut z, &inner).unwrap();
    let z = z.finish().unwrap();
    let mut f = BigEndian::new();
    f.0.extend_from_slice(&15u32.to_be_bytes());
    f.0.extend_from_slice(&(z.len() as u32).to_be_bytes());
    f.0.extend_from_slice(&z);
    write(&f.0);
    assert!(err(&path).contains("more than its"), "{}", err(&path));
}

#[test]
fn to_f32_only_when_exact() {
    let m = |data| Matrix::new(vec![1, 2], data).unwrap();
    assert_eq!(
        m(MatData::I64(vec![1 << 24, -3])).to_f32(),
        Some(vec![16_777_216.0, -3.0])
    );
    assert_eq!(m(MatData::I64(vec![(1 << 24) + 1, 0])).to_f32(), None);
    // i64::MAX rounds to 2^63 in f32; `as i64` would saturate that back to MAX.
    assert_eq!(m(MatData::I64(vec![i64::MAX, 0])).to_f32(), None);
    assert_eq!(m(MatData::U64(vec![u64::MAX, 0])).to_f32(), None);
    assert_eq!(m(MatData::F64(vec![1.0, 2.0])).to_f32(), None);
    assert_eq!(m(MatData::U8(vec![255, 0])).to_f32(), Some(vec![255.0, 0.0]));
    assert_eq!(
        m(MatData::U64(vec![u64::MAX, 1])).to_f64(),
        [u64::MAX as f64, 1.0]
    );
    assert!(Matrix::new(vec![2, 2], MatData::U8(vec![1])).is_err());
}

#[test]
fn values_stored_in_a_smaller_type_take_the_class() {
    // MATLAB saves a double array of small integers as uint8, a single one as int16.
    let mut f = BigEndian::new();
    f.0.extend(BigEndian::matrix(
        6,
        &[2, 2],
        "x",
        &[BigEndian::element(2, &[1, 2, 3, 250])],
    ));
    let y = [(-300i16).to_be_bytes(), 7i16.to_be_bytes()].concat();
    f.0.extend(BigEndian::matrix(7, &[1, 2], "y", &[BigEndian::element(3, &y)]));
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("small.mat");
    std::fs::write(&path, &f.0).unwrap();
    let f = read(&path);
    assert_eq!(
        f.matrix("x").unwrap().data,
        MatData::F64(vec![1.0, 3.0, 2.0, 250.0])
    );
    assert_eq!(f.matrix("y").unwrap().data, MatData::F32(vec![-300.0, 7.0]));
}

#[test]
fn struct_arrays_are_row_major_and_nest() {
    // A 2x2 struct, one field `v`, elements stored column-major: v = 1, 2, 3, 4;
    // element (0,1) is the third stored. Its last element's `v` is itself a 1x1 struct.
    let scalar = |v: f64| BigEndian::matrix(6, &[1, 1], "", &[BigEndian::element(9, &v.to_be_bytes())]);
    let field_names = || -> Vec<Vec<u8>> {
        let len = ((4u32 << 16) | 5)
            .to_be_bytes()
            .into_iter()
            .chain(4i32.to_be_bytes())
            .collect();
        vec![len, BigEndian::element(1, b"v\0\0\0")]
    };
    let inner = BigEndian::matrix(2, &[1, 1], "", &[field_names(), vec![scalar(9.0)]].concat());
    let parts = [field_names(), vec![scalar(1.0), scalar(2.0), scalar(3.0), inner]].concat();
    let mut f = BigEndian::new();
    f.0.extend(BigEndian::matrix(2, &[2, 2], "s", &parts));
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("sa.mat");
    std::fs::write(&path, &f.0).unwrap();
    let f = read(&path);
    let MatValue::Struct(s) = f.var("s").unwrap() else {
        panic!()
    };
    let v = |i: usize| match &s.elements[i][0] {
        MatValue::Matrix(m) => m.to_f64()[0],
        MatValue::Struct(t) => 100.0 + t.elements.len() as f64,
        other => panic!("{other:?}"),
    };
    assert_eq!(
        (s.dims.as_slice(), [v(0), v(1), v(2), v(3)]),
        (&[2, 2][..], [1.0, 3.0, 2.0, 101.0])
    );
    let e = f.field("s", "v").unwrap_err().to_string();
    assert!(e.contains("not a 1x1 struct"), "{e}");
}
