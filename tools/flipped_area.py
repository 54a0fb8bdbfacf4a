#!/usr/bin/env python3
"""Share of a mesh's area whose face normals point against the ground truth's.

    tools/flipped_area.py MESH GT_MESH

Prints one number in [0, 1]: the area of the faces whose normal makes more
than a right angle with the normal of the nearest ground-truth face, over
the mesh's area. Only meaningful against a closed, consistently oriented
ground truth (the CAD set's closed parts). Our meshes are edge-consistent
by construction, so a sheet counted here was started or turned inside
out as a whole, and cannot be zipped to its neighbours.
"""
import sys

import numpy as np
import trimesh


def main() -> None:
    mesh = trimesh.load(sys.argv[1], process=False)
    gt = trimesh.load(sys.argv[2], process=False)
    _, _, nearest = trimesh.proximity.closest_point(gt, mesh.triangles_center)
    agree = np.einsum("ij,ij->i", mesh.face_normals, gt.face_normals[nearest])
    area = mesh.area_faces
    print(f"{area[agree < 0].sum() / max(area.sum(), 1e-300):.3f}")


if __name__ == "__main__":
    main()
