"""Retargeting: carry an actor's marker motion onto a different face mesh.

The paper drives a mesh with motion data placed *on its own* feature vertices and names
retargeting as future work. With real mocap two things differ: the actor's markers do not
sit exactly on the mesh's feature vertices, and the actor's face is not the mesh's face
(size, proportions, and the coordinate frame of the capture volume). This module handles
both by transferring *displacements* rather than positions.

Method
------
Let ``a_j`` be marker j on the actor's neutral face (a chosen frame, or the NaN-aware mean
of a neutral frame range: :func:`neutral_pose`), ``p_fj`` the (head-stabilised) marker in
frame f, and ``x_j`` the mesh's feature vertex the marker drives. The retargeted feature
position is

    y_fj = x_j + s_j R (p_fj - a_j)

* ``R`` (optional, ``align=True``) rotates the actor's frame into the mesh's: the rotation
  of the least-squares similarity (Umeyama) fit of the neutral markers ``a`` onto ``x``.
  Without it the two frames are assumed to share their axes.
* ``s_j`` scales displacements to the mesh's size. ``'none'``: 1 (the take must already be
  in the mesh's units). ``'global'``: one ratio of marker-set sizes,
  ``s = rms_j |x_j - x_bar| / rms_j |a_j - a_bar|``, which also absorbs a unit change
  (mm -> cm). ``'region'``: the same ratio within each named region (brows, eyes, nose,
  mouth, jaw, cheeks, ...), so a wider mouth or a longer jaw scales its own motion;
  markers in no region, and regions whose spread is undefined (fewer than two markers),
  use the global ratio.

Limits
------
The map is linear and per-marker: it transfers the *amount* of motion, scaled, but not its
anatomy. A face whose mouth opens along a different direction relative to its shape, or
whose features are placed differently (a marker half a centimetre off the mesh vertex it
drives), gets the actor's direction of motion, rotated once for the whole face; no
per-region rotation, no non-rigid correspondence, and no expression-space (blendshape)
retargeting. Region scales from few markers (an eye with six) are noisy. Displacements are
measured from one neutral: a neutral frame that is not truly neutral biases every frame.
On the synthetic ICT takes (:mod:`facedrive.motion.synthetic`) expression blendshapes are
the same deltas for every identity, so there the ideal map keeps displacements unchanged
up to the actor's overall scale; real faces are not that kind.
"""

from __future__ import annotations

import numpy as np

from ..errors import FaceDriveError, one_of, quoted_list
from .io import Take, frame_blocks
from .stabilise import _procrustes

__all__ = ["Retargeter", "neutral_pose", "SCALINGS"]

#: The displacement scalings :class:`Retargeter` offers.
SCALINGS = ("none", "global", "region")


def neutral_pose(positions, frames=0, marker_names=None) -> np.ndarray:
    """The actor's neutral marker positions: one frame, or the NaN-aware mean of several.

    Parameters
    ----------
    positions : Take or (F, m, 3) array
        Best a head-stabilised take (otherwise head motion blurs the mean).
    frames : int, slice or sequence of int
        The neutral frame(s).
    marker_names : list of str, optional
        Names for error messages (taken from the Take when one is given).

    Returns
    -------
    (m, 3) array

    Examples
    --------
    >>> import numpy as np
    >>> from facedrive.motion import neutral_pose
    >>> p = np.array([[[0.0, 0, 0]], [[2.0, 0, 0]], [[np.nan] * 3]])
    >>> neutral_pose(p, frames=slice(0, 3)).tolist()
    [[1.0, 0.0, 0.0]]
    """
    if isinstance(positions, Take):
        marker_names = positions.marker_names
        positions = positions.positions
    positions = np.asarray(positions, dtype=np.float64)
    if positions.ndim != 3 or positions.shape[2] != 3:
        raise FaceDriveError(f"positions: expected shape (F, m, 3), got {positions.shape}")
    n_frames = positions.shape[0]
    if isinstance(frames, (int, np.integer)) and not isinstance(frames, bool):
        if not -n_frames <= frames < n_frames:
            raise FaceDriveError(f"frames: neutral frame {frames} is outside the take's {n_frames} frames")
        chosen = positions[[frames]]
    else:
        try:
            chosen = positions[frames] if isinstance(frames, slice) else positions[np.asarray(frames, dtype=np.int64)]
        except IndexError:
            raise FaceDriveError(f"frames: neutral frames outside the take's {n_frames} frames") from None
    if chosen.shape[0] == 0:
        raise FaceDriveError("frames: no neutral frame selected")
    seen = np.isfinite(chosen).all(axis=2).any(axis=0)
    if not seen.all():
        absent = np.flatnonzero(~seen)
        names = [marker_names[j] for j in absent] if marker_names is not None else [str(j) for j in absent]
        raise FaceDriveError(
            f"frames: {len(absent)} markers are missing in every neutral frame: {quoted_list(names)}"
        )
    with np.errstate(invalid="ignore"):
        return np.nanmean(chosen, axis=0)


