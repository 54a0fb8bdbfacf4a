#!/usr/bin/env python3
"""Classify a mesh's false sharp edges (the judge's crease precision).

    python3 tools/crease_fp.py SCENE_DIR RUN_DIR [--json out.json] [--list N]

SCENE_DIR is a judge scene (gen.py). RUN_DIR holds what
`cargo run --release --example crease_diag -- SCENE_DIR/points.laz RUN_DIR`
writes: mesh.ply, lines.ply (world frame), kinds.txt, fills.txt.

A sharp edge is a 2-face mesh edge with dihedral > --sharp-deg (25), found as
the judge finds it (bit-identical vertices merged first). Its length is sampled
every 0.05 % of the diagonal; a sample is false if it lies farther than tau
(0.5 % of the diagonal) from every true crease. The false length is split into
classes, first match wins:

  fill      one of the edge's two faces is a repair fill
  chain     the edge lies on an exported crease line (a chain edge): the line
            itself is off the true crease or spurious
  spoke     one end is a crease/corner chain vertex (the faces beside a chain)
  row1      both ends smooth/border, one of them joined to a chain vertex
  border    an end on a border chain (not counted above)
  near      within 3 sigma of a crease line, none of the above
  far       farther than 3 sigma from every crease line

Needs the judge's Python (numpy, scipy) and its evallib ($JUDGE, default
../shared/eval beside the repository, as for tools/eval.sh). Not part of the
test suite.
"""
import argparse
import json
import os
import sys

import numpy as np

