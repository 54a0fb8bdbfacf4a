//! PLY input: point clouds (streaming [`PlySource`]), triangle meshes and
//! feature lines (the files [`crate::io::ply_write`] writes, and other
//! tools' PLY).
//!
//! Encodings `ascii`, `binary_little_endian` and `binary_big_endian`; every
//! PLY scalar type; vertex `x y z` as any numeric type in any order, optional
//! `nx ny nz`; other vertex properties (colours, intensities, lists) are
//! parsed and skipped. Elements before `vertex` are skipped, elements after
//! it are not read by the point source. Binary bodies are memory-mapped.
//! Header comments written by patchgraph are honoured: `comment origin X Y Z`
//! (added back to float coordinates) and `comment crs_wkt ...`.

use std::fs::File;
use std::io::{BufRead, BufReader, Read, Seek, SeekFrom};
use std::path::Path;

use crate::geom::{FeatureSet, LineKind, Polyline, TriMesh};
use crate::io::las::MmapBytes;
use crate::io::{Crs, PointChunk, PointSource, ReadError, SourceInfo};

/// A header longer than this is not a PLY header.
const MAX_HEADER: usize = 1 << 20;

/// How the body is stored.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Encoding {
    Ascii,
    BinaryLittleEndian,
    BinaryBigEndian,
}

/// A PLY scalar type.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Scalar {
    I8,
    U8,
    I16,
    U16,
    I32,
    U32,
    F32,
    F64,
}

impl Scalar {
    fn parse(s: &str) -> Option<Scalar> {
        Some(match s {
            "char" | "int8" => Scalar::I8,
            "uchar" | "uint8" => Scalar::U8,
            "short" | "int16" => Scalar::I16,
            "ushort" | "uint16" => Scalar::U16,
            "int" | "int32" => Scalar::I32,
            "uint" | "uint32" => Scalar::U32,
            "float" | "float32" => Scalar::F32,
            "double" | "float64" => Scalar::F64,
            _ => return None,
        })
    }

    pub fn size(self) -> usize {
        match self {
            Scalar::I8 | Scalar::U8 => 1,
            Scalar::I16 | Scalar::U16 => 2,
            Scalar::I32 | Scalar::U32 | Scalar::F32 => 4,
            Scalar::F64 => 8,
        }
    }

    /// Reads one value; `b` holds at least `size()` bytes.
    fn read(self, b: &[u8], big: bool) -> f64 {
        macro_rules! get {
            ($t:ty, $n:expr) => {{
                let mut a = [0u8; $n];
                a.copy_from_slice(&b[..$n]);
                if big {
                    <$t>::from_be_bytes(a) as f64
                } else {
                    <$t>::from_le_bytes(a) as f64
                }
            }};
        }
        match self {
            Scalar::I8 => b[0] as i8 as f64,
            Scalar::U8 => b[0] as f64,
            Scalar::I16 => get!(i16, 2),
            Scalar::U16 => get!(u16, 2),
            Scalar::I32 => get!(i32, 4),
            Scalar::U32 => get!(u32, 4),
            Scalar::F32 => get!(f32, 4),
            Scalar::F64 => get!(f64, 8),
        }
    }
}

/// One property of an element.
#[derive(Clone, Debug, PartialEq)]
pub enum Property {
    Scalar {
        name: String,
        ty: Scalar,
    },
    List {
        name: String,
        count: Scalar,
        item: Scalar,
    },
}

impl Property {
    pub fn name(&self) -> &str {
        match self {
            Property::Scalar { name, .. } | Property::List { name, .. } => name,
        }
    }
}

/// One element declaration (`element vertex 8` and its properties).
#[derive(Clone, Debug, PartialEq)]
pub struct Element {
    pub name: String,
    pub count: u64,
    pub props: Vec<Property>,
}

impl Element {
    /// Index of the property called `name`.
    pub fn index(&self, name: &str) -> Option<usize> {
        self.props.iter().position(|p| p.name() == name)
    }
    /// Bytes per row if every property is a scalar.
    fn fixed_size(&self) -> Option<usize> {
        self.props
            .iter()
            .map(|p| match p {
                Property::Scalar { ty, .. } => Some(ty.size()),
                Property::List { .. } => None,
            })
            .sum()
    }
}

