"""The ``facedrive`` command line: a thin layer over the library.

Results go to stdout, diagnostics to stderr. Exit codes: 0 success, 1 internal error,
2 bad input (a one-line message naming the file or argument, no traceback, and no output
file created or half-written).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

from .cli_options import anchors_argument as _anchors_argument, driver_options as _driver_options
from .cli_options import driver_params as _driver_params, method_option as _method_option
from .cli_options import methods_option as _methods_option
from .errors import FaceDriveError, real_array
from .limits import load_npy

EXIT_OK, EXIT_INTERNAL, EXIT_BAD_INPUT = 0, 1, 2


def _err(msg: str) -> None:
    print(f"facedrive: error: {msg}", file=sys.stderr)


def _info(msg: str) -> None:
    print(msg, file=sys.stderr)


# ----------------------------------------------------------------------------- shared checks


def _check_output(out: Path, inputs: list, suffixes: tuple[str, ...] | None = None, *, option: str = "-o",
                  folder: bool = False) -> None:
    from .pipeline import check_output

    check_output(out, inputs, suffixes, option=option, folder=folder)


def load_positions(path: Path, n_markers: int) -> np.ndarray:
    """Read a positions file: CSV (m rows ``x,y,z``, an optional header) or NPY of shape (m, 3).

    Raises
    ------
    FaceDriveError
        On a missing or unreadable file, a wrong row count or non-finite values.
    """
    path = Path(path)
    if path.is_dir():
        raise FaceDriveError(f"--positions {path}: is a directory, not a positions file")
    if not path.is_file():
        raise FaceDriveError(f"--positions {path}: no such file")
    suffix = path.suffix.lower()
    try:
        if suffix == ".npy":
            arr = load_npy(path, f"--positions {path}")
        elif suffix in (".csv", ".txt"):
            text = path.read_text()
            lines = [ln for ln in text.splitlines() if ln.strip() and not ln.lstrip().startswith("#")]
            if lines and not _is_number(lines[0].replace(",", " ").split()[0]):
                lines = lines[1:]  # header row
            rows = [ln.replace(",", " ").split() for ln in lines]
            arr = np.array(rows, dtype=np.float64) if rows else np.zeros((0, 3))
        else:
            raise FaceDriveError(f"--positions {path}: unknown format '{suffix}'; use .csv or .npy")
    except FaceDriveError:
        raise
    except (ValueError, OSError) as exc:
        raise FaceDriveError(f"--positions {path}: cannot read ({exc})") from None
    arr = real_array(arr, f"--positions {path}")  # complex or string arrays are refused, not cast
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise FaceDriveError(f"--positions {path}: expected rows of x y z, got shape {arr.shape}")
    if arr.shape[0] != n_markers:
        raise FaceDriveError(
            f"--positions {path}: holds {arr.shape[0]} positions but the markers file lists {n_markers} vertices"
        )
    if not np.isfinite(arr).all():
        row = int(np.flatnonzero(~np.isfinite(arr).all(axis=1))[0])
        raise FaceDriveError(f"--positions {path}: row {row} holds a NaN or infinite value")
    return arr


def _is_number(tok: str) -> bool:
    try:
        float(tok)
        return True
    except ValueError:
        return False


def _preparation_options(p: argparse.ArgumentParser) -> None:
    """The take-preparation options that evaluate, clean and view take as animate does (its defaults)."""
    from .animate import TakePreparation
    from .motion import SCALINGS

    p.add_argument("--neutral-frames", default=TakePreparation.neutral_frames, metavar="auto|POLICY|A:B",
                   help=f"the actor's neutral frames, as for animate (default {TakePreparation.neutral_frames})")
    p.add_argument("--stable-markers", metavar="auto|A,B,C", help="as for animate")
    p.add_argument("--no-stabilise", action="store_true", help="as for animate")
    p.add_argument("--scaling", choices=[*SCALINGS, SCALING_OFF], default=TakePreparation.retarget,
                   help=f"as for animate (default {TakePreparation.retarget})")


def _motion_file_options(p: argparse.ArgumentParser):
    """The "motion file" option group that animate, register and evaluate share; returns the group."""
    from .motion.io import UNITS

    g = p.add_argument_group("motion file")
    g.add_argument("--units", choices=list(UNITS), help="units of the motion file (when it does not say)")
    g.add_argument("--up-axis", choices=["y", "z"], help="up axis of the motion file (when it does not say)")
    g.add_argument("--frame-rate", type=float, help="frames per second (when the file does not say)")
    g.add_argument("--mesh-units", choices=list(UNITS), default="cm", help="units of MESH (default cm)")
    g.add_argument("--mesh-up-axis", choices=["y", "z"], default="y", help="up axis of MESH (default y)")
    return g


# ----------------------------------------------------------------------------- commands


def cmd_drive(args) -> int:
    from .anchors import resolve_anchors
    from .datasets.features import load_feature_file
    from .drivers import make_driver
    from .mesh import MESH_SUFFIXES, load_mesh, save_mesh
    from .progress import stderr_progress
    from .solve import rms

    source_path = Path(args.source)
    out = Path(args.output)
    anchors_file = _anchors_file(args)
    inputs = [source_path, Path(args.markers), Path(args.positions) if args.positions else None,
              Path(args.target) if args.target else None, anchors_file, Path(args.prior) if args.prior else None]
    _check_output(out, inputs, MESH_SUFFIXES)
    source = load_mesh(source_path)
    markers, _names = load_feature_file(args.markers, source.n_vertices)
    truth = None
    if args.target:
        target = load_mesh(args.target)
        if target.n_vertices != source.n_vertices:
            raise FaceDriveError(
                f"--target {args.target}: has {target.n_vertices} vertices, the source has {source.n_vertices}"
            )
        truth = target.vertices
        positions = truth[markers]
    else:
        positions = load_positions(Path(args.positions), len(markers))
    t0 = time.perf_counter()
    with stderr_progress("{task.description}") as bar:  # the set-up of a large head takes seconds
        bar.add_task(f"setting up {args.method} ({source.n_vertices} vertices)", total=None)
        chosen: list[str] = []  # said once the mesh is written: a failing command prints only its error
        anchors = resolve_anchors(source, anchors_file or args.anchors, markers, chosen.append)
        driver = make_driver(args.method, source, markers, anchors=anchors, **_driver_params(args, source))
    t1 = time.perf_counter()
    result = driver.drive(positions)
    t2 = time.perf_counter()
    save_mesh(out, source, result)
    for line in chosen:
        _info(line)
    _info(f"set-up {t1 - t0:.3f} s, drive {1e3 * (t2 - t1):.1f} ms ({driver!r})")
    if driver.backend_note:
        _info(driver.backend_note)
    print(f"wrote {out}")
    if truth is not None:
        err = np.linalg.norm(result - truth, axis=1)
        units = args.mesh_units
        print(f"rms {rms(result, truth):.4g} {units}  max {err.max():.4g} {units}  (vertex {int(err.argmax())})")
    return EXIT_OK


def _anchors_file(args) -> Path | None:
    from .anchors import ANCHORS_AUTO, ANCHORS_NONE

    anchors = getattr(args, "anchors", None)
    return None if anchors in (None, ANCHORS_AUTO, ANCHORS_NONE) else Path(anchors)


#: ``--scaling`` value that feeds the marker positions to the driver as they are (no retargeting).
SCALING_OFF = "off"


def _preparation(args):
    """The TakePreparation of parsed ``animate`` / ``evaluate`` / ``view`` options (each command has a subset)."""
    from .animate import REGIONS_AUTO, STABLE_AUTO, TakePreparation

    stable = getattr(args, "stable_markers", None)
    if stable and stable != STABLE_AUTO:
        stable = tuple(s.strip() for s in stable.split(","))
    regions = getattr(args, "regions", None)
    scaling = getattr(args, "scaling", TakePreparation.retarget)
    if regions is not None and scaling != "region":
        raise FaceDriveError(f"--regions: only used with --scaling region, not {scaling}")
    if regions not in (None, REGIONS_AUTO):
        from .pipeline import read_regions

        regions = read_regions(regions)
    values = dict(mesh_units=getattr(args, "mesh_units", TakePreparation.mesh_units),
                  mesh_up_axis=getattr(args, "mesh_up_axis", TakePreparation.mesh_up_axis),
                  stabilise=not getattr(args, "no_stabilise", False), stable_markers=stable or None,
                  neutral_frames=args.neutral_frames, retarget=None if scaling == SCALING_OFF else scaling,
                  regions=regions, anchors=_anchors_file(args) or getattr(args, "anchors", TakePreparation.anchors))
    for flag, name, negate in (("no_align", "align", True), ("repose", "repose_head", False),
                               ("max_gap", "max_gap_frames", False), ("empty_frames", "empty_frames", False)):
        if hasattr(args, flag):
            values[name] = (not getattr(args, flag)) if negate else getattr(args, flag)
    return TakePreparation(**values)


#: Job fields whose command-line option is not ``--field-name``.
_FIELD_FLAGS = {"max_gap_frames": "--max-gap", "retarget": "--scaling", "repose_head": "--repose",
                "stabilise": "--no-stabilise", "align": "--no-align", "take": "MOTION", "mesh": "MESH", "map": "--map",
                "output": "-o"}


def _named_as_flags(exc: FaceDriveError) -> FaceDriveError:
    """A job field's error, with the field called by its command-line option."""
    text = str(exc)
    head, _, rest = text.partition(" ")
    name = head.rstrip(":")
    if name.isidentifier() and name == name.lower():
        flag = _FIELD_FLAGS.get(name, "--" + name.replace("_", "-"))
        return FaceDriveError(flag + head[len(name):] + " " + rest)
    return exc


