//! Checkpoint reading, strict loading and input errors.

use std::path::PathBuf;

use p3d_core::weights::{self, check_state_dict, schema, testweights_v1};
use p3d_core::{Backbone, DType, Device, P3Depth, P3DepthConfig, P3dError, StateDict, Tensor, VarBuilder};

fn fixture(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../fixtures/model")
        .join(name)
}

fn assert_same(a: &Tensor, b: &Tensor, key: &str) {
    assert_eq!(a.dims(), b.dims(), "{key}: shape");
    assert_eq!(a.dtype(), b.dtype(), "{key}: dtype");
    let (a, b) = (
        a.to_dtype(DType::F64).unwrap().flatten_all().unwrap(),
        b.to_dtype(DType::F64).unwrap().flatten_all().unwrap(),
    );
    assert_eq!(
        a.to_vec1::<f64>().unwrap(),
        b.to_vec1::<f64>().unwrap(),
        "{key}: values"
    );
}

#[test]
fn lightning_checkpoint_loads_as_expected() {
    let sd = weights::read_state_dict(fixture("lightning_like.ckpt")).unwrap();
    let expected =
        candle_core::safetensors::load(fixture("lightning_like.expected.safetensors"), &Device::Cpu).unwrap();
    let mut got: Vec<&String> = sd.keys().collect();
    let mut want: Vec<&String> = expected.keys().collect();
    got.sort();
    want.sort();
    assert_eq!(got, want);
    for (k, v) in &expected {
        assert_same(&sd[k], v, k);
    }
    // Canonical form: prefix stripped, coords and num_batches_tracked dropped.
    let c = weights::canonicalize(sd);
    assert!(c.contains_key("encoder.conv1.weight"));
    assert!(c.contains_key("test.non_contiguous"));
    assert!(!c
        .keys()
        .any(|k| k == "coords" || k.contains("num_batches_tracked")));
}

