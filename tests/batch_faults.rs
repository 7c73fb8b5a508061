//! Batch faults found before or during the work: a full disk stops a batch at
//! once and lists what was written and what was not (exit 1); a read-only output
//! folder, an output path that is a directory and an output that is the input
//! are errors before any work (exit 2), the input untouched.
mod common;
use common::*;
use std::path::{Path, PathBuf};
use std::process::Command;

fn p(path: &Path) -> &str {
    path.to_str().unwrap()
}

/// A 16-bit depth PNG of noise (so that it does not compress away).
fn noisy_png(path: &Path, w: usize, h: usize, seed: u64) {
    let mut x = seed
        .wrapping_mul(6364136223846793005)
        .wrapping_add(1442695040888963407);
    let data = (0..w * h)
        .map(|_| {
            x = x
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((x >> 40) % 60000) as f32 / 1000.0 + 0.001
        })
        .collect();
    let map = p3d_tools::DepthMap::new(w, h, data).unwrap();
    p3d_tools::io::write_depth(path, &map, p3d_tools::io::DepthScale::png(1000.0)).unwrap();
}

/// A tmpfs mounted for the test, unmounted when dropped; `None` (and a note on
/// stderr) where mounting is not permitted (not root, or no CAP_SYS_ADMIN).
struct Mount(PathBuf);

impl Mount {
    fn tmpfs(dir: &Path, options: &str) -> Option<Mount> {
        std::fs::create_dir_all(dir).unwrap();
        let ok = Command::new("mount")
            .args(["-t", "tmpfs", "-o", options, "tmpfs", p(dir)])
            .stderr(std::process::Stdio::null())
            .status()
            .is_ok_and(|s| s.success());
        ok.then(|| Mount(dir.to_path_buf()))
    }
}

impl Drop for Mount {
    fn drop(&mut self) {
        let _ = Command::new("umount").arg(&self.0).status();
    }
}

fn leftovers(dir: &Path) -> Vec<String> {
    let mut out = Vec::new();
    for e in std::fs::read_dir(dir).unwrap() {
        let name = e.unwrap().file_name().to_string_lossy().into_owned();
        if name.starts_with(".p3d-") {
            out.push(name);
        }
    }
    out
}

#[test]
fn a_full_disk_stops_the_batch_and_lists_what_was_and_was_not_written() {
    let tmp = tempfile::tempdir().unwrap();
    let input = tmp.path().join("in");
    std::fs::create_dir_all(&input).unwrap();
    for k in 0..12 {
        noisy_png(&input.join(format!("{k:02}.png")), 64, 64, k);
    }
    // Each output (96 x 96 of noise, ~18 KB) is larger than a third of the disk.
    let Some(mount) = Mount::tmpfs(&tmp.path().join("full"), "size=64k") else {
        eprintln!(
            "skipped: cannot mount a tmpfs here (needs root); the library test batch::tests covers the stop"
        );
        return;
    };
    let out = run(&[
        "resize",
        "--quiet",
        "-j",
        "1",
        "--to",
        "96x96",
        p(&input),
        p(&mount.0),
    ]);
    let err = stderr(&out);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(err.contains("no space left on device"), "{err}");
    let written: Vec<&str> = err.lines().filter(|l| l.starts_with("written: ")).collect();
    let not_written: Vec<&str> = err.lines().filter(|l| l.starts_with("not written: ")).collect();
    assert!(!written.is_empty() && written.len() < 12, "{err}");
    assert_eq!(written.len() + not_written.len(), 12, "{err}");
    // It stopped at once: one item met the full disk, the rest were not tried.
    let tried_and_failed = not_written
        .iter()
        .filter(|l| !l.contains("not attempted"))
        .count();
    assert_eq!(tried_and_failed, 1, "{err}");
    assert!(
        err.contains(&format!("{} not attempted", not_written.len() - 1)),
        "{err}"
    );
    // Every output listed as written is there, whole; no temporary file is left.
    for line in &written {
        let rel = Path::new(line.trim_start_matches("written: "))
            .strip_prefix(&input)
            .unwrap()
            .to_path_buf();
        let map =
            p3d_tools::io::read_depth(&mount.0.join(rel), p3d_tools::io::DepthScale::png(1000.0)).unwrap();
        assert_eq!((map.width(), map.height()), (96, 96));
    }
    assert_eq!(leftovers(&mount.0), Vec::<String>::new());
}

fn snapshot(path: &Path) -> (Vec<u8>, std::time::SystemTime) {
    (
        std::fs::read(path).unwrap(),
        std::fs::metadata(path).unwrap().modified().unwrap(),
    )
}

