"""Many takes at once: ``facedrive batch MANIFEST -o OUTDIR`` on Dask distributed.

A manifest lists takes, each with its mesh, marker map, output and any option of the take's
job by its field name (:mod:`facedrive.pipeline`: the fields of ``TakeInputs``,
``TakePreparation``, ``DriverConfig`` and ``OutputConfig``, or a driver parameter of the
registry such as ``beta``; dashes read as underscores). JSON::

    {"takes": [{"take": "day1/t001.c3d", "mesh": "head.obj", "map": "map.json",
                "output": "t001.npz", "neutral_frames": "0:10", "beta": 10}, ...]}

or CSV with a header row ``take,mesh,map,output,<field>,...`` (an empty cell leaves a field
at its default). Input paths (``take``, ``mesh``, ``map`` and the file fields ``anchors``,
``regions``, ``rig``, ``prior``) are absolute or relative to the manifest's folder, never to
the caller's. Every path a row writes (``output``, ``preview``) is relative to OUTDIR and
must stay inside it after symlinks (:func:`facedrive.files.confined_output`); no output may
lie inside another's folder. A true/false field (``stabilise``, ``repose_head``, ...) reads
true, false, yes, no, 1 or 0; numbers are read as numbers.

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
    (``scheduler="tcp://host:8786"``); the workers must see the manifest's paths. The
    address is checked before any work (:func:`scheduler_address`), and the waits for the
    scheduler and for its first worker are bounded (``scheduler_timeout``, 10 s).

Leftovers
    Before anything else, what a killed batch left in OUTDIR and the outputs' folders (its
    workers' temporaries and locks) is removed (:func:`facedrive.files.remove_leftovers`).
"""

from __future__ import annotations

import csv
import dataclasses
import json
import re
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .errors import FaceDriveError, positive_int, positive_number, quoted
from .files import confined_output, remove_leftovers
from .limits import load_json
from .pipeline import job_from_fields

__all__ = ["BatchTake", "TakeOutcome", "read_manifest", "run_batch", "scheduler_address", "MANIFEST_SUFFIXES"]

MANIFEST_SUFFIXES = (".json", ".csv")
#: Times a take runs again when the worker holding its shared driver dies (Dask itself reruns a task whose
#: own worker died, up to ``distributed.scheduler.allowed-failures`` times, then reports ``KilledWorker``).
LOST_WORKER_RETRIES = 2

