//! LAS and LAZ point input (LAS 1.0–1.4, point formats 0–10; COPC files
//! are read as the plain LAZ 1.4 files they also are).
//!
//! The header and VLRs are parsed by the `las` crate; EVLRs are read here as
//! well, since `las` 0.11 keeps only the first. Points are decoded straight
//! from the record bytes (x, y, z and classification only, with the same
//! arithmetic as `las::Transform::direct`) instead of through `las::Point`,
//! which is several times slower. Uncompressed records come from a memory
//! map whose consumed pages are handed back as reading advances, so resident
//! memory is bounded by the chunk size. LAZ goes through the `laz`
//! decompressor that `las` itself uses, named directly because
//! `las::Reader` is not `Send`; it decodes only the layers needed (LAS 1.4
//! formats 6–10 skip GPS time, colour, intensity...), chunks in parallel
//! when the file has a chunk table.
//!
//! Before any point is read the file length is checked against the header:
//! an uncompressed file that holds fewer records than its header promises is
//! refused with [`ReadError::Truncated`]. LAZ cannot be checked that way
//! (the compressed size is not known ahead), so a decoding failure is
//! reported with the index of the point (or range) being decoded.

use std::fs::File;
use std::io::{BufReader, Read, Seek, SeekFrom};
use std::path::Path;
use std::sync::Arc;

use ::las::Header;
use laz::{DecompressionSelection, LasZipDecompressor, LazDecompressor, ParLasZipDecompressor};
use memmap2::Mmap;

use crate::geom::Bounds3;
use crate::io::{Crs, PointChunk, PointSource, Quantization, ReadError, ReadOptions, SourceInfo};

/// Smallest legal LAS header (1.0–1.2).
const MIN_HEADER: u64 = 227;
/// EVLR header size (LAS 1.4 §2.7).
const EVLR_HEADER: u64 = 60;

/// A shared memory map usable where an owned `AsRef<[u8]>` is needed
/// (e.g. `Cursor<MmapBytes>`, which satisfies `las::Reader`'s
/// `Read + Seek + Send + Sync + 'static`).
#[derive(Clone)]
pub struct MmapBytes(pub Arc<Mmap>);

impl MmapBytes {
    /// Maps `path` read-only.
    pub fn map(path: &Path) -> Result<MmapBytes, ReadError> {
        let file = File::open(path).map_err(|e| ReadError::io(path, e))?;
        // SAFETY: the map is read-only. A file truncated by another process
        // while mapped would fault on access; that is the documented hazard
        // of every mmap reader and we accept it for input files.
        let map = unsafe { Mmap::map(&file) }.map_err(|e| ReadError::io(path, e))?;
        Ok(MmapBytes(Arc::new(map)))
    }
}

impl AsRef<[u8]> for MmapBytes {
    fn as_ref(&self) -> &[u8] {
        &self.0
    }
}

/// The parts of the raw header needed before the `las` crate is trusted with
/// the file.
struct RawFacts {
    compressed: bool,
    promised: u64,
    offset_to_points: u64,
    record_len: u64,
    evlr: Option<(u64, u32)>,
    /// Start of the internal waveform data packet record (LAS 1.3+), 0 if
    /// none: it may follow the point records.
    waveform: u64,
    /// As stored: `las` upgrades the version it reports to the minimum that
    /// supports the file's features, which is not what the file says.
    version: (u8, u8),
}

