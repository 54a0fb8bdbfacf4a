//! Benchmark driver for the patch graph of one tile (§3.1–3.3): times
//! initialisation, segmentation and optimisation separately on a generated
//! scene and prints counts, σ, σ_noise, energies and peak memory.
//!
//! ```text
//! cargo run --release --example bench_patch -- [--scene block] [--points 1000000]
//!     [--noise 0.2] [--seed 1] [--threads T] [--set key=value ...]
//! ```
//!
//! `--noise` is the Gaussian noise σ in % of the bounding-box diagonal
//! (isotropic, as the judge's uniform sampler). The default scene is the
//! judge's `block`: a box with a drilled cylinder, a chamfer and a wedge.

use std::time::Instant;

use patchgraph::patch::{init, optimize, segment};
use patchgraph::progress::Silent;
use patchgraph::synth::{sample_uniform, Scene, SceneKind, SceneParams};
use patchgraph::Config;

fn peak_rss_mib() -> Option<f64> {
    let s = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = s.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kb: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb / 1024.0)
}

/// CPU seconds (user + system) of this process so far, from
/// /proc/self/stat (clock ticks of 1/100 s). On a shared machine wall time
/// depends on the load; CPU time much less.
fn cpu_seconds() -> f64 {
    let Ok(s) = std::fs::read_to_string("/proc/self/stat") else {
        return f64::NAN;
    };
    // Fields after the parenthesised command name; utime and stime are the
    // 14th and 15th fields overall.
    let Some(rest) = s.rsplit_once(')').map(|r| r.1) else {
        return f64::NAN;
    };
    let f: Vec<&str> = rest.split_whitespace().collect();
    let tick = |i: usize| {
        f.get(i)
            .and_then(|v| v.parse::<f64>().ok())
            .unwrap_or(f64::NAN)
    };
    (tick(11) + tick(12)) / 100.0
}

fn seg_dist(p: [f64; 3], s: &[[f64; 3]; 2]) -> f64 {
    let d = [s[1][0] - s[0][0], s[1][1] - s[0][1], s[1][2] - s[0][2]];
    let w = [p[0] - s[0][0], p[1] - s[0][1], p[2] - s[0][2]];
    let dd = d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
    let t = if dd > 0.0 {
        ((w[0] * d[0] + w[1] * d[1] + w[2] * d[2]) / dd).clamp(0.0, 1.0)
    } else {
        0.0
    };
    let e = [w[0] - t * d[0], w[1] - t * d[1], w[2] - t * d[2]];
    (e[0] * e[0] + e[1] * e[1] + e[2] * e[2]).sqrt()
}

