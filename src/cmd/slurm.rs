//! `patchgraph slurm --work DIR [--submit] [--resubmit-failed]`: sbatch
//! scripts for the stage commands of a planned work directory, and their
//! submission as a dependency chain. Script generation and the submission
//! plans are `patchgraph::pipeline::slurm`; this file only runs `sbatch`,
//! `scontrol` and `squeue` (the [`Scheduler`] implementation) and prints.

use std::path::{Path, PathBuf};
use std::process::Command;

use anyhow::Context;
use patchgraph::io::atomic::write_atomic;
use patchgraph::pipeline::slurm::{
    self, parse_squeue, Action, JobsFile, Markers, QueuedTask, Scheduler, SlurmError, SlurmOptions,
    WorkState,
};
use patchgraph::tiling::Manifest;

use crate::cmd::{Global, UsageError};

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Work directory made by `patchgraph plan` (on a shared file system).
    #[arg(long)]
    pub work: PathBuf,
    /// Merged mesh the merge job writes [default: DIR/mesh.ply].
    #[arg(short, long)]
    pub output: Option<PathBuf>,
    /// SLURM partition for every job.
    #[arg(long)]
    pub partition: Option<String>,
    /// Time limit per job or task in SLURM syntax [default: from the plan].
    #[arg(long)]
    pub time: Option<String>,
    /// Memory per job or task in SLURM syntax, e.g. 8G [default: from the plan].
    #[arg(long)]
    pub mem: Option<String>,
    /// CPUs per task (also the stage's --threads).
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u32).range(1..))]
    pub cpus: u32,
    /// Submit the chain (sbatch --parsable) and record it in DIR/slurm/jobs.json.
    #[arg(long)]
    pub submit: bool,
    /// Plan only what is unfinished: tile/mesh indices without outputs, and
    /// re-point the waiting jobs of the last submission at the new ones.
    #[arg(long)]
    pub resubmit_failed: bool,
    /// Binary the jobs run [default: this patchgraph]. For tests.
    #[arg(long, hide = true)]
    pub exe: Option<PathBuf>,
}

/// `sbatch`, `scontrol` and `squeue` on the PATH.
struct SlurmCli;

fn call(cmd: &mut Command) -> Result<String, SlurmError> {
    let shown = format!("{cmd:?}").replace('"', "");
    let out = cmd.output().map_err(|e| SlurmError::Scheduler {
        command: shown.clone(),
        message: e.to_string(),
    })?;
    if !out.status.success() {
        return Err(SlurmError::Scheduler {
            command: shown,
            message: String::from_utf8_lossy(&out.stderr).trim().to_string(),
        });
    }
    Ok(String::from_utf8_lossy(&out.stdout).into_owned())
}

impl Scheduler for SlurmCli {
    fn submit(
        &mut self,
        slurm_dir: &Path,
        script: &str,
        array: Option<&str>,
        dependency: Option<&str>,
    ) -> Result<String, SlurmError> {
        let mut c = Command::new("sbatch");
        c.current_dir(slurm_dir).arg("--parsable");
        if let Some(a) = array {
            c.arg(format!("--array={a}"));
        }
        if let Some(d) = dependency {
            c.arg(format!("--dependency={d}"));
        }
        c.arg(script);
        let out = call(&mut c)?;
        // --parsable prints "ID" or "ID;CLUSTER".
        let id = out.trim().split(';').next().unwrap_or("").to_string();
        if id.is_empty() || !id.chars().all(|ch| ch.is_ascii_digit()) {
            return Err(SlurmError::Scheduler {
                command: format!("sbatch {script}"),
                message: format!("unexpected output {out:?}"),
            });
        }
        Ok(id)
    }

    fn set_dependency(&mut self, job_id: &str, dependency: &str) -> Result<(), SlurmError> {
        call(
            Command::new("scontrol")
                .arg("update")
                .arg(format!("JobId={job_id}"))
                .arg(format!("Dependency={dependency}")),
        )?;
        Ok(())
    }

    fn queue(&mut self, job_id: &str) -> Result<Vec<QueuedTask>, SlurmError> {
        match call(
            Command::new("squeue")
                .args(["-h", "-r", "-o", "%i|%T|%r", "-j"])
                .arg(job_id),
        ) {
            Ok(text) => Ok(parse_squeue(&text)),
            // Purged from slurmctld's memory (MinJobAge): it left the queue.
            Err(SlurmError::Scheduler { message, .. }) if message.contains("Invalid job id") => {
                Ok(Vec::new())
            }
            Err(e) => Err(e),
        }
    }
}

fn absolute(p: &Path) -> anyhow::Result<PathBuf> {
    std::path::absolute(p).with_context(|| format!("{}: cannot make absolute", p.display()))
}

