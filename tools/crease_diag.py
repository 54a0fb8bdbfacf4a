#!/usr/bin/env python3
"""Where a tiled run's crease deficit lies: false and missed crease length by
distance to the nearest tile border plane. Uses the judge's own helpers
(../shared/eval), so the numbers are those behind score.py's fR@0.5 / fP@0.5.
Not part of the test suite.

  tools/crease_diag.py SCENE_DIR MESH.ply --work WORK [--lines LINES.ply]
                       [--ref-lines UNTILED_LINES.ply] [--bins 0.25,0.5,1,2,4]

- mesh: its sharp edges (dihedral > 25 deg, bit-identical vertices merged,
  as score.py) against the true creases: "false" is output length farther
  than 0.5 % of the diagonal from a true crease, "missed" true length that
  far from every sharp edge.
- --lines: the exported crease lines (kind 0 of a patchgraph feature PLY),
  the same two measures.
- --ref-lines: the crease lines against another run's (untiled): "extra" is
  length of LINES farther than the same tolerance from REF, "lost" the reverse.

Each row: total, then the length in each band of distance to the nearest
interior plane between tile cores, the band edges given in sigma (the
manifest's). Line rows use the plan's planes (WORK/manifest.json), mesh rows
the planes the mesh stage meshed (WORK/mesh/seams.pgseam, moved off creases
and walls), when that file exists.
"""
import argparse
import json
import os
import sys

import numpy as np

# The judge: $JUDGE, else ../shared/eval beside the repository (as tools/eval.sh).
JUDGE = os.environ.get("JUDGE", os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..", "shared", "eval"))
sys.path.insert(0, JUDGE)
import evallib as el  # noqa: E402
from score import merge_exact  # noqa: E402


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("scene")
    ap.add_argument("mesh")
    ap.add_argument("--work", required=True)
    ap.add_argument("--lines")
    ap.add_argument("--ref-lines")
    ap.add_argument("--bins", default="0.25,0.5,1,2,4")
    a = ap.parse_args()
    info = json.load(open(os.path.join(a.scene, "scene.json")))
    off = np.array(info["offset"])
    diag = info["diag"]
    tau = 0.005 * diag
    spacing = tau / 10
    s_gt = el.load_polylines(os.path.join(a.scene, info["gt"]["sharp_edges_ply"])) - off

    m = json.load(open(os.path.join(a.work, "manifest.json")))
    sigma = m["sigma"]
    b = m["bounds"]
    planes = set()
    for t in m["tiles"]:
        for ax in (0, 1):
            for v in (t["core"]["min"][ax], t["core"]["max"][ax]):
                if b["min"][ax] < v < b["max"][ax]:
                    planes.add((ax, v - off[ax]))
    planes = sorted(planes)
    # The mesh stage may move a plane (mesh::seam::move_seams): the mesh
    # rows use the planes meshed, the line rows the plan's (the tiles'
    # features were clipped to the plan's cores).
    mesh_planes = planes
    seams = os.path.join(a.work, "mesh", "seams.pgseam")
    if os.path.exists(seams):
        import subprocess
        g = json.loads(subprocess.run(["zstd", "-dc", seams], capture_output=True, check=True).stdout)
        moved = {(s["axis"], s["at"]): s["moved"] for s in g.get("shifts", [])}
        # Seam file in the work frame: floor of the bounds centre.
        wo = [np.floor(0.5 * (b["min"][k] + b["max"][k])) for k in range(3)]
        mesh_planes = []
        for ax, v in planes:
            w = v + off[ax] - wo[ax]
            at = min(moved, key=lambda k: abs(k[1] - w) if k[0] == ax else np.inf, default=None)
            if at is not None and at[0] == ax and abs(at[1] - w) < 1e-6 * max(1.0, abs(w)) + 1e-6:
                w = moved[at]
            mesh_planes.append((ax, w + wo[ax] - off[ax]))
    edges = [float(x) for x in a.bins.split(",")]
    fmt = lambda ps: ", ".join(f"{'xy'[ax]} = {v:.3f}" for ax, v in ps)
    print(f"sigma {sigma:.4f}, tolerance {tau:.4f} (0.5 % of diag {diag:.3f}); plan planes {fmt(planes)}"
          + (f"; meshed planes {fmt(mesh_planes)}" if mesh_planes != planes else ""))
    heads = [f"< {edges[0]}σ"] + [f"{lo}–{hi}σ" for lo, hi in zip(edges, edges[1:])] + [f"≥ {edges[-1]}σ"]
    print("| measure | m (of total) | " + " | ".join(heads) + " |")
    print("|---|---|" + "---|" * len(heads))

    def row(name, pts, w, bad, planes):
        d = np.min(np.stack([np.abs(pts[:, ax] - v) for ax, v in planes], 1), 1) / sigma if planes else np.full(len(pts), np.inf)
        cuts = [0.0] + edges + [np.inf]
        cells = [(w * bad * ((d >= lo) & (d < hi))).sum() for lo, hi in zip(cuts, cuts[1:])]
        print(f"| {name} | {(w * bad).sum():.3f} ({w.sum():.2f}) | " + " | ".join(f"{c:.3f}" for c in cells) + " |")

    def against(name_out, name_ref, s_out, s_ref, planes):
        po, wo, _ = el.sample_segments(s_out, spacing)
        pr, wr, _ = el.sample_segments(s_ref, spacing)
        do = el.SegmentDistance(s_ref, spacing).query(po) if len(s_ref) else np.full(len(po), np.inf)
        dr = el.SegmentDistance(s_out, spacing).query(pr) if len(s_out) else np.full(len(pr), np.inf)
        row(name_out, po, wo, do > tau, planes)
        row(name_ref, pr, wr, dr > tau, planes)

    def creases(path):
        d = el.read_ply(path)
        v = el._vertex_xyz(d["vertex"]) - off
        e = d["edge"]
        s = np.stack([v[np.asarray(e["vertex1"])], v[np.asarray(e["vertex2"])]], 1)
        return s[np.asarray(e["kind"]) == 0]

    vm, fm = el.load_mesh(a.mesh)[:2]
    vm, fm = merge_exact(vm - off, fm)
    se, _, _ = el.sharp_edges(vm, fm, 25.0)
    s_mesh = np.stack([vm[se[:, 0]], vm[se[:, 1]]], 1) if len(se) else np.zeros((0, 2, 3))
    against("mesh: false sharp", "mesh: missed crease", s_mesh, s_gt, mesh_planes)
    if a.lines:
        lines = creases(a.lines)
        against("lines: false", "lines: missed crease", lines, s_gt, planes)
        if a.ref_lines:
            against("lines: extra vs ref", "lines: ref lost", lines, creases(a.ref_lines), planes)


if __name__ == "__main__":
    main()