/// A parsed PLY header.
#[derive(Clone, Debug)]
pub struct PlyHeader {
    pub encoding: Encoding,
    pub version: String,
    pub elements: Vec<Element>,
    pub comments: Vec<String>,
    /// Byte offset of the body.
    pub body_start: usize,
}

impl PlyHeader {
    /// Reads and parses the header of `path`.
    pub fn read(path: &Path) -> Result<PlyHeader, ReadError> {
        crate::io::check_file(path)?;
        let f = File::open(path).map_err(|e| ReadError::io(path, e))?;
        let mut prefix = Vec::new();
        f.take(MAX_HEADER as u64)
            .read_to_end(&mut prefix)
            .map_err(|e| ReadError::io(path, e))?;
        PlyHeader::parse(path, &prefix)
    }

    /// Parses a header from the first bytes of a file.
    pub fn parse(path: &Path, bytes: &[u8]) -> Result<PlyHeader, ReadError> {
        let bad = |line: usize, reason: String| {
            ReadError::header(
                path,
                if line > 0 {
                    format!("line {line}: {reason}")
                } else {
                    reason
                },
            )
        };
        if !bytes.starts_with(b"ply\n") && !bytes.starts_with(b"ply\r\n") {
            return Err(bad(0, "does not start with the 'ply' magic line".into()));
        }
        let mut pos = 0usize;
        let mut encoding = None;
        let mut version = String::new();
        let mut elements: Vec<Element> = Vec::new();
        let mut comments = Vec::new();
        let mut line_no = 0usize;
        loop {
            let Some(nl) = bytes[pos..].iter().position(|&b| b == b'\n') else {
                return Err(bad(
                    0,
                    if bytes.len() >= MAX_HEADER {
                        format!("no 'end_header' in the first {MAX_HEADER} bytes")
                    } else {
                        "file ends before 'end_header'".into()
                    },
                ));
            };
            let raw = &bytes[pos..pos + nl];
            pos += nl + 1;
            line_no += 1;
            let line = std::str::from_utf8(raw)
                .map_err(|_| bad(line_no, "header line is not text".into()))?
                .trim_end_matches('\r');
            let mut tok = line.split_ascii_whitespace();
            let Some(kw) = tok.next() else { continue };
            match kw {
                "ply" if line_no == 1 => {}
                "comment" | "obj_info" => {
                    comments.push(line[kw.len()..].trim().to_string());
                }
                "format" => {
                    let e = tok.next().unwrap_or("");
                    encoding = Some(match e {
                        "ascii" => Encoding::Ascii,
                        "binary_little_endian" => Encoding::BinaryLittleEndian,
                        "binary_big_endian" => Encoding::BinaryBigEndian,
                        _ => return Err(bad(line_no, format!("unknown format {e:?}"))),
                    });
                    version = tok.next().unwrap_or("").to_string();
                }
                "element" => {
                    let (Some(name), Some(n)) = (tok.next(), tok.next()) else {
                        return Err(bad(line_no, format!("malformed element line {line:?}")));
                    };
                    let count = n
                        .parse::<u64>()
                        .map_err(|_| bad(line_no, format!("element {name}: bad count {n:?}")))?;
                    elements.push(Element {
                        name: name.to_string(),
                        count,
                        props: Vec::new(),
                    });
                }
                "property" => {
                    let Some(el) = elements.last_mut() else {
                        return Err(bad(line_no, "property before any element".into()));
                    };
                    let words: Vec<&str> = tok.collect();
                    let ty = |s: &str| {
                        Scalar::parse(s)
                            .ok_or_else(|| bad(line_no, format!("unknown property type {s:?}")))
                    };
                    let prop = match words.as_slice() {
                        ["list", c, i, name] => Property::List {
                            name: name.to_string(),
                            count: ty(c)?,
                            item: ty(i)?,
                        },
                        [t, name] if *t != "list" => Property::Scalar {
                            name: name.to_string(),
                            ty: ty(t)?,
                        },
                        _ => return Err(bad(line_no, format!("malformed property {line:?}"))),
                    };
                    el.props.push(prop);
                }
                "end_header" => break,
                _ => return Err(bad(line_no, format!("unknown header keyword {kw:?}"))),
            }
        }
        let encoding = encoding.ok_or_else(|| bad(0, "no 'format' line".into()))?;
        Ok(PlyHeader {
            encoding,
            version,
            elements,
            comments,
            body_start: pos,
        })
    }

