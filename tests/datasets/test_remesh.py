"""Closed openings of a head (facedrive.datasets.remesh)."""

from __future__ import annotations

import igl
import numpy as np

from facedrive.datasets.remesh import close_holes


def test_closing_leaves_only_the_neck_open(face_model):
    skin = face_model.mesh()
    closed = close_holes(skin)
    loops = igl.boundary_loop_all(closed.triangles())
    assert len(loops) == 1
    # the neck: the lowest loop and the longest by perimeter (the mouth's inner loop has more vertices)
    neck = min(igl.boundary_loop_all(skin.triangles()), key=lambda loop: skin.vertices[loop, 1].mean())
    assert sorted(loops[0]) == sorted(neck) and len(neck) < max(len(lp) for lp in igl.boundary_loop_all(skin.triangles()))
    np.testing.assert_array_equal(closed.vertices[: skin.n_vertices], skin.vertices)
    # the caps wind like the skin: every interior edge is used once in each direction
    tris = closed.triangles()
    directed = np.concatenate([tris[:, [0, 1]], tris[:, [1, 2]], tris[:, [2, 0]]])
    assert len(np.unique(directed, axis=0)) == len(directed)
