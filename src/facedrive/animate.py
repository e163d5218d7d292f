"""Drive a whole motion-capture take: the main job of a face driver.

The pipeline, each step in its own module::

    read_take / read_marker_map        motion/io.py, motion/markers.py
    take.to_units(mesh units)          (and the up axis)
    stabilise (batched Kabsch)         motion/stabilise.py
    neutral_pose + Retargeter          motion/retarget.py
    FaceDriver: factor once            solve.py
    drive in batches, missing markers  solve.py (no refactoring per frame)
    repose (optional)                  motion/stabilise.py
    GLB (morph targets, rig fit)       export/gltf.py, export/rig.py
    USD / NPZ / OBJ-PLY folder         export/usd.py, export/cache.py, export/stream.py (streamed)
    preview MP4 / GIF / contact sheet  export/preview.py, export/render.py

The configuration of one take is two small dataclasses, each field's constraint declared
next to its default: :class:`TakePreparation` (units, stabilisation, neutral, retargeting,
anchors, gaps) and :class:`DriverConfig` (the registry's driver name and its parameters).
:func:`prepare_take` turns a take into a :class:`PreparedTake` (driving positions, binding,
anchors, held frames); :func:`drive_take` drives it with any driver of the one protocol
(:mod:`facedrive.drivers`) into memory or a frame writer. :func:`animate_take` is both in
one call. ``facedrive animate``, ``batch``, ``evaluate`` and ``view`` all prepare through
:func:`prepare_take` with the take's own :class:`TakePreparation`.

Frames that cannot be solved (every driving marker missing, or too few stable markers to
fit the head pose) are never invented silently: with ``empty_frames="error"`` the take is
refused, with ``"hold"`` (default) the nearest solved frame is repeated and the frames are
listed in the result's report.
"""

from __future__ import annotations

import dataclasses
import re
import time
from dataclasses import dataclass, field, fields

import numpy as np

from .anchors import ANCHORS_AUTO, ANCHORS_NONE, resolve_anchors
from .drivers import DEFAULT_DRIVER, driver_spec, make_driver
from .errors import FaceDriveError, boolean, check_fields, choice, constrained, integer
from .mesh import MAX_COORDINATE, Mesh, as_mesh
from .motion import (DEFAULT_STABLE_MARKERS, SCALINGS, GapReport, Retargeter, Take, gap_report, repose,
                     resolve_marker_map, stabilise as stabilise_take)
from .motion.auto import (NEUTRAL_AUTO, NEUTRAL_POLICIES, choose_neutral_frames, choose_stable_markers, held_pose,
                          marker_regions)
from .motion.frames import parse_frame_range
from .motion.io import UNITS

__all__ = ["AnimationResult", "animate_take", "prepare_take", "drive_take", "build_take_driver", "TakePreparation",
           "DriverConfig", "PreparedTake", "ANCHORS_AUTO", "ANCHORS_NONE", "STABLE_AUTO", "REGIONS_AUTO",
           "IN_MEMORY_LIMIT", "EMPTY_FRAMES", "UP_AXES", "split_options"]

#: ``stable_markers=`` / ``--stable-markers`` value for the automatic choice.
STABLE_AUTO = "auto"
#: ``regions=`` / ``--regions`` value for regions found from the marker layout.
REGIONS_AUTO = "auto"
#: What a frame that cannot be solved does: repeat the nearest solved frame, or refuse the take.
EMPTY_FRAMES = ("hold", "error")
UP_AXES = ("y", "z")

_STREAM_CHUNK_BYTES = 256 * 2**20  # driven frames held at once: ~30 frames of a 714k-vertex head in float32
#: Largest take (bytes of float32 frames) held in memory; a longer one must be streamed to a writer.
IN_MEMORY_LIMIT = 4 * 2**30


def _stable_markers(value, name):
    if value is None or (isinstance(value, str) and value == STABLE_AUTO):
        return value
    if isinstance(value, str) or not all(isinstance(v, str) for v in value):
        raise FaceDriveError(f"{name} must be None, {STABLE_AUTO!r} or a list of marker names, got {value!r}")
    return tuple(value)


_FRAME_RANGE = re.compile(r"-?\d+|-?\d*\s*:\s*-?\d*")  # "A", "A:B", ":B", "A:" (motion.frames.parse_frame_range)