/// Loads `path` and compares it with `expected` (keys, shapes, dtypes, values).
fn assert_loads_as(path: &std::path::Path, expected: &std::collections::HashMap<String, Tensor>) {
    let sd = weights::read_state_dict(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let mut got: Vec<&String> = sd.keys().collect();
    let mut want: Vec<&String> = expected.keys().collect();
    got.sort();
    want.sort();
    assert_eq!(got, want, "{}", path.display());
    for (k, v) in expected {
        assert_same(&sd[k], v, k);
    }
}

#[test]
fn a_training_checkpoint_with_a_21_character_name_loads() {
    // torch.save names the archive folder after the file stem; with 21 characters the first
    // directory header is as long as the zip64 records before the end record (76 bytes),
    // which the zip crate's offset detection mistakes for the directory's start.
    let expected = candle_core::safetensors::load(
        fixture("trained_with_adam_e24.expected.safetensors"),
        &Device::Cpu,
    )
    .unwrap();
    assert_loads_as(&fixture("trained_with_adam_e24.ckpt"), &expected);
    let file = weights::WeightsFile::open(fixture("trained_with_adam_e24.ckpt")).unwrap();
    assert_eq!(file.keys().count(), expected.len());
}

/// The storage entries (`<stem>/data/<key>`) of a torch zip: name, data offset, length.
fn zip_storages(bytes: &[u8]) -> Vec<(String, usize, usize)> {
    let offset_0 = zip::read::Config {
        archive_offset: zip::read::ArchiveOffset::Known(0),
    };
    let mut zip = zip::ZipArchive::with_config(offset_0, std::io::Cursor::new(bytes)).unwrap();
    (0..zip.len())
        .filter_map(|i| {
            let e = zip.by_index_raw(i).unwrap();
            let name = e.name().unwrap().into_owned();
            name.contains("/data/").then(|| {
                (
                    name,
                    e.data_start().unwrap() as usize,
                    e.compressed_size() as usize,
                )
            })
        })
        .collect()
}

#[test]
fn only_the_state_dicts_storages_are_read() {
    // A training checkpoint also holds the optimizer state (Adam: twice the weights), which
    // inference never needs. Damage each storage in turn: the state dict's are reported
    // (CRC), the optimizer state's leave the load unchanged.
    let bytes = std::fs::read(fixture("trained_with_adam_e24.ckpt")).unwrap();
    let expected = candle_core::safetensors::load(
        fixture("trained_with_adam_e24.expected.safetensors"),
        &Device::Cpu,
    )
    .unwrap();
    let dir = std::env::temp_dir().join(format!("p3d-core-adam-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let p = dir.join("trained_with_adam_e24.ckpt");
    let (mut reported, mut ignored) = (0, 0);
    for (name, start, len) in zip_storages(&bytes) {
        let mut damaged = bytes.clone();
        damaged[start + len / 2] ^= 0x40;
        std::fs::write(&p, &damaged).unwrap();
        match weights::read_state_dict(&p) {
            Ok(_) => {
                assert_loads_as(&p, &expected);
                ignored += 1;
            }
            Err(e) => {
                let msg = e.to_string();
                assert!(matches!(e, P3dError::WeightsFile { .. }), "{msg}");
                assert!(msg.contains("CRC mismatch") && msg.contains(&name), "{msg}");
                assert!(msg.contains(&p.display().to_string()), "{msg}");
                reported += 1;
            }
        }
    }
    // One storage per state-dict tensor; 5 parameters x (step, exp_avg, exp_avg_sq).
    assert_eq!(reported, expected.len());
    assert_eq!(ignored, 15);
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn a_mapped_weights_file_gives_the_same_tensors() {
    // Shapes come from the index, before anything is read; the tensors, copied out of the
    // mapping (column-major and offset storages included), equal the expected ones.
    for name in ["lightning_like.ckpt", "plain_state_dict.pth"] {
        let expected_name = name
            .replace(".ckpt", ".expected.safetensors")
            .replace(".pth", ".expected.safetensors");
        let expected = candle_core::safetensors::load(fixture(&expected_name), &Device::Cpu).unwrap();
        let file = weights::WeightsFile::open(fixture(name)).unwrap();
        let mut keys: Vec<&str> = file.keys().collect();
        let mut want: Vec<&str> = expected.keys().map(String::as_str).collect();
        keys.sort();
        want.sort();
        assert_eq!(keys, want, "{name}");
        for (k, v) in &expected {
            assert_eq!(file.shape(k), Some(v.dims()), "{name}: {k}");
        }
        let sd = file.into_state_dict().unwrap();
        for (k, v) in &expected {
            assert_same(&sd[k], v, k);
        }
    }
    let err = weights::WeightsFile::open(fixture("does-not-exist.safetensors"))
        .err()
        .expect("must fail")
        .to_string();
    assert!(err.contains("does-not-exist.safetensors"), "{err}");
}

#[test]
fn convert_checkpoint_roundtrip() {
    let dir = std::env::temp_dir().join(format!("p3d-core-test-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let out = dir.join("converted.safetensors");
    let n = weights::convert_checkpoint(fixture("lightning_like.ckpt"), &out).unwrap();
    let back = weights::read_state_dict(&out).unwrap();
    assert_eq!(n, back.len());
    let expected =
        candle_core::safetensors::load(fixture("lightning_like.expected.safetensors"), &Device::Cpu).unwrap();
    assert_same(
        &back["test.non_contiguous"],
        &expected["test.non_contiguous"],
        "nc",
    );
    assert_same(
        &back["encoder.conv1.weight"],
        &expected["net.encoder.conv1.weight"],
        "w",
    );
    std::fs::remove_dir_all(&dir).ok();
}

fn truncated_copy(name: &str, keep: f64) -> PathBuf {
    let bytes = std::fs::read(fixture(name)).unwrap();
    let dir = std::env::temp_dir().join(format!("p3d-core-trunc-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let p = dir.join(format!("{keep}-{name}"));
    std::fs::write(&p, &bytes[..(bytes.len() as f64 * keep) as usize]).unwrap();
    p
}

#[test]
fn truncated_files_give_clear_errors() {
    for (name, keep) in [
        ("lightning_like.ckpt", 0.5),
        ("lightning_like.ckpt", 0.99),
        ("lightning_like.expected.safetensors", 0.5),
        ("lightning_like.expected.safetensors", 0.0001),
    ] {
        let p = truncated_copy(name, keep);
        let err = weights::read_state_dict(&p).unwrap_err();
        let msg = err.to_string();
        assert!(matches!(err, P3dError::WeightsFile { .. }), "{msg}");
        assert!(msg.contains("truncated"), "{name} {keep}: {msg}");
        assert!(msg.contains(&p.display().to_string()), "{msg}");
        // The mapped reader behind load_model checks the structure when it opens the
        // file, before any layer is built.
        let err = weights::WeightsFile::open(&p)
            .err()
            .expect("truncated file opened");
        let msg = err.to_string();
        assert!(matches!(err, P3dError::WeightsFile { .. }), "{msg}");
        assert!(
            msg.contains("truncated") && msg.contains(&p.display().to_string()),
            "{msg}"
        );
        // The copies go with the test (they used to pile up in /tmp, one folder a run).
        std::fs::remove_dir_all(p.parent().expect("a folder")).ok();
    }
    let err = weights::read_state_dict(fixture("does-not-exist.pth")).unwrap_err();
    assert!(matches!(err, P3dError::WeightsFile { .. }));
}

/// A cheap full-architecture state dict: zeros for convolutions, identity BatchNorms.
fn zero_weights(cfg: &P3DepthConfig) -> StateDict {
    schema(cfg)
        .into_iter()
        .map(|p| {
            let t =
                if p.key.ends_with("running_var") || (p.kind.is_batchnorm() && p.key.ends_with(".weight")) {
                    Tensor::ones(p.shape.as_slice(), DType::F32, &Device::Cpu)
                } else {
                    Tensor::zeros(p.shape.as_slice(), DType::F32, &Device::Cpu)
                }
                .unwrap();
            (format!("net.{}", p.key), t)
        })
        .collect()
}

#[test]
fn wrong_architecture_is_reported() {
    let cfg = P3DepthConfig::nyu();
    // ResNet-50 weights into a ResNet-101 model: missing blocks, named.
    let r50 = P3DepthConfig {
        backbone: Backbone::ResNet50,
        ..cfg.clone()
    };
    let sd = weights::canonicalize(zero_weights(&r50));
    let err = check_state_dict(&sd, &cfg).unwrap_err().to_string();
    assert!(err.contains("missing key(s)"), "{err}");
    assert!(err.contains("encoder.layer3.6.conv1.weight"), "{err}");

    // No multiscale adjustment: the depth head's first conv changes shape, lpg keys vanish.
    let no_ms = P3DepthConfig {
        multiscale_adjustment: false,
        ..cfg.clone()
    };
    let err = P3Depth::from_state_dict(zero_weights(&no_ms), &cfg, &Device::Cpu)
        .err()
        .expect("must fail")
        .to_string();
    assert!(err.contains("decoder.outconv_depth.adapt_conv.0.weight"), "{err}");
    assert!(
        err.contains("[128, 256, 3, 3]") && err.contains("[130, 260, 3, 3]"),
        "{err}"
    );
    assert!(err.contains("decoder.lpg5.reduce_feat.weight"), "{err}");

    // Unexpected keys are listed too.
    let mut sd = zero_weights(&cfg);
    sd.insert(
        "net.decoder.extra.weight".into(),
        Tensor::zeros(3, DType::F32, &Device::Cpu).unwrap(),
    );
    let err = P3Depth::from_state_dict(sd, &cfg, &Device::Cpu)
        .err()
        .unwrap()
        .to_string();
    assert!(err.contains("unexpected key(s): decoder.extra.weight"), "{err}");

    // The VarBuilder constructor names the key on a shape mismatch as well.
    let mut sd = weights::canonicalize(zero_weights(&cfg));
    sd.insert(
        "encoder.layer2.0.conv2.weight".into(),
        Tensor::zeros((128, 128, 1, 1), DType::F32, &Device::Cpu).unwrap(),
    );
    let vb = VarBuilder::from_tensors(sd, DType::F32, &Device::Cpu);
    let err = P3Depth::new(vb, &cfg).err().unwrap().to_string();
    assert!(err.contains("encoder.layer2.0.conv2.weight"), "{err}");
}

#[test]
fn prefixes_are_accepted() {
    let cfg = P3DepthConfig::nyu();
    for prefix in ["", "net.", "module.", "module.net."] {
        let sd: StateDict = zero_weights(&cfg)
            .into_iter()
            .map(|(k, v)| (format!("{prefix}{}", k.strip_prefix("net.").unwrap()), v))
            .chain([
                (
                    format!("{prefix}coords"),
                    Tensor::zeros((2, 4, 4, 2), DType::F32, &Device::Cpu).unwrap(),
                ),
                (
                    format!("{prefix}encoder.bn1.num_batches_tracked"),
                    Tensor::zeros((), DType::I64, &Device::Cpu).unwrap(),
                ),
            ])
            .collect();
        P3Depth::from_state_dict(sd, &cfg, &Device::Cpu).unwrap_or_else(|e| panic!("{prefix}: {e}"));
    }
}

#[test]
fn too_small_and_malformed_inputs() {
    let cfg = P3DepthConfig {
        backbone: Backbone::ResNet50,
        ..P3DepthConfig::nyu()
    };
    let m = P3Depth::from_state_dict(zero_weights(&cfg), &cfg, &Device::Cpu).unwrap();
    let x = Tensor::zeros((1, 3, 24, 64), DType::F32, &Device::Cpu).unwrap();
    match m.forward(&x) {
        Err(P3dError::ImageTooSmall { h: 24, w: 64, min }) => assert_eq!(min, 32),
        other => panic!("expected ImageTooSmall, got {:?}", other.map(|_| ())),
    }
    let x = Tensor::zeros((1, 4, 64, 64), DType::F32, &Device::Cpu).unwrap();
    assert!(matches!(m.forward(&x), Err(P3dError::Input(_))));
    let err = p3d_core::preprocess_rgb8(&[0u8; 3 * 16 * 16], 16, 16, &Device::Cpu).unwrap_err();
    assert!(matches!(err, P3dError::ImageTooSmall { .. }));
    // The smallest accepted size runs.
    let x = Tensor::zeros((1, 3, 32, 32), DType::F32, &Device::Cpu).unwrap();
    let out = m.forward(&x).unwrap();
    assert_eq!(out.depth_final.dims(), &[1, 1, 32, 32]);
}

#[test]
fn testweights_need_the_batchnorm_tensors() {
    let err = testweights_v1(&P3DepthConfig::nyu(), &StateDict::new())
        .unwrap_err()
        .to_string();
    assert!(err.contains("encoder.bn1.running_var"), "{err}");
}

#[test]
fn plain_torch_save_state_dict_loads() {
    // torch.save(OrderedDict) with `module.net.` keys, an offset view into a shared
    // storage, a transposed tensor, f64/i64 tensors and a 0-d counter.
    let sd = weights::read_state_dict(fixture("plain_state_dict.pth")).unwrap();
    let expected =
        candle_core::safetensors::load(fixture("plain_state_dict.expected.safetensors"), &Device::Cpu)
            .unwrap();
    assert_eq!(sd.len(), expected.len());
    for (k, v) in &expected {
        assert_same(&sd[k], v, k);
    }
    let c = weights::canonicalize(sd);
    assert!(c.contains_key("encoder.conv1.weight") && c.contains_key("transposed"));
    assert!(!c.contains_key("encoder.bn1.num_batches_tracked"));
}

#[test]
fn architecture_is_inferred_from_keys() {
    let base = P3DepthConfig::nyu();
    for (backbone, ms) in [
        (Backbone::ResNet50, true),
        (Backbone::ResNet152, false),
        (Backbone::ResNet101, true),
    ] {
        let cfg = P3DepthConfig {
            backbone,
            multiscale_adjustment: ms,
            ..base.clone()
        };
        let sd = weights::canonicalize(zero_weights(&cfg));
        assert_eq!(weights::infer_architecture(&sd, &base), cfg);
    }
}

#[test]
fn model_is_send_and_sync() {
    fn check<T: Send + Sync>() {}
    check::<P3Depth>();
    check::<p3d_core::P3DepthOutput>();
}

#[test]
fn output_helpers() {
    let t = Tensor::from_vec(vec![1f32, 2., 3., 4., 5., 6.], (1, 1, 3, 2), &Device::Cpu).unwrap();
    let (h, w, v) = p3d_core::map_to_vec(&t).unwrap();
    assert_eq!((h, w, v), (3, 2, vec![1., 2., 3., 4., 5., 6.]));
    let o = Tensor::from_vec(vec![1f32, -1., 2., -2.], (1, 1, 2, 2), &Device::Cpu).unwrap();
    let (h, w, dx, dy) = p3d_core::offsets_to_vecs(&o).unwrap();
    assert_eq!((h, w, dx, dy), (1, 2, vec![1., 2.], vec![-1., -2.]));
}

/// A `.pth` whose pickle calls `os.system` (GLOBAL + REDUCE): the reader
/// interprets pickles for tensors only and never imports or calls anything, so
/// this is an error and the command does not run.
#[test]
fn a_pickle_that_tries_to_run_code_is_refused_and_runs_nothing() {
    use std::io::Write;
    let dir = std::env::temp_dir().join(format!("p3d-evil-pickle-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let marker = dir.join("pwned");
    let cmd = format!("touch {}", marker.display());
    let mut pkl = vec![0x80, 2]; // PROTO 2
    pkl.extend_from_slice(b"cos\nsystem\n"); // GLOBAL os.system
    pkl.push(b'X'); // BINUNICODE
    pkl.extend_from_slice(&(cmd.len() as u32).to_le_bytes());
    pkl.extend_from_slice(cmd.as_bytes());
    pkl.extend_from_slice(&[0x85, b'R', b'.']); // TUPLE1 REDUCE STOP
    let path = dir.join("evil.pth");
    let mut zip = zip::ZipWriter::new(std::fs::File::create(&path).unwrap());
    let opts = zip::write::SimpleFileOptions::default().compression_method(zip::CompressionMethod::Stored);
    zip.start_file("evil/data.pkl", opts).unwrap();
    zip.write_all(&pkl).unwrap();
    zip.start_file("evil/version", opts).unwrap();
    zip.write_all(b"3\n").unwrap();
    zip.finish().unwrap();
    let err = weights::read_state_dict(&path)
        .expect_err("must refuse")
        .to_string();
    assert!(err.contains("evil.pth"), "{err}");
    assert!(!marker.exists(), "the pickle ran a command");
    std::fs::remove_dir_all(&dir).ok();
}
