//! Writing a scene directory in the judge's layout: ground-truth files,
//! streamed point files (LAS 1.4 / LAZ point format 6, binary PLY, XYZ) and
//! `scene.json`, all in the world frame = local + offset.
//!
//! Points are generated in batches of chunks in parallel, encoded in
//! parallel, and written in chunk order, so memory is one batch whatever
//! the number of points and the bytes do not depend on the thread count.
//! Every file is written under a temporary name and renamed when complete;
//! `scene.json` is written last, so its presence means the directory is whole.

use std::fs::File;
use std::io::{BufWriter, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::time::Instant;

use rayon::prelude::*;
use serde::Serialize;
use serde_json::json;

use crate::geom::TriMesh;
use crate::io::atomic::{anonymous_temp, write_atomic, AtomicFile};
use crate::io::ply_write::{write_mesh_ply, PlyOptions};
use crate::io::WriteError;
use crate::progress::Progress;
use crate::synth::sample::{
    Chained, ChunkedSampler, NoiseDir, OutlierSampler, SampleChunk, TlsParams, TlsSampler,
    UniformSampler,
};
use crate::synth::{chain_edges, GtEdge, Scene, SynthError};

/// ETRS89 / UTM zone 32N (EPSG:25832), the CRS the judge's files declare.
pub const WKT_EPSG_25832: &str = concat!(
    r#"PROJCS["ETRS89 / UTM zone 32N",GEOGCS["ETRS89",DATUM["European_Terrestrial_Reference_System_1989","#,
    r#"SPHEROID["GRS 1980",6378137,298.257222101,AUTHORITY["EPSG","7019"]],AUTHORITY["EPSG","6258"]],"#,
    r#"PRIMEM["Greenwich",0,AUTHORITY["EPSG","8901"]],UNIT["degree",0.0174532925199433,AUTHORITY["EPSG","9122"]],"#,
    r#"AUTHORITY["EPSG","4258"]],PROJECTION["Transverse_Mercator"],PARAMETER["latitude_of_origin",0],"#,
    r#"PARAMETER["central_meridian",9],PARAMETER["scale_factor",0.9996],PARAMETER["false_easting",500000],"#,
    r#"PARAMETER["false_northing",0],UNIT["metre",1,AUTHORITY["EPSG","9001"]],AXIS["Easting",EAST],"#,
    r#"AXIS["Northing",NORTH],AUTHORITY["EPSG","25832"]]"#
);

/// LAS coordinate resolution (1 mm), as the judge writes.
pub const LAS_SCALE: f64 = 0.001;
/// Points (uniform) or rays (TLS) per chunk. In flight: one chunk per
/// worker thread, about 100 bytes per point with every format on.
pub const DEFAULT_CHUNK: usize = 1 << 18;

/// LAS point data record format 6 is 30 bytes.
const PF6_LEN: usize = 30;

/// Point file formats.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum PointFormat {
    Las,
    Laz,
    Ply,
    Xyz,
}

impl PointFormat {
    pub const ALL: [PointFormat; 4] = [
        PointFormat::Las,
        PointFormat::Laz,
        PointFormat::Ply,
        PointFormat::Xyz,
    ];

    pub fn ext(self) -> &'static str {
        match self {
            PointFormat::Las => "las",
            PointFormat::Laz => "laz",
            PointFormat::Ply => "ply",
            PointFormat::Xyz => "xyz",
        }
    }

    pub fn parse(s: &str) -> Option<PointFormat> {
        PointFormat::ALL
            .into_iter()
            .find(|f| f.ext().eq_ignore_ascii_case(s.trim()))
    }
}

/// Sampling mode.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Mode {
    Uniform,
    Tls,
}

/// What to generate.
#[derive(Clone, Debug)]
pub struct GenOptions {
    pub mode: Mode,
    /// Points (exact for uniform, target for TLS).
    pub n: u64,
    /// Noise σ in % of the bbox diagonal (ignored when `noise_abs` is set).
    pub noise_pct: f64,
    /// Noise σ in metres.
    pub noise_abs: Option<f64>,
    /// Uniform mode only; TLS noise is always along the ray.
    pub noise_dir: NoiseDir,
    /// World = local + offset.
    pub offset: [f64; 3],
    pub formats: Vec<PointFormat>,
    /// Points (uniform) or rays (TLS) per chunk.
    pub chunk: usize,
    /// Uniform outliers in the bbox (+5 %) as a fraction of the surface
    /// points, appended after them.
    pub outliers: f64,
    /// Write ground-truth face labels to the LAS classification (2 ground,
    /// 6 building); otherwise every point is class 1.
    pub classify: bool,
    /// TLS settings (n, sigma and seed are taken from the fields above).
    pub tls: TlsParams,
    pub seed: u64,
    /// Free-form record of how the run was called, for scene.json.
    pub argv: Vec<String>,
}

