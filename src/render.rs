//! A small software rasterizer for looking at results: a shaded view of a
//! triangle mesh with crease lines, borders and corners drawn in colour.
//!
//! Owns: camera set-up, z-buffered triangle and line rasterization, and PNG
//! output. It is a viewer for people and README pictures, not a renderer for
//! production: orthographic camera, one light, no anti-aliasing.

use std::path::Path;

use crate::geom::{Bounds3, FeatureSet, LineKind, TriMesh};
use crate::io::atomic::AtomicFile;
use crate::io::WriteError;

/// Camera and image options.
#[derive(Clone, Debug)]
pub struct RenderOptions {
    pub width: u32,
    pub height: u32,
    /// Camera azimuth around +z, degrees (0 looks along +y).
    pub azimuth_deg: f64,
    /// Camera elevation above the xy plane, degrees.
    pub elevation_deg: f64,
    /// Line half-width in pixels for feature lines.
    pub line_radius: i32,
}

impl Default for RenderOptions {
    fn default() -> Self {
        RenderOptions {
            width: 1200,
            height: 900,
            azimuth_deg: -35.0,
            elevation_deg: 30.0,
            line_radius: 1,
        }
    }
}

/// An RGB image, row-major from the top.
pub struct Image {
    pub width: u32,
    pub height: u32,
    pub rgb: Vec<u8>,
}

impl Image {
    /// Writes the image as PNG, atomically.
    pub fn write_png(&self, path: &Path) -> Result<(), WriteError> {
        let mut f = AtomicFile::create_hidden(path)?;
        {
            let mut enc = png::Encoder::new(&mut f, self.width, self.height);
            enc.set_color(png::ColorType::Rgb);
            enc.set_depth(png::BitDepth::Eight);
            let to_io = |e: png::EncodingError| std::io::Error::other(e.to_string());
            let mut w = enc.write_header().map_err(|e| WriteError::Io {
                path: path.to_path_buf(),
                source: to_io(e),
            })?;
            w.write_image_data(&self.rgb).map_err(|e| WriteError::Io {
                path: path.to_path_buf(),
                source: to_io(e),
            })?;
        }
        f.commit()
    }

    fn put(&mut self, x: i32, y: i32, c: [u8; 3]) {
        let i = (y as usize * self.width as usize + x as usize) * 3;
        self.rgb[i..i + 3].copy_from_slice(&c);
    }
}

struct Camera {
    center: [f64; 3],
    right: [f64; 3],
    up: [f64; 3],
    fwd: [f64; 3],
    scale: f64,
    w: f64,
    h: f64,
}

impl Camera {
    fn new(bounds: &Bounds3, o: &RenderOptions) -> Camera {
        // Straight up or down has no "right" direction: stay just short of it.
        let (az, el) = (
            o.azimuth_deg.to_radians(),
            o.elevation_deg.clamp(-89.5, 89.5).to_radians(),
        );
        // The eye sits in direction d from the centre (azimuth 0: on the -y
        // side); forward looks from the eye into the scene.
        let d = [el.cos() * az.sin(), -el.cos() * az.cos(), el.sin()];
        let fwd = scale3(d, -1.0);
        let right = normalize(cross(fwd, [0.0, 0.0, 1.0]));
        let up = cross(right, fwd);
        let center = bounds.center();
        // Fit the projected bounding box's corners into 90 % of the image.
        let (mut xr, mut yr) = (1e-12f64, 1e-12f64);
        for i in 0..8 {
            let c = [
                if i & 1 == 0 {
                    bounds.min[0]
                } else {
                    bounds.max[0]
                },
                if i & 2 == 0 {
                    bounds.min[1]
                } else {
                    bounds.max[1]
                },
                if i & 4 == 0 {
                    bounds.min[2]
                } else {
                    bounds.max[2]
                },
            ];
            let d = sub(c, center);
            xr = xr.max(dot(d, right).abs());
            yr = yr.max(dot(d, up).abs());
        }
        let (w, h) = (o.width as f64, o.height as f64);
        let scale = 0.45 * (w / xr).min(h / yr);
        Camera {
            center,
            right,
            up,
            fwd,
            scale,
            w,
            h,
        }
    }

