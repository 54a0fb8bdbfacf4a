//! Subcommand glue: one file per subcommand, each with `Args` and `run`.

pub mod bar;
pub mod bucket;
pub mod config;
pub mod features;
pub mod gen;
pub mod info;
pub mod merge;
pub mod mesh;
pub mod patches;
pub mod plan;
pub mod reconstruct;
pub mod render;
pub mod scan;
pub mod slurm;
pub mod stitch;
pub mod tile;

use std::path::PathBuf;

use anyhow::Context;
use patchgraph::Config;

/// Options every subcommand takes.
#[derive(clap::Args, Clone, Debug)]
pub struct Global {
    /// TOML configuration file (see configs/).
    #[arg(long, global = true, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Override one configuration value, e.g. --set patch.sigma=0.05.
    #[arg(long = "set", global = true, value_name = "KEY=VALUE")]
    pub set: Vec<String>,
    /// Worker threads, 1 to 1024 (default, or 0: all cores).
    #[arg(long, global = true, value_parser = parse_threads)]
    pub threads: Option<usize>,
    /// Print no progress.
    #[arg(long, short, global = true)]
    pub quiet: bool,
    /// Memory budget, e.g. 2G or 1500M (sets tiling.memory_mib; default: half
    /// the machine's RAM). `reconstruct` tiles the input when the in-memory
    /// path would exceed it; `bucket` and `tile --all` stay within it.
    #[arg(long, global = true, value_name = "SIZE")]
    pub memory: Option<String>,
}

impl Global {
    /// The configuration: file (or defaults), then --set overrides.
    pub fn load_config(&self) -> anyhow::Result<Config> {
        let base = match &self.config {
            Some(p) => Config::load(p).map_err(UsageError::from)?,
            None => Config::default(),
        };
        let mut cfg = base.with_overrides(&self.set).map_err(UsageError::from)?;
        if let Some(m) = &self.memory {
            cfg.tiling.memory_mib =
                patchgraph::config::parse_memory_mib(m).map_err(UsageError::from)?;
        }
        Ok(cfg)
    }

    /// Sets the global rayon pool size once.
    #[allow(dead_code)]
    pub fn init_threads(&self) -> anyhow::Result<()> {
        // 0 is rayon's own default: one thread per core.
        if let Some(n) = self.threads {
            rayon::ThreadPoolBuilder::new()
                .num_threads(n)
                .build_global()
                .context("cannot set up the thread pool")?;
        }
        Ok(())
    }
}

/// Most worker threads `--threads` takes: past this a pool only costs
/// (each thread's stack and scratch; 5 000 threads made a 60 k-point run
/// take minutes), and no machine this runs on has more cores.
const MAX_THREADS: usize = 1024;

fn parse_threads(s: &str) -> Result<usize, String> {
    let n: usize = s
        .trim()
        .parse()
        .map_err(|_| format!("{s}: expected a whole number of threads"))?;
    if n > MAX_THREADS {
        return Err(format!(
            "{n}: at most {MAX_THREADS} threads (0: one per core)"
        ));
    }
    Ok(n)
}

/// Checks a run's output paths before any heavy work, so a mistake costs
/// seconds and not the whole run: every mesh or lines output has a
/// format's extension (`.ply`, `.obj`), no output names an input or
/// another output (the run would overwrite the scan it reads, or one
/// output the other), and each output's folder exists (created like
/// `mkdir -p`) and takes a file. `meshes` are mesh and feature-line
/// outputs; `others` any further files (a JSON report, a PNG).
pub fn prepare_outputs(
    inputs: &[&std::path::Path],
    meshes: &[&std::path::Path],
    others: &[&std::path::Path],
) -> anyhow::Result<MadeDirs> {
    for m in meshes {
        patchgraph::io::check_mesh_output(m).map_err(UsageError::from)?;
    }
    check_distinct_inputs(inputs)?;
    let outputs: Vec<&std::path::Path> = meshes.iter().chain(others).copied().collect();
    for o in &outputs {
        if o.is_dir() {
            return Err(
                UsageError::Output(format!("{}: is a directory, not a file", o.display())).into(),
            );
        }
    }
    let ids: Vec<PathBuf> = inputs
        .iter()
        .chain(&outputs)
        .map(|p| file_identity(p))
        .collect();
    for (i, o) in outputs.iter().enumerate() {
        let k = inputs.len() + i;
        if let Some(j) = (0..k).find(|&j| ids[j] == ids[k]) {
            let what = if j < inputs.len() {
                "an input"
            } else {
                "another output"
            };
            return Err(UsageError::Output(format!(
                "{}: given as an output and as {what} ({}); the run would overwrite it",
                o.display(),
                if j < inputs.len() {
                    inputs[j]
                } else {
                    outputs[j - inputs.len()]
                }
                .display()
            ))
            .into());
        }
    }
    let mut made = MadeDirs(Vec::new());
    for p in &outputs {
        let dir = match p.parent().filter(|d| !d.as_os_str().is_empty()) {
            Some(d) => d,
            None => std::path::Path::new("."),
        };
        // The folders this call makes, deepest first.
        let mut missing = Some(dir);
        while let Some(d) = missing.filter(|d| !d.as_os_str().is_empty() && !d.exists()) {
            made.0.push(d.to_path_buf());
            missing = d.parent();
        }
        std::fs::create_dir_all(dir)
            .with_context(|| format!("{}: cannot create the output folder", dir.display()))?;
        // A scratch file that never has a name (O_TMPFILE) or loses it at
        // once: a folder that exists but takes no files (read-only, /proc)
        // fails here, not after the run, and a kill leaves nothing.
        patchgraph::io::atomic::anonymous_temp(dir)
            .with_context(|| format!("{}: cannot write into the output folder", dir.display()))?;
    }
    Ok(made)
}