def _neutral_frames(value, name):
    if isinstance(value, slice) or (isinstance(value, str) and value in (NEUTRAL_AUTO, *NEUTRAL_POLICIES)):
        return value
    if isinstance(value, str) and _FRAME_RANGE.fullmatch(value.strip()):  # its bounds are checked on the take
        return value
    raise FaceDriveError(f"{name}: expected {NEUTRAL_AUTO}, a policy ({', '.join(NEUTRAL_POLICIES)}), frames A:B or A, "
                         f"or a slice, got {value!r}")


def _regions(value, name):
    if value is None or (isinstance(value, str) and value == REGIONS_AUTO) or isinstance(value, dict):
        return value
    raise FaceDriveError(f"{name} must be None, {REGIONS_AUTO!r} or a dict region -> marker names, got {value!r}")


def _anchors(value, name):
    import os

    if value is None or (isinstance(value, str) and value in (ANCHORS_AUTO, ANCHORS_NONE)):
        return value
    if isinstance(value, os.PathLike):  # a vertex list file, read against the mesh
        return value
    if isinstance(value, str):
        raise FaceDriveError(f"{name}: expected {ANCHORS_AUTO!r}, {ANCHORS_NONE!r} or vertex indices, got {value!r}")
    return np.asarray(value)


@dataclass(frozen=True, eq=False)
class TakePreparation:
    """How a take is prepared for driving: every option of the pipeline before the driver.

    Each field's constraint is declared next to its default; a bad value raises
    :class:`~facedrive.errors.FaceDriveError` naming the field. ``facedrive animate``'s options
    and ``facedrive batch``'s manifest columns map onto these fields.

    Attributes
    ----------
    mesh_units : {"mm", "cm", "m"}
        Units of the mesh; the take is converted to them.
    mesh_up_axis : {"y", "z"}
    stabilise : bool
        Remove the rigid head motion (least-squares rigid fit of ``stable_markers``).
    stable_markers : tuple of str, "auto" or None
        ``None``: the named forehead / nose-bridge / temple set where the take has it, else
        the automatic choice (:func:`facedrive.motion.auto.choose_stable_markers`).
    neutral_frames : "auto", str or slice
        The actor's neutral (``"A:B"``, averaged, NaN-aware): displacements are measured
        from it when retargeting; a marker missing in every one of them takes its neutral
        from the take's other frames of the same pose (:func:`facedrive.motion.auto.held_pose`).
        ``"auto"``: chosen by the default policy of
        :func:`facedrive.motion.auto.choose_neutral_frames` (the held pose whose marker
        layout a smooth warp of the mesh's reaches best), or by the one named (one of
        ``NEUTRAL_POLICIES``); a disagreement among the policies is passed to ``report``
        as a warning.
    retarget : {"global", "region", "none"} or None
        Carry each marker's displacement from the actor's neutral onto its mesh point,
        scaled globally, per region or not at all (``"none"``: the take is already in the
        mesh's size). ``None`` feeds the (stabilised) positions straight to the driver.
    regions : dict or "auto", optional
        Region name -> marker names, for ``retarget="region"``; ``"auto"`` (the default
        there) groups the marker layout (:func:`facedrive.motion.auto.marker_regions`).
    align : bool
        Rotate the actor's frame onto the mesh's (similarity fit of the neutral markers).
    repose_head : bool
        Give the driven meshes the take's head motion back (in the mesh's frame).
    anchors : "auto", "none", None, (a,) int array or Path
        Vertices held at rest (:func:`facedrive.anchors.resolve_anchors`); a Path is a
        vertex list file (the formats of ``--markers``).
    max_gap_frames : int
        Gaps of a driving marker longer than this are reported.
    empty_frames : {"hold", "error"}
        A frame that cannot be solved: repeat the nearest solved frame, or refuse the take.
    """

    mesh_units: str = constrained("cm", check=choice(UNITS), help="units of the mesh")
    mesh_up_axis: str = constrained("y", check=choice(UP_AXES), help="up axis of the mesh")
    stabilise: bool = constrained(True, check=boolean, help="remove the rigid head motion")
    stable_markers: tuple | str | None = constrained(None, check=_stable_markers,
                                                     help="markers on rigid parts of the head")
    neutral_frames: str | slice = constrained(NEUTRAL_AUTO, check=_neutral_frames, help="the actor's neutral frames")
    retarget: str | None = constrained("global", check=choice(SCALINGS, allow_none=True),
                                       help="retargeting of the displacements")
    regions: dict | str | None = constrained(None, check=_regions, help="regions for retarget='region'")
    align: bool = constrained(True, check=boolean, help="align the actor's frame to the mesh's")
    repose_head: bool = constrained(False, check=boolean, help="put the head motion back")
    anchors: object = constrained(ANCHORS_AUTO, check=_anchors, help="vertices held at rest")
    max_gap_frames: int = constrained(15, check=integer(0), help="longest gap (frames) not reported")
    empty_frames: str = constrained("hold", check=choice(EMPTY_FRAMES), help="what an unsolvable frame does")

    def __post_init__(self) -> None:
        check_fields(self)
        if self.repose_head and not self.stabilise:  # refused before any work, not after the whole take
            raise FaceDriveError("repose_head: needs stabilise=True (the head motion comes from the stabilisation)")

    @classmethod
    def field_names(cls) -> tuple[str, ...]:
        return tuple(f.name for f in fields(cls))


