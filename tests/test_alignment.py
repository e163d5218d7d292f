"""The local matrices and the global alignment matrix against references built from the equations."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp

import facedrive as fd
from facedrive.local_matrices import lle_patch_matrices, ltsa_patch_matrices

from tests.helpers import quad_grid, tri_grid


def _dense_reference(x, patches, method, dim=2, reg=1e-3):
    """sum_i S_i L_i S_i^T (eq. 13-14) with each L_i written straight from eq. 23-24 / 30."""
    n = len(x)
    L = np.zeros((n, n))
    for patch in patches:
        xi = x[patch]
        size = len(patch)
        if size < 2:
            continue
        if method == "lle":
            diffs = xi[0] - xi[1:]
            G = diffs @ diffs.T  # eq. 22
            G = G + reg * np.trace(G) * np.eye(size - 1)
            w = np.linalg.solve(G, np.ones(size - 1))
            w = w / w.sum()  # eq. 23
            v = np.concatenate([[1.0], -w])
            Li = np.outer(v, v)  # eq. 24
        else:
            H = np.eye(size) - np.ones((size, size)) / size
            u, s, vt = np.linalg.svd((xi.T @ H))  # right singular vectors of X_i H
            U = vt[:dim].T
            Li = H @ (np.eye(size) - U @ U.T) @ (np.eye(size) - U @ U.T).T @ H  # eq. 30, first form
        L[np.ix_(patch, patch)] += Li
    return L


@pytest.mark.parametrize("make_mesh", [quad_grid, tri_grid])
@pytest.mark.parametrize("kind", ["one-ring", "face-ring", "k-ring"])
@pytest.mark.parametrize("method,dim", [("lle", 2), ("ltsa", 1), ("ltsa", 2), ("ltsa", 3)])
def test_sparse_assembly_equals_dense_reference(make_mesh, kind, method, dim):
    mesh = make_mesh()
    P = fd.make_patches(mesh, kind=kind)
    L = fd.alignment_matrix(mesh.vertices, P, method=method, dim=dim)
    assert sp.issparse(L) and L.format == "csr"
    ref = _dense_reference(mesh.vertices, list(P), method, dim)
    np.testing.assert_allclose(L.toarray(), ref, atol=1e-10)
    np.testing.assert_allclose(L.toarray(), L.toarray().T, atol=1e-12)


def test_alignment_matrix_accepts_kind_and_list_of_arrays(grid):
    P = fd.make_patches(grid, kind="face-ring")
    from_kind = fd.alignment_matrix(grid, "face-ring", method="ltsa")
    from_list = fd.alignment_matrix(grid.vertices, [np.asarray(p) for p in P], method="ltsa")
    np.testing.assert_allclose(from_kind.toarray(), from_list.toarray())


def _sklearn_ltsa_matrix(x, n_neighbors, dim, monkeypatch):
    """scikit-learn's own LTSA alignment matrix M, captured where it hands M to its eigensolver."""
    import sklearn.manifold._locally_linear as skl

    captured = {}

    class Captured(Exception):
        pass

    def grab(M, *args, **kwargs):
        captured["M"] = M
        raise Captured

    monkeypatch.setattr(skl, "null_space", grab)
    with pytest.raises(Captured):
        skl.locally_linear_embedding(x, n_neighbors=n_neighbors, n_components=dim, method="ltsa", eigen_solver="dense")
    return np.asarray(captured["M"])


@pytest.mark.parametrize("dim", [1, 2, 3])
def test_ltsa_equals_scikit_learn(dim, monkeypatch):
    from sklearn.neighbors import NearestNeighbors

    rng = np.random.default_rng(1)
    x = rng.standard_normal((60, 3)) * [1.0, 0.7, 0.2]
    n_neighbors = 7
    # the neighbourhoods scikit-learn uses: the k nearest points, the point itself excluded
    neighbours = NearestNeighbors(n_neighbors=n_neighbors + 1).fit(x).kneighbors(x, return_distance=False)[:, 1:]
    M = _sklearn_ltsa_matrix(x, n_neighbors, dim, monkeypatch)
    L = fd.alignment_matrix(x, [nb for nb in neighbours], method="ltsa", dim=dim)
    np.testing.assert_allclose(L.toarray(), M, atol=1e-10)