#: Workers of the default LocalCluster: this machine's two cores.
DEFAULT_WORKERS = 2
#: Seconds to wait for a ``--scheduler`` to answer, and then for its first worker.
DEFAULT_SCHEDULER_TIMEOUT = 10.0
# Dask's comm back-ends (distributed.comm.registry.backends); checked without importing distributed
_SCHEDULER_SCHEMES = ("tcp", "tls", "ws", "wss", "ucx", "inproc")
_HOST = re.compile(r"\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9_]([A-Za-z0-9_.-]*[A-Za-z0-9_])?")
_REQUIRED = ("take", "mesh", "map", "output")
# fields that name a file the take reads: resolved against the manifest's folder (their keywords kept)
INPUT_FILE_OPTIONS = {"anchors": ("auto", "none"), "regions": ("auto",), "rig": (), "prior": ()}
# fields that name a file the take writes: confined to OUTDIR, as the output is
OUTPUT_FILE_OPTIONS = ("preview",)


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
    options : tuple of (str, object)
        The row's other fields (field name, value), as in the manifest.
    job : TakeJob
        The take's whole configuration (:mod:`facedrive.pipeline`).
    """

    index: int
    take: Path
    mesh: Path
    map: Path
    output: Path
    options: tuple = ()
    job: object = None

    @property
    def name(self) -> str:
        return self.take.name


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
    >>> t.output.name, t.job.driver.params
    ('a.npz', {'beta': 5})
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
            with open(path, newline="", encoding="utf-8-sig") as handle:  # a spreadsheet's byte-order mark
                rows = [{k.strip(): v.strip() for k, v in row.items() if k is not None and v is not None and v.strip()}
                        for row in csv.DictReader(handle)]
    except (OSError, UnicodeDecodeError, json.JSONDecodeError, csv.Error) as exc:
        raise FaceDriveError(f"{path}: cannot read the manifest ({exc})") from None
    if not rows:
        raise FaceDriveError(f"{path}: the manifest lists no take")
    base, out = path.parent, Path(outdir)
    takes, written = [], {}
    for i, row in enumerate(rows):
        where = f"{path}: take {i}"
        absent = [k for k in _REQUIRED if not row.get(k)]
        if absent:
            raise FaceDriveError(f"{where}: no {', '.join(absent)}")
        values = {k.replace("-", "_"): v for k, v in row.items()}
        for key in (*_REQUIRED, *OUTPUT_FILE_OPTIONS, "rig", "prior"):  # a file and nothing else: never a number
            if key in values and not isinstance(values[key], str):
                raise FaceDriveError(f"{where}: {key}: expected a file name (a string), got "
                                     f"{type(values[key]).__name__} {quoted(values[key])}")
        outputs = {"output": confined_output(out, row["output"], what=f"{where}: output")}
        for key in OUTPUT_FILE_OPTIONS:
            if values.get(key) not in (None, ""):
                outputs[key] = confined_output(out, str(values[key]), what=f"{where}: {key}")
        for key, target in outputs.items():
            _refuse_overlap(written, target, f"{where}: {key}")
            written[target] = f"take {i}" if key == "output" else f"take {i}'s {key}"
        fields = {k: outputs[k] if k in outputs else _typed(k, v, base, where)
                  for k, v in values.items() if k not in _REQUIRED}
        job = job_from_fields({**fields, "take": _resolve(base, row["take"]), "mesh": _resolve(base, row["mesh"]),
                               "map": _resolve(base, row["map"]), "output": outputs["output"]}, where=where)
        takes.append(BatchTake(i, job.inputs.take, job.inputs.mesh, job.inputs.map, outputs["output"],
                               tuple(sorted((k, str(v)) for k, v in fields.items())), job))
    return takes


def _refuse_overlap(written: dict, target: Path, what: str) -> None:
    """Refuse an output that is another's, or lies inside another's folder, or holds another inside it.

    A frame folder is replaced as a whole: a second output inside it would be lost in the swap.
    """
    for other, whose in written.items():
        if target == other:
            raise FaceDriveError(f"{what}: writes {target}, as {whose} does")
        if other in target.parents or target in other.parents:
            inner, outer = (target, other) if other in target.parents else (other, target)
            raise FaceDriveError(f"{what}: {target} and {whose} ({other}) overlap: {inner} lies inside the folder "
                                 f"{outer}, which is replaced as a whole; give them separate folders")


def scheduler_address(address) -> str:
    """Check a ``--scheduler`` address before any work: ``SCHEME://HOST:PORT`` (or ``HOST:PORT``, tcp).

    Parameters
    ----------
    address : str
        ``tcp``, ``tls``, ``ws``, ``wss`` or ``ucx`` with a host and a port from 1 to 65535,
        or ``inproc://...`` (a scheduler in this process).

    Returns
    -------
    str
        The address, with ``tcp://`` added when no scheme was given.

    Raises
    ------
    FaceDriveError
        Naming ``--scheduler`` and the address, and what is wrong with it.

    Examples
    --------
    >>> scheduler_address("10.0.0.5:8786")
    'tcp://10.0.0.5:8786'
    >>> scheduler_address("tcp://head:port")
    Traceback (most recent call last):
    ...
    facedrive.errors.FaceDriveError: --scheduler 'tcp://head:port': the port 'port' is not a number from 1 to 65535; ...
    """
    text = address if isinstance(address, str) else ""
    where = f"--scheduler {address!r}"
    usage = "give SCHEME://HOST:PORT, e.g. tcp://10.0.0.5:8786"
    if not text or text != text.strip() or any(c.isspace() or not c.isprintable() for c in text):
        raise FaceDriveError(f"{where}: not an address; {usage}")
    scheme, sep, rest = text.partition("://")
    if not sep:
        scheme, rest = "tcp", text
    if scheme not in _SCHEDULER_SCHEMES:
        raise FaceDriveError(f"{where}: unknown scheme {scheme!r}; use one of {', '.join(_SCHEDULER_SCHEMES)}")
    if scheme == "inproc":
        if not rest:
            raise FaceDriveError(f"{where}: no in-process address after inproc://")
        return f"{scheme}://{rest}"
    host, colon, port = rest.rpartition(":")
    if not colon:
        raise FaceDriveError(f"{where}: no port; {usage}")
    if not _HOST.fullmatch(host):
        raise FaceDriveError(f"{where}: {host!r} is not a host name or IP address; {usage}")
    if not (port.isascii() and port.isdigit() and 1 <= int(port) <= 65535):
        raise FaceDriveError(f"{where}: the port {port!r} is not a number from 1 to 65535; {usage}")
    return f"{scheme}://{host}:{int(port)}"


def _connect(scheduler: str, timeout: float):
    """A Client of the scheduler with at least one worker, within ``timeout`` seconds each, or a named error."""
    from distributed import Client

    where = f"--scheduler {scheduler}"
    try:
        client = Client(scheduler, timeout=timeout)
    except Exception as exc:  # noqa: BLE001 - dask raises OSError, TimeoutError, ValueError...: all mean "cannot"
        why = (str(exc).strip().splitlines() or [type(exc).__name__])[0]
        raise FaceDriveError(f"{where}: cannot connect within {timeout:g} s ({why}); is the scheduler running "
                             f"there (see --scheduler-timeout)?") from None
    try:
        client.wait_for_workers(1, timeout=timeout)
    except Exception:  # noqa: BLE001 - a timeout, or the scheduler gone meanwhile
        client.close()
        raise FaceDriveError(f"{where}: the scheduler has no worker after {timeout:g} s; start workers with "
                             f"'dask worker {scheduler}' (see --scheduler-timeout)") from None
    return client


def run_batch(takes, outdir, *, scheduler: str | None = None, workers: int = DEFAULT_WORKERS, processes: bool = True,
              progress=None, stats: dict | None = None,
              scheduler_timeout: float = DEFAULT_SCHEDULER_TIMEOUT) -> list[TakeOutcome]:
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
    scheduler_timeout : float
        Seconds to wait for ``scheduler`` to answer, then for its first worker.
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
    from distributed.client import FutureCancelledError

    workers = positive_int(workers, "workers")
    if scheduler is not None:
        scheduler = scheduler_address(scheduler)
        scheduler_timeout = positive_number(scheduler_timeout, "--scheduler-timeout")
    outdir = Path(outdir)
    outdir.mkdir(parents=True, exist_ok=True)
    # what a killed batch left (its workers' temporaries and locks), before a rerun skips finished takes
    for folder in sorted({outdir.resolve()} | {t.output.parent for t in takes if t.output.parent.is_dir()}):
        remove_leftovers(folder)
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
    client = Client(cluster) if cluster is not None else _connect(scheduler, scheduler_timeout)
    stats = {} if stats is None else stats
    stats["cluster_start_s"] = time.perf_counter() - t_start
    t_tasks = time.perf_counter()
    try:
        futures, shared_drivers = {}, {}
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
            # kept here: a worker that dies takes its scattered copy with it, and the takes waiting on it are
            # cancelled; the driver is then scattered again and those takes run again
            shared_drivers[key] = [driver, recipe, shared]
            for j, t in enumerate(members):
                future = client.submit(_drive_one, t, shared, key=f"take-{t.index}-{key[:8]}", pure=False)
                futures[future] = (t, seconds if j == 0 else 0.0, shipped if j == 0 else None, key, 0)
            del driver
        finished = as_completed(list(futures))
        for future in finished:
            t, setup, shipped, key, attempt = futures.pop(future)
            try:
                outcome = future.result()
            except FutureCancelledError as exc:  # the worker holding the shared driver (or running the take) died
                if attempt < LOST_WORKER_RETRIES:
                    entry = shared_drivers[key]
                    if entry[2].status != "finished":
                        entry[2] = client.scatter(_SharedDriver(entry[0], entry[1]), broadcast=True)
                    again = client.submit(_drive_one, t, entry[2], key=f"take-{t.index}-{key[:8]}-{attempt + 1}",
                                          pure=False)
                    futures[again] = (t, setup, shipped, key, attempt + 1)
                    finished.add(again)
                    continue
                outcome = TakeOutcome(t, error=f"the Dask worker driving it was lost {attempt + 1} times "
                                               f"({type(exc).__name__}: {exc})", bad_input=False)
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
    """One task: the take's job with the shared driver; errors are returned, not raised."""
    import contextlib
    import io

    from .pipeline import run_take

    t0 = time.perf_counter()
    try:
        _still_inside(take)
        with contextlib.redirect_stdout(io.StringIO()):  # the batch prints its own summary
            result = run_take(take.job, driver=driver.driver, quiet=True)
    except FaceDriveError as exc:
        return TakeOutcome(take, error=str(exc))
    except Exception as exc:  # noqa: BLE001 - isolate the take, report the cause
        return TakeOutcome(take, error=f"internal error: {type(exc).__name__}: {exc}", bad_input=False)
    return TakeOutcome(take, frames=int(result.timings["n_frames"]), seconds=time.perf_counter() - t0,
                       timings=dict(result.timings))