@dataclass(frozen=True, eq=False)
class DriverConfig:
    """The driver of a take: a registry name (:mod:`facedrive.drivers`) and its parameters.

    Attributes
    ----------
    method : str
        Any :func:`facedrive.driver_names` name (default :data:`facedrive.drivers.DEFAULT_DRIVER`;
        ``"ltsa"`` / ``"lle"`` mean the SSLPA ones).
    params : dict
        The driver's own keywords (for SSLPA: dim, beta, patches, formulation, prior, ...);
        the registry's take defaults (float32 for SSLPA's operator) fill the rest.
    batch_size : int
        Frames per ``drive`` call (bounds memory).
    """

    method: str = constrained(DEFAULT_DRIVER, check=lambda v, n: driver_spec(v, what=n).name, help="driver")
    params: dict = constrained(check=lambda v, n: dict(v), default_factory=dict, help="the driver's parameters")
    batch_size: int = constrained(500, check=integer(1), help="frames per drive call")

    def __post_init__(self) -> None:
        check_fields(self)

    def driver_params(self) -> dict:
        """The keywords the driver is built with: the registry's take defaults, then ``params``."""
        return {**driver_spec(self.method).take_defaults, **self.params}


@dataclass
class PreparedTake:
    """A take ready to drive: what :func:`prepare_take` made of it.

    Attributes
    ----------
    mesh : Mesh
    preparation : TakePreparation
    source : str
        Where the take came from (for messages).
    frame_rate : float
    positions : (F, m, 3) float64
        What the driver is given per frame (stabilised, retargeted), NaN where missing.
    binding : MarkerBinding
        Where the mapped markers sit on the mesh.
    anchors : (a,) int64
        Vertices held at rest.
    held_frames : (H,) int64
        Frames that cannot be solved and repeat the nearest solved frame.
    shown : (F,) int64
        The frame each output frame shows (itself, or the nearest solved frame).
    gaps : GapReport
    choices : list of str
        The automatic choices made.
    timings : dict
        Seconds per stage so far (``prepare``, ``anchors``).
    stabilised, retargeted : bool
    pose : tuple or None
        (rotations, translations, valid) of the head in the mesh's frame, when ``repose_head``.
    """

    mesh: Mesh
    preparation: TakePreparation
    source: str
    frame_rate: float
    positions: np.ndarray
    binding: object
    anchors: np.ndarray
    held_frames: np.ndarray
    shown: np.ndarray
    gaps: GapReport
    choices: list = field(default_factory=list)
    timings: dict = field(default_factory=dict)
    stabilised: bool = True
    retargeted: bool = True
    pose: tuple | None = None
    stabilisation: object = None
    retargeter: object = None

    @property
    def n_frames(self) -> int:
        return int(self.positions.shape[0])

    @property
    def solved_frames(self) -> np.ndarray:
        """Frames that are solved, not held."""
        return np.setdiff1d(np.arange(self.n_frames), self.held_frames)


