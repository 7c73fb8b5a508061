//! `examples/pipeline/Makefile`, the chain a user drives p3d-tools with, run
//! by make on a copy of the shipped frames: everything builds with -j2, a
//! second run does nothing, touching one input rebuilds only what depends on
//! it, a failing step leaves no target and stops make, and `make -n` prints
//! plain commands.
mod common;
use common::*;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::time::{Duration, SystemTime};

const INPUTS: [&str; 5] = [
    "inpaint/nyu/raw_depth_00000.png",
    "inpaint/nyu/rgb_00000.png",
    "eval/nyu/pred/rgb_00000.png",
    "eval/kitti/gt/0000000005.png",
    "eval/kitti/pred_kb/0000000005.png",
];

const TARGETS: [&str; 8] = [
    "nyu/filled/00000.png",
    "nyu/eigen/00000.png",
    "nyu/eval.json",
    "nyu/per_image.csv",
    "nyu/scenes.parquet",
    "nyu/rgb/00000.png",
    "nyu/strips/00000.png",
    "kitti/eval.json",
];

/// A copy of the pipeline and its inputs: ROOT/examples/pipeline, ROOT/fixtures.
fn setup() -> (tempfile::TempDir, PathBuf) {
    let root = tempfile::tempdir().unwrap();
    let pipeline = root.path().join("examples/pipeline");
    std::fs::create_dir_all(&pipeline).unwrap();
    std::fs::copy(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("examples/pipeline/Makefile"),
        pipeline.join("Makefile"),
    )
    .unwrap();
    for rel in INPUTS {
        let to = root.path().join("fixtures").join(rel);
        std::fs::create_dir_all(to.parent().unwrap()).unwrap();
        std::fs::copy(fixtures().join(rel), &to).unwrap();
    }
    (root, pipeline)
}

fn make(dir: &Path, args: &[&str]) -> Output {
    Command::new("make")
        .arg("-C")
        .arg(dir)
        .arg(format!("P3D={}", env!("CARGO_BIN_EXE_p3d-tools")))
        .args(args)
        .output()
        .expect("make runs (build-essential, from make deps)")
}

fn mtimes(out: &Path) -> BTreeMap<&'static str, SystemTime> {
    TARGETS
        .iter()
        .map(|t| {
            (
                *t,
                std::fs::metadata(out.join(t))
                    .unwrap_or_else(|_| panic!("{t} was not built"))
                    .modified()
                    .unwrap(),
            )
        })
        .collect()
}

/// `touch` after a pause: the file is newer than every target built so far
/// (make compares nanosecond mtimes; the file system's clock ticks in ms).
fn touch(path: &Path) {
    std::thread::sleep(Duration::from_millis(50));
    let f = std::fs::File::options().write(true).open(path).unwrap();
    f.set_modified(SystemTime::now()).unwrap();
    std::thread::sleep(Duration::from_millis(50));
}

#[test]
fn the_pipeline_builds_once_and_rebuilds_only_what_changed() {
    let (root, pipeline) = setup();
    let out = pipeline.join("out");

    // make -n: the plain commands, nothing run.
    let dry = make(&pipeline, &["-n"]);
    assert!(dry.status.success(), "{}", stderr(&dry));
    let plan = stdout(&dry);
    assert!(
        plan.contains(" inpaint --depth ../../fixtures/inpaint/nyu/raw_depth_00000.png"),
        "{plan}"
    );
    assert!(
        plan.contains(" eval --quiet --dataset kitti --split garg"),
        "{plan}"
    );
    assert!(
        !plan.contains("$(") && !plan.contains("$<") && !plan.contains("$@"),
        "{plan}"
    );
    assert!(!out.exists(), "make -n ran nothing");

    let first = make(&pipeline, &["-j2"]);
    assert!(first.status.success(), "{}\n{}", stdout(&first), stderr(&first));
    let before = mtimes(&out);
    let again = make(&pipeline, &[]);
    assert!(again.status.success());
    assert!(
        stdout(&again).contains("Nothing to be done for 'all'"),
        "{}",
        stdout(&again)
    );
    assert_eq!(mtimes(&out), before, "a second make rebuilt something");

    // The KITTI prediction changed: only the KITTI result is rebuilt.
    touch(&root.path().join("fixtures/eval/kitti/pred_kb/0000000005.png"));
    let kitti = make(&pipeline, &[]);
    assert!(kitti.status.success());
    let after = mtimes(&out);
    for t in TARGETS {
        assert_eq!(after[t] != before[t], t == "kitti/eval.json", "{t}");
    }
    // The NYU prediction changed: its eval and strip, not the fill or the crop.
    touch(&root.path().join("fixtures/eval/nyu/pred/rgb_00000.png"));
    assert!(make(&pipeline, &[]).status.success());
    let nyu = mtimes(&out);
    for t in TARGETS {
        let rebuilt = [
            "nyu/eval.json",
            "nyu/per_image.csv",
            "nyu/scenes.parquet",
            "nyu/strips/00000.png",
        ]
        .contains(&t);
        assert_eq!(nyu[t] != after[t], rebuilt, "{t}");
    }
}

#[test]
fn a_failing_step_leaves_no_target_and_the_next_make_retries() {
    let (root, pipeline) = setup();
    let raw = root.path().join("fixtures/inpaint/nyu/raw_depth_00000.png");
    let good = std::fs::read(&raw).unwrap();
    std::fs::write(&raw, b"not a PNG").unwrap();
    let failed = make(&pipeline, &[]);
    assert_eq!(failed.status.code(), Some(2), "make stops with an error");
    let err = stderr(&failed);
    // make names the step and the command's own exit status (2: unreadable input).
    assert!(
        err.contains("raw_depth_00000.png") && err.contains("] Error 2"),
        "{err}"
    );
    assert!(
        !pipeline.join("out/nyu/filled/00000.png").exists(),
        "no half-made target"
    );
    let leftovers: Vec<_> = walk(&pipeline.join("out"))
        .into_iter()
        .filter(|p| p.to_string_lossy().ends_with(".tmp"))
        .collect();
    assert!(leftovers.is_empty(), "{leftovers:?}");
    // The input is mended: make retries the step and finishes.
    std::fs::write(&raw, good).unwrap();
    let mended = make(&pipeline, &[]);
    assert!(mended.status.success(), "{}", stderr(&mended));
    mtimes(&pipeline.join("out"));
}

fn walk(dir: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    if let Ok(entries) = std::fs::read_dir(dir) {
        for e in entries.flatten() {
            let p = e.path();
            if p.is_dir() {
                out.extend(walk(&p));
            } else {
                out.push(p);
            }
        }
    }
    out
}
