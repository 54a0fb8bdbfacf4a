//! What is in a point file: header facts plus one full streaming pass
//! (count, bounds, classification histogram), as a serialisable
//! [`FileReport`] for `patchgraph info`.

use std::path::Path;

use serde::Serialize;

use crate::geom::Bounds3;
use crate::io::{open_points, PointChunk, ReadError, ReadOptions};

/// Points per chunk during the pass.
const CHUNK: usize = 1 << 20;

/// One classification code and how many points carry it.
#[derive(Clone, Debug, PartialEq, Eq, Serialize)]
pub struct ClassCount {
    pub class: u8,
    /// The ASPRS name for the standard codes (LAS 1.4 R15 table 17), else
    /// "user-defined"/"reserved".
    pub name: &'static str,
    pub count: u64,
}

/// Everything `info` reports about one file.
#[derive(Clone, Debug, Serialize)]
pub struct FileReport {
    pub path: String,
    /// "LAS", "LAZ", "PLY", "PCD", "XYZ".
    pub format: String,
    pub version: Option<String>,
    pub point_format: Option<u8>,
    /// What the header promises, if it promises anything.
    pub header_count: Option<u64>,
    /// Points actually read.
    pub count: u64,
    /// Bounds as stored in the header, if the format stores any (LAS/LAZ).
    pub header_bounds: Option<Bounds3>,
    /// Bounds of the points actually read (`None` for no points). They may
    /// differ from `header_bounds` by up to half a quantum, or more for
    /// files whose header is wrong.
    pub points_bounds: Option<Bounds3>,
    pub scale: Option<[f64; 3]>,
    pub offset: Option<[f64; 3]>,
    /// One-line CRS summary, e.g. "EPSG:26910 [GeoTIFF keys]".
    pub crs: Option<String>,
    /// Points skipped as invalid (PCD: NaN coordinates of organised clouds);
    /// `None` for formats that never skip.
    pub skipped_invalid: Option<u64>,
    /// Whole records past the header's count, not read (LAS; see
    /// [`crate::io::SourceInfo::uncounted`]).
    pub uncounted: u64,
    /// Whether points carry normals.
    pub normals: bool,
    /// Classification histogram (LAS/LAZ only), by code.
    pub classes: Option<Vec<ClassCount>>,
}

/// ASPRS standard class names.
pub fn class_name(c: u8) -> &'static str {
    match c {
        0 => "never classified",
        1 => "unclassified",
        2 => "ground",
        3 => "low vegetation",
        4 => "medium vegetation",
        5 => "high vegetation",
        6 => "building",
        7 => "low point (noise)",
        8 => "model key-point",
        9 => "water",
        10 => "rail",
        11 => "road surface",
        12 => "overlap",
        13 => "wire guard",
        14 => "wire conductor",
        15 => "transmission tower",
        16 => "wire connector",
        17 => "bridge deck",
        18 => "high noise",
        19..=63 => "reserved",
        _ => "user-defined",
    }
}

/// Opens `path`, reads every point once and reports.
pub fn describe(path: &Path) -> Result<FileReport, ReadError> {
    let mut src = open_points(path, &ReadOptions::default())?;
    let info = src.info().clone();
    let mut chunk = PointChunk::default();
    let mut hist = [0u64; 256];
    let mut bounds = Bounds3::empty();
    let mut count = 0u64;
    let mut normals = false;
    let mut classified = false;
    while src.read_chunk(&mut chunk, CHUNK)? {
        count += chunk.len() as u64;
        for p in &chunk.xyz {
            bounds.extend(*p);
        }
        normals |= !chunk.normals.is_empty();
        classified |= !chunk.classification.is_empty();
        for &c in &chunk.classification {
            hist[c as usize] += 1;
        }
    }
    let classes = (classified || matches!(info.format.as_str(), "LAS" | "LAZ")).then(|| {
        (0..=255u8)
            .filter(|&c| hist[c as usize] > 0)
            .map(|c| ClassCount {
                class: c,
                name: class_name(c),
                count: hist[c as usize],
            })
            .collect()
    });
    Ok(FileReport {
        path: path.display().to_string(),
        format: info.format.clone(),
        version: info.version.clone(),
        point_format: info.point_format,
        header_count: info.count,
        count,
        header_bounds: info.bounds,
        points_bounds: (count > 0).then_some(bounds),
        scale: info.quantization.map(|q| q.scale),
        offset: info.quantization.map(|q| q.offset),
        crs: info.crs.as_ref().and_then(|c| c.summary()),
        skipped_invalid: (info.format == "PCD")
            .then(|| info.count.unwrap_or(0).saturating_sub(count)),
        uncounted: info.uncounted,
        normals,
        classes,
    })
}

impl FileReport {
    /// A few lines of text for people (the `info` command without --json).
    pub fn to_text(&self) -> String {
        let mut s = format!("{}\n", self.path);
        let mut fmt = format!("  format       {}", self.format);
        if let Some(v) = &self.version {
            fmt.push_str(&format!(" {v}"));
        }
        if let Some(pf) = self.point_format {
            fmt.push_str(&format!(", point format {pf}"));
        }
        s.push_str(&fmt);
        s.push('\n');
        match self.header_count {
            Some(h) => s.push_str(&format!("  points       {} (header: {h})\n", self.count)),
            None => s.push_str(&format!("  points       {}\n", self.count)),
        }
        // Quantized formats print to their own resolution (JSON keeps the
        // full f64 values).
        let digits = self
            .scale
            .map(|sc| sc.map(|s| (-s.log10() - 1e-9).ceil().clamp(0.0, 12.0) as usize));
        let num = |v: f64, i: usize| match digits {
            Some(d) => format!("{v:.*}", d[i]),
            // Unquantized (often float32) values: micrometres are plenty.
            None => {
                let t = format!("{v:.6}");
                t.trim_end_matches('0').trim_end_matches('.').to_string()
            }
        };
        let b3 = |b: &Bounds3| {
            format!(
                "min {} {} {}  max {} {} {}",
                num(b.min[0], 0),
                num(b.min[1], 1),
                num(b.min[2], 2),
                num(b.max[0], 0),
                num(b.max[1], 1),
                num(b.max[2], 2)
            )
        };
        if let Some(b) = &self.points_bounds {
            s.push_str(&format!("  bounds       {}  (of the points read)\n", b3(b)));
        }
        if let Some(b) = &self.header_bounds {
            s.push_str(&format!(
                "  hdr bounds   {}  (as stored in the header)\n",
                b3(b)
            ));
        }
        if let (Some(sc), Some(of)) = (self.scale, self.offset) {
            s.push_str(&format!(
                "  scale        {} {} {}\n  offset       {} {} {}\n",
                sc[0], sc[1], sc[2], of[0], of[1], of[2]
            ));
        }
        s.push_str(&format!(
            "  crs          {}\n",
            self.crs.as_deref().unwrap_or("none")
        ));
        if let Some(k) = self.skipped_invalid.filter(|&k| k > 0) {
            s.push_str(&format!("  skipped      {k} invalid (NaN) points\n"));
        }
        if self.uncounted > 0 {
            s.push_str(&format!(
                "  unread       {} records past the header's count\n",
                self.uncounted
            ));
        }
        if self.normals {
            s.push_str("  normals      yes\n");
        }
        if let Some(cl) = &self.classes {
            s.push_str("  classes     ");
            if cl.is_empty() {
                s.push_str(" none");
            }
            for c in cl {
                s.push_str(&format!(" {} {}: {};", c.class, c.name, c.count));
            }
            if s.ends_with(';') {
                s.pop();
            }
            s.push('\n');
        }
        s
    }
}
