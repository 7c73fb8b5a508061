//! Progress for batch work. On a terminal: an indicatif bar on stderr. In a
//! pipe, a make or Slurm log: at most one line per 10% of the batch
//! (`eval: 30% (196/654)`), and none for batches under 20 items, so logs stay
//! readable. `--quiet` silences both.
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use std::io::IsTerminal;
use std::sync::Mutex;

/// Batches smaller than this print no progress lines off a terminal.
const MIN_LOGGED_BATCH: usize = 20;

pub struct Progress {
    bar: Option<ProgressBar>,
    log: Option<Lines>,
}

struct Lines {
    what: String,
    len: usize,
    /// (items done, last decile printed); the lock keeps the lines in order.
    state: Mutex<(usize, usize)>,
}

/// A bar on a terminal, progress lines in a log, nothing with `quiet`.
pub fn bar(len: usize, what: &str, quiet: bool) -> Progress {
    progress(len, what, quiet, std::io::stderr().is_terminal())
}

fn progress(len: usize, what: &str, quiet: bool, terminal: bool) -> Progress {
    if quiet {
        return Progress { bar: None, log: None };
    }
    if !terminal {
        let log = (len >= MIN_LOGGED_BATCH).then(|| Lines {
            what: what.to_string(),
            len,
            state: Mutex::new((0, 0)),
        });
        return Progress { bar: None, log };
    }
    let pb = ProgressBar::with_draw_target(Some(len as u64), ProgressDrawTarget::stderr());
    let style = ProgressStyle::with_template("{msg} [{bar:40}] {pos}/{len} ({per_sec}, eta {eta})")
        .unwrap_or_else(|_| ProgressStyle::default_bar())
        .progress_chars("=> ");
    pb.set_style(style);
    pb.set_message(what.to_string());
    Progress {
        bar: Some(pb),
        log: None,
    }
}

impl Progress {
    /// `n` more items done (callable from any thread).
    pub fn inc(&self, n: u64) {
        if let Some(bar) = &self.bar {
            bar.inc(n);
        }
        self.line_for(n as usize, |line| eprintln!("{line}"));
    }

    /// Emits the log line this increment crosses into, if any (one per
    /// decile), while holding the lock, so lines come out in order.
    fn line_for(&self, n: usize, emit: impl FnOnce(String)) -> bool {
        let Some(log) = self.log.as_ref() else {
            return false;
        };
        let mut state = log.state.lock().unwrap_or_else(|e| e.into_inner());
        state.0 += n;
        let decile = (state.0 * 10 / log.len).min(10);
        if decile <= state.1 {
            return false;
        }
        state.1 = decile;
        emit(format!(
            "{}: {}% ({}/{})",
            log.what,
            decile * 10,
            state.0,
            log.len
        ));
        true
    }

    pub fn finish_and_clear(&self) {
        if let Some(bar) = &self.bar {
            bar.finish_and_clear();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_log_gets_at_most_one_line_per_decile() {
        let p = progress(654, "eval", false, false);
        let mut lines = Vec::new();
        for _ in 0..654 {
            p.line_for(1, |l| lines.push(l));
        }
        assert_eq!(lines.len(), 10);
        assert_eq!(lines[0], "eval: 10% (66/654)");
        assert_eq!(lines[9], "eval: 100% (654/654)");
        // Small batches and --quiet print nothing.
        let small = progress(5, "eval", false, false);
        assert!((0..5).all(|_| !small.line_for(1, |_| {})));
        let quiet = progress(654, "eval", true, false);
        assert!((0..654).all(|_| !quiet.line_for(1, |_| {})));
    }
}
