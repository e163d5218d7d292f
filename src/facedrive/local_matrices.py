"""Stage 3: the local topology matrix L_i of each patch (method.md, eq. 21-30).

Both functions take a whole group of equal-size patches at once, ``(B, k+1, 3)`` patch
coordinates with the centre first, and return ``(B, k+1, k+1)`` matrices, so the stage
is a handful of batched numpy calls per distinct patch size, with no loop over vertices.

LLE patch (eq. 21-24)
    reconstruct the centre from its neighbours with weights that sum to one,
    ``w = G^-1 1 / (1^T G^-1 1)`` (eq. 23) with ``G_jt = (x_i - x_ij)^T (x_i - x_it)``
    regularised as LLE does, ``G + reg * trace(G) * I`` (G is singular for k > 3); then
    ``L_i = [1, -w^T]^T [1, -w^T]`` (eq. 24). Summed over patches this is LLE's
    ``(I - W)^T (I - W)``.
LTSA patch (eq. 25-30)
    centre the patch and keep ``U_i``, its d leading singular vectors; then
    ``L_i = H - U_i U_i^T`` with ``H = I - 1 1^T / (k+1)`` (eq. 30), the same term as
    scikit-learn's LTSA alignment matrix.
"""

from __future__ import annotations

import numpy as np

from .errors import FaceDriveError, one_of, positive_int, positive_number

__all__ = ["lle_patch_matrices", "ltsa_patch_matrices"]

# covariance eigenvalues below this fraction of a patch's largest are treated as zero, so a
# degenerate patch (coincident or collinear vertices) never adds spurious directions
_RANK_TOL = 1e-12
# closer than this (relative to the largest) the two smallest eigenvalues leave the plane
# ill-determined for the closed form, and eigh takes over
_SEPARATION = 1e-6


def lle_patch_matrices(patch_coords: np.ndarray, reg: float = 1e-3) -> np.ndarray:
    """LLE local matrices ``L_i = [1, -w_i^T]^T [1, -w_i^T]`` (eq. 24) for equal-size patches.

    Parameters
    ----------
    patch_coords : (B, k+1, 3) array
        Coordinates of B patches, centre first, k >= 1 neighbours each.
    reg : float
        Regulariser of the local Gram matrix, relative to its trace (scikit-learn's
        convention; an absolute ``reg`` is used where the trace is 0, i.e. all neighbours
        coincide with the centre).

    Returns
    -------
    (B, k+1, k+1) array
        Symmetric positive semi-definite local matrices.

    Examples
    --------
    >>> import numpy as np
    >>> square = np.array([[[0.5, 0.5, 0], [0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]]])
    >>> L = lle_patch_matrices(square)
    >>> np.round(L[0, 0], 6)   # [1, -w]: the centre is the mean of the corners
    array([ 1.  , -0.25, -0.25, -0.25, -0.25])
    """
    x = np.asarray(patch_coords, dtype=np.float64)
    if x.ndim != 3 or x.shape[2] != 3 or x.shape[1] < 2:
        raise FaceDriveError(f"patch_coords: expected shape (B, k+1, 3) with k >= 1, got {x.shape}")
    reg = positive_number(reg, "reg")  # inf or NaN would make every weight NaN
    b, size, _ = x.shape
    k = size - 1
    z = x[:, 1:, :] - x[:, :1, :]  # (B, k, 3): neighbours relative to the centre
    gram = z @ z.transpose(0, 2, 1)  # eq. 22
    trace = np.trace(gram, axis1=1, axis2=2)
    shift = np.where(trace > 0, reg * trace, reg)
    gram += shift[:, None, None] * np.eye(k)[None]
    w = np.linalg.solve(gram, np.ones((b, k, 1)))[..., 0]  # eq. 23, before normalising
    w /= w.sum(axis=1, keepdims=True)
    v = np.concatenate([np.ones((b, 1)), -w], axis=1)  # [1, -w^T]
    return v[:, :, None] * v[:, None, :]  # eq. 24


