//! Where a raw scene's files are: scene folders as the archives unpack, and the
//! official zip archives themselves, read in place.
//!
//! `--raw` is a folder holding scene folders (`bedroom_0001/d-*.pgm`, ...)
//! and/or `.zip` archives, or one `.zip`. In an archive, a member belongs to the
//! scene named by the folder that holds it (`bedroom_0001/d-….pgm`, at any
//! depth, so an archive with a top folder of its own works too). A scene found
//! in several places takes the union of its files; a file name found twice is
//! read from the first place: folders before archives, archives in name order.
use super::archive::Archive;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// One file of a scene.
#[derive(Clone, Debug)]
enum Location {
    File(PathBuf),
    Member(Arc<Archive>, usize, String),
}

/// A raw scene: its name and its files by name.
#[derive(Clone, Debug, Default)]
pub struct Scene {
    pub name: String,
    files: BTreeMap<String, Location>,
}

/// Files are read whole; no raw dump is near this (a depth frame is 614 kB,
/// an RGB frame 922 kB).
pub const MAX_FILE_BYTES: u64 = 64 << 20;

impl Scene {
    /// The file names, sorted.
    pub fn file_names(&self) -> Vec<&str> {
        self.files.keys().map(String::as_str).collect()
    }

    /// Where file `name` is, for messages: a path, or `archive.zip:member`.
    pub fn describe(&self, name: &str) -> String {
        match self.files.get(name) {
            Some(Location::File(p)) => p.display().to_string(),
            Some(Location::Member(a, _, member)) => format!("{}:{member}", a.path().display()),
            None => format!("{}/{name}", self.name),
        }
    }

    /// The bytes of file `name`. Errors name the file (or the archive and
    /// member) and the reason.
    pub fn read(&self, name: &str) -> Result<Vec<u8>, String> {
        match self.files.get(name) {
            None => Err(format!("{}/{name}: no such file in the scene", self.name)),
            Some(Location::File(path)) => {
                let len = std::fs::metadata(path)
                    .map_err(|e| format!("{}: {e}", path.display()))?
                    .len();
                if len > MAX_FILE_BYTES {
                    return Err(format!(
                        "{}: {len} bytes, more than a raw frame can be",
                        path.display()
                    ));
                }
                std::fs::read(path).map_err(|e| format!("{}: {e}", path.display()))
            }
            Some(Location::Member(archive, index, _)) => archive.read(*index, MAX_FILE_BYTES),
        }
    }

    fn add(&mut self, file: String, at: Location) {
        self.files.entry(file).or_insert(at);
    }
}

/// Every scene under `--raw`, by name.
#[derive(Debug, Default)]
pub struct RawSet {
    pub scenes: BTreeMap<String, Scene>,
    /// The archives read (for the summary).
    pub archives: Vec<PathBuf>,
}

fn is_zip(path: &Path) -> bool {
    path.extension()
        .and_then(|e| e.to_str())
        .is_some_and(|e| e.eq_ignore_ascii_case("zip"))
}

impl RawSet {
    /// Lists `raw`: a folder of scene folders and archives, or one archive.
    /// An archive that cannot be opened is an error naming it (nothing of a
    /// scene in it could be trusted to be complete).
    pub fn discover(raw: &Path) -> Result<RawSet, String> {
        let mut set = RawSet::default();
        if raw.is_file() {
            if !is_zip(raw) {
                return Err(format!(
                    "{}: --raw takes a folder of scene folders or .zip archives, or one .zip",
                    raw.display()
                ));
            }
            set.add_archive(raw)?;
            return Ok(set);
        }
        let entries = std::fs::read_dir(raw).map_err(|e| format!("{}: {e}", raw.display()))?;
        let mut paths: Vec<PathBuf> = entries
            .map(|e| e.map(|e| e.path()).map_err(|e| format!("{}: {e}", raw.display())))
            .collect::<Result<_, _>>()?;
        paths.sort();
        let (dirs, files): (Vec<PathBuf>, Vec<PathBuf>) = paths.into_iter().partition(|p| p.is_dir());
        for dir in dirs {
            let Some(name) = dir.file_name().and_then(|n| n.to_str()).map(str::to_string) else {
                continue;
            };
            if name.starts_with('.') {
                continue;
            }
            let scene = set.scene(&name);
            let listing = std::fs::read_dir(&dir).map_err(|e| format!("{}: {e}", dir.display()))?;
            for entry in listing {
                let entry = entry.map_err(|e| format!("{}: {e}", dir.display()))?;
                if entry.file_type().is_ok_and(|t| t.is_dir()) {
                    continue;
                }
                if let Some(file) = entry.file_name().to_str() {
                    scene.add(file.to_string(), Location::File(entry.path()));
                }
            }
        }
        for file in files.iter().filter(|p| is_zip(p)) {
            set.add_archive(file)?;
        }
        Ok(set)
    }

    fn scene(&mut self, name: &str) -> &mut Scene {
        self.scenes.entry(name.to_string()).or_insert_with(|| Scene {
            name: name.to_string(),
            files: BTreeMap::new(),
        })
    }

    fn add_archive(&mut self, path: &Path) -> Result<(), String> {
        let archive = Arc::new(Archive::open(path)?);
        self.add_members(archive);
        self.archives.push(path.to_path_buf());
        Ok(())
    }

    /// Files of an open archive, each under the folder that holds it.
    pub fn add_members(&mut self, archive: Arc<Archive>) {
        for member in archive.members() {
            let mut parts = member.name.rsplit('/');
            let (Some(file), Some(scene)) = (parts.next(), parts.next()) else {
                continue; // at the archive's root: no scene
            };
            if file.is_empty() || scene.is_empty() || scene == "." || scene == ".." {
                continue;
            }
            let location = Location::Member(archive.clone(), member.index, member.name.clone());
            self.scene(scene).add(file.to_string(), location);
        }
    }
}