def _driver_groups(takes, outcomes, progress) -> dict[str, tuple[list[BatchTake], tuple]]:
    """Takes grouped by what their driver depends on, each group with (mesh, prepared take, driver config).

    A take that cannot be read fails here, alone.
    """
    import hashlib

    from .animate import prepare_take
    from .pipeline import check_job, job_driver_config, read_job_inputs

    groups: dict[str, tuple[list[BatchTake], tuple]] = {}
    meshes: dict[Path, object] = {}
    for t in takes:
        try:
            job = t.job
            t.output.parent.mkdir(parents=True, exist_ok=True)
            _still_inside(t)
            check_job(job)
            mesh = meshes.get(t.mesh.resolve())
            mesh, take, mapping = read_job_inputs(job, mesh=mesh)
            meshes[t.mesh.resolve()] = mesh
            # prepared exactly as the take's own run prepares it: binding (vertices or surface points), anchors
            prepared = prepare_take(mesh, take, mapping, job.preparation)
            config = job_driver_config(job, mesh)
        except (FaceDriveError, OSError) as exc:
            outcomes[t.index] = TakeOutcome(t, error=str(exc))
            if progress is not None:
                progress(outcomes[t.index])
            continue
        digest = hashlib.sha256()
        digest.update(str(t.mesh.resolve()).encode())
        markers = prepared.binding.markers
        if hasattr(markers, "faces"):  # surface points
            digest.update(markers.faces.tobytes())
            digest.update(markers.weights.tobytes())
        else:
            digest.update(np.asarray(markers).tobytes())
        digest.update(config.method.encode())
        digest.update(prepared.anchors.tobytes())
        params = config.driver_params()
        for key in sorted(params):  # arrays (a prior) by their bytes: repr truncates large ones
            value = params[key]
            digest.update(key.encode())
            digest.update(np.ascontiguousarray(value).tobytes() if isinstance(value, np.ndarray) else repr(value).encode())
        members, _ = groups.setdefault(digest.hexdigest(), ([], (mesh, prepared, config)))
        members.append(t)
    return groups


