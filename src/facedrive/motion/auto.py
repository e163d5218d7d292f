"""Automatic choices for a real take: stable markers, neutral frames and marker regions.

A real capture comes with none of the things the synthetic take gives for free: its marker
names are its own, it does not start in a neutral pose, and no one has grouped its markers
into regions. Each function here makes one of those choices from the take itself and
returns what it chose with the number that justifies it, so that the caller can print it
and a user can override it.

* :func:`choose_stable_markers`: the most rigid subset, the markers whose pairwise
  distances vary least over the take (at least four, spread out; forehead and nose bridge
  favoured; jaw, lip, mouth and chin markers never chosen).
* :func:`choose_neutral_frames`: after stabilisation, the held pose whose marker layout the
  mesh's own marker points reach by the smoothest warp (the residual of a fit of smooth
  warps of the mesh's layout), or, by policy, a similarity-fit residual, a pose-density
  score or the window closest to the per-marker median pose; the candidates' disagreement
  is reported. :func:`held_pose` averages the chosen frames into the actor's neutral.
* :func:`marker_regions`: regions of the marker layout by Ward clustering of the neutral
  positions, for per-region displacement scaling.
"""

from __future__ import annotations

import re
import warnings
from dataclasses import dataclass, field

import numpy as np

from ..errors import FaceDriveError, positive_int
from .io import Take

__all__ = ["StableChoice", "NeutralChoice", "choose_stable_markers", "choose_neutral_frames", "held_pose",
           "marker_regions", "NEUTRAL_AUTO", "NEUTRAL_POLICIES", "NEUTRAL_TERMS", "DEFAULT_NEUTRAL_POLICY"]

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
    #: The take's units, in which ``residual`` is given.
    units: str = ""

    def __str__(self) -> str:
        unit = f" {self.units}" if self.units else ""
        return f"stable markers (auto): {', '.join(self.names)}; rigidity residual {self.residual:.3g}{unit}"


#: The scores a neutral policy adds up (see :func:`choose_neutral_frames`).
NEUTRAL_TERMS = ("shape", "mesh", "density", "median")
#: The policies ``--neutral-frames`` takes by name; any sum of :data:`NEUTRAL_TERMS` joined by ``+`` also runs.
NEUTRAL_POLICIES = ("shape", "shape+density", "mesh+density", "mesh", "density", "median")
#: The policy of ``neutral_frames="auto"``, chosen by benchmarks/bench_neutral.py (docs/animation.md).
DEFAULT_NEUTRAL_POLICY = "shape"

_HOLD_NOISE = 2.0  # a frame is still in the held pose within this many times the window's scatter
_NEIGHBOURHOOD_S = 0.5  # density: distance to the k-th nearest frame, k = half a second of frames
_MAX_DENSITY_FRAMES = 2000  # density on at most this many (evenly strided) frames: O(F^2) memory and time
_DISAGREE_TYPICAL = 0.5  # candidates disagree when their poses are this far apart, as a fraction of
_DISAGREE_SPREAD = 0.01  # ... a typical frame's distance from the neutral, or of the layout's size
_SHAPE_MODES = 0.4  # shape: the smooth warps are affine plus this fraction of the layout graph's smoothest modes
_SHAPE_NEIGHBOURS = 8  # ... of a graph joining each of the mesh's marker points to this many nearest ones
_MESH_TERMS = ("shape", "mesh")  # the scores that need the mesh's marker points


