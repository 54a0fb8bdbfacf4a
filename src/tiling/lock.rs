//! Work-directory locks: a second process that would change what a running
//! one is using is refused up front, naming the process that holds it.
//!
//! Owns: the lock files (`DIR/.lock` for the directory, `DIR/locks/` for
//! the tiles), the holder text written into them, and the refusal
//! ([`TilingError::Busy`]). Does not own when a stage locks: the commands
//! (`src/cmd/`) take the directory lock once for their whole run, so
//! `reconstruct`, which calls the stages in-process, holds it once; the
//! library's per-tile stage functions ([`crate::pipeline::tiled::run_tile`],
//! [`crate::pipeline::tiled::run_all_tiles`] and their `mesh` twins) take
//! the tile locks themselves, tile by tile.
//!
//! ```text
//! DIR/.lock              the directory lock: exclusive for plan, bucket, stitch,
//!                        mesh --prepare, merge and reconstruct; shared for
//!                        tile and mesh with --id or --all
//! DIR/locks/tNNNNNN.lock one tile's lock (exclusive), held while the tile or
//!                        mesh stage computes that tile
//! ```
//!
//! So the tasks of a SLURM job array (`tile --id N` on one work directory)
//! run side by side, while a `bucket` or a second `reconstruct` started
//! into the same directory is refused before it changes anything.
//!
//! The locks are `flock(2)` locks ([`File::try_lock`]): the kernel drops
//! them when the process ends, however it ends, so a killed run never
//! leaves a stale lock and a rerun resumes at once. They belong to an open
//! file description, so a second lock of the same file from the same
//! process conflicts too: that is why the directory is locked only at the
//! command level. An exclusive holder writes one line, "pid P on host H
//! since T UTC: COMMAND", into its lock file for the refusal message, and
//! empties it when it lets go; shared holders write nothing (there may be
//! many), so a refusal by them names the tiles they hold instead.
//!
//! Where the file system has no locks (`flock` fails with `ENOLCK` or
//! `EOPNOTSUPP`, as on some NFS and Lustre mounts), a warning is logged
//! once and the run goes on unlocked: the lock is a guard against mistakes,
//! never a reason to refuse work. A read-only file system is not locked
//! either: nothing on it can change.

use std::fs::{File, OpenOptions, TryLockError};
use std::io::{ErrorKind, Read, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};

use super::TilingError;

/// The directory lock's file name inside a work directory.
pub const LOCK_FILE: &str = ".lock";
/// Folder of the per-tile lock files.
pub const LOCKS_DIR: &str = "locks";
/// Tile locks named in a refusal by shared holders, at most.
const MAX_NAMED: usize = 3;
/// Characters of a holder line kept (a command line can be long).
const MAX_HOLDER_CHARS: usize = 400;

/// Path of the directory lock.
pub fn lock_path(work: &Path) -> PathBuf {
    work.join(LOCK_FILE)
}

/// Path of tile `id`'s lock.
pub fn tile_lock_path(work: &Path, id: u32) -> PathBuf {
    work.join(LOCKS_DIR).join(format!("t{id:06}.lock"))
}

/// How a lock is held.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum LockMode {
    /// Many holders at once (per-tile stages).
    Shared,
    /// One holder, no shared ones.
    Exclusive,
}

/// A held lock; dropping it lets go. [`WorkLock::is_held`] is false when the
/// file system has no locks or is read-only and the run goes on unlocked.
#[derive(Debug)]
#[must_use = "the lock is released when this value is dropped"]
pub struct WorkLock {
    file: Option<File>,
    path: PathBuf,
    mode: LockMode,
}

impl WorkLock {
    /// The directory lock, exclusive: for stages that rewrite
    /// directory-wide state. Refused while any other process holds it.
    pub fn exclusive(work: &Path) -> Result<WorkLock, TilingError> {
        take(work, &lock_path(work), LockMode::Exclusive, None)
    }

    /// The directory lock, shared: for per-tile stages, which run side by
    /// side. Refused while a process holds it exclusive.
    pub fn shared(work: &Path) -> Result<WorkLock, TilingError> {
        take(work, &lock_path(work), LockMode::Shared, None)
    }

    /// Tile `id`'s lock (exclusive), creating `DIR/locks/` if needed.
    pub fn tile(work: &Path, id: u32) -> Result<WorkLock, TilingError> {
        let path = tile_lock_path(work, id);
        if work.is_dir() {
            if let Some(dir) = path.parent() {
                match std::fs::create_dir_all(dir) {
                    Ok(()) => {}
                    // Read-only or full: the open below decides.
                    Err(_) if dir.is_dir() => {}
                    Err(e) if e.kind() == ErrorKind::ReadOnlyFilesystem => {}
                    Err(e) => {
                        warn_unlocked(dir, &e);
                        return Ok(unlocked(&path, LockMode::Exclusive));
                    }
                }
            }
        }
        take(work, &path, LockMode::Exclusive, Some(id))
    }

