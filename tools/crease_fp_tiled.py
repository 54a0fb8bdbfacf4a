#!/usr/bin/env python3
"""Where a tiled run's false sharp edges lie relative to its seams.

    python3 tools/crease_fp_tiled.py SCENE_DIR MESH LINES WORK [--json out.json] [--list N] [--band-groups N]

SCENE_DIR is a judge scene (gen.py); MESH and LINES are what `reconstruct
--features` wrote (world frame); WORK is a tiled run's work directory
(`mesh.pgwork` next to the mesh), whose `mesh/seams.pgseam` gives the moved
seam planes and seam curves. MESH may also be an untiled run's mesh of the
same scene: its false length is then binned by the tiled run's seams, which
says how much of the tiled excess sits near seams.

Sharp edges and false length are found as the judge finds them (dihedral >
--sharp-deg, bit-identical vertices merged, samples farther than tau from
every true crease are false). Every sharp edge gets:

  seam     distance (in rho) of its midpoint to the nearest seam rectangle
           (the plane between `lo` and `hi`); bins 0-0.5, 0.5-1, 1-2, 2-3,
           3-5, >5 rho
  corner   midpoint within 3 rho of a tile corner (two seam planes meet)
  class    band   one of its faces is in no tile mesh (the merge's band fill)
           curve  both ends on seam curve points (an edge along the seam)
           chain  midpoint within 0.05 rho of an exported crease line
           near   within 3 sigma of a crease line
           far    the rest

--band-groups N lists the N band fill groups (one per hole the merge
filled) with the most false length: on the judge's block at 4x4 one or two
groups per seed hold most of the band class.

Needs the judge's evallib ($JUDGE, default ../shared/eval) and the `zstd`
command. Not part of the test suite.
"""
import argparse
import json
import os
import subprocess
import sys

import numpy as np

