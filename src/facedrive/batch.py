"""Many takes at once: ``facedrive batch MANIFEST -o OUTDIR`` on Dask distributed.

A manifest lists takes, each with its mesh, marker map, output and any ``facedrive
animate`` option by its long name. JSON::

    {"takes": [{"take": "day1/t001.c3d", "mesh": "head.obj", "map": "map.json",
                "output": "t001.npz", "neutral-frames": "0:10", "beta": 10}, ...]}

or CSV with a header row ``take,mesh,map,output,<option>,...`` (an empty cell leaves an
option unset). Input paths are absolute or relative to the manifest; outputs are relative
to OUTDIR. A flag (``no-stabilise``, ``repose``, ...) is on when its value is true.

How it runs
    Takes that share a mesh, map, options and the set of markers they carry share one
    :class:`~facedrive.FaceDriver`: it is built once on the client and scattered to every
    worker once (``Client.scatter(..., broadcast=True)``), never pickled per task. Each take
    is one task, which drives the take exactly as ``facedrive animate`` does and writes its
    output through a temporary file renamed into place. A take that fails is reported and
    does not stop the others. A rerun skips takes whose output exists: outputs appear only
    when complete, so an existing one is a finished one.

Where
    A ``LocalCluster`` on this machine by default (``workers`` processes, one thread each,
    since each take's drive is already one big BLAS product), or an existing scheduler
    (``scheduler="tcp://host:8786"``); the workers must see the manifest's paths.
"""

from __future__ import annotations

import csv
import json
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .errors import FaceDriveError, positive_int
from .limits import load_json

__all__ = ["BatchTake", "TakeOutcome", "read_manifest", "run_batch", "MANIFEST_SUFFIXES"]

MANIFEST_SUFFIXES = (".json", ".csv")
#: Workers of the default LocalCluster: this machine's two cores.
DEFAULT_WORKERS = 2
_REQUIRED = ("take", "mesh", "map", "output")
# animate_take's own keywords: the rest of animate_take_options is the driver's options
_TAKE_KEYWORDS = ("mesh_units", "mesh_up_axis", "stabilise", "stable_markers", "neutral_frames", "retarget",
                  "regions", "align", "repose_head", "max_gap_frames", "empty_frames")


@dataclass(frozen=True)
class BatchTake:
    """One row of a manifest, with resolved paths.

    Attributes
    ----------
    index : int
        Row in the manifest (0-based).
    take, mesh, map : Path
        Inputs, resolved against the manifest's folder.
    output : Path
        Resolved against OUTDIR.
    options : tuple of (str, str or None)
        ``animate`` options by long name; ``None`` for a flag that is on.
    """

    index: int
    take: Path
    mesh: Path
    map: Path
    output: Path
    options: tuple = ()

    @property
    def name(self) -> str:
        return self.take.name

    def argv(self) -> list[str]:
        """The ``facedrive animate`` command line of this take."""
        args = [str(self.mesh), str(self.take), "--map", str(self.map), "-o", str(self.output)]
        for key, value in self.options:
            args += [f"--{key}"] if value is None else [f"--{key}", value]
        return args


@dataclass
class TakeOutcome:
    """What became of one take: frames, speed, output, or the error that stopped it."""

    take: BatchTake
    frames: int = 0
    seconds: float = 0.0
    setup_seconds: float = 0.0
    skipped: bool = False
    error: str | None = None
    bad_input: bool = True
    timings: dict = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        return self.error is None

    @property
    def frames_per_second(self) -> float:
        return self.frames / self.seconds if self.seconds > 0 else float("nan")