impl Default for GenOptions {
    fn default() -> Self {
        GenOptions {
            mode: Mode::Uniform,
            n: 200_000,
            noise_pct: 0.0,
            noise_abs: None,
            noise_dir: NoiseDir::Iso,
            offset: [500_000.0, 5_400_000.0, 0.0],
            formats: PointFormat::ALL.to_vec(),
            chunk: DEFAULT_CHUNK,
            outliers: 0.0,
            classify: false,
            tls: TlsParams::default(),
            seed: 1,
            argv: Vec::new(),
        }
    }
}

/// What was written.
#[derive(Clone, Debug, Serialize)]
pub struct GenReport {
    pub scene: String,
    pub mode: Mode,
    pub out: PathBuf,
    pub n_points: u64,
    pub diag: f64,
    pub gt_faces: usize,
    pub gt_sharp_length: f64,
    pub seconds: f64,
}

fn io_err(path: &Path) -> impl Fn(std::io::Error) -> SynthError + '_ {
    move |source| {
        SynthError::Write(WriteError::Io {
            path: path.to_path_buf(),
            source,
        })
    }
}

fn las_err(path: &Path) -> impl Fn(las::Error) -> SynthError + '_ {
    move |source| SynthError::Las {
        path: path.to_path_buf(),
        source,
    }
}

fn world(p: [f64; 3], o: [f64; 3]) -> [f64; 3] {
    [p[0] + o[0], p[1] + o[1], p[2] + o[2]]
}

/// Appends `x y z` with 6 decimals and a newline.
fn push_xyz(buf: &mut Vec<u8>, p: [f64; 3]) {
    // write! into a Vec cannot fail
    let _ = writeln!(buf, "{:.6} {:.6} {:.6}", p[0], p[1], p[2]);
}

// ---------------------------------------------------------------- ground truth

fn segments_txt(
    path: &Path,
    edges: &[GtEdge],
    offset: [f64; 3],
    header: &str,
) -> Result<(), SynthError> {
    let mut buf = Vec::with_capacity(64 + edges.len() * 80);
    let _ = writeln!(buf, "# {header}");
    let _ = writeln!(buf, "# x1 y1 z1 x2 y2 z2 dihedral_deg   (world frame)");
    for e in edges {
        let (a, b) = (world(e.seg[0], offset), world(e.seg[1], offset));
        let _ = writeln!(
            buf,
            "{:.6} {:.6} {:.6} {:.6} {:.6} {:.6} {:.6}",
            a[0], a[1], a[2], b[0], b[1], b[2], e.dihedral_deg
        );
    }
    Ok(write_atomic(path, &buf)?)
}

/// The sharp edges' vertices, compacted, and the edges re-indexed.
fn compact_edges(scene: &Scene) -> (Vec<[f64; 3]>, Vec<[u32; 2]>) {
    let mut remap = vec![u32::MAX; scene.mesh.vertices.len()];
    let mut verts = Vec::new();
    let mut edges = Vec::with_capacity(scene.sharp_edges.len());
    for e in &scene.sharp_edges {
        let mut ij = [0u32; 2];
        for k in 0..2 {
            let v = e.v[k] as usize;
            if remap[v] == u32::MAX {
                remap[v] = verts.len() as u32;
                verts.push(scene.mesh.vertices[v]);
            }
            ij[k] = remap[v];
        }
        edges.push(ij);
    }
    (verts, edges)
}