def animate_job(args):
    """The TakeJob of parsed ``facedrive animate`` arguments: the CLI maps, the pipeline runs."""
    try:
        return _animate_job(args)
    except FaceDriveError as exc:
        raise _named_as_flags(exc) from None


def _animate_job(args):
    from .animate import DriverConfig
    from .cli_options import driver_param_values
    from .pipeline import OutputConfig, TakeInputs, TakeJob

    output = OutputConfig(Path(args.output), frame_format=args.frame_format,
                          preview=Path(args.preview) if args.preview else None, glb_targets=args.glb_targets,
                          glb_max_targets=args.glb_max_targets, glb_error_scale=args.glb_error_scale,
                          glb_max_error=args.glb_max_error,
                          glb_encoding=args.glb_encoding, rig=Path(args.rig) if args.rig else None,
                          blender=Path(args.blender) if args.blender else None, curves=args.curves,
                          curves_map=Path(args.curves_map) if args.curves_map else None)
    params = driver_param_values(args)
    return TakeJob(TakeInputs(Path(args.mesh), Path(args.motion), Path(args.map), units=args.units,
                              up_axis=args.up_axis, frame_rate=args.frame_rate, clean=args.clean),
                   output, _preparation(args), DriverConfig(args.method, params),
                   prior=Path(args.prior) if args.prior and params else None)


def cmd_animate(args) -> int:
    from .pipeline import run_take

    run_take(animate_job(args), quiet=args.quiet, tune=args.tune)
    return EXIT_OK


