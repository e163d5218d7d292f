"""Automatic choices for a real take: stable markers, neutral frames and marker regions.

A real capture comes with none of the things the synthetic take gives for free: its marker
names are its own, it does not start in a neutral pose, and no one has grouped its markers
into regions. Each function here makes one of those choices from the take itself and
returns what it chose with the number that justifies it, so that the caller can print it
and a user can override it.

* :func:`choose_stable_markers`: the most rigid subset, the markers whose pairwise
  distances vary least over the take (at least four, spread out; forehead and nose bridge
  favoured; jaw, lip, mouth and chin markers never chosen).
* :func:`choose_neutral_frames`: after stabilisation, the window of frames closest to the
  per-marker median pose (in a take of expressions that return to rest, the median of
  each marker is its rest position).
* :func:`marker_regions`: regions of the marker layout by Ward clustering of the neutral
  positions, for per-region displacement scaling.
"""

from __future__ import annotations

import re
import warnings
from dataclasses import dataclass

import numpy as np

from ..errors import FaceDriveError, positive_int
from .io import Take

__all__ = ["StableChoice", "NeutralChoice", "choose_stable_markers", "choose_neutral_frames", "marker_regions",
           "NEUTRAL_AUTO"]

#: The value of ``neutral_frames`` / ``--neutral-frames`` that asks for the automatic choice.
NEUTRAL_AUTO = "auto"

# Markers that move with the jaw or the lips are never stable; forehead and nose bridge are
# the textbook rigid set (Vicon and Faceware both put their head-stabilisation markers there).
_NEVER_STABLE = re.compile(r"jaw|lip|mouth|chin", re.IGNORECASE)
_FAVOURED = re.compile(r"fore_?head|bridge|temple|nosetop|nose_?top|glabella", re.IGNORECASE)
_FAVOUR = 0.8  # a favoured marker's variation counts this much (a tie-breaker, not a rule)


@dataclass(frozen=True)
class StableChoice:
    """What :func:`choose_stable_markers` chose.

    Attributes
    ----------
    names : list of str
    residual : float
        RMS over the take of the chosen markers' pairwise-distance deviation from their
        median, in the take's units: how far from rigid the set is.
    """

    names: list
    residual: float

    def __str__(self) -> str:
        return f"stable markers (auto): {', '.join(self.names)}; rigidity residual {self.residual:.3g}"


@dataclass(frozen=True)
class NeutralChoice:
    """What :func:`choose_neutral_frames` chose.

    Attributes
    ----------
    frames : slice
    distance : float
        RMS distance of the window's mean pose from the per-marker median pose.
    median_distance : float
        The same for the take's median frame, for scale.
    """

    frames: slice
    distance: float
    median_distance: float

    def __str__(self) -> str:
        return (f"neutral frames (auto): {self.frames.start}:{self.frames.stop}, {self.distance:.3g} from the "
                f"median pose (a typical frame is {self.median_distance:.3g} away)")