def _build_driver(mesh, prepared, config):
    """The driver the take's own run would build for this prepared take, and its set-up seconds."""
    from .animate import build_take_driver

    t0 = time.perf_counter()
    driver = build_take_driver(config, prepared)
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
        if getattr(self.driver, "has_operator", True):  # a baseline travels as itself
            return _SharedDriver, (self.driver, None)
        return _rebuild_driver, (self.recipe,)


def _rebuild_driver(recipe) -> _SharedDriver:
    return _SharedDriver(_build_driver(*recipe)[0], recipe)


def _typed(key: str, value, base: Path, where: str):
    """A manifest cell as its field wants it: true/false for a flag, a number for a number, paths resolved."""
    from .animate import DriverConfig, TakePreparation
    from .pipeline import OutputConfig, TakeInputs

    defaults = {f.name: f.default for part in (TakeInputs, OutputConfig, TakePreparation, DriverConfig)
                for f in dataclasses.fields(part)}
    if not isinstance(value, str):
        return value
    text = value.strip()
    if isinstance(defaults.get(key), bool):
        return _truthy(text, f"{where}: option '{key}'")
    if key in INPUT_FILE_OPTIONS and key != "regions" and text not in INPUT_FILE_OPTIONS[key]:
        return _resolve(base, text)
    if key == "regions" and text != "auto":
        from .pipeline import read_regions

        return read_regions(_resolve(base, text))
    if key == "neutral_frames":
        return text
    if key == "stable_markers" and text != "auto":
        return tuple(s.strip() for s in text.split(","))
    if key == "retarget" and text in ("off", "null"):
        return None
    for kind in (int, float):  # numbers stay numbers: the fields' own checks refuse 2.5 for an integer
        try:
            return kind(text)
        except ValueError:
            pass
    return text


def _still_inside(take: BatchTake) -> None:
    """Refuse a take whose output folder changed (a symlink planted) since the manifest was read."""
    written = [take.output] + [Path(p) for p in (take.job.output.preview,) if p is not None]
    for path in written:
        if path.parent.resolve() != path.parent or path.is_symlink():
            raise FaceDriveError(f"take {take.index} ({take.take}): {path} no longer lies where the manifest put it "
                                 f"(a symbolic link appeared on the way); refusing to write there")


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