def read_manifest(path, outdir) -> list[BatchTake]:
    """Read a JSON or CSV manifest of takes.

    Parameters
    ----------
    path : str or Path
        ``.json`` (``{"takes": [...]}``) or ``.csv`` (header row).
    outdir : str or Path
        Outputs are relative to it.

    Returns
    -------
    list of BatchTake

    Raises
    ------
    FaceDriveError
        Naming the manifest and the row, on a missing column, an unknown option, or two
        takes writing the same output.

    Examples
    --------
    >>> import json, tempfile, pathlib
    >>> folder = pathlib.Path(tempfile.mkdtemp())
    >>> _ = (folder / "m.json").write_text(json.dumps({"takes": [
    ...     {"take": "a.c3d", "mesh": "head.obj", "map": "map.json", "output": "a.npz", "beta": 5}]}))
    >>> [t] = read_manifest(folder / "m.json", folder / "out")
    >>> t.output.name, t.options
    ('a.npz', (('beta', '5'),))
    """
    path = Path(path)
    if path.suffix.lower() not in MANIFEST_SUFFIXES:
        raise FaceDriveError(f"{path}: a manifest must be {' or '.join(MANIFEST_SUFFIXES)}")
    if not path.is_file():
        raise FaceDriveError(f"{path}: no such manifest")
    try:
        if path.suffix.lower() == ".json":
            document = load_json(path)
            rows = document.get("takes") if isinstance(document, dict) else None
            if not isinstance(rows, list) or not all(isinstance(r, dict) for r in rows):
                raise FaceDriveError(f'{path}: expected {{"takes": [{{"take": ..., "mesh": ..., ...}}, ...]}}')
        else:
            with open(path, newline="") as handle:
                rows = [{k.strip(): v.strip() for k, v in row.items() if k is not None and v is not None and v.strip()}
                        for row in csv.DictReader(handle)]
    except (OSError, UnicodeDecodeError, json.JSONDecodeError, csv.Error) as exc:
        raise FaceDriveError(f"{path}: cannot read the manifest ({exc})") from None
    if not rows:
        raise FaceDriveError(f"{path}: the manifest lists no take")
    known = _animate_options()
    base, out = path.parent, Path(outdir)
    takes, seen = [], {}
    for i, row in enumerate(rows):
        where = f"{path}: take {i}"
        absent = [k for k in _REQUIRED if not row.get(k)]
        if absent:
            raise FaceDriveError(f"{where}: no {', '.join(absent)}")
        options = []
        for key, value in row.items():
            if key in _REQUIRED:
                continue
            if key not in known:
                raise FaceDriveError(f"{where}: unknown option '{key}'; use facedrive animate's long option names")
            if known[key]:  # a flag
                if _truthy(value, f"{where}: option '{key}'"):
                    options.append((key, None))
            elif value is not None:
                options.append((key, str(value)))
        output = out / str(row["output"])
        if output.resolve() in seen:
            raise FaceDriveError(f"{where}: writes {output}, as take {seen[output.resolve()]} does")
        seen[output.resolve()] = i
        takes.append(BatchTake(i, _resolve(base, row["take"]), _resolve(base, row["mesh"]), _resolve(base, row["map"]),
                               output, tuple(sorted(options))))
    return takes