    /// The `comment origin X Y Z` offset, or zero.
    pub fn origin(&self) -> [f64; 3] {
        for c in &self.comments {
            if let Some(rest) = c.strip_prefix("origin ") {
                let v: Vec<f64> = rest
                    .split_ascii_whitespace()
                    .filter_map(|t| t.parse().ok())
                    .collect();
                if v.len() == 3 && v.iter().all(|x| x.is_finite()) {
                    return [v[0], v[1], v[2]];
                }
            }
        }
        [0.0; 3]
    }

    /// The CRS from a `comment crs_wkt ...` line.
    pub fn crs(&self) -> Option<Crs> {
        self.comments.iter().find_map(|c| {
            let w = c.strip_prefix("crs_wkt ")?.trim();
            (!w.is_empty()).then(|| Crs {
                wkt: Some(w.to_string()),
                geotiff_keys: None,
            })
        })
    }

    fn encoding_name(&self) -> &'static str {
        match self.encoding {
            Encoding::Ascii => "ascii",
            Encoding::BinaryLittleEndian => "binary_little_endian",
            Encoding::BinaryBigEndian => "binary_big_endian",
        }
    }
}

/// One decoded row: scalar values by property index (NaN for lists) and list
/// contents by property index (empty for scalars).
#[derive(Default)]
struct Row {
    vals: Vec<f64>,
    lists: Vec<Vec<f64>>,
}

/// A cursor over the body, row by row, in either encoding.
enum Body {
    Binary {
        map: MmapBytes,
        pos: usize,
        big: bool,
        /// How far (bytes) consumed pages have been handed back.
        released: usize,
    },
    Ascii {
        rd: BufReader<File>,
        line: u64,
        buf: String,
    },
}

/// Why a row could not be read.
enum RowError {
    /// The body ends inside the row.
    Eof,
    Fatal(ReadError),
}

impl Body {
    fn open(path: &Path, h: &PlyHeader) -> Result<Body, ReadError> {
        Ok(match h.encoding {
            Encoding::Ascii => {
                let mut f = File::open(path).map_err(|e| ReadError::io(path, e))?;
                f.seek(SeekFrom::Start(h.body_start as u64))
                    .map_err(|e| ReadError::io(path, e))?;
                Body::Ascii {
                    rd: BufReader::with_capacity(1 << 20, f),
                    line: count_lines(path, h.body_start)?,
                    buf: String::new(),
                }
            }
            enc => {
                let map = MmapBytes::map(path)?;
                let _ = map.0.advise(memmap2::Advice::Sequential);
                Body::Binary {
                    map,
                    pos: h.body_start,
                    big: enc == Encoding::BinaryBigEndian,
                    released: 0,
                }
            }
        })
    }

    /// Hands the pages already read back to the kernel, so resident memory
    /// stays bounded by the chunk size, not the file size.
    fn release_consumed(&mut self) {
        if let Body::Binary {
            map, pos, released, ..
        } = self
        {
            let upto = *pos / 4096 * 4096;
            if upto > *released {
                // SAFETY: read-only, file-backed map; no slice into the
                // released range is alive, and a later access would simply
                // fault the pages back in from the file.
                let _ = unsafe {
                    map.0.unchecked_advise_range(
                        memmap2::UncheckedAdvice::DontNeed,
                        *released,
                        upto - *released,
                    )
                };
                *released = upto;
            }
        }
    }

    /// A human position for error messages: "line N" for ascii.
    fn where_(&self) -> Option<u64> {
        match self {
            Body::Ascii { line, .. } => Some(*line),
            Body::Binary { .. } => None,
        }
    }

    /// Bytes left (binary only).
    fn remaining(&self) -> Option<usize> {
        match self {
            Body::Binary { map, pos, .. } => Some(map.as_ref().len().saturating_sub(*pos)),
            Body::Ascii { .. } => None,
        }
    }