fn sharp_edges_ply(path: &Path, scene: &Scene, offset: [f64; 3]) -> Result<(), SynthError> {
    let (verts, edges) = compact_edges(scene);
    let mut buf = Vec::new();
    let _ = write!(
        buf,
        "ply\nformat binary_little_endian 1.0\ncomment GT sharp edges, dihedral > {} deg, world frame\n\
         element vertex {}\nproperty double x\nproperty double y\nproperty double z\n\
         element edge {}\nproperty int vertex1\nproperty int vertex2\nproperty float dihedral_deg\nend_header\n",
        scene.params.sharp_deg,
        verts.len(),
        edges.len()
    );
    for v in &verts {
        for c in world(*v, offset) {
            buf.extend_from_slice(&c.to_le_bytes());
        }
    }
    for (ij, e) in edges.iter().zip(&scene.sharp_edges) {
        buf.extend_from_slice(&(ij[0] as i32).to_le_bytes());
        buf.extend_from_slice(&(ij[1] as i32).to_le_bytes());
        buf.extend_from_slice(&(e.dihedral_deg as f32).to_le_bytes());
    }
    Ok(write_atomic(path, &buf)?)
}

fn sharp_polylines_obj(path: &Path, scene: &Scene, offset: [f64; 3]) -> Result<(), SynthError> {
    let (verts, edges) = compact_edges(scene);
    let mut buf = Vec::new();
    let _ = writeln!(
        buf,
        "# GT sharp feature polylines of scene {} (world frame)",
        scene.kind
    );
    for v in &verts {
        let w = world(*v, offset);
        let _ = writeln!(buf, "v {:.6} {:.6} {:.6}", w[0], w[1], w[2]);
    }
    for (line, closed) in chain_edges(&edges) {
        buf.push(b'l');
        for i in &line {
            let _ = write!(buf, " {}", i + 1);
        }
        if closed {
            let _ = write!(buf, " {}", line[0] + 1);
        }
        buf.push(b'\n');
    }
    Ok(write_atomic(path, &buf)?)
}

/// Writes gt_mesh.ply, gt_sharp_edges.{ply,txt}, gt_sharp_polylines.obj and
/// gt_boundary_edges.txt into `dir`.
pub fn write_ground_truth(scene: &Scene, dir: &Path, offset: [f64; 3]) -> Result<(), SynthError> {
    let wm = TriMesh {
        vertices: scene
            .mesh
            .vertices
            .iter()
            .map(|&v| world(v, offset))
            .collect(),
        faces: scene.mesh.faces.clone(),
    };
    let opts = PlyOptions {
        comments: vec![format!(
            "patchgraph gen GT scene={} seed={} world=local+offset [{}, {}, {}]",
            scene.kind, scene.params.seed, offset[0], offset[1], offset[2]
        )],
        ..PlyOptions::default()
    };
    write_mesh_ply(&dir.join("gt_mesh.ply"), &wm, &opts)?;
    sharp_edges_ply(&dir.join("gt_sharp_edges.ply"), scene, offset)?;
    segments_txt(
        &dir.join("gt_sharp_edges.txt"),
        &scene.sharp_edges,
        offset,
        &format!(
            "GT sharp edges of scene {}, dihedral > {} deg",
            scene.kind, scene.params.sharp_deg
        ),
    )?;
    sharp_polylines_obj(&dir.join("gt_sharp_polylines.obj"), scene, offset)?;
    segments_txt(
        &dir.join("gt_boundary_edges.txt"),
        &scene.border_edges,
        offset,
        &format!(
            "GT border edges of scene {} (open surface borders)",
            scene.kind
        ),
    )?;
    Ok(())
}

// ---------------------------------------------------------------- point files

/// A LAS or LAZ file being written: through an [`AtomicFile`] (the
/// writer seeks back to patch the header at close), so a killed run leaves
/// no temporary and the file appears only complete.
struct LasSink {
    writer: Option<las::Writer<AtomicFile>>,
    path: PathBuf,
}

impl LasSink {
    fn commit(mut self) -> Result<(), SynthError> {
        if let Some(w) = self.writer.take() {
            let file = w.into_inner().map_err(las_err(&self.path))?;
            file.commit()?;
        }
        Ok(())
    }
}

impl Drop for LasSink {
    fn drop(&mut self) {
        // Close explicitly (las::Writer's own Drop panics if closing fails);
        // the temporary goes with the AtomicFile, uncommitted.
        if let Some(mut w) = self.writer.take() {
            let _ = w.close();
        }
    }
}

enum PlySink {
    /// The count is known up front: header first, then the body.
    Direct { file: AtomicFile, expected: u64 },
    /// The count is known at the end: the body goes to a temporary, the
    /// final file is header + body.
    Spooled {
        /// An unnamed scratch file ([`anonymous_temp`]).
        body: BufWriter<File>,
        path: PathBuf,
    },
}