fn raw_facts(path: &Path, file: &mut File, len: u64) -> Result<RawFacts, ReadError> {
    if len < MIN_HEADER {
        return Err(ReadError::header(
            path,
            format!("file is {len} bytes, too short for a LAS header ({MIN_HEADER} bytes)"),
        ));
    }
    let raw = ::las::raw::Header::read_from(BufReader::new(&mut *file)).map_err(|e| match e {
        ::las::Error::Io(io) if io.kind() == std::io::ErrorKind::UnexpectedEof => {
            ReadError::header(path, "file ends inside the LAS header")
        }
        ::las::Error::InvalidFileSignature(sig) => ReadError::header(
            path,
            format!(
                "not a LAS file: signature is {:?}, not \"LASF\"",
                String::from_utf8_lossy(&sig)
            ),
        ),
        source => ReadError::Las {
            path: path.to_path_buf(),
            source,
        },
    })?;
    let promised = if raw.number_of_point_records > 0 {
        u64::from(raw.number_of_point_records)
    } else {
        raw.large_file
            .map(|l| l.number_of_point_records)
            .unwrap_or(0)
    };
    Ok(RawFacts {
        compressed: raw.point_data_record_format & 0xC0 != 0,
        promised,
        offset_to_points: u64::from(raw.offset_to_point_data),
        record_len: u64::from(raw.point_data_record_length),
        evlr: raw.evlr.map(|e| (e.start_of_first_evlr, e.number_of_evlrs)),
        waveform: raw.start_of_waveform_data_packet_record.unwrap_or(0),
        version: (raw.version.major, raw.version.minor),
    })
}

/// Reads every EVLR (user id, record id, payload). Unreadable EVLRs are
/// skipped: they never hold points, and a broken one must not stop reading.
fn read_evlrs(file: &mut File, len: u64, start: u64, count: u32) -> Vec<(String, u16, Vec<u8>)> {
    let mut out = Vec::new();
    let mut pos = start;
    for _ in 0..count {
        if pos + EVLR_HEADER > len || file.seek(SeekFrom::Start(pos)).is_err() {
            break;
        }
        let mut h = [0u8; EVLR_HEADER as usize];
        if file.read_exact(&mut h).is_err() {
            break;
        }
        let user = String::from_utf8_lossy(&h[2..18])
            .trim_end_matches('\0')
            .to_string();
        let record_id = u16::from_le_bytes([h[18], h[19]]);
        let n = u64::from_le_bytes([h[20], h[21], h[22], h[23], h[24], h[25], h[26], h[27]]);
        if n > len - pos - EVLR_HEADER {
            break;
        }
        let mut data = vec![0u8; n as usize];
        if file.read_exact(&mut data).is_err() {
            break;
        }
        out.push((user, record_id, data));
        pos += EVLR_HEADER + n;
    }
    out
}

/// The CRS from WKT (2112) and GeoKeyDirectory (34735) records, VLRs first.
/// An empty WKT record counts as absent.
fn crs_from_records<'a>(records: impl Iterator<Item = (&'a str, u16, &'a [u8])>) -> Option<Crs> {
    let mut crs = Crs::default();
    for (user, id, data) in records {
        if !user.eq_ignore_ascii_case("LASF_Projection") {
            continue;
        }
        match id {
            2112 if crs.wkt.is_none() => {
                let w = String::from_utf8_lossy(data)
                    .trim_matches(|c: char| c == '\0' || c.is_whitespace())
                    .to_string();
                if !w.is_empty() {
                    crs.wkt = Some(w);
                }
            }
            34735 if crs.geotiff_keys.is_none() && data.len() >= 8 => {
                crs.geotiff_keys = Some(
                    data.chunks_exact(2)
                        .map(|w| u16::from_le_bytes([w[0], w[1]]))
                        .collect(),
                );
            }
            _ => {}
        }
    }
    (!crs.is_empty()).then_some(crs)
}

