"""One take, from files to files: the job ``facedrive animate`` and ``facedrive batch`` both run.

A :class:`TakeJob` is the whole configuration of one take as small dataclasses, each field's
constraint declared next to its default:

``TakeInputs``
    The mesh, the motion file (and how to read it) and the marker map.
:class:`~facedrive.animate.TakePreparation`
    Units, stabilisation, neutral, retargeting, anchors, gaps.
:class:`~facedrive.animate.DriverConfig`
    The registry's driver name and its parameters.
``OutputConfig``
    The output (its writer from :mod:`facedrive.export.registry`), a preview, GLB and rig options.

:func:`run_take` reads, prepares (:func:`~facedrive.animate.prepare_take`), drives
(:func:`~facedrive.animate.drive_take`) and writes. The command line only maps its arguments
to a job; a batch manifest maps each row to one by the dataclasses' field names
(:func:`job_from_fields`).
"""

from __future__ import annotations

import dataclasses
import os
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .animate import UP_AXES, DriverConfig, TakePreparation, build_take_driver, drive_take, prepare_take
from .errors import FaceDriveError, boolean, check_fields, choice, constrained, integer, quoted_list
from .export.gltf import GLB_ENCODINGS, GLB_MAX_TARGETS
from .export.registry import CURVES_LAYOUTS, FOLDER, output_writer
from .motion.io import UNITS

__all__ = ["TakeInputs", "OutputConfig", "TakeJob", "run_take", "job_from_fields", "check_output", "read_regions"]


def _path(value, name):
    if value is None:
        return None
    if not isinstance(value, (str, os.PathLike)):
        raise FaceDriveError(f"{name} must be a path, got {value!r}")
    return Path(value)


def _required_path(value, name):
    if value is None:
        raise FaceDriveError(f"{name}: is required")
    return _path(value, name)


def _optional_positive(value, name):
    from .errors import positive_number

    return None if value is None else positive_number(value, name)


def _optional_int(minimum):
    check = integer(minimum)
    return lambda value, name: None if value is None else check(value, name)


@dataclass(frozen=True)
class TakeInputs:
    """Where a take comes from: mesh, motion file and marker map, and how to read the motion file.

    ``units``, ``up_axis`` and ``frame_rate`` apply only when the motion file does not say.
    """

    mesh: Path = constrained(None, check=_required_path, help="neutral mesh to animate")
    take: Path = constrained(None, check=_required_path, help="motion file: .c3d, .trc, .csv, .npy or .npz")
    map: Path = constrained(None, check=_required_path, help="marker name -> mesh vertex or surface point")
    units: str | None = constrained(None, check=choice(UNITS, allow_none=True), help="units of the motion file")
    up_axis: str | None = constrained(None, check=choice(UP_AXES, allow_none=True),
                                      help="up axis of the motion file")
    frame_rate: float | None = constrained(None, check=_optional_positive, help="frames per second of the file")
    clean: bool = constrained(False, check=boolean, help="clean the take first, as facedrive clean does")

    def __post_init__(self) -> None:
        check_fields(self)