# The judge, as tools/eval.sh finds it: $JUDGE, else ../shared/eval beside the repository.
JUDGE = os.environ.get("JUDGE", os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..", "shared", "eval"))
sys.path.insert(0, JUDGE)
import evallib as el  # noqa: E402

CLASSES = ["fill", "chain", "spoke", "row1", "border", "near", "far"]


def merge_exact(V, F):
    Vc = np.ascontiguousarray(V + 0.0)
    v = Vc.view(np.dtype((np.void, 24))).ravel()
    _, first, inv = np.unique(v, return_index=True, return_inverse=True)
    return Vc[first], inv[F], inv


def room_parts(info, V, F, mid, false_len, cls):
    """The room's false length by part (pillar, bench, floor creases, wall
    corners, other) and class, in the unrotated room frame of scenes.py:
    inner faces span x in [0, L], y in [0, W]."""
    sp = info["scene_params"]
    R = np.array(sp["rotation"])
    L, W, _ = sp["size"]
    px, py, pw = sp["pillar"]
    Vg, _ = el.load_mesh(os.path.join(info["_dir"], info["gt"]["mesh"]))
    Vg = Vg - np.array(info["offset"])
    t = (Vg @ R).min(0)
    q = mid @ R - t
    x, y, z = q[:, 0], q[:, 1], q[:, 2]
    m = 0.12
    part = np.where(
        (x > px - m) & (x < px + pw + m) & (y > py - m) & (y < py + pw + m),
        "pillar",
        np.where(
            (x > L - 1.3 - m) & (y < 0.65 + m) & (z < 0.45 + m),
            "bench",
            np.where(
                z < m,
                "floor",
                np.where(((x < m) | (x > L - m)) & ((y < m) | (y > W - m)), "corner", "other"),
            ),
        ),
    )
    res = {}
    for p in ["pillar", "bench", "floor", "corner", "other"]:
        sel = part == p
        res[p] = {"total": float(false_len[sel].sum())}
        for c in CLASSES:
            v = float(false_len[sel & (cls == c)].sum())
            if v > 0:
                res[p][c] = v
    return res


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("scene")
    ap.add_argument("run")
    ap.add_argument("--sharp-deg", type=float, default=25.0)
    ap.add_argument("--tau", type=float, default=0.5, help="percent of the diagonal")
    ap.add_argument("--json")
    ap.add_argument("--list", type=int, default=0, help="print the N longest false edges")
    a = ap.parse_args()

    info = json.load(open(os.path.join(a.scene, "scene.json")))
    info["_dir"] = a.scene
    off = np.array(info["offset"], np.float64)
    diag = float(info["diag"])
    tau = a.tau / 100.0 * diag
    S_gt = el.load_polylines(os.path.join(a.scene, info["gt"]["sharp_edges_ply"])) - off

    V, F = el.load_mesh(os.path.join(a.run, "mesh.ply"))
    V = V - off
    kinds = np.array(list(open(os.path.join(a.run, "kinds.txt")).read().strip()))
    first_fill, sigma, rho = open(os.path.join(a.run, "fills.txt")).read().split()
    first_fill, sigma, rho = int(first_fill), float(sigma), float(rho)
    d = el.read_ply(os.path.join(a.run, "lines.ply"))
    LV = el._vertex_xyz(d["vertex"]) - off
    e = d["edge"]
    la = np.asarray(e["vertex1"], np.int64)
    lb = np.asarray(e["vertex2"], np.int64)
    lk = np.asarray(e["kind"], np.int64)
    # kind 0 = crease in write_features (borders 1); the crease lines only.
    crease = lk == 0
    S_lines = np.stack([LV[la[crease]], LV[lb[crease]]], 1)

    Vm, Fm, inv = merge_exact(V, F)
    # Kind per merged vertex: a chain kind wins over smooth.
    rank = {"s": 0, "b": 1, "c": 2, "k": 3}
    km = np.zeros(len(Vm), np.int64)
    np.maximum.at(km, inv, np.array([rank[k] for k in kinds]))
    SE, ang, ei = el.sharp_edges(Vm, Fm, a.sharp_deg)
    # Faces of each sharp edge.
    eidx, f0, f1, _ = el.manifold_edge_faces(ei)
    pos = {tuple(ei.edges[i]): (x, y) for i, x, y in zip(eidx, f0, f1)}
    is_fill = np.arange(len(Fm)) >= first_fill

    # Vertex adjacency (to chain vertices).
    nbr_chain = np.zeros(len(Vm), bool)
    E = ei.edges
    ch = km >= 2
    nbr_chain[E[ch[E[:, 0]], 1]] = True
    nbr_chain[E[ch[E[:, 1]], 0]] = True

    gt_d = el.SegmentDistance(S_gt, 0.0005 * diag)
    ln_d = el.SegmentDistance(S_lines, 0.0005 * diag)
    S = np.stack([Vm[SE[:, 0]], Vm[SE[:, 1]]], 1)
    P, w, seg = el.sample_segments(S, 0.0005 * diag)
    false = gt_d.query(P) > tau
    false_len = np.bincount(seg[false], weights=w[false], minlength=len(S))
    tot_len = np.linalg.norm(S[:, 1] - S[:, 0], axis=1)
    mid = S.mean(1)
    mid_gt = gt_d.query(mid)
    mid_ln = ln_d.query(mid)

    cls = []
    for i, (u, v) in enumerate(SE):
        fa, fb = pos[(min(u, v), max(u, v))]
        ku, kv = km[u], km[v]
        if is_fill[fa] or is_fill[fb]:
            c = "fill"
        elif ku >= 2 and kv >= 2 and mid_ln[i] < 0.05 * rho:
            c = "chain"
        elif ku >= 2 or kv >= 2:
            c = "spoke"
        elif nbr_chain[u] or nbr_chain[v]:
            c = "row1"
        elif ku == 1 or kv == 1:
            c = "border"
        elif mid_ln[i] < 3 * sigma:
            c = "near"
        else:
            c = "far"
        cls.append(c)
    cls = np.array(cls)
    out = {
        "scene": info["scene"],
        "sigma": sigma,
        "rho": rho,
        "sharp_len": float(tot_len.sum()),
        "false_len": float(false_len.sum()),
        "precision": float(1 - false_len.sum() / max(tot_len.sum(), 1e-300)),
        "false_by_class": {c: float(false_len[cls == c].sum()) for c in CLASSES},
        "sharp_by_class": {c: float(tot_len[cls == c].sum()) for c in CLASSES},
    }
    if info["scene"] == "room":
        out["false_by_part"] = room_parts(info, V, F, mid, false_len, cls)
    fm = false_len > 0
    if fm.any():
        dsig = mid_gt[fm] / sigma
        out["false_mid_gt_dist_sigma_hist"] = {
            lab: float(false_len[fm][(dsig >= lo) & (dsig < hi)].sum())
            for lab, lo, hi in [("<0.5", 0, 0.5), ("0.5-1", 0.5, 1), ("1-2", 1, 2), ("2-4", 2, 4), (">4", 4, 1e9)]
        }
        out["false_dihedral_hist"] = {
            lab: float(false_len[fm][(ang[fm] >= lo) & (ang[fm] < hi)].sum())
            for lab, lo, hi in [("25-30", 25, 30), ("30-40", 30, 40), ("40-60", 40, 60), (">60", 60, 999)]
        }
    print(json.dumps(out))
    if a.json:
        json.dump(out, open(a.json, "w"), indent=1)
    if a.list:
        order = np.argsort(-false_len)[: a.list]
        for i in order:
            if false_len[i] <= 0:
                break
            print(
                f"{cls[i]:6s} false {false_len[i]:.4f} m dihedral {ang[i]:5.1f} gt {mid_gt[i] / sigma:5.2f} sigma "
                f"line {mid_ln[i] / sigma:5.2f} sigma kinds {'sbck'[km[SE[i, 0]]]}{'sbck'[km[SE[i, 1]]]} "
                f"mid {mid[i].round(3).tolist()}"
            )


if __name__ == "__main__":
    main()
