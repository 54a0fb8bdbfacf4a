//! Samplers: exact counts, noise levels, determinism; the simulated scanner
//! puts points on the surface, near ones denser than far ones.

use patchgraph::synth::sample::collect_all;
use patchgraph::synth::{
    face_normals, sample_tls, sample_uniform, NoiseDir, Scene, SceneKind, SceneParams, TlsParams,
    UniformSampler,
};

fn scene(kind: SceneKind, rotate: bool) -> Scene {
    Scene::build(
        kind,
        &SceneParams {
            seed: 3,
            rotate,
            ..SceneParams::default()
        },
    )
    .unwrap()
}

fn std_dev(v: &[f64]) -> f64 {
    let m = v.iter().sum::<f64>() / v.len() as f64;
    (v.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / v.len() as f64).sqrt()
}

#[test]
fn uniform_gives_exactly_n_points_deterministically() {
    let s = scene(SceneKind::Block, true);
    for n in [1, 999, 65_536, 65_537, 100_003] {
        assert_eq!(sample_uniform(&s, n, 0.0, 1).len(), n);
    }
    let a = sample_uniform(&s, 5000, 0.001, 9);
    assert_eq!(a, sample_uniform(&s, 5000, 0.001, 9));
    assert_ne!(a, sample_uniform(&s, 5000, 0.001, 10));
    // the same stream with the faces' normals alongside
    let (b, nb) = patchgraph::synth::sample::sample_uniform_with_normals(&s, 5000, 0.001, 9);
    assert_eq!(a, b);
    assert!(nb
        .iter()
        .all(|n| ((n[0] * n[0] + n[1] * n[1] + n[2] * n[2]) - 1.0).abs() < 1e-12));
    // chunking does not change the stream prefix: chunk 0 of a longer run is
    // the same as a run of one chunk
    let u = UniformSampler::new(&s, 10, 0.0, NoiseDir::Iso, 4, 10);
    let v = UniformSampler::new(&s, 25, 0.0, NoiseDir::Iso, 4, 10);
    use patchgraph::synth::ChunkedSampler;
    assert_eq!(u.chunk(0), v.chunk(0));
}

#[test]
fn noiseless_uniform_points_lie_on_their_faces() {
    let s = scene(SceneKind::Stairs, true);
    let smp = UniformSampler::new(&s, 20_000, 0.0, NoiseDir::Iso, 2, 4096);
    let all = collect_all(&smp);
    let normals = face_normals(&s.mesh);
    for (p, &f) in all.xyz.iter().zip(&all.face) {
        let v0 = s.mesh.vertices[s.mesh.faces[f as usize][0] as usize];
        let n = normals[f as usize];
        let d = (0..3).map(|k| (p[k] - v0[k]) * n[k]).sum::<f64>();
        assert!(d.abs() < 1e-12 * s.diag, "{d}");
    }
}

#[test]
fn uniform_noise_std_matches_request_on_a_plane_face() {
    // unrotated cube: the top face is z = side; keep points well inside it
    let s = scene(SceneKind::Cube, false);
    let side = s.dims["side"].as_f64().unwrap();
    let sigma = 0.002 * s.diag; // --noise 0.2
    let half = 0.5 * side;
    for dir in [NoiseDir::Iso, NoiseDir::Normal] {
        let smp = UniformSampler::new(&s, 200_000, sigma, dir, 5, 1 << 15);
        let pts = collect_all(&smp).xyz;
        let dz: Vec<f64> = pts
            .iter()
            .filter(|p| p[0].abs() < half - 6.0 * sigma && p[1].abs() < half - 6.0 * sigma)
            .filter(|p| p[2] > 0.75 * side)
            .map(|p| p[2] - side)
            .collect();
        assert!(dz.len() > 20_000, "{}", dz.len());
        let sd = std_dev(&dz);
        assert!(
            (sd / sigma - 1.0).abs() < 0.05,
            "{dir:?}: std {sd} vs sigma {sigma}"
        );
        let mean = dz.iter().sum::<f64>() / dz.len() as f64;
        assert!(mean.abs() < 0.05 * sigma, "{dir:?}: mean {mean}");
        if dir == NoiseDir::Normal {
            // along the normal only: points from the top face keep their x, y
            let all = collect_all(&smp);
            let normals = face_normals(&s.mesh);
            for (p, &f) in all.xyz.iter().zip(&all.face) {
                if normals[f as usize][2] > 0.5 {
                    assert!(p[0].abs() <= half + 1e-12 && p[1].abs() <= half + 1e-12);
                }
            }
        }
    }
}