@dataclass
class AnimationResult:
    """A driven take.

    Attributes
    ----------
    frames : (F, N, 3) float32, or None
        Driven vertex positions, in the mesh's units and frame (a transposed view of a
        contiguous (F, 3, N) block: index it as (F, N, 3); ``np.ascontiguousarray`` for a copy).
        None when the take was streamed to a writer.
    frame_rate : float
    driver : driver of the :mod:`facedrive.drivers` protocol
    markers : (m,) int64
        Mesh vertices driven by the take's mapped markers (map order); for surface-point
        markers the largest-weight corner of each (``binding`` has the points).
    held_frames : (H,) int64
        Frames that could not be solved and repeat the nearest solved frame.
    gaps : GapReport
        Gaps of the driving markers longer than allowed.
    timings : dict
        Seconds per stage (``prepare``, ``setup``, ``drive``) and ``frames_per_second``.
    stabilised : bool
    retargeted : bool
    choices : list of str
        The automatic choices made (stable markers, neutral frames, anchors, regions).
    anchors : (a,) int64
        Vertices held at rest.
    binding : MarkerBinding
        Where the mapped markers sit on the mesh.
    driving_positions : (F, m, 3) float64
        What the driver was given per frame (stabilised, retargeted), NaN where missing.
    stabilisation : Stabilisation or None
        The head poses removed (None without ``stabilise``).
    retargeter : Retargeter or None
        The map from the actor's stabilised markers to the mesh (None without retargeting).
    """

    frames: np.ndarray
    frame_rate: float
    driver: object
    markers: np.ndarray
    held_frames: np.ndarray
    gaps: GapReport
    timings: dict = field(default_factory=dict)
    stabilised: bool = True
    retargeted: bool = True
    choices: list = field(default_factory=list)
    anchors: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    binding: object = None
    driving_positions: np.ndarray | None = None
    stabilisation: object = None
    retargeter: object = None


#: Largest mesh coordinate a take is prepared for: squared distances and areas of the mesh (neutral
#: choice, retargeting, anchors) stay finite in float64 below it. The SSLPA driver itself normalises
#: its mesh (make_driver is exact to 1e100); the baselines stop at :data:`facedrive.mesh.MAX_COORDINATE`.
MAX_PREPARED_MESH_COORDINATE = 1e150


