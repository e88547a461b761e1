"""Lighter robot meshes for the HTML export: vertex clustering of a triangle mesh in numpy.

`cluster_mesh(vertices, faces, cell)` merges the vertices that fall in one cubic cell of a
regular grid into their mean and keeps the faces whose corners fall in three different
cells; `bvh_mesh(geometry)` reads the (already scaled) vertices and triangles Pinocchio
loaded for a mesh geometry (a coal BVHModel).
"""
from __future__ import annotations

import numpy as np

__all__ = ["bvh_mesh", "cluster_mesh", "decimate"]

# Cells per bounding-box diagonal: 40 keeps a link's silhouette at about 1/5 of its triangles.
RESOLUTION = 40


def bvh_mesh(geometry):
    """(vertices (n, 3) [m], faces (m, 3) int) of a coal BVHModel, or None if it has no triangles."""
    n = int(getattr(geometry, "num_tris", 0) or 0)
    if n == 0 or not hasattr(geometry, "vertices"):
        return None
    vertices = np.array(geometry.vertices(), dtype=float).reshape(-1, 3)
    faces = np.array([[t[0], t[1], t[2]] for t in map(geometry.tri_indices, range(n))], dtype=np.int64)
    return vertices, faces


def cluster_mesh(vertices, faces, cell):
    """Vertex clustering on a grid of `cell` [m] cubes: (vertices (k, 3), faces (l, 3)).
    Faces collapsed to a line or a point and repeated faces (same corners, same
    orientation) are dropped; unused vertices too."""
    vertices = np.asarray(vertices, dtype=float)
    faces = np.asarray(faces, dtype=np.int64)
    keys = np.floor((vertices - vertices.min(axis=0)) / cell).astype(np.int64)
    _, inverse, counts = np.unique(keys, axis=0, return_inverse=True, return_counts=True)
    inverse = inverse.ravel()
    merged = np.zeros((len(counts), 3))
    np.add.at(merged, inverse, vertices)
    merged /= counts[:, None]
    f = inverse[faces]
    f = f[(f[:, 0] != f[:, 1]) & (f[:, 1] != f[:, 2]) & (f[:, 0] != f[:, 2])]
    # one rotation per face (smallest index first) keeps the orientation while comparing
    first = np.argmin(f, axis=1)
    canon = np.take_along_axis(f, (first[:, None] + np.arange(3)) % 3, axis=1)
    _, keep = np.unique(canon, axis=0, return_index=True)
    f = f[np.sort(keep)]
    used = np.unique(f)
    remap = np.full(len(merged), -1, dtype=np.int64)
    remap[used] = np.arange(len(used))
    return merged[used], remap[f]


def decimate(vertices, faces, resolution=RESOLUTION):
    """cluster_mesh with a cell of 1/resolution of the mesh's bounding-box diagonal."""
    vertices = np.asarray(vertices, dtype=float)
    diagonal = float(np.linalg.norm(np.ptp(vertices, axis=0))) if len(vertices) else 0.0
    if diagonal == 0.0:
        return vertices, np.asarray(faces, dtype=np.int64)
    return cluster_mesh(vertices, faces, diagonal / resolution)
