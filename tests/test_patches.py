from __future__ import annotations

import numpy as np
import pytest

import facedrive as fd

from tests.helpers import quad_grid


def test_one_ring_and_face_ring_on_a_regular_quad_grid():
    mesh = quad_grid(5, 5, bump=0.0)
    centre = 12  # interior vertex of the 5 x 5 grid
    one = fd.make_patches(mesh, kind="one-ring")[centre]
    ring = fd.make_patches(mesh, kind="face-ring")[centre]
    assert one[0] == centre and ring[0] == centre
    assert sorted(one[1:]) == [7, 11, 13, 17]  # edge neighbours: 4
    assert sorted(ring[1:]) == [6, 7, 8, 11, 13, 16, 17, 18]  # polygon neighbours: 8


def test_k_ring_grows_with_k():
    mesh = quad_grid(9, 9, bump=0.0)
    centre = 40
    two = fd.make_patches(mesh, kind="k-ring", k=2)[centre]
    three = fd.make_patches(mesh, kind="k-ring", k=3)[centre]
    assert len(two) == 1 + 12  # the L1 ball of radius 2 on a grid
    assert len(three) == 1 + 24
    assert set(two) < set(three)


def test_groups_cover_every_patch_once(grid):
    P = fd.make_patches(grid, kind="face-ring")
    seen = np.concatenate([idx[:, 0] for _, idx in P.groups()])
    assert sorted(seen) == list(range(grid.n_vertices))
    assert (P.centres == np.arange(grid.n_vertices)).all()


def test_face_ring_on_the_ict_skin(face_model):
    P = fd.make_patches(face_model.mesh(), kind="face-ring")
    assert len(P) == 11248
    assert P.sizes.min() >= 4  # the skin is one surface, no isolated vertex


def test_bad_kind_and_k(grid):
    with pytest.raises(fd.FaceDriveError, match="kind"):
        fd.make_patches(grid, kind="knn")
    with pytest.raises(fd.FaceDriveError, match="k"):
        fd.make_patches(grid, kind="k-ring", k=1)
    with pytest.raises(fd.FaceDriveError, match="faces"):
        fd.make_patches(grid.vertices)
