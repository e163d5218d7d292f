"""The one sparse symmetric positive definite factorisation: factor once, solve many.

Every stage that solves a sparse SPD system (SSLPA's ``L + beta S^T S``, method.md
eq. 19-20, and the Laplacian-editing baseline's normal equations) goes through
:class:`Factor`. Backends, tried in this order by ``solver="auto"``:

``"cholmod"``
    CHOLMOD's supernodal Cholesky with a fill-reducing AMD ordering, through
    scikit-sparse (``pip install "facedrive[fast]"``, which needs Debian's
    ``libsuitesparse-dev``). It uses BLAS on dense supernodes: on SSLPA's system it
    factored in 0.67x, 0.38x and 0.32x cholespy's time at 11k, 45k and 179k vertices
    (benchmarks/bench_factor.py). AMD was measured against METIS, NESDIS and CHOLMOD's
    default choice at 45k and 179k: METIS/NESDIS give ~25 % less fill but their ordering
    costs more than it saves (AMD 1.2 s / 6.3 s, METIS 2.0 s / 9.4 s, NESDIS 1.7 s / 8.3 s).
``"cholespy"``
    CHOLMOD again, but its *simplicial* (row-by-row, no BLAS) factorisation, shipped as
    a wheel, so it is always installed.
``"scipy"``
    SuperLU in symmetric mode: slower, for checking the others.

A singular or indefinite matrix is refused with one :class:`FaceDriveError`, whichever
backend ran: CHOLMOD's own "not positive definite" report is caught (its C-level message
never reaches stdout), and because round-off can let a rank-deficient matrix through with
tiny pivots, every factor is checked by solving for a known vector and comparing.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
import warnings

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from .errors import FaceDriveError, one_of

__all__ = ["Factor", "SOLVERS", "available_solvers", "SINGULAR_MESSAGE"]

#: Values of ``solver``: ``"auto"`` picks the first of the others that imports.
SOLVERS = ("auto", "cholmod", "cholespy", "scipy")
#: A factored solve that cannot recover a known vector to this relative accuracy is singular.
_CHECK_TOLERANCE = 1e-6
_SOLVE_BLOCK_COLUMNS = 256  # right-hand sides per solve: bounds temporary memory
SINGULAR_MESSAGE = "the matrix is singular or not positive definite"


def available_solvers() -> tuple[str, ...]:
    """The backends that import on this machine, fastest first.

    Examples
    --------
    >>> from facedrive.factor import available_solvers
    >>> "scipy" in available_solvers()
    True
    """
    found = []
    for name, module in (("cholmod", "sksparse.cholmod"), ("cholespy", "cholespy")):
        try:
            __import__(module)
        except ImportError:
            continue
        found.append(name)
    return (*found, "scipy")


@contextlib.contextmanager
def _captured_stdout():
    """Redirect the process's file descriptor 1 (where CHOLMOD's C code prints) while factoring."""
    try:
        fd = os.dup(1)
    except OSError:  # no stdout at all: nothing can leak
        yield
        return
    with tempfile.TemporaryFile() as sink:
        try:
            import sys

            sys.stdout.flush()
        except (AttributeError, ValueError):
            pass
        os.dup2(sink.fileno(), 1)
        try:
            yield
        finally:
            os.dup2(fd, 1)
            os.close(fd)


class Factor:
    """A sparse SPD matrix factored once; :meth:`solve` then takes any number of right-hand sides.

    Parameters
    ----------
    A : (n, n) sparse matrix
        Symmetric positive definite.
    solver : {"auto", "cholmod", "cholespy", "scipy"}
        Backend; ``"auto"`` takes the first of ``available_solvers()``.
    singular_message : str
        The message of the :class:`FaceDriveError` raised when ``A`` is singular or
        indefinite (callers say what that means for their system).

    Attributes
    ----------
    n : int
    backend : str
        The backend that factored ``A``: ``"cholmod"``, ``"cholespy"`` or ``"scipy"``.

    Examples
    --------
    >>> import numpy as np, scipy.sparse as sp
    >>> from facedrive.factor import Factor
    >>> A = sp.diags([[-1.0] * 3, [2.5] * 4, [-1.0] * 3], [-1, 0, 1])
    >>> f = Factor(A)
    >>> x = f.solve(np.ones((4, 2)))
    >>> bool(np.allclose(A @ x, 1.0))
    True
    >>> Factor(sp.diags([1.0, 0.0]), singular_message="no")
    Traceback (most recent call last):
    ...
    facedrive.errors.FaceDriveError: no
    """

    def __init__(self, A, solver: str = "auto", *, singular_message: str = SINGULAR_MESSAGE):
        one_of(solver, SOLVERS, "solver")
        A = sp.csc_matrix(A, dtype=np.float64)
        if A.shape[0] != A.shape[1] or A.shape[0] == 0:
            raise FaceDriveError(f"Factor: expected a non-empty square matrix, got shape {A.shape}")
        if not np.isfinite(A.data).all():
            raise FaceDriveError(singular_message + " (the matrix holds NaN or infinite entries)")
        self.n = A.shape[0]
        self._message = singular_message
        available = available_solvers()
        if solver == "auto":
            solver = available[0]
        elif solver not in available:
            extra = "facedrive[fast] (needs libsuitesparse-dev)" if solver == "cholmod" else solver
            raise FaceDriveError(f"solver: '{solver}' is not installed (pip install {extra})")
        self.backend = solver
        getattr(self, f"_factor_{solver}")(A)
        self._check(A)

    # ------------------------------------------------------------------ backends

    def _factor_cholmod(self, A) -> None:
        from sksparse.cholmod import CholmodError, cholesky

        with warnings.catch_warnings():
            warnings.simplefilter("error")  # CHOLMOD's not-positive-definite warning becomes the error below
            try:
                self._cholmod = cholesky(A, ordering_method="amd", mode="supernodal")
            except (CholmodError, Warning) as exc:
                raise FaceDriveError(self._message) from exc

    def _factor_cholespy(self, A) -> None:
        import cholespy

        coo = A.tocoo()
        with _captured_stdout():
            try:
                self._cholespy = cholespy.CholeskySolverD(
                    self.n, coo.row.astype(np.int32), coo.col.astype(np.int32), coo.data, cholespy.MatrixType.COO
                )
            except ValueError as exc:  # cholespy's word for a matrix that is not positive definite
                raise FaceDriveError(self._message) from exc

    def _factor_scipy(self, A) -> None:
        try:
            self._lu = spla.splu(A, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0,
                                 options={"SymmetricMode": True})
        except RuntimeError as exc:
            raise FaceDriveError(self._message) from exc
        # with symmetric diagonal pivoting U's diagonal holds the LDL^T pivots: all positive iff A is definite
        if not (self._lu.U.diagonal() > 0).all():
            raise FaceDriveError(self._message)

    def _solve_block(self, B: np.ndarray) -> np.ndarray:
        if self.backend == "cholmod":
            return self._cholmod(B)
        if self.backend == "cholespy":
            out = np.empty_like(B)
            self._cholespy.solve(B, out)
            return out
        return self._lu.solve(B)

    def _check(self, A) -> None:
        # Round-off can factor a rank-deficient matrix with tiny pivots; solving for a known
        # vector amplifies its null-space component to O(1), so this one solve catches it.
        known = np.random.default_rng(0).uniform(1.0, 2.0, self.n)
        with np.errstate(all="ignore"):
            got = self.solve(A @ known)
            error = np.max(np.abs(got - known)) / np.max(np.abs(known))
        if not error <= _CHECK_TOLERANCE:
            raise FaceDriveError(self._message)

    # ------------------------------------------------------------------ solving

    def solve(self, B, *, block_columns: int = _SOLVE_BLOCK_COLUMNS) -> np.ndarray:
        """Solve ``A X = B``.

        Parameters
        ----------
        B : (n,) or (n, r) array
        block_columns : int
            Right-hand sides solved at once; bounds the temporary memory to
            ``n * block_columns`` floats besides the result.

        Returns
        -------
        (n,) or (n, r) float64 array
        """
        B = np.asarray(B, dtype=np.float64)
        if B.shape[:1] != (self.n,) or B.ndim not in (1, 2):
            raise FaceDriveError(f"Factor.solve: expected shape ({self.n},) or ({self.n}, r), got {B.shape}")
        if B.ndim == 1:
            return self._solve_block(np.ascontiguousarray(B[:, None]))[:, 0]
        out = np.empty_like(B)
        for start in range(0, B.shape[1], block_columns):
            stop = min(start + block_columns, B.shape[1])
            out[:, start:stop] = self._solve_block(np.ascontiguousarray(B[:, start:stop]))
        return out

    def __repr__(self) -> str:
        return f"Factor(n={self.n}, backend={self.backend!r})"
