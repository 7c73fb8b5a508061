//! Outputs appear whole or not at all: each is written to a temporary file in
//! the destination folder and renamed over the final name when complete.
//!
//! The temporary files being written are listed in [`IN_FLIGHT`], so that a
//! SIGINT or SIGTERM handler ([`remove_in_flight`]) can delete them before the
//! process ends by the signal: an interrupted batch leaves nothing behind.
use crate::error::{Error, Result};
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::sync::Mutex;

/// The temporary files created and not yet renamed or removed. Creating one
/// and listing it happen under the lock, so a handler that holds the lock
/// sees every temporary file there is.
static IN_FLIGHT: Mutex<Vec<PathBuf>> = Mutex::new(Vec::new());

/// Deletes every temporary file being written and returns holding the lock,
/// so that no new one can start: meant for a signal handler that ends the
/// process next.
pub fn remove_in_flight() -> std::sync::MutexGuard<'static, Vec<PathBuf>> {
    remove_matching(|_| true)
}

fn remove_matching(which: impl Fn(&Path) -> bool) -> std::sync::MutexGuard<'static, Vec<PathBuf>> {
    let guard = IN_FLIGHT.lock().unwrap_or_else(|e| e.into_inner());
    for path in guard.iter().filter(|p| which(p)) {
        let _ = std::fs::remove_file(path);
    }
    guard
}

/// Takes a finished (renamed) or failed temporary file off the list.
fn forget(path: &Path) {
    let mut list = IN_FLIGHT.lock().unwrap_or_else(|e| e.into_inner());
    if let Some(i) = list.iter().position(|p| p == path) {
        list.swap_remove(i);
    }
}

pub type AtomicFile = BufWriter<tempfile::NamedTempFile>;

/// Creates `path` by running `fill` on a buffered temporary file beside it.
/// On any error the temporary file is removed and `path` is left untouched.
pub fn write_atomically<F>(path: &Path, fill: F) -> Result<()>
where
    F: FnOnce(&mut AtomicFile) -> std::io::Result<()>,
{
    let dir = match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p,
        _ => Path::new("."),
    };
    std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
    let mut builder = tempfile::Builder::new();
    builder.prefix(".p3d-").suffix(".tmp");
    // Temporary files are private (0600) by default; outputs are ordinary
    // files, readable like any the user creates (umask still applies).
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        builder.permissions(std::fs::Permissions::from_mode(0o644));
    }
    let tmp = {
        let mut list = IN_FLIGHT.lock().unwrap_or_else(|e| e.into_inner());
        let tmp = builder.tempfile_in(dir).map_err(|e| Error::io(dir, e))?;
        list.push(tmp.path().to_path_buf());
        tmp
    };
    let tmp_path = tmp.path().to_path_buf();
    let written = (|| {
        let mut out = BufWriter::new(tmp);
        fill(&mut out).map_err(|e| Error::io(path, e))?;
        out.flush().map_err(|e| Error::io(path, e))?;
        let tmp = out.into_inner().map_err(|e| Error::io(path, e.into_error()))?;
        tmp.persist(path).map_err(|e| Error::io(path, e.error))?;
        Ok(())
    })();
    forget(&tmp_path);
    written
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_signal_handler_finds_and_removes_the_file_being_written() {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("out.bin");
        let (started, wait_started) = std::sync::mpsc::channel();
        let (release, wait_release) = std::sync::mpsc::channel::<()>();
        let target = out.clone();
        let writer = std::thread::spawn(move || {
            write_atomically(&target, |f| {
                f.write_all(b"partial")?;
                started.send(()).unwrap();
                wait_release.recv().unwrap();
                Ok(())
            })
        });
        wait_started.recv().unwrap();
        let temporaries = |d: &Path| -> Vec<String> {
            std::fs::read_dir(d)
                .unwrap()
                .flatten()
                .map(|e| e.file_name().to_string_lossy().into_owned())
                .filter(|n| n.starts_with(".p3d-"))
                .collect()
        };
        assert_eq!(temporaries(dir.path()).len(), 1, "the write is in flight");
        {
            // (Only this test's file: other tests may be writing in parallel.)
            let held = remove_matching(|p| p.starts_with(dir.path()));
            assert!(held.iter().any(|p| p.parent() == Some(dir.path())));
            assert!(temporaries(dir.path()).is_empty(), "removed while held");
        }
        release.send(()).unwrap();
        // The interrupted write cannot complete (its file is gone), and
        // nothing is left: no output, no temporary file.
        assert!(writer.join().unwrap().is_err());
        assert!(!out.exists());
        assert!(temporaries(dir.path()).is_empty());
    }
}
