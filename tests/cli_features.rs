//! `patchgraph features` writes the lines `reconstruct` meshes against.

use std::path::Path;
use std::process::Command;

fn run(args: &[&str]) {
    let o = Command::new(env!("CARGO_BIN_EXE_patchgraph"))
        .args(args)
        .arg("--quiet")
        .output()
        .unwrap();
    assert!(
        o.status.success(),
        "{args:?}: {}",
        String::from_utf8_lossy(&o.stderr)
    );
}

/// A PLY file's body: what follows `end_header` (the header's comment
/// names the command that wrote it).
fn body(p: &Path) -> Vec<u8> {
    let b = std::fs::read(p).unwrap();
    let tag = b"end_header\n";
    let at = b
        .windows(tag.len())
        .position(|w| w == tag)
        .expect("a PLY header");
    b[at + tag.len()..].to_vec()
}

#[test]
fn features_writes_the_lines_reconstruct_meshes_against() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let scene = d.join("cube");
    // Survey-sized coordinates: the two commands used to shift them by
    // different origins (bounding-box minimum and centre), and fits
    // rounded differently in the two frames.
    run(&[
        "gen",
        "cube",
        "--n",
        "2e4",
        "--noise",
        "0.2",
        "--seed",
        "3",
        "--formats",
        "laz",
        "--out",
        scene.to_str().unwrap(),
    ]);
    let input = scene.join("points.laz");
    let (lines, mesh, rec_lines) = (d.join("f.ply"), d.join("m.ply"), d.join("r.ply"));
    run(&[
        "features",
        input.to_str().unwrap(),
        "-o",
        lines.to_str().unwrap(),
    ]);
    run(&[
        "reconstruct",
        input.to_str().unwrap(),
        "-o",
        mesh.to_str().unwrap(),
        "--features",
        rec_lines.to_str().unwrap(),
    ]);
    let (a, b) = (body(&lines), body(&rec_lines));
    // A cube's 12 edges at least, as 4-byte vertex indices in edge rows.
    assert!(a.len() > 12 * 9, "{} bytes of lines", a.len());
    assert!(a == b, "features and reconstruct --features differ");
}
