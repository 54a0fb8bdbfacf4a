//! PCD (Point Cloud Library) point input: `DATA ascii`, `binary` and
//! `binary_compressed` (LZF, column-major), PCD 0.7 headers.
//!
//! Fields `x y z` (any case, float or double) are required; `normal_x
//! normal_y normal_z` give normals and a `classification` field (as PDAL
//! writes it) gives classes, so the class filter works on such files. Other
//! fields are skipped by size. Organised clouds (HEIGHT > 1) mark missing
//! returns with NaN coordinates: those points are skipped, not errors, so a
//! PCD source can yield fewer points than its header's POINTS (the
//! difference is the number skipped); infinite coordinates are errors.
//!
//! `ascii` and `binary` bodies stream (binary through a memory map);
//! `binary_compressed` is one LZF block over the whole cloud, so it is
//! decompressed at open and holds POINTS × point size bytes.

use std::fs::File;
use std::io::{BufRead, BufReader, Read, Seek, SeekFrom};
use std::path::Path;

use crate::io::las::MmapBytes;
use crate::io::{PointChunk, PointSource, ReadError, ReadOptions, SourceInfo};

/// A header longer than this is not a PCD header.
const MAX_HEADER: u64 = 1 << 16;

/// How the body is stored.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PcdData {
    Ascii,
    Binary,
    BinaryCompressed,
}

/// One FIELDS entry with its SIZE, TYPE and COUNT.
#[derive(Clone, Debug, PartialEq)]
pub struct PcdField {
    pub name: String,
    pub size: usize,
    /// 'F', 'U' or 'I'.
    pub ty: char,
    pub count: usize,
}

impl PcdField {
    fn bytes(&self) -> usize {
        self.size * self.count
    }

    /// Reads one value (little-endian, as PCL writes).
    fn read(&self, b: &[u8]) -> f64 {
        let mut a = [0u8; 8];
        a[..self.size].copy_from_slice(&b[..self.size]);
        match (self.ty, self.size) {
            ('F', 4) => f32::from_le_bytes([a[0], a[1], a[2], a[3]]) as f64,
            ('F', _) => f64::from_le_bytes(a),
            ('U', 1) => a[0] as f64,
            ('U', 2) => u16::from_le_bytes([a[0], a[1]]) as f64,
            ('U', 4) => u32::from_le_bytes([a[0], a[1], a[2], a[3]]) as f64,
            ('U', _) => u64::from_le_bytes(a) as f64,
            ('I', 1) => a[0] as i8 as f64,
            ('I', 2) => i16::from_le_bytes([a[0], a[1]]) as f64,
            ('I', 4) => i32::from_le_bytes([a[0], a[1], a[2], a[3]]) as f64,
            _ => i64::from_le_bytes(a) as f64,
        }
    }
}

/// A parsed PCD header.
#[derive(Clone, Debug)]
pub struct PcdHeader {
    pub version: String,
    pub fields: Vec<PcdField>,
    pub width: u64,
    pub height: u64,
    pub points: u64,
    pub data: PcdData,
    /// Byte offset of the body.
    pub body_start: usize,
    /// Lines before the body (for ascii line numbers).
    pub header_lines: u64,
}

impl PcdHeader {
    pub fn read(path: &Path) -> Result<PcdHeader, ReadError> {
        crate::io::check_file(path)?;
        let f = File::open(path).map_err(|e| ReadError::io(path, e))?;
        let mut prefix = Vec::new();
        f.take(MAX_HEADER)
            .read_to_end(&mut prefix)
            .map_err(|e| ReadError::io(path, e))?;
        PcdHeader::parse(path, &prefix)
    }