def _pair_variation(positions: np.ndarray) -> np.ndarray:
    """(M, M) RMS deviation of each marker pair's distance from its median over the frames.

    One marker's row at a time: all pairs at once would hold (F, M, M, 3) differences, 4 GB
    for a 100,000-frame take of 41 markers; a row holds one (F, M, 3) block.
    """
    variation = np.empty((positions.shape[1], positions.shape[1]))
    with np.errstate(invalid="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # a pair never seen together: inf below
        for i in range(positions.shape[1]):  # a loop over markers, never over frames
            squared = np.zeros(positions.shape[:2])
            for axis in range(3):  # (F, M) blocks only, no (F, M, 3) difference
                squared += (positions[:, i:i + 1, axis] - positions[:, :, axis]) ** 2
            distances = np.sqrt(squared)  # (F, M)
            deviation = distances - np.nanmedian(distances, axis=0)
            variation[i] = np.sqrt(np.nanmean(deviation**2, axis=0))
    return np.where(np.isfinite(variation), variation, np.inf)


def choose_stable_markers(take: Take, count: int = 6, *, minimum: int = 4) -> StableChoice:
    """The most rigid subset of a take's markers, for head stabilisation.

    Greedy: start from the most rigid pair, then add the marker whose distances to the
    chosen ones vary least, until ``count``. A marker that would make the set nearly
    collinear (its smallest spread under 15 % of its largest) is passed over, so the set
    stays spread out enough to fix a rotation.

    Parameters
    ----------
    take : Take
    count : int
        Markers to choose.
    minimum : int
        Refuse the take when fewer usable markers exist.

    Returns
    -------
    StableChoice

    Examples
    --------
    >>> import numpy as np
    >>> from facedrive.motion import Take
    >>> rng = np.random.default_rng(0)
    >>> head = rng.normal(size=(5, 3)) * 50                       # five rigid markers
    >>> frames = np.repeat(head[None], 40, axis=0)
    >>> jaw = frames[:, :1] + rng.normal(size=(40, 1, 3)) * 5     # one that moves
    >>> take = Take(np.concatenate([frames, jaw], axis=1), ["a", "b", "c", "d", "e", "f"], 30.0)
    >>> sorted(choose_stable_markers(take, count=5).names)
    ['a', 'b', 'c', 'd', 'e']
    """
    if not isinstance(take, Take):
        raise FaceDriveError(f"take: expected a facedrive.motion.Take, got {type(take).__name__}")
    count = positive_int(count, "count", minimum=3)
    minimum = positive_int(minimum, "minimum", minimum=3)
    allowed = np.array([not _NEVER_STABLE.search(n) for n in take.marker_names])
    seen = take.present.mean(axis=0) >= 0.5
    usable = np.flatnonzero(allowed & seen)
    if len(usable) < minimum:
        raise FaceDriveError(
            f"{take.source}: only {len(usable)} markers are neither jaw / lip markers nor mostly missing; "
            f"at least {minimum} are needed to choose stable markers (pass --stable-markers)"
        )
    positions = take.positions if len(usable) == take.n_markers else take.positions[:, usable]
    variation = _pair_variation(positions)
    favour = np.array([_FAVOUR if _FAVOURED.search(take.marker_names[c]) else 1.0 for c in usable])
    score = variation * np.sqrt(favour[:, None] * favour[None, :])
    np.fill_diagonal(score, np.inf)
    with np.errstate(invalid="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        typical = np.nanmedian(positions, axis=0)  # (k, 3), for the spread test
    a, b = np.unravel_index(int(np.argmin(score)), score.shape)
    chosen = [int(a), int(b)]
    while len(chosen) < min(count, len(usable)):
        cost = score[:, chosen].mean(axis=1)
        cost[chosen] = np.inf
        added = False
        for candidate in np.argsort(cost, kind="stable"):
            if not np.isfinite(cost[candidate]):
                break
            trial = chosen + [int(candidate)]
            if len(trial) >= 3 and not _spread(typical[trial]):
                continue
            chosen = trial
            added = True
            break
        if not added:
            break
    if len(chosen) < minimum:
        raise FaceDriveError(f"{take.source}: could not find {minimum} spread-out rigid markers (found "
                             f"{len(chosen)}); pass --stable-markers")
    sub = variation[np.ix_(chosen, chosen)]
    residual = float(np.sqrt((sub[np.triu_indices(len(chosen), 1)] ** 2).mean()))
    return StableChoice([take.marker_names[usable[c]] for c in chosen], residual)


def _spread(points: np.ndarray) -> bool:
    centred = points - points.mean(axis=0)
    singular = np.linalg.svd(centred, compute_uv=False)
    return bool(singular[1] >= 0.15 * singular[0])


def choose_neutral_frames(positions, frame_rate: float, window_seconds: float = 0.25) -> NeutralChoice:
    """The window of frames closest to the per-marker median pose.

    Parameters
    ----------
    positions : (F, m, 3) array
        Head-stabilised marker positions (NaN where missing).
    frame_rate : float
    window_seconds : float
        Length of the window averaged into the neutral (a quarter second smooths capture
        jitter and is short enough to sit inside one held rest pose).

    Returns
    -------
    NeutralChoice

    Examples
    --------
    >>> import numpy as np
    >>> rest = np.zeros((1, 3, 3))
    >>> take = np.concatenate([rest + 1.0] * 20 + [rest] * 40 + [rest + 2.0] * 10)   # rest at 20..59
    >>> choice = choose_neutral_frames(take, frame_rate=40.0)
    >>> 20 <= choice.frames.start and choice.frames.stop <= 60
    True
    """
    from ..errors import positive_number

    positions = np.asarray(positions, dtype=np.float64)
    if positions.ndim != 3 or positions.shape[2] != 3:
        raise FaceDriveError(f"positions: expected shape (F, m, 3), got {positions.shape}")
    frame_rate = positive_number(frame_rate, "frame_rate")
    window = max(1, min(positions.shape[0], int(round(positive_number(window_seconds, "window_seconds")
                                                      * frame_rate))))
    present = np.isfinite(positions).all(axis=2)
    enough = present.sum(axis=1) >= max(3, int(np.ceil(0.8 * positions.shape[1])))
    if not enough.any():
        raise FaceDriveError("positions: no frame has 80 % of the markers present; cannot choose a neutral")
    with np.errstate(invalid="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN frames: excluded just below
        median = np.nanmedian(positions[enough], axis=0)
        offset = np.sqrt(np.nanmean(((positions - median) ** 2).sum(axis=2), axis=1))  # (F,)
    offset = np.where(enough, offset, np.inf)
    # mean over each window by a cumulative sum; a window with a bad frame is out
    finite = np.isfinite(offset)
    cumulative = np.concatenate([[0.0], np.cumsum(np.where(finite, offset, 0.0))])
    bad = np.concatenate([[0], np.cumsum(~finite)])
    means = (cumulative[window:] - cumulative[:-window]) / window
    means[(bad[window:] - bad[:-window]) > 0] = np.inf
    start = int(np.argmin(means))
    chosen = slice(start, start + window)
    with np.errstate(invalid="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        mean_pose = np.nanmean(positions[chosen], axis=0)
        distance = float(np.sqrt(np.nanmean(((mean_pose - median) ** 2).sum(axis=1))))
    return NeutralChoice(chosen, distance, float(np.median(offset[finite])))


def marker_regions(neutral, marker_names, n_regions: int = 6) -> dict[str, list[str]]:
    """Group markers into regions of the layout for per-region scaling (Ward clustering).

    Parameters
    ----------
    neutral : (m, 3) array
        Marker positions in a neutral pose.
    marker_names : list of str
    n_regions : int
        How many regions; each gets at least two markers (smaller clusters join the nearest).

    Returns
    -------
    dict of str -> list of str
        ``region_1``, ... ordered from the top of the face down (by mean height, y).

    Examples
    --------
    >>> import numpy as np
    >>> top = np.array([[0, 10, 0], [1, 10, 0], [0, 11, 0]]); bottom = top - [0, 10, 0]
    >>> marker_regions(np.concatenate([top, bottom]), list("abcdef"), n_regions=2)
    {'region_1': ['a', 'b', 'c'], 'region_2': ['d', 'e', 'f']}
    """
    from scipy.cluster.hierarchy import fcluster, linkage

    neutral = np.asarray(neutral, dtype=np.float64)
    names = list(marker_names)
    if neutral.ndim != 2 or neutral.shape != (len(names), 3):
        raise FaceDriveError(f"neutral: expected shape ({len(names)}, 3), got {neutral.shape}")
    n_regions = positive_int(n_regions, "n_regions")
    if len(names) < 2 * n_regions:
        raise FaceDriveError(f"n_regions: {n_regions} regions of at least two markers need {2 * n_regions} "
                             f"markers, got {len(names)}")
    labels = fcluster(linkage(neutral, method="ward"), t=n_regions, criterion="maxclust")
    centres = {lab: neutral[labels == lab].mean(axis=0) for lab in np.unique(labels)}
    for lab in list(centres):  # a lone marker joins the nearest region
        members = np.flatnonzero(labels == lab)
        if len(members) < 2:
            others = [o for o in centres if o != lab]
            nearest = min(others, key=lambda o: np.linalg.norm(centres[o] - neutral[members[0]]))
            labels[members] = nearest
            del centres[lab]
    order = sorted(centres, key=lambda lab: -centres[lab][1])
    return {f"region_{i + 1}": [names[j] for j in np.flatnonzero(labels == lab)] for i, lab in enumerate(order)}