def run_batch(takes, outdir, *, scheduler: str | None = None, workers: int = DEFAULT_WORKERS, processes: bool = True,
              progress=None, stats: dict | None = None) -> list[TakeOutcome]:
    """Drive every take of a manifest on Dask distributed; one task per take.

    Parameters
    ----------
    takes : list of BatchTake
        From :func:`read_manifest`.
    outdir : str or Path
        Created if absent.
    scheduler : str, optional
        Address of a running Dask scheduler; default a ``LocalCluster``.
    workers : int
        Workers of the LocalCluster (one thread each).
    processes : bool
        LocalCluster workers as processes (default) or threads in this process (quicker
        to start; the drive releases the GIL in BLAS, so threads also run in parallel).
    progress : callable, optional
        ``progress(outcome)`` as each take finishes.
    stats : dict, optional
        Filled with ``cluster_start_s`` (starting the LocalCluster or connecting) and
        ``tasks_s`` (from the first task submitted to the last result).

    Returns
    -------
    list of TakeOutcome, in manifest order
        ``timings`` of the first outcome of each shared driver hold ``scatter`` (seconds
        spent shipping it to the workers).
    """
    from distributed import Client, LocalCluster, as_completed

    workers = positive_int(workers, "workers")
    outdir = Path(outdir)
    outdir.mkdir(parents=True, exist_ok=True)
    outcomes: dict[int, TakeOutcome] = {}
    todo = []
    for t in takes:
        if t.output.exists():
            outcomes[t.index] = TakeOutcome(t, skipped=True)
            if progress is not None:
                progress(outcomes[t.index])
        else:
            todo.append(t)
    if not todo:
        return [outcomes[t.index] for t in takes]
    t_start = time.perf_counter()
    cluster = None
    if scheduler is None:
        cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=processes, dashboard_address=None)
    client = Client(cluster if cluster is not None else scheduler)
    stats = {} if stats is None else stats
    stats["cluster_start_s"] = time.perf_counter() - t_start
    t_tasks = time.perf_counter()
    try:
        futures = {}
        for key, (members, recipe) in _driver_groups(todo, outcomes, progress).items():
            try:
                driver, seconds = _build_driver(*recipe)
            except FaceDriveError as exc:  # e.g. a singular system: every take of this driver fails, the rest go on
                for t in members:
                    outcomes[t.index] = TakeOutcome(t, error=str(exc))
                    if progress is not None:
                        progress(outcomes[t.index])
                continue
            t0 = time.perf_counter()
            shared = client.scatter(_SharedDriver(driver, recipe), broadcast=True)  # once per worker, not once per task
            shipped = time.perf_counter() - t0
            for j, t in enumerate(members):
                future = client.submit(_drive_one, t, shared, key=f"take-{t.index}-{key[:8]}", pure=False)
                futures[future] = (t, seconds if j == 0 else 0.0, shipped if j == 0 else None)
            del driver
        for future in as_completed(list(futures)):
            t, setup, shipped = futures[future]
            try:
                outcome = future.result()
            except Exception as exc:  # a worker lost or a result that would not come back: this take only
                outcome = TakeOutcome(t, error=f"{type(exc).__name__}: {exc}", bad_input=False)
            outcome.setup_seconds = setup
            if shipped is not None:
                outcome.timings["scatter"] = shipped
            outcomes[t.index] = outcome
            if progress is not None:
                progress(outcome)
        stats["tasks_s"] = time.perf_counter() - t_tasks
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
    return [outcomes[t.index] for t in takes]


def _drive_one(take: BatchTake, driver) -> TakeOutcome:
    """One task: ``facedrive animate`` on one take with the shared driver; errors are returned, not raised."""
    import contextlib
    import io

    from .cli import animate_file

    t0 = time.perf_counter()
    try:
        args = _parse(take)
        with contextlib.redirect_stdout(io.StringIO()):  # the batch prints its own summary
            result = animate_file(args, driver=driver.driver, show_progress=False)
    except FaceDriveError as exc:
        return TakeOutcome(take, error=str(exc))
    except Exception as exc:  # noqa: BLE001 - isolate the take, report the cause
        return TakeOutcome(take, error=f"internal error: {type(exc).__name__}: {exc}", bad_input=False)
    return TakeOutcome(take, frames=int(result.timings["n_frames"]), seconds=time.perf_counter() - t0,
                       timings=dict(result.timings))


def _parse(take: BatchTake):
    from .cli import command_parser

    parser = command_parser("animate")
    try:
        args, extra = parser.parse_known_args(take.argv())
    except SystemExit:  # argparse has printed why; say which take
        raise FaceDriveError(f"take {take.index} ({take.take}): invalid animate options {take.options}") from None
    if extra:
        raise FaceDriveError(f"take {take.index} ({take.take}): unknown arguments {' '.join(extra)}")
    return args