    /// Skips `n` rows of `el`.
    fn skip(&mut self, path: &Path, el: &Element, row: &mut Row) -> Result<(), ReadError> {
        if let (Body::Binary { map, pos, .. }, Some(size)) = (&mut *self, el.fixed_size()) {
            let need = (el.count as usize).saturating_mul(size);
            if map.as_ref().len().saturating_sub(*pos) < need {
                return Err(ReadError::data(
                    path,
                    format!("file ends inside element {:?}", el.name),
                ));
            }
            *pos += need;
            return Ok(());
        }
        for i in 0..el.count {
            match self.read_row(path, el, row) {
                Ok(()) => {}
                Err(RowError::Eof) => {
                    return Err(ReadError::data(
                        path,
                        format!("file ends in {} {i} of {}", el.name, el.count),
                    ))
                }
                Err(RowError::Fatal(e)) => return Err(e),
            }
        }
        Ok(())
    }

    fn read_row(&mut self, path: &Path, el: &Element, row: &mut Row) -> Result<(), RowError> {
        let n = el.props.len();
        row.vals.resize(n, f64::NAN);
        row.lists.resize_with(n, Vec::new);
        match self {
            Body::Binary { map, pos, big, .. } => {
                let b = map.as_ref();
                for (i, p) in el.props.iter().enumerate() {
                    match *p {
                        Property::Scalar { ty, .. } => {
                            let s = ty.size();
                            if b.len() < *pos + s {
                                return Err(RowError::Eof);
                            }
                            row.vals[i] = ty.read(&b[*pos..], *big);
                            *pos += s;
                        }
                        Property::List { count, item, .. } => {
                            let s = count.size();
                            if b.len() < *pos + s {
                                return Err(RowError::Eof);
                            }
                            let k = count.read(&b[*pos..], *big);
                            *pos += s;
                            let is = item.size();
                            if !(0.0..=((b.len() - *pos) / is) as f64).contains(&k) {
                                return Err(if k < 0.0 {
                                    RowError::Fatal(ReadError::data(
                                        path,
                                        format!("negative list length {k} in {}", el.name),
                                    ))
                                } else {
                                    RowError::Eof
                                });
                            }
                            let l = &mut row.lists[i];
                            l.clear();
                            for _ in 0..k as usize {
                                l.push(item.read(&b[*pos..], *big));
                                *pos += is;
                            }
                        }
                    }
                }
                Ok(())
            }
            Body::Ascii { rd, line, buf } => {
                // Rows are lines; blank lines are tolerated.
                loop {
                    buf.clear();
                    let got = rd
                        .read_line(buf)
                        .map_err(|e| RowError::Fatal(ReadError::io(path, e)))?;
                    if got == 0 {
                        return Err(RowError::Eof);
                    }
                    *line += 1;
                    if !buf.trim().is_empty() {
                        break;
                    }
                }
                let lno = *line;
                let mut tok = buf.split_ascii_whitespace();
                let mut next = |what: &str| -> Result<f64, RowError> {
                    let t = tok.next().ok_or_else(|| {
                        RowError::Fatal(ReadError::line(
                            path,
                            lno,
                            format!("too few values for {} (missing {what})", el.name),
                        ))
                    })?;
                    t.parse::<f64>().map_err(|_| {
                        RowError::Fatal(ReadError::line(
                            path,
                            lno,
                            format!("{what}: {t:?} is not a number"),
                        ))
                    })
                };
                for (i, p) in el.props.iter().enumerate() {
                    match p {
                        Property::Scalar { name, .. } => row.vals[i] = next(name)?,
                        Property::List { name, .. } => {
                            let k = next(name)?;
                            if !(0.0..=1e6).contains(&k) || k.fract() != 0.0 {
                                return Err(RowError::Fatal(ReadError::line(
                                    path,
                                    lno,
                                    format!("bad list length {k} for {name}"),
                                )));
                            }
                            let mut l = std::mem::take(&mut row.lists[i]);
                            l.clear();
                            for _ in 0..k as usize {
                                l.push(next(name)?);
                            }
                            row.lists[i] = l;
                        }
                    }
                }
                Ok(())
            }
        }
    }
}

/// The line number of the last header line (body starts after it).
fn count_lines(path: &Path, body_start: usize) -> Result<u64, ReadError> {
    let mut f = File::open(path).map_err(|e| ReadError::io(path, e))?;
    let mut b = vec![0u8; body_start];
    f.read_exact(&mut b).map_err(|e| ReadError::io(path, e))?;
    Ok(b.iter().filter(|&&c| c == b'\n').count() as u64)
}

