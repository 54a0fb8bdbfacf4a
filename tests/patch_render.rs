//! The patch-graph picture: discs on the LSFs, colours, world coordinates
//! and the binary PLY layout; and the whole `build` on a noisy cube.

mod patch_util;

use patchgraph::config::{Config, Length};
use patchgraph::patch::build;
use patchgraph::patch::render::{patch_color, render_patches, write_colored_ply, DISC_RADIUS};
use patchgraph::progress::Silent;

#[test]
fn build_renders_and_writes_in_world_coordinates() {
    let (pts, _) = patch_util::cube(20_000, 1.0, 0.002 * 3f64.sqrt(), 3);
    let mut cfg = Config::default();
    cfg.patch.sigma = Length::Value(0.15);
    let (g, st) = build(&pts, [0.0; 3], &cfg, 5, &Silent).unwrap();
    assert_eq!(st.patches, g.patches.len());
    assert!(st.split_patches > 0 && st.sub_patches >= 2 * st.split_patches);
    assert_eq!(
        st.patches,
        st.initial_patches - st.split_patches + st.sub_patches
    );
    assert_eq!(
        st.edges,
        g.adjacency.iter().map(|l| l.len()).sum::<usize>() / 2
    );
    assert!(st.energy.windows(2).all(|w| w[1] <= w[0]));
    assert!(st.gap_after < st.gap_before);

    let (mesh, colors) = render_patches(&g);
    assert_eq!(mesh.vertices.len(), colors.len());
    assert_eq!(mesh.vertices.len(), 37 * g.patches.len());
    assert_eq!(mesh.faces.len(), 60 * g.patches.len());
    // Every disc vertex lies on its LSF within the disc radius of the centre,
    // and near the cube surface.
    for (k, p) in g.patches.iter().enumerate() {
        for v in &mesh.vertices[37 * k..37 * (k + 1)] {
            let l = p.frame.to_local(*v);
            assert!((p.lsf.eval(l[0], l[1]) - l[2]).abs() < 1e-12);
            let c = p.frame.to_local(p.center);
            let d = ((l[0] - c[0]).powi(2) + (l[1] - c[1]).powi(2)).sqrt();
            assert!(d <= DISC_RADIUS * g.sigma * (1.0 + 1e-9));
        }
    }
    // Split sub-patches are saturated, whole patches muted.
    let sat = |c: [u8; 3]| {
        let mx = *c.iter().max().unwrap() as f64;
        let mn = *c.iter().min().unwrap() as f64;
        (mx - mn) / mx.max(1.0)
    };
    for k in 0..50 {
        assert!(sat(patch_color(k, true)) > 0.9);
        assert!(sat(patch_color(k, false)) < 0.4);
    }

    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("patches.ply");
    let origin = [500_000.0, 5_400_000.0, 100.0];
    write_colored_ply(&path, &mesh, &colors, origin).unwrap();
    let bytes = std::fs::read(&path).unwrap();
    let end = bytes
        .windows(11)
        .position(|w| w == b"end_header\n")
        .unwrap()
        + 11;
    let head = std::str::from_utf8(&bytes[..end]).unwrap();
    assert!(head.contains(&format!("element vertex {}", mesh.vertices.len())));
    assert!(head.contains("property uchar red"));
    assert!(head.contains(&format!("element face {}", mesh.faces.len())));
    assert_eq!(
        bytes.len(),
        end + 27 * mesh.vertices.len() + 13 * mesh.faces.len()
    );
    let x = f64::from_le_bytes(bytes[end..end + 8].try_into().unwrap());
    assert_eq!(x, mesh.vertices[0][0] + origin[0]);
    assert_eq!(&bytes[end + 24..end + 27], &colors[0]);
    assert!(write_colored_ply(&path, &mesh, &colors[1..], origin).is_err());
}