/// A LAZ decompressor positioned at the first point, decoding only the
/// layers needed (x, y, z, classification; LAS 1.4 layered formats skip the
/// rest). Chunked files with a chunk table decode chunks in parallel; files
/// without one (or with a damaged one) fall back to the sequential decoder.
fn laz_decompressor(
    path: &Path,
    header: &Header,
    offset_to_points: u64,
) -> Result<(Box<dyn LazDecompressor + Send>, bool), ReadError> {
    let vlr = header.laz_vlr().map_err(|source| ReadError::Las {
        path: path.to_path_buf(),
        source,
    })?;
    if vlr.items_size() as usize != header.point_format().len() as usize {
        return Err(ReadError::header(
            path,
            format!(
                "LAZ items are {} bytes per point, the header's records {}",
                vlr.items_size(),
                header.point_format().len()
            ),
        ));
    }
    let selection = DecompressionSelection::xy_returns_channel()
        .decompress_z()
        .decompress_classification();
    let open = || -> Result<BufReader<File>, ReadError> {
        let mut f = File::open(path).map_err(|e| ReadError::io(path, e))?;
        f.seek(SeekFrom::Start(offset_to_points))
            .map_err(|e| ReadError::io(path, e))?;
        Ok(BufReader::with_capacity(1 << 20, f))
    };
    let laz_err =
        |e: laz::LasZipError| ReadError::header(path, format!("cannot start LAZ decoding: {e}"));
    // Reading the chunk table runs the arithmetic decoder too: guarded.
    let (src, v) = (open()?, vlr.clone());
    if let Ok(d) = guarded(|| ParLasZipDecompressor::selective(src, v, selection)) {
        return Ok((Box::new(d), false));
    }
    let (src, v) = (open()?, vlr.clone());
    if let Ok(d) = guarded(|| LasZipDecompressor::selective(src, v, selection)) {
        return Ok((Box::new(d), false));
    }
    // No readable chunk table (typically a truncated file: the table is
    // at the end). Fixed-size chunks decode without it; hiding `Seek` makes
    // `laz` skip the table offset and start at the first chunk, so the
    // failure, if any, comes with the index of the point that could not be
    // decoded.
    let src = NoSeek(open()?);
    let d = guarded(|| LasZipDecompressor::selective(src, vlr, selection)).map_err(laz_err)?;
    Ok((Box::new(d), true))
}

/// Runs a LAZ decoder call, turning a panic inside `laz` into an error:
/// `laz` 0.13 asserts on some corrupt input (e.g. an out-of-range symbol)
/// instead of returning an error, and bad input must not abort the program.
fn guarded<T>(f: impl FnOnce() -> laz::Result<T>) -> laz::Result<T> {
    std::panic::catch_unwind(std::panic::AssertUnwindSafe(f)).unwrap_or_else(|payload| {
        let msg = payload
            .downcast_ref::<&str>()
            .map(|s| s.to_string())
            .or_else(|| payload.downcast_ref::<String>().cloned())
            .unwrap_or_else(|| "unknown".into());
        Err(laz::LasZipError::IoError(std::io::Error::new(
            std::io::ErrorKind::InvalidData,
            format!("decoder rejected the data ({msg})"),
        )))
    })
}

/// Keeps the default panic hook from printing the panics that
/// [`LasSource`] catches inside the `laz` decoder (they become
/// [`ReadError::LazDecode`]); every other panic is printed as before.
/// The library never installs this itself: a binary calls it once at start.
pub fn quiet_decoder_panics() {
    let previous = std::panic::take_hook();
    std::panic::set_hook(Box::new(move |info| {
        let in_laz = info.location().is_some_and(|l| {
            let f = l.file().replace('\\', "/");
            f.contains("/laz-") && f.contains("/src/")
        });
        if !in_laz {
            previous(info);
        }
    }));
}

/// A reader that refuses to seek (see [`laz_decompressor`]).
struct NoSeek<R>(R);

impl<R: Read> Read for NoSeek<R> {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        self.0.read(buf)
    }
}

impl<R> Seek for NoSeek<R> {
    fn seek(&mut self, _: SeekFrom) -> std::io::Result<u64> {
        Err(std::io::Error::new(
            std::io::ErrorKind::Unsupported,
            "no seeking: chunk table unreadable",
        ))
    }
}

enum Backend {
    /// Uncompressed: records decoded from the map. `released` is how far
    /// (in bytes) pages have been handed back to the kernel.
    Mapped { map: MmapBytes, released: usize },
    /// LAZ: the decompressor and the reused record buffer.
    Laz {
        dec: Box<dyn LazDecompressor + Send>,
        buf: Vec<u8>,
        /// Decode point by point, to name the exact point that fails (only
        /// for files already known to be damaged: no chunk table).
        one_by_one: bool,
    },
}

/// A streaming LAS/LAZ point source. See the module docs.
pub struct LasSource {
    info: SourceInfo,
    backend: Backend,
    /// Index of the next point to decode.
    next: u64,
    promised: u64,
    offset_to_points: usize,
    dec: Decoder,
}

