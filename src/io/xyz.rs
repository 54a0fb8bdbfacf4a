//! Text point input: `.xyz`, `.txt`, `.pts`.
//!
//! One point per line, values separated by whitespace and/or commas. Three
//! columns are `x y z`; with six or more, columns 4–6 are taken as a normal
//! when the first data row's are a unit vector (within 10 %), so
//! `x y z nx ny nz` files give normals while `x y z intensity r g b` (PTS)
//! files do not. Lines starting with `#` or `//` and blank lines are skipped;
//! so is a first line that holds no number at all (a column-name header) and
//! a lone integer on the first data line (the PTS point count). A first
//! data line written with decimal commas is refused by name (read with ','
//! as a separator it would give twice the numbers, all wrong). The file is
//! streamed; nothing is known about it before it is read.

use std::fs::File;
use std::io::{BufRead, BufReader};
use std::path::Path;

use crate::io::{PointChunk, PointSource, ReadError, SourceInfo};

/// A streaming text point source. See the module docs.
pub struct XyzSource {
    info: SourceInfo,
    rd: BufReader<File>,
    line: u64,
    buf: String,
    /// Number of columns of the first data row (every row must have as many
    /// as it needs: 3, or 6 with normals).
    normals: Option<bool>,
    seen_data: bool,
    vals: Vec<f64>,
}

impl XyzSource {
    pub fn open(path: &Path) -> Result<XyzSource, ReadError> {
        crate::io::check_file(path)?;
        let f = File::open(path).map_err(|e| ReadError::io(path, e))?;
        Ok(XyzSource {
            info: SourceInfo {
                path: path.to_path_buf(),
                format: "XYZ".into(),
                version: None,
                point_format: None,
                count: None,
                bounds: None,
                quantization: None,
                uncounted: 0,
                crs: None,
            },
            rd: BufReader::with_capacity(1 << 20, f),
            line: 0,
            buf: String::new(),
            normals: None,
            seen_data: false,
            vals: Vec::with_capacity(8),
        })
    }

    /// Parses the current line into `self.vals`. `Ok(false)` for a line to
    /// skip.
    fn parse_line(&mut self) -> Result<bool, ReadError> {
        let path = &self.info.path;
        let t = self.buf.trim();
        if t.is_empty() || t.starts_with('#') || t.starts_with("//") {
            return Ok(false);
        }
        self.vals.clear();
        let mut bad = None;
        for tok in t
            .split(|c: char| c.is_ascii_whitespace() || c == ',' || c == ';')
            .filter(|s| !s.is_empty())
        {
            match tok.parse::<f64>() {
                Ok(v) => self.vals.push(v),
                Err(_) => {
                    bad.get_or_insert(tok.to_string());
                }
            }
        }
        if !self.seen_data {
            // A column-name header, or the PTS point count.
            if self.vals.is_empty()
                || (self.vals.len() == 1 && bad.is_none() && self.vals[0].fract() == 0.0)
            {
                self.seen_data = true;
                return Ok(false);
            }
        }
        if !self.seen_data && decimal_commas(t) {
            return Err(ReadError::line(
                path,
                self.line,
                format!(
                    "{t:?} has decimal commas; this reader takes ',' as a separator \
                     (the line would read as {} numbers): write '.' decimals",
                    self.vals.len()
                ),
            ));
        }
        self.seen_data = true;
        if let Some(tok) = bad {
            return Err(ReadError::line(
                path,
                self.line,
                format!("{tok:?} is not a number"),
            ));
        }
        if self.vals.len() < 3 {
            return Err(ReadError::line(
                path,
                self.line,
                format!("{} values, expected at least x y z", self.vals.len()),
            ));
        }
        if self.normals.is_none() {
            let unit = self.vals.len() >= 6 && {
                let n = (self.vals[3].powi(2) + self.vals[4].powi(2) + self.vals[5].powi(2)).sqrt();
                (0.9..=1.1).contains(&n)
            };
            self.normals = Some(unit);
        }
        if self.normals == Some(true) && self.vals.len() < 6 {
            return Err(ReadError::line(
                path,
                self.line,
                format!(
                    "{} values, expected 6 (x y z nx ny nz) like the first row",
                    self.vals.len()
                ),
            ));
        }
        if !self.vals[..3].iter().all(|v| v.is_finite()) {
            return Err(ReadError::NonFinite {
                path: path.clone(),
                line_or_index: format!("line {}: {:?}", self.line, &self.vals[..3]),
            });
        }
        Ok(true)
    }
}

/// A data line written with decimal commas (`499999,949 5400000,551
/// 0,823`): at least three fields apart by whitespace or ';', each digits, one
/// comma, digits, and no '.' anywhere. Read with ',' as a separator it
/// would give six integers and a survey far from where it is.
fn decimal_commas(t: &str) -> bool {
    let fields: Vec<&str> = t
        .split(|c: char| c.is_ascii_whitespace() || c == ';')
        .filter(|s| !s.is_empty())
        .collect();
    let int = |s: &str| !s.is_empty() && s.bytes().all(|b| b.is_ascii_digit());
    !t.contains('.')
        && fields.len() >= 3
        && fields.iter().all(|f| {
            let f = f.strip_prefix('-').unwrap_or(f);
            f.split_once(',').is_some_and(|(a, b)| int(a) && int(b))
        })
}

impl PointSource for XyzSource {
    fn info(&self) -> &SourceInfo {
        &self.info
    }

    fn read_chunk(&mut self, chunk: &mut PointChunk, max: usize) -> Result<bool, ReadError> {
        chunk.clear();
        let max = max.max(1);
        while chunk.len() < max {
            self.buf.clear();
            let n = self
                .rd
                .read_line(&mut self.buf)
                .map_err(|e| ReadError::io(&self.info.path, e))?;
            if n == 0 {
                break;
            }
            self.line += 1;
            if !self.parse_line()? {
                continue;
            }
            let v = &self.vals;
            chunk.xyz.push([v[0], v[1], v[2]]);
            if self.normals == Some(true) {
                chunk.normals.push([v[3] as f32, v[4] as f32, v[5] as f32]);
            }
        }
        Ok(!chunk.is_empty())
    }
}