/// The output folders [`prepare_outputs`] made, removed again when the
/// run ends with them still empty: a failed run leaves no trace of its
/// outputs, not even their folders. Hold it until the outputs are written.
#[must_use = "the folders are removed when this is dropped"]
pub struct MadeDirs(Vec<PathBuf>);

impl Drop for MadeDirs {
    fn drop(&mut self) {
        // Deepest first (outputs in sibling folders made them in any
        // order); a folder that got a file (or that a parallel run filled)
        // is not empty and stays.
        self.0
            .sort_by_key(|d| std::cmp::Reverse(d.components().count()));
        for d in &self.0 {
            let _ = std::fs::remove_dir(d);
        }
    }
}

/// Refuses an input given twice under any spelling (a link, `./a.las`
/// and `a.las`, overlapping shell globs): its points would be read twice,
/// and the doubled density would halve σ's spacing estimate and put two
/// samples on every surface point. Exit 2.
pub fn check_distinct_inputs(inputs: &[&std::path::Path]) -> anyhow::Result<()> {
    let ids: Vec<PathBuf> = inputs.iter().map(|p| file_identity(p)).collect();
    for k in 1..ids.len() {
        if let Some(j) = (0..k).find(|&j| ids[j] == ids[k]) {
            return Err(UsageError::Arg(format!(
                "{}: given twice as an input (also as {}); its points would be read twice",
                inputs[k].display(),
                inputs[j].display()
            ))
            .into());
        }
    }
    Ok(())
}

/// A path as the file system names it: the file itself if it exists
/// (links resolved), else its folder's canonical path and its name.
fn file_identity(p: &std::path::Path) -> PathBuf {
    if let Ok(c) = p.canonicalize() {
        return c;
    }
    let dir = p
        .parent()
        .filter(|d| !d.as_os_str().is_empty())
        .unwrap_or(std::path::Path::new("."));
    match (dir.canonicalize(), p.file_name()) {
        (Ok(d), Some(n)) => d.join(n),
        _ => std::path::absolute(p).unwrap_or_else(|_| p.to_path_buf()),
    }
}

/// A work directory locked exclusive by this run, created by it if it was
/// not there. A run that created the directory and fails before writing
/// anything into it (a missing or malformed input) removes it again on
/// drop, so it leaves no empty directory holding only the lock file.
pub struct LockedWork {
    lock: Option<patchgraph::tiling::WorkLock>,
    created: Option<PathBuf>,
}

impl LockedWork {
    /// Creates `work` if needed (like `mkdir -p`) and takes its lock
    /// exclusive.
    pub fn exclusive(work: &std::path::Path) -> anyhow::Result<LockedWork> {
        let created = (!work.exists()).then(|| work.to_path_buf());
        std::fs::create_dir_all(work)
            .with_context(|| format!("{}: cannot create the work directory", work.display()))?;
        let lock = match patchgraph::tiling::WorkLock::exclusive(work) {
            Ok(l) => l,
            Err(e) => {
                if let Some(dir) = &created {
                    remove_if_only_lock(dir);
                }
                return Err(e.into());
            }
        };
        Ok(LockedWork {
            lock: Some(lock),
            created,
        })
    }
}

impl Drop for LockedWork {
    fn drop(&mut self) {
        drop(self.lock.take());
        if let Some(dir) = &self.created {
            remove_if_only_lock(dir);
        }
    }
}

/// Removes `dir` if it holds nothing but the lock files.
fn remove_if_only_lock(dir: &std::path::Path) {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    let names: Vec<std::ffi::OsString> = entries
        .filter_map(|e| e.ok().map(|e| e.file_name()))
        .collect();
    let lock_only = names.iter().all(|n| {
        n == patchgraph::tiling::lock::LOCK_FILE
            || (n == patchgraph::tiling::lock::LOCKS_DIR
                && std::fs::read_dir(dir.join(n)).is_ok_and(|mut d| d.next().is_none()))
    });
    if lock_only {
        let _ = std::fs::remove_file(dir.join(patchgraph::tiling::lock::LOCK_FILE));
        let _ = std::fs::remove_dir(dir.join(patchgraph::tiling::lock::LOCKS_DIR));
        let _ = std::fs::remove_dir(dir);
    }
}

/// An error in how the tool was called (exit code 2).
#[derive(Debug, thiserror::Error)]
pub enum UsageError {
    #[error(transparent)]
    Config(#[from] patchgraph::config::ConfigError),
    /// An output path that cannot be right (no mesh format's extension,
    /// an input's name, another output's name, a directory).
    #[error("{0}")]
    Output(String),
    /// A command-line value that cannot be used (out of range, unknown
    /// name, malformed).
    #[error("{0}")]
    Arg(String),
    #[error(transparent)]
    Write(#[from] patchgraph::io::WriteError),
}

/// The error and its causes on one line.
pub fn one_line(e: &anyhow::Error) -> String {
    let mut s = e.to_string();
    for cause in e.chain().skip(1) {
        let c = cause.to_string();
        if !s.contains(&c) {
            s.push_str(": ");
            s.push_str(&c);
        }
    }
    s.replace('\n', " ")
}

/// Exit code for an error: 2 for usage/config errors, 1 otherwise.
pub fn exit_code(e: &anyhow::Error) -> u8 {
    if e.downcast_ref::<UsageError>().is_some() {
        2
    } else {
        1
    }
}
