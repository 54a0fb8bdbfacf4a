//! Atomic file output: write under a temporary name in the target directory,
//! flush and sync, then rename over the final name. A crash or kill leaves
//! either the old file or the complete new one, never a torn one; leftover
//! temporaries carry a `.tmp` suffix so they are easy to recognise and clean.
//!
//! [`AtomicFile::create_hidden`] goes one step further for long writes (the
//! streamed merge): on Linux the temporary is an unnamed inode
//! (`O_TMPFILE`) that gets a name only at commit, so even `kill -9` leaves
//! no temporary behind. [`anonymous_temp`] is the same kind of file for
//! scratch data that is read back and never named.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use crate::io::WriteError;

/// A buffered writer to a temporary file that becomes `path` on
/// [`AtomicFile::commit`]. Dropping it without committing removes the
/// temporary.
pub struct AtomicFile {
    path: PathBuf,
    tmp: PathBuf,
    /// The temporary is an unnamed `O_TMPFILE` inode (`tmp` is then only
    /// the name it is linked under at commit, just before the rename).
    unnamed: bool,
    out: Option<BufWriter<File>>,
    /// Set once the rename succeeded; until then dropping removes the
    /// temporary, also after a failed commit (a full disk fails the final
    /// flush, and that must not leave the temporary behind).
    renamed: bool,
}

impl AtomicFile {
    /// Creates the temporary next to `path` (same directory, so the rename
    /// never crosses file systems).
    pub fn create(path: &Path) -> Result<AtomicFile, WriteError> {
        let name = path
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_else(|| "out".into());
        let tmp = path.with_file_name(format!(".{name}.{}.tmp", std::process::id()));
        let file = File::create(&tmp).map_err(|source| WriteError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Ok(AtomicFile {
            path: path.to_path_buf(),
            tmp,
            unnamed: false,
            out: Some(BufWriter::with_capacity(1 << 20, file)),
            renamed: false,
        })
    }

    /// Like [`AtomicFile::create`], but where the platform and file system
    /// allow (Linux, `O_TMPFILE`) the temporary has no name until
    /// [`AtomicFile::commit`]: a killed process leaves nothing at all.
    /// Elsewhere it is [`AtomicFile::create`].
    pub fn create_hidden(path: &Path) -> Result<AtomicFile, WriteError> {
        match unnamed_in(&dir_of(path)) {
            Ok(file) => {
                let mut f = AtomicFile::create_named_later(path);
                f.unnamed = true;
                f.out = Some(BufWriter::with_capacity(1 << 20, file));
                Ok(f)
            }
            Err(_) => AtomicFile::create(path),
        }
    }

    fn create_named_later(path: &Path) -> AtomicFile {
        let name = path
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_else(|| "out".into());
        AtomicFile {
            path: path.to_path_buf(),
            tmp: path.with_file_name(format!(".{name}.{}.tmp", std::process::id())),
            unnamed: false,
            out: None,
            renamed: false,
        }
    }

    /// The final path.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Wraps an I/O error with the final path.
    pub fn err(&self, source: std::io::Error) -> WriteError {
        WriteError::Io {
            path: self.path.clone(),
            source,
        }
    }

    /// Flushes, syncs and renames into place.
    pub fn commit(self) -> Result<(), WriteError> {
        self.synced()?.publish()
    }

    /// Commits several files so that the last one appears last: every file
    /// is flushed and synced first (the slow part, where a kill leaves
    /// nothing), then each is renamed into place in order. A run that writes
    /// a mesh with its lines and report lists the mesh last, so a mesh under
    /// its final name means the others are complete too.
    pub fn commit_together(files: Vec<AtomicFile>) -> Result<(), WriteError> {
        let synced = files
            .into_iter()
            .map(AtomicFile::synced)
            .collect::<Result<Vec<_>, _>>()?;
        synced.into_iter().try_for_each(Synced::publish)
    }

    fn synced(mut self) -> Result<Synced, WriteError> {
        let out = self.out.take().expect("writer present until commit");
        let file = out.into_inner().map_err(|e| self.err(e.into_error()))?;
        file.sync_all().map_err(|e| self.err(e))?;
        Ok(Synced { atomic: self, file })
    }
}

/// An [`AtomicFile`] whose bytes are on disk, waiting for its name.
struct Synced {
    atomic: AtomicFile,
    file: File,
}

impl Synced {
    fn publish(self) -> Result<(), WriteError> {
        let Synced {
            atomic: mut this,
            file,
        } = self;
        if this.unnamed {
            // Named only now, for the instant before the rename.
            link_unnamed(&file, &this.tmp).map_err(|e| this.err(e))?;
            this.unnamed = false;
        }
        drop(file);
        std::fs::rename(&this.tmp, &this.path).map_err(|e| this.err(e))?;
        this.renamed = true;
        Ok(())
    }
}

impl Write for AtomicFile {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        self.out
            .as_mut()
            .expect("writer present until commit")
            .write(buf)
    }
    fn write_all(&mut self, buf: &[u8]) -> std::io::Result<()> {
        self.out
            .as_mut()
            .expect("writer present until commit")
            .write_all(buf)
    }
    fn flush(&mut self) -> std::io::Result<()> {
        self.out
            .as_mut()
            .expect("writer present until commit")
            .flush()
    }
}

