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


@pytest.mark.parametrize("solver", available_solvers())
def test_inverse_rows_are_the_rows_of_the_inverse_at_last(solver):
    A = _spd()
    n = A.shape[0]
    last = np.array([n - 1, 3, 7, 0, 12])  # out of order, first and last unknowns included
    f = Factor(A, solver, last=last)
    dense = np.linalg.inv(A.toarray())
    np.testing.assert_allclose(f.inverse_rows(scale=2.5), 2.5 * dense[last], rtol=1e-9, atol=1e-12)
    single = f.inverse_rows(np.empty((len(last), n), dtype=np.float32), block_rows=2)
    assert single.dtype == np.float32
    np.testing.assert_allclose(single, dense[last], rtol=1e-6, atol=1e-7)
    b = np.arange(n * 2.0).reshape(-1, 2)  # ordinary solves still work on the reordered factor
    np.testing.assert_allclose(f.solve(b), np.linalg.solve(A.toarray(), b), rtol=1e-9, atol=1e-9)
    if solver == "cholmod":
        assert f.ordering == "amd+last" and f._trailing  # the backward-solve path ran, not the fallback


@pytest.mark.skipif("cholmod" not in available_solvers(), reason="scikit-sparse (CHOLMOD) is not installed")
def test_inverse_rows_fall_back_to_full_solves_when_last_is_not_the_trailing_block():
    # a postorder of the elimination tree that moved `last` out of the trailing block (a forest of disconnected
    # blocks could) must not give wrong rows; force that case and compare with the backward-solve path
    block = _spd()
    A = sp.block_diag([block, block]).tocsc()
    last = np.array([2, block.shape[0] + 5])
    fast = Factor(A, "cholmod", last=last)
    slow = Factor(A, "cholmod", last=last)
    slow._trailing = False
    dense = np.linalg.inv(A.toarray())[last]
    np.testing.assert_allclose(fast.inverse_rows(), dense, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(slow.inverse_rows(), dense, rtol=1e-9, atol=1e-12)


def test_inverse_rows_needs_last_and_a_right_sized_out():
    with pytest.raises(fd.FaceDriveError, match="without last"):
        Factor(_spd()).inverse_rows()
    with pytest.raises(fd.FaceDriveError, match="out must have shape"):
        Factor(_spd(), last=[1]).inverse_rows(np.empty((2, 3)))
    with pytest.raises(fd.FaceDriveError, match="last: vertex 1 is listed more than once"):
        Factor(_spd(), last=[1, 1])


@pytest.mark.skipif("cholmod" not in available_solvers(), reason="scikit-sparse (CHOLMOD) is not installed")
def test_cholmod_orders_with_amd_and_reports_it():
    A = _spd()
    assert Factor(A, "cholmod").ordering == "amd" and "amd" in repr(Factor(A, "cholmod"))
    assert Factor(A, "scipy").ordering == ""


def test_the_backend_note_advises_the_fast_extra_only_where_it_pays():
    from facedrive.factor import FAST_ADVICE_VERTICES, backend_note

    big = FAST_ADVICE_VERTICES + 1
    assert "facedrive[fast]" in backend_note("cholespy", big) and f"{big:,}" in backend_note("cholespy", big)
    assert backend_note("cholespy", FAST_ADVICE_VERTICES) == ""
    assert backend_note("cholmod", big) == "" and backend_note("scipy", big) == ""