    /// Screen x, y (pixels) and depth (larger is farther).
    fn project(&self, p: [f64; 3]) -> [f64; 3] {
        let d = sub(p, self.center);
        [
            0.5 * self.w + self.scale * dot(d, self.right),
            0.5 * self.h - self.scale * dot(d, self.up),
            dot(d, self.fwd),
        ]
    }
}

/// Renders `mesh` shaded in grey (back faces tinted, so orientation faults
/// show) with `features` on top: creases red, borders blue, corners green.
pub fn render(mesh: &TriMesh, features: Option<&FeatureSet>, o: &RenderOptions) -> Image {
    let mut bounds = Bounds3::empty();
    for v in &mesh.vertices {
        bounds.extend(*v);
    }
    if let Some(fs) = features {
        for l in &fs.lines {
            for p in &l.points {
                bounds.extend(*p);
            }
        }
    }
    let (w, h) = (o.width.max(1), o.height.max(1));
    let mut img = Image {
        width: w,
        height: h,
        rgb: vec![255; (w * h * 3) as usize],
    };
    if bounds.is_empty() {
        return img;
    }
    let cam = Camera::new(&bounds, o);
    let mut zbuf = vec![f64::INFINITY; (w * h) as usize];
    let light = normalize(add(
        scale3(cam.fwd, -1.0),
        add(scale3(cam.up, 0.5), scale3(cam.right, -0.3)),
    ));
    let scr: Vec<[f64; 3]> = mesh.vertices.iter().map(|&v| cam.project(v)).collect();
    for f in &mesh.faces {
        let (a, b, c) = (f[0] as usize, f[1] as usize, f[2] as usize);
        if a >= scr.len() || b >= scr.len() || c >= scr.len() {
            continue;
        }
        let (pa, pb, pc) = (mesh.vertices[a], mesh.vertices[b], mesh.vertices[c]);
        let n = cross(sub(pb, pa), sub(pc, pa));
        let len = norm(n);
        if len == 0.0 {
            continue;
        }
        let n = scale3(n, 1.0 / len);
        let front = dot(n, cam.fwd) < 0.0;
        let lam = dot(n, light).abs();
        let shade = 0.18 + 0.82 * lam;
        let base = if front {
            [0.86, 0.86, 0.84]
        } else {
            [0.95, 0.75, 0.45]
        };
        let col = [
            (255.0 * base[0] * shade) as u8,
            (255.0 * base[1] * shade) as u8,
            (255.0 * base[2] * shade) as u8,
        ];
        raster_triangle(&mut img, &mut zbuf, [scr[a], scr[b], scr[c]], col);
    }
    if let Some(fs) = features {
        // Lines win a small depth margin so they show on the surface they lie on.
        let eps = 0.004 * bounds.diagonal();
        for l in &fs.lines {
            let col = match l.kind {
                LineKind::Crease => [220, 30, 30],
                LineKind::Border => [30, 70, 230],
            };
            let n = l.points.len();
            let segs = if l.closed && n > 2 {
                n
            } else {
                n.saturating_sub(1)
            };
            for i in 0..segs {
                let p = cam.project(l.points[i]);
                let q = cam.project(l.points[(i + 1) % n]);
                raster_line(&mut img, &zbuf, p, q, eps, o.line_radius, col);
            }
        }
        for c in &fs.corners {
            let p = cam.project(*c);
            raster_line(
                &mut img,
                &zbuf,
                p,
                p,
                2.0 * eps,
                o.line_radius + 3,
                [20, 170, 40],
            );
        }
    }
    img
}

fn raster_triangle(img: &mut Image, zbuf: &mut [f64], t: [[f64; 3]; 3], col: [u8; 3]) {
    let (w, h) = (img.width as i32, img.height as i32);
    let minx = t
        .iter()
        .map(|p| p[0])
        .fold(f64::INFINITY, f64::min)
        .floor()
        .max(0.0) as i32;
    let maxx = t
        .iter()
        .map(|p| p[0])
        .fold(f64::NEG_INFINITY, f64::max)
        .ceil()
        .min((w - 1) as f64) as i32;
    let miny = t
        .iter()
        .map(|p| p[1])
        .fold(f64::INFINITY, f64::min)
        .floor()
        .max(0.0) as i32;
    let maxy = t
        .iter()
        .map(|p| p[1])
        .fold(f64::NEG_INFINITY, f64::max)
        .ceil()
        .min((h - 1) as f64) as i32;
    let area = edge(t[0], t[1], t[2]);
    if area.abs() < 1e-12 {
        return;
    }
    for y in miny..=maxy {
        for x in minx..=maxx {
            let p = [x as f64 + 0.5, y as f64 + 0.5, 0.0];
            let w0 = edge(t[1], t[2], p) / area;
            let w1 = edge(t[2], t[0], p) / area;
            let w2 = 1.0 - w0 - w1;
            if w0 < 0.0 || w1 < 0.0 || w2 < 0.0 {
                continue;
            }
            let z = w0 * t[0][2] + w1 * t[1][2] + w2 * t[2][2];
            let i = (y * w + x) as usize;
            if z < zbuf[i] {
                zbuf[i] = z;
                img.put(x, y, col);
            }
        }
    }
}

