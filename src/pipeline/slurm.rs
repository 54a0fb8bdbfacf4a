//! SLURM job chains over the stage commands: the cluster form of
//! `reconstruct`.
//!
//! Owns: turning a planned work directory (`manifest.json`) into sbatch
//! scripts (one per stage; tile, and mesh where the binary has a per-tile
//! mesh stage, are job arrays over tile ids), the
//! submission plan that chains them with `--dependency`, the resubmission
//! plan after failures, and the `slurm/jobs.json` record. Does not own:
//! running anything. Every contact with the scheduler goes through the
//! [`Scheduler`] trait, which the binary implements with `sbatch`,
//! `scontrol` and `squeue`; tests implement it in memory.
//!
//! Finished work is recognised from the work directory alone (the stages'
//! outputs and done markers, see [`Markers`]), never from SLURM accounting,
//! which needs slurmdbd and forgets pending-cancelled tasks. Because every
//! stage command skips finished work, resubmitting too much is only slow,
//! never wrong; the plans below still avoid it.
//!
//! Layout written into `DIR/slurm/`:
//!
//! ```text
//! 1-bucket.sbatch   only while bucket is not done
//! 2-tile.sbatch     #SBATCH --array=0-(T-1)
//! 3-stitch.sbatch
//! 4-mesh.sbatch     #SBATCH --array=0-(T-1); only if the binary has a
//!                   per-tile `mesh --id` stage (else merge meshes)
//! 5-merge.sbatch
//! submit.sh         the sbatch/scontrol calls of the last plan, for hand use
//! jobs.json         every job submitted for this work directory (history)
//! logs/             one log per job or array task: <stage>_<job>[_<task>].log
//! ```
//!
//! Resources when not given (`--mem`, `--time`), rounded up to whole MiB and
//! minutes and clamped below by [`MIN_MEM_MIB`] and [`MIN_TIME_MIN`]:
//!
//! - **Memory.** tile, stitch and mesh: the plan's estimate for the largest
//!   tile (`plan::summarize(..).memory_per_tile_max`, i.e. expected core +
//!   halo points times `TILE_BYTES_PER_POINT`) times [`MEM_SAFETY`] plus
//!   [`MEM_BASE_MIB`]. bucket: its own budget (`tiling.memory_mib`, or the
//!   bucket default) plus the base. merge, meshing per tile:
//!   [`MERGE_TILE_BYTES_PER_POINT`] per point of the largest tile (the
//!   streamed weld holds one tile mesh); in one process:
//!   [`MERGE_BYTES_PER_POINT`] per input point (it holds the output mesh);
//!   both times the safety factor, plus the base.
//! - **Time.** Points of the task divided by a planning throughput per CPU
//!   ([`TILE_POINTS_PER_CPU_S`] for tile and mesh over the largest tile's
//!   core + halo, [`STREAM_POINTS_PER_S`] for bucket and
//!   [`MERGE_POINTS_PER_S`] for merge over all points), times
//!   [`TIME_SAFETY`]; stitch gets the minimum.
//!   These are deliberately pessimistic: a killed-by-time task costs a
//!   resubmission, an over-long limit only costs queue priority.

use std::collections::BTreeSet;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::config::Config;
use crate::io::atomic::write_atomic;
use crate::tiling::consts::DEFAULT_BUCKET_MIB;
use crate::tiling::{plan, BucketRecord, Manifest, TilingError};

/// Smallest memory request written (MiB).
pub const MIN_MEM_MIB: u64 = 512;
/// Fixed memory added to every estimate: binary, allocator, I/O buffers.
pub const MEM_BASE_MIB: u64 = 256;
/// Factor on the plan's per-tile memory estimate.
pub const MEM_SAFETY: f64 = 1.5;
/// Planning bytes per input point that merge holds: the output mesh and
/// the stitched patch graph. It scales with the faces made per point, which
/// is highest on clean dense terrain: measured 405 B per point there (10 M
/// points, 8.7 M faces, 4.05 GB peak for `reconstruct --tiles 4x4`), against
/// 93 B on the noisy 60 k and 200 k point test scenes. The worst case is
/// planned for, since an under-request gets the task killed.
pub const MERGE_BYTES_PER_POINT: u64 = 420;
/// Planning bytes per point (core + halo) of the largest tile that the
/// streamed weld holds when meshing per tile: it keeps one tile mesh
/// (≈ 330 B per face) plus the seam vertices, and a tile makes at most
/// ≈ 1.26 faces per point (clean dense terrain at ρ = 0.35 σ). Measured
/// peaks: 85 MB at 3 M points (4×4), 314 MB at 100 M points (32 tiles of
/// ≤ 3.8 M points, 26.5 M faces).
pub const MERGE_TILE_BYTES_PER_POINT: u64 = 420;
/// Shortest time limit written (minutes).
pub const MIN_TIME_MIN: u64 = 15;
/// Planning throughput of the tile and mesh stages, points (core + halo)
/// per CPU-second. Measured: about 26 000 with one thread on a loaded
/// 2-core machine (load average 13), 60 k and 200 k point block scenes.
pub const TILE_POINTS_PER_CPU_S: f64 = 10_000.0;
/// Planning throughput of bucket (one streaming pass), points/s. Measured:
/// 450 000 on the same machine.
pub const STREAM_POINTS_PER_S: f64 = 200_000.0;
/// Planning throughput of merge, which meshes the stitched graph in one
/// process, input points/s. Measured: about 260 000 (marginal) on the
/// same machine, plus about 1.5 s fixed.
pub const MERGE_POINTS_PER_S: f64 = 50_000.0;
/// Factor on the time estimates.
pub const TIME_SAFETY: f64 = 3.0;

pub const JOBS_FORMAT: &str = "patchgraph-slurm-jobs";
pub const JOBS_VERSION: u32 = 1;
/// Sub-directory of the work directory holding scripts, logs, jobs.json.
pub const SLURM_DIR: &str = "slurm";
pub const JOBS_FILE: &str = "jobs.json";
pub const SUBMIT_FILE: &str = "submit.sh";
pub const LOG_DIR: &str = "logs";

/// Errors of script generation and submission planning.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum SlurmError {
    #[error(transparent)]
    Tiling(#[from] TilingError),
    #[error(transparent)]
    Write(#[from] crate::io::WriteError),
    #[error("{path}: {source}")]
    Fs {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{option} = {value:?}: {reason}")]
    BadOption {
        option: String,
        value: String,
        reason: String,
    },
    #[error("{path}: {message}")]
    JobsFile { path: PathBuf, message: String },
    #[error("the plan has no tiles")]
    NoTiles,
    #[error("`{command}` failed: {message}")]
    Scheduler { command: String, message: String },
}

/// The stages a chain runs, in order.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Stage {
    Bucket,
    Tile,
    Stitch,
    Mesh,
    Merge,
}

impl Stage {
    pub const ALL: [Stage; 5] = [
        Stage::Bucket,
        Stage::Tile,
        Stage::Stitch,
        Stage::Mesh,
        Stage::Merge,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Stage::Bucket => "bucket",
            Stage::Tile => "tile",
            Stage::Stitch => "stitch",
            Stage::Mesh => "mesh",
            Stage::Merge => "merge",
        }
    }

    /// True for the per-tile stages, which run as job arrays.
    pub fn is_array(self) -> bool {
        matches!(self, Stage::Tile | Stage::Mesh)
    }

    /// Script file name inside `DIR/slurm/`.
    pub fn script_name(self) -> String {
        let n = Stage::ALL.iter().position(|s| *s == self).unwrap_or(0) + 1;
        format!("{n}-{}.sbatch", self.name())
    }
}

