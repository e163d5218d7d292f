"""Every driver takes SurfacePoints: RBF and soft Laplacian use the weight rows exactly,
biharmonic, ARAP and hard Laplacian constrain each point's largest-weight corner."""

from __future__ import annotations

import numpy as np
import pytest

import facedrive as fd
from facedrive.baselines import BASELINES

FACES = np.array([0, 5, 9, 14, 20, 26, 30, 35, 38, 41])
EXACT = {"rbf": 1e-8, "rbf-tps": 1e-8}  # interpolate at the points themselves
CORNER = ("biharmonic", "arap")  # vertex constraints only


def _points(grid, seed=0):
    w = np.random.default_rng(seed).dirichlet(np.ones(4), size=len(FACES))
    return fd.SurfacePoints(FACES, w)


@pytest.mark.parametrize("name", sorted(BASELINES) + ["sslpa-ltsa", "sslpa-lle"])
def test_every_driver_takes_surface_points_and_reproduces_the_source(name, grid):
    pts = _points(grid)
    drv = fd.make_driver(name, grid, pts)
    tol = 1e-4 if name == "arap" else 1e-9
    np.testing.assert_allclose(drv.drive(pts.positions(grid)), grid.vertices, atol=tol)
    shift = np.array([0.2, -0.1, 0.3])
    np.testing.assert_allclose(drv.drive(pts.positions(grid) + shift), grid.vertices + shift, atol=tol)


@pytest.mark.parametrize("name", sorted(EXACT))
def test_rbf_interpolates_at_the_surface_points_themselves(name, grid):
    # RBF ignores connectivity: the points as extra vertex markers must give the same field,
    # and the field there must equal the markers' targets
    pts = _points(grid, 1)
    target = pts.positions(grid) + 0.05 * np.random.default_rng(2).standard_normal((len(FACES), 3))
    X = fd.make_driver(name, grid, pts).drive(target)
    extended = fd.Mesh(np.concatenate([grid.vertices, pts.positions(grid)]), grid.faces)
    at_points = np.arange(grid.n_vertices, extended.n_vertices)
    Y = fd.make_driver(name, extended, at_points).drive(target)
    np.testing.assert_allclose(Y[at_points], target, atol=EXACT[name])
    np.testing.assert_allclose(X, Y[: grid.n_vertices], atol=EXACT[name])


@pytest.mark.parametrize("name", CORNER)
def test_vertex_only_methods_move_the_largest_weight_corner_by_the_marker_displacement(name, grid):
    pts = _points(grid, 3)
    disp = 0.05 * np.random.default_rng(4).standard_normal((len(FACES), 3))
    X = fd.make_driver(name, grid, pts).drive(pts.positions(grid) + disp)
    corner = pts.nearest_vertices(grid)
    np.testing.assert_allclose(X[corner], grid.vertices[corner] + disp, atol=1e-4 if name == "arap" else 1e-9)


def test_soft_laplacian_pulls_the_surface_points_with_its_weight(grid):
    pts = _points(grid, 5)
    target = pts.positions(grid) + 0.05 * np.random.default_rng(6).standard_normal((len(FACES), 3))
    gaps = [np.abs(pts.positions(grid, fd.make_driver("laplacian", grid, pts, weight=w).drive(target)) - target).max()
            for w in (1.0, 1e4)]
    assert gaps[1] < gaps[0] and gaps[1] < 1e-3


def test_make_driver_accepts_a_vertices_faces_tuple(grid):
    mk = np.array([0, 9, 20, 33, 47, 55])
    by_tuple = fd.make_driver("sslpa-ltsa", (grid.vertices, grid.faces), mk)
    by_mesh = fd.make_driver("sslpa-ltsa", grid, mk)
    y = grid.vertices[mk] + 0.1
    np.testing.assert_allclose(by_tuple.drive(y), by_mesh.drive(y))
    with pytest.raises(fd.FaceDriveError, match="method must be one of"):
        fd.make_driver("pca", grid, mk)


@pytest.mark.parametrize("name, params, message", [
    ("laplacian", dict(weight="heavy"), "laplacian: weight must be a number"),
    ("laplacian", dict(laplacian="cot"), "laplacian: laplacian must be one of"),
    ("rbf", dict(kernel="gauss"), "rbf: kernel must be one of"),
    ("biharmonic", dict(k=True), "biharmonic: k must be an integer"),
    ("arap", dict(max_iter=2.0), "arap: max_iter must be an integer"),
])
def test_baseline_arguments_raise_face_drive_errors_naming_the_driver(grid, name, params, message):
    with pytest.raises(fd.FaceDriveError, match=message):
        fd.make_driver(name, grid, np.array([0, 9, 20, 33, 47, 55]), **params)