/// Where the vertex coordinates live in a vertex row.
struct VertexLayout {
    xyz: [usize; 3],
    normals: Option<[usize; 3]>,
}

fn vertex_layout(path: &Path, el: &Element) -> Result<VertexLayout, ReadError> {
    let scalar = |n: &str| -> Result<Option<usize>, ReadError> {
        match el.index(n) {
            None => Ok(None),
            Some(i) => match el.props[i] {
                Property::Scalar { .. } => Ok(Some(i)),
                Property::List { .. } => Err(ReadError::header(
                    path,
                    format!("vertex property {n} is a list, expected a number"),
                )),
            },
        }
    };
    let mut xyz = [0; 3];
    for (k, n) in ["x", "y", "z"].iter().enumerate() {
        xyz[k] = scalar(n)?.ok_or_else(|| {
            ReadError::header(path, format!("vertex element has no {n} property"))
        })?;
    }
    let normals = match (scalar("nx")?, scalar("ny")?, scalar("nz")?) {
        (Some(a), Some(b), Some(c)) => Some([a, b, c]),
        _ => None,
    };
    Ok(VertexLayout { xyz, normals })
}

/// Opens the body positioned at the start of element `name`, skipping the
/// elements before it. Returns the body, the element's index and a row.
fn seek_element(
    path: &Path,
    h: &PlyHeader,
    name: &str,
) -> Result<Option<(Body, usize, Row)>, ReadError> {
    let Some(idx) = h.elements.iter().position(|e| e.name == name) else {
        return Ok(None);
    };
    let mut body = Body::open(path, h)?;
    let mut row = Row::default();
    for el in &h.elements[..idx] {
        body.skip(path, el, &mut row)?;
    }
    Ok(Some((body, idx, row)))
}

/// A streaming PLY point source over the `vertex` element.
pub struct PlySource {
    info: SourceInfo,
    el: Element,
    layout: VertexLayout,
    origin: [f64; 3],
    body: Body,
    row: Row,
    next: u64,
}

/// Opens a PLY point cloud (or the vertices of a PLY mesh) as a source.
pub fn open_ply_points(path: &Path) -> Result<Box<dyn PointSource>, ReadError> {
    Ok(Box::new(PlySource::open(path)?))
}

impl PlySource {
    pub fn open(path: &Path) -> Result<PlySource, ReadError> {
        let h = PlyHeader::read(path)?;
        let (body, idx, row) = seek_element(path, &h, "vertex")?
            .ok_or_else(|| ReadError::header(path, "no vertex element"))?;
        let el = h.elements[idx].clone();
        let layout = vertex_layout(path, &el)?;
        // A fixed-size binary body can be checked against the file length
        // now, like LAS; otherwise running out is found while reading.
        if let (Some(size), Some(left)) = (el.fixed_size(), body.remaining()) {
            let found = (left / size.max(1)) as u64;
            if found < el.count {
                return Err(ReadError::Truncated {
                    path: path.to_path_buf(),
                    promised: el.count,
                    found,
                });
            }
        }
        let info = SourceInfo {
            path: path.to_path_buf(),
            format: "PLY".into(),
            version: Some(format!("{} {}", h.encoding_name(), h.version)),
            point_format: None,
            count: Some(el.count),
            bounds: None,
            quantization: None,
            uncounted: 0,
            crs: h.crs(),
        };
        Ok(PlySource {
            info,
            origin: h.origin(),
            el,
            layout,
            body,
            row,
            next: 0,
        })
    }
}

impl PointSource for PlySource {
    fn info(&self) -> &SourceInfo {
        &self.info
    }

