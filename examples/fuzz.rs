//! The fuzz driver behind `make fuzz` (see RELIABILITY.md).
//!
//! ```text
//! cargo run --release --example fuzz -- [--target NAME[,NAME..]] [--from I] [--iters N]
//!                                        [--findings DIR] [--work DIR] [--mem-mb MB]
//! cargo run --release --example fuzz -- --target NAME --replay FILE [--replay FILE..]
//! ```
//!
//! Each target runs in a child process under a memory limit (`ulimit -v`, 4 GiB by
//! default), so an abort (an allocation failure, a C library's assert, a stack
//! overflow) is caught as well as a panic. The child counts executions, times
//! every one (over 1 s is a hang), saves panicking and hanging inputs under
//! `findings/<target>/`, and records its position, so that after an abort the
//! parent saves the input that killed it and goes on from the next iteration.
//! Iteration i is the same input on every machine: `--from A --iters N` runs are
//! chunks of one long run.
#[path = "../fuzz/harness.rs"]
mod harness;

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

const HANG: Duration = Duration::from_secs(1);
/// A single execution this long is stopped by the watchdog (after saving it).
const KILL: Duration = Duration::from_secs(60);

struct Args {
    targets: Vec<String>,
    from: u64,
    iters: u64,
    findings: PathBuf,
    work: PathBuf,
    mem_mb: u64,
    child: bool,
    replay: Vec<PathBuf>,
}

fn parse() -> Args {
    let mut a = Args {
        targets: harness::targets().iter().map(|t| t.name.to_string()).collect(),
        from: 0,
        iters: 1_000_000,
        findings: harness::repo_root().join("fixtures/fuzz"),
        work: std::env::temp_dir().join(format!("p3d-fuzz-{}", std::process::id())),
        mem_mb: 4096,
        child: false,
        replay: Vec::new(),
    };
    if Path::new("/dev/shm").is_dir() {
        a.work = PathBuf::from(format!("/dev/shm/p3d-fuzz-{}", std::process::id()));
    }
    let mut it = std::env::args().skip(1);
    while let Some(flag) = it.next() {
        let mut val = || it.next().unwrap_or_else(|| panic!("{flag} needs a value"));
        match flag.as_str() {
            "--target" => a.targets = val().split(',').map(str::to_string).collect(),
            "--from" => a.from = val().parse().expect("--from N"),
            "--iters" => a.iters = val().parse().expect("--iters N"),
            "--findings" => a.findings = val().into(),
            "--work" => a.work = val().into(),
            "--mem-mb" => a.mem_mb = val().parse().expect("--mem-mb MB"),
            "--child" => a.child = true,
            "--replay" => a.replay.push(val().into()),
            other => {
                eprintln!("unknown argument {other}; see the top of examples/fuzz.rs");
                std::process::exit(2);
            }
        }
    }
    for t in &a.targets {
        if harness::target(t).is_none() {
            eprintln!("unknown target {t}");
            std::process::exit(2);
        }
    }
    a
}

fn save(findings: &Path, target: &str, kind: &str, data: &[u8]) -> PathBuf {
    let dir = findings.join(target);
    std::fs::create_dir_all(&dir).unwrap();
    let p = dir.join(format!("{kind}-{:016x}.bin", harness::fnv64(data)));
    std::fs::write(&p, data).unwrap();
    p
}

/// The child: runs iterations [from, to) of one target in this process.
fn child(a: &Args) {
    let t = harness::target(&a.targets[0]).unwrap();
    let dir = a.work.join(t.name);
    std::fs::create_dir_all(&dir).unwrap();
    (t.setup)(&dir);
    let seeds = (t.seeds)(&dir);
    std::panic::set_hook(Box::new(|_| {}));
    let (from, to) = (a.from, a.from + a.iters);
    // The watchdog: the position and start time of the running execution.
    let started_ms = Arc::new(AtomicU64::new(0));
    let current = Arc::new(AtomicU64::new(from));
    let epoch = Instant::now();
    {
        let (started_ms, current, findings, name) =
            (started_ms.clone(), current.clone(), a.findings.clone(), t.name);
        let seeds = seeds.clone();
        std::thread::spawn(move || loop {
            std::thread::sleep(Duration::from_millis(200));
            let s = started_ms.load(Ordering::SeqCst);
            if s != 0 && epoch.elapsed().as_millis() as u64 > s + KILL.as_millis() as u64 {
                let i = current.load(Ordering::SeqCst);
                let p = save(&findings, name, "hang", &harness::input(&seeds, i));
                println!("hang {i} {}", p.display());
                println!("resume {}", i + 1);
                std::process::exit(3);
            }
        });
    }
    let (mut panics, mut hangs, mut max) = (0u64, 0u64, Duration::ZERO);
    let run_start = Instant::now();
    for i in from..to {
        let data = harness::input(&seeds, i);
        current.store(i, Ordering::SeqCst);
        // Where the parent finds the iteration after an abort.
        println!("at {i}");
        started_ms.store(epoch.elapsed().as_millis() as u64 + 1, Ordering::SeqCst);
        let t0 = Instant::now();
        let r = harness::run_one(&t, &dir, &data);
        let dt = t0.elapsed();
        started_ms.store(0, Ordering::SeqCst);
        if let Err(msg) = r {
            panics += 1;
            let p = save(&a.findings, t.name, "panic", &data);
            println!("panic {i} {} {}", p.display(), msg.replace('\n', " "));
        }
        // On a shared machine a nice-19 process can be descheduled for seconds:
        // a slow execution counts only if it is slow again at once.
        let dt = if dt > HANG {
            started_ms.store(epoch.elapsed().as_millis() as u64 + 1, Ordering::SeqCst);
            let t1 = Instant::now();
            let _ = harness::run_one(&t, &dir, &data);
            started_ms.store(0, Ordering::SeqCst);
            let again = t1.elapsed();
            if again <= HANG {
                println!(
                    "stall {i} {:.2}s then {:.3}s",
                    dt.as_secs_f64(),
                    again.as_secs_f64()
                );
            }
            dt.min(again)
        } else {
            dt
        };
        max = max.max(dt);
        if dt > HANG {
            hangs += 1;
            let p = save(&a.findings, t.name, "slow", &data);
            println!("slow {i} {} {:.2}s", p.display(), dt.as_secs_f64());
        }
    }
    let secs = run_start.elapsed().as_secs_f64();
    println!(
        "done {} execs {:.1}s {:.0}/s max {:.1}ms panics {panics} slow {hangs} det {}",
        to - from,
        secs,
        (to - from) as f64 / secs,
        max.as_secs_f64() * 1e3,
        harness::det_total(&seeds)
    );
}