    pub fn parse(path: &Path, bytes: &[u8]) -> Result<PcdHeader, ReadError> {
        let bad =
            |line: u64, reason: String| ReadError::header(path, format!("line {line}: {reason}"));
        let (mut names, mut sizes, mut types, mut counts) = (vec![], vec![], vec![], vec![]);
        let (mut width, mut height, mut points) = (None, 1u64, None);
        let mut version = String::new();
        let mut pos = 0usize;
        let mut line = 0u64;
        let data = loop {
            let Some(nl) = bytes[pos..].iter().position(|&b| b == b'\n') else {
                return Err(ReadError::header(path, "no DATA line: not a PCD header"));
            };
            let raw = &bytes[pos..pos + nl];
            pos += nl + 1;
            line += 1;
            let text = std::str::from_utf8(raw)
                .map_err(|_| bad(line, "header line is not text".into()))?
                .trim();
            if text.is_empty() || text.starts_with('#') {
                continue;
            }
            let mut tok = text.split_ascii_whitespace();
            let kw = tok.next().unwrap_or("").to_ascii_uppercase();
            let rest: Vec<&str> = tok.collect();
            let nums = |what: &str| -> Result<Vec<u64>, ReadError> {
                rest.iter()
                    .map(|t| {
                        t.parse::<u64>()
                            .map_err(|_| bad(line, format!("{what}: {t:?} is not a count")))
                    })
                    .collect()
            };
            let one = |what: &str| -> Result<u64, ReadError> {
                match nums(what)?.as_slice() {
                    [n] => Ok(*n),
                    _ => Err(bad(line, format!("{what} needs one number"))),
                }
            };
            match kw.as_str() {
                "VERSION" => version = rest.join(" "),
                "FIELDS" => names = rest.iter().map(|s| s.to_string()).collect(),
                "SIZE" => sizes = nums("SIZE")?,
                "TYPE" => types = rest.iter().map(|s| s.to_ascii_uppercase()).collect(),
                "COUNT" => counts = nums("COUNT")?,
                "WIDTH" => width = Some(one("WIDTH")?),
                "HEIGHT" => height = one("HEIGHT")?,
                "POINTS" => points = Some(one("POINTS")?),
                "VIEWPOINT" => {}
                "DATA" => {
                    break match rest.first().map(|s| s.to_ascii_lowercase()).as_deref() {
                        Some("ascii") => PcdData::Ascii,
                        Some("binary") => PcdData::Binary,
                        Some("binary_compressed") => PcdData::BinaryCompressed,
                        other => {
                            return Err(bad(
                                line,
                                format!("unknown DATA {:?}", other.unwrap_or("")),
                            ))
                        }
                    }
                }
                _ => return Err(bad(line, format!("unknown header keyword {kw:?}"))),
            }
        };
        if names.is_empty() {
            return Err(ReadError::header(path, "no FIELDS"));
        }
        if counts.is_empty() {
            counts = vec![1; names.len()];
        }
        if sizes.len() != names.len() || types.len() != names.len() || counts.len() != names.len() {
            return Err(ReadError::header(
                path,
                format!(
                    "{} FIELDS but {} SIZE, {} TYPE, {} COUNT entries",
                    names.len(),
                    sizes.len(),
                    types.len(),
                    counts.len()
                ),
            ));
        }
        let mut fields = Vec::new();
        for i in 0..names.len() {
            let ty = types[i].chars().next().unwrap_or('?');
            let ok = match ty {
                'F' => matches!(sizes[i], 4 | 8),
                'U' | 'I' => matches!(sizes[i], 1 | 2 | 4 | 8),
                _ => false,
            };
            if !ok || counts[i] == 0 || counts[i] > 1 << 16 {
                return Err(ReadError::header(
                    path,
                    format!(
                        "field {}: unsupported TYPE {} SIZE {} COUNT {}",
                        names[i], types[i], sizes[i], counts[i]
                    ),
                ));
            }
            fields.push(PcdField {
                name: names[i].clone(),
                size: sizes[i] as usize,
                ty,
                count: counts[i] as usize,
            });
        }
        let width = width.ok_or_else(|| ReadError::header(path, "no WIDTH"))?;
        let points = points.unwrap_or(width.saturating_mul(height));
        if points != width.saturating_mul(height) {
            return Err(ReadError::header(
                path,
                format!("POINTS {points} is not WIDTH {width} x HEIGHT {height}"),
            ));
        }
        Ok(PcdHeader {
            version,
            fields,
            width,
            height,
            points,
            data,
            body_start: pos,
            header_lines: line,
        })
    }

    /// Bytes per point (binary layouts).
    pub fn point_size(&self) -> usize {
        self.fields.iter().map(PcdField::bytes).sum()
    }

