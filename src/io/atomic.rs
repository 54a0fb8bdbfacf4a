//! Atomic file output: write under a temporary name in the target directory,
//! flush and sync, then rename over the final name. A crash or kill leaves
//! either the old file or the complete new one, never a torn one; leftover
//! temporaries carry a `.tmp` suffix so they are easy to recognise and clean.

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
            out: Some(BufWriter::with_capacity(1 << 20, file)),
            renamed: false,
        })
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
    pub fn commit(mut self) -> Result<(), WriteError> {
        let out = self.out.take().expect("writer present until commit");
        let file = out.into_inner().map_err(|e| self.err(e.into_error()))?;
        file.sync_all().map_err(|e| self.err(e))?;
        drop(file);
        std::fs::rename(&self.tmp, &self.path).map_err(|e| self.err(e))?;
        self.renamed = true;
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

impl Drop for AtomicFile {
    fn drop(&mut self) {
        if !self.renamed {
            // Drop the writer without its flush-on-drop: the bytes are being
            // discarded, and on a full disk the flush would only fail again.
            if let Some(w) = self.out.take() {
                let (file, _) = w.into_parts();
                drop(file);
            }
            let _ = std::fs::remove_file(&self.tmp);
        }
    }
}

/// Writes `bytes` to `path` atomically.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), WriteError> {
    let mut f = AtomicFile::create(path)?;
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
    fn unwritable_directory_names_the_file() {
        let e = write_atomic(Path::new("/nonexistent-dir/x.ply"), b"x").unwrap_err();
        assert!(e.to_string().contains("/nonexistent-dir/x.ply"), "{e}");
    }
}
