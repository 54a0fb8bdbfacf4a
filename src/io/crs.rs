//! Coordinate reference systems as found in files: one-line summaries of a
//! [`Crs`] for people (`info`), from GeoTIFF GeoKeys (EPSG codes) or from the
//! name and authority of a WKT string.
//!
//! This module does not reproject and does not resolve EPSG codes to names:
//! it only reports what the file says.

use crate::io::Crs;

/// GeoTIFF key ids (GeoTIFF 1.0 names, as LAS 1.0–1.3 files use them).
const GT_MODEL_TYPE: u16 = 1024;
const GT_CITATION: u16 = 1026;
const GEOGRAPHIC_TYPE: u16 = 2048;
const PROJECTED_CS_TYPE: u16 = 3072;
const VERTICAL_CS_TYPE: u16 = 4096;
/// "User-defined" in GeoTIFF.
const USER_DEFINED: u16 = 32767;

/// One decoded GeoKey whose value is stored inline (TIFF tag location 0).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct GeoKey {
    pub id: u16,
    pub value: u16,
}

/// The inline (short-valued) keys of a GeoKeyDirectory given as raw u16
/// words: a 4-word header (version, revision, minor, key count) then 4 words
/// per key (id, location, count, value). Keys stored in the double or ASCII
/// records are skipped. A short or malformed directory yields the keys that
/// fit.
pub fn geokeys(words: &[u16]) -> Vec<GeoKey> {
    if words.len() < 4 {
        return Vec::new();
    }
    let n = words[3] as usize;
    words[4..]
        .chunks_exact(4)
        .take(n)
        .filter(|k| k[1] == 0)
        .map(|k| GeoKey {
            id: k[0],
            value: k[3],
        })
        .collect()
}

fn epsg(v: u16) -> Option<u16> {
    (1024..USER_DEFINED).contains(&v).then_some(v)
}

/// The name and authority code of the outermost WKT object, e.g.
/// `PROJCS["NAD83 / UTM zone 10N", ..., AUTHORITY["EPSG","26910"]]` gives
/// `("PROJCS", "NAD83 / UTM zone 10N", Some("EPSG:26910"))`. Works for WKT1
/// (`AUTHORITY`) and WKT2 (`ID`). `None` for an empty or unparsable string.
pub fn wkt_head(wkt: &str) -> Option<(String, String, Option<String>)> {
    let wkt = wkt.trim_matches(|c: char| c.is_whitespace() || c == '\0');
    let open = wkt.find(['[', '('])?;
    let keyword = wkt[..open].trim().to_string();
    if keyword.is_empty()
        || !keyword
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '_')
    {
        return None;
    }
    let rest = &wkt[open + 1..];
    let name = rest
        .trim_start()
        .strip_prefix('"')
        .and_then(|r| r.find('"').map(|e| r[..e].to_string()))
        .unwrap_or_default();
    // Walk the top level of the outer object to find its own authority
    // (nested objects have authorities too: the datum's, the unit's).
    let mut depth = 0i32;
    let mut in_str = false;
    let mut authority = None;
    let bytes = rest.as_bytes();
    let mut i = 0;
    while i < bytes.len() {
        let c = bytes[i];
        if in_str {
            if c == b'"' {
                in_str = false;
            }
        } else {
            match c {
                b'"' => in_str = true,
                b'[' | b'(' => {
                    if depth == 0 {
                        let start = rest[..i].rfind([',', '[', '(']).map(|p| p + 1).unwrap_or(0);
                        let kw = rest[start..i].trim();
                        if kw.eq_ignore_ascii_case("AUTHORITY") || kw.eq_ignore_ascii_case("ID") {
                            authority = parse_authority(&rest[i + 1..]);
                        }
                    }
                    depth += 1;
                }
                b']' | b')' => {
                    depth -= 1;
                    if depth < 0 {
                        break;
                    }
                }
                _ => {}
            }
        }
        i += 1;
    }
    Some((keyword, name, authority))
}

/// `"EPSG","26910"]` or `"EPSG",26910]` → `EPSG:26910`.
fn parse_authority(s: &str) -> Option<String> {
    let end = s.find([']', ')'])?;
    let mut parts = s[..end].split(',').map(|p| p.trim().trim_matches('"'));
    let auth = parts.next()?;
    let code = parts.next()?;
    (!auth.is_empty() && !code.is_empty()).then(|| format!("{auth}:{code}"))
}

impl Crs {
    /// True when the file carries no usable CRS (no WKT or only an empty
    /// one, and no GeoKeys).
    pub fn is_empty(&self) -> bool {
        self.wkt.as_deref().is_none_or(|w| {
            w.trim_matches(|c: char| c.is_whitespace() || c == '\0')
                .is_empty()
        }) && self.geotiff_keys.as_deref().is_none_or(|k| k.len() < 4)
    }

