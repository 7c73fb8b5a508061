//! Outputs appear whole or not at all: each is written to a temporary file in
//! the destination folder and renamed over the final name when complete.
use crate::error::{Error, Result};
use std::io::{BufWriter, Write};
use std::path::Path;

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
    let tmp = builder.tempfile_in(dir).map_err(|e| Error::io(dir, e))?;
    let mut out = BufWriter::new(tmp);
    fill(&mut out).map_err(|e| Error::io(path, e))?;
    out.flush().map_err(|e| Error::io(path, e))?;
    let tmp = out.into_inner().map_err(|e| Error::io(path, e.into_error()))?;
    tmp.persist(path).map_err(|e| Error::io(path, e.error))?;
    Ok(())
}