pub fn run(args: Args, global: &Global) -> anyhow::Result<()> {
    let cfg = global.load_config()?;
    let work = absolute(&args.work)?;
    let (manifest, hash) = Manifest::load(&work)?;
    let output = match &args.output {
        Some(o) => absolute(o)?,
        None => work.join("mesh.ply"),
    };
    let exe = match &args.exe {
        Some(e) => absolute(e)?,
        None => std::env::current_exe().context("cannot find the patchgraph binary")?,
    };
    // The tasks run elsewhere: the options that shape the result go along,
    // with the config file made absolute.
    let mut stage_args = Vec::new();
    if let Some(c) = &global.config {
        stage_args.push("--config".to_string());
        stage_args.push(absolute(c)?.to_string_lossy().into_owned());
    }
    for s in &global.set {
        stage_args.push("--set".to_string());
        stage_args.push(s.clone());
    }
    let opts = SlurmOptions {
        exe,
        work: work.clone(),
        output: output.clone(),
        stage_args,
        partition: args.partition.clone(),
        time: args.time.clone(),
        mem: args.mem.clone(),
        cpus: args.cpus,
    };
    let markers = Markers {
        work: work.clone(),
        output,
    };
    let mesh_array = cfg.tiling.mesh_per_tile(manifest.total_points) && has_mesh_stage(&opts.exe);
    let state = WorkState::inspect(&manifest, &hash, &markers, mesh_array);
    let scripts = slurm::generate(&manifest, &state, &cfg, &opts).map_err(bad_option)?;
    let dir = slurm::write_scripts(&work, &scripts)?;

    let previous = JobsFile::load(&work)?.filter(|j| j.manifest_hash == hash);
    let mut sched = SlurmCli;
    let actions = if args.resubmit_failed {
        let jobs = previous.clone().unwrap_or_else(|| JobsFile::new(&hash));
        slurm::resubmit_actions(&state, &jobs, &mut |id| sched.queue(id))?
    } else {
        slurm::initial_actions(&scripts)
    };
    let shell = slurm::render_shell(&actions, &dir);
    write_atomic(&dir.join(slurm::SUBMIT_FILE), shell.as_bytes())?;

    for s in &scripts {
        println!(
            "{}  {}mem {} time {}",
            dir.join(&s.file_name).display(),
            s.array
                .as_ref()
                .map(|a| format!("array {a}  "))
                .unwrap_or_default(),
            s.mem,
            s.time
        );
    }
    if actions.is_empty() {
        println!("nothing to submit: every stage is finished or still queued");
        return Ok(());
    }
    if !args.submit {
        println!(
            "\nto submit ({} calls), run: bash {}\nor rerun with --submit. The plan:",
            actions.len(),
            dir.join(slurm::SUBMIT_FILE).display()
        );
        for line in shell.lines().filter(|l| !l.starts_with('#')) {
            println!("  {line}");
        }
        return Ok(());
    }
    let round = previous.as_ref().map_or(0, |p| p.next_round());
    let mut jobs = match (args.resubmit_failed, previous) {
        (true, Some(p)) => p,
        _ => JobsFile::new(&hash),
    };
    let (records, result) = slurm::execute(&actions, &dir, round, &mut sched);
    if let Err(e) = result {
        // Record what did reach the queue, so a rerun can pick it up.
        let n = records.len();
        jobs.jobs.extend(records);
        jobs.save(&work)?;
        return Err(e).with_context(|| {
            format!(
                "submission stopped after {n} job(s); they are recorded in {}",
                JobsFile::path(&work).display()
            )
        });
    }
    // In plan order: each Submit made the next record.
    let mut submitted = records.iter();
    for a in &actions {
        match a {
            Action::Repoint { stage, job_id, .. } => {
                println!("re-pointed {} job {job_id}", stage.name())
            }
            Action::Submit { .. } => {
                if let Some(r) = submitted.next() {
                    println!(
                        "submitted {} job {}{}{}",
                        r.stage.name(),
                        r.job_id,
                        r.array
                            .as_ref()
                            .map(|a| format!(" --array={a}"))
                            .unwrap_or_default(),
                        r.dependency
                            .as_ref()
                            .map(|d| format!(" --dependency={d}"))
                            .unwrap_or_default()
                    );
                }
            }
        }
    }
    jobs.jobs.extend(records);
    jobs.save(&work)?;
    println!("recorded in {}", JobsFile::path(&work).display());
    Ok(())
}

/// Whether the binary the jobs run has a per-tile `mesh --id` stage (then
/// the chain gets a mesh array before merge; otherwise merge meshes the
/// stitched graph in one job). Asked of the binary itself, so scripts
/// always match the binary they run.
fn has_mesh_stage(exe: &Path) -> bool {
    Command::new(exe)
        .args(["mesh", "--help"])
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .status()
        .is_ok_and(|s| s.success())
}

/// Bad option values are usage errors (exit code 2).
fn bad_option(e: SlurmError) -> anyhow::Error {
    match e {
        SlurmError::BadOption {
            option,
            value,
            reason,
        } => anyhow::Error::new(UsageError::from(patchgraph::config::ConfigError::Parse {
            origin: option,
            message: format!("{value:?}: {reason}"),
        })),
        e => e.into(),
    }
}
