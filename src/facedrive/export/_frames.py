"""Checks shared by every animation writer: the frames array and the output suffix."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import FaceDriveError
from ..mesh import Mesh

def _checked_frames(mesh: Mesh, frames, name: str = "frames", *, keep_float: bool = False) -> np.ndarray:
    """``frames`` as a checked (F, N, 3) float64 array; with ``keep_float``, float32 frames stay float32."""
    try:
        frames = np.asarray(frames)
        if not (keep_float and frames.dtype in (np.float32, np.float64)):
            frames = frames.astype(np.float64)
    except (TypeError, ValueError) as exc:
        raise FaceDriveError(f"{name}: not a numeric array ({exc})") from None
    if frames.ndim == 2:
        frames = frames[None]
    n = mesh.n_vertices
    if frames.ndim != 3 or frames.shape[1:] != (n, 3):
        raise FaceDriveError(f"{name}: expected shape (F, {n}, 3) for the {n}-vertex mesh, got {frames.shape}")
    if frames.shape[0] == 0:
        raise FaceDriveError(f"{name}: the animation has no frames")
    bad = ~np.isfinite(frames).all(axis=(1, 2))
    if bad.any():
        raise FaceDriveError(
            f"{name}: {int(bad.sum())} frames hold NaN or infinite coordinates "
            f"(first: frame {int(np.flatnonzero(bad)[0])})"
        )
    return frames


def _checked_suffix(path: Path, allowed: tuple[str, ...], what: str) -> None:
    if path.suffix.lower() not in allowed:
        raise FaceDriveError(f"{path}: a {what} must end in {' or '.join(allowed)}")
