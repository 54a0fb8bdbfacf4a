//! `patchgraph gen SCENE ...`: write a synthetic ground-truth scene directory
//! (the judge's layout: GT mesh, sharp/border edges, points, scene.json).

use std::path::PathBuf;

use patchgraph::progress::Silent;
use patchgraph::synth::write::Mode;
use patchgraph::synth::{
    generate, GenOptions, NoiseDir, PointFormat, Scene, SceneKind, SceneParams, TlsParams,
};

use crate::cmd::{Global, UsageError};

#[derive(clap::ValueEnum, Clone, Copy, Debug)]
pub enum ModeArg {
    Uniform,
    Tls,
}

#[derive(clap::ValueEnum, Clone, Copy, Debug)]
pub enum NoiseDirArg {
    Iso,
    Normal,
}

#[derive(clap::Args, Debug)]
pub struct Args {
    /// cube | block | stairs | room | sphere | terrain
    pub scene: String,
    /// uniform: exactly N points by area; tls: simulated terrestrial scanner.
    #[arg(long, value_enum, default_value = "uniform")]
    pub mode: ModeArg,
    /// Number of points (exact for uniform, target for tls). Accepts 1e6.
    #[arg(long, default_value = "200000")]
    pub n: f64,
    /// Gaussian noise sigma in % of the GT bbox diagonal.
    #[arg(long, default_value_t = 0.0)]
    pub noise: f64,
    /// Noise sigma in metres (overrides --noise).
    #[arg(long)]
    pub noise_abs: Option<f64>,
    /// Uniform mode: noise on each axis (iso) or along the face normal.
    #[arg(long, value_enum, default_value = "iso")]
    pub noise_dir: NoiseDirArg,
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Output directory.
    #[arg(long)]
    pub out: PathBuf,
    /// Comma list of las, laz, ply, xyz.
    #[arg(long, default_value = "las,laz,ply,xyz")]
    pub formats: String,
    /// World = local + offset (X,Y,Z).
    #[arg(long, default_value = "500000,5400000,0", allow_hyphen_values = true)]
    pub offset: String,
    /// TLS stations (0 = scene default).
    #[arg(long, alias = "scanners", default_value_t = 0)]
    pub stations: usize,
    /// TLS pan step / tilt step.
    #[arg(long, default_value_t = 4.0)]
    pub anisotropy: f64,
    /// TLS: drop returns with |cos incidence| below this.
    #[arg(long, default_value_t = 0.08)]
    pub min_cos: f64,
    /// TLS maximum range in metres (default 3 x diagonal).
    #[arg(long)]
    pub max_range: Option<f64>,
    /// Do not apply the seeded random rotation.
    #[arg(long)]
    pub no_rotate: bool,
    /// Add F x N uniform outliers inside the bbox (+5 %).
    #[arg(long, default_value_t = 0.0)]
    pub outliers: f64,
    /// Write GT labels into the LAS classification (2 ground, 6 building).
    #[arg(long)]
    pub classify: bool,
    /// GT sharp-edge threshold (dihedral angle, degrees).
    #[arg(long, default_value_t = 25.0)]
    pub sharp_deg: f64,
    /// Points (uniform) or rays (tls) per streaming chunk.
    #[arg(long, default_value_t = patchgraph::synth::write::DEFAULT_CHUNK)]
    pub chunk: usize,
}

fn parse_offset(s: &str) -> Result<[f64; 3], UsageError> {
    let v: Vec<f64> = s
        .split(',')
        .map(|t| t.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .map_err(|e| UsageError::Arg(format!("--offset {s}: expected X,Y,Z numbers: {e}")))?;
    match v.as_slice() {
        [x, y, z] => Ok([*x, *y, *z]),
        _ => Err(UsageError::Arg(format!(
            "--offset {s}: expected three numbers X,Y,Z"
        ))),
    }
}

fn parse_formats(s: &str) -> Result<Vec<PointFormat>, UsageError> {
    let mut out = Vec::new();
    for t in s.split(',').filter(|t| !t.trim().is_empty()) {
        let f = PointFormat::parse(t).ok_or_else(|| {
            UsageError::Arg(format!(
                "--formats: unknown format {t:?} (las, laz, ply, xyz)"
            ))
        })?;
        if !out.contains(&f) {
            out.push(f);
        }
    }
    Ok(out)
}

/// A parameter out of range is a usage error (exit 2), like the options
/// checked here; everything else (a write that fails) is a run error.
fn usage_if_param(e: patchgraph::synth::SynthError) -> anyhow::Error {
    match e {
        e @ patchgraph::synth::SynthError::InvalidParam { .. } => {
            anyhow::Error::new(UsageError::Arg(e.to_string()))
        }
        e => anyhow::Error::new(e),
    }
}

pub fn run(args: Args, global: &Global) -> anyhow::Result<()> {
    global.init_threads()?;
    let kind: SceneKind = args
        .scene
        .parse()
        .map_err(|e: patchgraph::synth::SynthError| UsageError::Arg(e.to_string()))?;
    if !(args.n >= 1.0 && args.n <= 1e12 && args.n.fract() == 0.0) {
        return Err(UsageError::Arg(format!(
            "--n {}: expected a whole number of points >= 1",
            args.n
        ))
        .into());
    }
    // In the units the user gave (the library checks the converted sigma).
    if !(args.noise.is_finite() && args.noise >= 0.0) {
        return Err(UsageError::Arg(format!(
            "--noise {}: expected a percentage of the diagonal >= 0",
            args.noise
        ))
        .into());
    }
    if let Some(a) = args.noise_abs.filter(|a| !(a.is_finite() && *a >= 0.0)) {
        return Err(UsageError::Arg(format!("--noise-abs {a}: expected metres >= 0")).into());
    }
    let offset = parse_offset(&args.offset)?;
    let formats = parse_formats(&args.formats)?;
    let scene = Scene::build(
        kind,
        &SceneParams {
            seed: args.seed,
            rotate: !args.no_rotate,
            sharp_deg: args.sharp_deg,
        },
    )
    .map_err(usage_if_param)?;
    let opts = GenOptions {
        mode: match args.mode {
            ModeArg::Uniform => Mode::Uniform,
            ModeArg::Tls => Mode::Tls,
        },
        n: args.n as u64,
        noise_pct: args.noise,
        noise_abs: args.noise_abs,
        noise_dir: match args.noise_dir {
            NoiseDirArg::Iso => NoiseDir::Iso,
            NoiseDirArg::Normal => NoiseDir::Normal,
        },
        offset,
        formats,
        chunk: args.chunk.max(1),
        outliers: args.outliers,
        classify: args.classify,
        tls: TlsParams {
            stations: args.stations,
            anisotropy: args.anisotropy,
            min_cos: args.min_cos,
            max_range: args.max_range,
            ..TlsParams::default()
        },
        seed: args.seed,
        argv: std::env::args().skip(1).collect(),
    };
    let report = if global.quiet {
        generate(&scene, &opts, &args.out, &Silent)
    } else {
        generate(&scene, &opts, &args.out, &crate::cmd::bar::Bars::new(false))
    }
    .map_err(usage_if_param)?;
    println!("{}", serde_json::to_string(&report)?);
    Ok(())
}
