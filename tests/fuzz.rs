//! The fuzz regression corpus and a quick sweep (`make test`); the long runs are
//! `make fuzz` (examples/fuzz.rs). Every file under `fixtures/fuzz/<target>/` is an
//! input that once crashed, hung or aborted a reader: each must now give an
//! error (or a result), not a panic. The quick sweep runs every target's
//! iterations k * step, spread over the first 10^6 of `make fuzz`.
#[path = "../fuzz/harness.rs"]
mod harness;

fn check(name: &str) {
    let t = harness::target(name).unwrap();
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    (t.setup)(dir);
    let seeds = (t.seeds)(dir);
    let mut failures = Vec::new();
    // A seed that does not read would fuzz only the first error path.
    for (k, seed) in seeds.iter().enumerate() {
        assert_eq!(
            harness::run_one(&t, dir, seed),
            Ok(true),
            "{name}: seed {k} does not read"
        );
    }
    for case in harness::corpus(name) {
        let data = std::fs::read(&case).unwrap();
        if let Err(msg) = harness::run_one(&t, dir, &data) {
            failures.push(format!("{}: {msg}", case.display()));
        }
    }
    let step = (1_000_000 / t.quick).max(1);
    for k in 0..t.quick {
        let i = k * step;
        let data = harness::input(&seeds, i);
        if let Err(msg) = harness::run_one(&t, dir, &data) {
            failures.push(format!("iteration {i}: {msg}"));
        }
    }
    assert!(
        failures.is_empty(),
        "{name}: {} panics:\n{}",
        failures.len(),
        failures.join("\n")
    );
}

macro_rules! targets {
    ($($name:ident),* $(,)?) => {
        $(#[test] fn $name() { check(stringify!($name)); })*
        #[test]
        fn every_target_has_a_test() {
            let tested = [$(stringify!($name)),*];
            for t in harness::targets() {
                assert!(tested.contains(&t.name), "{} has no test", t.name);
            }
        }
    };
}

targets!(
    png16,
    png_rgb,
    kitti_submission,
    jpeg,
    npy,
    pfm,
    exr,
    safetensors,
    torch_zip,
    split_list,
    manifest_csv,
    eth3d_raw,
    eth3d_colmap,
    sunrgbd,
    scannet,
    diode,
    ibims_mat,
    nyu_mat,
    pnm,
    raw_listing,
    raw_zip,
    // KITTI raw (issue 37)
    npz,
    numpy_pickle,
    // Past one machine (issue 35)
    score_state,
    per_image_csv,
);
