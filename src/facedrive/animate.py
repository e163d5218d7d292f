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

Frames that cannot be solved (every driving marker missing, or too few stable markers to
fit the head pose) are never invented silently: with ``empty_frames="error"`` the take is
refused, with ``"hold"`` (default) the nearest solved frame is repeated and the frames are
listed in the result's report.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from .errors import FaceDriveError
from .mesh import Mesh, as_mesh
from .motion import (DEFAULT_STABLE_MARKERS, SCALINGS, GapReport, Retargeter, Take, gap_report, neutral_pose, repose,
                     resolve_marker_map, stabilise as stabilise_take)
from .motion.auto import NEUTRAL_AUTO, choose_neutral_frames, choose_stable_markers, marker_regions
from .motion.io import UNITS
from .solve import FaceDriver

__all__ = ["AnimationResult", "animate_take", "parse_frame_range", "OUTPUT_KINDS", "ANCHORS_AUTO", "ANCHORS_NONE",
           "STABLE_AUTO", "REGIONS_AUTO", "build_driver"]

#: ``anchors=`` / ``--anchors`` values besides a vertex list: choose them, or use none.
ANCHORS_AUTO, ANCHORS_NONE = "auto", "none"
#: ``stable_markers=`` / ``--stable-markers`` value for the automatic choice.
STABLE_AUTO = "auto"
#: ``regions=`` / ``--regions`` value for regions found from the marker layout.
REGIONS_AUTO = "auto"

_STREAM_CHUNK_BYTES = 256 * 2**20  # driven frames held at once: ~30 frames of a 714k-vertex head in float32
#: Largest take (bytes of float32 frames) held in memory; a longer one must be streamed to a writer.
IN_MEMORY_LIMIT = 4 * 2**30