/// Where the stages leave their outputs and done markers: the tiled
/// pipeline's layout (`tiles/tNNNNNN.pgtile`, `stitch/graph.pgstitch`,
/// merge's `-o`). Only presence is tested: every stage writes by rename,
/// so a present file is a finished one, and the scheduler's view must not
/// depend on the stages' file formats (the chain test drives it with a
/// stand-in stage). Staleness is the stages' own check: `tile --id` and
/// `mesh --id` recompute a result of another plan, configuration or seam
/// file, and `stitch` refuses tile results of another plan, naming them.
#[derive(Clone, Debug)]
pub struct Markers {
    pub work: PathBuf,
    /// The merged mesh (merge's `-o`).
    pub output: PathBuf,
}

/// Folder of the tile stage's per-tile results (`tNNNNNN.pgtile`).
pub const TILE_DIR: &str = "tiles";
/// Folder of the per-tile mesh stage's meshes (`tNNNNNN.pgmesh`).
pub const MESH_DIR: &str = crate::pipeline::tiled_mesh::MESH_DIR;
/// The stitch stage's result, written last by stitch.
pub const STITCH_DONE: &str = "stitch/graph.pgstitch";

impl Markers {
    pub fn tile_done(&self, id: u32) -> PathBuf {
        self.work.join(TILE_DIR).join(format!("t{id:06}.pgtile"))
    }
    pub fn mesh_done(&self, id: u32) -> PathBuf {
        crate::pipeline::tiled_mesh::tile_mesh_path(&self.work, id)
    }
    pub fn stitch_done(&self) -> PathBuf {
        self.work.join(STITCH_DONE)
    }
}

/// What is finished in a work directory, per stage.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct WorkState {
    pub tiles: u32,
    /// Whether the chain has a per-tile mesh array between stitch and
    /// merge (else merge meshes the stitched graph itself).
    pub mesh_array: bool,
    pub bucket_done: bool,
    pub tile_done: Vec<bool>,
    pub stitch_done: bool,
    pub mesh_done: Vec<bool>,
    pub merge_done: bool,
}

impl WorkState {
    /// Looks at the work directory. Bucket counts as done only if
    /// `bucket.json` follows the current manifest.
    pub fn inspect(
        manifest: &Manifest,
        manifest_hash: &str,
        markers: &Markers,
        mesh_array: bool,
    ) -> WorkState {
        let tiles = manifest.tiles.len() as u32;
        let bucket_done = matches!(
            BucketRecord::load(&markers.work),
            Ok(Some(r)) if r.manifest_hash == manifest_hash
        );
        WorkState {
            tiles,
            mesh_array,
            bucket_done,
            tile_done: (0..tiles).map(|i| markers.tile_done(i).is_file()).collect(),
            stitch_done: markers.stitch_done().is_file(),
            mesh_done: (0..tiles).map(|i| markers.mesh_done(i).is_file()).collect(),
            merge_done: markers.output.is_file(),
        }
    }

    /// The stages of the chain, in order.
    pub fn stages(&self) -> Vec<Stage> {
        Stage::ALL
            .into_iter()
            .filter(|s| *s != Stage::Mesh || self.mesh_array)
            .collect()
    }

    /// Unfinished task indices of a stage (`[0]` or `[]` for single jobs;
    /// none for a stage not in the chain).
    pub fn missing(&self, stage: Stage) -> Vec<u32> {
        if !self.stages().contains(&stage) {
            return Vec::new();
        }
        let single = |done: bool| if done { vec![] } else { vec![0] };
        let per_tile = |done: &[bool]| {
            (0..self.tiles)
                .filter(|&i| !done.get(i as usize).copied().unwrap_or(false))
                .collect()
        };
        match stage {
            Stage::Bucket => single(self.bucket_done),
            Stage::Tile => per_tile(&self.tile_done),
            Stage::Stitch => single(self.stitch_done),
            Stage::Mesh => per_tile(&self.mesh_done),
            Stage::Merge => single(self.merge_done),
        }
    }
}

/// Options of script generation.
#[derive(Clone, Debug)]
pub struct SlurmOptions {
    /// Absolute path of the patchgraph binary the tasks run.
    pub exe: PathBuf,
    /// Absolute work directory (must be on a file system every node sees).
    pub work: PathBuf,
    /// Absolute path of the merged mesh.
    pub output: PathBuf,
    /// Options placed before every stage subcommand (`--config`, `--set`).
    pub stage_args: Vec<String>,
    pub partition: Option<String>,
    /// SLURM time limit, verbatim (e.g. `90`, `2:00:00`, `1-00:00:00`).
    pub time: Option<String>,
    /// SLURM memory per node, verbatim (e.g. `8G`, `4000M`).
    pub mem: Option<String>,
    /// CPUs per task, also passed as `--threads`.
    pub cpus: u32,
}

/// One generated sbatch script.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct JobScript {
    pub stage: Stage,
    pub file_name: String,
    /// `--array` value for array stages.
    pub array: Option<String>,
    pub mem: String,
    pub time: String,
    pub text: String,
}

/// `[0, 1, 2, 5, 7, 8]` → `"0-2,5,7-8"` (SLURM's `--array` syntax).
/// Sorts and deduplicates first.
pub fn array_spec(indices: &[u32]) -> String {
    let set: BTreeSet<u32> = indices.iter().copied().collect();
    let mut out = String::new();
    let mut it = set.into_iter().peekable();
    while let Some(lo) = it.next() {
        let mut hi = lo;
        while it.peek() == Some(&(hi + 1)) {
            hi += 1;
            it.next();
        }
        if !out.is_empty() {
            out.push(',');
        }
        if hi == lo {
            let _ = write!(out, "{lo}");
        } else {
            let _ = write!(out, "{lo}-{hi}");
        }
    }
    out
}

/// Quotes one word for bash: unchanged if it is made of safe characters,
/// else in single quotes with embedded `'` written as `'\''`.
pub fn shell_quote(s: &str) -> String {
    let safe = |c: char| c.is_ascii_alphanumeric() || "_./:=@%+,-".contains(c);
    if !s.is_empty() && s.chars().all(safe) {
        s.to_string()
    } else {
        format!("'{}'", s.replace('\'', r"'\''"))
    }
}

/// A path for an `#SBATCH` line, `file` (a SLURM file-name pattern)
/// appended: sbatch honours double quotes there, but not escapes, and `%`
/// is its pattern character.
fn directive_path(dir: &Path, file: &str) -> Result<String, SlurmError> {
    let s = dir.to_string_lossy();
    if s.contains(['"', '\\', '\n', '%']) {
        return Err(SlurmError::BadOption {
            option: "--work".into(),
            value: s.into_owned(),
            reason: "a path in #SBATCH lines cannot contain '\"', '\\', '%' or a newline".into(),
        });
    }
    if file.is_empty() {
        Ok(format!("\"{s}\""))
    } else {
        Ok(format!("\"{}\"", dir.join(file).to_string_lossy()))
    }
}

