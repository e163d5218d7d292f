"""SurfacePoints: validation, the weight matrix S, and SSLPA driven by markers on surface points."""

from __future__ import annotations

import numpy as np
import pytest

import facedrive as fd
from facedrive.surface_points import SurfacePoints, constraint_matrix

from tests.helpers import quad_grid


def _random_points(mesh, m, seed=0, corners=4):
    rng = np.random.default_rng(seed)
    faces = rng.choice(len(mesh.faces), size=m, replace=False)
    w = rng.dirichlet(np.ones(corners), size=m)
    return SurfacePoints(faces, w)


def test_one_hot_weights_select_the_vertex(grid):
    mk = np.array([3, 17, 40, 50])
    pts = SurfacePoints.from_vertices(mk, grid)
    np.testing.assert_array_equal(pts.nearest_vertices(grid), mk)
    np.testing.assert_array_equal(constraint_matrix(pts, grid)[0].toarray(), constraint_matrix(mk, grid)[0].toarray())


def test_matrix_rows_are_the_weights_at_the_corners(grid):
    pts = _random_points(grid, 5)
    S = pts.matrix(grid)
    assert S.shape == (5, grid.n_vertices)
    np.testing.assert_allclose(np.asarray(S.sum(axis=1)).ravel(), 1.0)
    expected = np.einsum("mk,mkc->mc", pts.weights, grid.vertices[grid.faces[pts.faces]])
    np.testing.assert_allclose(pts.positions(grid), expected)
    batch = np.stack([grid.vertices, grid.vertices + 1.0])
    np.testing.assert_allclose(pts.positions(grid, batch), np.stack([expected, expected + 1.0]))


@pytest.mark.parametrize("faces,weights,message", [
    ([0], [[0.5, 0.6, 0, 0]], "sum to"),
    ([0], [[1.2, -0.2, 0, 0]], "negative"),
    ([0], [[np.nan, 1, 0, 0]], "non-finite"),
    ([0.5], [[1, 0, 0, 0]], "integer"),
    ([0, 1], [[1, 0, 0, 0]], "shape"),
    ([0], [[1j, 0, 0, 0]], "real"),
])
def test_bad_points_are_refused(faces, weights, message):
    with pytest.raises(fd.FaceDriveError, match=message):
        SurfacePoints(faces, weights)


def test_points_are_checked_against_the_mesh(grid, trigrid):
    with pytest.raises(fd.FaceDriveError, match="outside the mesh"):
        SurfacePoints([len(grid.faces)], [[1, 0, 0, 0]]).matrix(grid)
    with pytest.raises(fd.FaceDriveError, match="corners"):
        SurfacePoints([0], [[0.5, 0, 0, 0.5]]).matrix(trigrid)  # a triangle has no fourth corner
    with pytest.raises(fd.FaceDriveError, match="outside the mesh"):
        fd.FaceDriver(grid, SurfacePoints([10_000], [[1, 0, 0, 0]]))


@pytest.mark.parametrize("beta", [10.0, np.inf])
@pytest.mark.parametrize("formulation", ["displacement", "absolute"])
def test_one_hot_surface_points_equal_vertex_markers(grid, beta, formulation):
    mk = np.random.default_rng(3).choice(grid.n_vertices, 14, replace=False)
    y = grid.vertices[mk] + 0.05 * np.random.default_rng(4).standard_normal((14, 3))
    by_vertex = fd.FaceDriver(grid, mk, beta=beta, formulation=formulation)
    by_point = fd.FaceDriver(grid, SurfacePoints.from_vertices(mk, grid), beta=beta, formulation=formulation)
    np.testing.assert_allclose(by_point.drive(y), by_vertex.drive(y), atol=1e-10)
    assert "surface points" in repr(by_point)