    /// Index of the field called `name`, ignoring case, with COUNT 1.
    fn field(&self, name: &str) -> Option<usize> {
        self.fields
            .iter()
            .position(|f| f.name.eq_ignore_ascii_case(name) && f.count == 1)
    }
}

/// Decompresses one LZF block (liblzf's format, as PCL writes it) into
/// exactly `out_len` bytes. Errors on any reference or length outside the
/// buffers, so corrupt input cannot read or write out of bounds.
pub fn lzf_decompress(input: &[u8], out_len: usize) -> Result<Vec<u8>, String> {
    // A back reference of at most 3 input bytes yields at most 264 output
    // bytes, so a declared size beyond that ratio cannot be honest: do not
    // reserve it up front.
    let mut out = Vec::with_capacity(out_len.min(input.len().saturating_mul(100)));
    let mut ip = 0usize;
    while ip < input.len() {
        let ctrl = input[ip] as usize;
        ip += 1;
        if ctrl < 32 {
            // A run of ctrl + 1 literal bytes.
            let n = ctrl + 1;
            if ip + n > input.len() {
                return Err("literal run past the end of the input".into());
            }
            if out.len() + n > out_len {
                return Err("output longer than declared".into());
            }
            out.extend_from_slice(&input[ip..ip + n]);
            ip += n;
        } else {
            // A back reference: length in the top 3 bits (7 = extended by
            // the next byte), distance in the low 5 bits and the next byte.
            let mut len = ctrl >> 5;
            if len == 7 {
                len += *input.get(ip).ok_or("reference past the end of the input")? as usize;
                ip += 1;
            }
            let low = *input.get(ip).ok_or("reference past the end of the input")? as usize;
            ip += 1;
            let back = ((ctrl & 0x1f) << 8) + low + 1;
            len += 2;
            if back > out.len() {
                return Err(format!(
                    "reference {back} bytes back at output byte {}",
                    out.len()
                ));
            }
            if out.len() + len > out_len {
                return Err("output longer than declared".into());
            }
            // Byte by byte: the source may overlap what is being written.
            let start = out.len() - back;
            for k in 0..len {
                let b = out[start + k];
                out.push(b);
            }
        }
    }
    if out.len() != out_len {
        return Err(format!(
            "decompressed {} bytes, header says {out_len}",
            out.len()
        ));
    }
    Ok(out)
}

enum Body {
    /// Row-major binary records in a map.
    Rows { map: MmapBytes, start: usize },
    /// Decompressed column-major data.
    Columns { data: Vec<u8> },
    Ascii {
        rd: BufReader<File>,
        line: u64,
        buf: String,
    },
}

/// A streaming PCD point source. See the module docs.
pub struct PcdSource {
    info: SourceInfo,
    h: PcdHeader,
    body: Body,
    xyz: [usize; 3],
    normals: Option<[usize; 3]>,
    class: Option<usize>,
    /// Byte offset of each field within a row (rows) or the factor for
    /// columns: column f starts at `points * offsets[f]`.
    offsets: Vec<usize>,
    /// Token index of each field's first value (ascii).
    token_at: Vec<usize>,
    keep: Option<Box<[bool; 256]>>,
    next: u64,
    skipped: u64,
    vals: Vec<f64>,
}

