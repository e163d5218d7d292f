"""Fast leave-one-marker-out prediction: every marker predicted from the others, with one set-up.

Leaving marker j out of an SSLPA driver and solving again is an exact rank-one downdate of
the factored system. :meth:`facedrive.FaceDriver.label_model` gives the m x m matrix ``H``
with which missing labels M of a frame solve ``(H z)_M = 0`` (the Woodbury / Schur
identity the driver already uses for missing markers): in the soft mode
``H = I - S K`` with ``S K = beta S (L + beta S^T S)^-1 S^T``; with hard vertex labels it
is the Schur complement of the free vertices; with hard surface points the inverse of the
Schur complement of the KKT system, shifted. In each case, once ``H`` is known:

    leave j out:   z_j^pred = z_j - (H z)_j / H_jj                (Sherman-Morrison)
    all m at once: r = diag(H)^-1 H z                              (one m x m product)

``z`` are the normalised label values (in the displacement formulation, displacements from
the source), ``r`` the leave-one-out residuals; a batch of F frames is one (m, m) x (m, 3F)
product. A surface-point marker (a row of S with several corner weights) is one label too:
removing it from ``L + beta S^T S`` removes one rank-one term ``beta s_j s_j^T``, so the
downdate is rank one in label space whatever the number of weights.

Missing markers
    When a frame misses the markers M, the others are predicted by the same formula on the
    Schur complement ``H_O = H_OO - H_OM H_MM^-1 H_MO``: the numerator ``(H_O z_O)_j`` is
    ``(H z^)_j`` once the missing labels are imputed (``z^_M = -H_MM^-1 H_MO z_O``, what
    :meth:`~facedrive.FaceDriver.drive` does with ``missing="solve"``), and the denominator
    ``H_jj - H_jM H_MM^-1 H_Mj`` costs one k x k solve per frame (frames grouped by k, one
    batched call each). A missing marker's prediction is its imputed value: the solve from
    every marker the frame has.
Anchors
    Anchors are labels whose value never changes: they are never left out, and their part
    of ``H z`` is one constant (m, 3) term.
Where a prediction does not exist
    A marker whose removal leaves part of the face without labels (it is alone on a
    connected component, or LTSA's d = 3 then lacks 4 non-coplanar labels) has
    ``H_jj ~ 0``: its prediction is NaN, and so is every prediction of a frame whose
    missing markers cannot be solved.

A driver with a learned prior is refused: its prior is fitted to the full marker set, so a
reduced driver would refit it and the downdate is no longer exact.
"""

from __future__ import annotations

import contextlib

import numpy as np

from .errors import FaceDriveError, real_array

__all__ = ["LeaveOneOut", "predict_left_out", "prior_left_out", "choose_prior_lambda", "PRIOR_LAMBDA_FRAMES"]

_CHUNK_ENTRIES = 2_000_000  # entries of the (frames, k, m) per-frame matrices held at once
_GAIN_LIMIT = 1e8  # an imputation gain this large means the frame's reduced system is singular
# H_jj below sqrt(eps) of the operator's precision means that removing marker j leaves a part of the face without
# labels (exactly zero then, up to the round-off of m solves: 3e-11 measured with float64 on ICT). H is
# dimensionless (normalised coordinates): I - S K in the soft mode, where H_jj = 1 / (1 + beta a_jj) with a_jj the
# reduced system's variance at j, or L's Schur complement with hard labels; so the tolerance is relative to
# max(1, H's largest diagonal entry).