@dataclass(frozen=True)
class OutputConfig:
    """What a take writes: the output (its kind from the writer registry) and the options of those kinds."""

    output: Path = constrained(None, check=_required_path, help="the output")
    frame_format: str | None = constrained(None, check=choice(("obj", "ply"), allow_none=True),
                                           help="per-frame files in a folder")
    preview: Path | None = constrained(None, check=_path, help="a preview: .mp4, .gif or .png")
    glb_targets: int | None = constrained(None, check=_optional_int(0), help="motion modes to keep")
    glb_max_targets: int = constrained(GLB_MAX_TARGETS, check=integer(1), help="most morph targets when they are chosen")
    glb_error_scale: float | None = constrained(None, check=_optional_positive, help="RMS error the modes reach")
    glb_max_error: float | None = constrained(None, check=_optional_positive,
                                              help="largest vertex error of the basis, in mesh units (default 1 mm)")
    glb_encoding: str | None = constrained(None, check=choice(GLB_ENCODINGS, allow_none=True),
                                           help="GLB vertex data")
    rig: Path | None = constrained(None, check=_path, help="a blendshape rig to fit")
    blender: Path | None = constrained(None, check=_path, help="the Blender that writes OUT.fbx")
    curves: str = constrained(CURVES_LAYOUTS[0], check=choice(CURVES_LAYOUTS), help="layout of a rig's weights CSV")
    curves_map: Path | None = constrained(None, check=_path, help="rig shape -> ARKit name, for livelink curves")

    def __post_init__(self) -> None:
        check_fields(self)
        kind = output_writer(self.output).key
        # the morph basis options apply to the GLB and to the FBX, which shares its basis
        basis_only = {"glb_targets": self.glb_targets, "glb_error_scale": self.glb_error_scale,
                      "glb_max_error": self.glb_max_error}
        if kind not in (".glb", ".fbx"):
            given = [f"--{k.replace('_', '-')}" for k, value in basis_only.items() if value is not None]
            if given:
                raise FaceDriveError(f"{given[0]}: applies to GLB and FBX output only, not -o {self.output}")
        if kind != ".glb" and self.glb_encoding is not None:
            raise FaceDriveError(f"--glb-encoding: applies to GLB output only, not -o {self.output}")
        if self.blender is not None and kind != ".fbx":
            raise FaceDriveError(f"--blender: applies to FBX output only, not -o {self.output}")
        if self.curves != CURVES_LAYOUTS[0] and kind != ".csv":
            raise FaceDriveError(f"--curves: applies to a rig's weights CSV (-o OUT.csv --rig RIG), not -o "
                                 f"{self.output}")
        if self.curves_map is not None and self.curves != "livelink":
            raise FaceDriveError("--curves-map: maps rig shapes to ARKit curves for --curves livelink only")
        if self.glb_targets is not None:
            if self.glb_targets + 1 > self.glb_max_targets:
                raise FaceDriveError(f"--glb-targets: {self.glb_targets} motion targets plus the offset exceed "
                                     f"--glb-max-targets {self.glb_max_targets}")
            if self.rig:
                raise FaceDriveError("--glb-targets: a rig fit writes the rig's own targets; leave one of them out")
        if kind == ".csv" and not self.rig:
            raise FaceDriveError(f"-o {self.output}: a weights table needs --rig RIG.npz")
        if self.rig and not output_writer(self.output).rig:
            raise FaceDriveError(f"--rig: writes GLB morph targets, FBX blend shapes or a weights CSV, not -o "
                                 f"{self.output}")
        if self.frame_format and kind != FOLDER:
            raise FaceDriveError(f"--frame-format: applies to a folder of frames only, not -o {self.output}")


@dataclass(frozen=True)
class TakeJob:
    """The whole configuration of one take."""

    inputs: TakeInputs
    output: OutputConfig
    preparation: TakePreparation = field(default_factory=TakePreparation)
    driver: DriverConfig = field(default_factory=DriverConfig)
    #: A prior's file (SSLPA), loaded against the mesh when the driver is built.
    prior: Path | None = None


#: Field name -> the dataclass of a TakeJob holding it (a manifest column is one of these).
JOB_FIELDS = {f.name: part for part in (TakeInputs, OutputConfig, TakePreparation, DriverConfig)
              for f in dataclasses.fields(part) if f.name != "params"}


def job_from_fields(values: dict, *, where: str = "job") -> TakeJob:
    """A TakeJob from flat field names (a manifest row): every key a field of one of the job's dataclasses,
    a driver parameter of the registry (``beta``, ``dim``, ...) or ``prior``.

    Dashes are read as underscores. Paths are taken as given.

    Examples
    --------
    >>> job = job_from_fields({"mesh": "head.obj", "take": "t.c3d", "map": "map.json", "output": "t.npz",
    ...                        "neutral_frames": "0:10", "beta": 5.0})
    >>> job.preparation.neutral_frames, job.driver.params
    ('0:10', {'beta': 5.0})
    """
    from .drivers import driver_spec

    parts: dict[type, dict] = {TakeInputs: {}, OutputConfig: {}, TakePreparation: {}, DriverConfig: {}}
    params, prior = {}, None
    method = values.get("method", DriverConfig.method)
    known_params = {p.name: p for p in driver_spec(method, what=f"{where}: method").parameters}
    for key, value in values.items():
        name = key.replace("-", "_")
        if name in JOB_FIELDS:
            parts[JOB_FIELDS[name]][name] = value
        elif name in known_params:
            params[name] = value
        elif name == "prior" and known_params:
            prior = value
        else:
            options = sorted([*JOB_FIELDS, *known_params, *(["prior"] if known_params else [])])
            raise FaceDriveError(f"{where}: unknown option '{key}'; use one of {', '.join(options)}")
    try:
        return TakeJob(TakeInputs(**parts[TakeInputs]), OutputConfig(**parts[OutputConfig]),
                       TakePreparation(**parts[TakePreparation]),
                       DriverConfig(**parts[DriverConfig], params=params), _path(prior, "prior"))
    except FaceDriveError as exc:
        raise FaceDriveError(f"{where}: {exc}") from None