def cmd_view(args) -> int:
    from .export.review import write_review_page
    from .progress import stderr_progress

    glb = Path(args.glb)
    out = Path(args.output) if args.output else glb.with_suffix(".html")
    inputs = [glb, Path(args.take) if args.take else None, Path(args.map) if args.map else None,
              Path(args.mesh) if args.mesh else None, Path(args.cleaning) if args.cleaning else None]
    _check_output(out, inputs, (".html",))
    if (args.take is None) != (args.map is None):
        raise FaceDriveError("--take and --map: give both (the markers need the take and its map) or neither")
    if args.mesh and args.map is None:
        raise FaceDriveError("--mesh: places the markers of --take and --map; give those too")
    shown_cleaning = "--clean" if args.clean else "--cleaning" if args.cleaning else None
    if shown_cleaning and args.take is None:
        raise FaceDriveError(f"{shown_cleaning}: shows the cleaning of a take; give --take and --map")
    report = None
    if args.cleaning:
        from .limits import load_json

        report = load_json(args.cleaning, f"--cleaning {args.cleaning}")
    mesh = None
    if args.mesh:
        from .mesh import load_mesh

        mesh = load_mesh(args.mesh)
    with stderr_progress(disable=args.quiet) as bar:
        task = bar.add_task("review page", total=2)
        preparation = _preparation(args)
        cleaned = {}

        def prepare(mesh, take, mapping, units):  # as the take was animated, in the GLB's units
            from dataclasses import replace

            from .animate import prepare_take

            # the leave-one-out predictions of a cleaning are the cleaning's own: with the take's anchors
            options = replace(preparation, mesh_units=units, anchors=preparation.anchors if shown_cleaning else "none")
            if args.clean:  # as animate --clean cleans it, in the GLB's units
                from .clean import clean_take, cleaning_preparation

                result = clean_take(mesh, take, mapping, report=None if args.quiet else _info,
                                    **cleaning_preparation(options))
                cleaned["report"], take = result.report(), result.take
            return prepare_take(mesh, take, mapping, options)

        def predict(prepared):  # each marker from the others: the cleaning's model, SSLPA's defaults in float64
            from .animate import DriverConfig, build_take_driver
            from .drivers import DEFAULT_DRIVER
            from .loo import LeaveOneOut

            driver = build_take_driver(DriverConfig(DEFAULT_DRIVER, {"dtype": "float64"}), prepared)
            return LeaveOneOut(driver).predict(prepared.positions)

        cleaning = (lambda: cleaned["report"]) if args.clean else report
        page = write_review_page(out, glb, take=args.take, marker_map=args.map, mesh=mesh, prepare=prepare,
                                 cleaning=cleaning, predict=predict if shown_cleaning else None,
                                 cleaning_name=f"--cleaning {args.cleaning}" if args.cleaning else "--clean",
                                 progress=lambda label, done, total: bar.update(task, description=label,
                                                                               completed=done, total=total))
    if page.residual_rms is not None and not args.quiet:
        _info(f"residual, markers to driven surface points: mean RMS {np.nanmean(page.residual_rms):.4g} "
              f"mesh units, largest {np.nanmax(page.residual_rms):.4g} mesh units")
    if page.loo_residual_mm is not None and not args.quiet:
        _info(f"cleaning: {page.n_events} events, {int(page.repaired.sum())} repaired samples; leave-one-out "
              f"residual median {np.nanmedian(page.loo_residual_mm):.3g} mm, largest "
              f"{np.nanmax(page.loo_residual_mm):.3g} mm")
    print(f"wrote {out} ({page.n_frames} frames, {page.n_markers} markers, {page.file_bytes / 1e6:.1f} MB)")
    return EXIT_OK


def cmd_sample_data(args) -> int:
    from .sampledata import write_sample_data

    for path in write_sample_data(Path(args.output)).values():
        print(f"wrote {path}")
    return EXIT_OK


def cmd_blender_import_script(args) -> int:
    from importlib import resources

    text = (resources.files("facedrive") / "export" / "blender_import.py.txt").read_text(encoding="utf-8")
    if args.output:
        from .files import atomic_write

        out = Path(args.output)
        _check_output(out, [], (".py",))
        atomic_write(out, lambda tmp: tmp.write_text(text, encoding="utf-8"))
        print(f"wrote {out}")
    else:
        sys.stdout.write(text)
    return EXIT_OK


def cmd_batch(args) -> int:
    from .batch import read_manifest, run_batch, scheduler_address
    from .errors import positive_number
    from .progress import stderr_progress

    if args.scheduler is not None:  # before any work
        scheduler_address(args.scheduler)
        positive_number(args.scheduler_timeout, "--scheduler-timeout")
    takes = read_manifest(args.manifest, args.output)
    with stderr_progress("{task.description}") as bar:
        task = bar.add_task(f"{len(takes)} takes", total=len(takes))

        def done(outcome) -> None:
            state = "skipped (output exists)" if outcome.skipped else "ok" if outcome.ok else "FAILED"
            bar.console.print(f"take {outcome.take.index} {outcome.take.name}: {state}", style=None, highlight=False)
            bar.advance(task)

        outcomes = run_batch(takes, args.output, scheduler=args.scheduler, workers=args.workers, progress=done,
                             scheduler_timeout=args.scheduler_timeout)
    rows = [("take", "frames", "frames/s", "output", "error")]
    for o in outcomes:
        done = o.ok and not o.skipped
        rows.append((str(o.take.take), str(o.frames) if done else "", f"{o.frames_per_second:.0f}" if done else "",
                     str(o.take.output) + (" (exists, skipped)" if o.skipped else ""), o.error or ""))
    widths = [max(len(r[i]) for r in rows) for i in range(4)]
    for take, frames, rate, output, error in rows:  # a plain table on stdout: one line a take, easy to grep
        line = f"{take:<{widths[0]}}  {frames:>{widths[1]}}  {rate:>{widths[2]}}  {output:<{widths[3]}}  {error}"
        print(line.rstrip())
    failed = [o for o in outcomes if not o.ok]
    for o in failed:
        _err(f"take {o.take.index} ({o.take.take}) failed: {o.error}")
    if failed:
        _err(f"{len(failed)} of {len(outcomes)} takes failed: {', '.join(str(o.take.take) for o in failed)}")
        return EXIT_BAD_INPUT if all(o.bad_input for o in failed) else EXIT_INTERNAL
    return EXIT_OK


def _landmark_markers(text: str) -> dict:
    """``nose_tip=NoseHead,chin=Chin`` -> dict, with the landmark names checked."""
    from .landmarks import LANDMARK_NAMES

    named = {}
    for item in text.split(","):
        name, sep, marker = item.partition("=")
        name, marker = name.strip(), marker.strip()
        if not sep or not marker or name not in LANDMARK_NAMES:
            raise FaceDriveError(f"--landmark-markers: expected LANDMARK=MARKER pairs with LANDMARK one of "
                                 f"{', '.join(LANDMARK_NAMES)}, got {item.strip()!r}")
        named[name] = marker
    return named