fn raster_line(
    img: &mut Image,
    zbuf: &[f64],
    p: [f64; 3],
    q: [f64; 3],
    eps: f64,
    r: i32,
    col: [u8; 3],
) {
    let (w, h) = (img.width as i32, img.height as i32);
    let steps = ((q[0] - p[0]).abs().max((q[1] - p[1]).abs()).ceil() as i32).max(1);
    for s in 0..=steps {
        let t = s as f64 / steps as f64;
        let x = p[0] + t * (q[0] - p[0]);
        let y = p[1] + t * (q[1] - p[1]);
        let z = p[2] + t * (q[2] - p[2]);
        for dy in -r..=r {
            for dx in -r..=r {
                let (xi, yi) = (x as i32 + dx, y as i32 + dy);
                if xi < 0 || yi < 0 || xi >= w || yi >= h {
                    continue;
                }
                if z - eps <= zbuf[(yi * w + xi) as usize] {
                    img.put(xi, yi, col);
                }
            }
        }
    }
}

fn edge(a: [f64; 3], b: [f64; 3], p: [f64; 3]) -> f64 {
    (b[0] - a[0]) * (p[1] - a[1]) - (b[1] - a[1]) * (p[0] - a[0])
}
fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}
fn add(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}
fn scale3(a: [f64; 3], s: f64) -> [f64; 3] {
    [a[0] * s, a[1] * s, a[2] * s]
}
fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}
fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}
fn norm(a: [f64; 3]) -> f64 {
    dot(a, a).sqrt()
}
fn normalize(a: [f64; 3]) -> [f64; 3] {
    let l = norm(a);
    if l == 0.0 {
        [0.0, 0.0, 1.0]
    } else {
        scale3(a, 1.0 / l)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn quad_at(z: f64) -> TriMesh {
        TriMesh {
            vertices: vec![[0.0, 0.0, z], [1.0, 0.0, z], [1.0, 1.0, z], [0.0, 1.0, z]],
            faces: vec![[0, 1, 2], [0, 2, 3]],
        }
    }

    #[test]
    fn a_square_seen_from_above_fills_the_middle_and_lines_show() {
        let o = RenderOptions {
            width: 200,
            height: 200,
            azimuth_deg: 0.0,
            elevation_deg: 89.9,
            line_radius: 1,
        };
        let img = render(&quad_at(500.0), None, &o);
        let mid = ((100 * 200 + 100) * 3) as usize;
        assert_ne!(&img.rgb[mid..mid + 3], &[255, 255, 255], "centre is shaded");
        assert_eq!(&img.rgb[0..3], &[255, 255, 255], "corner is background");
        let fs = FeatureSet {
            lines: vec![crate::geom::Polyline {
                kind: LineKind::Crease,
                points: vec![[0.0, 0.5, 500.0], [1.0, 0.5, 500.0]],
                closed: false,
            }],
            corners: vec![],
        };
        let img = render(&quad_at(500.0), Some(&fs), &o);
        let red = img.rgb.chunks(3).filter(|c| c == &[220, 30, 30]).count();
        assert!(red > 100, "crease drawn: {red} red pixels");
        // A line hidden behind the surface (below it, seen from above) is not drawn.
        let mut hidden = fs.clone();
        hidden.lines[0].points = vec![[0.2, 0.5, 499.0], [0.8, 0.5, 499.0]];
        let img = render(&quad_at(500.0), Some(&hidden), &o);
        let red = img.rgb.chunks(3).filter(|c| c == &[220, 30, 30]).count();
        assert_eq!(red, 0);
    }
}