@dataclass(frozen=True)
class NeutralChoice:
    """What :func:`choose_neutral_frames` chose.

    Attributes
    ----------
    frames : slice
    policy : str
        The policy that chose ``frames`` (scores joined by ``+``, as run: without mesh
        points the ``shape`` and ``mesh`` terms are left out).
    confidence : float
        In [0, 1]: ``(rival - chosen) / (typical rival - chosen)`` of the policy's window
        scores, where the rivals are the windows of another pose (as far from the chosen one
        as makes candidates disagree): 0 when another pose scores as well as the chosen
        window, 1 when the best other pose scores like a typical one (or there is none).
    distance : float
        RMS distance of the window's mean pose from the per-marker median pose.
    median_distance : float
        A typical frame's RMS distance from the chosen neutral, for scale.
    candidates : dict of str -> slice
        The held pose each policy of :data:`NEUTRAL_POLICIES` that could run would choose.
    disagreeing : tuple of str
        Single-score candidates whose pose is far from the chosen one's (see :func:`choose_neutral_frames`).
    units : str
        The positions' units, for the printed distances ("" when not known).
    """

    frames: slice
    policy: str
    confidence: float
    distance: float
    median_distance: float
    candidates: dict = field(default_factory=dict)
    disagreeing: tuple = ()
    units: str = ""

    def __str__(self) -> str:
        unit = f" {self.units}" if self.units else ""
        return (f"neutral frames (auto): {self.frames.start}:{self.frames.stop} by {self.policy}, confidence "
                f"{self.confidence:.2f}; {self.distance:.3g}{unit} RMS from the median pose (a typical frame is "
                f"{self.median_distance:.3g}{unit} from this neutral)")

    @property
    def warning(self) -> str | None:
        """One line naming the candidates that chose a different pose, or None when they agree."""
        if not self.disagreeing:
            return None
        others = ", ".join(f"{name} {self.candidates[name].start}:{self.candidates[name].stop}"
                           for name in self.disagreeing)
        return (f"warning: the neutral candidates disagree ({self.policy} {self.frames.start}:{self.frames.stop}; "
                f"{others}); check the face is at rest there or pass --neutral-frames A:B")


#: Bytes of one (frames x markers) float64 block that the pair variation holds (it holds about nine).
_PAIR_BLOCK_BYTES = 1 << 20