/// Seeking flushes the buffer first (as `BufWriter` does), so a writer
/// that goes back to patch a header (LAS) sees its own bytes.
impl std::io::Seek for AtomicFile {
    fn seek(&mut self, pos: std::io::SeekFrom) -> std::io::Result<u64> {
        self.out
            .as_mut()
            .expect("writer present until commit")
            .seek(pos)
    }
}

impl Drop for AtomicFile {
    fn drop(&mut self) {
        if !self.renamed {
            // Drop the writer without its flush-on-drop: the bytes are being
            // discarded, and on a full disk the flush would only fail again.
            if let Some(w) = self.out.take() {
                let (file, _) = w.into_parts();
                drop(file);
            }
            // An unnamed temporary vanishes with its descriptor.
            if !self.unnamed {
                let _ = std::fs::remove_file(&self.tmp);
            }
        }
    }
}

fn dir_of(path: &Path) -> PathBuf {
    match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
        _ => PathBuf::from("."),
    }
}

/// An unnamed file in `dir` (`O_TMPFILE`), read-write.
#[cfg(target_os = "linux")]
fn unnamed_in(dir: &Path) -> std::io::Result<File> {
    use std::os::unix::fs::OpenOptionsExt;
    std::fs::OpenOptions::new()
        .read(true)
        .write(true)
        .mode(0o666)
        .custom_flags(libc::O_TMPFILE)
        .open(dir)
}

#[cfg(not(target_os = "linux"))]
fn unnamed_in(_dir: &Path) -> std::io::Result<File> {
    Err(std::io::Error::from(std::io::ErrorKind::Unsupported))
}

/// Gives an `O_TMPFILE` inode the name `to` (which must not exist).
#[cfg(target_os = "linux")]
fn link_unnamed(file: &File, to: &Path) -> std::io::Result<()> {
    use std::ffi::CString;
    use std::os::unix::ffi::OsStrExt;
    use std::os::unix::io::AsRawFd;
    let _ = std::fs::remove_file(to);
    let from = CString::new(format!("/proc/self/fd/{}", file.as_raw_fd()))
        .map_err(std::io::Error::other)?;
    let to = CString::new(to.as_os_str().as_bytes()).map_err(std::io::Error::other)?;
    // SAFETY: both are valid NUL-terminated paths; linkat only reads them.
    let rc = unsafe {
        libc::linkat(
            libc::AT_FDCWD,
            from.as_ptr(),
            libc::AT_FDCWD,
            to.as_ptr(),
            libc::AT_SYMLINK_FOLLOW,
        )
    };
    if rc == 0 {
        return Ok(());
    }
    // No /proc (or a file system that refuses the link): copy the bytes
    // into a named temporary instead.
    use std::io::Seek;
    let mut src = file;
    src.rewind()?;
    let to = Path::new(std::ffi::OsStr::from_bytes(to.as_bytes()));
    let mut dst = File::create(to)?;
    std::io::copy(&mut src, &mut dst)?;
    dst.sync_all()
}

#[cfg(not(target_os = "linux"))]
fn link_unnamed(_file: &File, _to: &Path) -> std::io::Result<()> {
    Err(std::io::Error::from(std::io::ErrorKind::Unsupported))
}

