//! Helpers shared by the end-to-end tests: run the built binary, find fixtures.
#![allow(dead_code)]
use std::path::PathBuf;
use std::process::{Command, Output};

pub fn fixtures() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("fixtures")
}

/// The binary, without a prepared-weights cache (tests must not fill the user's cache
/// directory; the cache's own test names one).
pub fn command() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_p3d-tools"));
    c.env("P3D_CACHE", "off");
    c
}

pub fn run(args: &[&str]) -> Output {
    command().args(args).output().expect("the p3d-tools binary runs")
}

/// Runs `args` with `input` on standard input.
pub fn run_with_stdin(args: &[&str], input: &[u8]) -> Output {
    use std::io::Write;
    use std::process::Stdio;
    let mut child = command()
        .args(args)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("the p3d-tools binary starts");
    child.stdin.take().unwrap().write_all(input).unwrap();
    child.wait_with_output().expect("the p3d-tools binary runs")
}

pub fn stdout(o: &Output) -> String {
    String::from_utf8_lossy(&o.stdout).into_owned()
}

pub fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// Runs `args` expecting exit status `code`, and returns stdout parsed as JSON.
pub fn run_json(args: &[&str], code: i32) -> serde_json::Value {
    let o = run(args);
    assert_eq!(
        o.status.code(),
        Some(code),
        "p3d-tools {args:?}\nstdout:\n{}\nstderr:\n{}",
        stdout(&o),
        stderr(&o)
    );
    serde_json::from_slice(&o.stdout).unwrap_or_else(|e| panic!("stdout is not JSON ({e}):\n{}", stdout(&o)))
}
