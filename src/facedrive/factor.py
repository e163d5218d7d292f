"""The one sparse symmetric positive definite factorisation: factor once, solve many.

Every stage that solves a sparse SPD system (SSLPA's ``L + beta S^T S``, method.md
eq. 19-20, and the Laplacian-editing baseline's normal equations) goes through
:class:`Factor`. Backends, tried in this order by ``solver="auto"``:

``"cholmod"``
    CHOLMOD's supernodal Cholesky with AMD ordering, through scikit-sparse
    (``pip install "facedrive[fast]"``, which needs Debian's ``libsuitesparse-dev``). It
    uses BLAS on dense supernodes: on SSLPA's system it factored in 0.67x, 0.38x and 0.32x
    cholespy's time at 11k, 45k and 179k vertices (benchmarks/bench_factor.py). AMD was
    measured against METIS and NESDIS: at 45k and 179k METIS/NESDIS give ~25 % less fill
    but their ordering costs more than it saves (AMD 1.2 s / 6.3 s, METIS 2.0 s / 9.4 s,
    NESDIS 1.7 s / 8.3 s). At 714k METIS leaves 121M entries in the factor against AMD's
    183M, but ordering, factorisation and the 268 operator rows (:meth:`Factor.inverse_rows`)
    took 19.0 s with AMD against 24 s with METIS, whose ordering alone took 8.0 s (quiet
    machine, two threads, one run each in one process), so AMD is used at every size.
``"cholespy"``
    CHOLMOD again, but its *simplicial* (row-by-row, no BLAS) factorisation, shipped as
    a wheel, so it is always installed.
``"scipy"``
    SuperLU in symmetric mode: slower, for checking the others.

Rows of the inverse
    SSLPA's operator is ``beta`` times the rows of ``A^-1`` at the labelled vertices.
    ``Factor(A, last=idx)`` orders those unknowns last (after AMD has ordered the rest), so
    ``P A P^T = L L^T`` with ``idx`` in the trailing block. Then
    ``L^-1 P e_i`` vanishes outside that block, and
    ``A^-1[idx, :] = U (L^-T E)^T`` with ``E = [0; I]`` and ``U = L_tt^-T``, the
    trailing rows of ``L^-T E`` itself: one backward solve per row instead of a forward and
    a backward one. At 714k vertices and 268 labels this took 9.7 s (solve and product)
    against 15.7 s for full solves of the same columns.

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

from .errors import FaceDriveError, one_of, vertex_indices

__all__ = ["Factor", "SOLVERS", "available_solvers", "backend_note", "SINGULAR_MESSAGE", "FAST_ADVICE_VERTICES"]

#: Values of ``solver``: ``"auto"`` picks the first of the others that imports.
SOLVERS = ("auto", "cholmod", "cholespy", "scipy")
#: A factored solve that cannot recover a known vector to this relative accuracy is singular.
_CHECK_TOLERANCE = 1e-6
_SOLVE_BLOCK_COLUMNS = 256  # right-hand sides per solve: bounds temporary memory
SINGULAR_MESSAGE = "the matrix is singular or not positive definite"
_INVERSE_BLOCK_ROWS = 32  # rows of the inverse per backward solve: 32 measured fastest of 32..268 at 714k
#: Systems of more unknowns than this are worth the ``fast`` extra (docs/benchmarks/backends.md).
FAST_ADVICE_VERTICES = 100_000
_FAST_INSTALL = 'apt-get install libsuitesparse-dev && pip install "facedrive[fast]"'
# Measured by benchmarks/bench_backends.py (docs/benchmarks/backends.md): FaceDriver's set-up of the
# 178,726-vertex head with 268 markers with "cholmod", as a fraction of its set-up with "cholespy" (CPU seconds,
# single-threaded cholespy against CHOLMOD on two OpenBLAS threads; on a loaded machine, 0.18x in wall seconds)
_MEASURED_FAST_FRACTION = (178_726, 0.41)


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


def backend_note(backend: str, n_unknowns: int) -> str:
    """One line on which backend factored a system of ``n_unknowns`` and what the other would cost.

    Empty where there is nothing to advise (a small system, or the fast backend already ran).

    Examples
    --------
    >>> from facedrive.factor import backend_note
    >>> backend_note("cholespy", 5_000)
    ''
    >>> print(backend_note("cholespy", 180_000))  # doctest: +ELLIPSIS
    factorisation: cholespy (CHOLMOD's simplicial Cholesky, the default install); ... is faster: ...
    """
    if backend != "cholespy" or n_unknowns <= FAST_ADVICE_VERTICES:
        return ""
    size, fraction = _MEASURED_FAST_FRACTION
    return (f"factorisation: cholespy (CHOLMOD's simplicial Cholesky, the default install); for {n_unknowns:,} "
            f"unknowns the supernodal CHOLMOD of `{_FAST_INSTALL}` is faster: it set up a {size:,}-vertex head in "
            f"{fraction:.2f}x cholespy's CPU time (docs/benchmarks/backends.md)")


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
    last : (k,) int array, optional
        Unknowns to eliminate last, whose rows of ``A^-1`` :meth:`inverse_rows` then
        computes at the cost of one backward solve each (CHOLMOD only; the other
        backends accept it and solve in full).

    Attributes
    ----------
    n : int
    backend : str
        The backend that factored ``A``: ``"cholmod"``, ``"cholespy"`` or ``"scipy"``.
    ordering : str
        CHOLMOD's fill-reducing ordering (``"amd"``, with ``"+last"`` when ``last`` was
        ordered after it); ``""`` for the others.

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

    def __init__(self, A, solver: str = "auto", *, singular_message: str = SINGULAR_MESSAGE, last=None):
        one_of(solver, SOLVERS, "solver")
        A = sp.csc_matrix(A, dtype=np.float64)
        if A.shape[0] != A.shape[1] or A.shape[0] == 0:
            raise FaceDriveError(f"Factor: expected a non-empty square matrix, got shape {A.shape}")
        if not np.isfinite(A.data).all():
            raise FaceDriveError(singular_message + " (the matrix holds NaN or infinite entries)")
        self.n = A.shape[0]
        self._message = singular_message
        self._last = None if last is None else vertex_indices(last, self.n, "Factor: last", allow_empty=True)
        self._perm = None  # CHOLMOD with last: the symmetric permutation applied before factoring
        self._trailing = False  # ... and whether `last` really is the factor's trailing block
        available = available_solvers()
        if solver == "auto":
            solver = available[0]
        elif solver not in available:
            extra = "facedrive[fast] (needs libsuitesparse-dev)" if solver == "cholmod" else solver
            raise FaceDriveError(f"solver: '{solver}' is not installed (pip install {extra})")
        self.backend = solver
        self.ordering = ""
        getattr(self, f"_factor_{solver}")(A)
        self._check(A)

    # ------------------------------------------------------------------ backends

    def _factor_cholmod(self, A) -> None:
        from sksparse.cholmod import CholmodError, analyze, cholesky

        self.ordering = "amd"
        with warnings.catch_warnings():
            warnings.simplefilter("error")  # CHOLMOD's not-positive-definite warning becomes the error below
            try:
                if self._last is None or not len(self._last):
                    self._cholmod = cholesky(A, ordering_method="amd", mode="supernodal")
                    return
                # AMD orders the rest; `last` goes after it, so it forms the factor's trailing block
                fill = analyze(A, ordering_method="amd", mode="simplicial").P()  # its cheaper symbolic pass
                is_last = np.zeros(self.n, dtype=bool)
                is_last[self._last] = True
                perm = np.concatenate([fill[~is_last[fill]], self._last])
                self._cholmod = cholesky(A[perm][:, perm].tocsc(), ordering_method="natural", mode="supernodal")
            except (CholmodError, Warning) as exc:
                raise FaceDriveError(self._message) from exc
        # CHOLMOD still postorders the elimination tree; that keeps a trailing block connected through the rest
        # in place, but check rather than assume
        post = self._cholmod.P()
        self._perm = perm[post]
        k = len(self._last)
        self._trailing = bool(np.array_equal(post[self.n - k:], np.arange(self.n - k, self.n)))
        self.ordering = "amd+last"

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
        if self.backend == "cholmod" and self._perm is not None:
            out = np.empty_like(B)
            out[self._perm] = self._cholmod(B[self._perm])
            return out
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

    def inverse_rows(self, out=None, *, scale: float = 1.0, block_rows: int = _INVERSE_BLOCK_ROWS) -> np.ndarray:
        """``scale`` times the rows of ``A^-1`` at ``last``, in ``last``'s order.

        Parameters
        ----------
        out : (k, n) float array, optional
            Where to write them (float32 halves the result; the solves run in float64 either
            way, in a (k, n) float64 workspace: :meth:`inverse_rows_scratch_bytes`).
        scale : float
        block_rows : int
            Rows solved at once.

        Returns
        -------
        (k, n) array
            ``out``, or a new float64 array. ``A`` is symmetric, so these are also its columns.

        Examples
        --------
        >>> import numpy as np, scipy.sparse as sp
        >>> from facedrive.factor import Factor
        >>> A = sp.diags([[-1.0] * 4, [2.5] * 5, [-1.0] * 4], [-1, 0, 1]).tocsc()
        >>> rows = Factor(A, last=[3, 0]).inverse_rows()
        >>> bool(np.allclose(rows, np.linalg.inv(A.toarray())[[3, 0]]))
        True
        """
        if self._last is None:
            raise FaceDriveError("Factor.inverse_rows: the factor was made without last=")
        k = len(self._last)
        if out is None:
            out = np.empty((k, self.n))
        if out.shape != (k, self.n):
            raise FaceDriveError(f"Factor.inverse_rows: out must have shape {(k, self.n)}, got {out.shape}")
        if not self._trailing:  # other backends, or a postorder that moved the block: full solves
            for start in range(0, k, block_rows):
                stop = min(k, start + block_rows)
                unit = np.zeros((self.n, stop - start))
                unit[self._last[start:stop], np.arange(stop - start)] = 1.0
                out[start:stop] = scale * self.solve(unit).T
            return out
        # Z = L^-T E with E = [0; I], solved block by block; Z's trailing k x k block is U = L_tt^-T, row i of
        # Z^T vanishes past column n - k + i, and (A^-1)[last, :] = U Z^T: row block i needs Z^T's rows >= i.
        # Z^T is stored with its columns back in A's order, gathered one contiguous solved column at a time
        # (a 2-D fancy gather is 4x slower), so the product lands in A's order.
        inverse_order = np.empty(self.n, dtype=np.int64)
        inverse_order[self._perm] = np.arange(self.n)
        Zt = np.empty((k, self.n))
        for start in range(0, k, block_rows):
            stop = min(k, start + block_rows)
            unit = np.zeros((self.n, stop - start), order="F")
            unit[self.n - k + np.arange(start, stop), np.arange(stop - start)] = 1.0
            solved = self._cholmod.solve_Lt(unit, use_LDLt_decomposition=False)
            for row, column in zip(range(start, stop), solved.T, strict=True):
                np.take(column, inverse_order, out=Zt[row])
        del unit, solved
        U = scale * Zt[:, self._perm[self.n - k:]].T
        for start in range(0, k, block_rows):
            stop = min(k, start + block_rows)
            out[start:stop] = U[start:stop, start:] @ Zt[start:]
        return out

    def inverse_rows_scratch_bytes(self, *, block_rows: int = _INVERSE_BLOCK_ROWS) -> int:
        """Bytes :meth:`inverse_rows` allocates besides its ``out``."""
        k = 0 if self._last is None else len(self._last)
        return k * self.n * 8 + 3 * min(k, block_rows) * self.n * 8  # Z, unit columns, their solve, a product

    def __repr__(self) -> str:
        ordering = f", ordering={self.ordering!r}" if self.ordering else ""
        return f"Factor(n={self.n}, backend={self.backend!r}{ordering})"