/// One chunk encoded for every requested format. Buffers are reused from
/// chunk to chunk.
#[derive(Default)]
struct Encoded {
    n: u64,
    las: Option<las::PointData>,
    ply: Vec<u8>,
    xyz: Vec<u8>,
}

/// Turns chunks into file bytes; shared by the worker threads.
#[derive(Clone, Copy)]
struct Encoder {
    offset: [f64; 3],
    las_offset: [f64; 3],
    /// LAS record format and transforms, when LAS or LAZ is written.
    las: Option<(las::point::Format, las::Vector<las::Transform>)>,
    ply: bool,
    xyz: bool,
    classify: bool,
}

/// The streaming point writers of one scene directory.
struct PointWriters {
    enc: Encoder,
    formats: Vec<PointFormat>,
    las: Vec<LasSink>,
    ply: Option<PlySink>,
    xyz: Option<AtomicFile>,
    n: u64,
}

fn ply_header(n: u64) -> Vec<u8> {
    format!(
        "ply\nformat binary_little_endian 1.0\ncomment patchgraph gen points, world frame\n\
         element vertex {n}\nproperty double x\nproperty double y\nproperty double z\nend_header\n"
    )
    .into_bytes()
}

impl PointWriters {
    fn open(
        dir: &Path,
        formats: &[PointFormat],
        offset: [f64; 3],
        bbox_local: ([f64; 3], [f64; 3]),
        expected: Option<u64>,
        classify: bool,
    ) -> Result<PointWriters, SynthError> {
        // The judge's header offset: floor of the world bbox minimum less 10 m.
        let las_offset = [
            (bbox_local.0[0] + offset[0] - 10.0).floor(),
            (bbox_local.0[1] + offset[1] - 10.0).floor(),
            (bbox_local.0[2] + offset[2] - 10.0).floor(),
        ];
        let las_transforms = las::Vector {
            x: las::Transform {
                scale: LAS_SCALE,
                offset: las_offset[0],
            },
            y: las::Transform {
                scale: LAS_SCALE,
                offset: las_offset[1],
            },
            z: las::Transform {
                scale: LAS_SCALE,
                offset: las_offset[2],
            },
        };
        let las_format = las::point::Format::new(6).map_err(las_err(dir))?;
        let mut las_sinks = Vec::new();
        for &f in formats {
            if !matches!(f, PointFormat::Las | PointFormat::Laz) {
                continue;
            }
            let path = dir.join(format!("points.{}", f.ext()));
            let mut b = las::Builder::from((1, 4));
            let mut fmt = las_format;
            fmt.is_compressed = f == PointFormat::Laz;
            b.point_format = fmt;
            b.transforms = las_transforms;
            b.generating_software = format!("patchgraph gen {}", env!("CARGO_PKG_VERSION"));
            b.system_identifier = "synthetic".into();
            // no creation date: the same inputs give the same bytes
            b.date = None;
            let mut header = b.into_header().map_err(las_err(&path))?;
            header
                .set_wkt_crs(WKT_EPSG_25832.as_bytes().to_vec())
                .map_err(las_err(&path))?;
            let file = AtomicFile::create_hidden(&path)?;
            let writer = las::Writer::new(file, header).map_err(las_err(&path))?;
            las_sinks.push(LasSink {
                writer: Some(writer),
                path,
            });
        }
        let ply = if formats.contains(&PointFormat::Ply) {
            let path = dir.join("points.ply");
            Some(match expected {
                Some(n) => {
                    let mut file = AtomicFile::create_hidden(&path)?;
                    file.write_all(&ply_header(n)).map_err(|e| file.err(e))?;
                    PlySink::Direct { file, expected: n }
                }
                None => {
                    let f = anonymous_temp(dir).map_err(io_err(&path))?;
                    PlySink::Spooled {
                        body: BufWriter::with_capacity(1 << 20, f),
                        path,
                    }
                }
            })
        } else {
            None
        };
        let xyz = if formats.contains(&PointFormat::Xyz) {
            Some(AtomicFile::create_hidden(&dir.join("points.xyz"))?)
        } else {
            None
        };
        Ok(PointWriters {
            enc: Encoder {
                offset,
                las_offset,
                las: (!las_sinks.is_empty()).then_some((las_format, las_transforms)),
                ply: ply.is_some(),
                xyz: xyz.is_some(),
                classify,
            },
            formats: formats.to_vec(),
            las: las_sinks,
            ply,
            xyz,
            n: 0,
        })
    }
}