class LeaveOneOut:
    """Leave-one-marker-out predictions of an SSLPA driver, precomputed once.

    Parameters
    ----------
    driver : FaceDriver
        Any constraint mode (soft, hard vertices, hard surface points), formulation and
        anchors; not one with a learned prior. Predictions carry the precision of the
        driver's operator (``dtype="float64"`` for results that equal separate set-ups to
        about 1e-12 of the face's size; float32 gives about 1e-6).

    Attributes
    ----------
    n_markers : int
    unpredictable : (m,) bool
        Markers that cannot be predicted from the others (their predictions are NaN).

    Examples
    --------
    >>> import numpy as np, facedrive as fd
    >>> from facedrive.datasets import load_face_model
    >>> model = load_face_model()
    >>> drv = fd.FaceDriver(model.mesh(), model.landmarks, dtype="float64")
    >>> loo = LeaveOneOut(drv)
    >>> y = model.neutral[model.landmarks] + np.array([0.0, 0.1, 0.0])  # the face moved up by 0.1
    >>> predicted = loo.predict(y)  # each landmark from the 67 others
    >>> predicted.shape, bool(np.allclose(predicted, y, atol=1e-6))
    ((68, 3), True)
    """

    def __init__(self, driver):
        from .solve import FaceDriver

        if not isinstance(driver, FaceDriver):
            raise FaceDriveError(f"driver: leave-one-out needs a FaceDriver (SSLPA), got {type(driver).__name__}")
        if driver.prior is not None:
            raise FaceDriveError("driver: leave-one-out is exact only without a learned prior (the prior is fitted "
                                 "to the full marker set)")
        self._H, self._anchor_term, self._offset, self._scale, self._centre = driver.label_model()
        self.n_markers = driver.n_markers
        diagonal = np.diag(self._H).copy()
        eps = np.finfo(driver.dtype).eps
        self._tolerance = np.sqrt(eps) * max(float(np.max(np.abs(diagonal), initial=0.0)), 1.0)
        self.unpredictable = ~(diagonal > self._tolerance)
        self._diagonal = np.where(self.unpredictable, np.nan, diagonal)

    def predict(self, positions) -> np.ndarray:
        """Each marker's position predicted from the other markers of its frame.

        Parameters
        ----------
        positions : (m, 3) or (F, m, 3) array
            Marker positions in the driver's mesh frame and units, as for
            :meth:`FaceDriver.drive`; NaN where a marker is missing.

        Returns
        -------
        (m, 3) or (F, m, 3) float64
            ``out[f, j]``: where the driver, given every marker of frame f but j, puts
            marker j's point. For a missing marker, where the frame's markers put it. NaN
            where no prediction exists (see the module docstring).

        Examples
        --------
        >>> import numpy as np, facedrive as fd
        >>> from facedrive.datasets import load_face_model
        >>> model = load_face_model()
        >>> drv = fd.FaceDriver(model.mesh(), model.landmarks)
        >>> y = np.repeat(model.neutral[model.landmarks][None], 2, axis=0)
        >>> y[1, 5] = np.nan  # marker 5 missing in frame 1
        >>> p = LeaveOneOut(drv).predict(y)
        >>> p.shape, bool(np.isfinite(p).all())
        ((2, 68, 3), True)
        """
        y = real_array(positions, "positions")
        single = y.ndim == 2
        if single:
            y = y[None]
        m = self.n_markers
        if y.ndim != 3 or y.shape[1:] != (m, 3):
            raise FaceDriveError(f"positions: expected shape ({m}, 3) or (F, {m}, 3) for the {m} markers, got "
                                 f"{y.shape}")
        if np.isinf(y).any():
            f, j, _ = np.argwhere(np.isinf(y))[0]
            raise FaceDriveError(f"positions: infinite value for marker {int(j)} in frame {int(f)}")
        with np.errstate(over="ignore", invalid="ignore"):
            z = (y - self._centre) / self._scale - self._offset
        gone = np.isnan(z).any(axis=2)
        predicted = np.full_like(z, np.nan)
        n_missing = gone.sum(axis=1)
        complete = np.flatnonzero(n_missing == 0)
        if len(complete):
            zc = z[complete]
            residual = (self._H @ zc + self._anchor_term) / self._diagonal[:, None]  # matmul: BLAS, not einsum's loop
            predicted[complete] = zc - residual
        for k in np.unique(n_missing[(n_missing > 0) & (n_missing < m)]):
            frames = np.flatnonzero(n_missing == k)
            step = max(1, int(_CHUNK_ENTRIES // (k * m)))
            for start in range(0, len(frames), step):
                chunk = frames[start : start + step]
                predicted[chunk] = self._predict_missing(z[chunk], gone[chunk], int(k))
        world = (predicted + self._offset) * self._scale + self._centre
        return world[0] if single else world

    def _predict_missing(self, z: np.ndarray, gone: np.ndarray, k: int) -> np.ndarray:
        """Predictions for frames that each miss k markers (see the module docstring)."""
        f, m, _ = z.shape
        H = self._H
        miss = np.nonzero(gone)[1].reshape(f, k)  # (f, k), sorted per frame
        system = H[miss[:, :, None], miss[:, None, :]]  # (f, k, k) = H_MM per frame
        rows = H[miss]  # (f, k, m) = H_M,: per frame
        gains = np.full((f, k, m), np.nan)
        try:
            gains = np.linalg.solve(system, rows)  # W = H_MM^-1 H_M,:
        except np.linalg.LinAlgError:  # some frame is singular: solve them one by one, NaN where singular
            for i in range(f):
                with contextlib.suppress(np.linalg.LinAlgError):
                    gains[i] = np.linalg.solve(system[i], rows[i])
        solvable = (np.abs(gains) < _GAIN_LIMIT).all(axis=(1, 2))
        z0 = np.where(gone[..., None], 0.0, z)
        # z^_M = -H_MM^-1 (H_MO z_O + H_Ma z_a): the imputed missing labels
        rhs = rows @ z0 + self._anchor_term[miss]
        imputed = z0.copy()
        imputed[np.arange(f)[:, None], miss] = -np.linalg.solve(np.where(solvable[:, None, None], system,
                                                                           np.eye(k)), rhs)
        numerator = H @ imputed + self._anchor_term  # (H z^)_j, zero on M
        # H_O's diagonal: H_jj - H_jM H_MM^-1 H_Mj = H_jj - sum_k H_{j,M_k} W_{k,j}
        coupling = np.sum(H[:, miss].transpose(1, 0, 2) * gains.transpose(0, 2, 1), axis=2)
        denominator = self._diagonal[None, :] - coupling
        with np.errstate(divide="ignore", invalid="ignore"):
            residual = np.where((denominator > self._tolerance)[..., None], numerator / denominator[..., None], np.nan)
        residual[gone] = 0.0  # a missing marker's prediction is its imputed value
        residual[gone & self.unpredictable[None, :]] = np.nan
        out = imputed - residual
        out[~solvable] = np.nan
        return out


def predict_left_out(driver, positions) -> np.ndarray:
    """Each marker predicted from the others: :class:`LeaveOneOut` set up and used once.

    Parameters
    ----------
    driver : FaceDriver
    positions : (m, 3) or (F, m, 3) array
        Marker positions in the mesh frame, NaN where missing.

    Returns
    -------
    array of the same shape
        The leave-one-out prediction of each marker (see :meth:`LeaveOneOut.predict`).

    Examples
    --------
    >>> import numpy as np, facedrive as fd
    >>> from facedrive.datasets import load_face_model
    >>> model = load_face_model()
    >>> drv = fd.FaceDriver(model.mesh(), model.landmarks)
    >>> y = model.neutral[model.landmarks]
    >>> float(np.abs(predict_left_out(drv, y) - y).max()) < 1e-4  # the rest pose predicts itself
    True
    """
    return LeaveOneOut(driver).predict(positions)


def prior_left_out(driver, training, positions, lambdas=None) -> dict:
    """Leave-one-marker-out predictions of ``driver`` with a learned prior, for each prior weight lambda.

    A driver with a prior (:mod:`facedrive.prior`) is the plain driver plus ``V a``, the
    subspace coefficients ``a = G y`` fitted to the markers. Leaving marker j out changes the
    plain operator by one rank-one term (``K_{-j} = K_{:,-j} + K_{:,j} c_j^T``, with ``c_j``
    the weights of j's plain prediction from the others, :class:`LeaveOneOut`), so the
    reduced driver's prior, refitted to the other markers with the same basis and lambda,
    needs only m x m matrices: its marker weights ``W``, its gain, and the correction at j's
    point. Every marker and every lambda then costs a few r x r solves, so lambda can be
    chosen by the take's own leave-one-out.

    Parameters
    ----------
    driver : FaceDriver
        The plain driver (no prior) of the markers.
    training : (T, N, 3) array
        The prior's example displacements.
    positions : (F, m, 3) array
        Marker positions, every marker seen in every frame.
    lambdas : sequence of float, optional
        Prior weights (default :data:`facedrive.prior.LAMBDA_GRID`; ``inf`` is the plain driver).

    Returns
    -------
    dict float -> (F, m, 3) float64
        Each lambda's leave-one-out predictions: what the driver with the prior, fitted
        with that lambda to every marker but j, puts at marker j's point.

    Examples
    --------
    >>> import numpy as np, facedrive as fd
    >>> from facedrive.datasets import load_face_model
    >>> model = load_face_model()
    >>> drv = fd.FaceDriver(model.mesh(), model.landmarks, dtype="float64")
    >>> y = model.neutral[model.landmarks] + model.expressions[:3, model.landmarks]
    >>> predicted = prior_left_out(drv, model.expressions[:8], y, lambdas=[1.0, np.inf])
    >>> err = {lam: float(np.sqrt(np.mean((p - y) ** 2))) for lam, p in predicted.items()}
    >>> bool(err[1.0] < err[np.inf])   # the rig's own shapes: the prior predicts them better
    True
    """
    from .prior import LAMBDA_GRID, _at_markers, _basis, validated_training
    from .solve import FaceDriver

    if not isinstance(driver, FaceDriver) or driver.prior is not None:
        raise FaceDriveError("driver: expected a FaceDriver without a prior (the prior is refitted per marker here)")
    y = real_array(positions, "positions")
    m = driver.n_markers
    if y.ndim != 3 or y.shape[1:] != (m, 3) or not np.isfinite(y).all():
        raise FaceDriveError(f"positions: expected finite positions of shape (F, {m}, 3)")
    lambdas = [float(x) for x in (LAMBDA_GRID if lambdas is None else lambdas)]
    if not lambdas or any(not (x > 0) for x in lambdas):
        raise FaceDriveError("lambdas: expected positive weights (inf for none)")
    d = validated_training(training, driver.mesh.n_vertices, name="prior")
    loo = LeaveOneOut(driver)
    plain = loo.predict(y)
    weights = -loo._H / loo._diagonal[:, None]  # row j: the plain prediction of j from the others
    K, _ = driver.affine_operator()
    S = driver.constraint_matrix
    SK = np.asarray(S @ K)
    hard = np.isinf(driver.beta)
    Q = np.asarray(K.T @ (driver.L @ K)) if hard else None
    basis, scales = _basis(d)
    u_l = _at_markers(S, basis)  # (r, m, 3)
    displacement = y - np.asarray(S @ driver.mesh.vertices)
    out = {lam: plain.copy() for lam in lambdas}
    finite = [lam for lam in lambdas if np.isfinite(lam)]
    for j in range(m):  # one small (m - 1) problem per marker
        others = np.flatnonzero(np.arange(m) != j)
        c = weights[j, others]
        if hard:
            P = np.eye(m)[:, others]
            P[j] = c
            W = P.T @ Q @ P
        else:
            W = driver.beta * (np.eye(m - 1) - (SK[np.ix_(others, others)] + np.outer(SK[others, j], c)))
        W = 0.5 * (W + W.T)
        ul = u_l[:, others]
        weighted = np.einsum("ij,rjc->ric", W, ul)
        normal = np.einsum("ric,sic->rs", ul, weighted)
        at_j = u_l[:, j] - np.einsum("i,ric->rc", SK[j, others] + SK[j, j] * c, ul)  # (r, 3): S_j V of the reduced
        rhs = weighted.reshape(len(basis), -1)
        flat = displacement[:, others].reshape(len(y), -1)
        for lam in finite:
            gain = np.linalg.solve(normal + lam * np.diag(1.0 / scales**2), rhs)  # (r, 3(m-1))
            out[lam][:, j] += (flat @ gain.T) @ at_j
    return out


#: Frames (sampled evenly over the take) on which :func:`choose_prior_lambda` measures the leave-one-out.
PRIOR_LAMBDA_FRAMES = 200


def choose_prior_lambda(driver, training, positions, lambdas=None, *, max_frames: int = PRIOR_LAMBDA_FRAMES):
    """The prior weight lambda with the lowest leave-one-marker-out RMS on a take (``inf``: no prior).

    Parameters
    ----------
    driver : FaceDriver
        The plain driver (no prior).
    training : (T, N, 3) array
    positions : (F, m, 3) array
        The take's driving positions (NaN where missing: frames missing a marker are skipped).
    lambdas : sequence of float, optional
        Default :data:`facedrive.prior.LAMBDA_GRID` (which holds ``inf``).
    max_frames : int
        Complete frames sampled evenly.

    Returns
    -------
    lam : float
        The best lambda, or None when the take has no complete frame.
    rms : dict float -> float
        Each lambda's leave-one-out RMS over markers and frames.

    Examples
    --------
    >>> import numpy as np, facedrive as fd
    >>> from facedrive.datasets import load_face_model
    >>> model = load_face_model()
    >>> drv = fd.FaceDriver(model.mesh(), model.landmarks, dtype="float64")
    >>> y = model.neutral[model.landmarks] + model.expressions[:3, model.landmarks]
    >>> lam, rms = choose_prior_lambda(drv, model.expressions[:8], y, lambdas=[0.1, 1.0, np.inf])
    >>> bool(rms[lam] < rms[np.inf])
    True
    """
    y = real_array(positions, "positions")
    complete = np.flatnonzero(np.isfinite(y).all(axis=(1, 2)))
    if len(complete) == 0:
        return None, {}
    take = complete[np.unique(np.round(np.linspace(0, len(complete) - 1, min(len(complete), max_frames))).astype(int))]
    predicted = prior_left_out(driver, training, y[take], lambdas)
    rms = {lam: float(np.sqrt(np.mean(np.sum((p - y[take]) ** 2, axis=2)))) for lam, p in predicted.items()}
    return min(rms, key=rms.get), rms