/// How to turn one point record into a point.
struct Decoder {
    record_len: usize,
    class_offset: usize,
    class_mask: u8,
    scale: [f64; 3],
    offset: [f64; 3],
    /// `keep[c]`: keep points of class c. `None` keeps all.
    keep: Option<Box<[bool; 256]>>,
}

impl Decoder {
    /// Decodes whole records into `chunk`, applying the class filter.
    fn decode(&self, bytes: &[u8], chunk: &mut PointChunk) {
        let (s, o) = (self.scale, self.offset);
        let at = |rec: &[u8], i: usize| {
            f64::from(i32::from_le_bytes([
                rec[i],
                rec[i + 1],
                rec[i + 2],
                rec[i + 3],
            ]))
        };
        for rec in bytes.chunks_exact(self.record_len) {
            let class = rec[self.class_offset] & self.class_mask;
            if let Some(k) = &self.keep {
                if !k[class as usize] {
                    continue;
                }
            }
            // Same expression as `las::Transform::direct`, so values match
            // the crate's own decoding bit for bit.
            chunk.xyz.push([
                s[0] * at(rec, 0) + o[0],
                s[1] * at(rec, 4) + o[1],
                s[2] * at(rec, 8) + o[2],
            ]);
            chunk.classification.push(class);
        }
    }
}

impl LasSource {
    /// Opens `path` (LAS or LAZ, whatever its extension says; the header
    /// decides) and checks it. See the module docs.
    pub fn open(path: &Path, opts: &ReadOptions) -> Result<LasSource, ReadError> {
        let len = crate::io::check_file(path)?;
        let mut file = File::open(path).map_err(|e| ReadError::io(path, e))?;
        let facts = raw_facts(path, &mut file, len)?;
        let mut found = facts.promised;
        if !facts.compressed {
            // The point records end where the first record after them
            // starts: EVLRs (1.4) or an internal waveform packet (1.3+).
            let mut end = len;
            let after = facts
                .evlr
                .map(|(start, _)| start)
                .into_iter()
                .chain([facts.waveform]);
            for start in after {
                if start >= facts.offset_to_points && start < end {
                    end = start;
                }
            }
            found = end.saturating_sub(facts.offset_to_points) / facts.record_len.max(1);
            if found < facts.promised {
                return Err(ReadError::Truncated {
                    path: path.to_path_buf(),
                    promised: facts.promised,
                    found,
                });
            }
        }
        file.seek(SeekFrom::Start(0))
            .map_err(|e| ReadError::io(path, e))?;
        let las_err = |source| ReadError::Las {
            path: path.to_path_buf(),
            source,
        };
        let header = Header::new(BufReader::new(&mut file)).map_err(|e| match e {
            ::las::Error::Io(io) if io.kind() == std::io::ErrorKind::UnexpectedEof => {
                ReadError::header(path, "file ends inside the header or its VLRs/EVLRs")
            }
            e => las_err(e),
        })?;
        let format = *header.point_format();
        let record_len = format.len() as usize;
        let t = header.transforms();
        let scale = [t.x.scale, t.y.scale, t.z.scale];
        let offset = [t.x.offset, t.y.offset, t.z.offset];
        if scale.iter().chain(&offset).any(|v| !v.is_finite()) || scale.contains(&0.0) {
            return Err(ReadError::header(
                path,
                format!("unusable scale {scale:?} / offset {offset:?}"),
            ));
        }

        let mut evlrs = Vec::new();
        if let Some((start, count)) = facts.evlr {
            if count > 0 {
                let mut f = File::open(path).map_err(|e| ReadError::io(path, e))?;
                evlrs = read_evlrs(&mut f, len, start, count);
            }
        }
        let records = header
            .vlrs()
            .iter()
            .map(|v| (v.user_id.as_str(), v.record_id, v.data.as_slice()))
            .chain(
                evlrs
                    .iter()
                    .map(|(u, id, d)| (u.as_str(), *id, d.as_slice())),
            )
            .chain(
                header
                    .evlrs()
                    .iter()
                    .map(|v| (v.user_id.as_str(), v.record_id, v.data.as_slice())),
            );
        let crs = crs_from_records(records);
        let b = header.bounds();
        let v = facts.version;
        let info = SourceInfo {
            path: path.to_path_buf(),
            format: if facts.compressed { "LAZ" } else { "LAS" }.into(),
            version: Some(format!("{}.{}", v.0, v.1)),
            point_format: format.to_u8().ok(),
            count: Some(header.number_of_points()),
            bounds: Some(Bounds3 {
                min: [b.min.x, b.min.y, b.min.z],
                max: [b.max.x, b.max.y, b.max.z],
            }),
            quantization: Some(Quantization { scale, offset }),
            crs,
            uncounted: found.saturating_sub(facts.promised),
        };
        let promised = header.number_of_points();
        let (class_offset, class_mask) = if format.is_extended {
            (16, 0xFF)
        } else {
            (15, 0x1F)
        };
        let backend = if facts.compressed {
            let (dec, one_by_one) = laz_decompressor(path, &header, facts.offset_to_points)?;
            Backend::Laz {
                dec,
                buf: Vec::new(),
                one_by_one,
            }
        } else {
            let map = MmapBytes::map(path)?;
            let _ = map.0.advise(memmap2::Advice::Sequential);
            Backend::Mapped { map, released: 0 }
        };
        let keep = (!opts.classes.is_empty()).then(|| {
            let mut k = Box::new([false; 256]);
            for &c in &opts.classes {
                k[c as usize] = true;
            }
            k
        });
        Ok(LasSource {
            info,
            backend,
            next: 0,
            promised,
            offset_to_points: facts.offset_to_points as usize,
            dec: Decoder {
                record_len,
                class_offset,
                class_mask,
                scale,
                offset,
                keep,
            },
        })
    }