    /// True if the lock is really held (not the unlocked fallback).
    pub fn is_held(&self) -> bool {
        self.file.is_some()
    }

    pub fn mode(&self) -> LockMode {
        self.mode
    }

    pub fn path(&self) -> &Path {
        &self.path
    }
}

impl Drop for WorkLock {
    fn drop(&mut self) {
        // Empty the holder line so the file never names a finished run;
        // closing the file then releases the lock.
        if let (Some(f), LockMode::Exclusive) = (&self.file, self.mode) {
            let _ = f.set_len(0);
        }
    }
}

fn unlocked(path: &Path, mode: LockMode) -> WorkLock {
    WorkLock {
        file: None,
        path: path.to_path_buf(),
        mode,
    }
}

/// Opens (creating) and locks `path` without waiting.
fn take(
    work: &Path,
    path: &Path,
    mode: LockMode,
    tile: Option<u32>,
) -> Result<WorkLock, TilingError> {
    let opened = OpenOptions::new()
        .read(true)
        .write(true)
        .create(true)
        .truncate(false)
        .open(path);
    let mut read_only = false;
    let file = match opened {
        Ok(f) => f,
        // No work directory: the stage reports that in its own words.
        Err(e) if e.kind() == ErrorKind::NotFound => return Ok(unlocked(path, mode)),
        // Nothing on a read-only file system can change.
        Err(e) if e.kind() == ErrorKind::ReadOnlyFilesystem => return Ok(unlocked(path, mode)),
        // Not ours to write (or the disk is full): lock read-only if the
        // file exists (flock needs no write access), else go on unlocked.
        Err(e) => match File::open(path) {
            Ok(f) => {
                read_only = true;
                f
            }
            Err(_) => {
                warn_unlocked(path, &e);
                return Ok(unlocked(path, mode));
            }
        },
    };
    let r = match mode {
        LockMode::Shared => file.try_lock_shared(),
        LockMode::Exclusive => file.try_lock(),
    };
    match r {
        Ok(()) => {}
        Err(TryLockError::WouldBlock) => {
            drop(file);
            let what = match tile {
                Some(id) => format!("tile {id}"),
                None => "the work directory".into(),
            };
            return Err(TilingError::Busy {
                work: work.to_path_buf(),
                what,
                holder: describe_holder(work, path, mode, tile.is_none()),
                lock: path.to_path_buf(),
            });
        }
        // NFS maps flock to POSIX locks, and an exclusive one of those
        // needs a descriptor open for writing (EBADF otherwise).
        Err(TryLockError::Error(e)) if read_only || locks_unsupported(&e) => {
            warn_unlocked(path, &e);
            return Ok(unlocked(path, mode));
        }
        Err(TryLockError::Error(e)) => return Err(TilingError::fs(path, e)),
    }
    if mode == LockMode::Exclusive && !read_only {
        // Best effort: a full disk must not stop the run, only blur the
        // message a refused process would print.
        let _ = write_holder(&file);
    }
    Ok(WorkLock {
        file: Some(file),
        path: path.to_path_buf(),
        mode,
    })
}

/// True for the errors of a file system without `flock`.
fn locks_unsupported(e: &std::io::Error) -> bool {
    #[cfg(target_os = "linux")]
    if matches!(
        e.raw_os_error(),
        Some(libc::ENOLCK | libc::EOPNOTSUPP | libc::ENOSYS | libc::EINVAL)
    ) {
        return true;
    }
    e.kind() == ErrorKind::Unsupported
}

static WARNED: AtomicBool = AtomicBool::new(false);

/// Logs, once per process, that the run goes on without locks.
fn warn_unlocked(path: &Path, e: &std::io::Error) {
    if !WARNED.swap(true, Ordering::Relaxed) {
        tracing::warn!(
            "{}: no file lock here ({e}); going on without the work-directory lock, \
             so a second run on this directory would not be refused",
            path.display()
        );
    }
}

/// This process as a holder line: "pid P on host H since T UTC: COMMAND".
pub fn holder_line() -> String {
    let command: Vec<String> = std::env::args()
        .enumerate()
        .map(|(i, a)| {
            if i == 0 {
                Path::new(&a)
                    .file_name()
                    .map(|n| n.to_string_lossy().into_owned())
                    .unwrap_or(a)
            } else {
                a
            }
        })
        .collect();
    let mut s = format!(
        "pid {} on host {} since {}: {}",
        std::process::id(),
        hostname(),
        utc_now(),
        command.join(" ")
    );
    s.retain(|c| c != '\n' && c != '\r');
    truncate_chars(&mut s, MAX_HOLDER_CHARS);
    s
}