def _pair_variation(positions: np.ndarray, columns: np.ndarray) -> np.ndarray:
    """(k, k) RMS deviation of each pair's distance (markers ``columns`` of ``positions``) from its median.

    One marker's row at a time, and that row's partners a few at a time: all pairs at once
    would hold (F, k, k, 3) differences, 4 GB for a 100,000-frame take of 41 markers, and a
    whole row (F, k) blocks of eight bytes a sample. Each block keeps at least two partners,
    so that its sums over the frames run in the same order as a whole row's (an (F, 1)
    column would be summed pairwise) and the result is the same to the bit.
    """
    k, n_frames = len(columns), positions.shape[0]
    per_block = max(2, _PAIR_BLOCK_BYTES // (8 * max(n_frames, 1)))
    groups = np.array_split(columns, max(1, k // per_block))  # each of at least per_block markers (or all k)
    variation = np.empty((k, k))
    with np.errstate(invalid="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # a pair never seen together: inf below
        for i, marker in enumerate(columns):  # a loop over markers, never over frames
            done = 0
            for group in groups:
                squared = np.zeros((n_frames, len(group)))
                for axis in range(3):  # (F, g) blocks only, no (F, g, 3) difference
                    squared += (positions[:, marker:marker + 1, axis] - positions[:, group, axis]) ** 2
                distances = np.sqrt(squared)  # (F, g)
                deviation = distances - np.nanmedian(distances, axis=0)
                variation[i, done:done + len(group)] = np.sqrt(np.nanmean(deviation**2, axis=0))
                done += len(group)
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
    seen = take.present_counts() / take.n_frames >= 0.5
    usable = np.flatnonzero(allowed & seen)
    if len(usable) < minimum:
        raise FaceDriveError(
            f"{take.source}: only {len(usable)} markers are neither jaw / lip markers nor mostly missing; "
            f"at least {minimum} are needed to choose stable markers (pass --stable-markers)"
        )
    variation = _pair_variation(take.positions, usable)  # no (F, k, 3) copy of the usable markers
    favour = np.array([_FAVOUR if _FAVOURED.search(take.marker_names[c]) else 1.0 for c in usable])
    score = variation * np.sqrt(favour[:, None] * favour[None, :])
    np.fill_diagonal(score, np.inf)
    with np.errstate(invalid="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        # (k, 3), for the spread test; a marker at a time (nanmedian copies what it is given)
        typical = np.array([np.nanmedian(take.positions[:, c], axis=0) for c in usable]).reshape(-1, 3)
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
    return StableChoice([take.marker_names[usable[c]] for c in chosen], residual, take.units or "")


def _spread(points: np.ndarray) -> bool:
    centred = points - points.mean(axis=0)
    singular = np.linalg.svd(centred, compute_uv=False)
    return bool(singular[1] >= 0.15 * singular[0])


def choose_neutral_frames(positions, frame_rate: float, window_seconds: float = 0.25, *, mesh_points=None,
                          policy: str = DEFAULT_NEUTRAL_POLICY, units: str = "") -> NeutralChoice:
    """The held pose most likely to be the actor's rest pose.

    Four scores rate every frame (lower: more like rest):

    * ``"shape"`` (the default): the RMS residual of the best fit of the frame's markers by
      a smooth warp of ``mesh_points``, the mesh's own marker points: an affine map plus
      the smoothest modes (40 % of the markers' count) of a graph joining each mesh point
      to its 8 nearest. The neutral mesh is the best evidence of what neutral looks like,
      and the actor's face differs from it smoothly (size, proportions), while an
      expression bends the layout locally (lips purse, brows lift), which no smooth warp
      follows. How often a pose is held does not enter, so a take that rests for 10 % of
      its length is scored as one that rests for 90 %.
    * ``"mesh"``: the residual of a similarity fit (Umeyama) onto ``mesh_points``; the
      identity difference that a smooth warp would absorb stays in it and can outweigh an
      expression.
    * ``"density"``: the RMS distance to the k-th nearest frame in pose (k: half a second of
      frames): a held pose is dense. The rest pose is held, but so is a held expression.
    * ``"median"``: RMS distance from the per-marker median pose. Right when the face
      rests for most of the take; wrong when one expression holds for most of it.

    A marker missing from a frame counts at its median residual, so dropouts do not make a
    frame look better. A policy names one score or a sum of them, each divided by its
    median window score; it picks the window (``window_seconds``) of lowest mean, which
    then grows to the whole held pose around it (the frames whose distance from its pose
    stays within twice the window's own scatter), so that the neutral averages the hold.
    A marker the chosen frames never see takes its neutral from the take's frames nearest
    their pose that see it (:func:`held_pose`). Without ``mesh_points`` the ``shape`` and
    ``mesh`` terms are left out. The held pose of each policy of :data:`NEUTRAL_POLICIES`
    that can run is returned in ``candidates``; the single-score candidates whose mean
    pose lies farther from the chosen one than half a typical frame's distance from it
    (and than 1 % of the marker layout's RMS size) are listed in ``disagreeing``.
    ``docs/animation.md`` has the measurements that chose the default
    (``benchmarks/bench_neutral.py``).

    Parameters
    ----------
    positions : (F, m, 3) array
        Head-stabilised marker positions (NaN where missing).
    frame_rate : float
    window_seconds : float
        Length of the window averaged into the neutral (a quarter second smooths capture
        jitter and is short enough to sit inside one held rest pose).
    mesh_points : (m, 3) array, optional
        The mesh's points the markers drive (in marker order, any frame and units).
    policy : str
        Scores of :data:`NEUTRAL_TERMS` joined by ``+`` (e.g. one of :data:`NEUTRAL_POLICIES`).
    units : str
        The positions' units, for the choice's printed distances.

    Returns
    -------
    NeutralChoice

    Examples
    --------
    >>> import numpy as np
    >>> rest = np.zeros((1, 3, 3))
    >>> take = np.concatenate([rest + 1.0] * 20 + [rest] * 40 + [rest + 2.0] * 10)   # rest at 20..59
    >>> choice = choose_neutral_frames(take, frame_rate=40.0, policy="median")
    >>> 20 <= choice.frames.start and choice.frames.stop <= 60
    True
    """
    from ..errors import positive_number

    positions = np.asarray(positions, dtype=np.float64)
    if positions.ndim != 3 or positions.shape[2] != 3:
        raise FaceDriveError(f"positions: expected shape (F, m, 3), got {positions.shape}")
    terms = _policy_terms(policy)
    n_frames, n_markers = positions.shape[:2]
    if mesh_points is not None:
        mesh_points = np.asarray(mesh_points, dtype=np.float64)
        if mesh_points.shape != (n_markers, 3) or not np.isfinite(mesh_points).all():
            raise FaceDriveError(f"mesh_points: expected {n_markers} finite points, shape ({n_markers}, 3), "
                                 f"got {mesh_points.shape}")
    frame_rate = positive_number(frame_rate, "frame_rate")
    window = max(1, min(n_frames, int(round(positive_number(window_seconds, "window_seconds") * frame_rate))))
    present = np.isfinite(positions).all(axis=2)
    enough = present.sum(axis=1) >= max(3, int(np.ceil(0.8 * n_markers)))
    if not enough.any():
        raise FaceDriveError("positions: no frame has 80 % of the markers present; cannot choose a neutral")
    if mesh_points is None:
        # without the mesh, the pose density (bench_neutral.py: worst take 1.60x the exact neutral's error, the
        # median's 4.08x)
        terms = [t for t in terms if t not in _MESH_TERMS] or ["density"]
    policy = "+".join(terms)

    scores = {"median": _window_means(_median_scores(positions, enough), window),
              "density": _window_means(_density_scores(positions, present, enough,
                                                       max(1, int(round(_NEIGHBOURHOOD_S * frame_rate)))), window)}
    if mesh_points is not None:
        scores["mesh"] = _window_means(_mesh_scores(positions, present, enough, mesh_points), window)
        scores["shape"] = _window_means(_shape_scores(positions, present, enough, mesh_points), window)
    if not np.isfinite(scores["median"]).any():
        raise FaceDriveError(f"positions: no window of {window} frames in which every frame has 80 % of the markers; "
                             f"cannot choose a neutral (pass the neutral frames)")
    normalised = {name: _normalised(values) for name, values in scores.items()}
    runnable = [p for p in dict.fromkeys([policy, *NEUTRAL_POLICIES]) if set(_policy_terms(p)) <= set(scores)]
    combined = {p: sum(normalised[t] for t in _policy_terms(p)) for p in runnable}
    # a window may miss a marker: its neutral comes from the take's frames nearest that pose that see it
    # (held_pose); refusing such windows sent short holds, which a dropout easily covers, to an expression
    starts = {name: int(np.argmin(values)) for name, values in combined.items()}
    candidates = {name: _held_run(positions, enough, slice(start, start + window)) for name, start in starts.items()}
    chosen = candidates[policy]
    with np.errstate(invalid="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # a marker missing in a whole window: left out
        poses = {name: np.nanmean(positions[s], axis=0) for name, s in candidates.items()}
        median = np.nanmedian(positions[enough], axis=0)
        neutral = poses[policy]
        distance = float(np.sqrt(np.nanmean(((neutral - median) ** 2).sum(axis=1))))
        typical = float(np.nanmedian(np.sqrt(np.nanmean(((positions[enough] - neutral) ** 2).sum(axis=2), axis=1))))
        spread = float(np.sqrt(np.nanmean(((median - np.nanmean(median, axis=0)) ** 2).sum(axis=1))))
        apart = {name: float(np.sqrt(np.nanmean(((pose - neutral) ** 2).sum(axis=1)))) for name, pose in poses.items()}
    limit = max(_DISAGREE_TYPICAL * typical, _DISAGREE_SPREAD * spread)
    disagreeing = tuple(name for name in NEUTRAL_TERMS if name in apart and name != policy and apart[name] > limit)
    # confidence: the chosen window against the best window of another pose (farther than the limit)
    best = combined[policy]
    other_pose = _window_distances(positions, present, window, neutral) > limit
    rival = best[other_pose & np.isfinite(best)]
    margin = float(np.median(rival) - best[starts[policy]]) if len(rival) else 0.0
    confidence = float(np.clip((rival.min() - best[starts[policy]]) / margin, 0.0, 1.0)) if margin > 0 else 1.0
    return NeutralChoice(chosen, policy, confidence, distance, typical, candidates, disagreeing, str(units))


def held_pose(positions, frames) -> tuple[np.ndarray, np.ndarray]:
    """The actor's neutral from its frames: their NaN-aware mean, gaps filled from the nearest poses.

    A marker that none of ``frames`` sees (a dropout over the whole hold) takes the mean of
    the take's other frames that see it and hold the same pose: whose RMS distance from the
    frames' mean pose, over the markers both have, is within twice the frames' own scatter
    (capture noise). When no such frame sees it, the frames nearest that pose which see it
    (as many as ``frames`` holds) give it, and how far they are is returned.

    Parameters
    ----------
    positions : (F, m, 3) array
        Head-stabilised marker positions (NaN where missing).
    frames : slice or (k,) int array
        The neutral frames.

    Returns
    -------
    pose : (m, 3) float64
        NaN for a marker no frame of the take sees.
    apart : (m,) float64
        0 for the markers ``frames`` sees; for a filled one, the mean RMS pose distance of the
        frames that gave it (within the noise when they hold the same pose); NaN if unseen.

    Examples
    --------
    >>> import numpy as np
    >>> rest = np.arange(12.0).reshape(1, 4, 3)
    >>> take = np.concatenate([rest] * 10 + [rest + 5.0] * 10 + [rest] * 10)
    >>> take[:10, 3] = np.nan                 # marker 3 missing over the first hold
    >>> pose, apart = held_pose(take, slice(0, 10))
    >>> bool(np.allclose(pose, rest[0])), apart.tolist()
    (True, [0.0, 0.0, 0.0, 0.0])
    """
    positions = np.asarray(positions, dtype=np.float64)
    with np.errstate(invalid="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # a marker missing from every frame: NaN
        chosen = positions[frames]
        pose = np.nanmean(chosen, axis=0)
        missing = np.flatnonzero(~np.isfinite(pose).all(axis=1))
        apart = np.zeros(positions.shape[1])
        if not len(missing):
            return pose, apart
        distance = np.sqrt(np.nanmean(((positions - pose) ** 2).sum(axis=2), axis=1))  # (F,) over the seen markers
        scatter = float(np.nanmedian(np.sqrt(np.nanmean(((chosen - pose) ** 2).sum(axis=2), axis=1))))
        sees = np.isfinite(positions[:, missing]).all(axis=2) & np.isfinite(distance)[:, None]  # (F, k)
        ranked = np.where(sees, distance[:, None], np.inf)  # (F, k)
        same = ranked <= _HOLD_NOISE * scatter  # noise-free: the exact pose only
        nearest = np.argsort(ranked, axis=0, kind="stable")[:max(1, len(chosen))]  # (n, k) nearest frames that see it
        use = np.zeros_like(same)
        np.put_along_axis(use, nearest, True, axis=0)
        use = np.where(same.any(axis=0), same, use & sees)  # (F, k): the same pose, else the nearest
        weights = use.astype(np.float64)
        counts = weights.sum(axis=0)  # (k,)
        values = np.nan_to_num(positions[:, missing])  # (F, k, 3)
        pose[missing] = np.where(counts[:, None] > 0, np.einsum("fk,fkd->kd", weights, values)
                                 / np.maximum(counts, 1)[:, None], np.nan)
        apart[missing] = np.where(counts > 0, (weights * np.where(use, ranked, 0.0)).sum(axis=0)
                                  / np.maximum(counts, 1), np.nan)
    return pose, apart


def _shape_scores(positions: np.ndarray, present: np.ndarray, enough: np.ndarray, mesh_points: np.ndarray) -> np.ndarray:
    """(F,) RMS residual of each frame's fit by a smooth warp of the mesh's points (see choose_neutral_frames).

    The warps are linear in a basis ``B`` of the mesh's points (an affine map and the graph's
    smoothest modes), so the fit of a whole frame is the hat matrix ``H = B B^+`` applied to
    it, one (m, m) product for every frame. A frame missing the markers M is fitted on the
    others exactly: the missing values that the fit reproduces solve
    ``(I - H_MM) x_M = H_MO x_O``, one |M| x |M| system per frame, batched over the frames
    that miss the same number of markers.
    """
    basis = _smooth_basis(mesh_points)  # (m, k)
    hat = basis @ np.linalg.pinv(basis)  # (m, m)
    n_markers = positions.shape[1]
    n_frames = positions.shape[0]
    filled = np.where(present[..., None], positions, 0.0).transpose(1, 0, 2).reshape(n_markers, -1)  # (m, 3F)
    once = hat @ filled  # H x of every frame in one product; with x_M = 0, its missing rows are H_MO x_O
    missing = n_markers - present.sum(axis=1)
    view = filled.reshape(n_markers, n_frames, 3)
    for count in np.unique(missing[enough & (missing > 0)]):  # a loop over missing-marker counts, not frames
        frames = np.flatnonzero(enough & (missing == count))
        index = np.argsort(present[frames], axis=1, kind="stable")[:, :count]  # (f, c) the missing markers
        block = hat[index[:, :, None], index[:, None, :]]  # (f, c, c) H_MM
        rhs = once.reshape(n_markers, n_frames, 3)[index, frames[:, None]]  # (f, c, 3)
        view[index, frames[:, None]] = np.linalg.solve(np.eye(count) - block + 1e-12 * np.eye(count), rhs)
    residual = (filled - hat @ filled).reshape(n_markers, n_frames, 3).transpose(1, 0, 2)  # (F, m, 3)
    return _frame_rms(np.where(present, (residual**2).sum(axis=2), np.nan), present, enough)


def _smooth_basis(points: np.ndarray) -> np.ndarray:
    """(m, k) basis of smooth warps of a marker layout: x, y, z and the layout graph's smoothest modes.

    The graph joins each point to its ``_SHAPE_NEIGHBOURS`` nearest (Gaussian weights at the
    median neighbour distance); its Laplacian's first eigenvectors are the smoothest functions
    on the layout (the first is the constant, so with x, y, z the basis holds every affine map).
    """
    from scipy.spatial import cKDTree

    n = len(points)
    centred = points - points.mean(axis=0)
    centred = centred / max(float(np.sqrt((centred**2).sum(axis=1).mean())), np.finfo(float).tiny)
    neighbours = min(_SHAPE_NEIGHBOURS, n - 1)
    distance, index = cKDTree(centred).query(centred, neighbours + 1)
    scale = float(np.median(distance[:, 1:])) or 1.0
    weights = np.zeros((n, n))
    rows = np.repeat(np.arange(n), neighbours)
    weights[rows, index[:, 1:].ravel()] = np.exp(-((distance[:, 1:].ravel() / scale) ** 2))
    weights = np.maximum(weights, weights.T)
    laplacian = np.diag(weights.sum(axis=1)) - weights
    _, modes = np.linalg.eigh(laplacian)
    count = min(n, max(4, int(round(_SHAPE_MODES * n))))
    return np.hstack([centred, modes[:, :count]])


def _policy_terms(policy) -> list[str]:
    """The scores a policy name adds up, checked: ``"mesh+density"`` -> ["mesh", "density"]."""
    terms = str(policy).split("+") if isinstance(policy, str) else []
    if not terms or any(t not in NEUTRAL_TERMS for t in terms) or len(set(terms)) != len(terms):
        raise FaceDriveError(f"policy: expected scores of {', '.join(NEUTRAL_TERMS)} joined by '+' (e.g. "
                             f"{DEFAULT_NEUTRAL_POLICY}), got {policy!r}")
    return terms


def _held_run(positions: np.ndarray, enough: np.ndarray, window: slice, rounds: int = 2) -> slice:
    """The chosen window grown to the whole held pose around it.

    The frames next to the window whose RMS distance from the held pose stays within
    ``_HOLD_NOISE`` times the window's own scatter (capture noise) join it, so the neutral
    averages the whole hold, not a quarter second of it; the pose is then re-estimated as
    the median of the run and the run found again, which pulls a window that straddles the
    edge of the hold back inside it. A run shorter than the window leaves the window.
    """
    frames = window
    centre = (window.start + window.stop - 1) // 2
    for _ in range(rounds):
        with np.errstate(invalid="ignore"), warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            pose = np.nanmedian(positions[frames], axis=0)
            distance = np.sqrt(np.nanmean(((positions - pose) ** 2).sum(axis=2), axis=1))  # (F,)
        scatter = float(np.nanmedian(distance[frames]))
        if not scatter > 0:
            return window
        out = np.flatnonzero(~(enough & (distance <= _HOLD_NOISE * scatter)))
        if centre in out:
            return window
        first = int(out[out < centre].max()) + 1 if (out < centre).any() else 0
        stop = int(out[out > centre].min()) if (out > centre).any() else len(positions)
        frames = slice(first, stop)
    return frames if frames.stop - frames.start >= window.stop - window.start else window


def _window_distances(positions: np.ndarray, present: np.ndarray, window: int, pose: np.ndarray) -> np.ndarray:
    """(F - window + 1,) RMS distance of each window's mean pose (NaN-aware) from ``pose`` (m, 3)."""
    filled = np.concatenate([np.zeros((1, *positions.shape[1:])), np.cumsum(np.nan_to_num(positions), axis=0)])
    counts = np.concatenate([np.zeros((1, positions.shape[1])), np.cumsum(present, axis=0)])
    seen = counts[window:] - counts[:-window]  # (W, m)
    with np.errstate(invalid="ignore", divide="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        means = (filled[window:] - filled[:-window]) / seen[..., None]
        return np.sqrt(np.nanmean(((means - pose) ** 2).sum(axis=2), axis=1))


def _window_means(score: np.ndarray, window: int) -> np.ndarray:
    """(F - window + 1,) mean of ``score`` over each window; inf where the window holds a non-finite score."""
    finite = np.isfinite(score)
    cumulative = np.concatenate([[0.0], np.cumsum(np.where(finite, score, 0.0))])
    bad = np.concatenate([[0], np.cumsum(~finite)])
    means = (cumulative[window:] - cumulative[:-window]) / window
    means[(bad[window:] - bad[:-window]) > 0] = np.inf
    return means


def _normalised(window_scores: np.ndarray) -> np.ndarray:
    """Window scores over their median (finite ones), so two kinds of score can be added."""
    finite = window_scores[np.isfinite(window_scores)]
    typical = float(np.median(finite)) if len(finite) else 0.0
    return window_scores / typical if typical > 0 else window_scores


def _median_scores(positions: np.ndarray, enough: np.ndarray) -> np.ndarray:
    """(F,) RMS distance of each frame from the per-marker median pose; inf for frames short of markers."""
    with np.errstate(invalid="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN frames: excluded just below
        median = np.nanmedian(positions[enough], axis=0)
        offset = np.sqrt(np.nanmean(((positions - median) ** 2).sum(axis=2), axis=1))
    return np.where(enough, offset, np.inf)


def _mesh_scores(positions: np.ndarray, present: np.ndarray, enough: np.ndarray, mesh_points: np.ndarray) -> np.ndarray:
    """(F,) RMS residual of each frame's similarity fit onto the mesh's points (see choose_neutral_frames)."""
    from .stabilise import similarity_fit

    scale, rotation, translation = similarity_fit(positions, mesh_points)  # batched over frames, NaN-aware
    fitted = scale[:, None, None] * np.einsum("fij,fmj->fmi", rotation, positions) + translation[:, None, :]
    return _frame_rms(((fitted - mesh_points) ** 2).sum(axis=2), present, enough)  # NaN where missing


def _frame_rms(squared: np.ndarray, present: np.ndarray, enough: np.ndarray) -> np.ndarray:
    """(F,) RMS over markers of per-marker squared residuals (F, m), NaN where missing; inf where not ``enough``.

    A missing marker counts at its typical squared residual (its median over the scored frames),
    so that a frame is not scored better for missing its hardest marker.
    """
    with np.errstate(invalid="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        typical = np.nanmedian(np.where(enough[:, None], squared, np.nan), axis=0)  # (m,)
    squared = np.where(present, squared, np.where(np.isfinite(typical), typical, 0.0))
    return np.where(enough, np.sqrt(squared.mean(axis=1)), np.inf)


def _density_scores(positions: np.ndarray, present: np.ndarray, enough: np.ndarray, k: int) -> np.ndarray:
    """(F,) RMS pose distance of each frame to its k-th nearest frame (over the markers both have).

    A long take is scored on evenly strided frames (k shrinks with the stride) and each frame
    gets the score of its strided frame, so memory stays O(2000^2).
    """
    n_frames = len(positions)
    usable = np.flatnonzero(enough)
    stride = max(1, int(np.ceil(len(usable) / _MAX_DENSITY_FRAMES)))
    sampled = usable[::stride]
    k = max(1, min(len(sampled) - 1, int(round(k / stride))))
    if len(sampled) < 2:
        return np.where(enough, 0.0, np.inf)
    with np.errstate(invalid="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        centre = np.nanmedian(positions[sampled], axis=0)  # centred first: less cancellation below
    mask = present[sampled].astype(np.float64)  # (S, m)
    values = np.where(present[sampled][..., None], positions[sampled] - np.nan_to_num(centre), 0.0)  # (S, m, 3)
    squares = (values**2).sum(axis=2)  # (S, m)
    flat = values.reshape(len(sampled), -1)
    # sum over the markers both frames have of |x_i - x_j|^2, by three matrix products
    distance2 = squares @ mask.T + mask @ squares.T - 2.0 * (flat @ flat.T)
    common = mask @ mask.T
    rms = np.sqrt(np.maximum(distance2, 0.0) / np.maximum(common, 1.0))
    rms[common < 3] = np.inf
    kth = np.partition(rms, k, axis=1)[:, k]  # index 0 is the frame itself
    per_frame = np.full(n_frames, np.inf)
    nearest = np.clip(np.searchsorted(sampled, np.arange(n_frames)), 0, len(sampled) - 1)
    per_frame[:] = kth[nearest]
    return np.where(enough, per_frame, np.inf)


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