    /// A one-line summary for people: the EPSG code from the GeoKeys
    /// (projected before geographic, plus a vertical code if any), or the WKT
    /// object's name and authority. `None` when there is nothing usable.
    pub fn summary(&self) -> Option<String> {
        if let Some(wkt) = &self.wkt {
            if let Some((kw, name, auth)) = wkt_head(wkt) {
                let mut s = match auth {
                    Some(a) => format!("{a} ({name})"),
                    None if !name.is_empty() => name.to_string(),
                    None => kw.clone(),
                };
                s.push_str(&format!(" [WKT {kw}]"));
                return Some(s);
            }
        }
        let keys = geokeys(self.geotiff_keys.as_deref()?);
        let get = |id: u16| keys.iter().find(|k| k.id == id).map(|k| k.value);
        let horizontal = get(PROJECTED_CS_TYPE)
            .and_then(epsg)
            .map(|c| format!("EPSG:{c}"))
            .or_else(|| {
                get(GEOGRAPHIC_TYPE)
                    .and_then(epsg)
                    .map(|c| format!("EPSG:{c}"))
            })
            .or_else(|| match get(GT_MODEL_TYPE) {
                Some(1) => Some("user-defined projected CRS".into()),
                Some(2) => Some("user-defined geographic CRS".into()),
                Some(3) => Some("user-defined geocentric CRS".into()),
                _ => None,
            })
            .or_else(|| {
                keys.iter()
                    .any(|k| k.id == GT_CITATION)
                    .then(|| "CRS with citation only".to_string())
            })?;
        let vertical = get(VERTICAL_CS_TYPE)
            .and_then(epsg)
            .map(|c| format!(" + EPSG:{c}"))
            .unwrap_or_default();
        Some(format!("{horizontal}{vertical} [GeoTIFF keys]"))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wkt1_outer_authority_not_the_datums() {
        let w = r#"PROJCS["NAD83 / UTM zone 10N",GEOGCS["NAD83",DATUM["North_American_Datum_1983",SPHEROID["GRS 1980",6378137,298.257222101,AUTHORITY["EPSG","7019"]],AUTHORITY["EPSG","6269"]],AUTHORITY["EPSG","4269"]],UNIT["metre",1,AUTHORITY["EPSG","9001"]],AUTHORITY["EPSG","26910"]]"#;
        let (kw, name, auth) = wkt_head(w).unwrap();
        assert_eq!(kw, "PROJCS");
        assert_eq!(name, "NAD83 / UTM zone 10N");
        assert_eq!(auth.as_deref(), Some("EPSG:26910"));
    }

    #[test]
    fn wkt2_id_and_missing_authority() {
        let w = r#"PROJCRS["ETRS89 / UTM zone 32N",BASEGEOGCRS["ETRS89",ID["EPSG",4258]],ID["EPSG",25832]]"#;
        assert_eq!(wkt_head(w).unwrap().2.as_deref(), Some("EPSG:25832"));
        let w = r#"GEOGCS["WGS 84",DATUM["WGS_1984",SPHEROID["WGS 84",6378137,298.257223563]]]"#;
        let c = Crs {
            wkt: Some(w.into()),
            geotiff_keys: None,
        };
        assert_eq!(c.summary().unwrap(), "WGS 84 [WKT GEOGCS]");
    }

    #[test]
    fn empty_wkt_is_no_crs() {
        for w in ["", "\0\0", "  "] {
            let c = Crs {
                wkt: Some(w.into()),
                geotiff_keys: None,
            };
            assert!(c.is_empty());
            assert_eq!(c.summary(), None);
        }
    }

    #[test]
    fn geokeys_projected_before_geographic() {
        // header, then GTModelType=1, GeographicType=4269, ProjectedCSType=26910,
        // VerticalCSType=5703, and a key stored in the double record (skipped).
        let words = [
            1, 1, 0, 5, 1024, 0, 1, 1, 2048, 0, 1, 4269, 3072, 0, 1, 26910, 4096, 0, 1, 5703, 2057,
            34736, 1, 0,
        ];
        let c = Crs {
            wkt: None,
            geotiff_keys: Some(words.to_vec()),
        };
        assert_eq!(
            c.summary().unwrap(),
            "EPSG:26910 + EPSG:5703 [GeoTIFF keys]"
        );
        assert_eq!(geokeys(&words).len(), 4);
        let c = Crs {
            wkt: None,
            geotiff_keys: Some(vec![1, 1, 0, 1, 2048, 0, 1, 4326]),
        };
        assert_eq!(c.summary().unwrap(), "EPSG:4326 [GeoTIFF keys]");
    }
}