impl PcdSource {
    pub fn open(path: &Path, opts: &ReadOptions) -> Result<PcdSource, ReadError> {
        let h = PcdHeader::read(path)?;
        let mut xyz = [0; 3];
        for (k, n) in ["x", "y", "z"].iter().enumerate() {
            xyz[k] = h
                .field(n)
                .ok_or_else(|| ReadError::header(path, format!("no {n} field")))?;
        }
        let normals = match (
            h.field("normal_x"),
            h.field("normal_y"),
            h.field("normal_z"),
        ) {
            (Some(a), Some(b), Some(c)) => Some([a, b, c]),
            _ => None,
        };
        let class = h.field("classification");
        if !opts.classes.is_empty() && class.is_none() {
            return Err(ReadError::NoClassification {
                path: path.to_path_buf(),
                format: "PCD (without a classification field)".into(),
            });
        }
        let keep = (!opts.classes.is_empty()).then(|| {
            let mut k = Box::new([false; 256]);
            for &c in &opts.classes {
                k[c as usize] = true;
            }
            k
        });
        let mut offsets = Vec::new();
        let mut token_at = Vec::new();
        let (mut o, mut t) = (0, 0);
        for f in &h.fields {
            offsets.push(o);
            token_at.push(t);
            o += f.bytes();
            t += f.count;
        }
        let need = (h.points as usize).saturating_mul(h.point_size());
        let body = match h.data {
            PcdData::Ascii => {
                let mut f = File::open(path).map_err(|e| ReadError::io(path, e))?;
                f.seek(SeekFrom::Start(h.body_start as u64))
                    .map_err(|e| ReadError::io(path, e))?;
                Body::Ascii {
                    rd: BufReader::with_capacity(1 << 20, f),
                    line: h.header_lines,
                    buf: String::new(),
                }
            }
            PcdData::Binary => {
                let map = MmapBytes::map(path)?;
                let left = map.as_ref().len().saturating_sub(h.body_start);
                if left < need {
                    return Err(ReadError::Truncated {
                        path: path.to_path_buf(),
                        promised: h.points,
                        found: (left / h.point_size().max(1)) as u64,
                    });
                }
                Body::Rows {
                    map,
                    start: h.body_start,
                }
            }
            PcdData::BinaryCompressed => {
                let map = MmapBytes::map(path)?;
                let b = &map.as_ref()[h.body_start.min(map.as_ref().len())..];
                if b.len() < 8 {
                    return Err(ReadError::data(
                        path,
                        "file ends before the compressed block",
                    ));
                }
                let csize = u32::from_le_bytes([b[0], b[1], b[2], b[3]]) as usize;
                let usize_ = u32::from_le_bytes([b[4], b[5], b[6], b[7]]) as usize;
                if usize_ != need {
                    return Err(ReadError::data(
                        path,
                        format!(
                            "compressed block holds {usize_} bytes, {} points of {} bytes need {need}",
                            h.points,
                            h.point_size()
                        ),
                    ));
                }
                if b.len() - 8 < csize {
                    return Err(ReadError::data(
                        path,
                        format!(
                            "truncated: compressed block of {csize} bytes, file holds {}",
                            b.len() - 8
                        ),
                    ));
                }
                let data = lzf_decompress(&b[8..8 + csize], usize_)
                    .map_err(|e| ReadError::data(path, format!("LZF data is corrupt: {e}")))?;
                Body::Columns { data }
            }
        };
        let info = SourceInfo {
            path: path.to_path_buf(),
            format: "PCD".into(),
            version: Some(format!(
                "{} {}",
                h.version,
                match h.data {
                    PcdData::Ascii => "ascii",
                    PcdData::Binary => "binary",
                    PcdData::BinaryCompressed => "binary_compressed",
                }
            )),
            point_format: None,
            count: Some(h.points),
            bounds: None,
            quantization: None,
            uncounted: 0,
            crs: None,
        };
        Ok(PcdSource {
            info,
            h,
            body,
            xyz,
            normals,
            class,
            offsets,
            token_at,
            keep,
            next: 0,
            skipped: 0,
            vals: Vec::new(),
        })
    }

    /// Points skipped so far because their coordinates were NaN.
    pub fn skipped_invalid(&self) -> u64 {
        self.skipped
    }

    /// Value of field `f` (first element) of point `i` (binary bodies).
    fn value(&self, f: usize, i: usize) -> f64 {
        let field = &self.h.fields[f];
        match &self.body {
            Body::Rows { map, start } => {
                let at = start + i * self.h.point_size() + self.offsets[f];
                field.read(&map.as_ref()[at..])
            }
            Body::Columns { data } => {
                let at = self.h.points as usize * self.offsets[f] + i * field.bytes();
                field.read(&data[at..])
            }
            Body::Ascii { .. } => self.vals[self.token_at[f]],
        }
    }

