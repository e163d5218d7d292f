"""Head stabilisation: take the rigid head motion out of a take, and put it back.

Facial mocap markers move for two reasons: the face deforms, and the whole head turns and
shifts. The face driver must see only the first. Markers on parts of the head that barely
deform (forehead, nose bridge, temples: the *stable* markers) give the head pose per frame:
the rotation ``R_f`` and translation ``t_f`` that best carry their reference positions
``q_j`` onto the frame's positions ``p_fj`` in the least-squares sense,

    min_{R in SO(3), t}  sum_j w_fj || R q_j + t - p_fj ||^2,

solved in closed form by the Kabsch algorithm: with weighted centroids ``q_bar, p_bar``
and ``H = sum_j w_fj (q_j - q_bar)(p_fj - p_bar)^T = U S V^T``, ``R = V D U^T`` with
``D = diag(1, 1, sign det(V U^T))`` (the sign keeps ``R`` a rotation, never a reflection)
and ``t = p_bar - R q_bar``. Every frame is solved at once: one batched SVD of the (F, 3, 3)
matrices ``H``. A marker missing in a frame (NaN) gets weight 0 there; a frame needs three
present stable markers that are not collinear, otherwise its pose is undetermined and is
returned as NaN (``valid`` False).

Stabilised positions are ``R_f^T (p_fj - t_f)``: every frame in the reference head pose.
:func:`repose` applies ``(R_f, t_f)`` to driven meshes to give the head its motion back.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from ..errors import FaceDriveError, quoted_list
from .io import Take, frame_blocks

__all__ = [
    "DEFAULT_STABLE_MARKERS",
    "rigid_fit",
    "similarity_fit",
    "Stabilisation",
    "stabilise",
    "repose",
]

#: Names of the stable head markers looked for by default (the synthetic marker set's names).
DEFAULT_STABLE_MARKERS = ("forehead_c", "forehead_l", "forehead_r", "nose_bridge", "temple_l", "temple_r")

# relative size of the second singular value below which the points are taken as collinear
_COLLINEAR_TOLERANCE = 1e-9


def _procrustes(source: np.ndarray, target: np.ndarray, weights: np.ndarray | None, with_scale: bool):
    """Batched weighted Kabsch / Umeyama fit ``target ~ s R source + t`` over leading axes."""
    source = np.asarray(source, dtype=np.float64)
    target = np.asarray(target, dtype=np.float64)
    try:
        shape = np.broadcast_shapes(source.shape, target.shape)
    except ValueError:
        raise FaceDriveError(
            f"rigid fit: source {source.shape} and target {target.shape} do not match"
        ) from None
    if len(shape) < 2 or shape[-1] != 3:
        raise FaceDriveError(f"rigid fit: points must have shape (..., k, 3), got {shape}")
    source = np.broadcast_to(source, shape)
    target = np.broadcast_to(target, shape)
    present = np.isfinite(source).all(axis=-1) & np.isfinite(target).all(axis=-1)
    if weights is None:
        w = present.astype(np.float64)
    else:
        w = np.asarray(weights, dtype=np.float64)
        try:
            w = np.broadcast_to(w, shape[:-1])
        except ValueError:
            raise FaceDriveError(f"rigid fit: weights of shape {w.shape} do not match points {shape}") from None
        if (w < 0).any() or not np.isfinite(w).all():
            raise FaceDriveError("rigid fit: weights must be finite and non-negative")
        w = np.where(present, w, 0.0)
    src = np.where(present[..., None], source, 0.0)
    dst = np.where(present[..., None], target, 0.0)
    total = w.sum(axis=-1)
    safe_total = np.where(total > 0, total, 1.0)[..., None]
    src_mean = (w[..., None] * src).sum(axis=-2) / safe_total
    dst_mean = (w[..., None] * dst).sum(axis=-2) / safe_total
    src_c = src - src_mean[..., None, :]
    dst_c = dst - dst_mean[..., None, :]
    cross = np.einsum("...k,...ki,...kj->...ij", w, src_c, dst_c)
    u, sing, vt = np.linalg.svd(cross)
    # collinearity is a property of the source points' spread, not of the cross-covariance
    spread = np.linalg.svd(np.einsum("...k,...ki,...kj->...ij", w, src_c, src_c), compute_uv=False)
    valid = ((w > 0).sum(axis=-1) >= 3) & (spread[..., 1] > _COLLINEAR_TOLERANCE * spread[..., 0]) \
        & (spread[..., 0] > 0)
    sign = np.sign(np.linalg.det(np.swapaxes(vt, -1, -2) @ np.swapaxes(u, -1, -2)))
    sign = np.where(sign == 0, 1.0, sign)
    d = np.ones(sing.shape)
    d[..., 2] = sign
    rotation = np.swapaxes(vt, -1, -2) @ (d[..., :, None] * np.swapaxes(u, -1, -2))
    if with_scale:
        variance = (w * (src_c ** 2).sum(axis=-1)).sum(axis=-1)
        scale = (sing * d).sum(axis=-1) / np.where(variance > 0, variance, 1.0)
    else:
        scale = np.ones(shape[:-2])
    translation = dst_mean - scale[..., None] * np.einsum("...ij,...j->...i", rotation, src_mean)
    rotation = np.where(valid[..., None, None], rotation, np.nan)
    translation = np.where(valid[..., None], translation, np.nan)
    scale = np.where(valid, scale, np.nan)
    return scale, rotation, translation, valid


def rigid_fit(source, target, weights=None) -> tuple[np.ndarray, np.ndarray]:
    """Least-squares rotation and translation with ``target ~ R source + t`` (Kabsch).

    Vectorised over any leading axes (e.g. frames): one batched SVD. Points with a NaN
    coordinate in ``source`` or ``target`` are left out of their fit. Where fewer than three
    non-collinear points remain, that fit's ``R`` and ``t`` are NaN.

    Parameters
    ----------
    source, target : (..., k, 3) arrays
        Corresponding points; broadcast against each other (e.g. source (k, 3), target
        (F, k, 3)).
    weights : (..., k) array, optional
        Non-negative point weights (default 1).

    Returns
    -------
    R : (..., 3, 3)
        Proper rotations (det +1).
    t : (..., 3)

    Examples
    --------
    >>> import numpy as np
    >>> from scipy.spatial.transform import Rotation
    >>> from facedrive.motion import rigid_fit
    >>> points = np.random.default_rng(0).normal(size=(6, 3))
    >>> true_R = Rotation.from_euler("xyz", [10, -20, 30], degrees=True).as_matrix()
    >>> R, t = rigid_fit(points, points @ true_R.T + [1.0, 2.0, 3.0])
    >>> bool(np.allclose(R, true_R)), np.round(t, 6).tolist()
    (True, [1.0, 2.0, 3.0])
    """
    _, rotation, translation, _ = _procrustes(source, target, weights, with_scale=False)
    return rotation, translation


def similarity_fit(source, target, weights=None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Least-squares scale, rotation and translation with ``target ~ s R source + t`` (Umeyama 1991).

    Same conventions as :func:`rigid_fit`; the scale is ``trace(D S) / sum_j w_j |q_j - q_bar|^2``.

    Returns
    -------
    s : (...) float
    R : (..., 3, 3)
    t : (..., 3)

    Examples
    --------
    >>> import numpy as np
    >>> from facedrive.motion import similarity_fit
    >>> points = np.random.default_rng(1).normal(size=(5, 3))
    >>> s, R, t = similarity_fit(points, 2.5 * points + 1.0)
    >>> round(float(s), 6), bool(np.allclose(R, np.eye(3)))
    (2.5, True)
    """
    scale, rotation, translation, _ = _procrustes(source, target, weights, with_scale=True)
    return scale, rotation, translation


