"""factor.Factor: every backend solves the same SPD systems, and every backend refuses singular ones."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp

import facedrive as fd
from facedrive.factor import SOLVERS, Factor, available_solvers

BACKENDS = available_solvers()


def _spd(n=60, seed=0):
    rng = np.random.default_rng(seed)
    a = sp.random(n, n, density=0.08, random_state=rng)
    return (a @ a.T + sp.identity(n)).tocsr()


def _path_laplacian(n=6):
    return sp.diags([-np.ones(n - 1), np.r_[1, 2 * np.ones(n - 2), 1], -np.ones(n - 1)], [-1, 0, 1]).tocsr()


def test_scipy_is_always_there_and_auto_is_the_first():
    assert BACKENDS[-1] == "scipy"
    assert Factor(_spd()).backend == BACKENDS[0]
    assert set(BACKENDS) <= set(SOLVERS)


@pytest.mark.parametrize("backend", BACKENDS)
def test_backends_solve_one_and_many_right_hand_sides(backend):
    A = _spd()
    rng = np.random.default_rng(1)
    B = rng.standard_normal((60, 700))  # several blocks
    f = Factor(A, backend)
    assert f.backend == backend
    np.testing.assert_allclose(A @ f.solve(B, block_columns=64), B, atol=1e-9)
    np.testing.assert_allclose(A @ f.solve(B[:, 0]), B[:, 0], atol=1e-9)


@pytest.mark.parametrize("backend", BACKENDS)
def test_singular_and_indefinite_matrices_are_refused_quietly(backend, capfd):
    for bad in (_path_laplacian(), sp.diags([1.0, -2.0, 3.0]), sp.diags([1.0, 0.0, 1.0])):
        with pytest.raises(fd.FaceDriveError, match="^the matrix is singular"):
            Factor(bad, backend)
    captured = capfd.readouterr()
    assert "positive definite" not in captured.out  # CHOLMOD's own warning must not leak to stdout


@pytest.mark.parametrize("backend", BACKENDS)
def test_nearly_singular_matrix_is_caught_by_the_known_vector_check(backend):
    # a tiny diagonal shift makes the pivots positive, but the system is still rank deficient in float64
    A = _path_laplacian(40) + 1e-19 * sp.identity(40)
    with pytest.raises(fd.FaceDriveError, match="singular"):
        Factor(A, backend, singular_message="the system is singular")


def test_bad_arguments():
    with pytest.raises(fd.FaceDriveError, match="solver must be one of"):
        Factor(_spd(), "umfpack")
    with pytest.raises(fd.FaceDriveError, match="square"):
        Factor(sp.csr_matrix((3, 4)))
    with pytest.raises(fd.FaceDriveError, match="shape"):
        Factor(_spd()).solve(np.ones(5))