def cmd_landmarks(args) -> int:
    import json

    from .files import atomic_write
    from .landmarks import find_landmarks
    from .mesh import load_mesh

    mesh_path, out = Path(args.mesh), Path(args.output)
    _check_output(out, [mesh_path], (".html", ".htm") if args.pick else (".json",))
    if args.preview:
        _check_output(Path(args.preview), [mesh_path, out], (".png", ".pdf", ".svg"))
    mesh = load_mesh(mesh_path)
    _info(f"landmarks: {mesh.n_vertices} vertices ...")
    if args.pick:
        return _landmark_picker(mesh, mesh_path, out, args.preview)
    found = find_landmarks(mesh)
    for line in found.report().splitlines():
        _info(line)
    atomic_write(out, lambda tmp: tmp.write_text(json.dumps(found.as_dict(), indent=1) + "\n"))
    print(f"wrote {out} (lowest confidence {min(found.confidence.values()):.2f})")
    if args.preview:
        from .landmarks import render_landmarks

        render_landmarks(args.preview, mesh, found)
        print(f"wrote {args.preview}")
    return EXIT_OK


def _landmark_picker(mesh, mesh_path, out, preview) -> int:
    """``facedrive landmarks MESH --pick -o PAGE``: the detected landmarks on a page to move them on.

    Where detection fails the page still opens, every landmark unplaced, for the user to place.
    """
    from .export import write_picker_page
    from .landmarks import LANDMARK_NAMES, LOW_CONFIDENCE, find_landmarks

    try:
        found = find_landmarks(mesh)
    except FaceDriveError as error:
        _info(f"landmarks: not found ({error}); the page opens with none placed")
        found, message = None, f"not found: {error}; place each landmark by hand"
    else:
        for line in found.report().splitlines():
            _info(line)
        low = [n for n in LANDMARK_NAMES if found.confidence[n] < LOW_CONFIDENCE]
        message = f"low confidence: {', '.join(low)}" if low else "every landmark found with confidence"
    page = write_picker_page(out, mesh, LANDMARK_NAMES, vertices=None if found is None else found.vertices,
                             confidence=None if found is None else found.confidence,
                             frame=None if found is None else found.frame, low_confidence=LOW_CONFIDENCE,
                             title=mesh_path.name, message=message)
    print(f"wrote {out} ({page.file_bytes / 1e6:.1f} MB; {page.placed} of {len(LANDMARK_NAMES)} landmarks placed): "
          f"open it, move the landmarks, save landmarks.json")
    if preview and found is not None:
        from .landmarks import render_landmarks

        render_landmarks(preview, mesh, found)
        print(f"wrote {preview}")
    return EXIT_OK


def cmd_register(args) -> int:
    from .mesh import load_mesh
    from .motion import read_take, write_marker_map
    from .register import check_landmark_markers, register_markers, render_registration

    mesh_path, motion_path, out = Path(args.mesh), Path(args.motion), Path(args.output)
    landmarks_path = Path(args.landmarks) if args.landmarks else None
    landmark_markers = _landmark_markers(args.landmark_markers) if args.landmark_markers else None
    _check_output(out, [mesh_path, motion_path, landmarks_path], (".json", ".csv"))
    if args.preview:
        _check_output(Path(args.preview), [mesh_path, motion_path, landmarks_path, out], (".png", ".pdf", ".svg"))
    report_path = Path(args.report) if args.report else None
    if report_path is not None:
        _check_output(report_path, [mesh_path, motion_path, landmarks_path, out], (".json",), option="--report")
    mesh = load_mesh(mesh_path)
    take = read_take(motion_path, units=args.units, up_axis=args.up_axis, frame_rate=args.frame_rate)
    check_landmark_markers(landmark_markers, take)  # before any work is announced
    landmarks = head_landmarks = None
    if landmarks_path is not None:
        from .landmarks import LANDMARK_NAMES
        from .motion.markers import read_index_file

        names, values = read_index_file(landmarks_path, what="landmarks", names_required=True)
        landmarks = dict(zip(names, values, strict=False))
        if set(landmarks) <= set(LANDMARK_NAMES) and not set(landmarks) & set(take.marker_names):
            # a file of `facedrive landmarks`: the mesh's side only; the markers are found or named
            head_landmarks, landmarks = landmarks, None
    if landmarks is None:
        _info("landmarks: finding them on the mesh and among the markers ...")
    stable = [s.strip() for s in args.stable_markers.split(",")] if args.stable_markers else None
    registration = register_markers(mesh, take, landmarks, neutral_frames=args.neutral_frames,
                                    stable_markers=stable, mesh_units=args.mesh_units,
                                    mesh_up_axis=args.mesh_up_axis, nonrigid=not args.rigid, snap=args.snap,
                                    landmark_markers=landmark_markers, head_landmarks=head_landmarks)
    _info(f"neutral frames {registration.neutral_frames.start}:{registration.neutral_frames.stop}")
    for line in registration.report().splitlines()[:-1]:
        _info(line)
    for warning in registration.warnings:
        _info(f"warning: {warning}")
    refinement, geometric = None, registration  # its distances are the markers' to the surface
    if args.refine:
        from .refine import refine_registration

        _info("refining the map by the take's motion (leave-one-marker-out over the take) ...")
        registration, refinement = refine_registration(mesh, take, registration, mesh_units=args.mesh_units,
                                                       mesh_up_axis=args.mesh_up_axis, stable_markers=stable,
                                                       progress=_info)
        for line in refinement.report(args.mesh_units).splitlines()[:-1]:
            _info(line)
    write_marker_map(out, registration.mapping)
    print(geometric.summary())
    if refinement is not None:
        print(refinement.summary(args.mesh_units))
    print(f"wrote {out}")
    if report_path is not None:
        import json

        from .files import atomic_write

        report = {"units": args.mesh_units, "summary": geometric.summary(),
                  "distance_to_surface": {n: float(d) for n, d in zip(geometric.names, geometric.distance,
                                                                      strict=True)},
                  "warnings": list(geometric.warnings),
                  "refinement": None if refinement is None else refinement.as_json()}
        text = json.dumps(report, indent=1, allow_nan=False)
        atomic_write(report_path, lambda tmp: Path(tmp).write_text(text, encoding="utf-8"))
        print(f"wrote {report_path}")
    if args.preview:
        render_registration(args.preview, mesh, registration)
        print(f"wrote {args.preview}")
    return EXIT_OK