@dataclass(frozen=True)
class Stabilisation:
    """The result of :func:`stabilise`.

    Attributes
    ----------
    take : Take
        The stabilised take: every marker mapped into the reference head pose,
        ``R_f^T (p_fj - t_f)``; frames without a valid pose are NaN.
    rotations : (F, 3, 3)
        Head rotation per frame (reference pose -> frame), NaN where not ``valid``.
    translations : (F, 3)
        Head translation per frame, in the take's units.
    valid : (F,) bool
        Frames with at least three present, non-collinear stable markers.
    residual : (F,) float
        RMS distance of the present stable markers from the fitted rigid motion of their
        reference (a large value flags a sliding marker or a bad frame).
    stable_markers : list of str
        The stable markers used.
    reference : (k, 3)
        Their reference positions.
    """

    take: Take
    rotations: np.ndarray
    translations: np.ndarray
    valid: np.ndarray
    residual: np.ndarray
    stable_markers: list[str]
    reference: np.ndarray

    @property
    def positions(self) -> np.ndarray:
        """Stabilised marker positions, (F, m, 3)."""
        return self.take.positions


def stabilise(take: Take, stable_markers=None, reference=None, *, out=None, poses: bool = True) -> Stabilisation:
    """Remove rigid head motion from a take with a per-frame Kabsch fit of stable markers.

    Parameters
    ----------
    take : Take
    stable_markers : sequence of str, optional
        Markers on rigid parts of the head. Default: those of :data:`DEFAULT_STABLE_MARKERS`
        the take has (at least three are needed).
    reference : int or (m, 3) array, optional
        The head pose to stabilise into: a frame index, or positions of all m markers (e.g.
        the actor's neutral, NaN allowed for markers not used). Default: the first frame in
        which every stable marker is present.
    out : (F, m, 3) float64 array, optional
        Where the stabilised positions go; may be ``take.positions`` itself (stabilised in
        place, no second copy of a long take). Default: a new array.
    poses : bool
        Keep the per-frame head poses and residuals (default). False keeps only ``valid``
        (``rotations``, ``translations`` and ``residual`` are None): a take stabilised
        to be driven, and never reposed, then holds no per-frame array beside its positions.

    Returns
    -------
    Stabilisation

    Examples
    --------
    >>> import numpy as np
    >>> from scipy.spatial.transform import Rotation
    >>> from facedrive.motion import Take, stabilise
    >>> head = np.random.default_rng(0).normal(size=(4, 3)) * 50
    >>> R = Rotation.from_euler("y", [[0], [5], [10]], degrees=True).as_matrix()   # 3 frames
    >>> take = Take(np.einsum("fij,mj->fmi", R, head), ["a", "b", "c", "d"], frame_rate=30.0)
    >>> result = stabilise(take, stable_markers=["a", "b", "c"])
    >>> bool(np.allclose(result.positions, head))
    True
    """
    if not isinstance(take, Take):
        raise FaceDriveError(f"take: expected a facedrive.motion.Take, got {type(take).__name__}")
    if stable_markers is None:
        names = [n for n in DEFAULT_STABLE_MARKERS if n in take.marker_names]
        if len(names) < 3:
            raise FaceDriveError(
                f"{take.source}: the take has {len(names)} of the default stable markers "
                f"({', '.join(DEFAULT_STABLE_MARKERS)}); pass stable_markers= (--stable-markers A,B,C: at least "
                f"3 names, or auto) or turn stabilisation off (--no-stabilise)"
            )
    else:
        names = [stable_markers] if isinstance(stable_markers, str) else list(stable_markers)
        if len(set(names)) < 3:
            raise FaceDriveError(f"stable_markers: at least 3 distinct markers are needed, got {len(set(names))}")
    columns = take.marker_index(names)
    n_frames = take.n_frames
    if reference is None:
        # the first frame holding every stable marker, found a block at a time (no (F, k, 3) copy)
        complete = next((block.start + found[0] for block in frame_blocks(n_frames)
                         if len(found := np.flatnonzero(np.isfinite(take.positions[block, columns]).all(axis=(1, 2))))),
                        None)
        if complete is None:
            raise FaceDriveError(
                f"{take.source}: no frame holds all stable markers ({quoted_list(names)}); pass reference="
            )
        ref = take.positions[complete, columns]
    elif isinstance(reference, (int, np.integer)) and not isinstance(reference, bool):
        if not -n_frames <= reference < n_frames:
            raise FaceDriveError(f"reference: frame {reference} is outside the take's {n_frames} frames")
        ref = take.positions[reference, columns]
    else:
        ref_all = np.asarray(reference, dtype=np.float64)
        if ref_all.shape != (take.n_markers, 3):
            raise FaceDriveError(
                f"reference: expected a frame index or ({take.n_markers}, 3) positions, got shape {ref_all.shape}"
            )
        ref = ref_all[columns]
    if np.isfinite(ref).all(axis=1).sum() < 3:
        raise FaceDriveError("reference: fewer than 3 stable markers are present in the reference pose")
    if out is None:
        out = np.empty_like(take.positions)
    elif not (isinstance(out, np.ndarray) and out.shape == take.positions.shape and out.dtype == np.float64
              and out.flags.writeable):
        raise FaceDriveError(f"out: expected a writeable float64 array of shape {take.positions.shape}")
    # without poses, each block's are let go once the block is stabilised
    block_rows = n_frames if poses else min(n_frames, frame_blocks(n_frames)[0].stop)
    rotations, translations, residual = np.empty((block_rows, 3, 3)), np.empty((block_rows, 3)), np.empty(block_rows)
    valid = np.empty(n_frames, dtype=bool)
    # in blocks of frames: the fit's temporaries and the whole take's (p - t) would be more full copies of
    # the take beside the result; each block is fitted before it is overwritten (out may be the take itself)
    for block in frame_blocks(n_frames):
        rows = block if poses else slice(0, min(block.stop, n_frames) - block.start)
        stable = take.positions[block, columns]
        _, rotations[rows], translations[rows], valid[block] = _procrustes(ref, stable, None, with_scale=False)
        fitted = np.einsum("fij,kj->fki", rotations[rows], ref) + translations[rows, None, :]
        error = ((fitted - stable) ** 2).sum(axis=-1)
        used = np.isfinite(error)
        with np.errstate(invalid="ignore", divide="ignore"):
            residual[rows] = np.sqrt(np.where(used, error, 0.0).sum(axis=1) / used.sum(axis=1))
        out[block] = np.einsum("fji,fmj->fmi", rotations[rows], take.positions[block] - translations[rows, None, :])
    if not valid.any():
        raise FaceDriveError(
            f"{take.source}: no frame has 3 non-collinear stable markers present; cannot stabilise"
        )
    if poses:
        residual = np.where(valid, residual, np.nan)
    else:
        rotations = translations = residual = None
    return Stabilisation(
        take=replace(take, positions=out, source=f"{take.source} (stabilised)"),
        rotations=rotations,
        translations=translations,
        valid=valid,
        residual=residual,
        stable_markers=list(names),
        reference=ref.copy(),
    )