/// A scratch file in `dir` that is never named where the platform allows
/// (`O_TMPFILE`); elsewhere a named file removed right after it is opened.
/// Either way it disappears when closed, also after a kill.
pub fn anonymous_temp(dir: &Path) -> std::io::Result<File> {
    if let Ok(f) = unnamed_in(dir) {
        return Ok(f);
    }
    let p = dir.join(format!(".patchgraph-scratch.{}.tmp", std::process::id()));
    let f = std::fs::OpenOptions::new()
        .read(true)
        .write(true)
        .create(true)
        .truncate(true)
        .open(&p)?;
    std::fs::remove_file(&p)?;
    Ok(f)
}

/// Writes `bytes` to `path` atomically, through an unnamed temporary
/// where the platform has one ([`AtomicFile::create_hidden`]), so a kill
/// leaves no `.tmp` even for reports and manifests.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), WriteError> {
    let mut f = AtomicFile::create_hidden(path)?;
    f.write_all(bytes).map_err(|e| f.err(e))?;
    f.commit()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn uncommitted_file_leaves_nothing() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("a.bin");
        {
            let mut f = AtomicFile::create(&p).unwrap();
            f.write_all(b"half").unwrap();
        }
        assert!(!p.exists());
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 0);
        write_atomic(&p, b"whole").unwrap();
        assert_eq!(std::fs::read(&p).unwrap(), b"whole");
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);
    }

    #[test]
    fn hidden_file_has_no_name_until_commit() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("a.ply");
        {
            let mut f = AtomicFile::create_hidden(&p).unwrap();
            f.write_all(b"half").unwrap();
            // Nothing in the directory while writing (where O_TMPFILE works).
            if cfg!(target_os = "linux") {
                assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 0);
            }
        }
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 0);
        let mut f = AtomicFile::create_hidden(&p).unwrap();
        f.write_all(b"whole").unwrap();
        f.commit().unwrap();
        assert_eq!(std::fs::read(&p).unwrap(), b"whole");
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);
        let e = AtomicFile::create_hidden(Path::new("/nonexistent-dir/x.ply")).err();
        assert!(e.unwrap().to_string().contains("/nonexistent-dir/x.ply"));
    }

    #[test]
    fn committed_together_the_last_appears_only_if_all_before_it_did() {
        let dir = tempfile::tempdir().unwrap();
        let open = |name: &str, bytes: &[u8]| {
            let mut f = AtomicFile::create_hidden(&dir.path().join(name)).unwrap();
            f.write_all(bytes).unwrap();
            f
        };
        let files = vec![
            open("lines.ply", b"l"),
            open("run.json", b"r"),
            open("mesh.ply", b"m"),
        ];
        AtomicFile::commit_together(files).unwrap();
        for (n, b) in [("lines.ply", b"l"), ("run.json", b"r"), ("mesh.ply", b"m")] {
            assert_eq!(std::fs::read(dir.path().join(n)).unwrap(), b);
        }
        // A rename that fails (the report's name is a non-empty directory)
        // stops the sequence before the mesh, and leaves no temporary.
        let sub = tempfile::tempdir().unwrap();
        let blocked = sub.path().join("run.json");
        std::fs::create_dir(&blocked).unwrap();
        std::fs::write(blocked.join("x"), b"x").unwrap();
        let mut r = AtomicFile::create_hidden(&blocked).unwrap();
        r.write_all(b"r").unwrap();
        let mut m = AtomicFile::create_hidden(&sub.path().join("mesh.ply")).unwrap();
        m.write_all(b"m").unwrap();
        let e = AtomicFile::commit_together(vec![r, m]).unwrap_err();
        assert!(e.to_string().contains("run.json"), "{e}");
        let left: Vec<_> = std::fs::read_dir(sub.path())
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .collect();
        assert_eq!(left, vec![std::ffi::OsString::from("run.json")], "{left:?}");
    }

    #[test]
    fn anonymous_temp_reads_back_and_leaves_nothing() {
        use std::io::{Read, Seek};
        let dir = tempfile::tempdir().unwrap();
        let mut f = anonymous_temp(dir.path()).unwrap();
        f.write_all(b"scratch").unwrap();
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 0);
        f.rewind().unwrap();
        let mut s = String::new();
        f.read_to_string(&mut s).unwrap();
        assert_eq!(s, "scratch");
    }

    #[test]
    fn unwritable_directory_names_the_file() {
        let e = write_atomic(Path::new("/nonexistent-dir/x.ply"), b"x").unwrap_err();
        assert!(e.to_string().contains("/nonexistent-dir/x.ply"), "{e}");
    }
}
