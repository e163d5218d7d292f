"""Closed openings of a head (facedrive.datasets.remesh)."""

from __future__ import annotations

import igl
import numpy as np

from facedrive.datasets.remesh import close_holes


def test_closing_leaves_only_the_neck_open(face_model):
    skin = face_model.mesh()
    closed = close_holes(skin)
    loops = igl.boundary_loop_all(closed.triangles())
    assert len(loops) == 1 and len(loops[0]) == max(len(loop) for loop in igl.boundary_loop_all(skin.triangles()))
    np.testing.assert_array_equal(closed.vertices[: skin.n_vertices], skin.vertices)
    # the caps wind like the skin: every interior edge is used once in each direction
    tris = closed.triangles()
    directed = np.concatenate([tris[:, [0, 1]], tris[:, [1, 2]], tris[:, [2, 0]]])
    assert len(np.unique(directed, axis=0)) == len(directed)