fn check_directive(option: &str, v: &str, ok: impl Fn(char) -> bool) -> Result<(), SlurmError> {
    if v.is_empty() || !v.chars().all(ok) {
        return Err(SlurmError::BadOption {
            option: option.into(),
            value: v.into(),
            reason: "not a valid SLURM value here".into(),
        });
    }
    Ok(())
}

fn mib(bytes: f64) -> u64 {
    (bytes / (1024.0 * 1024.0)).ceil() as u64
}

/// `--mem` value for a stage from the plan (see the module doc).
pub fn derived_mem_mib(stage: Stage, manifest: &Manifest, cfg: &Config) -> u64 {
    let per_tile = plan::summarize(manifest, Vec::new()).memory_per_tile_max as f64;
    let est = match stage {
        Stage::Tile | Stage::Stitch | Stage::Mesh => mib(per_tile * MEM_SAFETY) + MEM_BASE_MIB,
        Stage::Bucket => {
            let budget = match cfg.tiling.memory_mib {
                0 => DEFAULT_BUCKET_MIB,
                m => m,
            };
            budget + MEM_BASE_MIB
        }
        // Per tile, merge streams the weld and holds one tile mesh; in one
        // process it holds the whole output mesh.
        Stage::Merge if cfg.tiling.mesh_per_tile(manifest.total_points) => {
            let largest = plan::summarize(manifest, Vec::new()).points_max as f64;
            mib(largest * MERGE_TILE_BYTES_PER_POINT as f64 * MEM_SAFETY) + MEM_BASE_MIB
        }
        Stage::Merge => {
            mib(manifest.total_points as f64 * MERGE_BYTES_PER_POINT as f64 * MEM_SAFETY)
                + MEM_BASE_MIB
        }
    };
    est.max(MIN_MEM_MIB)
}

/// `--time` minutes for a stage from the plan (see the module doc).
pub fn derived_time_min(stage: Stage, manifest: &Manifest, cpus: u32) -> u64 {
    let per_tile = plan::summarize(manifest, Vec::new()).points_max as f64;
    let secs = match stage {
        Stage::Tile | Stage::Mesh => per_tile / (TILE_POINTS_PER_CPU_S * f64::from(cpus.max(1))),
        // Stitch sees the halo-band patches of every tile, far fewer than a
        // tile's points; the minimum covers it.
        Stage::Stitch => 0.0,
        Stage::Bucket => manifest.total_points as f64 / STREAM_POINTS_PER_S,
        Stage::Merge => manifest.total_points as f64 / MERGE_POINTS_PER_S,
    };
    ((secs * TIME_SAFETY / 60.0).ceil() as u64).max(MIN_TIME_MIN)
}

/// Minutes as SLURM's `D-HH:MM:SS`.
pub fn format_time(min: u64) -> String {
    let (d, h, m) = (min / 1440, (min / 60) % 24, min % 60);
    format!("{d}-{h:02}:{m:02}:00")
}

/// The stage's command line (quoted for bash).
fn stage_command(stage: Stage, opts: &SlurmOptions) -> String {
    let mut words: Vec<String> = vec![opts.exe.to_string_lossy().into_owned()];
    words.extend(opts.stage_args.iter().cloned());
    words.push("--threads".into());
    words.push(opts.cpus.max(1).to_string());
    words.push(stage.name().into());
    words.push("--work".into());
    words.push(opts.work.to_string_lossy().into_owned());
    if stage == Stage::Merge {
        words.push("-o".into());
        words.push(opts.output.to_string_lossy().into_owned());
    }
    let mut line = words
        .iter()
        .map(|w| shell_quote(w))
        .collect::<Vec<_>>()
        .join(" ");
    if stage.is_array() {
        line.push_str(" --id \"$SLURM_ARRAY_TASK_ID\"");
    }
    line
}

/// `mesh --prepare` (seam curves and per-tile inputs, once), run by the
/// stitch job when the chain has a mesh array.
fn prepare_command(opts: &SlurmOptions) -> String {
    let line = stage_command(Stage::Mesh, opts);
    let array = " --id \"$SLURM_ARRAY_TASK_ID\"";
    format!("{} --prepare", line.strip_suffix(array).unwrap_or(&line))
}

/// The scripts for the stages still to run: bucket only if not done, then
/// tile (array), stitch, mesh (array, if in the chain), merge. An array
/// covers the tiles without a result: `0-(T-1)` on a fresh work
/// directory, fewer on a partly finished one (finished tiles are never
/// run again; an array stage with nothing left gets no script). stitch and
/// merge are always written: they are cheap next to the tiles.
pub fn generate(
    manifest: &Manifest,
    state: &WorkState,
    cfg: &Config,
    opts: &SlurmOptions,
) -> Result<Vec<JobScript>, SlurmError> {
    if manifest.tiles.is_empty() {
        return Err(SlurmError::NoTiles);
    }
    if let Some(p) = &opts.partition {
        check_directive("--partition", p, |c| {
            c.is_ascii_alphanumeric() || "_-.,".contains(c)
        })?;
    }
    if let Some(t) = &opts.time {
        check_directive("--time", t, |c| c.is_ascii_digit() || ":-".contains(c))?;
    }
    if let Some(m) = &opts.mem {
        check_directive("--mem", m, |c| c.is_ascii_digit() || "KMGTkmgt".contains(c))?;
    }
    let logs = opts.work.join(SLURM_DIR).join(LOG_DIR);
    let mut out = Vec::new();
    for stage in state.stages() {
        let missing = state.missing(stage);
        if (stage == Stage::Bucket || stage.is_array()) && missing.is_empty() {
            continue;
        }
        let mem = match &opts.mem {
            Some(m) => m.clone(),
            None => format!("{}M", derived_mem_mib(stage, manifest, cfg)),
        };
        let time = match &opts.time {
            Some(t) => t.clone(),
            None => format_time(derived_time_min(stage, manifest, opts.cpus)),
        };
        let array = stage.is_array().then(|| array_spec(&missing));
        let log_name = if stage.is_array() {
            format!("{}_%A_%a.log", stage.name())
        } else {
            format!("{}_%j.log", stage.name())
        };
        let mut text = String::from("#!/bin/bash\n");
        let _ = writeln!(text, "#SBATCH --job-name=pg-{}", stage.name());
        if let Some(a) = &array {
            let _ = writeln!(text, "#SBATCH --array={a}");
        }
        let _ = writeln!(text, "#SBATCH --cpus-per-task={}", opts.cpus.max(1));
        let _ = writeln!(text, "#SBATCH --mem={mem}");
        let _ = writeln!(text, "#SBATCH --time={time}");
        if let Some(p) = &opts.partition {
            let _ = writeln!(text, "#SBATCH --partition={p}");
        }
        let _ = writeln!(text, "#SBATCH --chdir={}", directive_path(&opts.work, "")?);
        let _ = writeln!(
            text,
            "#SBATCH --output={}",
            directive_path(&logs, &log_name)?
        );
        let _ = writeln!(
            text,
            "# Written by `patchgraph slurm` for {} tiles; rerun it rather than edit.\n\
             # The stage command is idempotent: finished work is skipped.\n\
             set -euo pipefail",
            manifest.tiles.len()
        );
        if stage == Stage::Stitch && state.mesh_array {
            // The seam curves and per-tile mesh inputs are computed once,
            // here, so the mesh array's tasks each load only their slice.
            let _ = writeln!(text, "{}", stage_command(stage, opts));
            let _ = writeln!(text, "exec {}", prepare_command(opts));
        } else {
            let _ = writeln!(text, "exec {}", stage_command(stage, opts));
        }
        out.push(JobScript {
            stage,
            file_name: stage.script_name(),
            array,
            mem,
            time,
            text,
        });
    }
    Ok(out)
}

