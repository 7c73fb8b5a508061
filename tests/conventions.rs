//! The Unix conventions every command keeps: exit statuses scripts can trust
//! (0 done, 1 some items failed, 2 bad arguments or unreadable input, 130/143
//! interrupted), `-` for standard input and output, progress lines instead of
//! bars off a terminal, shell completions and man pages.
mod common;
use common::*;
use p3d_tools::io::{write_depth, DepthScale};
use p3d_tools::DepthMap;
use std::path::Path;
use std::process::{Command, Stdio};

const MM: DepthScale = DepthScale {
    png: 1000.0,
    float: 1.0,
};

fn p(path: &Path) -> &str {
    path.to_str().unwrap()
}

fn small_maps(dir: &Path, n: usize) {
    for i in 0..n {
        let map = DepthMap::new(32, 24, vec![1.0 + i as f32 * 0.01; 32 * 24]).unwrap();
        write_depth(&dir.join(format!("{i:05}.png")), &map, MM).unwrap();
    }
}

fn code(args: &[&str]) -> Option<i32> {
    run(args).status.code()
}

#[test]
fn every_command_exits_2_on_bad_arguments_and_missing_input() {
    let commands: [&[&str]; 17] = [
        &["eval"],
        &["compare"],
        &["inpaint"],
        &["nyu", "extract"],
        &["resize"],
        &["crop"],
        &["infer"],
        &["convert-checkpoint"],
        &["adapt", "scannet"],
        &["adapt", "ibims"],
        &["pointcloud"],
        &["viz", "depth"],
        &["viz", "strip"],
        &["viz", "edges"],
        &["kitti-submission"],
        &["completions"],
        &["man"],
    ];
    for cmd in commands {
        let mut args = cmd.to_vec();
        args.push("--no-such-flag");
        assert_eq!(code(&args), Some(2), "{cmd:?} --no-such-flag");
    }
    let missing = "/nonexistent/input.png";
    let cases: [&[&str]; 11] = [
        &["eval", "--dataset", "nyu", "--gt", missing, "--pred", missing],
        &[
            "compare",
            "--dataset",
            "nyu",
            "--gt",
            missing,
            "--pred",
            missing,
            "--pred",
            missing,
        ],
        &[
            "inpaint",
            "--rgb",
            missing,
            "--depth",
            missing,
            "--out",
            "/tmp/p3d-never.png",
        ],
        &[
            "nyu",
            "extract",
            "/nonexistent/labeled.mat",
            "--out",
            "/tmp/p3d-never",
        ],
        &["resize", "--to", "640x480", missing, "/tmp/p3d-never.png"],
        &["crop", "--crop", "kb", missing, "/tmp/p3d-never.png"],
        &[
            "infer",
            "--checkpoint",
            "/nonexistent/w.safetensors",
            "--input",
            missing,
            "--out",
            "/tmp/p3d-never.npy",
        ],
        &[
            "convert-checkpoint",
            "/nonexistent/w.ckpt",
            "/tmp/p3d-never.safetensors",
        ],
        &[
            "pointcloud",
            "--depth",
            missing,
            "--rgb",
            missing,
            "--intrinsics",
            "518,518,320,240",
            "--out",
            "/tmp/p3d-never.ply",
        ],
        &["viz", "depth", missing, "/tmp/p3d-never.png"],
        &[
            "kitti-submission",
            "/nonexistent/pred",
            "--out",
            "/tmp/p3d-never.zip",
        ],
    ];
    for args in cases {
        let o = run(args);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {}", stderr(&o));
        assert!(
            stderr(&o).contains("/nonexistent/"),
            "{args:?} names the input: {}",
            stderr(&o)
        );
    }
}