@pytest.mark.parametrize("method,dim", [("ltsa", 2), ("lle", 2), ("ltsa", 1)])
def test_hard_surface_points_meet_their_markers(grid, method, dim):
    pts = _random_points(grid, 12, seed=1)
    target = pts.positions(grid) + 0.05 * np.random.default_rng(2).standard_normal((12, 3))
    drv = fd.FaceDriver(grid, pts, beta=np.inf, method=method, dim=dim)
    X = drv.drive(target)
    np.testing.assert_allclose(pts.positions(grid, X), target, atol=1e-9)


def test_soft_surface_points_are_pulled_to_their_markers(grid):
    pts = _random_points(grid, 12, seed=5)
    target = pts.positions(grid) + 0.1 * np.random.default_rng(6).standard_normal((12, 3))
    gaps = [np.abs(pts.positions(grid, fd.FaceDriver(grid, pts, beta=b).drive(target)) - target).max()
            for b in (1.0, 100.0, 1e4)]
    assert gaps[0] > gaps[1] > gaps[2]
    assert gaps[2] < 1e-3


@pytest.mark.parametrize("beta", [10.0, np.inf])
def test_surface_points_are_translation_invariant_and_reproduce_the_source(grid, beta):
    pts = _random_points(grid, 12, seed=7)
    drv = fd.FaceDriver(grid, pts, beta=beta)
    y = pts.positions(grid) + 0.05 * np.random.default_rng(8).standard_normal((12, 3))
    shift = np.array([0.3, -1.2, 2.5])
    np.testing.assert_allclose(drv.drive(y + shift), drv.drive(y) + shift, atol=1e-9)
    np.testing.assert_allclose(drv.drive(pts.positions(grid)), grid.vertices, atol=1e-10)


@pytest.mark.parametrize("beta", [10.0, np.inf])
@pytest.mark.parametrize("operator", [True, False])
def test_missing_surface_points_equal_a_driver_built_without_them(grid, beta, operator):
    pts = _random_points(grid, 12, seed=9)
    y = pts.positions(grid) + 0.05 * np.random.default_rng(10).standard_normal((12, 3))
    gone = np.array([2, 7])
    keep = np.setdiff1d(np.arange(12), gone)
    reduced = fd.FaceDriver(grid, SurfacePoints(pts.faces[keep], pts.weights[keep]), beta=beta)
    full = fd.FaceDriver(grid, pts, beta=beta, operator=operator)
    holes = y.copy()
    holes[gone] = np.nan
    np.testing.assert_allclose(full.drive(holes, missing="solve"), reduced.drive(y[keep]), atol=1e-9)


def test_anchors_work_with_surface_points(grid):
    pts = _random_points(grid, 10, seed=11)
    anchors = np.array([0, grid.n_vertices - 1])
    drv = fd.FaceDriver(grid, pts, anchors=anchors, beta=np.inf)
    X = drv.drive(pts.positions(grid) + 0.1)
    np.testing.assert_allclose(X[anchors], grid.vertices[anchors], atol=1e-10)
    K, b = drv.affine_operator()
    y = pts.positions(grid) - 0.05
    np.testing.assert_allclose(K @ y + b, drv.drive(y), atol=1e-10)


def test_surface_points_on_the_ict_face(face_model):
    mesh = face_model.mesh()
    rng = np.random.default_rng(0)
    faces = rng.choice(len(mesh.faces), 150, replace=False)
    k = (mesh.faces[faces] >= 0).sum(axis=1)
    w = rng.dirichlet(np.ones(4), size=150) * (np.arange(4)[None] < k[:, None])
    pts = SurfacePoints(faces, w / w.sum(axis=1, keepdims=True))
    drv = fd.FaceDriver(mesh, pts, beta=np.inf)
    target = pts.positions(mesh) + 0.1
    np.testing.assert_allclose(pts.positions(mesh, drv.drive(target)), target, atol=1e-8)


def test_quad_grid_helper_is_a_quad_mesh():
    assert quad_grid().faces.shape[1] == 4