impl Encoder {
    /// Encodes a chunk for every format into `e` (pure: runs on worker
    /// threads).
    fn encode(&self, ch: &SampleChunk, face_class: &[u8], e: &mut Encoded) {
        let n = ch.len();
        e.n = n as u64;
        e.ply.clear();
        e.xyz.clear();
        if let Some((format, transforms)) = self.las {
            let pd = e.las.get_or_insert_with(|| {
                las::PointDataBuilder::new()
                    .with_format(format)
                    .with_transforms(transforms)
                    .build()
            });
            let bytes = pd.resize_for(n);
            for (k, rec) in bytes.chunks_exact_mut(PF6_LEN).enumerate() {
                let w = world(ch.xyz[k], self.offset);
                for a in 0..3 {
                    let q = ((w[a] - self.las_offset[a]) / LAS_SCALE).round();
                    let q = q.clamp(i32::MIN as f64, i32::MAX as f64) as i32;
                    rec[4 * a..4 * a + 4].copy_from_slice(&q.to_le_bytes());
                }
                rec[12..14].copy_from_slice(&ch.intensity[k].to_le_bytes());
                // return number 1 of 1
                rec[14] = 0x11;
                // classification flags 0, scanner channel, no scan direction / edge flags
                rec[15] = (ch.channel[k] & 3) << 4;
                rec[16] = if self.classify {
                    face_class.get(ch.face[k] as usize).copied().unwrap_or(1)
                } else {
                    1
                };
                rec[17] = 0; // user data
                rec[18..20].copy_from_slice(&0i16.to_le_bytes()); // scan angle
                rec[20..22].copy_from_slice(&ch.source[k].to_le_bytes());
                rec[22..30].copy_from_slice(&ch.gps_time[k].to_le_bytes());
            }
        }
        if self.ply {
            e.ply.reserve(n * 24);
            for p in &ch.xyz {
                for c in world(*p, self.offset) {
                    e.ply.extend_from_slice(&c.to_le_bytes());
                }
            }
        }
        if self.xyz {
            e.xyz.reserve(n * 40);
            for p in &ch.xyz {
                push_xyz(&mut e.xyz, world(*p, self.offset));
            }
        }
    }
}

impl PointWriters {
    fn las_path(&self, i: usize) -> PathBuf {
        self.las[i].path.clone()
    }

    fn write(&mut self, e: &Encoded) -> Result<(), SynthError> {
        if e.n == 0 {
            return Ok(());
        }
        if let Some(data) = e.las.as_ref() {
            for i in 0..self.las.len() {
                let path = self.las_path(i);
                if let Some(w) = self.las[i].writer.as_mut() {
                    w.write_points(data).map_err(las_err(&path))?;
                }
            }
        }
        match self.ply.as_mut() {
            Some(PlySink::Direct { file, .. }) => {
                file.write_all(&e.ply).map_err(|x| file.err(x))?
            }
            Some(PlySink::Spooled { body, path, .. }) => {
                body.write_all(&e.ply).map_err(io_err(path))?
            }
            None => {}
        }
        if let Some(f) = self.xyz.as_mut() {
            f.write_all(&e.xyz).map_err(|x| f.err(x))?;
        }
        self.n += e.n;
        Ok(())
    }

    /// Closes every file and renames it into place. Returns the files
    /// written (format → file name).
    fn finish(mut self) -> Result<Vec<(PointFormat, String)>, SynthError> {
        for s in std::mem::take(&mut self.las) {
            s.commit()?;
        }
        match self.ply.take() {
            Some(PlySink::Direct { file, expected }) => {
                if expected != self.n {
                    return Err(SynthError::CountMismatch {
                        path: file.path().to_path_buf(),
                        written: self.n,
                        expected,
                    });
                }
                file.commit()?;
            }
            Some(PlySink::Spooled { body, path }) => {
                let mut src = body
                    .into_inner()
                    .map_err(|e| io_err(&path)(e.into_error()))?;
                src.seek(SeekFrom::Start(0)).map_err(io_err(&path))?;
                let mut out = AtomicFile::create_hidden(&path)?;
                out.write_all(&ply_header(self.n)).map_err(|e| out.err(e))?;
                std::io::copy(&mut src, &mut out).map_err(|e| out.err(e))?;
                out.commit()?;
            }
            None => {}
        }
        if let Some(f) = self.xyz.take() {
            f.commit()?;
        }
        Ok(self
            .formats
            .iter()
            .map(|&f| (f, format!("points.{}", f.ext())))
            .collect())
    }
}