fn write_holder(mut file: &File) -> std::io::Result<()> {
    file.set_len(0)?;
    let mut line = holder_line();
    line.push('\n');
    // A fresh description's offset is 0 and the file was just emptied.
    file.write_all(line.as_bytes())?;
    file.flush()
}

/// The holder line in `path`, if any.
fn read_holder(path: &Path) -> Option<String> {
    let mut s = String::new();
    File::open(path)
        .ok()?
        .take(4 * MAX_HOLDER_CHARS as u64)
        .read_to_string(&mut s)
        .ok()?;
    let line = s.lines().next()?.trim().to_string();
    (!line.is_empty()).then_some(line)
}

/// Who holds `path` against a request in `wanted` mode.
fn describe_holder(work: &Path, path: &Path, wanted: LockMode, is_dir_lock: bool) -> String {
    // A shared request is refused only by an exclusive holder; for an
    // exclusive one, a shared probe tells the two kinds of holder apart.
    let exclusive_holder = wanted == LockMode::Shared
        || !is_dir_lock
        || File::open(path).map_or(true, |f| {
            matches!(f.try_lock_shared(), Err(TryLockError::WouldBlock))
        });
    if exclusive_holder {
        return read_holder(path).unwrap_or_else(|| {
            "another process (it has not written its name yet; see the lock file)".into()
        });
    }
    let held = tile_holders(work);
    if held.is_empty() {
        return "per-tile jobs (`tile` or `mesh` with --id or --all) holding it shared".into();
    }
    let named: Vec<String> = held
        .iter()
        .take(MAX_NAMED)
        .map(|(id, h)| format!("tile {id}: {h}"))
        .collect();
    let more = held.len().saturating_sub(MAX_NAMED);
    format!(
        "per-tile jobs holding it shared ({}{})",
        named.join("; "),
        if more > 0 {
            format!("; and {more} more tiles")
        } else {
            String::new()
        }
    )
}

/// The tiles whose lock some process holds now, with their holder lines.
fn tile_holders(work: &Path) -> Vec<(u32, String)> {
    let Ok(entries) = std::fs::read_dir(work.join(LOCKS_DIR)) else {
        return Vec::new();
    };
    let mut held: Vec<(u32, String)> = entries
        .filter_map(|e| e.ok())
        .filter_map(|e| {
            let name = e.file_name().to_string_lossy().into_owned();
            let id = name
                .strip_prefix('t')?
                .strip_suffix(".lock")?
                .parse()
                .ok()?;
            let f = File::open(e.path()).ok()?;
            match f.try_lock_shared() {
                Err(TryLockError::WouldBlock) => Some((
                    id,
                    read_holder(&e.path()).unwrap_or_else(|| "a process".into()),
                )),
                _ => None,
            }
        })
        .collect();
    held.sort();
    held
}

fn truncate_chars(s: &mut String, max: usize) {
    if let Some((i, _)) = s.char_indices().nth(max) {
        s.truncate(i);
        s.push('…');
    }
}

fn hostname() -> String {
    std::fs::read_to_string("/proc/sys/kernel/hostname")
        .ok()
        .or_else(|| std::env::var("HOSTNAME").ok())
        .map(|h| h.trim().to_string())
        .filter(|h| !h.is_empty())
        .unwrap_or_else(|| "unknown".into())
}

/// Now as "YYYY-MM-DD HH:MM:SS UTC".
fn utc_now() -> String {
    let secs = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs());
    format_utc(secs)
}