#[test]
fn a_read_only_output_folder_is_an_error_before_any_work() {
    let tmp = tempfile::tempdir().unwrap();
    let input = tmp.path().join("a.png");
    noisy_png(&input, 8, 6, 1);
    let before = snapshot(&input);
    let ro = tmp.path().join("ro");
    // Root writes through permission bits: a read-only mount where possible.
    let mount = Mount::tmpfs(&ro, "ro,size=64k");
    if mount.is_none() {
        std::fs::create_dir_all(&ro).unwrap();
        let mut perm = std::fs::metadata(&ro).unwrap().permissions();
        std::os::unix::fs::PermissionsExt::set_mode(&mut perm, 0o555);
        std::fs::set_permissions(&ro, perm).unwrap();
        if tempfile::tempfile_in(&ro).is_ok() {
            eprintln!("skipped: cannot make a read-only folder here (root without mount)");
            return;
        }
    }
    for args in [
        vec!["resize", "--quiet", "--to", "4x3", p(&input), p(&ro)],
        vec!["crop", "--quiet", "--crop", "garg", p(&input), p(&ro)],
    ] {
        let out = run(&args);
        let err = stderr(&out);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
        assert!(err.contains("not writable") && err.contains(p(&ro)), "{err}");
        assert!(!err.contains(" written, "), "no work was done: {err}");
    }
    let sub = ro.join("deeper/still");
    let out = run(&[
        "resize",
        "--quiet",
        "--to",
        "4x3",
        p(&input),
        p(&sub.join("b.png")),
    ]);
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
    assert_eq!(snapshot(&input), before);
    drop(mount);
}

#[test]
fn an_output_path_that_is_a_directory_is_an_error_before_any_work() {
    let tmp = tempfile::tempdir().unwrap();
    let (input, output) = (tmp.path().join("in"), tmp.path().join("out"));
    std::fs::create_dir_all(&input).unwrap();
    for k in 0..3 {
        noisy_png(&input.join(format!("{k}.png")), 8, 6, k);
    }
    // The tree's second output would be the folder out/1.png.
    std::fs::create_dir_all(output.join("1.png")).unwrap();
    let out = run(&["resize", "--quiet", "--to", "4x3", p(&input), p(&output)]);
    let err = stderr(&out);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(err.contains("1.png") && err.contains("is a directory"), "{err}");
    assert!(
        !output.join("0.png").exists(),
        "nothing is written before the error"
    );
}

#[test]
fn an_output_that_is_the_input_is_an_error_and_the_input_is_untouched() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("d");
    std::fs::create_dir_all(&dir).unwrap();
    let input = dir.join("a.png");
    noisy_png(&input, 8, 6, 3);
    let before = snapshot(&input);
    let link = tmp.path().join("link.png");
    std::fs::hard_link(&input, &link).unwrap();
    for args in [
        vec![
            "resize",
            "--quiet",
            "--overwrite",
            "--to",
            "4x3",
            p(&input),
            p(&input),
        ],
        vec!["resize", "--quiet", "--to", "4x3", p(&input), p(&input)],
        vec![
            "crop",
            "--quiet",
            "--overwrite",
            "--crop",
            "garg",
            p(&input),
            p(&link),
        ],
        // A tree written over itself.
        vec![
            "resize",
            "--quiet",
            "--overwrite",
            "--to",
            "4x3",
            p(&dir),
            p(&dir),
        ],
    ] {
        let out = run(&args);
        let err = stderr(&out);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
        assert!(err.contains("is the input file"), "{err}");
    }
    assert_eq!(snapshot(&input), before);
    assert_eq!(leftovers(&dir), Vec::<String>::new());
}

/// kill -9, SIGTERM and SIGINT mid-batch: every output that exists is whole (it
/// was renamed into place complete), at most one hidden temporary file per
/// worker is left (`.p3d-*.tmp`, which no reader lists), and a rerun completes
/// the batch, skipping what was finished.
#[test]
fn a_batch_killed_midway_leaves_only_whole_outputs_and_a_rerun_completes() {
    let tmp = tempfile::tempdir().unwrap();
    let input = tmp.path().join("in");
    std::fs::create_dir_all(&input).unwrap();
    let n = 150;
    for k in 0..n {
        noisy_png(&input.join(format!("{k:03}.png")), 64, 64, k);
    }
    for signal in ["KILL", "TERM", "INT"] {
        let output = tmp.path().join(format!("out-{signal}"));
        let resize = [
            "resize",
            "--quiet",
            "-j",
            "2",
            "--to",
            "1024x1024",
            p(&input),
            p(&output),
        ];
        let mut child = Command::new(env!("CARGO_BIN_EXE_p3d-tools"))
            .args(resize)
            .spawn()
            .unwrap();
        let t0 = std::time::Instant::now();
        let count = |d: &Path| std::fs::read_dir(d).map(|r| r.count()).unwrap_or(0);
        while count(&output) < 4 && t0.elapsed().as_secs() < 60 {
            std::thread::sleep(std::time::Duration::from_millis(5));
        }
        let status = Command::new("kill")
            .args([&format!("-{signal}"), &child.id().to_string()])
            .status();
        assert!(status.unwrap().success());
        let code = child.wait().unwrap();
        assert!(
            !code.success(),
            "{signal}: the batch was still running when signalled"
        );
        let mut whole = 0;
        for e in std::fs::read_dir(&output).unwrap() {
            let path = e.unwrap().path();
            let name = path.file_name().unwrap().to_string_lossy().into_owned();
            if name.starts_with(".p3d-") {
                continue;
            }
            let map = p3d_tools::io::read_depth(&path, p3d_tools::io::DepthScale::png(1000.0))
                .unwrap_or_else(|e| panic!("{signal}: a half-written output: {e}"));
            assert_eq!((map.width(), map.height()), (1024, 1024));
            whole += 1;
        }
        assert!(whole < n as usize, "{signal}");
        // kill -9 can leave one hidden temporary file per worker; on TERM and
        // INT the handler deletes them before the process ends.
        let allowed = if signal == "KILL" { 2 } else { 0 };
        assert!(
            leftovers(&output).len() <= allowed,
            "{signal}: {:?}",
            leftovers(&output)
        );
        let out = run(&resize);
        let err = stderr(&out);
        assert_eq!(out.status.code(), Some(0), "{signal}: {err}");
        assert!(
            err.contains(&format!("{} written, {whole} skipped", n as usize - whole)),
            "{signal}: {err}"
        );
    }
}