    fn read_chunk(&mut self, chunk: &mut PointChunk, max: usize) -> Result<bool, ReadError> {
        chunk.clear();
        let path = &self.info.path;
        let n = (max.max(1) as u64).min(self.el.count - self.next);
        for _ in 0..n {
            let i = self.next;
            match self.body.read_row(path, &self.el, &mut self.row) {
                Ok(()) => {}
                Err(RowError::Eof) => {
                    return Err(ReadError::Truncated {
                        path: path.clone(),
                        promised: self.el.count,
                        found: i,
                    })
                }
                Err(RowError::Fatal(e)) => return Err(e),
            }
            let v = &self.row.vals;
            let [a, b, c] = self.layout.xyz;
            let p = [
                v[a] + self.origin[0],
                v[b] + self.origin[1],
                v[c] + self.origin[2],
            ];
            if !p.iter().all(|x| x.is_finite()) {
                return Err(ReadError::NonFinite {
                    path: path.clone(),
                    line_or_index: match self.body.where_() {
                        Some(l) => format!("vertex {i} (line {l}): {:?}", [v[a], v[b], v[c]]),
                        None => format!("vertex {i}: {:?}", [v[a], v[b], v[c]]),
                    },
                });
            }
            chunk.xyz.push(p);
            if let Some([a, b, c]) = self.layout.normals {
                chunk.normals.push([v[a] as f32, v[b] as f32, v[c] as f32]);
            }
            self.next += 1;
        }
        self.body.release_consumed();
        Ok(!chunk.is_empty())
    }
}

/// Vertices (origin applied), the values of one extra property per vertex
/// (empty if not asked for), and the body positioned after the vertices.
type Vertices = (Vec<[f64; 3]>, Vec<f64>, Body);

/// Reads all vertices of `h`'s vertex element (with the origin applied).
fn read_vertices(path: &Path, h: &PlyHeader, extra: Option<&str>) -> Result<Vertices, ReadError> {
    let (mut body, idx, mut row) = seek_element(path, h, "vertex")?
        .ok_or_else(|| ReadError::header(path, "no vertex element"))?;
    let el = &h.elements[idx];
    let layout = vertex_layout(path, el)?;
    let extra_idx = extra.and_then(|n| el.index(n));
    let origin = h.origin();
    let mut verts = Vec::with_capacity(el.count.min(1 << 24) as usize);
    let mut extras = Vec::new();
    for i in 0..el.count {
        match body.read_row(path, el, &mut row) {
            Ok(()) => {}
            Err(RowError::Eof) => {
                return Err(ReadError::Truncated {
                    path: path.to_path_buf(),
                    promised: el.count,
                    found: i,
                })
            }
            Err(RowError::Fatal(e)) => return Err(e),
        }
        let [a, b, c] = layout.xyz;
        let p = [
            row.vals[a] + origin[0],
            row.vals[b] + origin[1],
            row.vals[c] + origin[2],
        ];
        if !p.iter().all(|x| x.is_finite()) {
            return Err(ReadError::NonFinite {
                path: path.to_path_buf(),
                line_or_index: format!("vertex {i}"),
            });
        }
        verts.push(p);
        if let Some(k) = extra_idx {
            extras.push(row.vals[k]);
        }
    }
    Ok((verts, extras, body))
}

fn index(path: &Path, v: f64, n: usize, what: &str) -> Result<u32, ReadError> {
    if v >= 0.0 && v.fract() == 0.0 && (v as usize) < n {
        Ok(v as u32)
    } else {
        Err(ReadError::data(
            path,
            format!("{what}: vertex index {v} out of range (0..{n})"),
        ))
    }
}

/// Reads the rows of the elements after the vertex element, calling `f` on
/// rows of `want`.
fn for_rows_after_vertices(
    path: &Path,
    h: &PlyHeader,
    mut body: Body,
    want: &str,
    mut f: impl FnMut(u64, &Element, &Row) -> Result<(), ReadError>,
) -> Result<(), ReadError> {
    let vi = h
        .elements
        .iter()
        .position(|e| e.name == "vertex")
        .unwrap_or(0);
    if h.elements[..vi].iter().any(|e| e.name == want) {
        return Err(ReadError::header(
            path,
            format!("element {want} comes before vertex (not supported)"),
        ));
    }
    let mut row = Row::default();
    for el in &h.elements[vi + 1..] {
        if el.name != want {
            body.skip(path, el, &mut row)?;
            continue;
        }
        for i in 0..el.count {
            match body.read_row(path, el, &mut row) {
                Ok(()) => f(i, el, &row)?,
                Err(RowError::Eof) => {
                    return Err(ReadError::data(
                        path,
                        format!("file ends in {want} {i} of {}", el.count),
                    ))
                }
                Err(RowError::Fatal(e)) => return Err(e),
            }
        }
        return Ok(());
    }
    Ok(())
}