def prepare_take(mesh, take: Take, marker_map: dict, preparation: TakePreparation | None = None, *,
                 report=None, consume: bool = False, head_poses: bool = False) -> PreparedTake:
    """Everything before the driver: units, stabilisation, neutral, retargeting, anchors, held frames.

    Parameters
    ----------
    mesh : Mesh
        The neutral face to animate.
    take : Take
        Marker positions (F, M, 3), NaN where missing.
    marker_map : dict of str -> int or SurfacePoint
        Marker name -> the mesh vertex or surface point it drives (e.g. from
        ``facedrive register``). Take markers not in the map (for example head markers)
        are used for stabilisation only.
    preparation : TakePreparation, optional
        The options (default: every default).
    report : callable, optional
        ``report(text)`` for each automatic choice, as it is made.
    consume : bool
        The caller gives the take up: its positions array is converted, stabilised and
        retargeted in place and becomes the driving positions, so that preparing a long take
        holds no second copy of it; the take's positions must not be used afterwards. The
        stabilisation's head poses are then kept only where the drive needs them
        (``repose_head``, or ``head_poses``). Default False: the take is left as it was.
    head_poses : bool
        Keep the stabilisation's per-frame head poses (rotations and translations, 96 bytes a
        frame) of a consumed take, for outputs that carry the head motion (Live Link's head
        columns). Default False.

    Returns
    -------
    PreparedTake

    Examples
    --------
    >>> from facedrive.datasets import load_face_model
    >>> from facedrive.motion import load_bundled_take
    >>> synthetic = load_bundled_take()
    >>> mesh = load_face_model().mesh(synthetic.target_neutral())
    >>> prepared = prepare_take(mesh, synthetic.take.select(frames=slice(0, 60)), synthetic.marker_map,
    ...                         TakePreparation(neutral_frames="0:30"))
    >>> prepared.positions.shape[0], len(prepared.anchors) > 0
    (60, True)
    """
    options = TakePreparation() if preparation is None else preparation
    if not isinstance(options, TakePreparation):
        raise FaceDriveError(f"preparation: expected a TakePreparation, got {type(options).__name__}")
    mesh: Mesh = as_mesh(mesh)
    if not isinstance(take, Take):
        raise FaceDriveError(f"take: expected a facedrive.motion.Take, got {type(take).__name__}")
    choices: list[str] = []

    def chose(text: str) -> None:
        choices.append(text)
        if report is not None:
            report(text)

    timings: dict = {}
    t0 = time.perf_counter()
    columns, binding = resolve_marker_map(take, marker_map, mesh)
    consume = boolean(consume, "consume")
    take = take.to_units(options.mesh_units, in_place=consume).to_up_axis(options.mesh_up_axis, in_place=consume)
    mesh_largest = float(np.max(np.abs(mesh.vertices)))
    if mesh_largest > MAX_PREPARED_MESH_COORDINATE:  # distances and areas square it: they would overflow
        raise FaceDriveError(f"{mesh.source}: a vertex coordinate of {mesh_largest:.3g}, beyond the "
                             f"{MAX_PREPARED_MESH_COORDINATE:.0e} a take can be prepared for; rescale the mesh")
    largest = take.largest_coordinate()
    if largest > MAX_COORDINATE:  # finite, but the fits' squares and products overflow: no capture is that large
        raise FaceDriveError(f"{take.source}: a marker coordinate of {largest:.3g} {options.mesh_units}, beyond the "
                             f"{MAX_COORDINATE:.0e} a take may reach to be driven (check its units and numbers)")
    names = [take.marker_names[c] for c in columns]

    valid_pose = np.ones(take.n_frames, dtype=bool)
    # all the take's markers in order (the usual case): positions as they are, no copy of a long take
    everything = np.array_equal(columns, np.arange(take.n_markers))
    stabilisation = None
    if options.stabilise:
        stable_markers = options.stable_markers
        if isinstance(stable_markers, str) and stable_markers == STABLE_AUTO or (
                stable_markers is None and sum(n in take.marker_names for n in DEFAULT_STABLE_MARKERS) < 3):
            stable = choose_stable_markers(take)
            chose(str(stable))
            stable_markers = stable.names
        # consumed, in the take's own array (the gaps are the take's, so they are measured first)
        gaps = gap_report(take, options.max_gap_frames, markers=None if everything else names)
        # consumed and never reposed: no per-frame head pose is kept beside the positions
        stabilisation = stabilise_take(take, stable_markers=stable_markers, out=take.positions if consume else None,
                                       poses=not consume or options.repose_head or head_poses)
        valid_pose = stabilisation.valid
        positions = stabilisation.positions if everything else stabilisation.positions[:, columns]
    else:
        gaps = gap_report(take, options.max_gap_frames, markers=None if everything else names)
        positions = take.positions if everything else take.positions[:, columns]
    # from here on only the driving positions and the take's description are needed: a
    # converted copy of a long take is let go (the positions driven are their own array)
    source, frame_rate, n_frames_in_take = take.source, take.frame_rate, take.n_frames
    del take

    if isinstance(options.neutral_frames, str) and options.neutral_frames in (NEUTRAL_AUTO, *NEUTRAL_POLICIES):
        policy = {} if options.neutral_frames == NEUTRAL_AUTO else {"policy": options.neutral_frames}
        neutral = choose_neutral_frames(positions, frame_rate, mesh_points=binding.points(mesh.vertices),
                                        units=options.mesh_units, **policy)
        chose(str(neutral))
        if neutral.warning and report is not None:
            report(neutral.warning)
        neutral_slice = neutral.frames
    else:
        neutral_slice = parse_frame_range(options.neutral_frames, n_frames_in_take)

    retargeter = None
    if options.retarget is not None:
        # a marker missing over the whole neutral hold takes its neutral from the frames of that pose (or the
        # nearest pose) that see it
        actor_neutral, apart = held_pose(positions, neutral_slice)
        if not np.isfinite(actor_neutral).all():  # checked here to name the markers, the take and the option
            absent = [n for n, ok in zip(names, np.isfinite(actor_neutral).all(axis=1), strict=True) if not ok]
            raise FaceDriveError(f"{source}: markers {', '.join(absent[:5])} are missing in every frame of the take, "
                                 f"so no neutral frames give them a neutral; remove them from --map")
        if (apart > 0).any():
            filled = [n for n, a in zip(names, apart, strict=True) if a > 0]
            chose(f"neutral of {', '.join(filled[:5])}{' ...' if len(filled) > 5 else ''} (missing in every neutral "
                  f"frame): from the take's frames nearest that pose that see them (at most {apart.max():.3g} "
                  f"{options.mesh_units} RMS from it)")
        regions = options.regions
        if options.retarget == "region" and (regions is None or (isinstance(regions, str)
                                                                 and regions == REGIONS_AUTO)):
            regions = marker_regions(actor_neutral, names)
            chose("regions (auto): " + "; ".join(f"{r}: {', '.join(m)}" for r, m in regions.items()))
        retargeter = Retargeter(actor_neutral, binding.points(mesh.vertices), scaling=options.retarget,
                                regions=regions if options.retarget == "region" else None, align=options.align,
                                marker_names=names)
        # consumed, or a column subset of the take (already a copy): retargeted where it is
        positions = retargeter.apply(positions, out=positions if consume or not everything else None)
    if stabilisation is not None and not options.repose_head:
        # its copy of the positions is no longer needed (the head poses are: cleaning maps samples through them,
        # unless the caller gave the take up to drive it)
        stabilisation = (None if consume and not head_poses else dataclasses.replace(stabilisation, take=None))
    timings["prepare"] = time.perf_counter() - t0

    solvable = valid_pose & np.isfinite(positions).all(axis=2).any(axis=1)
    held = np.flatnonzero(~solvable)
    if len(held) and (options.empty_frames == "error" or len(held) == n_frames_in_take):
        why = "no valid head pose or no driving marker"
        raise FaceDriveError(
            f"{source}: {len(held)} frames cannot be solved ({why}), first frame {int(held[0])}"
            + ("" if options.empty_frames == "error" else "; no frame of the take can be solved")
        )
    # each output frame shows itself or, when it cannot be solved, the nearest solved frame (by index);
    # resolving that per frame lets a chunk be driven without any frame outside it
    todo = np.flatnonzero(solvable)
    shown = np.arange(n_frames_in_take)
    if len(held):
        after = todo[np.clip(np.searchsorted(todo, held), 0, len(todo) - 1)]
        before = todo[np.clip(np.searchsorted(todo, held) - 1, 0, len(todo) - 1)]
        shown[held] = np.where(np.abs(before - held) <= np.abs(after - held), before, after)
    pose = None
    if options.repose_head:
        rot, trans = stabilisation.rotations, stabilisation.translations
        if retargeter is not None:
            rot, trans = retargeter.pose_to_mesh(rot, trans)
        pose = (rot, trans, np.isfinite(rot).all(axis=(1, 2)) & np.isfinite(trans).all(axis=1))

    t1 = time.perf_counter()
    anchor_vertices = resolve_anchors(mesh, options.anchors, binding.vertices, chose)
    timings["anchors"] = time.perf_counter() - t1
    return PreparedTake(mesh, options, source, frame_rate, positions, binding, anchor_vertices, held, shown,
                        gaps, choices, timings, stabilised=options.stabilise, retargeted=retargeter is not None,
                        pose=pose, stabilisation=stabilisation, retargeter=retargeter)