    /// Reads the next ascii line into `self.vals`.
    fn next_ascii(&mut self) -> Result<(), ReadError> {
        let path = &self.info.path;
        let Body::Ascii { rd, line, buf } = &mut self.body else {
            return Ok(());
        };
        loop {
            buf.clear();
            if rd.read_line(buf).map_err(|e| ReadError::io(path, e))? == 0 {
                return Err(ReadError::Truncated {
                    path: path.clone(),
                    promised: self.h.points,
                    found: self.next,
                });
            }
            *line += 1;
            if !buf.trim().is_empty() {
                break;
            }
        }
        self.vals.clear();
        for t in buf.split_ascii_whitespace() {
            let v = t
                .parse::<f64>()
                .map_err(|_| ReadError::line(path, *line, format!("{t:?} is not a number")))?;
            self.vals.push(v);
        }
        let want: usize = self.h.fields.iter().map(|f| f.count).sum();
        if self.vals.len() < want {
            return Err(ReadError::line(
                path,
                *line,
                format!("{} values, the fields need {want}", self.vals.len()),
            ));
        }
        Ok(())
    }
}

impl PointSource for PcdSource {
    fn info(&self) -> &SourceInfo {
        &self.info
    }

    fn read_chunk(&mut self, chunk: &mut PointChunk, max: usize) -> Result<bool, ReadError> {
        chunk.clear();
        let max = max.max(1);
        while chunk.len() < max && self.next < self.h.points {
            if matches!(self.body, Body::Ascii { .. }) {
                self.next_ascii()?;
            }
            let i = self.next as usize;
            self.next += 1;
            let p = self.xyz.map(|f| self.value(f, i));
            if p.iter().any(|c| c.is_nan()) {
                self.skipped += 1;
                continue;
            }
            if !p.iter().all(|c| c.is_finite()) {
                return Err(ReadError::NonFinite {
                    path: self.info.path.clone(),
                    line_or_index: match &self.body {
                        Body::Ascii { line, .. } => format!("point {i} (line {line}): {p:?}"),
                        _ => format!("point {i}: {p:?}"),
                    },
                });
            }
            let class = self.class.map(|f| self.value(f, i) as u8);
            if let (Some(k), Some(c)) = (&self.keep, class) {
                if !k[c as usize] {
                    continue;
                }
            }
            chunk.xyz.push(p);
            if let Some(n) = self.normals {
                chunk.normals.push(n.map(|f| self.value(f, i) as f32));
            }
            if let Some(c) = class {
                chunk.classification.push(c);
            }
        }
        Ok(!chunk.is_empty())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lzf_literals_and_overlapping_references() {
        // "abc" literal, then a reference 3 back of length 7 ("abcabca"),
        // then literal "Z".
        let input = [2, b'a', b'b', b'c', (5 << 5), 2, 0, b'Z'];
        let out = lzf_decompress(&input, 11).unwrap();
        assert_eq!(out, b"abcabcabcaZ");
        // Extended length: ctrl len 7 + extra byte 10 → 7 + 10 + 2 = 19.
        let input = [0, b'x', (7 << 5), 10, 0];
        assert_eq!(lzf_decompress(&input, 20).unwrap(), vec![b'x'; 20]);
    }

    #[test]
    fn lzf_rejects_corrupt_input() {
        assert!(
            lzf_decompress(&[(1 << 5), 5], 10).is_err(),
            "reference before start"
        );
        assert!(
            lzf_decompress(&[5, b'a'], 6).is_err(),
            "literal past input end"
        );
        assert!(lzf_decompress(&[0, b'a'], 5).is_err(), "short output");
        assert!(lzf_decompress(&[2, 1, 2, 3], 2).is_err(), "long output");
        assert!(
            lzf_decompress(&[0, b'a', (7 << 5)], 40).is_err(),
            "cut reference"
        );
    }

    #[test]
    fn header_counts_must_agree() {
        let p = Path::new("h.pcd");
        let e = PcdHeader::parse(
            p,
            b"FIELDS x y z\nSIZE 4 4\nTYPE F F F\nWIDTH 1\nPOINTS 1\nDATA ascii\n",
        )
        .unwrap_err();
        assert!(e.to_string().contains("3 FIELDS but 2 SIZE"), "{e}");
        let e = PcdHeader::parse(
            p,
            b"FIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nWIDTH 2\nHEIGHT 2\nPOINTS 3\nDATA binary\n",
        )
        .unwrap_err();
        assert!(
            e.to_string().contains("POINTS 3 is not WIDTH 2 x HEIGHT 2"),
            "{e}"
        );
        let e = PcdHeader::parse(p, b"garbage\n").unwrap_err();
        assert!(e.to_string().contains("unknown header keyword"), "{e}");
    }
}
