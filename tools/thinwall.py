#!/usr/bin/env python3
"""Closed thin-walled parts as judge scenes: a tube (an annulus of outer
radius 1 and height 2) and an open-top box cup (2 x 2 x 1, a box minus a
box), each with walls of the given thicknesses, made into scenes by
tools/genmesh.py (scaled to a 4 m diagonal, 200 k points, 0.2 % noise,
seed 1). The CAD set's thin walls (sharp_sphere, featuretype, the
octagonal pocket) in their plainest form: two sheets facing apart closer
than the connect radius, joined along a rim.

    tools/thinwall.py out/thin 0.02 0.04 0.08 0.12

writes out/thin/tube0.08.off, out/thin/cup0.08.off, ... and the scenes
out/thin/scenes/tube0.08, ... Reconstruct one and read the share of its
area facing against the true surface with

    target/release/patchgraph reconstruct out/thin/scenes/tube0.08/points.laz \\
        -o out/thin/tube0.08.ply --report out/thin/tube0.08.json
    tools/flipped_area.py out/thin/tube0.08.ply out/thin/scenes/tube0.08/gt_mesh.ply

Needs the judge's Python requirements (trimesh with manifold3d); not
used by the tests.
"""
import os
import subprocess
import sys

import trimesh


def main():
    if len(sys.argv) < 3:
        sys.exit(__doc__)
    out = sys.argv[1]
    walls = [float(w) for w in sys.argv[2:]]
    os.makedirs(out, exist_ok=True)
    here = os.path.dirname(os.path.abspath(__file__))
    for w in walls:
        if not 0.0 < w < 0.5:
            sys.exit(f"wall thickness {w} outside (0, 0.5)")
        tube = trimesh.creation.annulus(r_min=1.0 - w, r_max=1.0, height=2.0, sections=96)
        outer = trimesh.creation.box(extents=[2.0, 2.0, 1.0])
        inner = trimesh.creation.box(extents=[2.0 - 2.0 * w, 2.0 - 2.0 * w, 1.0])
        inner.apply_translation([0.0, 0.0, w])
        cup = outer.difference(inner)
        for name, mesh in ((f"tube{w:g}", tube), (f"cup{w:g}", cup)):
            if not mesh.is_watertight:
                sys.exit(f"{name}: the mesh is not closed")
            path = os.path.join(out, f"{name}.off")
            mesh.export(path)
            subprocess.run(
                [sys.executable, os.path.join(here, "genmesh.py"), path,
                 os.path.join(out, "scenes", name), "--noise", "0.2", "--n", "200000",
                 "--seed", "1", "--formats", "laz"],
                check=True, stdout=subprocess.DEVNULL)
            print(name)


if __name__ == "__main__":
    main()