/// Writes the scripts (atomically) into `DIR/slurm/`, removes stage
/// scripts of an earlier call that this one does not write (so no script
/// for finished work lies around to be submitted by hand), and creates
/// `logs/`.
pub fn write_scripts(work: &Path, scripts: &[JobScript]) -> Result<PathBuf, SlurmError> {
    let dir = work.join(SLURM_DIR);
    let logs = dir.join(LOG_DIR);
    std::fs::create_dir_all(&logs).map_err(|source| SlurmError::Fs {
        path: logs.clone(),
        source,
    })?;
    for s in scripts {
        write_atomic(&dir.join(&s.file_name), s.text.as_bytes())?;
    }
    for stage in Stage::ALL {
        let name = stage.script_name();
        if scripts.iter().all(|s| s.file_name != name) {
            let p = dir.join(&name);
            match std::fs::remove_file(&p) {
                Err(e) if e.kind() != std::io::ErrorKind::NotFound => {
                    return Err(SlurmError::Fs { path: p, source: e })
                }
                _ => {}
            }
        }
    }
    Ok(dir)
}

/// A job another action waits for.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum JobRef {
    /// A job already in the queue.
    Queued(String),
    /// The job the `Submit` action at this index will create.
    New(usize),
}

/// One dependency: `afterok` for jobs that must all succeed, `afterany` for
/// old jobs known to contain a failed task (their successful tasks are what
/// is waited for; the failed ones are resubmitted separately).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Dep {
    pub ok: bool,
    pub job: JobRef,
}

/// One scheduler call of a submission plan.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Action {
    /// `sbatch --parsable [--array=A] [--dependency=D] SCRIPT`.
    Submit {
        stage: Stage,
        script: String,
        array: Option<String>,
        after: Vec<Dep>,
    },
    /// `scontrol update JobId=J Dependency=D` (empty D clears it).
    Repoint {
        stage: Stage,
        job_id: String,
        after: Vec<Dep>,
    },
}

/// The `--dependency` value, given the ids of the jobs submitted so far
/// (indexed by action index).
fn dependency(after: &[Dep], ids: &dyn Fn(usize) -> String) -> String {
    after
        .iter()
        .map(|d| {
            let id = match &d.job {
                JobRef::Queued(j) => j.clone(),
                JobRef::New(i) => ids(*i),
            };
            format!("{}:{id}", if d.ok { "afterok" } else { "afterany" })
        })
        .collect::<Vec<_>>()
        .join(",")
}

/// The plan for a fresh chain: every script, each after the previous one.
pub fn initial_actions(scripts: &[JobScript]) -> Vec<Action> {
    scripts
        .iter()
        .enumerate()
        .map(|(i, s)| Action::Submit {
            stage: s.stage,
            script: s.file_name.clone(),
            array: None,
            after: if i == 0 {
                vec![]
            } else {
                vec![Dep {
                    ok: true,
                    job: JobRef::New(i - 1),
                }]
            },
        })
        .collect()
}

/// State of one queued job or array task, as far as planning cares.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum TaskState {
    Running,
    /// Pending, for a reason that can still resolve.
    Pending,
    /// Pending on a dependency that can never be satisfied.
    Stuck,
}

/// One line of the queue for a job: the array index (None for a plain job)
/// and its state. A job that has left the queue has no lines.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct QueuedTask {
    pub index: Option<u32>,
    pub state: TaskState,
}

/// The plan after failures. Walks the stages in order; for each:
///
/// - its jobs still in the queue keep their tasks (nothing running or
///   pending is submitted twice); a queued job with pending tasks is
///   re-pointed at the upstream producers when it is stuck or when its
///   upstream got a new job;
/// - the unfinished indices that no queued task covers are submitted anew
///   (`--array=3,7` for arrays), after the upstream producers;
/// - the producers downstream waits for are then: the queued jobs of this
///   stage (`afterany`, since an old array may hold a failed task) and the
///   new job (`afterok`). A finished stage with nothing queued produces
///   nothing to wait for.
///
/// `queue` answers for one job id; `script_of` names a stage's script
/// (missing means the stage has no script, e.g. bucket when done).
pub fn resubmit_actions(
    state: &WorkState,
    jobs: &JobsFile,
    queue: &mut dyn FnMut(&str) -> Result<Vec<QueuedTask>, SlurmError>,
) -> Result<Vec<Action>, SlurmError> {
    let mut actions = Vec::new();
    let mut upstream: Vec<Dep> = Vec::new();
    let mut upstream_changed = false;
    for stage in state.stages() {
        let missing = state.missing(stage);
        let mut producers = Vec::new();
        let mut active = BTreeSet::new();
        for rec in jobs.jobs.iter().filter(|r| r.stage == stage) {
            let tasks = queue(&rec.job_id)?;
            if tasks.is_empty() {
                continue;
            }
            let stuck = tasks.iter().any(|t| t.state == TaskState::Stuck);
            let pending = tasks.iter().any(|t| t.state != TaskState::Running);
            if pending && (stuck || upstream_changed) {
                actions.push(Action::Repoint {
                    stage,
                    job_id: rec.job_id.clone(),
                    after: upstream.clone(),
                });
            }
            active.extend(tasks.iter().map(|t| t.index.unwrap_or(0)));
            producers.push(Dep {
                ok: false,
                job: JobRef::Queued(rec.job_id.clone()),
            });
        }
        let todo: Vec<u32> = missing
            .iter()
            .copied()
            .filter(|i| !active.contains(i))
            .collect();
        upstream_changed = !todo.is_empty();
        if !todo.is_empty() {
            actions.push(Action::Submit {
                stage,
                script: stage.script_name(),
                array: stage.is_array().then(|| array_spec(&todo)),
                after: upstream.clone(),
            });
            producers.push(Dep {
                ok: true,
                job: JobRef::New(actions.len() - 1),
            });
        }
        upstream = producers;
    }
    Ok(actions)
}

