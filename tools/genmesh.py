#!/usr/bin/env python3
"""The judge's gen.py on any mesh file: a scene directory (points, GT mesh,
GT sharp edges, scene.json) that score.py takes, like the judge's own
scenes. The mesh (OBJ, OFF, STL, PLY; read with trimesh) is scaled to a 4 m
diagonal, so the LAS quantum (1 mm) stays far below the noise, and rotated
by the seed like the judge's solids.

    tools/genmesh.py ../shared/data/real/cad/meshlab/trim-star.off out/cad/trim-star \\
        --noise 0.2 --n 200000 --formats laz

Everything after the output folder goes to gen.py. Needs the judge
(../shared/eval) and its Python requirements; not used by the tests.
"""
import os
import sys

import numpy as np
import trimesh

EVAL = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..", "shared", "eval")
sys.path.insert(0, os.environ.get("JUDGE", EVAL))
import gen  # noqa: E402
import scenes  # noqa: E402


def main():
    if len(sys.argv) < 3:
        sys.exit(__doc__)
    path, out = sys.argv[1], sys.argv[2]
    m = trimesh.load(path, process=True, force="mesh")
    m.merge_vertices()
    m.remove_unreferenced_vertices()
    V = np.asarray(m.vertices, float)
    F = np.asarray(m.faces, np.int64)
    V = V * (4.0 / np.linalg.norm(V.max(0) - V.min(0)))
    kind = "solid" if m.is_watertight else "surface"

    def scene_mesh(rng, rotate=True):
        W = scenes._rotate(V, rng, True)[0] if rotate else V
        return scenes.Scene("mesh", scenes._normalise(W), F,
                            np.full(len(F), scenes.CLS_UNCLASSIFIED), kind, {"source": path})

    scenes.SCENES["mesh"] = scene_mesh
    gen.main(["mesh", "--out", out] + sys.argv[3:])


if __name__ == "__main__":
    main()