JUDGE = os.environ.get("JUDGE", os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..", "shared", "eval"))
sys.path.insert(0, JUDGE)
import evallib as el  # noqa: E402

BINS = [(0, 0.5), (0.5, 1), (1, 2), (2, 3), (3, 5), (5, 1e9)]
CLASSES = ["band", "curve", "chain", "near", "far"]


def merge_exact(V, F):
    Vc = np.ascontiguousarray(V + 0.0)
    v = Vc.view(np.dtype((np.void, 24))).ravel()
    _, first, inv = np.unique(v, return_index=True, return_inverse=True)
    return Vc[first], inv[F]


def seam_distance(P, seams):
    """Distance of every point to the nearest seam rectangle (x-y only: the
    seams are vertical planes between lo and hi along the other axis)."""
    d = np.full(len(P), np.inf)
    for s in seams:
        a = s["axis"]
        b = 1 - a
        off = np.abs(P[:, a] - s["at"])
        along = np.maximum(0.0, np.maximum(s["lo"] - P[:, b], P[:, b] - s["hi"]))
        d = np.minimum(d, np.hypot(off, along))
    return d


def tile_faces(work, shift):
    """Every face of the tile meshes (mesh/tNNNNNN.pgmesh: a JSON head line,
    then f64 vertices, u32 faces, u32 seam indices) as a set of sorted
    vertex triples rounded to 1e-7, in the scene frame."""
    keys = set()
    d = os.path.join(work, "mesh")
    for name in sorted(os.listdir(d)):
        if not name.endswith(".pgmesh"):
            continue
        raw = subprocess.run(["zstd", "-dc", os.path.join(d, name)], check=True, capture_output=True).stdout
        nl = raw.index(b"\n")
        h = json.loads(raw[:nl])
        nv, nf = h["vertices"], h["faces"]
        V = np.frombuffer(raw, np.float64, 3 * nv, nl + 1).reshape(-1, 3) + shift
        F = np.frombuffer(raw, np.uint32, 3 * nf, nl + 1 + 24 * nv).reshape(-1, 3)
        q = np.round(V * 1e7).astype(np.int64)
        for f in F:
            keys.add(tuple(sorted(tuple(q[i]) for i in f)))
    return keys


def band_groups(Fm, Vm, is_band, SE, false_len, seams, gt_d, rho):
    """The merge's band fill faces grouped by shared edges (one group per
    filled hole, rings of removed rim faces included): per group its false
    sharp length (edges with a face in the group), face count, longest
    edge, and the distances of its centre to the nearest seam and the
    nearest true crease (in rho); most false length first. Faces not in
    any tile mesh for other reasons (a vertex whose rounding to 1e-7 differs)
    show up as groups without false length."""
    from collections import defaultdict

    ef = defaultdict(list)
    for fi, f in enumerate(Fm):
        for k in range(3):
            u, v = sorted((int(f[k]), int(f[(k + 1) % 3])))
            ef[(u, v)].append(fi)
    band = [int(f) for f in np.nonzero(is_band)[0]]
    parent = {f: f for f in band}

    def find(x):
        while parent[x] != x:
            parent[x] = parent[parent[x]]
            x = parent[x]
        return x

    for fs in ef.values():
        bs = [f for f in fs if is_band[f]]
        for x in bs[1:]:
            parent[find(x)] = find(bs[0])
    groups = defaultdict(list)
    for f in band:
        groups[find(f)].append(f)
    group_of = {f: g for g, fs in groups.items() for f in fs}
    flen = defaultdict(float)
    for i, (u, v) in enumerate(SE):
        if false_len[i] > 0:
            gs = {group_of[f] for f in ef[(min(u, v), max(u, v))] if f in group_of}
            for g in gs:
                flen[g] += false_len[i]
    rows = []
    for g, fs in groups.items():
        c = Vm[Fm[fs].ravel()].mean(0)
        longest = max(np.linalg.norm(Vm[Fm[f][k]] - Vm[Fm[f][(k + 1) % 3]]) for f in fs for k in range(3))
        rows.append(
            (
                flen[g],
                len(fs),
                longest / rho,
                float(seam_distance(c[None], seams)[0] / rho),
                float(gt_d.query(c[None])[0] / rho),
                c.round(3).tolist(),
            )
        )
    rows.sort(key=lambda r: -r[0])
    return rows


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("scene")
    ap.add_argument("mesh")
    ap.add_argument("lines")
    ap.add_argument("work")
    ap.add_argument("--sharp-deg", type=float, default=25.0)
    ap.add_argument("--tau", type=float, default=0.5, help="percent of the diagonal")
    ap.add_argument("--json")
    ap.add_argument("--list", type=int, default=0)
    ap.add_argument("--untiled", action="store_true", help="MESH is an untiled run's: no band class")
    ap.add_argument("--band-groups", type=int, default=0, help="list the N band fill groups with most false length")
    a = ap.parse_args()

    info = json.load(open(os.path.join(a.scene, "scene.json")))
    off = np.array(info["offset"], np.float64)
    diag = float(info["diag"])
    tau = a.tau / 100.0 * diag
    S_gt = el.load_polylines(os.path.join(a.scene, info["gt"]["sharp_edges_ply"])) - off

    man = json.load(open(os.path.join(a.work, "manifest.json")))
    b = man["bounds"]
    # tiled::work_frame_origin: the floor of the bounds' centre.
    origin = np.floor([(b["min"][i] + b["max"][i]) / 2 for i in range(3)])
    sigma = float(man["sigma"])
    raw = subprocess.run(
        ["zstd", "-dc", os.path.join(a.work, "mesh", "seams.pgseam")], check=True, capture_output=True
    ).stdout
    rec = json.loads(raw)
    rho = float(rec["edge_length"])
    shift = origin - off
    seams = [dict(s, at=s["at"] + shift[s["axis"]], lo=s["lo"] + shift[1 - s["axis"]], hi=s["hi"] + shift[1 - s["axis"]]) for s in rec["seams"]]
    curve_pts = np.array([p for c in rec["set"]["curves"] for p in c["points"]]) + shift
    # Tile corners: where an x seam and a y seam meet.
    xs = sorted({s["at"] for s in seams if s["axis"] == 0})
    ys = sorted({s["at"] for s in seams if s["axis"] == 1})
    corners = np.array([[x, y] for x in xs for y in ys]) if xs and ys else np.zeros((0, 2))

    V, F = el.load_mesh(a.mesh)
    V = V - off
    d = el.read_ply(a.lines)
    LV = el._vertex_xyz(d["vertex"]) - off
    e = d["edge"]
    la = np.asarray(e["vertex1"], np.int64)
    lb = np.asarray(e["vertex2"], np.int64)
    lk = np.asarray(e["kind"], np.int64)
    crease = lk == 0
    S_lines = np.stack([LV[la[crease]], LV[lb[crease]]], 1)

    Vm, Fm = merge_exact(V, F)
    SE, ang, ei = el.sharp_edges(Vm, Fm, a.sharp_deg)
    in_tiles = tile_faces(a.work, shift)
    q = np.round(Vm * 1e7).astype(np.int64)
    is_band = np.array([not a.untiled and tuple(sorted(tuple(q[i]) for i in f)) not in in_tiles for f in Fm])
    eidx, f0, f1, _ = el.manifold_edge_faces(ei)
    pos = {tuple(ei.edges[i]): (x, y) for i, x, y in zip(eidx, f0, f1)}
    band_edge = np.array([is_band[list(pos[(min(u, v), max(u, v))])].any() for u, v in SE])
    gt_d = el.SegmentDistance(S_gt, 0.0005 * diag)
    ln_d = el.SegmentDistance(S_lines, 0.0005 * diag)
    S = np.stack([Vm[SE[:, 0]], Vm[SE[:, 1]]], 1)
    P, w, seg = el.sample_segments(S, 0.0005 * diag)
    false = gt_d.query(P) > tau
    false_len = np.bincount(seg[false], weights=w[false], minlength=len(S))
    tot_len = np.linalg.norm(S[:, 1] - S[:, 0], axis=1)
    mid = S.mean(1)
    mid_ln = ln_d.query(mid)
    mid_gt = gt_d.query(mid)
    dseam = seam_distance(mid, seams) / rho
    if len(corners):
        dc = np.min(np.linalg.norm(mid[:, None, :2] - corners[None], axis=2), axis=1) / rho
    else:
        dc = np.full(len(mid), np.inf)
    if len(curve_pts):
        from scipy.spatial import cKDTree

        t = cKDTree(curve_pts)
        on = [t.query(Vm[SE[:, k]])[0] < 1e-6 for k in (0, 1)]
        on_curve = on[0] & on[1]
    else:
        on_curve = np.zeros(len(SE), bool)
    cls = np.where(band_edge, "band", np.where(on_curve, "curve", np.where(mid_ln < 0.05 * rho, "chain", np.where(mid_ln < 3 * sigma, "near", "far"))))

    out = {
        "scene": info["scene"],
        "sigma": sigma,
        "rho": rho,
        "sharp_len": float(tot_len.sum()),
        "false_len": float(false_len.sum()),
        "band_faces": int(is_band.sum()),
        "precision": float(1 - false_len.sum() / max(tot_len.sum(), 1e-300)),
        "false_at_corners_3rho": float(false_len[dc < 3].sum()),
        "false_by_class": {c: float(false_len[cls == c].sum()) for c in CLASSES},
        "false_by_seam_rho": {},
    }
    for lo, hi in BINS:
        sel = (dseam >= lo) & (dseam < hi)
        out["false_by_seam_rho"][f"{lo}-{hi if hi < 1e8 else 'inf'}"] = {
            "total": round(float(false_len[sel].sum()), 4),
            **{c: round(float(false_len[sel & (cls == c)].sum()), 4) for c in CLASSES},
        }
    print(json.dumps(out))
    if a.json:
        json.dump(out, open(a.json, "w"), indent=1)
    if a.band_groups and not a.untiled:
        for g in band_groups(Fm, Vm, is_band, SE, false_len, seams, gt_d, rho)[: a.band_groups]:
            print(
                f"band group false {g[0]:.3f} faces {g[1]:4d} longest edge {g[2]:5.2f}r seam {g[3]:5.2f}r "
                f"gt {g[4]:5.2f}r centre {g[5]}"
            )
    if a.list:
        for i in np.argsort(-false_len)[: a.list]:
            if false_len[i] <= 0:
                break
            print(
                f"{cls[i]:6s} false {false_len[i]:.4f} dihedral {ang[i]:5.1f} gt {mid_gt[i] / sigma:5.2f}s "
                f"line {mid_ln[i] / sigma:5.2f}s seam {dseam[i]:5.2f}r corner {dc[i]:6.2f}r mid {mid[i].round(3).tolist()}"
            )


if __name__ == "__main__":
    main()