def _rms_spread(points: np.ndarray) -> float:
    return float(np.sqrt(((points - points.mean(axis=0)) ** 2).sum(axis=1).mean()))


class Retargeter:
    """Transfer marker displacements from an actor's neutral onto a mesh's feature vertices.

    See the module docstring for the method and its limits.

    Parameters
    ----------
    actor_neutral : (m, 3) array
        The actor's neutral marker positions (in the stabilised take's frame and units).
    mesh_feature_positions : (m, 3) array
        The mesh's feature vertices, in marker order (``mesh.vertices[vertex_indices]``).
    scaling : {'global', 'region', 'none'}
    regions : dict of str -> sequence of int or str, optional
        Region name -> its markers (column indices, or names with ``marker_names``). Needed
        for ``scaling='region'``.
    align : bool
        Rotate displacements from the actor's frame into the mesh's (the rotation of a
        similarity fit of the neutral markers onto the mesh vertices).
    marker_names : list of str, optional
        Marker names, to give regions by name.

    Attributes
    ----------
    rotation : (3, 3)
        Actor frame -> mesh frame (identity without ``align``).
    global_scale : float
    scales : (m,) per-marker displacement scale
    region_scales : dict of str -> float

    Examples
    --------
    >>> import numpy as np
    >>> from facedrive.motion import Retargeter
    >>> actor = np.random.default_rng(0).normal(size=(8, 3)) * 10.0     # mm
    >>> mesh = actor / 10.0                                              # the same face in cm
    >>> retarget = Retargeter(actor, mesh, scaling="global")
    >>> frame = actor + [5.0, 0.0, 0.0]                                  # 5 mm to the right
    >>> bool(np.allclose(retarget.apply(frame), mesh + [0.5, 0.0, 0.0]))
    True
    """

    def __init__(self, actor_neutral, mesh_feature_positions, scaling: str = "global", regions=None,
                 align: bool = True, marker_names=None):
        actor = np.asarray(actor_neutral, dtype=np.float64)
        mesh = np.asarray(mesh_feature_positions, dtype=np.float64)
        if actor.ndim != 2 or actor.shape[1] != 3:
            raise FaceDriveError(f"actor_neutral: expected shape (m, 3), got {actor.shape}")
        if mesh.shape != actor.shape:
            raise FaceDriveError(
                f"mesh_feature_positions: expected shape {actor.shape} (one per marker), got {mesh.shape}"
            )
        if not np.isfinite(actor).all():
            raise FaceDriveError("actor_neutral: every marker needs a finite neutral position")
        if not np.isfinite(mesh).all():
            raise FaceDriveError("mesh_feature_positions: holds NaN or infinite values")
        one_of(scaling, SCALINGS, "scaling")
        if len(actor) < 3:
            raise FaceDriveError(f"actor_neutral: at least 3 markers are needed, got {len(actor)}")
        self.actor_neutral = actor
        self.mesh_feature_positions = mesh
        self.scaling = scaling
        actor_spread, mesh_spread = _rms_spread(actor), _rms_spread(mesh)
        if actor_spread == 0 or mesh_spread == 0:
            raise FaceDriveError("retarget: the neutral markers or the mesh feature vertices all coincide")
        self.global_scale = mesh_spread / actor_spread if scaling != "none" else 1.0
        if align:
            _, rotation, _, valid = _procrustes(actor, mesh, None, with_scale=True)
            if not valid:
                raise FaceDriveError("retarget: the neutral markers are collinear; cannot align the frames")
            self.rotation = rotation
        else:
            self.rotation = np.eye(3)
        self.region_scales: dict[str, float] = {}
        self.scales = np.full(len(actor), self.global_scale)
        if scaling == "region":
            if not regions:
                raise FaceDriveError("regions: scaling='region' needs regions= (region name -> markers)")
            owner: dict[int, str] = {}
            for region, members in dict(regions).items():
                columns = self._columns(region, members, marker_names, len(actor))
                for c in columns:
                    if c in owner:
                        raise FaceDriveError(
                            f"regions: marker {c} is in both region '{owner[c]}' and region '{region}'"
                        )
                    owner[c] = region
                spreads = (_rms_spread(actor[columns]), _rms_spread(mesh[columns])) if len(columns) >= 2 else (0, 0)
                scale = spreads[1] / spreads[0] if spreads[0] > 0 and spreads[1] > 0 else self.global_scale
                self.region_scales[region] = scale
                self.scales[columns] = scale
        elif regions is not None and scaling != "region":
            raise FaceDriveError(f"regions: only used with scaling='region', not '{scaling}'")
        # mesh-frame image of the actor's neutral centroid, for pose_to_mesh
        self._actor_centre = actor.mean(axis=0)
        self._mesh_centre = mesh.mean(axis=0)

    @staticmethod
    def _columns(region, members, marker_names, n_markers: int) -> np.ndarray:
        members = list(members)
        if not members:
            raise FaceDriveError(f"regions: region '{region}' has no markers")
        if all(isinstance(m, str) for m in members):
            if marker_names is None:
                raise FaceDriveError(f"regions: region '{region}' names markers; pass marker_names=")
            lookup = {n: i for i, n in enumerate(marker_names)}
            absent = [m for m in members if m not in lookup]
            if absent:
                raise FaceDriveError(f"regions: region '{region}' names unknown markers {quoted_list(absent)}")
            return np.array([lookup[m] for m in members], dtype=np.int64)
        columns = np.asarray(members)
        if columns.dtype.kind not in "iu":
            raise FaceDriveError(f"regions: region '{region}' must list marker indices or names")
        if (columns < 0).any() or (columns >= n_markers).any():
            raise FaceDriveError(f"regions: region '{region}' has marker indices outside 0..{n_markers - 1}")
        return columns.astype(np.int64)

    def apply(self, positions, *, out=None) -> np.ndarray:
        """Retargeted feature-vertex positions ``x_j + s_j R (p_fj - a_j)``.

        Parameters
        ----------
        positions : (m, 3) or (F, m, 3) array
            Stabilised actor marker positions; NaN (missing) stays NaN.
        out : (F, m, 3) float64 array, optional
            Where an (F, m, 3) result goes; may be ``positions`` itself (retargeted in place,
            no second copy of a long take). Default: a new array.

        Returns
        -------
        array of the same shape, in the mesh's frame and units
        """
        positions = np.asarray(positions, dtype=np.float64)
        m = len(self.actor_neutral)
        if positions.shape[-2:] != (m, 3) or positions.ndim not in (2, 3):
            raise FaceDriveError(f"positions: expected shape ({m}, 3) or (F, {m}, 3), got {positions.shape}")
        if positions.ndim == 2:
            return self._retargeted(positions)
        if out is None:
            out = np.empty_like(positions)
        elif not (isinstance(out, np.ndarray) and out.shape == positions.shape and out.dtype == np.float64
                  and out.flags.writeable):
            raise FaceDriveError(f"out: expected a writeable float64 array of shape {positions.shape}")
        # in blocks of frames: the whole take's temporaries would be three more copies of it
        for block in frame_blocks(len(positions)):
            out[block] = self._retargeted(positions[block])
        return out

    def _retargeted(self, positions: np.ndarray) -> np.ndarray:
        displacement = (positions - self.actor_neutral) @ self.rotation.T
        return self.mesh_feature_positions + self.scales[:, None] * displacement

    def pose_to_mesh(self, rotations, translations) -> tuple[np.ndarray, np.ndarray]:
        """Express head poses measured in the actor's frame in the mesh's frame.

        The actor frame maps to the mesh frame by ``M(p) = c R (p - a_bar) + x_bar`` (``c``
        the global scale, ``a_bar``, ``x_bar`` the neutral and feature centroids); a head
        motion ``p -> R_f p + t_f`` becomes ``M o (R_f, t_f) o M^-1``. Pass the result to
        :func:`facedrive.motion.repose` to give driven meshes the actor's head motion.

        Parameters
        ----------
        rotations : (F, 3, 3)
        translations : (F, 3)

        Returns
        -------
        rotations : (F, 3, 3)
        translations : (F, 3)
        """
        rotations = np.asarray(rotations, dtype=np.float64)
        translations = np.asarray(translations, dtype=np.float64)
        if rotations.ndim != 3 or rotations.shape[1:] != (3, 3) or translations.shape != (len(rotations), 3):
            raise FaceDriveError(
                f"pose_to_mesh: expected rotations (F, 3, 3) and translations (F, 3), got "
                f"{rotations.shape} and {translations.shape}"
            )
        align = self.rotation
        mesh_rotations = align @ rotations @ align.T
        # M^-1(y) = R^T (y - x_bar) / c + a_bar; then R_f, t_f; then M
        moved_centre = np.einsum("fij,j->fi", rotations, self._actor_centre) + translations
        mesh_translations = (
            self.global_scale * (moved_centre - self._actor_centre) @ align.T
            + self._mesh_centre
            - np.einsum("fij,j->fi", mesh_rotations, self._mesh_centre)
        )
        return mesh_rotations, mesh_translations
