"""Refine a marker map by the take's own motion: each marker moved to where the others predict it.

A geometric registration (:mod:`facedrive.register`) puts each marker on the closest point of
the skin to the fitted marker cloud; nothing in it says that the point moves as the marker
does. Over a take, the leave-one-marker-out error does: the map is right when the face driven
by the other markers carries each marker's point along the marker's measured path. The
refinement moves each marker's point on the surface, within a bounded radius of its geometric
position, to lower that error.

One round, for a map and the take prepared as :func:`facedrive.animate.prepare_take` does:

1. One SSLPA set-up (float64) and its exact leave-one-out (:class:`facedrive.loo.LeaveOneOut`)
   predict every marker j of every sampled frame from the others: ``y^_j``.
2. Leaving j out is the same as giving the full driver ``y^_j`` for marker j (the reduced
   solution satisfies that label, so it stays the optimum), so the face driven without j is
   ``X_{-j} = K Y + b + K[:, j] (y^_j - y_j)`` with the driver's affine operator ``(K, b)``:
   one rank-one correction per marker, evaluated only at the vertices near it.
3. A candidate point ``c = sum_k w_k v_k`` of the surface (a barycentric grid on every allowed
   triangle within the radius, and the geometric point itself) is predicted to move by
   ``sum_k w_k (X_{-j} - X)_k``; marker j moves by its measured displacement ``y_j - p_j``
   (the retargeted take carries each marker's displacement onto its point, so it does not
   depend on where the point is). The mean squared difference over the frames is a quadratic
   in ``w``: one Gram matrix of the nearby vertices' predicted displacements per marker
   serves every candidate.
4. The sampled frames are cut into contiguous time blocks (the take's phases: rest, a wide jaw
   opening, a smile ...). A marker moves only to a candidate that lowers its error in every
   block, and among those to the one with the lowest error over the take, plus
   ``penalty * E_0 * (d / r)^2`` (``E_0`` the error at the geometric point, ``d`` the distance
   from it, ``r`` the radius). Minimising the error over all frames without that condition
   moved the mouth and chin markers to fit the widest openings, and the map then predicted
   other motion worse (docs/real-captures.md).

All markers move at once; moving one changes the others' predictions, so the rounds repeat
(the take re-prepared with the new map) while the map's leave-one-out RMS over the sampled
frames falls, and a round that raises it is undone. The radius is a fraction of the markers'
median nearest-neighbour spacing on the mesh, the candidates about radius / 16 apart: the
mesh's and the layout's own scale. A shift of every marker alike is invisible to the motion
(the markers say where they are relative to one another): that is the geometric fit's part.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.spatial import cKDTree

from .errors import FaceDriveError, positive_int, positive_number

__all__ = ["MapRefinement", "refine_map", "refine_registration", "REFINE_BY_DEFAULT", "REFINE_RADIUS", "REFINE_PENALTY",
           "REFINE_BLOCKS", "REFINE_ROUNDS", "REFINE_FRAMES"]

#: Whether ``facedrive register`` refines its map (``--refine`` / ``--no-refine``). Off: refined on the jaw take's
#: second half, the registered maps predicted its first half's wider motion 4.5 % (ICT) and 6.5 % (MakeHuman)
#: worse, more than the 0.3-2.2 % gained the other way round (docs/real-captures.md).
REFINE_BY_DEFAULT = False
#: The refinement's search radius, as a fraction of the markers' median nearest-neighbour spacing on the mesh.
REFINE_RADIUS = 0.35
#: How much of its error over the take (a fraction of the geometric point's) a move to the edge of the radius
#: must buy.
REFINE_PENALTY = 0.0
#: Contiguous time blocks of the sampled frames: a move must lower the marker's error in every one.
REFINE_BLOCKS = 6
#: Rounds of refinement at most (each one set-up of the driver).
REFINE_ROUNDS = 3
#: Frames sampled evenly over the take for the refinement's error.
REFINE_FRAMES = 200

_STEPS = 16  # candidate points about radius / 16 apart: a barycentric grid of the level that gives on each triangle
_LEVELS = (4, 16)  # ... within these: (level + 1)(level + 2) / 2 points a triangle


@dataclass(frozen=True)
class MapRefinement:
    """A marker map refined by the take's motion, and what the refinement did.

    Attributes
    ----------
    mapping : dict of str -> SurfacePoint or int
        The refined map (the same kind of entries as the map it started from).
    names : list of str
    points : (m, 3)
        The refined points on the mesh.
    moved : (m,)
        Each point's distance from its geometric position, mesh units.
    loo_before, loo_after : (m,)
        Each marker's leave-one-out RMS over the sampled frames, before and after, mesh units.
    radius : float
        The search radius, mesh units.
    rounds : int
        Rounds kept (0: the geometric map was kept).
    frames : (k,) int64
        The take's frames the error was measured on.
    history : list of float
        The map's leave-one-out RMS after each round (the first: the geometric map).
    """

    mapping: dict
    names: list
    points: np.ndarray
    moved: np.ndarray
    loo_before: np.ndarray
    loo_after: np.ndarray
    radius: float
    rounds: int
    frames: np.ndarray
    history: list = field(default_factory=list)

    @property
    def rms_before(self) -> float:
        return float(np.sqrt(np.nanmean(self.loo_before**2)))

    @property
    def rms_after(self) -> float:
        return float(np.sqrt(np.nanmean(self.loo_after**2)))

    def summary(self, units: str = "") -> str:
        u = f" {units}" if units else ""
        return (f"refined by the take's motion in {self.rounds} rounds: leave-one-out RMS {self.rms_before:.4f} -> "
                f"{self.rms_after:.4f}{u} over {len(self.frames)} frames; points moved {self.moved.mean():.3f}{u} "
                f"on average, {self.moved.max():.3f}{u} at most (radius {self.radius:.3g}{u})")

    def report(self, units: str = "") -> str:
        """One line per marker (moved, LOO before -> after), then the summary."""
        lines = [f"{n:>20s}  moved {d:.3f}  LOO {a:.4f} -> {b:.4f}"
                 for n, d, a, b in zip(self.names, self.moved, self.loo_before, self.loo_after, strict=True)]
        return "\n".join([*lines, self.summary(units)])

    def as_json(self) -> dict:
        """The JSON report: per-marker distance moved and LOO before/after, and the totals."""
        def number(x):
            return None if not np.isfinite(x) else float(x)

        return {"radius": float(self.radius), "rounds": int(self.rounds), "frames": int(len(self.frames)),
                "loo_rms_before": number(self.rms_before), "loo_rms_after": number(self.rms_after),
                "loo_rms_history": [number(h) for h in self.history],
                "markers": {n: {"moved": float(d), "loo_before": number(a), "loo_after": number(b)}
                            for n, d, a, b in zip(self.names, self.moved, self.loo_before, self.loo_after,
                                                  strict=True)}}


@dataclass
class _Candidates:
    """Candidate points of one marker: polygon, corner vertices and weights, position, distance."""

    polygon: np.ndarray  # (C,) polygon of each candidate (-1: a vertex candidate)
    corners: np.ndarray  # (C, K) vertex of each weight (padding: a real vertex with weight 0)
    weights: np.ndarray  # (C, K)
    distance: np.ndarray  # (C,) from the geometric point


def _grid(level: int) -> np.ndarray:
    i, j = np.meshgrid(np.arange(level + 1), np.arange(level + 1), indexing="ij")
    keep = i + j <= level
    a, b = i[keep], j[keep]
    return np.stack([level - a - b, a, b], axis=1) / level


def _candidates(mesh, binding, allowed: np.ndarray, radius: float, vertex_map: bool) -> list[_Candidates]:
    """Every marker's candidate points within ``radius`` of its geometric point; the point itself first."""
    from .surface_points import polygon_of_triangle

    vertices = mesh.vertices
    triangles = mesh.triangles()[allowed]
    rest = binding.points(vertices)
    out = []
    if vertex_map:
        allowed_vertices = np.unique(triangles)
        tree = cKDTree(vertices[allowed_vertices])
        for j, near in enumerate(tree.query_ball_point(rest, radius)):  # one small list per marker
            v = np.concatenate([[int(binding.markers[j])], allowed_vertices[np.asarray(near, dtype=np.int64)]])
            v = v[np.concatenate([[True], v[1:] != v[0]])]
            out.append(_Candidates(np.full(len(v), -1), v[:, None], np.ones((len(v), 1)),
                                   np.linalg.norm(vertices[v] - rest[j], axis=1)))
        return out
    polygon, slot = polygon_of_triangle(mesh.faces)
    polygon, slot = polygon[allowed], slot[allowed]
    faces = mesh.faces
    k = faces.shape[1]
    corners_xyz = vertices[triangles]
    centre = corners_xyz.mean(axis=1)
    reach = float(np.linalg.norm(corners_xyz - centre[:, None], axis=2).max())  # the largest triangle's
    tree = cKDTree(centre)
    edge = float(np.median(np.linalg.norm(corners_xyz - np.roll(corners_xyz, 1, axis=1), axis=2)))
    grid = _grid(int(np.clip(np.ceil(_STEPS * edge / radius), *_LEVELS)))
    points = binding.markers
    for j, near in enumerate(tree.query_ball_point(rest, radius + reach)):  # one small set per marker
        near = np.asarray(near, dtype=np.int64)
        # (t, g, K) weights over the polygon's corners of every grid point of every nearby triangle
        w = np.zeros((len(near), len(grid), k))
        rows = np.arange(len(near))[:, None, None]
        w[rows, np.arange(len(grid))[None, :, None], slot[near][:, None, :]] = grid[None]
        w = w.reshape(-1, k)
        poly = np.repeat(polygon[near], len(grid))
        # the geometric point itself first
        own = np.zeros(k)
        own[: points.weights.shape[1]] = points.weights[j, :k]
        w = np.concatenate([own[None], w])
        poly = np.concatenate([[points.faces[j]], poly])
        corners = faces[poly]
        w = np.where(corners >= 0, w, 0.0)
        corners = np.where(corners >= 0, corners, corners[:, :1])
        position = np.einsum("ck,ckx->cx", w, vertices[corners])
        distance = np.linalg.norm(position - rest[j], axis=1)
        keep = distance <= radius
        keep[0] = True
        out.append(_Candidates(poly[keep], corners[keep], w[keep], distance[keep]))
    return out


