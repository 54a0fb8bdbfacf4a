//! `patchgraph reconstruct INPUT... -o MESH [--features LINES] [--report JSON]`:
//! the whole chain on one machine. Reading and writing happen here; the
//! geometry is `patchgraph::pipeline::reconstruct_points`.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::Context;
use patchgraph::io::{self, MeshWriteOptions, PointChunk, ReadOptions};
use patchgraph::progress::{Progress, Silent};

use crate::cmd::bar::Bars;
use crate::cmd::Global;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Point files (LAS, LAZ, PLY, XYZ); all are reconstructed together.
    #[arg(required = true)]
    pub inputs: Vec<PathBuf>,
    /// Output mesh (.ply or .obj).
    #[arg(short, long)]
    pub output: PathBuf,
    /// Also write crease and border lines and corners (.ply or .obj).
    #[arg(long, value_name = "LINES")]
    pub features: Option<PathBuf>,
    /// Write a JSON report of counts and per-stage times.
    #[arg(long, value_name = "JSON")]
    pub report: Option<PathBuf>,
    /// LAS classes to keep, e.g. 2,6 (overrides input.classes).
    #[arg(long, value_delimiter = ',')]
    pub classes: Option<Vec<u8>>,
    /// Run the tiled (out-of-core) pipeline on an N x M grid of tiles, e.g.
    /// 4x4. Without it the tiled path is used only when the input exceeds
    /// the memory budget (tiling.memory_mib).
    #[arg(long, value_name = "NxM", value_parser = parse_tiles)]
    pub tiles: Option<(u32, u32)>,
    /// Work directory of the tiled path (kept, so a rerun resumes); default
    /// OUTPUT_STEM.pgwork next to the output. Giving it selects the tiled path.
    #[arg(long, value_name = "DIR")]
    pub work: Option<PathBuf>,
    /// Tile start order (results never depend on it): largest, reverse.
    #[arg(long, hide = true, default_value = "largest")]
    pub order: String,
}

fn parse_tiles(s: &str) -> Result<(u32, u32), String> {
    let (a, b) = s
        .split_once(['x', 'X'])
        .ok_or_else(|| format!("{s}: expected NxM, e.g. 4x4"))?;
    let n: u32 = a.trim().parse().map_err(|_| format!("{s}: expected NxM"))?;
    let m: u32 = b.trim().parse().map_err(|_| format!("{s}: expected NxM"))?;
    if n == 0 || m == 0 {
        return Err(format!("{s}: needs at least one column and one row"));
    }
    Ok((n, m))
}

/// True if the inputs' header counts (`None` where some input has none)
/// say the in-memory path would exceed the memory budget.
fn exceeds_budget(count: Option<u64>, cfg: &patchgraph::Config) -> bool {
    count.is_some_and(|n| {
        n.saturating_mul(patchgraph::pipeline::local::IN_MEMORY_BYTES_PER_POINT)
            > patchgraph::pipeline::tiled::memory_budget(cfg)
    })
}

/// What a surveyor should hear about the inputs before a run: a LAS file
/// holding records past its header's count (they are not read), inputs in
/// different CRSs (merged as they are, the output carries the first
/// one's), and a geographic CRS (x and y in degrees, while σ, the edge
/// length and every distance rule are lengths in the same units as z).
/// One pass over the inputs' headers also sums their point counts (`None`
/// if some input's header has none) for [`exceeds_budget`].
fn input_warnings(
    inputs: &[PathBuf],
    opts: &ReadOptions,
) -> anyhow::Result<(Vec<String>, Option<u64>)> {
    let mut out = Vec::new();
    let mut count = Some(0u64);
    let mut first: Option<(&PathBuf, io::Crs)> = None;
    for path in inputs {
        let src = io::open_points(path, opts)?;
        if src.info().uncounted > 0 {
            out.push(io::uncounted_warning(
                path,
                src.info().count,
                src.info().uncounted,
            ));
        }
        count = count
            .zip(src.info().count)
            .map(|(a, b)| a.saturating_add(b));
        let Some(crs) = src.info().crs.clone() else {
            continue;
        };
        if is_geographic(&crs) {
            out.push(format!(
                "{}: its CRS is geographic (x and y in degrees): lengths such as sigma \
                 and the edge length mix degrees and z units; reproject to a projected \
                 CRS (e.g. UTM) first",
                path.display()
            ));
        }
        match &first {
            None => first = Some((path, crs)),
            Some((p0, c0)) if *c0 != crs => out.push(format!(
                "{} and {} carry different CRSs; the points are merged as they are and \
                 the output carries the first one's",
                p0.display(),
                path.display()
            )),
            Some(_) => {}
        }
    }
    Ok((out, count))
}