fn take<T>(m: &Mutex<Vec<T>>) -> Option<T> {
    m.lock().ok().and_then(|mut v| v.pop())
}

fn put<T>(m: &Mutex<Vec<T>>, x: T) {
    if let Ok(mut v) = m.lock() {
        v.push(x);
    }
}

/// Generates chunks in parallel batches, encodes them and writes them in
/// order; batch k is written while batch k + 1 is generated, so at most two
/// batches are in memory. Progress counts points.
fn stream(
    sampler: &dyn ChunkedSampler,
    w: &mut PointWriters,
    face_class: &[u8],
    progress: &dyn Progress,
) -> Result<(), SynthError> {
    let batch = rayon::current_num_threads().max(1);
    let n = sampler.n_chunks();
    let enc = w.enc;
    // Buffers cycle through these pools instead of being freed: glibc's
    // growing mmap threshold would otherwise let peak RSS creep up with N.
    let chunks: Mutex<Vec<SampleChunk>> = Mutex::new(Vec::new());
    let encoded: Mutex<Vec<Encoded>> = Mutex::new(Vec::new());
    let produce = |from: usize| -> Vec<Encoded> {
        (from..(from + batch).min(n))
            .into_par_iter()
            .map(|c| {
                let mut ch: SampleChunk = take(&chunks).unwrap_or_default();
                sampler.fill_chunk(c, &mut ch);
                let mut e: Encoded = take(&encoded).unwrap_or_default();
                enc.encode(&ch, face_class, &mut e);
                put(&chunks, ch);
                e
            })
            .collect()
    };
    let write_all = |w: &mut PointWriters, done: Vec<Encoded>| -> Result<(), SynthError> {
        for e in done {
            w.write(&e)?;
            progress.advance(e.n);
            put(&encoded, e);
        }
        Ok(())
    };
    let mut pending = produce(0);
    let mut next = batch;
    while next < n {
        let (res, more) = rayon::join(|| write_all(w, pending), || produce(next));
        res?;
        pending = more;
        next += batch;
    }
    write_all(w, pending)
}

fn peak_rss_mib() -> Option<f64> {
    let s = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = s.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kb: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some((kb / 1024.0 * 10.0).round() / 10.0)
}