# ----------------------------------------------------------------------------- checks before any work


def check_output(out: Path, inputs: list, suffixes: tuple[str, ...] | None = None, *, option: str = "-o",
                 folder: bool = False) -> None:
    """Refuse an output that would overwrite an input, is of the wrong kind, has a wrong suffix or no writable folder.

    ``folder`` says whether ``out`` is meant to be a folder (of frame files) or a file.

    Examples
    --------
    >>> from pathlib import Path
    >>> check_output(Path("out.obj"), [Path("in.obj")], (".obj",))
    """
    out = Path(out)
    for p in inputs:
        if p is None:
            continue
        p = Path(p)
        # samefile also catches a hard link or a second path to the same file
        if out.resolve() == p.resolve() or (out.exists() and p.exists() and os.path.samefile(out, p)):
            raise FaceDriveError(
                f"{option} {out}: the output path is the same file as the input {p}; refusing to overwrite it"
            )
    if folder and out.exists() and not out.is_dir():
        raise FaceDriveError(f"{option} {out}: is an existing file, not a folder; give a folder for the frame files")
    if not folder and out.is_dir():
        raise FaceDriveError(f"{option} {out}: is a folder; give a file name")
    if suffixes is not None and out.suffix.lower() not in suffixes:
        raise FaceDriveError(
            f"{option} {out}: unknown output format '{out.suffix or '(none)'}'; use one of {', '.join(suffixes)}"
        )
    parent = out.parent if str(out.parent) else Path(".")
    if not parent.is_dir():
        raise FaceDriveError(f"{option} {out}: the folder {parent} does not exist")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise FaceDriveError(f"{option} {out}: the folder {parent} is not writable")


def read_regions(path) -> dict:
    """A regions file: a JSON object region name -> list of marker names."""
    from .limits import load_json

    path = Path(path)
    if not path.is_file():
        raise FaceDriveError(f"--regions {path}: no such file")
    data = load_json(path, f"--regions {path}")
    if not isinstance(data, dict) or not all(isinstance(v, list) and all(isinstance(n, str) for n in v)
                                            for v in data.values()):
        raise FaceDriveError(f"--regions {path}: expected a JSON object region name -> list of marker names")
    return data


def _info(msg: str) -> None:
    print(msg, file=sys.stderr)


def _frame_list(frames, limit: int = 10) -> str:
    shown = ", ".join(str(int(f)) for f in frames[:limit])
    return shown + (f" and {len(frames) - limit} more" if len(frames) > limit else "")


def check_markers_seen(take, mapping: dict, preparation: TakePreparation) -> None:
    """Name the markers missing in every frame: refuse if stabilisation needs them, else warn."""
    from .animate import STABLE_AUTO
    from .motion.stabilise import DEFAULT_STABLE_MARKERS

    never = [take.marker_names[j] for j in np.flatnonzero(take.present_counts() == 0)]
    if not never:
        return
    stable = preparation.stable_markers
    stable = None if isinstance(stable, str) and stable == STABLE_AUTO else stable
    rigid = stable if stable is not None else [m for m in DEFAULT_STABLE_MARKERS if m in take.marker_names]
    lost = [m for m in never if m in rigid] if preparation.stabilise else []
    if lost:
        raise FaceDriveError(
            f"{take.source}: stable marker {quoted_list(lost)} is missing in every frame; choose others with "
            "--stable-markers or pass --no-stabilise"
        )
    unused = [m for m in never if m in mapping]
    if unused:
        _info(f"warning: {take.source}: marker {quoted_list(unused)} is missing in every frame; "
              f"its vertex is not driven")


def check_job(job: TakeJob) -> None:
    """Every output and input check of a job, before any file is read."""
    from .export.preview import PREVIEW_SUFFIXES

    inputs, out = job.inputs, job.output.output
    anchors = job.preparation.anchors
    kind = output_writer(out).key
    paths = [inputs.mesh, inputs.take, inputs.map, job.output.rig, job.prior,
             *([anchors] if isinstance(anchors, Path) else [])]
    check_output(out, paths, folder=kind == FOLDER)
    if kind == FOLDER and out.is_dir() and not all(p.name.startswith("frame_") for p in out.iterdir()):
        raise FaceDriveError(f"-o {out}: the folder holds files other than frames; refusing to replace it")
    if job.output.preview:
        check_output(job.output.preview, paths + [out], PREVIEW_SUFFIXES + (".png",), option="--preview")
    if kind == ".fbx":  # Blender (and its numpy) found before any work, not after the whole take
        from .export.fbx import find_blender

        find_blender(job.output.blender, check_numpy=True)