def build_take_driver(config: DriverConfig, prepared: PreparedTake, report=None):
    """The driver of ``config`` for a prepared take's markers (vertices or surface points) and anchors.

    A learned prior (``prior=`` example displacements) gets its weight lambda from the take's
    own leave-one-marker-out (:func:`facedrive.loo.choose_prior_lambda`, ``inf`` among the
    choices: no prior where it does not help this take), not from its cross-validation over
    the examples alone; the choice is passed to ``report``.

    Examples
    --------
    >>> from facedrive.datasets import load_face_model
    >>> from facedrive.motion import load_bundled_take
    >>> synthetic = load_bundled_take()
    >>> mesh = load_face_model().mesh(synthetic.target_neutral())
    >>> prepared = prepare_take(mesh, synthetic.take.select(frames=slice(0, 30)), synthetic.marker_map,
    ...                         TakePreparation(neutral_frames="0:30", anchors="none"))
    >>> build_take_driver(DriverConfig("rbf"), prepared).n_markers == prepared.binding.n_markers
    True
    """
    params = config.driver_params()
    training = params.pop("prior", None) if config.method.startswith("sslpa-") else None
    driver = make_driver(config.method, prepared.mesh, prepared.binding.markers, anchors=prepared.anchors, **params)
    if training is None:
        return driver
    from .loo import choose_prior_lambda
    from .prior import LearnedPrior, check_prior_inputs

    training = check_prior_inputs(training, prepared.mesh.n_vertices, None)
    lam, rms = choose_prior_lambda(driver, training, prepared.positions)
    how = "by the take's leave-one-marker-out"
    if lam is None:  # no complete frame to measure on: the examples' own cross-validation
        driver.prior = LearnedPrior.for_driver(driver, training)
        lam, how = driver.prior.lam, "by cross-validation over the examples (no frame has every marker)"
    elif np.isfinite(lam):
        driver.prior = LearnedPrior.for_driver(driver, training, lambdas=(lam,))
    if report is not None:
        gain = (f" ({rms[np.inf]:.4g} -> {rms[lam]:.4g}, {100 * (rms[lam] / rms[np.inf] - 1):+.1f}%)" if rms else "")
        report(f"prior: lambda {lam:g} {how}{gain}" + ("; the prior does not help this take, so it is not used"
                                                         if np.isinf(lam) else ""))
    return driver