def repose(vertices, rotations, translations) -> np.ndarray:
    """Apply per-frame rigid head motion to vertices: ``R_f v + t_f``.

    Parameters
    ----------
    vertices : (F, N, 3) or (N, 3) array
        Driven meshes per frame, or one mesh for every frame.
    rotations : (F, 3, 3) array
    translations : (F, 3) array
        From :class:`Stabilisation` (in the take's frame and units), or mapped into the
        mesh's frame with :meth:`facedrive.motion.Retargeter.pose_to_mesh`.

    Returns
    -------
    (F, N, 3) array

    Examples
    --------
    >>> import numpy as np
    >>> from facedrive.motion import repose
    >>> R = np.stack([np.eye(3), np.diag([-1.0, -1.0, 1.0])])
    >>> repose(np.array([[1.0, 0.0, 0.0]]), R, np.zeros((2, 3)))[:, 0].tolist()
    [[1.0, 0.0, 0.0], [-1.0, 0.0, 0.0]]
    """
    rotations = np.asarray(rotations, dtype=np.float64)
    translations = np.asarray(translations, dtype=np.float64)
    vertices = np.asarray(vertices, dtype=np.float64)
    if rotations.ndim != 3 or rotations.shape[1:] != (3, 3):
        raise FaceDriveError(f"rotations: expected shape (F, 3, 3), got {rotations.shape}")
    n_frames = rotations.shape[0]
    if translations.shape != (n_frames, 3):
        raise FaceDriveError(f"translations: expected shape ({n_frames}, 3), got {translations.shape}")
    if vertices.ndim == 2 and vertices.shape[1] == 3:
        return np.einsum("fij,nj->fni", rotations, vertices) + translations[:, None, :]
    if vertices.ndim == 3 and vertices.shape[0] == n_frames and vertices.shape[2] == 3:
        return np.einsum("fij,fnj->fni", rotations, vertices) + translations[:, None, :]
    raise FaceDriveError(f"vertices: expected shape ({n_frames}, N, 3) or (N, 3), got {vertices.shape}")