/// Parses `squeue -h -r -j ID -o '%i|%T|%r'` output. Array tasks print as
/// `ID_IDX` (or `ID_[3-5,7]` if not expanded); `RUNNING`, `COMPLETING`,
/// `CONFIGURING`, `SUSPENDED` count as running; a pending task whose reason
/// is `DependencyNeverSatisfied` is stuck. Lines that do not parse are
/// skipped (squeue may print warnings).
pub fn parse_squeue(text: &str) -> Vec<QueuedTask> {
    let mut out = Vec::new();
    for line in text.lines() {
        let mut f = line.trim().split('|');
        let (Some(id), Some(st), reason) = (f.next(), f.next(), f.next().unwrap_or("")) else {
            continue;
        };
        let state = match st.trim() {
            "RUNNING" | "COMPLETING" | "CONFIGURING" | "SUSPENDED" | "STAGE_OUT" => {
                TaskState::Running
            }
            _ if reason.trim() == "DependencyNeverSatisfied" => TaskState::Stuck,
            _ => TaskState::Pending,
        };
        let indices: Vec<Option<u32>> = match id.trim().split_once('_') {
            None => vec![None],
            Some((_, idx)) => {
                let idx = idx.trim_start_matches('[').trim_end_matches(']');
                let idx = idx.split('%').next().unwrap_or("");
                let mut v = Vec::new();
                for part in idx.split(',') {
                    let r = match part.split_once('-') {
                        Some((a, b)) => a.parse::<u32>().ok().zip(b.parse::<u32>().ok()),
                        None => part.parse::<u32>().ok().map(|a| (a, a)),
                    };
                    if let Some((a, b)) = r {
                        v.extend((a..=b).map(Some));
                    }
                }
                v
            }
        };
        out.extend(indices.into_iter().map(|index| QueuedTask { index, state }));
    }
    out
}

/// The scheduler: `sbatch`, `scontrol`, `squeue` in the binary, a fake in
/// tests.
pub trait Scheduler {
    /// Submits `script` (a file in `slurm_dir`, the submission directory);
    /// returns the job id.
    fn submit(
        &mut self,
        slurm_dir: &Path,
        script: &str,
        array: Option<&str>,
        dependency: Option<&str>,
    ) -> Result<String, SlurmError>;
    /// Replaces a pending job's dependency (empty clears it).
    fn set_dependency(&mut self, job_id: &str, dependency: &str) -> Result<(), SlurmError>;
    /// The job's tasks still in the queue (empty once it has left).
    fn queue(&mut self, job_id: &str) -> Result<Vec<QueuedTask>, SlurmError>;
}

/// One submitted job in `jobs.json`.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct JobRecord {
    pub stage: Stage,
    pub job_id: String,
    pub script: String,
    /// `--array` given on the command line (resubmissions), if any.
    pub array: Option<String>,
    pub dependency: Option<String>,
    /// 0 for the first chain, +1 per resubmission.
    pub round: u32,
}

/// `DIR/slurm/jobs.json`: every job submitted for the work directory.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct JobsFile {
    pub format: String,
    pub version: u32,
    /// Hash of the manifest the jobs were made for.
    pub manifest_hash: String,
    pub jobs: Vec<JobRecord>,
}

impl JobsFile {
    pub fn new(manifest_hash: &str) -> JobsFile {
        JobsFile {
            format: JOBS_FORMAT.into(),
            version: JOBS_VERSION,
            manifest_hash: manifest_hash.into(),
            jobs: Vec::new(),
        }
    }

    pub fn path(work: &Path) -> PathBuf {
        work.join(SLURM_DIR).join(JOBS_FILE)
    }

    /// Loads `DIR/slurm/jobs.json` if present.
    pub fn load(work: &Path) -> Result<Option<JobsFile>, SlurmError> {
        let path = JobsFile::path(work);
        let bytes = match std::fs::read(&path) {
            Ok(b) => b,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
            Err(source) => return Err(SlurmError::Fs { path, source }),
        };
        let f: JobsFile = serde_json::from_slice(&bytes).map_err(|e| SlurmError::JobsFile {
            path: path.clone(),
            message: e.to_string(),
        })?;
        if f.format != JOBS_FORMAT || f.version != JOBS_VERSION {
            return Err(SlurmError::JobsFile {
                path,
                message: format!(
                    "is {} version {}; this build reads {JOBS_FORMAT} version {JOBS_VERSION}",
                    f.format, f.version
                ),
            });
        }
        Ok(Some(f))
    }

    pub fn save(&self, work: &Path) -> Result<(), SlurmError> {
        let mut bytes = serde_json::to_vec_pretty(self).unwrap_or_default();
        bytes.push(b'\n');
        write_atomic(&JobsFile::path(work), &bytes)?;
        Ok(())
    }

    /// The next resubmission round.
    pub fn next_round(&self) -> u32 {
        self.jobs.iter().map(|j| j.round + 1).max().unwrap_or(0)
    }
}

/// Runs a plan; returns the records of the jobs it submitted, in order,
/// and the first error, after which it stops (the records then say what
/// is already in the queue, so the caller can still save them).
pub fn execute(
    actions: &[Action],
    slurm_dir: &Path,
    round: u32,
    sched: &mut dyn Scheduler,
) -> (Vec<JobRecord>, Result<(), SlurmError>) {
    let mut records = Vec::new();
    let r = execute_into(actions, slurm_dir, round, sched, &mut records);
    (records, r)
}

fn execute_into(
    actions: &[Action],
    slurm_dir: &Path,
    round: u32,
    sched: &mut dyn Scheduler,
    records: &mut Vec<JobRecord>,
) -> Result<(), SlurmError> {
    let mut ids: Vec<String> = Vec::with_capacity(actions.len());
    for a in actions {
        let lookup = |i: usize| ids.get(i).cloned().unwrap_or_default();
        match a {
            Action::Submit {
                stage,
                script,
                array,
                after,
            } => {
                let dep = dependency(after, &lookup);
                let dep = (!dep.is_empty()).then_some(dep);
                let id = sched.submit(slurm_dir, script, array.as_deref(), dep.as_deref())?;
                records.push(JobRecord {
                    stage: *stage,
                    job_id: id.clone(),
                    script: script.clone(),
                    array: array.clone(),
                    dependency: dep,
                    round,
                });
                ids.push(id);
            }
            Action::Repoint { job_id, after, .. } => {
                let dep = dependency(after, &lookup);
                sched.set_dependency(job_id, &dep)?;
                ids.push(String::new());
            }
        }
    }
    Ok(())
}

