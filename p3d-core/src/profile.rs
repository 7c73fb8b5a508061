//! Optional per-stage timing of the forward pass (for `examples/bench_infer.rs`).
//!
//! Off unless [`enable`] is called (or `P3D_PROFILE=1` is set when the first model is
//! built); then each timed section adds its wall time to a named total. Sections run on
//! the thread that calls `forward` (the work inside them may use all threads), so the
//! totals add up to the forward's wall time, less what is not timed.

use std::collections::BTreeMap;
use std::sync::atomic::{AtomicBool, AtomicU8, Ordering};
use std::sync::Mutex;
use std::time::Instant;

static ENABLED: AtomicBool = AtomicBool::new(false);
static STAGE: AtomicU8 = AtomicU8::new(0);
static TOTALS: Mutex<BTreeMap<String, (f64, u64)>> = Mutex::new(BTreeMap::new());

/// Turns timing on.
pub fn enable() {
    ENABLED.store(true, Ordering::Relaxed);
}

pub(crate) fn enable_from_env() {
    if std::env::var("P3D_PROFILE").is_ok_and(|v| v == "1") {
        enable();
    }
}

pub fn enabled() -> bool {
    ENABLED.load(Ordering::Relaxed)
}

/// The part of the network being run, for the convolution totals.
#[derive(Clone, Copy)]
pub(crate) enum Stage {
    Encoder = 0,
    Decoder = 1,
    Head = 2,
}

pub(crate) fn set_stage(s: Stage) {
    STAGE.store(s as u8, Ordering::Relaxed);
}

pub(crate) fn stage_name() -> &'static str {
    match STAGE.load(Ordering::Relaxed) {
        0 => "encoder",
        1 => "decoder",
        _ => "head",
    }
}

/// Runs `f`, adding its wall time to `name`'s total when timing is on.
pub(crate) fn time<T>(name: impl FnOnce() -> String, f: impl FnOnce() -> T) -> T {
    if !enabled() {
        return f();
    }
    let t = Instant::now();
    let r = f();
    let dt = t.elapsed().as_secs_f64();
    let mut m = TOTALS.lock().unwrap();
    let e = m.entry(name()).or_insert((0.0, 0));
    e.0 += dt;
    e.1 += 1;
    r
}

/// The totals so far (name -> (seconds, calls)), and resets them.
pub fn take() -> BTreeMap<String, (f64, u64)> {
    std::mem::take(&mut *TOTALS.lock().unwrap())
}