#[test]
fn eval_and_pointcloud_check_their_output_files_before_any_work() {
    let tmp = tempfile::tempdir().unwrap();
    let gt = fixtures().join("eval/nyu/gt/sync_depth_00000.png");
    let pred_dir = tmp.path().join("pred");
    std::fs::create_dir_all(&pred_dir).unwrap();
    let pred = pred_dir.join("rgb_00000.png");
    std::fs::copy(fixtures().join("eval/nyu/pred/rgb_00000.png"), &pred).unwrap();
    let before = snapshot(&pred);
    let a_dir = tmp.path().join("a_dir");
    std::fs::create_dir_all(&a_dir).unwrap();
    let eval = |extra: &[&str]| {
        let mut args = vec![
            "eval",
            "--quiet",
            "--dataset",
            "nyu",
            "--gt",
            p(&gt),
            "--pred",
            p(&pred),
        ];
        args.extend(extra);
        let out = run(&args);
        (out.status.code(), stderr(&out))
    };
    // The output is the prediction itself: refused, the prediction untouched.
    for flag in ["--json", "--per-image", "--summary", "--report"] {
        let (code, err) = eval(&[flag, p(&pred)]);
        assert_eq!(code, Some(2), "{flag}: {err}");
        assert!(
            err.contains(flag) && err.contains("is the input"),
            "{flag}: {err}"
        );
    }
    assert_eq!(snapshot(&pred), before);
    // An output that is a directory.
    let (code, err) = eval(&["--json", p(&a_dir)]);
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("is a directory"), "{err}");
    // Two flags naming one file.
    let same = tmp.path().join("x.csv");
    let (code, err) = eval(&["--per-image", p(&same), "--summary", p(&same)]);
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("--per-image and --summary both name"), "{err}");
    assert!(!same.exists());
    // A single-frame point cloud onto its own depth file.
    let depth = tmp.path().join("d.png");
    std::fs::copy(&gt, &depth).unwrap();
    let rgb = fixtures().join("inpaint/nyu/rgb_00000.png");
    let d_before = snapshot(&depth);
    let cloud = |out: &Path| {
        let k = "518.86,519.47,325.58,253.74";
        let o = run(&[
            "pointcloud",
            "--rgb",
            p(&rgb),
            "--depth",
            p(&depth),
            "--intrinsics",
            k,
            "--out",
            p(out),
        ]);
        assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
        stderr(&o)
    };
    let err = cloud(&depth);
    assert!(err.contains("is the input"), "{err}");
    assert_eq!(snapshot(&depth), d_before);
    let err = cloud(&a_dir);
    assert!(err.contains("is a directory"), "{err}");
}

#[test]
fn two_processes_writing_one_tree_leave_every_output_whole() {
    let tmp = tempfile::tempdir().unwrap();
    let (input, output, reference) = (
        tmp.path().join("in"),
        tmp.path().join("out"),
        tmp.path().join("ref"),
    );
    std::fs::create_dir_all(&input).unwrap();
    // Large enough that the two runs overlap (each takes ~0.2 s).
    for k in 0..40 {
        noisy_png(&input.join(format!("{k:02}.png")), 320, 240, k);
    }
    let resize = |out: &Path| -> Command {
        let mut c = Command::new(env!("CARGO_BIN_EXE_p3d-tools"));
        c.args([
            "resize",
            "--quiet",
            "--overwrite",
            "-j",
            "1",
            "--to",
            "48x36",
            p(&input),
            p(out),
        ]);
        c
    };
    assert!(resize(&reference).status().unwrap().success());
    // Two writers of the same tree at once, several times over.
    for _ in 0..3 {
        let mut a = resize(&output).spawn().unwrap();
        let mut b = resize(&output).spawn().unwrap();
        assert!(a.wait().unwrap().success() && b.wait().unwrap().success());
        for k in 0..40 {
            let name = format!("{k:02}.png");
            let (ours, theirs) = (
                std::fs::read(output.join(&name)).unwrap(),
                std::fs::read(reference.join(&name)).unwrap(),
            );
            assert!(ours == theirs, "{name} differs from a single writer's output");
        }
        assert!(leftovers(&output).is_empty(), "{:?}", leftovers(&output));
    }
}