fn main() {
    let a = parse();
    if !a.replay.is_empty() {
        // `--target T --replay FILE...`: run saved inputs in this process.
        let t = harness::target(&a.targets[0]).unwrap();
        let dir = a.work.join(t.name);
        std::fs::create_dir_all(&dir).unwrap();
        (t.setup)(&dir);
        for p in &a.replay {
            let t0 = Instant::now();
            let r = harness::run_one(&t, &dir, &std::fs::read(p).unwrap());
            println!(
                "{}: {r:?} in {:.1} ms",
                p.display(),
                t0.elapsed().as_secs_f64() * 1e3
            );
        }
        std::fs::remove_dir_all(&a.work).ok();
        return;
    }
    if a.child {
        // Lines are the protocol with the parent; block-buffered stdout would lose
        // the position on an abort, so this is line by line (cheap next to a decode).
        child(&a);
        return;
    }
    std::fs::create_dir_all(&a.work).unwrap();
    let exe = std::env::current_exe().unwrap();
    let mut all_ok = true;
    println!("target\tfrom\texecs\tseconds\texecs/s\tmax_ms\tpanics\tslow\taborts");
    for name in &a.targets {
        let t0 = Instant::now();
        let (mut from, end) = (a.from, a.from + a.iters);
        let (mut panics, mut slow, mut aborts, mut max_ms) = (0u64, 0u64, 0u64, 0f64);
        while from < end {
            let mut cmd = Command::new("sh");
            cmd.arg("-c")
                .arg(format!("ulimit -v {}; exec \"$0\" \"$@\"", a.mem_mb * 1024))
                .arg(&exe)
                .args(["--child", "--target", name, "--from", &from.to_string()])
                .args(["--iters", &(end - from).to_string()])
                .arg("--findings")
                .arg(&a.findings)
                .arg("--work")
                .arg(&a.work)
                .env("RAYON_NUM_THREADS", "1")
                .stdout(Stdio::piped());
            let mut proc = cmd.spawn().expect("start the fuzz child");
            let (mut at, mut resume) = (from, None);
            for line in BufReader::new(proc.stdout.take().unwrap()).lines() {
                let line = line.unwrap_or_default();
                let mut w = line.split_whitespace();
                match w.next() {
                    Some("at") => at = w.next().and_then(|v| v.parse().ok()).unwrap_or(at),
                    Some("resume") => resume = w.next().and_then(|v| v.parse().ok()),
                    Some("panic") => {
                        panics += 1;
                        eprintln!("{name}: {line}");
                    }
                    Some("stall") => eprintln!("{name}: {line} (a descheduled process, not counted)"),
                    Some("slow") | Some("hang") => {
                        slow += 1;
                        eprintln!("{name}: {line}");
                    }
                    Some("done") => {
                        let f: Vec<&str> = line.split_whitespace().collect();
                        max_ms = max_ms.max(f[6].trim_end_matches("ms").parse().unwrap_or(0.0));
                    }
                    _ => {}
                }
            }
            let status = proc.wait().unwrap();
            if status.success() {
                break;
            }
            if let Some(r) = resume {
                from = r;
                continue;
            }
            // Died inside iteration `at`: keep the input that killed it.
            aborts += 1;
            let seeds = (harness::target(name).unwrap().seeds)(&a.work);
            let p = save(&a.findings, name, "abort", &harness::input(&seeds, at));
            eprintln!("{name}: abort at {at} ({status}): {}", p.display());
            from = at + 1;
        }
        let secs = t0.elapsed().as_secs_f64();
        println!(
            "{name}\t{}\t{}\t{secs:.0}\t{:.0}\t{max_ms:.1}\t{panics}\t{slow}\t{aborts}",
            a.from,
            a.iters,
            a.iters as f64 / secs
        );
        all_ok &= panics + slow + aborts == 0;
    }
    std::fs::remove_dir_all(&a.work).ok();
    std::process::exit(if all_ok { 0 } else { 1 });
}