/// The plan as a bash script run from `DIR/slurm/` (what `submit.sh` holds
/// and what is printed without `--submit`).
pub fn render_shell(actions: &[Action], slurm_dir: &Path) -> String {
    let mut s = String::from(
        "#!/bin/bash\n# Submission plan written by `patchgraph slurm`.\nset -euo pipefail\n",
    );
    let _ = writeln!(s, "cd {}", shell_quote(&slurm_dir.to_string_lossy()));
    let var = |i: usize| format!("$J{i}");
    for (i, a) in actions.iter().enumerate() {
        match a {
            Action::Submit {
                script,
                array,
                after,
                ..
            } => {
                let mut cmd = format!("J{i}=$(sbatch --parsable");
                if let Some(a) = array {
                    let _ = write!(cmd, " --array={a}");
                }
                let dep = dependency(after, &var);
                if !dep.is_empty() {
                    let _ = write!(cmd, " --dependency={dep}");
                }
                let _ = write!(cmd, " {})", shell_quote(script));
                let _ = writeln!(s, "{cmd}; echo \"{script}: $J{i}\"");
            }
            Action::Repoint { job_id, after, .. } => {
                let dep = dependency(after, &var);
                let _ = writeln!(
                    s,
                    "scontrol update JobId={job_id} Dependency={}",
                    if dep.is_empty() { "\"\"".into() } else { dep }
                );
            }
        }
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::io::{MemorySource, PointSource};
    use crate::progress::Silent;
    use crate::tiling::{scan, PlanOptions};
    use std::collections::HashMap;

    fn manifest(cols: u32, rows: u32) -> Manifest {
        let mut pts = Vec::new();
        for i in 0..60 {
            for j in 0..40 {
                pts.push([i as f64 * 0.5, j as f64 * 0.5, 0.1 * (i % 3) as f64]);
            }
        }
        let mut src: Vec<Box<dyn PointSource>> = vec![Box::new(MemorySource::new("m", pts))];
        let s = scan(&mut src, 4096, &Silent).unwrap();
        let cfg = Config::default()
            .with_overrides(&["patch.sigma=0.5"])
            .unwrap();
        let opts = PlanOptions {
            tiles: Some((cols, rows)),
            dry_run: false,
            ..PlanOptions::default()
        };
        crate::tiling::plan::plan(&s, &cfg, &opts).unwrap().0
    }

    fn opts(work: &Path) -> SlurmOptions {
        SlurmOptions {
            exe: PathBuf::from("/opt/pg bin/patchgraph"),
            work: work.to_path_buf(),
            output: work.join("out mesh.ply"),
            stage_args: vec![
                "--config".into(),
                "/etc/my cfg.toml".into(),
                "--set".into(),
                "mesh.x='a b'".into(),
            ],
            partition: Some("debug".into()),
            time: None,
            mem: None,
            cpus: 2,
        }
    }

    fn state(tiles: u32) -> WorkState {
        WorkState {
            tiles,
            mesh_array: true,
            bucket_done: false,
            tile_done: vec![false; tiles as usize],
            stitch_done: false,
            mesh_done: vec![false; tiles as usize],
            merge_done: false,
        }
    }

    #[test]
    fn squeue_lines_parse() {
        let q = parse_squeue(
            "12_3|RUNNING|None\n12_[5-6,9%2]|PENDING|Dependency\n13|PENDING|DependencyNeverSatisfied\nwarning\n",
        );
        let idx: Vec<Option<u32>> = q.iter().map(|t| t.index).collect();
        assert_eq!(idx, [Some(3), Some(5), Some(6), Some(9), None]);
        assert_eq!(q[0].state, TaskState::Running);
        assert_eq!(q[1].state, TaskState::Pending);
        assert_eq!(q[4].state, TaskState::Stuck);
        assert!(parse_squeue("").is_empty());
    }

    #[test]
    fn array_spec_compresses_runs() {
        assert_eq!(array_spec(&[0, 1, 2, 5, 7, 8]), "0-2,5,7-8");
        assert_eq!(array_spec(&[7, 3]), "3,7");
        assert_eq!(array_spec(&[4, 4, 4]), "4");
        assert_eq!(array_spec(&[]), "");
    }

    #[test]
    fn quoting_survives_bash() {
        assert_eq!(shell_quote("/a/b-c_d.ply"), "/a/b-c_d.ply");
        assert_eq!(shell_quote("/a b/c"), "'/a b/c'");
        assert_eq!(shell_quote("it's"), r"'it'\''s'");
        assert_eq!(shell_quote(""), "''");
        // Round trip through a real shell where there is one.
        let words = ["/tmp/a b/c d", "it's $HOME", "x\"y", "*", ""];
        let line = words
            .iter()
            .map(|w| shell_quote(w))
            .collect::<Vec<_>>()
            .join(" ");
        if let Ok(out) = std::process::Command::new("bash")
            .arg("-c")
            .arg(format!("printf '%s\\n' {line}"))
            .output()
        {
            let got = String::from_utf8_lossy(&out.stdout);
            assert_eq!(got.lines().collect::<Vec<_>>(), words);
        }
    }

    #[test]
    fn scripts_form_the_chain_with_arrays_over_tiles() {
        let m = manifest(3, 2);
        let work = PathBuf::from("/shared/run 1");
        let cfg = Config::default();
        let st = state(6);
        let scripts = generate(&m, &st, &cfg, &opts(&work)).unwrap();
        let stages: Vec<Stage> = scripts.iter().map(|s| s.stage).collect();
        assert_eq!(stages, Stage::ALL);
        let tile = &scripts[1];
        assert_eq!(tile.array.as_deref(), Some("0-5"));
        assert!(tile.text.contains("#SBATCH --array=0-5\n"));
        assert!(tile.text.contains("#SBATCH --partition=debug\n"));
        assert!(tile.text.contains("#SBATCH --cpus-per-task=2\n"));
        assert!(tile.text.contains("#SBATCH --chdir=\"/shared/run 1\"\n"));
        assert!(tile
            .text
            .contains("#SBATCH --output=\"/shared/run 1/slurm/logs/tile_%A_%a.log\"\n"));
        assert!(tile.text.contains(
            "exec '/opt/pg bin/patchgraph' --config '/etc/my cfg.toml' --set 'mesh.x='\\''a b'\\''' \
             --threads 2 tile --work '/shared/run 1' --id \"$SLURM_ARRAY_TASK_ID\"\n"
        ), "{}", tile.text);
        let merge = &scripts[4];
        assert!(merge.array.is_none() && !merge.text.contains("--array"));
        assert!(merge
            .text
            .contains("merge --work '/shared/run 1' -o '/shared/run 1/out mesh.ply'\n"));
        // The chain: each job after the previous one.
        let acts = initial_actions(&scripts);
        let sh = render_shell(&acts, &work.join("slurm"));
        assert!(sh.contains("cd '/shared/run 1/slurm'\n"));
        assert!(sh.contains("J0=$(sbatch --parsable 1-bucket.sbatch)"));
        assert!(sh.contains("J1=$(sbatch --parsable --dependency=afterok:$J0 2-tile.sbatch)"));
        assert!(sh.contains("J4=$(sbatch --parsable --dependency=afterok:$J3 5-merge.sbatch)"));
        // Tiles 0, 2, 4, 5 finished: the tile array covers 1 and 3 only;
        // all finished: no tile script at all.
        let mut st3 = st.clone();
        st3.tile_done = vec![true, false, true, false, true, true];
        let s3 = generate(&m, &st3, &cfg, &opts(&work)).unwrap();
        assert!(
            s3[1].text.contains("#SBATCH --array=1,3\n"),
            "{}",
            s3[1].text
        );
        assert!(
            s3[3].text.contains("#SBATCH --array=0-5\n"),
            "mesh: all missing"
        );
        st3.tile_done = vec![true; 6];
        let s3 = generate(&m, &st3, &cfg, &opts(&work)).unwrap();
        assert!(s3.iter().all(|s| s.stage != Stage::Tile));
        assert_eq!(s3.len(), 4);
        // Bucket done: no bucket job, tile first and without dependency.
        let mut st2 = st.clone();
        st2.bucket_done = true;
        let s2 = generate(&m, &st2, &cfg, &opts(&work)).unwrap();
        assert_eq!(s2[0].stage, Stage::Tile);
        let a2 = initial_actions(&s2);
        assert!(matches!(&a2[0], Action::Submit { after, .. } if after.is_empty()));
        assert_eq!(a2.len(), 4);
    }

    #[test]
    fn without_a_mesh_stage_merge_follows_stitch() {
        let m = manifest(2, 2);
        let mut st = state(4);
        st.mesh_array = false;
        let scripts = generate(&m, &st, &Config::default(), &opts(Path::new("/w"))).unwrap();
        let names: Vec<&str> = scripts.iter().map(|s| s.file_name.as_str()).collect();
        assert_eq!(
            names,
            [
                "1-bucket.sbatch",
                "2-tile.sbatch",
                "3-stitch.sbatch",
                "5-merge.sbatch"
            ]
        );
        let sh = render_shell(&initial_actions(&scripts), Path::new("/w/slurm"));
        assert!(
            sh.contains("J3=$(sbatch --parsable --dependency=afterok:$J2 5-merge.sbatch)"),
            "{sh}"
        );
        // Tile 1 failed: resubmit it and re-point stitch; merge keeps
        // waiting for stitch. Mesh indices never count as missing.
        st.bucket_done = true;
        st.tile_done = vec![true, false, true, true];
        assert!(st.missing(Stage::Mesh).is_empty());
        let jf = jobs(&[
            (Stage::Tile, "10"),
            (Stage::Stitch, "11"),
            (Stage::Merge, "13"),
        ]);
        let mut q: HashMap<String, Vec<QueuedTask>> = HashMap::new();
        q.insert("11".into(), vec![pend(None, TaskState::Stuck)]);
        q.insert("13".into(), vec![pend(None, TaskState::Pending)]);
        let acts =
            resubmit_actions(&st, &jf, &mut |j| Ok(q.get(j).cloned().unwrap_or_default())).unwrap();
        let sh = render_shell(&acts, Path::new("/w/slurm"));
        assert_eq!(acts.len(), 2, "{sh}");
        assert!(
            sh.contains("J0=$(sbatch --parsable --array=1 2-tile.sbatch)"),
            "{sh}"
        );
        assert!(
            sh.contains("scontrol update JobId=11 Dependency=afterok:$J0"),
            "{sh}"
        );
    }

    #[test]
    fn executed_chain_passes_real_ids() {
        let m = manifest(2, 2);
        let scripts = generate(&m, &state(4), &Config::default(), &opts(Path::new("/w"))).unwrap();
        let mut fake = Fake::default();
        let (recs, r) = execute(
            &initial_actions(&scripts),
            Path::new("/w/slurm"),
            0,
            &mut fake,
        );
        r.unwrap();
        let deps: Vec<Option<&str>> = recs.iter().map(|r| r.dependency.as_deref()).collect();
        assert_eq!(
            deps,
            [
                None,
                Some("afterok:100"),
                Some("afterok:101"),
                Some("afterok:102"),
                Some("afterok:103")
            ]
        );
        assert_eq!(recs[3].job_id, "103");
        assert_eq!(
            fake.submitted[1],
            ("2-tile.sbatch".into(), None, Some("afterok:100".into()))
        );
    }

    #[test]
    fn resources_follow_the_plan_and_clamp() {
        let m = manifest(2, 2);
        let cfg = Config::default();
        // A tiny plan: every estimate is at its minimum.
        assert_eq!(derived_mem_mib(Stage::Tile, &m, &cfg), MIN_MEM_MIB);
        assert_eq!(derived_time_min(Stage::Tile, &m, 1), MIN_TIME_MIN);
        assert_eq!(
            derived_mem_mib(Stage::Bucket, &m, &cfg),
            DEFAULT_BUCKET_MIB + MEM_BASE_MIB
        );
        // Scale the expected counts: 10 M points per tile.
        let mut big = m.clone();
        for t in &mut big.tiles {
            t.expected_core = 9_000_000;
            t.expected_halo = 1_000_000;
        }
        big.total_points = 36_000_000;
        let bytes = 10_000_000.0 * crate::tiling::consts::TILE_BYTES_PER_POINT as f64;
        let want = (bytes * MEM_SAFETY / 1048576.0).ceil() as u64 + MEM_BASE_MIB;
        assert_eq!(derived_mem_mib(Stage::Tile, &big, &cfg), want);
        // Merge: one process holds the whole mesh; per tile it streams and
        // holds the largest tile's mesh.
        let mut whole = cfg.clone();
        whole.tiling.mesh = crate::config::MeshMode::Whole;
        let all = big.total_points as f64 * MERGE_BYTES_PER_POINT as f64;
        assert_eq!(
            derived_mem_mib(Stage::Merge, &big, &whole),
            (all * MEM_SAFETY / 1048576.0).ceil() as u64 + MEM_BASE_MIB
        );
        let mut tiles = cfg.clone();
        tiles.tiling.mesh = crate::config::MeshMode::Tiles;
        let one = 10_000_000.0 * MERGE_TILE_BYTES_PER_POINT as f64;
        assert_eq!(
            derived_mem_mib(Stage::Merge, &big, &tiles),
            (one * MEM_SAFETY / 1048576.0).ceil() as u64 + MEM_BASE_MIB
        );
        // 10 M / (10 000 * 2) s * 3 = 1500 s = 25 min.
        assert_eq!(derived_time_min(Stage::Tile, &big, 2), 25);
        assert_eq!(format_time(50), "0-00:50:00");
        assert_eq!(format_time(1441 + 60), "1-01:01:00");
        // Given values are used verbatim, bad ones refused.
        let mut o = opts(Path::new("/w"));
        o.mem = Some("8G".into());
        o.time = Some("2:00:00".into());
        let s = generate(&big, &state(4), &cfg, &o).unwrap();
        assert!(s[1]
            .text
            .contains("#SBATCH --mem=8G\n#SBATCH --time=2:00:00\n"));
        o.mem = Some("8 G; rm".into());
        assert!(matches!(
            generate(&big, &state(4), &cfg, &o),
            Err(SlurmError::BadOption { .. })
        ));
        let o = opts(Path::new("/w/100%"));
        assert!(matches!(
            generate(&big, &state(4), &cfg, &o),
            Err(SlurmError::BadOption { .. })
        ));
    }

    #[derive(Default)]
    struct Fake {
        next: u32,
        submitted: Vec<(String, Option<String>, Option<String>)>,
        repointed: Vec<(String, String)>,
        queue: HashMap<String, Vec<QueuedTask>>,
    }

    impl Scheduler for Fake {
        fn submit(
            &mut self,
            _: &Path,
            script: &str,
            array: Option<&str>,
            dep: Option<&str>,
        ) -> Result<String, SlurmError> {
            self.submitted
                .push((script.into(), array.map(Into::into), dep.map(Into::into)));
            self.next += 1;
            Ok((99 + self.next).to_string())
        }
        fn set_dependency(&mut self, job: &str, dep: &str) -> Result<(), SlurmError> {
            self.repointed.push((job.into(), dep.into()));
            Ok(())
        }
        fn queue(&mut self, job: &str) -> Result<Vec<QueuedTask>, SlurmError> {
            Ok(self.queue.get(job).cloned().unwrap_or_default())
        }
    }

    fn jobs(stages: &[(Stage, &str)]) -> JobsFile {
        let mut f = JobsFile::new("h");
        for (s, id) in stages {
            f.jobs.push(JobRecord {
                stage: *s,
                job_id: (*id).into(),
                script: s.script_name(),
                array: None,
                dependency: None,
                round: 0,
            });
        }
        f
    }

    fn pend(index: Option<u32>, state: TaskState) -> QueuedTask {
        QueuedTask { index, state }
    }

    #[test]
    fn resubmit_failed_tiles_repoints_the_stuck_stitch() {
        // Tiles 3 and 7 of 8 failed; stitch, mesh and merge wait.
        let mut st = state(8);
        st.bucket_done = true;
        for i in [0, 1, 2, 4, 5, 6] {
            st.tile_done[i] = true;
        }
        let jf = jobs(&[
            (Stage::Tile, "10"),
            (Stage::Stitch, "11"),
            (Stage::Mesh, "12"),
            (Stage::Merge, "13"),
        ]);
        let mut fake = Fake::default();
        fake.queue
            .insert("11".into(), vec![pend(None, TaskState::Stuck)]);
        fake.queue.insert(
            "12".into(),
            (0..8).map(|i| pend(Some(i), TaskState::Pending)).collect(),
        );
        fake.queue
            .insert("13".into(), vec![pend(None, TaskState::Pending)]);
        let q = fake.queue.clone();
        let acts =
            resubmit_actions(&st, &jf, &mut |j| Ok(q.get(j).cloned().unwrap_or_default())).unwrap();
        assert_eq!(acts.len(), 2, "{acts:?}");
        let (recs, r) = execute(&acts, Path::new("/w/slurm"), 1, &mut fake);
        r.unwrap();
        assert_eq!(
            fake.submitted,
            [("2-tile.sbatch".into(), Some("3,7".into()), None)]
        );
        assert_eq!(fake.repointed, [("11".into(), "afterok:100".into())]);
        assert_eq!(recs.len(), 1);
        assert_eq!(recs[0].round, 1);
    }

    #[test]
    fn resubmit_keeps_running_tasks_and_waits_for_them() {
        // Tile 1 failed, tile 2 still runs, tile 3 pends; stitch pends;
        // mesh and merge were cancelled by hand.
        let mut st = state(4);
        st.bucket_done = true;
        st.tile_done[0] = true;
        let jf = jobs(&[
            (Stage::Tile, "10"),
            (Stage::Stitch, "11"),
            (Stage::Mesh, "12"),
            (Stage::Merge, "13"),
        ]);
        let mut q: HashMap<String, Vec<QueuedTask>> = HashMap::new();
        q.insert(
            "10".into(),
            vec![
                pend(Some(2), TaskState::Running),
                pend(Some(3), TaskState::Pending),
            ],
        );
        q.insert("11".into(), vec![pend(None, TaskState::Pending)]);
        let acts =
            resubmit_actions(&st, &jf, &mut |j| Ok(q.get(j).cloned().unwrap_or_default())).unwrap();
        // Only tile 1 is new; the old array is waited for with afterany.
        let sh = render_shell(&acts, Path::new("/w/slurm"));
        assert!(
            sh.contains("J0=$(sbatch --parsable --array=1 2-tile.sbatch)"),
            "{sh}"
        );
        assert!(
            sh.contains("scontrol update JobId=11 Dependency=afterany:10,afterok:$J0"),
            "{sh}"
        );
        // Mesh and merge left the queue: resubmitted whole, after the
        // re-pointed stitch.
        assert!(
            sh.contains(
                "J2=$(sbatch --parsable --array=0-3 --dependency=afterany:11 4-mesh.sbatch)"
            ),
            "{sh}"
        );
        assert!(
            sh.contains("J3=$(sbatch --parsable --dependency=afterok:$J2 5-merge.sbatch)"),
            "{sh}"
        );
        assert_eq!(acts.len(), 4);
    }

    #[test]
    fn resubmit_from_a_work_dir_with_outputs_missing() {
        let dir = tempfile::tempdir().unwrap();
        let work = dir.path().join("work dir");
        std::fs::create_dir_all(work.join(TILE_DIR)).unwrap();
        std::fs::create_dir_all(work.join(MESH_DIR)).unwrap();
        std::fs::create_dir_all(work.join("stitch")).unwrap();
        let m = manifest(3, 2);
        let hash = m.save(&work).unwrap();
        let markers = Markers {
            work: work.clone(),
            output: work.join("mesh.ply"),
        };
        BucketRecord {
            format: "patchgraph-bucket".into(),
            version: 1,
            manifest_hash: hash.clone(),
            points_read: 0,
            tiles: vec![],
        }
        .save(&work)
        .unwrap();
        for i in 0..6 {
            std::fs::write(markers.tile_done(i), b"x").unwrap();
        }
        std::fs::write(markers.stitch_done(), b"x").unwrap();
        for i in [0, 1, 2, 4] {
            std::fs::write(markers.mesh_done(i), b"x").unwrap();
        }
        let st = WorkState::inspect(&m, &hash, &markers, true);
        assert!(st.bucket_done && st.stitch_done && !st.merge_done);
        assert_eq!(st.missing(Stage::Tile), Vec::<u32>::new());
        assert_eq!(st.missing(Stage::Mesh), [3, 5]);
        // A bucket.json of another manifest does not count.
        assert!(!WorkState::inspect(&m, "fnv1a64:other", &markers, true).bucket_done);
        // Everything left the queue: mesh 3,5 then merge.
        let jf = jobs(&[
            (Stage::Tile, "10"),
            (Stage::Mesh, "12"),
            (Stage::Merge, "13"),
        ]);
        let acts = resubmit_actions(&st, &jf, &mut |_| Ok(vec![])).unwrap();
        assert_eq!(
            acts,
            [
                Action::Submit {
                    stage: Stage::Mesh,
                    script: "4-mesh.sbatch".into(),
                    array: Some("3,5".into()),
                    after: vec![]
                },
                Action::Submit {
                    stage: Stage::Merge,
                    script: "5-merge.sbatch".into(),
                    array: None,
                    after: vec![Dep {
                        ok: true,
                        job: JobRef::New(0)
                    }]
                },
            ]
        );
        // Scripts and jobs.json land atomically in DIR/slurm.
        std::fs::create_dir_all(work.join(SLURM_DIR)).unwrap();
        std::fs::write(work.join(SLURM_DIR).join("2-tile.sbatch"), b"stale").unwrap();
        let scripts = generate(&m, &st, &Config::default(), &opts(&work)).unwrap();
        let names: Vec<&str> = scripts.iter().map(|s| s.file_name.as_str()).collect();
        assert_eq!(
            names,
            ["3-stitch.sbatch", "4-mesh.sbatch", "5-merge.sbatch"]
        );
        assert_eq!(scripts[1].array.as_deref(), Some("3,5"));
        let sd = write_scripts(&work, &scripts).unwrap();
        assert!(sd.join("4-mesh.sbatch").is_file() && sd.join(LOG_DIR).is_dir());
        assert!(!sd.join("2-tile.sbatch").exists(), "stale script removed");
        jf.save(&work).unwrap();
        assert_eq!(JobsFile::load(&work).unwrap(), Some(jf.clone()));
        assert_eq!(jf.next_round(), 1);
        // Nothing missing: nothing to do.
        let done = WorkState {
            merge_done: true,
            mesh_done: vec![true; 6],
            ..st
        };
        assert!(resubmit_actions(&done, &jf, &mut |_| Ok(vec![]))
            .unwrap()
            .is_empty());
    }
}