def ltsa_patch_matrices(patch_coords: np.ndarray, dim: int = 2) -> np.ndarray:
    """LTSA local matrices ``L_i = H - U_i U_i^T`` (eq. 30) for equal-size patches.

    Parameters
    ----------
    patch_coords : (B, k+1, 3) array
        Coordinates of B patches, centre first.
    dim : {1, 2, 3}
        Intrinsic dimension d: how many leading singular vectors of the centred patch
        span its local tangent space. With d = 3 every affine image of the source patch
        costs nothing.

    Returns
    -------
    (B, k+1, k+1) array
        Symmetric positive semi-definite local matrices (projectors onto the complement of
        the constants and the tangent coordinates).

    Examples
    --------
    >>> import numpy as np
    >>> square = np.array([[[0.5, 0.5, 0], [0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]]])
    >>> L = ltsa_patch_matrices(square, dim=2)
    >>> bool(np.allclose(L[0] @ square[0], 0))   # a flat patch is in the null space
    True
    """
    x = np.asarray(patch_coords, dtype=np.float64)
    if x.ndim != 3 or x.shape[2] != 3 or x.shape[1] < 1:
        raise FaceDriveError(f"patch_coords: expected shape (B, k+1, 3), got {x.shape}")
    one_of(positive_int(dim, "dim"), (1, 2, 3), "dim")
    size = x.shape[1]
    centred = x - x.mean(axis=1, keepdims=True)  # X_i H, as (k+1, 3)
    # U_i U_i^T = centred M centred^T with M = V_d diag(1 / lambda_d) V_d^T from the 3 x 3
    # covariance: the same projector as an SVD of the (k+1) x 3 patch, far cheaper
    cov = centred.transpose(0, 2, 1) @ centred
    metric = _tangent_metric(cov, dim)
    h = np.eye(size) - 1.0 / size
    tangent = centred @ metric @ centred.transpose(0, 2, 1)
    return h[None] - 0.5 * (tangent + tangent.transpose(0, 2, 1))  # exactly symmetric, so L is too


def _tangent_metric(cov: np.ndarray, dim: int) -> np.ndarray:
    """``M = V_d diag(1 / lambda_d) V_d^T`` for a batch of 3 x 3 covariances (B, 3, 3).

    Closed form for d = 2 and 3 (Smith's trigonometric eigenvalues, the smallest
    eigenvector from cross products, adjugate inverses); ``numpy.linalg.eigh`` for d = 1
    and for patches whose spectrum is degenerate (coincident or collinear points, or two
    smallest eigenvalues too close to separate).
    """
    metric = np.zeros_like(cov)
    if dim == 1:
        fallback = np.ones(len(cov), dtype=bool)
    else:
        lam1, lam2, lam3 = _symmetric_eigenvalues(cov)
        scale = np.maximum(lam1, np.finfo(float).tiny)
        fallback = (lam2 <= _RANK_TOL * scale) | (lam2 - lam3 <= _SEPARATION * scale)
        if dim == 3:
            fallback |= lam3 <= _RANK_TOL * scale
        ok = ~fallback
        c = cov[ok]
        if dim == 3:
            metric[ok] = _inverse_3x3(c)
        else:
            v3 = _null_vector(c - lam3[ok, None, None] * np.eye(3))
            outer = v3[:, :, None] * v3[:, None, :]
            s = scale[ok, None, None]
            # pseudo-inverse on the plane orthogonal to v3: lift v3 to eigenvalue s, invert, drop it
            metric[ok] = _inverse_3x3(c + (s - lam3[ok, None, None]) * outer) - outer / s
    if fallback.any():
        lam, vec = np.linalg.eigh(cov[fallback])  # ascending
        lam, vec = lam[:, ::-1][:, :dim], vec[:, :, ::-1][:, :, :dim]
        # keep only real directions: a patch of coincident or collinear points has fewer
        keep = lam > _RANK_TOL * np.maximum(lam[:, :1], np.finfo(float).tiny)
        inv = np.where(keep, 1.0 / np.where(keep, lam, 1.0), 0.0)
        metric[fallback] = (vec * inv[:, None, :]) @ vec.transpose(0, 2, 1)
    return metric