def drive_take(driver, prepared: PreparedTake, writer=None, *, batch_size: int = 500,
               progress=None) -> AnimationResult:
    """Drive a prepared take with any driver of the one protocol, into memory or a frame writer.

    Parameters
    ----------
    driver
        From :func:`build_take_driver` (or :func:`facedrive.make_driver`) for the prepared
        take's mesh, markers and anchors: ``driver.drive(positions, missing=..., out=...)``.
    prepared : PreparedTake
    writer : FrameWriter, optional
        Stream the take: each chunk of frames goes to ``writer.write`` as soon as it is
        driven (see :mod:`facedrive.export.stream`) and ``result.frames`` is None, so memory
        does not grow with the take's length. The caller closes the writer.
    batch_size : int
        Frames per ``drive`` call.
    progress : callable, optional
        ``progress(done, total)`` after each batch.

    Returns
    -------
    AnimationResult

    Examples
    --------
    >>> from facedrive.datasets import load_face_model
    >>> from facedrive.motion import load_bundled_take
    >>> synthetic = load_bundled_take()
    >>> mesh = load_face_model().mesh(synthetic.target_neutral())
    >>> prepared = prepare_take(mesh, synthetic.take.select(frames=slice(0, 30)), synthetic.marker_map,
    ...                         TakePreparation(neutral_frames="0:30"))
    >>> drive_take(build_take_driver(DriverConfig(), prepared), prepared).frames.shape
    (30, 11248, 3)
    """
    from .errors import positive_int

    batch_size = positive_int(batch_size, "batch_size")
    mesh, positions = prepared.mesh, prepared.positions
    n_frames, n = prepared.n_frames, mesh.n_vertices
    if writer is None:
        _check_in_memory(prepared.source, n_frames, n)
    if (not hasattr(driver, "drive") or getattr(driver, "n_markers", None) != prepared.binding.n_markers
            or len(getattr(driver, "anchors", ())) != len(prepared.anchors)):
        raise FaceDriveError("driver: must be built for this mesh, the take's binding and anchors "
                             "(build_take_driver(config, prepare_take(...)))")
    if not getattr(driver, "solves_missing", False) and not np.isfinite(positions[prepared.solved_frames]).all():
        raise FaceDriveError(f"method: {getattr(driver, 'name', type(driver).__name__)} cannot solve frames with "
                             f"missing markers; use {DEFAULT_DRIVER}, which does")
    t2 = time.perf_counter()
    shown, pose = prepared.shown, prepared.pose
    dtype = np.dtype(getattr(driver, "dtype", np.float32))
    # frames live as (F, 3, N) blocks seen as (F, N, 3): the driver's one product per chunk writes
    # straight into them. Streamed, one chunk-sized block is reused, so memory does not grow with the take.
    chunk = max(1, min(batch_size, _STREAM_CHUNK_BYTES // (3 * n * dtype.itemsize)))
    if writer is None:
        frames = np.empty((n_frames, 3, n), dtype=dtype).transpose(0, 2, 1)
    else:
        frames = None
        buffer = np.empty((min(chunk, n_frames), 3, n), dtype=dtype)
    for start in range(0, n_frames, chunk):
        stop = min(start + chunk, n_frames)
        out = frames[start:stop] if writer is None else buffer[: stop - start].transpose(0, 2, 1)
        driver.drive(positions[shown[start:stop]], missing="solve", out=out)
        # a held frame whose nearest solved frame is in this chunk is a bitwise copy of it
        local = shown[start:stop] - start
        copied = np.flatnonzero((local != np.arange(stop - start)) & (local >= 0) & (local < stop - start))
        out[copied] = out[local[copied]]
        if pose is not None:
            ok = np.flatnonzero(pose[2][start:stop])
            out[ok] = repose(out[ok], pose[0][start + ok], pose[1][start + ok])
        if writer is not None:
            writer.write(out)
        if progress is not None:
            progress(stop, n_frames)
    timings = dict(prepared.timings)
    timings["drive"] = time.perf_counter() - t2
    timings["frames_per_second"] = n_frames / timings["drive"] if timings["drive"] > 0 else float("inf")
    return AnimationResult(frames, prepared.frame_rate, driver, prepared.binding.vertices, prepared.held_frames,
                           prepared.gaps, timings, stabilised=prepared.stabilised, retargeted=prepared.retargeted,
                           choices=list(prepared.choices), anchors=prepared.anchors, binding=prepared.binding,
                           driving_positions=positions, stabilisation=prepared.stabilisation,
                           retargeter=prepared.retargeter)


def _check_in_memory(source: str, n_frames: int, n_vertices: int) -> None:
    held_bytes = n_frames * n_vertices * 3 * 4
    if held_bytes > IN_MEMORY_LIMIT:
        raise FaceDriveError(
            f"{source}: {n_frames} frames of {n_vertices} vertices are {held_bytes / 2**30:.1f} GiB, "
            f"more than the {IN_MEMORY_LIMIT / 2**30:.0f} GiB a take may hold in memory (a GLB's morph basis or "
            f"a preview needs every frame); stream it to OUT.npz, OUT.raw, OUT.usdc or a folder of frames, or drive a "
            f"shorter range"
        )


def split_options(options: dict, method: str = DEFAULT_DRIVER, batch_size: int = 500):
    """Flat keyword options as a take's preparation and its driver's configuration.

    :class:`TakePreparation`'s fields go to the preparation; every other key is a driver
    parameter (for SSLPA: dim, beta, patches, ...), checked by :class:`DriverConfig`.

    Examples
    --------
    >>> preparation, config = split_options({"neutral_frames": "0:30", "beta": 5.0})
    >>> preparation.neutral_frames, config.method, config.params
    ('0:30', 'sslpa-ltsa', {'beta': 5.0})
    """
    names = TakePreparation.field_names()
    preparation = TakePreparation(**{k: v for k, v in options.items() if k in names})
    return preparation, DriverConfig(method, {k: v for k, v in options.items() if k not in names}, batch_size)


def animate_take(mesh, take: Take, marker_map: dict, *, method: str = DEFAULT_DRIVER, batch_size: int = 500,
                 progress=None, report=None, writer=None, driver=None, **options) -> AnimationResult:
    """Drive a mesh with a whole take in one call: :func:`prepare_take`, then :func:`drive_take`.

    Every automatic choice (stable markers, neutral frames, anchors, regions) is described
    in ``result.choices`` and passed to ``report`` as it is made; each can be overridden.

    Parameters
    ----------
    mesh : Mesh
        The neutral face to animate.
    take : Take
        Marker positions (F, M, 3), NaN where missing.
    marker_map : dict of str -> int or SurfacePoint
        Marker name -> the mesh vertex or surface point it drives.
    method : str
        Any :func:`facedrive.make_driver` name (default ``"sslpa-ltsa"``).
    batch_size : int
        Frames per ``drive`` call (bounds memory).
    progress : callable, optional
        ``progress(done, total)`` after each batch.
    report : callable, optional
        ``report(text)`` for each automatic choice.
    writer : FrameWriter, optional
        Stream the take (see :func:`drive_take`).
    driver : optional
        One already built for this mesh, the take's binding and anchors (then no set-up is
        done and no driver parameter may be given).
    **options
        :class:`TakePreparation`'s fields (mesh_units, stabilise, neutral_frames, retarget,
        anchors, ...) and the driver's own parameters (for SSLPA: dim, beta, patches, ...).

    Returns
    -------
    AnimationResult

    Examples
    --------
    >>> from facedrive.datasets import load_face_model
    >>> from facedrive.motion import load_bundled_take
    >>> synthetic = load_bundled_take()
    >>> mesh = load_face_model().mesh(synthetic.target_neutral())
    >>> result = animate_take(mesh, synthetic.take.select(frames=slice(0, 60)), synthetic.marker_map,
    ...                       neutral_frames="0:30")
    >>> result.frames.shape
    (60, 11248, 3)
    """
    preparation, config = split_options(options, method, batch_size)
    if driver is not None and config.params:
        raise FaceDriveError("driver: a prebuilt driver takes no driver options")
    if writer is None and isinstance(take, Take):  # refused before any work, not after the preparation
        _check_in_memory(take.source, take.n_frames, as_mesh(mesh).n_vertices)
    prepared = prepare_take(mesh, take, marker_map, preparation, report=report)
    t1 = time.perf_counter()
    if driver is None:
        driver = build_take_driver(config, prepared, report=report)
    setup = time.perf_counter() - t1
    result = drive_take(driver, prepared, writer, batch_size=config.batch_size, progress=progress)
    result.timings["setup"] = setup
    return result