/// Reads a PLY triangle mesh: vertices (origin applied) and faces
/// (`vertex_indices` or `vertex_index` lists; polygons are fanned into
/// triangles). Elements other than vertex and face are skipped.
pub fn read_mesh_ply(path: &Path) -> Result<TriMesh, ReadError> {
    let h = PlyHeader::read(path)?;
    let (vertices, _, body) = read_vertices(path, &h, None)?;
    let n = vertices.len();
    let mut faces = Vec::new();
    {
        if let Some(fe) = h.elements.iter().find(|e| e.name == "face") {
            let li = fe
                .index("vertex_indices")
                .or_else(|| fe.index("vertex_index"))
                .filter(|&i| matches!(fe.props[i], Property::List { .. }))
                .ok_or_else(|| {
                    ReadError::header(path, "face element has no vertex_indices list")
                })?;
            for_rows_after_vertices(path, &h, body, "face", |i, _, row| {
                let l = &row.lists[li];
                if l.len() < 3 {
                    return Err(ReadError::data(
                        path,
                        format!("face {i} has {} vertices", l.len()),
                    ));
                }
                let what = format!("face {i}");
                let a = index(path, l[0], n, &what)?;
                for k in 1..l.len() - 1 {
                    faces.push([
                        a,
                        index(path, l[k], n, &what)?,
                        index(path, l[k + 1], n, &what)?,
                    ]);
                }
                Ok(())
            })?;
        }
    }
    Ok(TriMesh { vertices, faces })
}

/// Kind codes of [`crate::io::ply_write::write_features_ply`].
pub(crate) fn kind_of(code: f64) -> Option<LineKind> {
    match code as i64 {
        0 => Some(LineKind::Crease),
        1 => Some(LineKind::Border),
        _ => None,
    }
}

/// Reads feature lines written as a PLY vertex + edge file (vertex `kind`
/// 0 crease, 1 border, 2 corner; edge `vertex1 vertex2 kind`). Edges are
/// chained back into polylines (see [`chain_edges`]); isolated vertices of
/// kind 2 are corners.
pub fn read_features_ply(path: &Path) -> Result<FeatureSet, ReadError> {
    let h = PlyHeader::read(path)?;
    let (verts, kinds, body) = read_vertices(path, &h, Some("kind"))?;
    let n = verts.len();
    let mut edges = Vec::new();
    if let Some(ee) = h.elements.iter().find(|e| e.name == "edge") {
        let (a, b) = match (ee.index("vertex1"), ee.index("vertex2")) {
            (Some(a), Some(b)) => (a, b),
            _ => {
                return Err(ReadError::header(
                    path,
                    "edge element has no vertex1/vertex2",
                ))
            }
        };
        let k = ee.index("kind");
        for_rows_after_vertices(path, &h, body, "edge", |i, _, row| {
            let what = format!("edge {i}");
            let kind = k
                .and_then(|k| kind_of(row.vals[k]))
                .unwrap_or(LineKind::Crease);
            edges.push((
                index(path, row.vals[a], n, &what)?,
                index(path, row.vals[b], n, &what)?,
                kind,
            ));
            Ok(())
        })?;
    }
    let mut used = vec![false; n];
    for &(a, b, _) in &edges {
        used[a as usize] = true;
        used[b as usize] = true;
    }
    let corners = (0..n)
        .filter(|&i| !used[i] && kinds.get(i).is_some_and(|&k| k == 2.0))
        .map(|i| verts[i])
        .collect();
    Ok(FeatureSet {
        lines: chain_edges(&verts, &edges),
        corners,
    })
}