def cmd_clean(args) -> int:
    import json

    from .files import atomic_write
    from .mesh import load_mesh
    from .motion import read_marker_map, read_take, write_take

    mesh_path, motion_path, map_path, out = Path(args.mesh), Path(args.motion), Path(args.map), Path(args.output)
    inputs = [mesh_path, motion_path, map_path]
    _check_output(out, inputs, (".c3d", ".trc", ".csv", ".npz"))
    report_path = Path(args.report) if args.report else None
    if report_path is not None:
        _check_output(report_path, inputs + [out], (".json",), option="--report")
    if args.threshold <= 0 or not np.isfinite(args.threshold):
        raise FaceDriveError(f"--threshold: expected a positive number, got {args.threshold}")
    mesh = load_mesh(mesh_path)
    take = read_take(motion_path, units=args.units, up_axis=args.up_axis, frame_rate=args.frame_rate)
    mapping = read_marker_map(map_path)
    from .clean import clean_take, cleaning_preparation

    result = clean_take(mesh, take, mapping, threshold=args.threshold, max_spike_frames=args.max_spike_frames,
                        fill_gaps=not args.no_fill, seed=args.seed, report=_info,
                        **cleaning_preparation(_preparation(args)))
    write_take(out, result.take)
    counts = result.report()["counts"]
    print(", ".join(f"{kind}: {n}" for kind, n in counts.items()) + f"; {int(result.changed.sum())} samples changed")
    print(f"wrote {out}")
    if report_path is not None:
        text = json.dumps(result.report(), indent=1, allow_nan=False)
        atomic_write(report_path, lambda tmp: Path(tmp).write_text(text, encoding="utf-8"))
        print(f"wrote {report_path}")
    return EXIT_OK


def cmd_evaluate(args) -> int:
    from .evaluate import leave_one_out
    from .mesh import load_mesh
    from .motion import read_marker_map, read_take
    from .progress import stderr_progress

    methods = _methods_option(args.method)
    mesh = load_mesh(Path(args.mesh))
    take = read_take(Path(args.motion), units=args.units, up_axis=args.up_axis, frame_rate=args.frame_rate)
    mapping = read_marker_map(Path(args.map))
    preparation = _preparation(args)  # the options the take was animated with
    print("| method | leave-one-marker-out RMS | worst marker |")
    print("|---|---|---|")
    for i, method in enumerate(methods):
        with stderr_progress() as bar:
            task = bar.add_task(f"{method}: leaving out each marker", total=len(mapping))
            cv = leave_one_out(mesh, take, mapping, method=method, frame_step=args.frame_step,
                               report=_info if i == 0 else None, preparation=preparation, note=_info,
                               progress=lambda done, total, task=task: bar.update(task, completed=done, total=total))
        worst = int(np.nanargmax(cv.errors))
        units = args.mesh_units
        print(f"| {method} | {cv.rms:.4f} {units} | {cv.names[worst]} {cv.errors[worst]:.4f} {units} |", flush=True)
    return EXIT_OK


def cmd_demo(args) -> int:
    from .demo import run_demo
    from .errors import non_negative_int

    non_negative_int(args.seed, "--seed")  # before any work
    return run_demo(Path(args.output), seed=args.seed)


