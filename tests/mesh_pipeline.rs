//! The mesher driven by the real patch graph and feature lines of a sampled
//! cube (synth → patch::build → feature::extract → mesh).

use patchgraph::config::Config;
use patchgraph::mesh::topology::check;
use patchgraph::mesh::{seeds_from_patch_graph, triangulate, MeshOptions, PatchSurface};
use patchgraph::progress::Silent;
use patchgraph::synth::{sample_uniform, Scene, SceneKind, SceneParams};

#[test]
fn cube_point_cloud_meshes_to_a_clean_surface() {
    let scene = Scene::build(SceneKind::Cube, &SceneParams::default()).expect("scene");
    let points = sample_uniform(&scene, 40_000, 0.001 * scene.diag, 7);
    let cfg = Config::default();
    let (graph, _) =
        patchgraph::patch::build(&points, [0.0; 3], &cfg, 1, &Silent).expect("patch graph");
    let features = patchgraph::feature::extract(&graph, &points, &cfg.feature, &cfg.border);
    let rho = 0.5 * graph.sigma;
    let surface = PatchSurface::new(&graph);
    let seeds = seeds_from_patch_graph(&graph, &features, rho);
    let r =
        triangulate(&surface, &features, &seeds, &MeshOptions::new(rho), &Silent).expect("mesh");
    let t = check(&r.mesh);
    eprintln!("{t:?} {:?}", r.stats);
    assert!(t.is_clean(), "{t:?}");
    assert_eq!(t.components, 1);
    assert_eq!(t.self_intersecting_edges, 0, "{t:?}");
    // Area within 3 % of the cube's: no double layers, no large holes.
    let area: f64 = r
        .mesh
        .faces
        .iter()
        .map(|f| {
            let [a, b, c] = f.map(|i| r.mesh.vertices[i as usize]);
            let u = [b[0] - a[0], b[1] - a[1], b[2] - a[2]];
            let w = [c[0] - a[0], c[1] - a[1], c[2] - a[2]];
            let x = [
                u[1] * w[2] - u[2] * w[1],
                u[2] * w[0] - u[0] * w[2],
                u[0] * w[1] - u[1] * w[0],
            ];
            0.5 * (x[0] * x[0] + x[1] * x[1] + x[2] * x[2]).sqrt()
        })
        .sum();
    let ratio = area / scene.area;
    eprintln!("area ratio {ratio:.4}, boundary loops {}", t.boundary_loops);
    assert!((ratio - 1.0).abs() < 0.03, "area ratio {ratio}");
    // Holes, if any, are small: open edges under 2 % of all edges.
    assert!((t.boundary_edges as f64) < 0.02 * t.edges as f64, "{t:?}");
}
