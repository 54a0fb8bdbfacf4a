//! Robustness sweep of the mesher over analytic surfaces in random poses and
//! many edge lengths: prints one line per failing case and a summary.
//! `cargo run --release --example mesh_sweep [steps]`

use patchgraph::geom::FeatureSet;
use patchgraph::mesh::analytic::{Cuboid, Cylinder, Rigid, Sheet, Sphere};
use patchgraph::mesh::topology::check;
use patchgraph::mesh::{triangulate, MeshOptions, Surface};
use patchgraph::progress::Silent;

struct Case<'a> {
    name: &'a str,
    surface: &'a dyn Surface,
    features: FeatureSet,
    seed: [f64; 3],
    loops: usize,
    euler: i64,
}

fn run(c: &Case, rho: f64) -> bool {
    let r = match triangulate(
        c.surface,
        &c.features,
        &[c.seed],
        &MeshOptions::new(rho),
        &Silent,
    ) {
        Ok(r) => r,
        Err(e) => {
            println!("{} rho={rho:.4}: error {e}", c.name);
            return false;
        }
    };
    let t = check(&r.mesh);
    let ok = t.is_clean()
        && t.boundary_loops == c.loops
        && t.euler == c.euler
        && t.components == 1
        && r.stats.open_edges == 0;
    if !ok {
        println!(
            "{} rho={rho:.4}: faces {} loops {} euler {} comps {} nmE {} nmV {} degen {} inc {} open {} halfcrease {} unusedfeat {}",
            c.name, t.faces, t.boundary_loops, t.euler, t.components, t.non_manifold_edges,
            t.non_manifold_vertices, t.degenerate_faces, t.inconsistent_orientation_edges,
            r.stats.open_edges, r.stats.half_crease_edges, r.stats.unused_feature_vertices
        );
    }
    ok
}

fn main() {
    let steps: usize = std::env::args()
        .nth(1)
        .and_then(|s| s.parse().ok())
        .unwrap_or(40);
    let (mut n, mut bad) = (0, 0);
    for k in 0..steps {
        let rho = 0.03 + 0.17 * k as f64 / steps as f64;
        let ang = [
            0.37 * k as f64,
            0.91 * k as f64 + 0.2,
            1.71 * k as f64 + 0.1,
        ];
        let shift = [0.3, -0.7, 1.9];
        let sphere = Sphere {
            center: [0.1, 0.2, 0.3],
            radius: 0.9,
        };
        let cube = Rigid::new(
            Cuboid {
                min: [-0.5, 0.0, 0.2],
                max: [0.5, 0.83, 0.77],
                open_top: false,
            },
            ang,
            shift,
        );
        let obox = Rigid::new(
            Cuboid {
                min: [0.0, 0.0, 0.0],
                max: [1.13, 0.91, 0.47],
                open_top: true,
            },
            ang,
            shift,
        );
        let sheet = Rigid::new(
            Sheet {
                min: [0.0, 0.0],
                max: [1.0, 0.73],
                z: 0.0,
                margin: 0.3,
            },
            ang,
            shift,
        );
        let cyl = Rigid::new(
            Cylinder {
                center: [0.0, 0.0],
                radius: 0.4,
                z0: 0.0,
                z1: 1.1,
            },
            ang,
            shift,
        );
        let cases = [
            Case {
                name: "sphere",
                surface: &sphere,
                features: FeatureSet::default(),
                seed: [0.1, 0.2, 1.2],
                loops: 0,
                euler: 2,
            },
            Case {
                name: "cube",
                surface: &cube,
                features: cube.features(&cube.inner.features()),
                seed: cube.to_world([0.0, 0.4, 0.77]),
                loops: 0,
                euler: 2,
            },
            Case {
                name: "openbox",
                surface: &obox,
                features: obox.features(&obox.inner.features()),
                seed: obox.to_world([0.5, 0.45, 0.0]),
                loops: 1,
                euler: 1,
            },
            Case {
                name: "sheet",
                surface: &sheet,
                features: sheet.features(&sheet.inner.features()),
                seed: sheet.to_world([0.5, 0.35, 0.0]),
                loops: 1,
                euler: 1,
            },
            Case {
                name: "cylinder",
                surface: &cyl,
                features: cyl.features(&cyl.inner.features(400)),
                seed: cyl.to_world([0.4, 0.0, 0.5]),
                loops: 2,
                euler: 0,
            },
        ];
        for c in &cases {
            n += 1;
            if !run(c, rho) {
                bad += 1;
            }
        }
    }
    println!("{bad} of {n} cases failed");
}