def test_lle_equals_scikit_learn_barycenter_weights(grid):
    from sklearn.manifold._locally_linear import barycenter_weights

    P = fd.make_patches(grid, kind="face-ring")
    x = grid.vertices
    n = len(x)
    W = np.zeros((n, n))
    for i, patch in enumerate(P):
        nb = patch[1:]
        W[i, nb] = barycenter_weights(x[i : i + 1], x, nb[None], reg=1e-3)[0]
    ref = (np.eye(n) - W).T @ (np.eye(n) - W)
    L = fd.alignment_matrix(x, P, method="lle", reg=1e-3)
    np.testing.assert_allclose(L.toarray(), ref, atol=1e-10)


def test_null_space_constants_and_affine(grid):
    x = grid.vertices
    ones = np.ones(len(x))
    for method, dim in [("lle", 2), ("ltsa", 2), ("ltsa", 3)]:
        L = fd.alignment_matrix(grid, "face-ring", method=method, dim=dim)
        np.testing.assert_allclose(L @ ones, 0, atol=1e-10)
    L3 = fd.alignment_matrix(grid, "face-ring", method="ltsa", dim=3)
    np.testing.assert_allclose(L3 @ x, 0, atol=1e-10)  # every affine function of the source is free


def test_degenerate_patches_never_produce_nan():
    coincident = np.zeros((4, 3, 3))  # patches whose points all coincide
    collinear = np.stack([np.outer(np.arange(5.0), [1, 2, 3])] * 2)
    for coords in (coincident, collinear):
        assert np.isfinite(lle_patch_matrices(coords)).all()
        for dim in (1, 2, 3):
            Li = ltsa_patch_matrices(coords, dim=dim)
            assert np.isfinite(Li).all()
            eig = np.linalg.eigvalsh(Li)
            assert eig.min() > -1e-10  # still positive semi-definite


def test_isolated_vertex_and_coincident_vertices_in_a_mesh():
    verts = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [0, 0, 0], [5, 5, 5.0]])  # 4 coincides with 0; 5 isolated
    faces = np.array([[0, 1, 2, -1], [0, 2, 3, -1], [4, 1, 2, -1]])
    mesh = fd.Mesh(verts, faces)
    for method in ("lle", "ltsa"):
        L = fd.alignment_matrix(mesh, "face-ring", method=method)
        assert np.isfinite(L.data).all()
        assert L[5].nnz == 0  # the isolated vertex takes part in no patch


def test_bad_method_and_dim(grid):
    with pytest.raises(fd.FaceDriveError, match="method"):
        fd.alignment_matrix(grid, "face-ring", method="isomap")
    with pytest.raises(fd.FaceDriveError, match="dim"):
        fd.alignment_matrix(grid, "face-ring", method="ltsa", dim=4)
    with pytest.raises(fd.FaceDriveError, match="patches"):
        fd.alignment_matrix(grid.vertices, [[0, 1, 999]], method="ltsa")


@pytest.mark.parametrize("dim", [1, 2, 3])
def test_closed_form_tangent_metric_matches_eigh(dim):
    from facedrive.local_matrices import _tangent_metric

    rng = np.random.default_rng(7)
    pts = [rng.standard_normal((9, 3)) * [1.0, 0.6, 0.05]]  # a curved, nearly flat patch
    pts.append(np.stack([np.cos(np.arange(8)), np.sin(np.arange(8)), 0.01 * rng.standard_normal(8)], 1))  # isotropic
    pts.append(np.outer(np.arange(6.0), [1.0, 2.0, 0.5]))  # collinear
    pts.append(np.zeros((5, 3)))  # coincident
    pts.append(rng.standard_normal((7, 3)))  # full rank, no preferred plane
    for p in pts:
        c = p - p.mean(axis=0)
        cov = (c.T @ c)[None]
        lam, vec = np.linalg.eigh(cov[0])
        lam, vec = lam[::-1][:dim], vec[:, ::-1][:, :dim]
        keep = lam > 1e-12 * max(lam[0], 1e-300)
        ref = (vec[:, keep] / lam[keep]) @ vec[:, keep].T
        got = _tangent_metric(cov, dim)[0]
        # compare the projectors c M c^T, which is what enters L
        np.testing.assert_allclose(c @ got @ c.T, c @ ref @ c.T, atol=1e-9)