#: What ``facedrive animate -o OUT`` can write, by OUT's suffix ("folder": no suffix); the
#: CLI's checks and help are made from this one table.
OUTPUT_KINDS = {".glb": "glTF 2.0 binary with morph targets (the rig's with --rig)",
                ".usdc": "USD point cache (binary)", ".usda": "USD point cache (text)",
                ".npz": "NPZ point cache", ".raw": "raw float32 point cache with a JSON header (memory-mappable)",
                ".fbx": "FBX with the mesh, UVs and blend shapes with their weight curves (the GLB's basis, the "
                        "rig's shapes with --rig), written by Blender (--blender PATH)",
                ".csv": "rig weight curves (needs --rig; --curves livelink: Live Link Face's ARKit CSV)",
                "folder": "one OBJ or PLY file per frame"}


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
    driver : FaceDriver
    markers : (m,) int64
        Mesh vertices driven by the take's mapped markers (map order); for surface-point
        markers the largest-weight corner of each (``binding`` has the points).
    held_frames : (H,) int64
        Frames that could not be solved and repeat the nearest solved frame.
    gaps : GapReport
        Gaps of the driving markers longer than allowed.
    timings : dict
        Seconds per stage (``setup``, ``drive``, ...) and ``frames_per_second``.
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
    """

    frames: np.ndarray
    frame_rate: float
    driver: FaceDriver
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


def parse_frame_range(text, n_frames: int, *, name: str = "--neutral-frames") -> slice:
    """Parse ``"A:B"`` (frames A..B-1) or ``"A"`` (one frame) into a slice within the take."""
    if isinstance(text, slice):
        s = text
    else:
        try:
            parts = [p.strip() for p in str(text).split(":")]
            if len(parts) == 1:
                a = int(parts[0])
                s = slice(a, a + 1)
            elif len(parts) == 2:
                s = slice(int(parts[0]) if parts[0] else 0, int(parts[1]) if parts[1] else n_frames)
            else:
                raise ValueError
        except ValueError:
            raise FaceDriveError(f"{name}: expected A:B or A (frame indices), got {text!r}") from None
    start, stop, _ = s.indices(n_frames)
    if stop <= start:
        raise FaceDriveError(f"{name}: the range {text!r} holds no frame of the take's {n_frames}")
    return slice(start, stop)


def animate_take(mesh, take: Take, marker_map: dict, *, mesh_units: str = "cm", mesh_up_axis: str = "y",
                 stabilise: bool = True, stable_markers=None, neutral_frames=NEUTRAL_AUTO,
                 retarget: str | None = "global", regions=None, align: bool = True, repose_head: bool = False,
                 max_gap_frames: int = 15, empty_frames: str = "hold", batch_size: int = 500, progress=None,
                 method: str = "sslpa-ltsa", anchors=ANCHORS_AUTO, report=None, prepare_only: bool = False,
                 writer=None, driver=None, **driver_params) -> AnimationResult:
    """Drive a mesh with a whole take: stabilise, retarget, factor once, drive in batches.

    Every automatic choice (stable markers, neutral frames, anchors, regions) is described
    in ``result.choices`` and passed to ``report`` as it is made; each can be overridden.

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
    mesh_units : {"mm", "cm", "m"}
        Units of the mesh; the take is converted to them.
    mesh_up_axis : {"y", "z"}
    stabilise : bool
        Remove the rigid head motion (least-squares rigid fit of ``stable_markers``).
    stable_markers : sequence of str, "auto" or None
        ``None``: the named forehead / nose-bridge / temple set where the take has it, else
        the automatic choice (:func:`facedrive.motion.auto.choose_stable_markers`).
    neutral_frames : "auto", str or slice
        The actor's neutral (``"A:B"``, averaged, NaN-aware): displacements are measured
        from it when retargeting. ``"auto"``: the window closest to the median pose.
    retarget : {"global", "region", "none"} or None
        Carry each marker's displacement from the actor's neutral onto its mesh point,
        scaled globally, per region or not at all (``"none"``: the take is already in the
        mesh's size). ``None`` feeds the (stabilised) positions straight to the driver:
        the markers must then sit on the mesh, in its frame.
    regions : dict or "auto", optional
        Region name -> marker names, for ``retarget="region"``; ``"auto"`` (the default
        there) groups the marker layout (:func:`facedrive.motion.auto.marker_regions`).
    align : bool
        Rotate the actor's frame onto the mesh's (similarity fit of the neutral markers).
    repose_head : bool
        Give the driven meshes the take's head motion back (in the mesh's frame).
    max_gap_frames : int
        Gaps of a driving marker longer than this are reported in ``result.gaps``.
    empty_frames : {"hold", "error"}
        A frame that cannot be solved: repeat the nearest solved frame (and report it), or
        refuse the take.
    batch_size : int
        Frames per ``drive`` call (bounds memory).
    progress : callable, optional
        ``progress(done, total)`` after each batch.
    method : str
        Any :func:`facedrive.make_driver` name (``"ltsa"`` / ``"lle"`` mean the SSLPA ones).
    anchors : "auto", "none", None or (a,) int array
        Vertices held at rest. ``"auto"``: vertices geodesically far from every marker
        (:func:`facedrive.register.auto_anchors`), none when the markers cover the mesh.
        Drivers other than SSLPA get them as extra markers at their rest positions.
    report : callable, optional
        ``report(text)`` for each automatic choice.
    prepare_only : bool
        Stop before the driver is built: the result has the choices, binding, anchors and
        ``driving_positions``, but no frames and no driver (for evaluations that build
        their own drivers).
    **driver_params
        Passed to the driver (for SSLPA: dim, beta, patches, formulation, ...).
    writer : FrameWriter, optional
        Stream the take: each chunk of frames goes to ``writer.write`` as soon as it is
        driven (see :mod:`facedrive.export.stream`) and ``result.frames`` is None, so memory
        does not grow with the take's length. The caller closes the writer.
    driver : FaceDriver or baseline driver, optional
        One already built for ``mesh``, the take's binding and anchors (``facedrive batch``
        shares one among the takes of a mesh, map and options, built with
        ``prepare_only=True`` and :func:`build_driver`); then no set-up is done.

    Returns
    -------
    AnimationResult

    Examples
    --------
    >>> from facedrive.animate import animate_take
    >>> from facedrive.datasets import load_face_model
    >>> from facedrive.motion import load_bundled_take
    >>> synthetic = load_bundled_take()
    >>> mesh = load_face_model().mesh(synthetic.target_neutral())
    >>> result = animate_take(mesh, synthetic.take.select(frames=slice(0, 60)), synthetic.marker_map,
    ...                       neutral_frames="0:30")
    >>> result.frames.shape
    (60, 11248, 3)
    """
    from .drivers import driver_names
    from .errors import one_of, positive_int

    mesh: Mesh = as_mesh(mesh)
    if not isinstance(take, Take):
        raise FaceDriveError(f"take: expected a facedrive.motion.Take, got {type(take).__name__}")
    one_of(mesh_units, UNITS, "mesh_units")
    if retarget is not None:
        one_of(retarget, SCALINGS, "retarget")
    one_of(empty_frames, ("hold", "error"), "empty_frames")
    batch_size = positive_int(batch_size, "batch_size")
    method = _driver_name(method)
    one_of(method, driver_names(), "method")
    if repose_head and not stabilise:  # refused before any work, not after the whole take
        raise FaceDriveError("repose_head: needs stabilise=True (the head motion comes from the stabilisation)")
    held_bytes = take.n_frames * mesh.n_vertices * 3 * 4
    if writer is None and held_bytes > IN_MEMORY_LIMIT and not prepare_only:
        raise FaceDriveError(
            f"{take.source}: {take.n_frames} frames of {mesh.n_vertices} vertices are {held_bytes / 2**30:.1f} GiB, "
            f"more than the {IN_MEMORY_LIMIT / 2**30:.0f} GiB a take may hold in memory (a GLB's morph basis or "
            f"a preview needs every frame); stream it to OUT.npz, OUT.raw, OUT.usdc or a folder of frames, or drive a "
            f"shorter range"
        )
    choices: list[str] = []

    def chose(text: str) -> None:
        choices.append(text)
        if report is not None:
            report(text)

    timings: dict = {}
    t0 = time.perf_counter()
    columns, binding = resolve_marker_map(take, marker_map, mesh)
    vertices = binding.vertices
    take = take.to_units(mesh_units).to_up_axis(mesh_up_axis)
    names = [take.marker_names[c] for c in columns]

    valid_pose = np.ones(take.n_frames, dtype=bool)
    stabilisation = None
    if stabilise:
        if isinstance(stable_markers, str) and stable_markers == STABLE_AUTO or (
                stable_markers is None and sum(n in take.marker_names for n in DEFAULT_STABLE_MARKERS) < 3):
            stable = choose_stable_markers(take)
            chose(str(stable))
            stable_markers = stable.names
        stabilisation = stabilise_take(take, stable_markers=stable_markers)
        valid_pose = stabilisation.valid
        positions = stabilisation.positions[:, columns]
    else:
        positions = take.positions[:, columns]
    driving_take = take.select(markers=names)
    gaps = gap_report(driving_take, max_gap_frames)

    if isinstance(neutral_frames, str) and neutral_frames == NEUTRAL_AUTO:
        neutral = choose_neutral_frames(positions, take.frame_rate)
        chose(str(neutral))
        neutral_slice = neutral.frames
    else:
        neutral_slice = parse_frame_range(neutral_frames, take.n_frames)

    retargeter = None
    if retarget is not None:
        actor_neutral = neutral_pose(positions, neutral_slice)
        if not np.isfinite(actor_neutral).all():
            absent = [n for n, ok in zip(names, np.isfinite(actor_neutral).all(axis=1), strict=True) if not ok]
            raise FaceDriveError(
                f"{take.source}: markers {', '.join(absent[:5])} are missing in every neutral frame "
                f"{neutral_slice.start}:{neutral_slice.stop}; choose other --neutral-frames"
            )
        if retarget == "region" and (regions is None or (isinstance(regions, str) and regions == REGIONS_AUTO)):
            regions = marker_regions(actor_neutral, names)
            chose("regions (auto): " + "; ".join(f"{r}: {', '.join(m)}" for r, m in regions.items()))
        retargeter = Retargeter(actor_neutral, binding.points(mesh.vertices), scaling=retarget,
                                regions=regions if retarget == "region" else None, align=align, marker_names=names)
        positions = retargeter.apply(positions)
    timings["prepare"] = time.perf_counter() - t0

    solvable = valid_pose & np.isfinite(positions).all(axis=2).any(axis=1)
    held = np.flatnonzero(~solvable)
    if len(held) and (empty_frames == "error" or len(held) == take.n_frames):
        why = "no valid head pose or no driving marker"
        raise FaceDriveError(
            f"{take.source}: {len(held)} frames cannot be solved ({why}), first frame {int(held[0])}"
            + ("" if empty_frames == "error" else "; no frame of the take can be solved")
        )

    t1 = time.perf_counter()
    anchor_vertices = _anchors(mesh, anchors, vertices, chose)
    if prepare_only:
        return AnimationResult(None, take.frame_rate, None, vertices, held, gaps, timings, stabilised=stabilise,
                               retargeted=retargeter is not None, choices=choices, anchors=anchor_vertices,
                               binding=binding, driving_positions=positions)
    if driver is None:
        driver = build_driver(method, mesh, binding, anchor_vertices, driver_params)
    elif driver_params or not hasattr(driver, "drive") or len(driver.markers) != len(binding.markers) + (
            0 if isinstance(driver, FaceDriver) else len(anchor_vertices)):
        raise FaceDriveError("driver: a prebuilt driver must be built for this mesh, the take's binding and anchors "
                             "(animate_take(..., prepare_only=True) and build_driver), and takes no driver options")
    timings["setup"] = time.perf_counter() - t1

    t2 = time.perf_counter()
    n_frames, n = take.n_frames, mesh.n_vertices
    todo = np.flatnonzero(solvable)
    sslpa = isinstance(driver, FaceDriver)
    if not sslpa and not np.isfinite(positions[todo]).all():
        raise FaceDriveError(f"method: {method} cannot solve frames with missing markers; use sslpa-ltsa or "
                             f"sslpa-lle, which do")
    # each output frame shows itself or, when it cannot be solved, the nearest solved frame (by index);
    # resolving that per frame lets a chunk be driven without any frame outside it
    shown = np.arange(n_frames)
    if len(held):
        after = todo[np.clip(np.searchsorted(todo, held), 0, len(todo) - 1)]
        before = todo[np.clip(np.searchsorted(todo, held) - 1, 0, len(todo) - 1)]
        shown[held] = np.where(np.abs(before - held) <= np.abs(after - held), before, after)
    pose = None
    if repose_head:
        rot, trans = stabilisation.rotations, stabilisation.translations
        if retargeter is not None:
            rot, trans = retargeter.pose_to_mesh(rot, trans)
        pose = (rot, trans, np.isfinite(rot).all(axis=(1, 2)) & np.isfinite(trans).all(axis=1))
    rest = mesh.vertices[anchor_vertices] if not sslpa and len(anchor_vertices) else None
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
        batch = positions[shown[start:stop]]
        if sslpa:
            driver.drive(batch, missing="solve", out=out)
        else:
            if rest is not None:  # baselines know no anchors: they are markers held at rest
                batch = np.concatenate([batch, np.broadcast_to(rest, (stop - start, *rest.shape))], axis=1)
            out[:] = driver.drive(batch)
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
    timings["drive"] = time.perf_counter() - t2
    timings["frames_per_second"] = n_frames / timings["drive"] if timings["drive"] > 0 else float("inf")
    return AnimationResult(frames, take.frame_rate, driver, vertices, held, gaps, timings,
                           stabilised=stabilise, retargeted=retargeter is not None, choices=choices,
                           anchors=anchor_vertices, binding=binding, driving_positions=positions)


def _driver_name(method: str) -> str:
    """A make_driver name; the bare patch models (``"ltsa"``, ``"lle"``) mean their SSLPA driver."""
    from .solve import METHODS

    return f"sslpa-{method}" if method in METHODS else method


def _anchors(mesh: Mesh, anchors, marker_vertices: np.ndarray, chose) -> np.ndarray:
    from .errors import vertex_indices
    from .register import auto_anchors

    if anchors is None or (isinstance(anchors, str) and anchors == ANCHORS_NONE):
        return np.zeros(0, dtype=np.int64)
    if isinstance(anchors, str):
        if anchors != ANCHORS_AUTO:
            raise FaceDriveError(f"anchors: expected {ANCHORS_AUTO!r}, {ANCHORS_NONE!r} or vertex indices, "
                                 f"got {anchors!r}")
        choice = auto_anchors(mesh, marker_vertices)
        chose(str(choice))
        return np.setdiff1d(choice.vertices, marker_vertices)
    found = vertex_indices(anchors, mesh.n_vertices, "anchors", allow_empty=True)
    both = np.intersect1d(found, marker_vertices)
    if len(both):
        raise FaceDriveError(f"anchors: vertex {int(both[0])} is also a marker; a vertex is one or the other")
    return found


def build_driver(method: str, mesh: Mesh, binding, anchors: np.ndarray, params: dict):
    """The driver ``animate_take`` builds for a binding's markers (vertex indices or surface points) and anchors."""
    from .drivers import make_driver
    from .surface_points import SurfacePoints

    markers = binding.markers
    if method.startswith("sslpa-"):
        params = dict(params)
        params.setdefault("dtype", "float32")
        return make_driver(method, mesh, markers, anchors=anchors if len(anchors) else None, **params)
    if len(anchors):  # baselines know no anchors: they become markers that stay at rest
        if isinstance(markers, SurfacePoints):
            rest = SurfacePoints.from_vertices(anchors, mesh)
            width = max(markers.weights.shape[1], rest.weights.shape[1])
            weights = np.zeros((len(markers) + len(rest), width))
            weights[: len(markers), : markers.weights.shape[1]] = markers.weights
            weights[len(markers):, : rest.weights.shape[1]] = rest.weights
            markers = SurfacePoints(np.concatenate([markers.faces, rest.faces]), weights)
        else:
            markers = np.concatenate([markers, anchors])
    return make_driver(method, mesh, markers, **params)