/// Seconds since 1970 as "YYYY-MM-DD HH:MM:SS UTC" (proleptic Gregorian;
/// the civil-from-days algorithm of H. Hinnant).
fn format_utc(secs: u64) -> String {
    let days = (secs / 86_400) as i64;
    let tod = secs % 86_400;
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + i64::from(m <= 2);
    format!(
        "{y:04}-{m:02}-{d:02} {:02}:{:02}:{:02} UTC",
        tod / 3600,
        (tod / 60) % 60,
        tod % 60
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    fn busy_holder(r: Result<WorkLock, TilingError>) -> String {
        match r {
            Err(TilingError::Busy { holder, .. }) => holder,
            Err(e) => panic!("expected a refusal, got {e}"),
            Ok(_) => panic!("expected a refusal, got the lock"),
        }
    }

    #[test]
    fn an_exclusive_lock_refuses_every_second_lock_and_names_its_holder() {
        let d = tempfile::tempdir().unwrap();
        let ex = WorkLock::exclusive(d.path()).unwrap();
        assert!(ex.is_held());
        let pid = format!("pid {} on host ", std::process::id());
        let h = busy_holder(WorkLock::exclusive(d.path()));
        assert!(h.starts_with(&pid), "{h}");
        assert!(h.contains(" UTC: "), "{h}");
        let h = busy_holder(WorkLock::shared(d.path()));
        assert!(h.starts_with(&pid), "{h}");
        let text = std::fs::read_to_string(lock_path(d.path())).unwrap();
        assert!(text.starts_with(&pid), "{text}");
        // Released on drop, and the holder line goes with it.
        drop(ex);
        assert_eq!(std::fs::read(lock_path(d.path())).unwrap().len(), 0);
        let again = WorkLock::exclusive(d.path()).unwrap();
        assert!(again.is_held());
    }

    #[test]
    fn shared_locks_coexist_and_refuse_an_exclusive_one_naming_the_tiles() {
        let d = tempfile::tempdir().unwrap();
        let a = WorkLock::shared(d.path()).unwrap();
        let b = WorkLock::shared(d.path()).unwrap();
        assert!(a.is_held() && b.is_held());
        // Shared holders write nothing.
        assert_eq!(std::fs::read(lock_path(d.path())).unwrap().len(), 0);
        let h = busy_holder(WorkLock::exclusive(d.path()));
        assert!(h.starts_with("per-tile jobs"), "{h}");
        assert!(!h.contains("tile 3"), "{h}");
        let t3 = WorkLock::tile(d.path(), 3).unwrap();
        let t5 = WorkLock::tile(d.path(), 5).unwrap();
        let h = busy_holder(WorkLock::exclusive(d.path()));
        let pid = format!("pid {}", std::process::id());
        assert!(
            h.contains(&format!("tile 3: {pid}")) && h.contains(&format!("tile 5: {pid}")),
            "{h}"
        );
        // One tile, one holder; other tiles are free.
        let h = busy_holder(WorkLock::tile(d.path(), 3));
        assert!(h.starts_with(&pid), "{h}");
        drop(t5);
        let h = busy_holder(WorkLock::exclusive(d.path()));
        assert!(h.contains("tile 3") && !h.contains("tile 5"), "{h}");
        assert!(WorkLock::tile(d.path(), 5).unwrap().is_held());
        drop((a, b, t3));
        assert!(WorkLock::exclusive(d.path()).unwrap().is_held());
    }

    #[test]
    fn a_missing_work_dir_is_left_to_the_stage() {
        let d = tempfile::tempdir().unwrap();
        let gone = d.path().join("nowhere");
        let l = WorkLock::exclusive(&gone).unwrap();
        assert!(!l.is_held());
        assert!(!WorkLock::tile(&gone, 0).unwrap().is_held());
        assert!(!gone.exists());
    }

    #[cfg(target_os = "linux")]
    #[test]
    fn only_a_file_system_without_locks_means_going_on_unlocked() {
        let os = std::io::Error::from_raw_os_error;
        assert!(locks_unsupported(&os(libc::ENOLCK)));
        assert!(locks_unsupported(&os(libc::EOPNOTSUPP)));
        assert!(!locks_unsupported(&os(libc::EACCES)));
        assert!(!locks_unsupported(&os(libc::EIO)));
        assert!(!locks_unsupported(&os(libc::EWOULDBLOCK)));
    }

    #[test]
    fn going_on_unlocked_warns_once_per_process() {
        use std::sync::{Arc, Mutex};
        #[derive(Clone)]
        struct Capture(Arc<Mutex<Vec<u8>>>);
        impl std::io::Write for Capture {
            fn write(&mut self, b: &[u8]) -> std::io::Result<usize> {
                self.0.lock().unwrap().extend_from_slice(b);
                Ok(b.len())
            }
            fn flush(&mut self) -> std::io::Result<()> {
                Ok(())
            }
        }
        let buf = Capture(Arc::new(Mutex::new(Vec::new())));
        let w = buf.clone();
        let sub = tracing_subscriber::fmt()
            .with_writer(move || w.clone())
            .without_time()
            .finish();
        tracing::subscriber::with_default(sub, || {
            let e = std::io::Error::from(ErrorKind::Unsupported);
            warn_unlocked(Path::new("/nfs/run1/.lock"), &e);
            warn_unlocked(Path::new("/nfs/run1/locks/t000001.lock"), &e);
        });
        let text = String::from_utf8(buf.0.lock().unwrap().clone()).unwrap();
        assert_eq!(text.lines().count(), 1, "{text}");
        assert!(
            text.contains("WARN") && text.contains("/nfs/run1/.lock: no file lock here"),
            "{text}"
        );
    }

    #[test]
    fn utc_dates_are_civil() {
        assert_eq!(format_utc(0), "1970-01-01 00:00:00 UTC");
        // 2000-02-29 (a leap day of a century year) 12:34:56.
        assert_eq!(format_utc(951_827_696), "2000-02-29 12:34:56 UTC");
        assert_eq!(format_utc(1_797_292_800), "2026-12-15 00:00:00 UTC");
    }
}