/// Writes the scene directory `out`: ground truth, points, scene.json.
pub fn generate(
    scene: &Scene,
    opts: &GenOptions,
    out: &Path,
    progress: &dyn Progress,
) -> Result<GenReport, SynthError> {
    let t0 = Instant::now();
    if opts.n == 0 {
        return Err(SynthError::InvalidParam {
            name: "n",
            value: "0".into(),
            reason: "must be at least 1",
        });
    }
    let sigma = match opts.noise_abs {
        Some(s) => s,
        None => opts.noise_pct / 100.0 * scene.diag,
    };
    if !(sigma >= 0.0 && sigma.is_finite()) {
        return Err(SynthError::InvalidParam {
            name: "noise",
            value: sigma.to_string(),
            reason: "must be a finite number >= 0",
        });
    }
    if opts.offset.iter().any(|o| !o.is_finite()) {
        return Err(SynthError::InvalidParam {
            name: "offset",
            value: format!("{:?}", opts.offset),
            reason: "must be finite",
        });
    }
    std::fs::create_dir_all(out).map_err(io_err(out))?;
    // scene.json marks a complete directory: drop a previous run's before
    // anything of this run is written
    let marker = out.join("scene.json");
    match std::fs::remove_file(&marker) {
        Ok(()) => {}
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
        Err(e) => return Err(io_err(&marker)(e)),
    }

    progress.start("ground truth", None);
    write_ground_truth(scene, out, opts.offset)?;
    progress.finish("ground truth");

    let t1 = Instant::now();
    let uniform;
    let tls;
    let mut tls_meta = None;
    let sampler: &dyn ChunkedSampler = match opts.mode {
        Mode::Uniform => {
            uniform =
                UniformSampler::new(scene, opts.n, sigma, opts.noise_dir, opts.seed, opts.chunk);
            &uniform
        }
        Mode::Tls => {
            let p = TlsParams {
                n: opts.n,
                sigma,
                seed: opts.seed,
                chunk_rays: opts.chunk,
                ..opts.tls.clone()
            };
            progress.start("tls pilot", None);
            tls = TlsSampler::new(scene, &p)?;
            progress.finish("tls pilot");
            tls_meta = Some(tls.meta().clone());
            &tls
        }
    };
    if !(opts.outliers >= 0.0 && opts.outliers <= 10.0) {
        return Err(SynthError::InvalidParam {
            name: "outliers",
            value: opts.outliers.to_string(),
            reason: "must lie in [0, 10] (a fraction of the surface points)",
        });
    }
    // TLS totals are known only after the scan: its outliers are a fraction
    // of the pilot's estimate (= n), so the count stays deterministic
    let n_outliers = (opts.outliers * opts.n as f64).round() as u64;
    let outliers = OutlierSampler::new(scene, n_outliers, opts.seed, opts.chunk);
    let all = Chained {
        first: sampler,
        second: &outliers,
    };
    let expected = (opts.mode == Mode::Uniform).then_some(opts.n + n_outliers);
    let bbox = (scene.bounds.min, scene.bounds.max);
    let mut w = PointWriters::open(
        out,
        &opts.formats,
        opts.offset,
        bbox,
        expected,
        opts.classify,
    )?;
    progress.start("points", expected);
    stream(&all, &mut w, &scene.face_class, progress)?;
    let n_points = w.n;
    let files = w.finish()?;
    progress.finish("points");
    let t_pts = t1.elapsed().as_secs_f64();

    let lo = scene.bounds.min;
    let hi = scene.bounds.max;
    let topo = scene.topology();
    let mut points = serde_json::Map::new();
    for (f, name) in &files {
        points.insert(f.ext().into(), json!(name));
    }
    let mut info = json!({
        "generator": format!("patchgraph gen {}", env!("CARGO_PKG_VERSION")),
        "scene": scene.kind.name(),
        "kind": if scene.solid { "solid" } else { "surface" },
        "seed": opts.seed,
        "scene_seed": scene.params.seed,
        "rotate": scene.params.rotate,
        "mode": opts.mode,
        "n_requested": opts.n,
        "n_points": n_points,
        "n_surface_points": n_points - n_outliers,
        "n_outliers": n_outliers,
        "noise_pct_of_diag": sigma / scene.diag * 100.0,
        "noise_sigma": sigma,
        "noise_dir": match opts.mode { Mode::Uniform => json!(opts.noise_dir), Mode::Tls => json!("range") },
        "offset": opts.offset,
        "frame": "all files are world = local + offset",
        "diag": scene.diag,
        "bbox_local": [lo, hi],
        "bbox_world": [world(lo, opts.offset), world(hi, opts.offset)],
        "sharp_deg": scene.params.sharp_deg,
        "gt": {
            "mesh": "gt_mesh.ply",
            "sharp_edges_ply": "gt_sharp_edges.ply",
            "sharp_edges_txt": "gt_sharp_edges.txt",
            "sharp_polylines_obj": "gt_sharp_polylines.obj",
            "boundary_edges_txt": "gt_boundary_edges.txt",
            "vertices": scene.mesh.vertices.len(),
            "faces": scene.mesh.faces.len(),
            "area": scene.area,
            "sharp_edges": scene.sharp_edges.len(),
            "sharp_length": scene.sharp_length(),
            "boundary_length": scene.border_length(),
            "topology": topo,
        },
        "points": points,
        "las": {"version": "1.4", "point_format": 6, "scale": LAS_SCALE, "crs": "EPSG:25832"},
        "scene_params": {"dims": scene.dims, "rotation": scene.rotation},
        "timing_s": {"points": (t_pts * 1000.0).round() / 1000.0,
                     "total": (t0.elapsed().as_secs_f64() * 1000.0).round() / 1000.0},
        "argv": opts.argv,
    });
    if let Some(m) = tls_meta {
        info["tls"] = json!(m);
    }
    if let Some(r) = peak_rss_mib() {
        info["peak_rss_mib"] = json!(r);
    }
    let text =
        serde_json::to_vec_pretty(&info).map_err(|e| io_err(&out.join("scene.json"))(e.into()))?;
    write_atomic(&out.join("scene.json"), &text)?;
    Ok(GenReport {
        scene: scene.kind.name().into(),
        mode: opts.mode,
        out: out.to_path_buf(),
        n_points,
        diag: scene.diag,
        gt_faces: scene.mesh.faces.len(),
        gt_sharp_length: scene.sharp_length(),
        seconds: t0.elapsed().as_secs_f64(),
    })
}