    /// Decodes up to `n` records into `chunk`.
    fn read_batch(&mut self, chunk: &mut PointChunk, n: u64) -> Result<(), ReadError> {
        let first = self.next;
        match &mut self.backend {
            Backend::Mapped { map, released } => {
                let rl = self.dec.record_len;
                let start = self.offset_to_points + first as usize * rl;
                let end = start + n as usize * rl;
                // Checked at open: the records lie inside the map.
                self.dec.decode(&map.as_ref()[start..end], chunk);
                // Hand consumed pages back so resident memory stays bounded
                // by the chunk size, not the file size.
                let page = 4096;
                let upto = end / page * page;
                if upto > *released {
                    // SAFETY: the map is read-only and file-backed; no slice
                    // into [released, upto) outlives this call, and later
                    // reads would simply fault the pages back in.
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
            Backend::Laz {
                dec,
                buf,
                one_by_one,
            } => {
                let rl = self.dec.record_len;
                buf.resize(n as usize * rl, 0);
                let err = |first, end, source| ReadError::LazDecode {
                    path: self.info.path.clone(),
                    first,
                    end,
                    promised: self.promised,
                    source,
                };
                let result = if *one_by_one {
                    buf.chunks_exact_mut(rl)
                        .enumerate()
                        .try_for_each(|(i, rec)| {
                            let at = first + i as u64;
                            guarded(|| dec.decompress_one(rec)).map_err(|e| err(at, at + 1, e))
                        })
                } else {
                    guarded(|| dec.decompress_many(buf)).map_err(|e| err(first, first + n, e))
                };
                if let Err(e) = result {
                    // The decoder state is unusable after a failure: end here.
                    self.next = self.promised;
                    return Err(e);
                }
                self.dec.decode(buf, chunk);
            }
        }
        self.next += n;
        Ok(())
    }
}

impl PointSource for LasSource {
    fn info(&self) -> &SourceInfo {
        &self.info
    }

    fn read_chunk(&mut self, chunk: &mut PointChunk, max: usize) -> Result<bool, ReadError> {
        chunk.clear();
        let max = max.max(1) as u64;
        // With a class filter a batch may keep nothing; read on until some
        // point is kept or the file ends, so an empty chunk means the end.
        while chunk.is_empty() && self.next < self.promised {
            let n = (max - chunk.len() as u64).min(self.promised - self.next);
            self.read_batch(chunk, n)?;
        }
        Ok(!chunk.is_empty())
    }
}
