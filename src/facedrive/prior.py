"""A learned prior in the driver: example deformations plus SSLPA for what they do not explain.

A driven displacement is split into a part in the PCA subspace of the training
displacements and a smooth remainder (the MAP estimate of ``d = U a + s`` with a Gaussian
prior on the coefficients ``a`` and the driver's own energy on the remainder ``s``):

    a* = argmin_a  lambda sum_k a_k^2 / sigma_k^2 + e(a)^T W e(a),   e(a) = y - U_l a
    d  = K y + (U - K U_l) a*

``y`` are the marker displacements, ``K`` (N x m) the driver's operator
(:meth:`facedrive.FaceDriver.affine_operator`), ``U_l`` the basis at the markers and ``W``
how hard the driver finds a marker mismatch to absorb: the energy of the driver's best
interpolation of ``e``. For SSLPA with soft labels (eq. 16) it is ``beta (I - K_ll)``; for
hard labels ``K^T L K``. The remainder ``e(a*)`` is interpolated by the driver itself
(``K e``), so what the subspace cannot explain falls back to SSLPA.

Use it as ``FaceDriver(mesh, markers, prior=training)``. ``a*`` is linear in ``y``, so the
prior is one fixed affine map: ``a* = H y`` with a small
(r x 3m) gain and a (r x 3N) correction basis ``V = U - K U_l``, computed once. A frame
costs the driver's own product plus one rank-r product.

The one weight lambda is chosen by k-fold cross-validation over the training shapes only
(basis from the other folds, error over all vertices of the held-out shapes); the grid
includes ``lambda = inf``, plain SSLPA, so the prior is never chosen where it does not
help on held-out training shapes.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .errors import FaceDriveError, non_negative_int, positive_int
from .limits import load_npz

__all__ = ["LearnedPrior", "validated_training", "check_prior_inputs", "load_training", "LAMBDA_GRID"]

#: Candidate regularisation weights lambda (relative; ``inf`` is plain SSLPA).
LAMBDA_GRID = tuple(float(x) for x in np.logspace(-4, 4, 17)) + (float("inf"),)
_ENERGY_KEPT = 1 - 1e-6  # PCA energy kept in the prior's basis
_MAX_FOLDS = 8


def validated_training(training, n_vertices: int, *, name: str = "training") -> np.ndarray:
    """Training displacements as a finite (T, N, 3) float64 array, or a one-line error.

    Parameters
    ----------
    training : (T, N, 3) array-like
    n_vertices : int
    name : str

    Returns
    -------
    (T, N, 3) float64 array

    Examples
    --------
    >>> validated_training(np.zeros((2, 5, 3)), 5).shape
    (2, 5, 3)
    >>> validated_training(np.zeros((5, 3)), 5)
    Traceback (most recent call last):
    ...
    facedrive.errors.FaceDriveError: training: expected displacements of shape (T, 5, 3), got (5, 3)
    """
    try:
        d = np.asarray(training, dtype=np.float64)
    except (TypeError, ValueError):
        raise FaceDriveError(f"{name}: expected a numeric (T, {n_vertices}, 3) array of displacements") from None
    if d.ndim != 3 or d.shape[1:] != (n_vertices, 3) or d.shape[0] < 1:
        raise FaceDriveError(f"{name}: expected displacements of shape (T, {n_vertices}, 3), got {d.shape}")
    if not np.all(np.isfinite(d)):
        raise FaceDriveError(f"{name}: displacements contain NaN or infinite values")
    return d


def check_prior_inputs(training, n_vertices: int, marker_vertices) -> np.ndarray:
    """Validate ``FaceDriver(..., prior=...)`` before any work: the displacements and vertex markers.

    Parameters
    ----------
    training : (T, N, 3) array
    n_vertices : int
    marker_vertices : (m,) int array, or None for surface-point markers (both work)

    Returns
    -------
    (T, N, 3) float64 array
    """
    d = validated_training(training, n_vertices, name="prior")
    if len(d) < 2:
        raise FaceDriveError(f"prior: needs at least 2 training shapes for cross-validation, got {len(d)}")
    return d


def load_training(path, mesh) -> np.ndarray:
    """Read training displacements: an NPZ holding one (T, N, 3) array, or a folder of meshes.

    Parameters
    ----------
    path : str or Path
        An ``.npz`` file (its one array, or the array named ``displacements``, or ``deltas`` as in a ``--rig`` file), or a folder
        of OBJ/PLY meshes in the mesh's vertex order (displacement = that mesh - ``mesh``).
    mesh : Mesh
        The neutral mesh the displacements belong to.

    Returns
    -------
    (T, N, 3) float64 array
    """
    from .mesh import load_mesh

    path = Path(path)
    n = mesh.n_vertices
    if path.is_dir():
        files = sorted(p for p in path.iterdir() if p.suffix.lower() in (".obj", ".ply"))
        if not files:
            raise FaceDriveError(f"{path}: the folder holds no .obj or .ply mesh")
        shapes = []
        for p in files:
            other = load_mesh(p)
            if other.n_vertices != n:
                raise FaceDriveError(f"{p}: {other.n_vertices} vertices, the mesh has {n} (same vertex order needed)")
            shapes.append(other.vertices - mesh.vertices)
        return validated_training(np.stack(shapes), n, name=str(path))
    if not path.is_file():
        raise FaceDriveError(f"{path}: no such file or folder")
    if path.suffix.lower() != ".npz":
        raise FaceDriveError(f"{path}: expected an .npz file or a folder of meshes")
    data = load_npz(path)
    names = list(data)
    # a rig file (--rig: named blendshape "deltas") is a set of example deformations too
    key = next((k for k in ("displacements", "deltas") if k in names), names[0] if len(names) == 1 else None)
    if key is None:
        raise FaceDriveError(f"{path}: holds {len(names)} arrays; name the displacements 'displacements' "
                             f"(or 'deltas', as in a --rig file)")
    array = data[key]
    return validated_training(array, n, name=str(path))


def _basis(training: np.ndarray):
    """PCA basis (r, N, 3) of displacements (no centring: zero is the neutral) and its scales."""
    t, n, _ = training.shape
    u, s, _ = np.linalg.svd(training.reshape(t, n * 3).T, full_matrices=False)
    keep = s > s[0] * 1e-9 if s.size and s[0] > 0 else np.zeros(len(s), bool)
    energy = np.cumsum(s[keep] ** 2) / max(np.sum(s[keep] ** 2), 1e-300)
    rank = int(min(keep.sum(), np.searchsorted(energy, _ENERGY_KEPT) + 1))
    return u[:, :rank].T.reshape(rank, n, 3), s[:rank] / np.sqrt(t)


def _marker_rows(markers, n_vertices: int):
    """The markers as their (m, N) sparse rows of S: a selection for vertex indices, corner weights for surface points."""
    import scipy.sparse as sp

    if sp.issparse(markers):
        S = sp.csr_matrix(markers, dtype=np.float64)
        if S.shape[1] != n_vertices:
            raise FaceDriveError(f"markers: the constraint rows have {S.shape[1]} columns for {n_vertices} vertices")
        return S
    markers = np.asarray(markers, dtype=np.int64)
    return sp.csr_matrix((np.ones(len(markers)), (np.arange(len(markers)), markers)), shape=(len(markers), n_vertices))


def _at_markers(S, shapes: np.ndarray) -> np.ndarray:
    """``S`` applied to every shape (r, N, 3): the shapes at the markers, (r, m, 3)."""
    r, n, _ = shapes.shape
    return (S @ shapes.transpose(1, 0, 2).reshape(n, r * 3)).reshape(S.shape[0], r, 3).transpose(1, 0, 2)


def _absorb_weights(K: np.ndarray, markers, beta: float, L=None) -> np.ndarray:
    """W (m, m): the driver's energy of its own interpolation of a marker mismatch (markers: indices or S's rows)."""
    S = _marker_rows(markers, K.shape[0])
    if np.isinf(beta):
        if L is None:
            raise FaceDriveError("prior: a driver with hard labels needs its matrix L for the marker weights")
        return np.asarray(K.T @ (L @ K))
    W = beta * (np.eye(S.shape[0]) - S @ K)  # S K: the driven face at the markers
    return 0.5 * (W + W.T)


@dataclass
class LearnedPrior:
    """The prior fitted to one driver and marker set: a fixed affine correction of its output.

    Build with :meth:`fit`. ``correction(displacements)`` adds ``V (H y)`` to the driver's
    displacements, which is zero when lambda is ``inf``.

    Attributes
    ----------
    lam : float
        The weight chosen by cross-validation (``inf``: the prior does not help, plain driver).
    gain : (r, m, 3) array
        ``a = sum gain * y`` for marker displacements y (m, 3).
    correction_basis : (r, N, 3) array
        ``V = U - K U_l``.
    cv : list of dict
        ``lam`` and the cross-validated RMS of every candidate.
    """

    lam: float
    gain: np.ndarray
    correction_basis: np.ndarray
    cv: list = field(default_factory=list)
    _rows: np.ndarray | None = field(default=None, init=False, repr=False)  # the basis in batch layout, cast once

    @property
    def rank(self) -> int:
        return int(self.gain.shape[0])

    @classmethod
    def fit(cls, K, markers, training, *, beta: float = 10.0, L=None, lambdas=LAMBDA_GRID, folds: int | None = None,
            seed=0) -> LearnedPrior:
        """Fit the prior to a driver's operator and choose lambda by cross-validation.

        Parameters
        ----------
        K : (N, m) array
            The driver's operator (``FaceDriver.affine_operator()[0]``).
        markers : (m,) int array or sparse (m, N)
            The marker vertices, in K's column order, or the markers' rows of the
            constraint matrix ``S`` (surface points: corner weights).
        training : (T, N, 3) array
            Training displacements; T >= 2 (cross-validation needs two).
        beta : float
            The driver's label weight (``inf``: hard labels, then ``L`` is needed).
        L : sparse (N, N), optional
            The driver's alignment matrix, for hard labels.
        lambdas : sequence of float
            Candidate weights; ``inf`` means no prior.
        folds : int, optional
            Cross-validation folds over the training shapes (default min(T, 8)).
        seed : int
            Seeds the assignment of shapes to folds.

        Returns
        -------
        LearnedPrior

        Examples
        --------
        >>> import numpy as np, facedrive as fd
        >>> from facedrive.datasets import load_face_model
        >>> model = load_face_model()
        >>> markers = np.arange(0, 11248, 90)
        >>> drv = fd.FaceDriver(model.mesh(), markers)
        >>> K, b = drv.affine_operator()
        >>> prior = LearnedPrior.fit(K, markers, model.expressions[:12], beta=drv.beta)
        >>> prior.correction(model.expressions[:2, markers]).shape
        (2, 11248, 3)
        """
        K = np.asarray(K, dtype=np.float64)
        n, m = K.shape
        S = _marker_rows(markers, n)
        if S.shape[0] != m:
            raise FaceDriveError(f"markers: {S.shape[0]} markers for an operator of {m} columns")
        d = validated_training(training, n)
        if len(d) < 2:
            raise FaceDriveError(f"training: the prior needs at least 2 shapes for cross-validation, got {len(d)}")
        folds = min(len(d), _MAX_FOLDS) if folds is None else positive_int(folds, "folds", minimum=2)
        if folds > len(d):
            raise FaceDriveError(f"folds: {folds} is more than the {len(d)} training shapes")
        lambdas = [float(x) for x in lambdas]
        if not lambdas or any(not (x > 0) for x in lambdas):
            raise FaceDriveError("lambdas: expected positive weights (inf for none)")
        W = _absorb_weights(K, S, beta, L)
        order = np.random.default_rng(non_negative_int(seed, "seed")).permutation(len(d))
        fold_of = np.empty(len(d), np.int64)
        fold_of[order] = np.arange(len(d)) % folds
        squared = np.zeros(len(lambdas))
        for f in range(folds):
            held = d[fold_of == f]
            basis, scales = _basis(d[fold_of != f])
            y = _at_markers(S, held)  # (h, m, 3)
            base_error = (_apply_operator(K, y) - held).reshape(len(held), -1)  # plain driver error
            V = _correction_basis(K, basis, S).reshape(len(basis), -1)
            # ||base + a V||^2 for every lambda from r x r and r x h products, computed once a fold
            gram, cross = V @ V.T, V @ base_error.T
            base_sq = float(np.sum(base_error**2))
            for i, lam in enumerate(lambdas):
                if np.isinf(lam):
                    squared[i] += base_sq
                    continue
                a = np.einsum("rmc,hmc->hr", _gain(basis, scales, S, W, lam), y)
                squared[i] += base_sq + 2 * np.einsum("hr,rh->", a, cross) + np.einsum("hr,rs,hs->", a, gram, a)
        cv_rms = np.sqrt(squared / (d.size / 3))
        best = int(np.argmin(cv_rms))
        cv = [{"lam": lam, "cv_rms": float(v)} for lam, v in zip(lambdas, cv_rms, strict=True)]
        basis, scales = _basis(d)
        lam = lambdas[best]
        if np.isinf(lam):
            return cls(lam, np.zeros((0, m, 3)), np.zeros((0, n, 3)), cv)
        gain = _gain(basis, scales, S, W, lam)
        correction_basis = _correction_basis(K, basis, S)
        return cls(lam, gain, correction_basis, cv)

    @classmethod
    def for_driver(cls, driver, training, **options) -> LearnedPrior:
        """Fit the prior to a set-up driver (its operator, markers, beta and L); see :meth:`fit`.

        Parameters
        ----------
        driver : FaceDriver
            Vertex or surface-point markers (the prior goes through the rows of its ``S``).
        training : (T, N, 3) array
        **options
            ``lambdas``, ``folds``, ``seed`` of :meth:`fit`.
        """
        K, _ = driver.affine_operator()
        return cls.fit(K, driver.constraint_matrix, training, beta=driver.beta, L=getattr(driver, "L", None),
                       **options)

    def correction(self, displacements, dtype=np.float64) -> np.ndarray:
        """The prior's addition to the driven displacements, for marker displacements (F, m, 3).

        Parameters
        ----------
        displacements : (F, m, 3) array
        dtype : float64 or float32
            Precision of the product (the driver's operator dtype).

        Returns
        -------
        (F, N, 3) array
            ``V (H y)``, one rank-r product, laid out as the driver's batches: a transposed
            view of a C-contiguous (F, 3, N) block, so adding it to a driven batch is one pass.
        """
        y = np.asarray(displacements, dtype=np.float64)
        n = self.correction_basis.shape[1]
        if self.rank == 0:
            return np.zeros((len(y), n, 3), dtype=dtype)
        dtype = np.dtype(dtype)
        if self._rows is None or self._rows.dtype != dtype:
            # rows (component, coordinate, vertex): the batch layout of FaceDriver's product
            self._rows = np.ascontiguousarray(self.correction_basis.transpose(0, 2, 1).reshape(self.rank, 3 * n),
                                              dtype=dtype)
        a = (y.reshape(len(y), -1) @ self.gain.reshape(self.rank, -1).T).astype(dtype)  # (F, r)
        return (a @ self._rows).reshape(len(y), 3, n).transpose(0, 2, 1)


def _apply_operator(K: np.ndarray, y: np.ndarray) -> np.ndarray:
    """K applied to every frame and coordinate of y (F, m, 3) as one matrix product: (F, N, 3)."""
    f, m, _ = y.shape
    return (K @ y.transpose(1, 0, 2).reshape(m, f * 3)).reshape(K.shape[0], f, 3).transpose(1, 0, 2)


def _correction_basis(K: np.ndarray, basis: np.ndarray, S) -> np.ndarray:
    """V = U - K U_l (r, N, 3): what the subspace adds beyond the driver's interpolation of it."""
    return basis - _apply_operator(K, _at_markers(S, basis))


def _gain(basis, scales, S, W, lam) -> np.ndarray:
    """H (r, m, 3) with ``a = H y`` minimising ``lam sum a_k^2/sigma_k^2 + e^T W e`` per coordinate."""
    u_l = _at_markers(S, basis)  # (r, m, 3): the basis at the markers (their surface points)
    weighted = np.einsum("ij,rjc->ric", W, u_l)  # W U_l, per coordinate
    normal = np.einsum("ric,sic->rs", u_l, weighted) + lam * np.diag(1.0 / scales**2)
    return np.linalg.solve(normal, weighted.reshape(len(basis), -1)).reshape(u_l.shape)