# ----------------------------------------------------------------------------- entry point


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="facedrive",
        description="Drive a neutral 3D face mesh from sparse motion data by semi-supervised local patch alignment.",
    )
    from . import __version__
    from .mesh import MESH_SUFFIXES

    parser.add_argument("--version", action="version", version=f"facedrive {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True

    p = sub.add_parser("drive", help="drive one mesh from new marker positions or a target mesh",
                       description="Drive SOURCE so its feature vertices reach new positions; writes OUT "
                                   "(format from its suffix) with SOURCE's vertex order and polygons.")
    p.add_argument("source", metavar="SOURCE", help="neutral source mesh (.obj, .ply, ...)")
    p.add_argument("--markers", required=True, metavar="FILE",
                   help="feature vertex indices: text/CSV, JSON list, or JSON object name -> index")
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--positions", metavar="FILE", help="new positions, CSV or NPY, one x y z row per marker")
    src.add_argument("--target", metavar="MESH", help="take positions from this mesh and report the error against it")
    p.add_argument("-o", "--output", required=True, metavar="OUT", help=f"output mesh ({', '.join(MESH_SUFFIXES)})")
    from .motion.io import UNITS

    p.add_argument("--mesh-units", choices=list(UNITS), default="cm",
                   help="units of SOURCE, for the printed errors (default cm)")
    _driver_options(p)
    p.set_defaults(func=cmd_drive)

    p = sub.add_parser("demo",
                       help="drive the bundled head with the bundled 10 s take, then compare methods on one frame",
                       description="1. Animation: the bundled 10 s synthetic mocap take (one ICT identity, with head "
                                   "motion, marker noise and dropouts) is stabilised, retargeted onto another "
                                   "identity's neutral head and drives it: DIR/animation/animation.glb, a GIF preview "
                                   "and the per-frame RMS against the ground truth. 2. One frame, every method: a "
                                   "seeded face pair driven by SSLPA and the baselines, with meshes, error heat maps "
                                   "and a summary in DIR/compare/.")
    p.add_argument("-o", "--output", default="facedrive-demo", metavar="DIR",
                   help="output folder (default: facedrive-demo)")
    p.add_argument("--seed", type=int, default=0, help="seed of the face pair and the random markers (default: 0)")
    p.set_defaults(func=cmd_demo)

    from .export.gltf import GLB_ENCODINGS, GLB_MAX_TARGETS
    from .export.registry import FOLDER, OUTPUT_WRITERS

    kinds = "; ".join(f"{'a folder' if k == FOLDER else 'OUT' + k}: {w.help}" for k, w in OUTPUT_WRITERS.items())
    from .animate import EMPTY_FRAMES, REGIONS_AUTO, STABLE_AUTO, TakePreparation
    from .motion import DEFAULT_STABLE_MARKERS, SCALINGS
    from .motion.auto import NEUTRAL_AUTO, NEUTRAL_POLICIES

    p = sub.add_parser("animate", help="drive a mesh with a whole motion-capture take",
                       description="Drive MESH with the markers of MOTION (C3D, TRC, CSV, NPY/NPZ): stabilise the "
                                   "head, retarget the actor's displacements onto the mesh, factor once, drive every frame "
                                   "(missing markers solved per frame), write OUT.")
    p.add_argument("mesh", metavar="MESH", help="neutral mesh to animate (.obj, .ply, ...)")
    p.add_argument("motion", metavar="MOTION", help="motion file: .c3d, .trc, .csv, .npy or .npz")
    p.add_argument("--map", required=True, metavar="MAP", help="marker name -> mesh vertex index (JSON or CSV)")
    p.add_argument("-o", "--output", required=True, metavar="OUT", help=kinds)
    p.add_argument("--frame-format", choices=["obj", "ply"], default=None,
                   help="per-frame files in a folder (default obj)")
    p.add_argument("--preview", metavar="FILE", help="also render a preview: .mp4 (every frame, true rate), .gif "
                   "(true duration) or .png (contact sheet)")
    p.add_argument("--quiet", action="store_true", help="no progress bars and no timing lines (errors still shown)")
    g = p.add_argument_group("GLB, FBX and rig output")
    g.add_argument("--glb-targets", type=int, default=None, metavar="K",
                   help="keep exactly K motion modes (K + 1 targets with the offset) instead of choosing them "
                        "(GLB and FBX, which share the basis)")
    g.add_argument("--glb-max-targets", type=int, default=GLB_MAX_TARGETS,
                   help=f"most morph targets when they are chosen (default {GLB_MAX_TARGETS})")
    g.add_argument("--glb-max-error", type=float, default=None, metavar="D",
                   help="largest vertex error, over every vertex of every frame, that the chosen modes may leave "
                        "against the exact frames, in mesh units (default: 1 mm in the mesh's --units)")
    g.add_argument("--glb-error-scale", type=float, default=None, metavar="D",
                   help="an RMS error in mesh units the chosen modes must also reach (none by default; the take's "
                        "noise scale, facedrive.export.noise_scale, drops marker noise)")
    g.add_argument("--glb-encoding", choices=GLB_ENCODINGS, default=None,
                   help=f"vertex data: {GLB_ENCODINGS[0]} (KHR_mesh_quantization, Blender 3.4 and three.js read it), "
                        f"{GLB_ENCODINGS[1]} (every glTF reader) or {GLB_ENCODINGS[2]} (quantized and "
                        f"EXT_meshopt_compression: smaller, for the web; three.js reads it, Blender 3.4 cannot; "
                        f"needs pip install meshopt) (default {GLB_ENCODINGS[0]})")
    g.add_argument("--rig", metavar="RIG.npz", help="fit the user's blendshape rig (names (K,), deltas (K, N, 3)) with "
                   "weights in [0, 1]: OUT.glb and OUT.fbx get the rig's named shapes and weight curves, OUT.csv "
                   "the weights")
    from .export.registry import CURVES_LAYOUTS
    from .pipeline import OutputConfig

    g.add_argument("--curves", choices=CURVES_LAYOUTS, default=OutputConfig.curves,
                   help="layout of a rig's OUT.csv: weights (frame, time_s, one column a shape) or livelink (Live "
                        "Link Face's Timecode, BlendShapeCount, ARKit's 52 curves, head and eye columns; "
                        "ARKit-style shape names map by themselves) (default weights)")
    g.add_argument("--curves-map", metavar="JSON", help="for --curves livelink: a JSON object rig shape name -> "
                   "ARKit name (null leaves a shape out), over the automatic mapping")
    g.add_argument("--blender", metavar="PATH", help="Blender executable for OUT.fbx (default: blender on PATH; "
                   "Debian: apt-get install blender python3-numpy)")
    g = _motion_file_options(p)
    g.add_argument("--max-gap", type=int, default=TakePreparation.max_gap_frames,
                   help=f"report gaps of a marker longer than this many frames (default {TakePreparation.max_gap_frames})")
    g.add_argument("--empty-frames", choices=EMPTY_FRAMES, default=TakePreparation.empty_frames,
                   help="frames that cannot be solved: hold the nearest solved frame and report them, or refuse "
                        f"(default {TakePreparation.empty_frames})")
    g = p.add_argument_group("processing")
    g.add_argument("--no-stabilise", action="store_true", help="do not remove the rigid head motion")
    g.add_argument("--stable-markers", metavar="auto|A,B,C",
                   help=f"markers on rigid parts of the head (default: {', '.join(DEFAULT_STABLE_MARKERS)} where "
                        f"present, else {STABLE_AUTO}: the most rigid subset of the take)")
    g.add_argument("--neutral-frames", default=TakePreparation.neutral_frames, metavar="auto|POLICY|A:B",
                   help=f"the actor's neutral frames (default {NEUTRAL_AUTO}: the held pose whose marker layout a smooth "
                        f"warp of the mesh's reaches best; or a policy: {', '.join(NEUTRAL_POLICIES)}; see "
                        f"docs/animation.md)")
    g.add_argument("--scaling", choices=[*SCALINGS, SCALING_OFF], default=TakePreparation.retarget,
                   help=f"retarget displacements with global, per-region or no scaling; '{SCALING_OFF}' uses the "
                        "marker positions as they are (they must sit on the mesh) (default global)")
    g.add_argument("--regions", metavar=f"{REGIONS_AUTO}|FILE",
                   help=f"regions for --scaling region: {REGIONS_AUTO} (default: groups of the marker layout) or a "
                        "JSON object region -> marker names")
    g.add_argument("--no-align", action="store_true", help="assume the take and the mesh share their axes")
    g.add_argument("--repose", action="store_true", help="put the head motion back on the driven meshes")
    g.add_argument("--clean", action="store_true",
                   help="clean the take first, as facedrive clean does (swaps, spikes, slips, gaps, unlabelled "
                        "trajectories)")
    g.add_argument("--tune", action="store_true",
                   help="choose the SSLPA settings (patch kind, LTSA dimension, beta, the anchors' radius) for this "
                        "take and head by leave-one-out on a sample of its frames, starting from the given ones; "
                        "says the gain on stderr (opt-in: it costs several set-ups; docs/benchmarks/tune.md)")
    _driver_options(p)
    p.set_defaults(func=cmd_animate)

    from .landmarks import LANDMARK_NAMES

    p = sub.add_parser("landmarks", help="find six landmarks on a neutral head: write them as JSON",
                       description="Find the nose tip, chin, mouth corners and outer eye corners of MESH from its "
                                   "geometry (symmetry plane, facing, eye and mouth openings or creases, "
                                   "protrusion): any topology, units or up axis. Writes landmark name -> vertex "
                                   f"({', '.join(LANDMARK_NAMES)}; left is the subject's left); each landmark's "
                                   "confidence is printed, a low one with a warning.")
    p.add_argument("mesh", metavar="MESH", help="neutral mesh (.obj, .ply, ...)")
    p.add_argument("-o", "--output", required=True, metavar="LANDMARKS",
                   help="landmark file to write (.json), or with --pick the picker page (.html)")
    p.add_argument("--preview", metavar="PNG", help="render the landmarks over the mesh, front and side")
    p.add_argument("--pick", action="store_true",
                   help="write an offline page (three.js) showing the detected landmarks and their confidence: "
                        "select one, click a vertex to move it, save landmarks.json")
    p.set_defaults(func=cmd_landmarks)

    from .register import SNAPS

    p = sub.add_parser("register", help="register a take's markers on a mesh: write the marker map",
                       description="Bind every marker of MOTION to a point of MESH's front skin: neutral frames, "
                                   "similarity fit of a few landmarks, robust ICP against the surface, projection "
                                   "to the closest surface point. Writes MAP (.json; .csv with --snap vertex).")
    p.add_argument("mesh", metavar="MESH", help="neutral mesh (.obj, .ply, ...)")
    p.add_argument("motion", metavar="MOTION", help="motion file: .c3d, .trc, .csv, .npy or .npz")
    p.add_argument("-o", "--output", required=True, metavar="MAP", help="marker map to write (.json or .csv)")
    p.add_argument("--landmarks", metavar="FILE",
                   help="marker name -> vertex index for 3-6 easy markers (nose tip, mouth and outer eye corners, "
                        "chin), JSON or name,index CSV, or a file of `facedrive landmarks` (landmark name -> "
                        "vertex); without it the landmarks are found on the mesh and among the markers")
    p.add_argument("--landmark-markers", metavar="NAME=MARKER,...",
                   help="the take's markers for some landmarks, e.g. nose_tip=NoseHead,chin=Chin,"
                        "mouth_left=Mouth_Lend (left is the actor's left); the others are found")
    p.add_argument("--neutral-frames", default=NEUTRAL_AUTO, metavar="auto|A:B",
                   help=f"the actor's neutral frames (default {NEUTRAL_AUTO}: the window closest to the median pose; "
                        f"there is no map yet to compare with)")
    p.add_argument("--stable-markers", metavar="A,B,C", help="markers for stabilisation (default: the most rigid)")
    p.add_argument("--snap", choices=SNAPS, default=SNAPS[0],
                   help=f"bind markers to surface points or to vertices (default {SNAPS[0]})")
    p.add_argument("--rigid", action="store_true", help="skip the non-rigid refinement after the similarity ICP")
    from .refine import REFINE_BY_DEFAULT, REFINE_RADIUS

    p.add_argument("--refine", action=argparse.BooleanOptionalAction, default=REFINE_BY_DEFAULT,
                   help="after the geometric fit, move each marker's point on the skin (within "
                        f"{REFINE_RADIUS:g} of the marker spacing) where the other markers predict its motion over "
                        f"the take best, by leave-one-marker-out (default: {'on' if REFINE_BY_DEFAULT else 'off'}; "
                        "docs/real-captures.md measures it)")
    p.add_argument("--report", metavar="JSON", help="write the per-marker distances (and the refinement's moves and "
                                                     "leave-one-out errors before/after) to this JSON file")
    p.add_argument("--preview", metavar="PNG", help="render the markers over the mesh, front and side, with names")
    _motion_file_options(p)
    p.set_defaults(func=cmd_register)

    p = sub.add_parser("evaluate", help="leave-one-marker-out accuracy of drivers on a take",
                       description="For every marker: drive MESH with all the others and measure the left-out "
                                   "marker's error against its stabilised, retargeted position; one RMS per method. "
                                   "Compares maps, registrations and methods on a take without ground truth.")
    p.add_argument("mesh", metavar="MESH", help="neutral mesh (.obj, .ply, ...)")
    p.add_argument("motion", metavar="MOTION", help="motion file: .c3d, .trc, .csv, .npy or .npz")
    p.add_argument("--map", required=True, metavar="MAP", help="marker map (JSON or CSV), e.g. from facedrive register")
    _method_option(p, several=True, aliases=("--methods",))
    p.add_argument("--frame-step", type=int, default=10, help="use every N-th frame (default 10)")
    _preparation_options(p)
    _anchors_argument(p)
    _motion_file_options(p)
    p.set_defaults(func=cmd_evaluate)

    p = sub.add_parser("clean", help="find and repair swapped labels, spikes, slips, gaps and unlabelled "
                                     "trajectories in a take",
                       description="Predict every marker of every frame from the others (leave-one-out on MESH) and "
                                   "repair what disagrees: swaps exchanged back, spikes and gaps filled, slips "
                                   "corrected, unlabelled trajectories given back to their markers. Writes CLEAN with "
                                   "the take's markers, frames, units and axes; untouched samples are copied.")
    p.add_argument("mesh", metavar="MESH", help="neutral mesh (.obj, .ply, ...)")
    p.add_argument("motion", metavar="MOTION", help="motion file: .c3d, .trc, .csv, .npy or .npz")
    p.add_argument("--map", required=True, metavar="MAP", help="marker map (JSON or CSV), e.g. from facedrive register")
    p.add_argument("-o", "--output", required=True, metavar="CLEAN", help="cleaned take: .c3d, .trc, .csv or .npz")
    p.add_argument("--report", metavar="REPORT.json", help="also write the events found (JSON)")
    from .clean import DEFAULT_THRESHOLD

    p.add_argument("--threshold", type=float, default=DEFAULT_THRESHOLD,
                   help=f"suspicion threshold in robust scales of the leave-one-out residual (default "
                        f"{DEFAULT_THRESHOLD:g}; see docs/cleaning.md)")
    p.add_argument("--max-spike-frames", type=int, default=3, help="longest spike in frames (default 3)")
    p.add_argument("--no-fill", action="store_true", help="leave the take's gaps missing")
    p.add_argument("--seed", type=int, default=0, help="seed of the held-out fills that estimate each fill's error")
    _preparation_options(p)
    _anchors_argument(p)
    _motion_file_options(p)
    p.set_defaults(func=cmd_clean)

    p = sub.add_parser("batch", help="drive many takes on Dask distributed (a manifest of takes)",
                       description="Drive every take of MANIFEST (JSON {\"takes\": [...]} or CSV: take, mesh, map, "
                                   "output and any field of the take's job by name: neutral_frames, stabilise, "
                                   "method, beta, ...) into OUTDIR. Takes sharing a "
                                   "mesh, map and options share one driver, built once and sent to each worker once; "
                                   "one task per take; a failed take is reported and the others go on; a rerun skips "
                                   "takes whose output exists. Exit code 2 (or 1 on an internal error) if any failed.")
    p.add_argument("manifest", metavar="MANIFEST", help="the takes: .json or .csv")
    p.add_argument("-o", "--output", required=True, metavar="OUTDIR", help="folder of the outputs (created if absent)")
    p.add_argument("--scheduler", metavar="ADDRESS", default=None,
                   help="a running Dask scheduler, e.g. tcp://host:8786 (default: a local cluster on this machine)")
    from .batch import DEFAULT_SCHEDULER_TIMEOUT, DEFAULT_WORKERS

    p.add_argument("--scheduler-timeout", type=float, default=DEFAULT_SCHEDULER_TIMEOUT, metavar="SECONDS",
                   help=f"how long to wait for --scheduler to answer, then for its first worker (default "
                        f"{DEFAULT_SCHEDULER_TIMEOUT:g} s)")

    p.add_argument("--workers", type=int, default=DEFAULT_WORKERS,
                   help=f"workers of the local cluster, one thread each (default {DEFAULT_WORKERS})")
    p.set_defaults(func=cmd_batch)

    from .plan_cli import register as register_plan_markers

    register_plan_markers(sub)

    p = sub.add_parser("view", help="write a self-contained HTML page that plays a GLB (three.js, offline)",
                       description="Write one HTML page (three.js r187 and the GLB embedded, no network needed) that "
                                   "plays OUT.glb with a timeline scrubber; with --take and --map it also shows the "
                                   "markers and the driven surface points and plots the per-frame residual.")
    p.add_argument("glb", metavar="GLB", help="an animated GLB from facedrive animate")
    p.add_argument("--take", metavar="MOTION", help="the take the GLB was driven from")
    p.add_argument("--map", metavar="MAP", help="its marker map (marker name -> mesh vertex or surface point)")
    p.add_argument("--mesh", metavar="MESH", help="the mesh the take was animated on: needed for a map of surface "
                                                  "points, as facedrive register writes")
    _preparation_options(p)
    g = p.add_mutually_exclusive_group()
    g.add_argument("--clean", action="store_true",
                   help="clean the take as animate --clean does and show the cleaning: each marker's leave-one-out "
                        "residual over time, the events (click to jump), repaired samples in their own colour, the "
                        "leave-one-out error spread over the face")
    g.add_argument("--cleaning", metavar="REPORT.json", help="show the cleaning of facedrive clean --report on --take "
                                                           "(the cleaned take), as --clean does")
    p.add_argument("-o", "--output", metavar="PAGE.html", help="output page (default: GLB with .html)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_view)

    p = sub.add_parser("sample-data", help="write sample inputs for the README's commands",
                       description="Write, from the bundled data, the files the README's commands use: neutral.obj, "
                                   "take.c3d, marker-map.json (name -> vertex, for --map), anchors.txt, markers.txt "
                                   "(index list, for drive --markers), frame.csv, expression.obj, rig.npz, README.txt.")
    p.add_argument("-o", "--output", required=True, metavar="DIR", help="output folder (created if needed)")
    p.set_defaults(func=cmd_sample_data)

    p = sub.add_parser("blender-import-script", help="print (or write) a Blender script that imports a facedrive GLB",
                       description="A script for Blender's Python (blender --python SCRIPT -- take.glb) that sets the "
                                   "scene frame rate before importing, imports with smooth shading and sets the frame "
                                   "range to the animation.")
    p.add_argument("-o", "--output", metavar="SCRIPT.py", help="write it here instead of to stdout")
    p.set_defaults(func=cmd_blender_import_script)

    from .bench.cli import register as register_bench

    register_bench(sub)
    return parser


def _one_line_warning(message, category, filename, lineno, file=None, line=None) -> None:
    _info(f"facedrive: warning: {message}")


def main(argv: list[str] | None = None) -> int:
    import warnings

    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        with warnings.catch_warnings():  # restored on return, so a caller's own warning handling is untouched
            warnings.showwarning = _one_line_warning  # diagnostics on stderr, one line, no source location
            return args.func(args)
    except FaceDriveError as exc:
        _err(str(exc))
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        _err("interrupted")
        return 130
    except OSError as exc:
        if exc.filename is None:
            return _internal_error(exc)
        # the file system refused (permission, full disk, a path that changed under us): the
        # file is named, nothing was half-written (every write goes through facedrive.files)
        _err(f"{exc.filename}: {exc.strerror or exc}")
        return EXIT_BAD_INPUT
    except MemoryError:
        _err("out of memory: the input is too large for this machine")
        return EXIT_INTERNAL
    except Exception as exc:
        return _internal_error(exc)


def _internal_error(exc: BaseException) -> int:
    """One line, the traceback only on request."""
    if os.environ.get("FACEDRIVE_DEBUG"):
        raise exc
    first = (str(exc).strip().splitlines() or [""])[0]
    _err(f"internal error: {exc.__class__.__name__}: {first} (set FACEDRIVE_DEBUG=1 for the traceback)")
    return EXIT_INTERNAL


if __name__ == "__main__":
    sys.exit(main())