/// Chains edges into polylines: each maximal path between vertices of degree
/// other than 2 (or of a different kind) becomes one open line, each cycle of
/// degree-2 vertices one closed line. Lines come out in order of their first
/// edge, so the writer's own files read back in the order written.
pub fn chain_edges(verts: &[[f64; 3]], edges: &[(u32, u32, LineKind)]) -> Vec<Polyline> {
    let n = verts.len();
    let mut adj: Vec<Vec<usize>> = vec![Vec::new(); n];
    for (e, &(a, b, _)) in edges.iter().enumerate() {
        adj[a as usize].push(e);
        adj[b as usize].push(e);
    }
    let other = |e: usize, v: usize| {
        let (a, b, _) = edges[e];
        if a as usize == v {
            b as usize
        } else {
            a as usize
        }
    };
    let mut done = vec![false; edges.len()];
    let mut lines = Vec::new();
    for e0 in 0..edges.len() {
        if done[e0] {
            continue;
        }
        let kind = edges[e0].2;
        // Walk backwards from e0's first vertex to a line end, then forward.
        let through = |v: usize, from: usize| -> Option<usize> {
            (adj[v].len() == 2)
                .then(|| adj[v].iter().copied().find(|&e| e != from))
                .flatten()
                .filter(|&e| edges[e].2 == kind)
        };
        let mut start_v = edges[e0].0 as usize;
        let mut start_e = e0;
        let mut closed = false;
        while let Some(e) = through(start_v, start_e) {
            if e == e0 {
                closed = true;
                break;
            }
            start_v = other(e, start_v);
            start_e = e;
        }
        if closed {
            start_v = edges[e0].0 as usize;
            start_e = e0;
        }
        let mut pts = vec![verts[start_v]];
        let mut v = start_v;
        let mut e = start_e;
        loop {
            done[e] = true;
            v = other(e, v);
            if closed && v == start_v {
                break;
            }
            pts.push(verts[v]);
            match through(v, e) {
                Some(ne) if !done[ne] => e = ne,
                _ => break,
            }
        }
        lines.push(Polyline {
            kind,
            points: pts,
            closed,
        });
    }
    lines
}

#[cfg(test)]
mod tests {
    use super::*;

    fn v(n: usize) -> Vec<[f64; 3]> {
        (0..n).map(|i| [i as f64, 0.0, 0.0]).collect()
    }

    #[test]
    fn chains_split_at_junctions_and_kinds_and_close_cycles() {
        use LineKind::{Border, Crease};
        // A T-junction at 1 (0-1-2 and 1-3), then a border triangle 4-5-6.
        let edges = [
            (0, 1, Crease),
            (1, 2, Crease),
            (3, 1, Crease),
            (4, 5, Border),
            (5, 6, Border),
            (6, 4, Border),
        ];
        let lines = chain_edges(&v(7), &edges);
        let ids = |l: &Polyline| l.points.iter().map(|p| p[0] as usize).collect::<Vec<_>>();
        assert_eq!(lines.len(), 4);
        assert_eq!(ids(&lines[0]), vec![0, 1]);
        assert_eq!(ids(&lines[1]), vec![1, 2]);
        assert_eq!(ids(&lines[2]), vec![3, 1]);
        assert_eq!(ids(&lines[3]), vec![4, 5, 6]);
        assert!(lines[3].closed && lines[3].kind == Border);
        assert!(!lines[0].closed);
        // A kind change splits a path even at a degree-2 vertex.
        let lines = chain_edges(&v(3), &[(0, 1, Crease), (1, 2, Border)]);
        assert_eq!(lines.len(), 2);
    }

    #[test]
    fn header_parse_rejects_garbage_without_panicking() {
        let p = Path::new("x.ply");
        for bad in [
            &b""[..],
            b"ply",
            b"ply\n",
            b"ply\nformat ascii 1.0\nelement\nend_header\n",
            b"ply\nformat ascii 1.0\nproperty float x\nend_header\n",
            b"ply\nformat ascii 1.0\nelement v -3\nend_header\n",
            b"ply\nformat ascii 1.0\nelement v 1\nproperty list float\nend_header\n",
            b"ply\nformat ascii 1.0\n\xff\xfe\nend_header\n",
        ] {
            let e = PlyHeader::parse(p, bad).unwrap_err();
            assert!(matches!(e, ReadError::BadHeader { .. }), "{e}");
        }
        let h = PlyHeader::parse(
            p,
            b"ply\nformat binary_big_endian 1.0\nobj_info x\nelement vertex 0\nproperty uint8 a\nend_header\n",
        )
        .unwrap();
        assert_eq!(h.encoding, Encoding::BinaryBigEndian);
        assert_eq!(h.elements[0].props.len(), 1);
    }
}