#[test]
fn batches_exit_0_when_done_and_1_when_some_items_failed() {
    let dir = tempfile::tempdir().unwrap();
    let (input, out) = (dir.path().join("in"), dir.path().join("out"));
    small_maps(&input, 3);
    assert_eq!(
        code(&["crop", "--quiet", "--crop", "none", p(&input), p(&out)]),
        Some(0)
    );
    std::fs::write(input.join("00001.png"), b"broken").unwrap();
    let o = run(&[
        "crop",
        "--quiet",
        "--overwrite",
        "--crop",
        "none",
        p(&input),
        p(&out),
    ]);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    assert!(stderr(&o).contains("00001.png"), "{}", stderr(&o));
    // eval: one pair without a prediction.
    let (gt, pred) = (dir.path().join("gt"), dir.path().join("pred"));
    small_maps(&gt, 3);
    small_maps(&pred, 2);
    let base = [
        "eval",
        "--quiet",
        "--dataset",
        "generic",
        "--crop",
        "none",
        "--min-depth",
        "0.1",
        "--max-depth",
        "10",
    ];
    let mut args = base.to_vec();
    args.extend(["--gt", p(&gt), "--pred", p(&pred)]);
    assert_eq!(code(&args), Some(1));
    let at = args.len() - 3;
    args[at] = p(&pred);
    args.push("--json");
    args.push("-");
    assert_eq!(code(&args), Some(0), "pred against itself");
}

#[test]
fn an_interrupted_batch_ends_by_the_signal_and_leaves_no_partial_file() {
    use std::os::unix::process::ExitStatusExt;
    let dir = tempfile::tempdir().unwrap();
    let (input, out) = (dir.path().join("in"), dir.path().join("out"));
    // A batch of full-size fills: seconds of work.
    std::fs::create_dir_all(&input).unwrap();
    for i in 0..40 {
        for (name, from) in [("rgb", "rgb_00000.png"), ("raw", "raw_depth_00000.png")] {
            std::fs::copy(
                fixtures().join("inpaint/nyu").join(from),
                input.join(format!("{name}_{i:05}.png")),
            )
            .unwrap();
        }
    }
    let list = dir.path().join("list.txt");
    let lines: String = (0..40)
        .map(|i| format!("rgb_{i:05}.png raw_{i:05}.png 518.8579\n"))
        .collect();
    std::fs::write(&list, lines).unwrap();
    for (signal, number, shell_status) in [("-INT", 2, 130), ("-TERM", 15, 143)] {
        let child = Command::new(env!("CARGO_BIN_EXE_p3d-tools"))
            .args([
                "inpaint",
                "--quiet",
                "-j",
                "1",
                "--list",
                p(&list),
                "--root",
                p(&input),
                "--out-dir",
                p(&out),
            ])
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        std::thread::sleep(std::time::Duration::from_millis(800));
        let killed = Command::new("kill")
            .args([signal, &child.id().to_string()])
            .status()
            .unwrap();
        assert!(killed.success());
        let status = child.wait_with_output().unwrap().status;
        // Ended by the signal: a shell or make reports 128 + n.
        assert_eq!(
            status.signal(),
            Some(number),
            "{signal}: {status:?} (a shell shows {shell_status})"
        );
        let tmp: Vec<_> = std::fs::read_dir(&out)
            .map(|d| {
                d.flatten()
                    .map(|e| e.file_name().to_string_lossy().into_owned())
                    .filter(|n| n.ends_with(".tmp"))
                    .collect()
            })
            .unwrap_or_default();
        assert!(tmp.is_empty(), "{signal}: temporary files left: {tmp:?}");
    }
}