def _symmetric_eigenvalues(a: np.ndarray):
    """Eigenvalues, largest first, of symmetric 3 x 3 matrices (Smith 1961)."""
    q = np.trace(a, axis1=1, axis2=2) / 3.0
    p1 = a[:, 0, 1] ** 2 + a[:, 0, 2] ** 2 + a[:, 1, 2] ** 2
    p2 = (a[:, 0, 0] - q) ** 2 + (a[:, 1, 1] - q) ** 2 + (a[:, 2, 2] - q) ** 2 + 2.0 * p1
    p = np.sqrt(p2 / 6.0)
    safe = np.where(p > 0, p, 1.0)
    b = (a - q[:, None, None] * np.eye(3)) / safe[:, None, None]
    det = (b[:, 0, 0] * (b[:, 1, 1] * b[:, 2, 2] - b[:, 1, 2] * b[:, 2, 1])
           - b[:, 0, 1] * (b[:, 1, 0] * b[:, 2, 2] - b[:, 1, 2] * b[:, 2, 0])
           + b[:, 0, 2] * (b[:, 1, 0] * b[:, 2, 1] - b[:, 1, 1] * b[:, 2, 0]))
    r = np.clip(det / 2.0, -1.0, 1.0)
    phi = np.arccos(r) / 3.0
    lam1 = q + 2.0 * p * np.cos(phi)
    lam3 = q + 2.0 * p * np.cos(phi + 2.0 * np.pi / 3.0)
    return lam1, 3.0 * q - lam1 - lam3, lam3


def _null_vector(a: np.ndarray) -> np.ndarray:
    """Unit vectors spanning the null space of rank-2 3 x 3 matrices: the largest row cross product."""
    crosses = np.stack([np.cross(a[:, 0], a[:, 1]), np.cross(a[:, 0], a[:, 2]), np.cross(a[:, 1], a[:, 2])], axis=1)
    norms = np.linalg.norm(crosses, axis=2)
    best = np.argmax(norms, axis=1)
    rows = np.arange(len(a))
    return crosses[rows, best] / norms[rows, best][:, None]


def _inverse_3x3(a: np.ndarray) -> np.ndarray:
    """Inverses of a batch of 3 x 3 matrices by the adjugate."""
    adj = np.empty_like(a)
    adj[:, 0, 0] = a[:, 1, 1] * a[:, 2, 2] - a[:, 1, 2] * a[:, 2, 1]
    adj[:, 0, 1] = a[:, 0, 2] * a[:, 2, 1] - a[:, 0, 1] * a[:, 2, 2]
    adj[:, 0, 2] = a[:, 0, 1] * a[:, 1, 2] - a[:, 0, 2] * a[:, 1, 1]
    adj[:, 1, 0] = a[:, 1, 2] * a[:, 2, 0] - a[:, 1, 0] * a[:, 2, 2]
    adj[:, 1, 1] = a[:, 0, 0] * a[:, 2, 2] - a[:, 0, 2] * a[:, 2, 0]
    adj[:, 1, 2] = a[:, 0, 2] * a[:, 1, 0] - a[:, 0, 0] * a[:, 1, 2]
    adj[:, 2, 0] = a[:, 1, 0] * a[:, 2, 1] - a[:, 1, 1] * a[:, 2, 0]
    adj[:, 2, 1] = a[:, 0, 1] * a[:, 2, 0] - a[:, 0, 0] * a[:, 2, 1]
    adj[:, 2, 2] = a[:, 0, 0] * a[:, 1, 1] - a[:, 0, 1] * a[:, 1, 0]
    det = a[:, 0, 0] * adj[:, 0, 0] + a[:, 0, 1] * adj[:, 1, 0] + a[:, 0, 2] * adj[:, 2, 0]
    return adj / det[:, None, None]