/// A geographic CRS: WKT whose root is GEOGCS / GEOGCRS, or GeoTIFF keys
/// with GTModelTypeGeoKey (1024) = 2 (ModelTypeGeographic).
fn is_geographic(crs: &io::Crs) -> bool {
    if let Some(w) = &crs.wkt {
        let w = w.trim_start().to_ascii_uppercase();
        if w.starts_with("GEOGCS") || w.starts_with("GEOGCRS") || w.starts_with("GEOGRAPHICCRS") {
            return true;
        }
    }
    crs.geotiff_keys.as_ref().is_some_and(|k| {
        // Header of 4 words, then entries (key, location, count, value).
        k.get(4..)
            .unwrap_or(&[])
            .chunks_exact(4)
            .any(|e| e[0] == 1024 && e[1] == 0 && e[3] == 2)
    })
}

fn run_tiled(
    args: &Args,
    cfg: &patchgraph::Config,
    global: &Global,
    progress: &dyn Progress,
) -> anyhow::Result<()> {
    let work = match &args.work {
        Some(w) => w.clone(),
        None => {
            let stem = args
                .output
                .file_stem()
                .map(|s| s.to_string_lossy().into_owned())
                .unwrap_or_else(|| "out".into());
            args.output.with_file_name(format!("{stem}.pgwork"))
        }
    };
    let topts = patchgraph::pipeline::tiled::TiledOptions {
        tiles: args.tiles,
        order: crate::cmd::tile::parse_order(&args.order)?,
    };
    // The whole run holds the directory alone (its stages run in this
    // process and take no directory lock of their own): a second
    // `reconstruct` or a stage command into the same directory is refused
    // before it changes anything.
    // (A path that is a file is left to the plan's own message.)
    let _lock = if work.is_file() {
        None
    } else {
        Some(crate::cmd::LockedWork::exclusive(&work)?)
    };
    let t = Instant::now();
    let out = patchgraph::pipeline::tiled::reconstruct_tiled_to(
        &args.inputs,
        &work,
        &io::open_points,
        cfg,
        &topts,
        &args.output,
        progress,
    )
    .with_context(|| {
        format!(
            "reconstructing {} (tiled, work dir {})",
            args.inputs[0].display(),
            work.display()
        )
    })?;
    let report = out.report;
    crate::cmd::merge::write_outputs(
        &work,
        out.mesh,
        &out.features,
        &report,
        &out.write_options,
        args.features.as_deref(),
        args.report.as_deref(),
    )?;
    if !global.quiet {
        let r = &report;
        eprintln!(
            "{} points -> {} patches (tiled, work dir {}), {} crease lines, {} border lines -> {} vertices, {} faces in {:.1} s",
            r.input_points, r.patches, work.display(), r.crease_lines, r.border_lines, r.vertices, r.faces,
            t.elapsed().as_secs_f64()
        );
    }
    Ok(())
}