fn tls_params(n: u64, sigma: f64, stations: usize) -> TlsParams {
    TlsParams {
        n,
        sigma,
        stations,
        seed: 11,
        chunk_rays: 20_000,
        pilot_rays: 20_000,
        ..TlsParams::default()
    }
}

#[test]
fn tls_points_lie_on_the_mesh_and_total_is_near_n() {
    let s = scene(SceneKind::Block, true);
    let normals = face_normals(&s.mesh);
    let got = sample_tls(&s, &tls_params(30_000, 0.0, 0)).unwrap();
    let n = got.len() as f64;
    assert!((n / 30_000.0 - 1.0).abs() < 0.15, "{n}");
    // three stations, each sees the block
    for k in 1..=3u16 {
        assert!(got.source.iter().filter(|&&x| x == k).count() > 2000);
    }
    for (p, &f) in got.xyz.iter().zip(&got.face) {
        let v0 = s.mesh.vertices[s.mesh.faces[f as usize][0] as usize];
        let nn = normals[f as usize];
        let d: f64 = (0..3).map(|k| (p[k] - v0[k]) * nn[k]).sum();
        assert!(d.abs() < 1e-9 * s.diag, "{d}");
    }
}

#[test]
fn tls_range_noise_has_the_requested_sigma() {
    let s = scene(SceneKind::Cube, true);
    let sigma = 0.002;
    let p = tls_params(30_000, sigma, 0);
    let smp = patchgraph::synth::TlsSampler::new(&s, &p).unwrap();
    let st: Vec<[f64; 3]> = smp.meta().scanners.iter().map(|x| x.pos_local).collect();
    let got = collect_all(&smp);
    let normals = face_normals(&s.mesh);
    // the noise moves a point along its ray: plane offset / (n · ray)
    let mut e = Vec::new();
    for ((p, &f), &src) in got.xyz.iter().zip(&got.face).zip(&got.source) {
        let o = st[src as usize - 1];
        let ray: Vec<f64> = (0..3).map(|k| p[k] - o[k]).collect();
        let len = ray.iter().map(|x| x * x).sum::<f64>().sqrt();
        let v0 = s.mesh.vertices[s.mesh.faces[f as usize][0] as usize];
        let nn = normals[f as usize];
        let d: f64 = (0..3).map(|k| (p[k] - v0[k]) * nn[k]).sum();
        let c: f64 = (0..3).map(|k| ray[k] / len * nn[k]).sum();
        // grazing returns were dropped (the noise tilts the ray a little)
        assert!(c.abs() >= 0.079, "{c}");
        e.push(d / c);
    }
    let sd = std_dev(&e);
    assert!((sd / sigma - 1.0).abs() < 0.05, "{sd}");
}

#[test]
fn tls_ground_density_falls_with_range() {
    // one station 1.8 m above the terrain; ground points per m² in a near
    // and a far ring (density ∝ h / r³ on flat ground: ~27x from r = 3 to 9)
    let s = scene(SceneKind::Terrain, false);
    let p = tls_params(40_000, 0.0, 1);
    let smp = patchgraph::synth::TlsSampler::new(&s, &p).unwrap();
    let st = smp.meta().scanners[0].pos_local;
    let got = collect_all(&smp);
    assert!(got.source.iter().all(|&k| k == 1));
    let ring = |r0: f64, r1: f64| {
        let n = got
            .xyz
            .iter()
            .zip(&got.face)
            .filter(|(_, &f)| s.face_class[f as usize] == 2)
            .filter(|(q, _)| {
                let r = (q[0] - st[0]).hypot(q[1] - st[1]);
                r >= r0 && r < r1
            })
            .count() as f64;
        n / (std::f64::consts::PI * (r1 * r1 - r0 * r0))
    };
    let (near, mid, far) = (ring(2.0, 4.0), ring(8.0, 10.0), ring(30.0, 40.0));
    assert!(
        near > 5.0 * mid && mid > 5.0 * far,
        "near {near} mid {mid} far {far}"
    );
    assert!(far > 0.0);
}

#[test]
fn tls_scan_is_deterministic_and_seeded() {
    let s = scene(SceneKind::Stairs, true);
    let a = sample_tls(&s, &tls_params(10_000, 0.001, 0)).unwrap();
    let b = sample_tls(&s, &tls_params(10_000, 0.001, 0)).unwrap();
    assert_eq!(a, b);
    let mut p = tls_params(10_000, 0.001, 0);
    p.seed = 12;
    assert_ne!(a.xyz, sample_tls(&s, &p).unwrap().xyz);
}