#[test]
fn dash_reads_lists_from_stdin_and_writes_csv_to_stdout() {
    let dir = tempfile::tempdir().unwrap();
    let (gt, pred) = (dir.path().join("gt"), dir.path().join("pred"));
    small_maps(&gt, 3);
    small_maps(&pred, 3);
    let args = [
        "eval",
        "--dataset",
        "generic",
        "--crop",
        "none",
        "--min-depth",
        "0.1",
        "--max-depth",
        "10",
        "--pairs",
        "-",
        "--gt",
        p(&gt),
        "--pred",
        p(&pred),
        "--per-image",
        "-",
    ];
    let o = run_with_stdin(
        &args,
        b"00000.png 00000.png 518.8579\n00002.png 00002.png 518.8579\n",
    );
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let csv = stdout(&o);
    assert!(csv.starts_with("id,protocol,valid_pixels,abs_rel"), "{csv}");
    assert_eq!(csv.lines().count(), 3, "{csv}");
    // The people's table went to stderr, since stdout carried the CSV.
    assert!(
        stderr(&o).contains("abs_rel") && stderr(&o).contains("p3depth"),
        "{}",
        stderr(&o)
    );
    // Both data streams on stdout at once is refused.
    let o = run(&[
        "eval",
        "--dataset",
        "nyu",
        "--gt",
        p(&gt),
        "--pred",
        p(&pred),
        "--json",
        "-",
        "--per-image",
        "-",
    ]);
    assert_eq!(o.status.code(), Some(2));
}

#[test]
fn off_a_terminal_progress_is_a_line_per_tenth_and_quiet_silences_it() {
    let dir = tempfile::tempdir().unwrap();
    let (input, out) = (dir.path().join("in"), dir.path().join("out"));
    small_maps(&input, 40);
    let o = run(&["crop", "--crop", "none", p(&input), p(&out)]);
    assert_eq!(o.status.code(), Some(0));
    let err = stderr(&o);
    let lines: Vec<&str> = err
        .lines()
        .filter(|l| l.starts_with("crop: ") && l.contains('%'))
        .collect();
    assert_eq!(lines.len(), 10, "{err}");
    assert_eq!(lines[9], "crop: 100% (40/40)");
    assert!(!err.contains('\u{1b}'), "no escape codes in a log");
    let o = run(&[
        "crop",
        "--quiet",
        "--overwrite",
        "--crop",
        "none",
        p(&input),
        p(&out),
    ]);
    assert!(!stderr(&o).contains('%'), "{}", stderr(&o));
}

#[test]
fn completions_source_in_bash_and_man_pages_render() {
    let o = run(&["completions", "bash"]);
    assert_eq!(o.status.code(), Some(0));
    let dir = tempfile::tempdir().unwrap();
    let script = dir.path().join("p3d-tools.bash");
    std::fs::write(&script, &o.stdout).unwrap();
    let check = Command::new("bash")
        .arg("-c")
        .arg(format!("source {} && complete -p p3d-tools", script.display()))
        .output()
        .unwrap();
    assert!(check.status.success(), "{}", stderr(&check));
    assert!(stdout(&check).contains("p3d-tools"), "{}", stdout(&check));
    for shell in ["zsh", "fish", "powershell"] {
        let o = run(&["completions", shell]);
        assert_eq!(o.status.code(), Some(0), "{shell}");
        assert!(stdout(&o).contains("eval"), "{shell}");
    }

    let man = dir.path().join("man1");
    assert_eq!(code(&["man", p(&man)]), Some(0));
    let mut pages: Vec<String> = std::fs::read_dir(&man)
        .unwrap()
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .collect();
    pages.sort();
    for want in [
        "p3d-tools.1",
        "p3d-tools-eval.1",
        "p3d-tools-compare.1",
        "p3d-tools-nyu-extract.1",
        "p3d-tools-viz-strip.1",
        "p3d-tools-adapt.1",
    ] {
        assert!(pages.iter().any(|p| p == want), "{want} missing from {pages:?}");
    }
    let has_man = Command::new("man")
        .arg("--version")
        .output()
        .is_ok_and(|o| o.status.success());
    for page in &pages {
        let path = man.join(page);
        let roff = std::fs::read_to_string(&path).unwrap();
        assert!(
            roff.starts_with(".ie") || roff.contains(".TH "),
            "{page} is not roff"
        );
        if has_man {
            let shown = Command::new("man")
                .arg("-l")
                .arg(&path)
                .env("MANWIDTH", "80")
                .env("MANPAGER", "cat")
                .output()
                .unwrap();
            assert!(shown.status.success(), "man -l {page}: {}", stderr(&shown));
            assert!(stdout(&shown).contains("NAME"), "{page}");
        }
    }
}