def check_curves(job: TakeJob, rig) -> None:
    """A rig whose shape names map to no ARKit curve is refused by name before the take is driven (livelink)."""
    if job.output.curves != "livelink" or rig is None:
        return
    from .export.livelink import arkit_mapping, read_curves_map

    overrides = read_curves_map(job.output.curves_map) if job.output.curves_map else None
    mapping = arkit_mapping(rig.names, overrides, source=f"--rig {job.output.rig}")
    if mapping.unmapped:
        _info(f"warning: --rig {job.output.rig}: shape {quoted_list(mapping.unmapped)} maps to no ARKit curve and is "
              f"left out (map it with --curves-map)")
    if mapping.undriven:
        _info(f"Live Link curves no rig shape drives (written as 0): {quoted_list(mapping.undriven)}")


# ----------------------------------------------------------------------------- the run


def read_job_inputs(job: TakeJob, mesh=None):
    """The job's mesh (unless given), take and marker map, read and checked."""
    from .mesh import load_mesh
    from .motion import read_marker_map, read_take

    inputs = job.inputs
    if inputs.take.suffix.lower() == ".c3d":
        from .motion._c3d_sandbox import prestart

        prestart()  # the C3D parser's process starts while the mesh loads
    mesh = load_mesh(inputs.mesh) if mesh is None else mesh
    take = read_take(inputs.take, units=inputs.units, up_axis=inputs.up_axis, frame_rate=inputs.frame_rate)
    mapping = read_marker_map(inputs.map)
    check_markers_seen(take, mapping, job.preparation)
    return mesh, take, mapping


def job_driver_config(job: TakeJob, mesh) -> DriverConfig:
    """The job's driver configuration with its prior (a file) loaded against ``mesh``."""
    if job.prior is None:
        return job.driver
    from .prior import load_training

    return dataclasses.replace(job.driver, params={**job.driver.params, "prior": load_training(job.prior, mesh)})


