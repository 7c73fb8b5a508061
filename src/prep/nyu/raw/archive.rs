//! Members of a zip archive, read in place: the official raw archives of NYU
//! Depth v2 (428 GB) hold the scene folders, and unpacking them doubles the
//! disk they take.
//!
//! The archive's central directory is parsed once (the `zip` crate); each read
//! clones the archive handle, which shares that directory and reads the file
//! with positioned reads, so the workers of a batch read members of one archive
//! at the same time without a lock.
use std::fs::File;
use std::io::{Read, Seek, SeekFrom};
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// A file read with positioned reads: cloning it gives a second cursor over
/// the same open file.
#[derive(Clone, Debug)]
pub struct SharedFile {
    file: Arc<File>,
    pos: u64,
    len: u64,
}

impl Read for SharedFile {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        use std::os::unix::fs::FileExt;
        let n = self.file.read_at(buf, self.pos)?;
        self.pos += n as u64;
        Ok(n)
    }
}

impl Seek for SharedFile {
    fn seek(&mut self, to: SeekFrom) -> std::io::Result<u64> {
        let target = match to {
            SeekFrom::Start(p) => Some(p),
            SeekFrom::End(d) => self.len.checked_add_signed(d),
            SeekFrom::Current(d) => self.pos.checked_add_signed(d),
        };
        self.pos = target.ok_or_else(|| {
            std::io::Error::new(
                std::io::ErrorKind::InvalidInput,
                "seek before the start of the file",
            )
        })?;
        Ok(self.pos)
    }
}

/// An open zip archive: its path (for messages) and its directory.
#[derive(Clone, Debug)]
pub struct Archive<R = SharedFile> {
    path: PathBuf,
    zip: zip::ZipArchive<R>,
}

/// One member as the directory lists it.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Member {
    pub index: usize,
    /// The path inside the archive, `/`-separated.
    pub name: String,
}

impl Archive<SharedFile> {
    /// Opens `path` and reads its central directory.
    pub fn open(path: &Path) -> Result<Self, String> {
        let file = File::open(path).map_err(|e| format!("{}: {e}", path.display()))?;
        let len = file
            .metadata()
            .map_err(|e| format!("{}: {e}", path.display()))?
            .len();
        let reader = SharedFile {
            file: Arc::new(file),
            pos: 0,
            len,
        };
        Archive::from_reader(path, reader)
    }
}

impl<R: Read + Seek + Clone> Archive<R> {
    /// An archive over any reader (the fuzz target reads one from memory).
    pub fn from_reader(path: &Path, reader: R) -> Result<Self, String> {
        let zip = zip::ZipArchive::new(reader)
            .map_err(|e| format!("{}: not a readable zip archive: {e}", path.display()))?;
        Ok(Archive {
            path: path.to_path_buf(),
            zip,
        })
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The files in the archive (folders left out), in directory order.
    /// Names that are not UTF-8 are left out: no raw dump has one.
    pub fn members(&self) -> Vec<Member> {
        self.zip
            .file_names_raw()
            .enumerate()
            .filter_map(|(index, raw)| {
                let name = std::str::from_utf8(raw).ok()?;
                (!name.ends_with('/')).then(|| Member {
                    index,
                    name: name.replace('\\', "/"),
                })
            })
            .collect()
    }

    /// The bytes of member `index`, at most `limit` of them: decompressed and
    /// checked against the CRC the archive records. Errors name the archive,
    /// the member and the reason.
    pub fn read(&self, index: usize, limit: u64) -> Result<Vec<u8>, String> {
        let mut zip = self.zip.clone();
        let mut name = format!("member {index}");
        let bad = |name: &str, why: String| format!("{}: {name}: {why}", self.path.display());
        let mut file = zip
            .by_index(index)
            .map_err(|e| bad(&name, format!("unreadable archive member: {e}")))?;
        if let Ok(n) = file.name() {
            name = n.to_string();
        }
        if file.size() > limit {
            return Err(bad(
                &name,
                format!(
                    "the archive says it holds {} bytes, more than the {limit} expected",
                    file.size()
                ),
            ));
        }
        let mut bytes = Vec::with_capacity(file.size() as usize);
        // One byte over the limit is enough to tell a member that lies about its size.
        (&mut file)
            .take(limit + 1)
            .read_to_end(&mut bytes)
            .map_err(|e| bad(&name, format!("corrupt archive member: {e}")))?;
        if bytes.len() as u64 > limit {
            return Err(bad(&name, format!("the member holds more than {limit} bytes")));
        }
        if bytes.len() as u64 != file.size() {
            return Err(bad(
                &name,
                format!(
                    "truncated archive member: {} bytes of the {} recorded",
                    bytes.len(),
                    file.size()
                ),
            ));
        }
        Ok(bytes)
    }
}