def _frames(n_frames: int, max_frames: int) -> np.ndarray:
    return np.unique(np.round(np.linspace(0, n_frames - 1, min(n_frames, max_frames))).astype(np.int64))


def _round(mesh, take, mapping, preparation, config, frames):
    """Prepare the take with ``mapping``, set the driver up: positions, binding, predictions, operator."""
    from .animate import prepare_take
    from .drivers import make_driver
    from .loo import LeaveOneOut

    prepared = prepare_take(mesh, take, mapping, preparation)
    positions = prepared.positions[frames]
    positions = positions[np.isfinite(positions).all(axis=(1, 2))]
    if len(positions) == 0:
        raise FaceDriveError(f"{take.source}: no sampled frame has every marker; the refinement needs complete "
                             f"frames")
    driver = make_driver(config.method, prepared.mesh, prepared.binding.markers, anchors=prepared.anchors,
                         **{**config.driver_params(), "dtype": "float64"})
    predicted = LeaveOneOut(driver).predict(positions)
    errors = np.sqrt(np.mean(np.sum((predicted - positions) ** 2, axis=2), axis=0))
    return prepared.binding, positions, predicted, errors, driver, prepared.retargeted


def _choose(mesh, binding, positions, predicted, driver, candidates, radius, penalty, blocks,
            retargeted: bool) -> np.ndarray:
    """Each marker's candidate (index into its candidates) by step 3's error in each time block (step 4).

    A retargeted take gives each marker's displacement from its point (it moves with the
    point): predicted and measured displacements are compared. Without retargeting the
    positions are absolute: predicted and measured positions are.
    """
    K, b = driver.affine_operator()
    rest = binding.points(mesh.vertices)
    origin = mesh.vertices if retargeted else np.zeros_like(mesh.vertices)
    measured = positions - rest if retargeted else positions  # (F, m, 3)
    block = np.minimum(np.arange(len(positions)) * blocks // len(positions), blocks - 1)
    one_hot = (block[:, None] == np.arange(blocks)[None]).astype(np.float64)  # (F, B)
    best = np.zeros(len(candidates), dtype=np.int64)
    for j, cand in enumerate(candidates):  # one small dense problem per marker
        near, local = np.unique(cand.corners, return_inverse=True)
        local = local.reshape(cand.corners.shape)
        driven = np.einsum("vm,fmc->fvc", K[near], positions) + b[near]
        driven += K[near, j][None, :, None] * (predicted[:, j] - positions[:, j])[:, None, :]
        moved = driven - origin[near]  # (F, v, 3)
        target = measured[:, j]  # (F, 3)
        # per time block: Gram of the nearby vertices' predicted motion, its product with the marker's, and its norm
        flat = [moved[block == k].transpose(1, 0, 2).reshape(len(near), -1) for k in range(blocks)]
        gram = np.stack([x @ x.T for x in flat])
        cross = np.stack([x @ target[block == k].ravel() for k, x in enumerate(flat)])
        norm = one_hot.T @ np.sum(target**2, axis=1)
        w = cand.weights
        sums = (np.einsum("ck,cl,bckl->cb", w, w, gram[:, local[:, :, None], local[:, None, :]])
                - 2 * np.einsum("ck,bck->cb", w, cross[:, local]) + norm[None])  # (C, B) summed squared error
        best[j] = _select(sums, cand.distance / radius, penalty)
    return best


def _select(sums: np.ndarray, reach: np.ndarray, penalty: float) -> int:
    """The candidate with the lowest error over all blocks among those that lower it in every block (0: stay).

    ``sums`` (C, B): each candidate's summed squared error in each block; candidate 0 is the
    geometric point. A move must lower the marker's error in every block of the take (its
    whole range of motion, not the few frames of largest motion); among those that do, the
    one with the lowest total error relative to the geometric point's, plus
    ``penalty * (d / r)^2``.
    """
    consistent = (sums < sums[:1]).all(axis=1)
    consistent[0] = True
    total = sums.sum(axis=1) / max(float(sums[0].sum()), np.finfo(np.float64).tiny)
    score = np.where(consistent, total + penalty * reach**2, np.inf)
    score[0] = 1.0
    return int(np.argmin(score))


def _apart(mesh, candidates, chosen, current) -> np.ndarray:
    """The choices, with markers that would land on one point (a map refuses that) kept where they are."""
    def positions(choice):
        return np.array([c.weights[i] @ mesh.vertices[c.corners[i]] for c, i in zip(candidates, choice, strict=True)])

    chosen = chosen.copy()
    scale = float(np.ptp(mesh.vertices, axis=0).max())
    for _ in range(len(chosen)):  # each pass keeps one more marker put; usually none is needed
        pairs = cKDTree(positions(chosen)).query_pairs(1e-9 * scale, output_type="ndarray")
        moving = np.unique(pairs)[chosen[np.unique(pairs)] != current[np.unique(pairs)]] if len(pairs) else []
        if not len(moving):
            break
        chosen[moving[0]] = current[moving[0]]
    return chosen


def _mapping(binding, candidates, chosen, vertex_map: bool) -> dict:
    from .motion.markers import SurfacePoint

    out = {}
    for name, cand, c in zip(binding.names, candidates, chosen, strict=True):  # one dict entry per marker
        if vertex_map:
            out[name] = int(cand.corners[c, 0])
            continue
        size = int(np.count_nonzero(binding.mesh.faces[cand.polygon[c]] >= 0))
        w = np.clip(cand.weights[c, :size], 0.0, None)
        out[name] = SurfacePoint(int(cand.polygon[c]), tuple(float(x) for x in np.round(w / w.sum(), 12)))
    return out


def refine_map(mesh, take, marker_map, *, allowed=None, radius: float | None = None,
               radius_fraction: float = REFINE_RADIUS, penalty: float = REFINE_PENALTY, blocks: int = REFINE_BLOCKS,
               rounds: int = REFINE_ROUNDS, max_frames: int = REFINE_FRAMES, frames=None, preparation=None,
               method: str | None = None, progress=None) -> MapRefinement:
    """Move each marker's point on the surface to lower its leave-one-marker-out error over the take.

    Parameters
    ----------
    mesh : Mesh
    take : Take
    marker_map : dict of str -> SurfacePoint or int
        The geometric map (e.g. ``register_markers(...).mapping``); vertex maps move to
        vertices, surface-point maps to surface points.
    allowed : (T,) bool over ``mesh.triangles()``, optional
        Where points may go (``refine_registration`` passes the registration's front skin;
        default: anywhere).
    radius : float, optional
        Search radius in mesh units (default: ``radius_fraction`` of the markers' median
        nearest-neighbour spacing on the mesh).
    radius_fraction : float
    penalty : float
        What a move to the edge of the radius must buy, as a fraction of the marker's error
        over the take at its geometric point (see the module docstring).
    blocks : int
        Contiguous time blocks of the sampled frames; a move must lower the marker's error in
        every one (at least 2).
    rounds : int
        Rounds at most; a round that raises the map's leave-one-out RMS is undone and ends it.
    max_frames : int
        Frames sampled evenly over the take (or over ``frames``).
    frames : slice or (k,) int array, optional
        The take's frames whose motion the map is refined on (default: all); the take is
        prepared whole (its neutral, stabilisation and retargeting), so the others can be
        held out with the same preparation.
    preparation : TakePreparation, optional
        How the take is prepared (as for :func:`facedrive.animate.animate_take`).
    method : str, optional
        An SSLPA driver name (default :data:`facedrive.drivers.DEFAULT_DRIVER`).
    progress : callable, optional
        ``progress(text)`` after each round.

    Returns
    -------
    MapRefinement

    Examples
    --------
    >>> import numpy as np
    >>> from facedrive.datasets import load_face_model
    >>> from facedrive.motion import load_bundled_take
    >>> from facedrive.animate import TakePreparation
    >>> synthetic = load_bundled_take()
    >>> mesh = load_face_model().mesh(synthetic.target_neutral())
    >>> take = synthetic.take.select(frames=slice(0, 60))
    >>> refined = refine_map(mesh, take, synthetic.marker_map, rounds=1, max_frames=20,
    ...                      preparation=TakePreparation(neutral_frames="0:30", anchors="none"))
    >>> bool(refined.rms_after <= refined.rms_before and refined.moved.max() <= refined.radius)
    True
    """
    from .animate import TakePreparation, split_options
    from .drivers import DEFAULT_DRIVER
    from .mesh import as_mesh
    from .motion import Take, resolve_marker_map

    mesh = as_mesh(mesh)
    if not isinstance(take, Take):
        raise FaceDriveError(f"take: expected a facedrive.motion.Take, got {type(take).__name__}")
    rounds = positive_int(rounds, "rounds")
    max_frames = positive_int(max_frames, "max_frames")
    penalty = float(penalty)
    if not np.isfinite(penalty) or penalty < 0:
        raise FaceDriveError(f"penalty: expected a number >= 0, got {penalty!r}")
    blocks = positive_int(blocks, "blocks")
    if blocks < 2:
        raise FaceDriveError(f"blocks: the cross-validation needs at least 2 time blocks, got {blocks}")
    preparation = TakePreparation() if preparation is None else preparation
    _, config = split_options({}, DEFAULT_DRIVER if method is None else method)
    if not config.method.startswith("sslpa-"):
        raise FaceDriveError(f"method: the refinement needs an SSLPA driver (its exact leave-one-out), got "
                             f"{config.method!r}")
    n_triangles = len(mesh.triangles())
    allowed = np.ones(n_triangles, dtype=bool) if allowed is None else np.asarray(allowed, dtype=bool)
    if allowed.shape != (n_triangles,) or not allowed.any():
        raise FaceDriveError(f"allowed: expected a non-empty ({n_triangles},) mask over the mesh's triangles")
    _, binding = resolve_marker_map(take, marker_map, mesh)
    if binding.n_markers < 4:
        raise FaceDriveError(f"marker map: the refinement needs at least 4 markers, got {binding.n_markers}")
    vertex_map = not binding.on_surface
    geometric = binding.points(mesh.vertices)
    if radius is None:
        spacing = float(np.median(cKDTree(geometric).query(geometric, k=2)[0][:, 1]))
        radius = positive_number(radius_fraction, "radius_fraction") * spacing
    radius = positive_number(radius, "radius")
    pool = np.arange(take.n_frames)[frames] if frames is not None else np.arange(take.n_frames)
    if len(pool) == 0:
        raise FaceDriveError("frames: no frame of the take selected")
    frames = pool[_frames(len(pool), max_frames)]
    candidates = _candidates(mesh, binding, allowed, radius, vertex_map)
    names = list(binding.names)
    mapping = binding.as_mapping()
    current = np.zeros(len(names), dtype=np.int64)  # every marker at its geometric point
    state = _round(mesh, take, mapping, preparation, config, frames)
    before = state[3]
    history = [float(np.sqrt(np.nanmean(before**2)))]
    kept = 0
    for r in range(rounds):
        binding_r, positions, predicted, errors, driver, retargeted = state
        chosen = _choose(mesh, binding_r, positions, predicted, driver, candidates, radius, penalty, blocks,
                         retargeted)
        if np.array_equal(chosen, current):
            break
        chosen = _apart(mesh, candidates, chosen, current)
        if np.array_equal(chosen, current):
            break
        trial = _mapping(binding, candidates, chosen, vertex_map)
        trial_state = _round(mesh, take, trial, preparation, config, frames)
        rms = float(np.sqrt(np.nanmean(trial_state[3] ** 2)))
        if progress is not None:
            progress(f"refinement round {r + 1}: leave-one-out RMS {history[-1]:.4f} -> {rms:.4f}")
        if not rms < history[-1]:
            break
        history.append(rms)
        mapping, current, state, kept = trial, chosen, trial_state, r + 1
    points = state[0].points(mesh.vertices)
    moved = np.array([c.distance[i] for c, i in zip(candidates, current, strict=True)])
    return MapRefinement(mapping, names, points, moved, before, state[3], float(radius), kept, frames, history)


def refine_registration(mesh, take, registration, *, mesh_units: str = "cm", mesh_up_axis: str = "y",
                        stable_markers=None, progress=None, **options):
    """Refine a :class:`~facedrive.register.Registration` by the take's motion: :func:`refine_map` on its map.

    The points may move on the registration's front skin only, and the take is prepared with
    the registration's neutral frames (the pose the markers were registered in).

    Parameters
    ----------
    mesh : Mesh
    take : Take
        The take the registration was made from (or another take of the same markers).
    registration : Registration
    mesh_units, mesh_up_axis : str
        The mesh's conventions, as given to ``register_markers``.
    stable_markers : sequence of str, optional
        For the stabilisation (default: as ``facedrive animate`` chooses them).
    progress : callable, optional
    **options
        :func:`refine_map`'s ``radius``, ``radius_fraction``, ``penalty``, ``blocks``,
        ``rounds``, ``max_frames``, ``frames``, ``method``.

    Returns
    -------
    registration : Registration
        The same registration with the refined map, points and marker-to-surface distances.
    refinement : MapRefinement

    Examples
    --------
    >>> from facedrive.register import register_markers
    >>> registration = register_markers(mesh, take)                           # doctest: +SKIP
    >>> registration, refinement = refine_registration(mesh, take, registration)  # doctest: +SKIP
    >>> print(refinement.report("cm"))                                        # doctest: +SKIP
    """
    import dataclasses

    from .animate import TakePreparation

    preparation = TakePreparation(mesh_units=mesh_units, mesh_up_axis=mesh_up_axis,
                                  stable_markers=None if stable_markers is None else tuple(stable_markers),
                                  neutral_frames=registration.neutral_frames)
    refinement = refine_map(mesh, take, registration.mapping, allowed=registration.front, preparation=preparation,
                            progress=progress, **options)
    order = [refinement.names.index(n) for n in registration.names]
    points = refinement.points[order]
    refined = dataclasses.replace(registration, mapping={n: refinement.mapping[n] for n in registration.names},
                                  points=points, distance=np.linalg.norm(points - registration.aligned, axis=1))
    return refined, refinement