def run_take(job: TakeJob, *, driver=None, quiet: bool = False, tune: bool = False):
    """Read, prepare, drive and write one take; returns the AnimationResult.

    Diagnostics go to stderr (unless ``quiet``), "wrote" lines to stdout in the order the
    files are written. ``driver`` is one already built for this mesh, map and options
    (``facedrive batch`` shares one among takes). ``tune``: choose the SSLPA driver's
    settings (and the automatic anchors' radius) by leave-one-out on the take first
    (:func:`facedrive.tune.tune_prepared`), the gain over the given settings said on stderr.
    """
    from .export.registry import open_frame_writer, write_animation
    from .export.rig import load_rig
    from .progress import stderr_progress

    check_job(job)
    if tune and (driver is not None or not job.driver.method.startswith("sslpa-")):
        raise FaceDriveError(f"--tune: chooses an SSLPA driver's settings by leave-one-out; not for "
                             f"{'a prebuilt driver' if driver is not None else '--method ' + job.driver.method}")
    out, options = job.output.output, job.output
    mesh, take, mapping = read_job_inputs(job, mesh=driver.mesh if driver is not None else None)
    rig = load_rig(options.rig, mesh.n_vertices) if options.rig else None
    check_curves(job, rig)
    units, up_axis = job.preparation.mesh_units, job.preparation.mesh_up_axis
    say = (lambda msg: None) if quiet else _info
    config = job_driver_config(job, mesh) if driver is None else None  # a bad prior file refused before any work
    if job.inputs.clean:
        take = clean_job_take(job, mesh, take, mapping, say)
    # the take read here is given up to the preparation (prepared in place: no second copy of a long take)
    prepared = prepare_take(mesh, take, mapping, job.preparation, report=say, consume=True,
                            head_poses=job.output.curves == "livelink")
    if tune:
        from .tune import tune_prepared

        with stderr_progress(disable=quiet) as bar:
            task = bar.add_task("tuning the driver by leave-one-out", total=None)
            tuned = tune_prepared(prepared, config,
                                  progress=lambda done, total: bar.update(task, completed=done, total=total))
        _info(tuned.summary())  # the gain is the point of --tune: said even when quiet
        config = dataclasses.replace(config, params=tuned.params)
        prepared = dataclasses.replace(prepared, anchors=tuned.anchors)
    t0 = time.perf_counter()
    if driver is None:
        with stderr_progress("{task.description}", disable=quiet) as bar:
            bar.add_task(f"setting up {job.driver.method} ({mesh.n_vertices} vertices)", total=None)
            driver = build_take_driver(config, prepared)
    setup = time.perf_counter() - t0
    # NPZ, raw and USD caches and frame folders are written as the frames come; a GLB (morph basis), a rig fit or a
    # preview needs them all
    writer = None
    if output_writer(out).streams and not options.preview and rig is None:
        writer = open_frame_writer(out, mesh, take.n_frames, take.frame_rate, frame_format=options.frame_format or "obj",
                                   units=units, up_axis=up_axis)
    try:
        with stderr_progress(disable=quiet) as bar:
            task = bar.add_task(f"driving {take.n_frames} frames", total=take.n_frames)
            result = drive_take(driver, prepared, writer, batch_size=job.driver.batch_size,
                                progress=lambda done, total: bar.update(task, completed=done, total=total))
        if writer is not None:
            writer.close()
    except BaseException:
        if writer is not None:
            writer.abort()
        raise
    t = result.timings
    t["setup"] = setup
    t["n_frames"] = take.n_frames
    if not result.gaps.ok:
        _info(f"gaps in {job.inputs.take}: {result.gaps}")
    if len(result.held_frames):
        _info(f"{len(result.held_frames)} frames could not be solved and hold the nearest solved frame: "
              f"{_frame_list(result.held_frames)}")
    say(f"set-up {t['setup']:.2f} s ({getattr(result.driver, 'solver', 'no factorisation')}), driving "
        f"{t['drive']:.2f} s: {t['frames_per_second']:.0f} frames/s")
    if getattr(result.driver, "backend_note", ""):
        say(result.driver.backend_note)
    if writer is None:
        with stderr_progress(disable=quiet) as bar:
            task = bar.add_task("writing", total=1)
            lines = write_animation(out, mesh, result.frames, result.frame_rate, units=units, up_axis=up_axis,
                                    frame_format=options.frame_format, rig=rig, glb_targets=options.glb_targets,
                                    glb_max_targets=options.glb_max_targets, glb_error_scale=options.glb_error_scale,
                                    glb_max_error=options.glb_max_error,
                                    glb_encoding=options.glb_encoding, blender=options.blender,
                                    curves=options.curves, curves_map=options.curves_map,
                                    rig_source=f"--rig {options.rig}", head_rotations=_head_rotations(result, options),
                                    progress=lambda label, done, total: bar.update(task, description=label,
                                                                                   completed=done, total=total))
        for line in lines:
            say(line)
    print(f"wrote {out} ({take.n_frames} frames at {result.frame_rate:g} fps, {len(result.markers)} markers)")
    if options.preview:
        with stderr_progress(disable=quiet) as bar:
            task = bar.add_task("preview", total=take.n_frames)
            started = time.perf_counter()
            _write_preview(options.preview, mesh, result,
                           lambda label, done, total: bar.update(task, description=label, completed=done, total=total))
        say(f"preview {time.perf_counter() - started:.1f} s")
        print(f"wrote {options.preview}")
    return result


def _head_rotations(result, options: OutputConfig):
    """The head motion the take's stabilisation removed, in the mesh's axes, for Live Link curves; else None."""
    if options.curves != "livelink":
        return None
    from .export.livelink import head_rotations

    return head_rotations(result)


def _write_preview(path: Path, mesh, result, progress) -> None:
    from .export import contact_sheet, preview_gif, preview_mp4

    suffix = Path(path).suffix.lower()
    if suffix == ".gif":
        preview_gif(path, result.frames, mesh.faces, result.frame_rate, progress=progress)
    elif suffix == ".mp4":
        preview_mp4(path, result.frames, mesh.faces, result.frame_rate, progress=progress)
    else:
        contact_sheet(path, result.frames, mesh.faces, frame_rate=result.frame_rate)


def clean_job_take(job: TakeJob, mesh, take, mapping, say):
    """The take cleaned as ``facedrive clean`` cleans it, with the job's own preparation; one summary line.

    The cleaning's model is SSLPA whatever drives the face: the job's SSLPA parameters when it
    drives with SSLPA, the defaults otherwise.
    """
    from .clean import clean_take, cleaning_preparation

    started = time.perf_counter()
    method = job.driver.method if job.driver.method.startswith("sslpa-") else "sslpa-ltsa"
    params = job.driver.params if method == job.driver.method else {}
    params = {k: v for k, v in params.items() if k not in ("operator", "memory_budget", "dtype")}
    result = clean_take(mesh, take, mapping, report=say, method=method, **cleaning_preparation(job.preparation),
                        **params)
    counts = ", ".join(f"{n} {kind}" for kind, n in result.report()["counts"].items() if n) or "nothing to repair"
    say(f"cleaned {take.source}: {counts}; {int(result.changed.sum())} samples changed "
        f"({time.perf_counter() - started:.1f} s)")
    return result.take