pub fn run(args: Args, global: &Global) -> anyhow::Result<()> {
    let mut cfg = global.load_config()?;
    let inputs: Vec<&std::path::Path> = args.inputs.iter().map(PathBuf::as_path).collect();
    let meshes: Vec<&std::path::Path> = std::iter::once(args.output.as_path())
        .chain(args.features.as_deref())
        .collect();
    let others: Vec<&std::path::Path> = args.report.as_deref().into_iter().collect();
    let _made = crate::cmd::prepare_outputs(&inputs, &meshes, &others)?;
    if let Some(c) = &args.classes {
        cfg.input.classes = c.clone();
    }
    global.init_threads()?;
    let bars = Bars::new(global.quiet);
    let progress: &dyn Progress = if global.quiet { &Silent } else { &bars };

    let t = Instant::now();
    let opts = ReadOptions {
        classes: cfg.input.classes.clone(),
    };
    let (warnings, count) = input_warnings(&args.inputs, &opts)?;
    for w in warnings {
        eprintln!("patchgraph: warning: {w}");
    }
    if args.tiles.is_some() || args.work.is_some() || exceeds_budget(count, &cfg) {
        return run_tiled(&args, &cfg, global, progress);
    }
    let mut points: Vec<[f64; 3]> = Vec::new();
    let mut crs_wkt: Option<String> = None;
    let mut chunk = PointChunk::default();
    for path in &args.inputs {
        let mut src = io::open_points(path, &opts)?;
        if crs_wkt.is_none() {
            crs_wkt = src
                .info()
                .crs
                .as_ref()
                .and_then(|c| c.wkt.clone())
                .filter(|w| !w.trim().is_empty());
        }
        progress.start("read", src.info().count);
        while src.read_chunk(&mut chunk, cfg.input.chunk_points)? {
            points.extend_from_slice(&chunk.xyz);
            progress.advance(chunk.len() as u64);
        }
        progress.finish("read");
    }
    if points.is_empty() {
        let filter = if cfg.input.classes.is_empty() {
            String::new()
        } else {
            format!(" (after the class filter {:?})", cfg.input.classes)
        };
        anyhow::bail!(
            "{}: no points to reconstruct{filter}",
            args.inputs[0].display()
        );
    }
    let read_s = t.elapsed().as_secs_f64();

    let mut rec = patchgraph::pipeline::reconstruct_points(&points, &cfg, progress)
        .with_context(|| format!("reconstructing {}", args.inputs[0].display()))?;
    drop(points);

    let t = Instant::now();
    let wopts = MeshWriteOptions {
        float_origin: if cfg.mesh.double_precision {
            None
        } else {
            Some(rec.report.origin)
        },
        crs_wkt,
        comments: vec![format!(
            "patchgraph {} sigma {} edge_length {}",
            env!("CARGO_PKG_VERSION"),
            rec.report.sigma,
            rec.report.edge_length
        )],
    };
    // All outputs complete before any gets its name, the mesh last (see
    // `merge::write_outputs`).
    let mut files = Vec::with_capacity(3);
    if let Some(f) = &args.features {
        files.push(io::features_file(f, &rec.features, &wopts)?);
    }
    let mesh = io::mesh_file(&args.output, &rec.mesh, &wopts)?;
    rec.report.seconds.read = read_s;
    rec.report.seconds.write = t.elapsed().as_secs_f64();
    if let Some(r) = &args.report {
        let json = serde_json::to_vec_pretty(&rec.report)?;
        let mut f = io::atomic::AtomicFile::create_hidden(r)?;
        std::io::Write::write_all(&mut f, &json).map_err(|e| f.err(e))?;
        files.push(f);
    }
    files.push(mesh);
    io::atomic::AtomicFile::commit_together(files)?;
    if !global.quiet {
        let r = &rec.report;
        let dropped = if r.isolated_points > 0 {
            format!(" ({} dropped as isolated)", r.isolated_points)
        } else {
            String::new()
        };
        eprintln!(
            "{} points{dropped} -> {} patches ({} split), {} crease lines, {} border lines, {} corners -> {} vertices, {} faces in {:.1} s",
            r.input_points, r.patches, r.patches_split, r.crease_lines, r.border_lines, r.corners, r.vertices, r.faces,
            r.seconds.total + read_s + r.seconds.write
        );
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn data(name: &str) -> PathBuf {
        PathBuf::from(env!("CARGO_MANIFEST_DIR"))
            .join("tests/data")
            .join(name)
    }

    /// Real files: two UTM zones' CRSs together, a lon/lat file, and
    /// files in one CRS (or none) that draw no warning.
    #[test]
    fn mixed_and_geographic_crs_are_warned_about() {
        let opts = ReadOptions::default();
        let w = input_warnings(
            &[data("autzen-utm.las"), data("32-1-472-150-76.laz")],
            &opts,
        )
        .unwrap()
        .0;
        assert_eq!(w.len(), 1, "{w:?}");
        assert!(w[0].contains("carry different CRSs"), "{w:?}");
        let w = input_warnings(&[data("epsg_4326.las")], &opts).unwrap().0;
        assert_eq!(w.len(), 1, "{w:?}");
        assert!(w[0].contains("geographic"), "{w:?}");
        let w = input_warnings(&[data("autzen-utm.las"), data("autzen-utm.las")], &opts)
            .unwrap()
            .0;
        assert!(w.is_empty(), "{w:?}");
        // A header that counts 5 records fewer than the file holds.
        let mut b = std::fs::read(data("autzen-utm.las")).unwrap();
        let n = u32::from_le_bytes(b[107..111].try_into().unwrap());
        b[107..111].copy_from_slice(&(n - 5).to_le_bytes());
        let dir = tempfile::tempdir().unwrap();
        let short = dir.path().join("short.las");
        std::fs::write(&short, b).unwrap();
        let w = input_warnings(&[short], &opts).unwrap().0;
        assert_eq!(w.len(), 1, "{w:?}");
        assert!(w[0].contains("5 more records"), "{w:?}");
        let (w, n) = input_warnings(&[data("simple.laz"), data("simple.laz")], &opts).unwrap();
        assert!(w.is_empty(), "{w:?}");
        // The same pass sums the header counts for the memory check.
        let one = input_warnings(&[data("simple.laz")], &opts).unwrap().1;
        assert!(
            one.is_some_and(|c| c > 0) && n == one.map(|c| 2 * c),
            "{one:?} {n:?}"
        );
    }
}