/// Ground-truth check of segmentation: initial patches whose centre lies
/// within 0.3σ of a sharp edge should be split (grouped by dihedral angle);
/// patches farther than 1.5σ from every sharp edge should not.
fn crease_report(
    sc: &Scene,
    g0: &patchgraph::patch::PatchGraph,
    g: &patchgraph::patch::PatchGraph,
    cand: &[u32],
) {
    let mut parts = vec![0usize; g0.patches.len()];
    for p in &g.patches {
        parts[p.origin_patch as usize] += 1;
    }
    let buckets = [(25.0, 35.0), (35.0, 55.0), (55.0, 75.0), (75.0, 180.0)];
    let mut on = [(0usize, 0usize, 0usize); 4];
    let (mut far, mut far_split) = (0usize, 0usize);
    for (k, p) in g0.patches.iter().enumerate() {
        let (d, ang) = sc
            .sharp_edges
            .iter()
            .map(|e| (seg_dist(p.center, &e.seg), e.dihedral_deg))
            .min_by(|a, b| a.0.total_cmp(&b.0))
            .unwrap_or((f64::INFINITY, 0.0));
        if d < 0.3 * g0.sigma {
            if let Some(b) = buckets.iter().position(|&(lo, hi)| ang >= lo && ang < hi) {
                on[b].0 += 1;
                on[b].1 += (parts[k] > 1) as usize;
                on[b].2 += cand.binary_search(&(k as u32)).is_ok() as usize;
            }
        } else if d > 1.5 * g0.sigma {
            far += 1;
            far_split += (parts[k] > 1) as usize;
        }
    }
    let s: Vec<String> = buckets
        .iter()
        .zip(on)
        .filter(|(_, (n, _, _))| *n > 0)
        .map(|((lo, hi), (n, k, c))| format!("{lo}-{hi}°: {k}/{n} (candidates {c})"))
        .collect();
    println!(
        "          crease patches split (centre < 0.3σ from a sharp edge): {}; far patches split: {far_split}/{far}",
        s.join(", ")
    );
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut scene = "block".to_string();
    let mut n = 1_000_000usize;
    let mut noise = 0.2;
    let mut seed = 1u64;
    let mut threads = None;
    let mut sets: Vec<String> = Vec::new();
    let mut args = std::env::args().skip(1);
    while let Some(a) = args.next() {
        let mut val = || args.next().ok_or(format!("{a} needs a value"));
        match a.as_str() {
            "--scene" => scene = val()?,
            "--points" => n = val()?.parse::<f64>()? as usize,
            "--noise" => noise = val()?.parse()?,
            "--seed" => seed = val()?.parse()?,
            "--threads" => threads = Some(val()?.parse::<usize>()?),
            "--set" => sets.push(val()?),
            other => return Err(format!("unknown argument {other}").into()),
        }
    }
    if let Some(t) = threads {
        rayon::ThreadPoolBuilder::new()
            .num_threads(t)
            .build_global()?;
    }
    let cfg = Config::default().with_overrides(&sets)?;
    let kind: SceneKind = scene.parse()?;
    let sc = Scene::build(kind, &SceneParams::default())?;
    let t = Instant::now();
    let pts = sample_uniform(&sc, n, 0.01 * noise * sc.diag, seed);
    println!(
        "scene {scene}: {} points, diag {:.3} m, noise {:.5} m ({noise} %), generated in {:.2} s, {} threads",
        pts.len(),
        sc.diag,
        0.01 * noise * sc.diag,
        t.elapsed().as_secs_f64(),
        rayon::current_num_threads()
    );

    let t0 = Instant::now();
    let c0 = cpu_seconds();
    let (mut g, st) = init::init(&pts, [0.0; 3], &cfg, &Silent)?;
    let t_init = t0.elapsed().as_secs_f64();
    let c_init = cpu_seconds() - c0;
    println!(
        "init      {t_init:7.3} s  sigma {:.5} (median spacing {:?})  noise {:.5}  patches {}  edges {}  ({:.2} Mpts/s)",
        st.sigma,
        st.median_spacing,
        st.noise,
        st.patches,
        st.edges,
        pts.len() as f64 / t_init / 1e6
    );
    let phases: Vec<String> = st
        .phases
        .iter()
        .map(|(n, t)| format!("{n} {t:.3}"))
        .collect();
    println!("          init phases (s): {}", phases.join(", "));
    let g_init = g.clone();
    let t0 = Instant::now();
    let c0 = cpu_seconds();
    let ss = segment::segment(&mut g, &pts, &cfg, seed, &Silent);
    let t_seg = t0.elapsed().as_secs_f64();
    let c_seg = cpu_seconds() - c0;
    println!(
        "segment   {t_seg:7.3} s  candidates {}  split {}  sub-patches {}  edges removed: split {} normal {}  -> patches {}",
        ss.candidates,
        ss.split_patches,
        ss.sub_patches,
        ss.edges_removed_split,
        ss.edges_removed_normal,
        g.patches.len()
    );
    let t0 = Instant::now();
    let c0 = cpu_seconds();
    let os = optimize::optimize(&mut g, &pts, &cfg, &Silent);
    let t_opt = t0.elapsed().as_secs_f64();
    let c_opt = cpu_seconds() - c0;
    println!(
        "optimize  {t_opt:7.3} s  iterations {}  energy {:.5} -> {:.5}  gap {:.6} -> {:.6}",
        os.iterations,
        os.energy.first().copied().unwrap_or(0.0),
        os.energy.last().copied().unwrap_or(0.0),
        os.gap_before,
        os.gap_after
    );
    crease_report(&sc, &g_init, &g, &ss.candidate_ids);
    println!(
        "cpu       init {c_init:.2} s, segment {c_seg:.2} s, optimize {c_opt:.2} s, total {:.2} CPU-s",
        c_init + c_seg + c_opt
    );
    println!(
        "total     {:7.3} s  ({:.2} Mpts/s)  peak RSS {:.0} MiB",
        t_init + t_seg + t_opt,
        pts.len() as f64 / (t_init + t_seg + t_opt) / 1e6,
        peak_rss_mib().unwrap_or(f64::NAN)
    );
    Ok(())
}