def _driver_groups(takes, outcomes, progress) -> dict[str, tuple[list[BatchTake], tuple]]:
    """Takes grouped by what their FaceDriver depends on, each group with (mesh, vertices, options).

    A take that cannot be read fails here, alone.
    """
    import hashlib

    from .animate import _driver_name, animate_take
    from .cli import animate_take_options
    from .mesh import load_mesh
    from .motion import read_marker_map, read_take

    groups: dict[str, tuple[list[BatchTake], tuple]] = {}
    meshes: dict[Path, object] = {}
    for t in takes:
        try:
            args = _parse(t)
            mesh = meshes.get(t.mesh.resolve())
            if mesh is None:
                mesh = meshes[t.mesh.resolve()] = load_mesh(t.mesh)
            take = read_take(t.take, units=args.units, up_axis=args.up_axis, frame_rate=args.frame_rate)
            mapping = read_marker_map(t.map)
            # prepared exactly as animate prepares it: binding (vertices or surface points), anchors
            kwargs = animate_take_options(args, mesh, take, mapping)
            prepared = animate_take(mesh, take, mapping, prepare_only=True, **kwargs)
            method = _driver_name(kwargs.pop("method", "sslpa-ltsa"))
            kwargs.pop("anchors", None)
            driver_params = {k: v for k, v in kwargs.items() if k not in _TAKE_KEYWORDS}
            vertices = prepared.binding
            options = (method, prepared.anchors, driver_params)
            t.output.parent.mkdir(parents=True, exist_ok=True)
        except (FaceDriveError, OSError) as exc:
            outcomes[t.index] = TakeOutcome(t, error=str(exc))
            if progress is not None:
                progress(outcomes[t.index])
            continue
        digest = hashlib.sha256()
        digest.update(str(t.mesh.resolve()).encode())
        markers = vertices.markers
        if hasattr(markers, "faces"):  # surface points
            digest.update(markers.faces.tobytes())
            digest.update(markers.weights.tobytes())
        else:
            digest.update(np.asarray(markers).tobytes())
        digest.update(method.encode())
        digest.update(prepared.anchors.tobytes())
        for key in sorted(driver_params):  # arrays (a prior) by their bytes: repr truncates large ones
            value = driver_params[key]
            digest.update(key.encode())
            digest.update(np.ascontiguousarray(value).tobytes() if isinstance(value, np.ndarray) else repr(value).encode())
        members, _ = groups.setdefault(digest.hexdigest(), ([], (mesh, vertices, options)))
        members.append(t)
    return groups


def _build_driver(mesh, binding, options):
    """The driver that ``animate`` would build for this binding and options, and its set-up seconds."""
    from .animate import build_driver

    method, anchors, params = options
    t0 = time.perf_counter()
    driver = build_driver(method, mesh, binding, anchors, params)
    return driver, time.perf_counter() - t0


class _SharedDriver:
    """A FaceDriver as it travels to a worker.

    A driver with its N x m operator travels as its arrays (FaceDriver pickles without the
    sparse factor, which no path needs once the operator exists; the operator is most of the
    bytes). One without an operator travels as its recipe and is rebuilt on each worker,
    once, when the worker unpickles it.
    """

    def __init__(self, driver, recipe):
        self.driver, self.recipe = driver, recipe

    def __reduce__(self):
        if self.driver.has_operator:
            return _SharedDriver, (self.driver, None)
        return _rebuild_driver, (self.recipe,)


def _rebuild_driver(recipe) -> _SharedDriver:
    return _SharedDriver(_build_driver(*recipe)[0], recipe)


def _animate_options() -> dict[str, bool]:
    """``animate``'s long option names -> whether each is a flag (takes no value)."""
    import argparse

    from .cli import command_parser

    known = {}
    for action in command_parser("animate")._actions:
        for option in action.option_strings:
            if option.startswith("--") and option not in ("--help", "--map", "--output"):
                known[option[2:]] = isinstance(action, (argparse._StoreTrueAction, argparse._StoreFalseAction))
    return known


def _truthy(value, where: str) -> bool:
    if isinstance(value, bool):
        return value
    text = str(value).strip().lower()
    if text in ("1", "true", "yes", "on"):
        return True
    if text in ("0", "false", "no", "off", ""):
        return False
    raise FaceDriveError(f"{where}: expected true or false, got {value!r}")


def _resolve(base: Path, value) -> Path:
    p = Path(str(value)).expanduser()
    return p if p.is_absolute() else base / p
