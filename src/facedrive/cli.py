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

from . import solve
from .errors import FaceDriveError

EXIT_OK, EXIT_INTERNAL, EXIT_BAD_INPUT = 0, 1, 2


def _err(msg: str) -> None:
    print(f"facedrive: error: {msg}", file=sys.stderr)


def _info(msg: str) -> None:
    print(msg, file=sys.stderr)


# ----------------------------------------------------------------------------- shared checks


def _check_output(out: Path, inputs: list[Path], suffixes: tuple[str, ...] | None = None, *,
                  option: str = "-o", folder: bool = False) -> None:
    """Refuse an output that would overwrite an input, is of the wrong kind, has a wrong suffix or no writable folder.

    ``folder`` says whether ``out`` is meant to be a folder (of frame files) or a file.
    """
    for p in inputs:
        if p is None:
            continue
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
            arr = np.load(path, allow_pickle=False)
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
    arr = np.asarray(arr, dtype=np.float64)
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


def _driver_options(p: argparse.ArgumentParser, methods=None) -> None:
    g = p.add_argument_group("SSLPA options (defaults chosen from benchmarks/bench_core.py; see docs/method-choices.md)")
    if methods is None:
        g.add_argument("--method", choices=solve.METHODS, default=solve.DEFAULT_METHOD,
                       help=f"local patch model (default: {solve.DEFAULT_METHOD})")
    else:
        g.add_argument("--method", choices=methods, default=methods[0],
                       help=f"driver: SSLPA with LTSA / LLE patches or any make_driver name (default: {methods[0]})")
    g.add_argument("--dim", type=int, choices=solve.DIMS, default=solve.DEFAULT_DIM,
                   help=f"LTSA intrinsic dimension (default: {solve.DEFAULT_DIM})")
    g.add_argument("--beta", type=float, default=solve.DEFAULT_BETA,
                   help=f"weight of the motion data, 'inf' pins the markers (default: {solve.DEFAULT_BETA:g})")
    g.add_argument("--patches", choices=solve.PATCH_KINDS, default=solve.DEFAULT_PATCHES,
                   help=f"patch neighbourhood from the mesh connectivity (default: {solve.DEFAULT_PATCHES})")
    g.add_argument("--k", type=int, default=solve.DEFAULT_K,
                   help=f"ring radius for --patches k-ring (default: {solve.DEFAULT_K})")
    g.add_argument("--formulation", choices=solve.FORMULATIONS, default=solve.DEFAULT_FORMULATION,
                   help=f"solve for X - X_s or for X (eq. 16 exactly) (default: {solve.DEFAULT_FORMULATION})")
    g.add_argument("--solver", choices=solve.SOLVERS, default="auto",
                   help="sparse Cholesky backend (default: auto, the fastest installed)")
    g.add_argument("--keep-unlabelled", action="store_true",
                   help="leave connected components without any marker unchanged instead of refusing")
    if methods is None:
        g.add_argument("--anchors", metavar="FILE",
                       help="vertices held at their source positions (same formats as --markers): regions no marker "
                            "reaches that must not move, such as the back of the head")
    else:
        from .animate import ANCHORS_AUTO, ANCHORS_NONE

        g.add_argument("--anchors", metavar=f"{ANCHORS_AUTO}|{ANCHORS_NONE}|FILE", default=ANCHORS_AUTO,
                       help=f"vertices held at rest: {ANCHORS_AUTO} (default: vertices geodesically far from every "
                            f"marker, none when the markers cover the mesh), {ANCHORS_NONE}, or a file (same formats "
                            f"as --markers)")


    g.add_argument("--prior", metavar="FILE.npz|DIR",
                   help="a learned prior from example displacements of the mesh (same formats as plan-markers "
                        "--training; a --rig file works too): fitted once, one extra fixed product per frame")


def _anchors_option(args, mesh):
    """``--anchors`` as animate_take takes it: "auto", "none" or the file's vertex indices."""
    from .animate import ANCHORS_AUTO, ANCHORS_NONE

    if args.anchors in (ANCHORS_AUTO, ANCHORS_NONE):
        return args.anchors
    from .datasets.features import load_feature_file

    return load_feature_file(args.anchors, mesh.n_vertices)[0]


def _driver_kwargs(args, mesh) -> dict:
    kw = dict(method=args.method, beta=args.beta, patches=args.patches, k=args.k, dim=args.dim,
              formulation=args.formulation, solver=args.solver,
              unlabelled="keep" if args.keep_unlabelled else solve.DEFAULT_UNLABELLED)
    if args.anchors:
        kw["anchors"] = _anchors_option(args, mesh)
    if args.prior:
        from .prior import load_training

        kw["prior"] = load_training(args.prior, mesh)
    return kw


# ----------------------------------------------------------------------------- commands


def cmd_drive(args) -> int:
    from .datasets.features import load_feature_file
    from .mesh import MESH_SUFFIXES, load_mesh, save_mesh
    from .solve import FaceDriver, rms

    source_path = Path(args.source)
    out = Path(args.output)
    inputs = [source_path, Path(args.markers), Path(args.positions) if args.positions else None,
              Path(args.target) if args.target else None, Path(args.anchors) if args.anchors else None,
              Path(args.prior) if args.prior else None]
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
    driver = FaceDriver(source, markers, **_driver_kwargs(args, source))
    t1 = time.perf_counter()
    result = driver.drive(positions)
    t2 = time.perf_counter()
    save_mesh(out, source, result)
    _info(f"set-up {t1 - t0:.3f} s, drive {1e3 * (t2 - t1):.1f} ms ({driver!r})")
    print(f"wrote {out}")
    if truth is not None:
        err = np.linalg.norm(result - truth, axis=1)
        print(f"rms {rms(result, truth):.6g}  max {err.max():.6g}  (vertex {int(err.argmax())})")
    return EXIT_OK


def _output_kind(out: Path) -> str:
    from .animate import OUTPUT_KINDS

    suffix = out.suffix.lower()
    if suffix in OUTPUT_KINDS:
        return suffix
    if suffix == "" or out.is_dir():
        return "folder"
    kinds = ", ".join(f"OUT{k}" for k in OUTPUT_KINDS if k != "folder")
    raise FaceDriveError(f"-o {out}: unknown output '{suffix}'; use {kinds} or a folder for per-frame files")


def _checked_animate_options(args, kind: str) -> None:
    """Every output option checked before any file is read, each error naming its flag."""
    from .errors import positive_int, positive_number

    # the morph basis options apply to the GLB and to the FBX, which shares its basis
    basis_only = {"--glb-targets": args.glb_targets, "--glb-error-scale": args.glb_error_scale}
    if kind not in (".glb", ".fbx"):
        given = [flag for flag, value in basis_only.items() if value is not None]
        if given:
            raise FaceDriveError(f"{given[0]}: applies to GLB and FBX output only, not -o {args.output}")
    if kind != ".glb" and args.glb_encoding is not None:
        raise FaceDriveError(f"--glb-encoding: applies to GLB output only, not -o {args.output}")
    positive_int(args.glb_max_targets, "--glb-max-targets")
    if args.glb_targets is not None:
        from .errors import non_negative_int

        non_negative_int(args.glb_targets, "--glb-targets")
        if args.glb_targets + 1 > args.glb_max_targets:
            raise FaceDriveError(f"--glb-targets: {args.glb_targets} motion targets plus the offset exceed "
                                 f"--glb-max-targets {args.glb_max_targets}")
        if args.rig:
            raise FaceDriveError("--glb-targets: a rig fit writes the rig's own targets; leave one of them out")
    if args.glb_error_scale is not None:
        positive_number(args.glb_error_scale, "--glb-error-scale")
    if kind == ".csv" and not args.rig:
        raise FaceDriveError(f"-o {args.output}: a weights table needs --rig RIG.npz")
    if args.rig and kind not in (".glb", ".fbx", ".csv"):
        raise FaceDriveError(f"--rig: writes GLB morph targets, FBX blend shapes or a weights CSV, not -o {args.output}")
    _checked_fbx_and_curves_options(args, kind)
    if args.frame_format and kind != "folder":
        raise FaceDriveError(f"--frame-format: applies to a folder of frames only, not -o {args.output}")


# ----------------------------------------------------------------------------- FBX and Live Link curves
# (kept together so that an output registry can take them over as they are)

#: ``--curves`` layouts of a rig's weight CSV: facedrive's own (frame, time, one column a shape) or Live Link Face's.
CURVES_LAYOUTS = ("weights", "livelink")


def _checked_fbx_and_curves_options(args, kind: str) -> None:
    """``--blender``, ``--curves`` and ``--curves-map`` checked before any file is read; Blender found (and its
    numpy checked) before the take is driven."""
    if args.blender is not None and kind != ".fbx":
        raise FaceDriveError(f"--blender: applies to FBX output only, not -o {args.output}")
    if args.curves != CURVES_LAYOUTS[0] and kind != ".csv":
        raise FaceDriveError(f"--curves: applies to a rig's weights CSV (-o OUT.csv --rig RIG), not -o {args.output}")
    if args.curves_map is not None and args.curves != "livelink":
        raise FaceDriveError("--curves-map: maps rig shapes to ARKit curves for --curves livelink only")
    if kind == ".fbx":
        from .export.fbx import find_blender

        find_blender(args.blender, check_numpy=True)


def _livelink_mapping(args, rig):
    """The rig's ARKit mapping for ``--curves livelink``, refused by name before the take is driven (else None)."""
    if args.curves != "livelink" or rig is None:
        return None
    from .export.livelink import arkit_mapping, read_curves_map

    overrides = read_curves_map(args.curves_map) if args.curves_map else None
    mapping = arkit_mapping(rig.names, overrides, source=f"--rig {args.rig}")
    if mapping.unmapped:
        _info(f"warning: --rig {args.rig}: shape {_quoted(mapping.unmapped)} maps to no ARKit curve and is left out "
              f"(map it with --curves-map)")
    if mapping.undriven:
        _info(f"Live Link curves no rig shape drives (written as 0): {_quoted(mapping.undriven)}")
    return mapping


def _write_fbx_or_curves(out: Path, kind: str, mesh, result, args, rig, fit, progress, say) -> bool:
    """Write OUT.fbx or a Live Link CSV; False when the output is neither."""
    units, scale = args.mesh_units, _METERS_PER_UNIT[args.mesh_units]
    if kind == ".csv" and args.curves == "livelink":
        from .export.livelink import write_livelink_csv

        overrides = None
        if args.curves_map:
            from .export.livelink import read_curves_map

            overrides = read_curves_map(args.curves_map)
        mapping = write_livelink_csv(out, fit.weights, rig.names, result.frame_rate, overrides=overrides,
                                     source=f"--rig {args.rig}")
        say(f"Live Link Face CSV: {len(mapping.sources)} of 52 ARKit curves from {len(rig.names)} rig shapes")
        return True
    if kind != ".fbx":
        return False
    from .export.fbx import write_fbx, write_morph_fbx

    if rig is not None:
        report = write_morph_fbx(out, mesh, rig.deltas, fit.weights, result.frame_rate, target_names=rig.names,
                                 meters_per_unit=scale, up_axis=args.mesh_up_axis, blender=args.blender,
                                 progress=progress)
        say(f"FBX: {report.n_targets} rig blend shapes, {report.file_bytes / 1e6:.2f} MB in {report.seconds:.2f} s")
    else:
        report = write_fbx(out, mesh, result.frames, result.frame_rate, targets=args.glb_targets,
                           max_targets=args.glb_max_targets, error_scale=args.glb_error_scale, meters_per_unit=scale,
                           up_axis=args.mesh_up_axis, blender=args.blender, progress=progress)
        say(f"FBX: {report.n_targets} blend shapes (the GLB's basis), {report.file_bytes / 1e6:.2f} MB in "
            f"{report.seconds:.2f} s; error against the exact frames: RMS {report.rms_error:.4g} {units}, "
            f"largest {report.max_error:.4g} {units}")
    return True


#: ``--scaling`` value that feeds the marker positions to the driver as they are (no retargeting).
SCALING_OFF = "off"


def _read_regions(path: Path) -> dict:
    """A regions file: a JSON object region name -> list of marker names."""
    import json

    if not path.is_file():
        raise FaceDriveError(f"--regions {path}: no such file")
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise FaceDriveError(f"--regions {path}: not valid JSON ({exc})") from None
    if not isinstance(data, dict) or not all(isinstance(v, list) and all(isinstance(n, str) for n in v)
                                            for v in data.values()):
        raise FaceDriveError(f"--regions {path}: expected a JSON object region name -> list of marker names")
    return data


def cmd_animate(args) -> int:
    animate_file(args)
    return EXIT_OK


def animate_file(args, *, driver=None, show_progress: bool = True):
    """``facedrive animate`` on parsed arguments: read, drive, write; returns the AnimationResult.

    ``driver`` is a FaceDriver already built for this mesh, map and options (``facedrive
    batch`` shares one among takes); diagnostics go to stderr, "wrote" lines to stdout in the
    order the files are written.
    """
    from .animate import ANCHORS_AUTO, ANCHORS_NONE, animate_take
    from .export.preview import PREVIEW_SUFFIXES
    from .export.stream import STREAM_KINDS
    from .mesh import load_mesh
    from .motion import read_marker_map, read_take
    from .progress import stderr_progress

    quiet = args.quiet or not show_progress
    mesh_path, motion_path, map_path, out = Path(args.mesh), Path(args.motion), Path(args.map), Path(args.output)
    anchors_file = Path(args.anchors) if args.anchors not in (None, ANCHORS_AUTO, ANCHORS_NONE) else None
    inputs = [mesh_path, motion_path, map_path, anchors_file,
              Path(args.rig) if args.rig else None, Path(args.prior) if args.prior else None]
    kind = _output_kind(out)
    _checked_animate_options(args, kind)  # every option before the take is read
    if args.regions is not None and args.scaling != "region":
        raise FaceDriveError(f"--regions: only used with --scaling region, not {args.scaling}")
    _check_output(out, inputs, folder=kind == "folder")
    if kind == "folder" and out.is_dir() and not all(p.name.startswith("frame_") for p in out.iterdir()):
        raise FaceDriveError(f"-o {out}: the folder holds files other than frames; refusing to replace it")
    if args.preview:
        _check_output(Path(args.preview), inputs + [out], PREVIEW_SUFFIXES + (".png",), option="--preview")
    if motion_path.suffix.lower() == ".c3d":
        from .motion._c3d_sandbox import prestart

        prestart()  # the C3D parser's process starts while the mesh loads
    mesh = driver.mesh if driver is not None else load_mesh(mesh_path)
    rig = None
    if args.rig:
        from .export.rig import load_rig

        rig = load_rig(args.rig, mesh.n_vertices)
        _livelink_mapping(args, rig)  # a rig whose names do not map is refused before the take is read
    take = read_take(motion_path, units=args.units, up_axis=args.up_axis, frame_rate=args.frame_rate)
    mapping = read_marker_map(map_path)
    take_options = animate_take_options(args, mesh, take, mapping, driver=driver)
    # NPZ, raw and USD caches and frame folders are written as the frames come; a GLB (morph basis), a rig fit or a
    # preview needs them all
    writer = None
    if kind in STREAM_KINDS and not args.preview and rig is None:
        from .export.stream import open_frame_writer

        writer = open_frame_writer(out, mesh, take.n_frames, take.frame_rate, frame_format=args.frame_format or "obj",
                                   meters_per_unit=_METERS_PER_UNIT[args.mesh_units], up_axis=args.mesh_up_axis)
    try:
        with stderr_progress(disable=quiet) as bar:
            task = bar.add_task(f"driving {take.n_frames} frames", total=take.n_frames)
            result = animate_take(
                mesh, take, mapping, progress=lambda done, total: bar.update(task, completed=done, total=total),
                report=None if quiet else _info, writer=writer, driver=driver, **take_options)
        if writer is not None:
            writer.close()
    except BaseException:
        if writer is not None:
            writer.abort()
        raise
    t = result.timings
    t["n_frames"] = take.n_frames
    say = (lambda msg: None) if quiet else _info
    if not result.gaps.ok:
        _info(f"gaps in {motion_path}: {result.gaps}")
    if len(result.held_frames):
        _info(f"{len(result.held_frames)} frames could not be solved and hold the nearest solved frame: "
              f"{_frame_list(result.held_frames)}")
    say(f"set-up {t['setup']:.2f} s, driving {t['drive']:.2f} s: {t['frames_per_second']:.0f} frames/s")
    if writer is None:
        with stderr_progress(disable=quiet) as bar:
            task = bar.add_task("writing", total=1)

            def progress(label, done, total):
                bar.update(task, description=label, completed=done, total=total)

            _write_animation(out, kind, mesh, result, args, rig, progress, say)
    print(f"wrote {out} ({take.n_frames} frames at {result.frame_rate:g} fps, {len(result.markers)} markers)")
    if args.preview:
        with stderr_progress(disable=quiet) as bar:
            task = bar.add_task("preview", total=take.n_frames)
            started = time.perf_counter()
            _write_preview(Path(args.preview), mesh, result,
                           lambda label, done, total: bar.update(task, description=label, completed=done, total=total))
        say(f"preview {time.perf_counter() - started:.1f} s")
        print(f"wrote {args.preview}")
    return result


def animate_take_options(args, mesh, take, mapping, *, driver=None) -> dict:
    """``animate_take``'s keyword arguments from parsed ``animate`` options (stabilisation,
    retargeting, anchors and the driver's own options), so that ``facedrive batch`` prepares
    and builds each shared driver exactly as ``animate`` does."""
    from .animate import REGIONS_AUTO, STABLE_AUTO

    stable = args.stable_markers
    if stable and stable != STABLE_AUTO:
        stable = [s.strip() for s in stable.split(",")]
    _check_markers_seen(take, mapping, stable if stable != STABLE_AUTO else None, stabilise=not args.no_stabilise)
    regions = args.regions if args.regions in (None, REGIONS_AUTO) else _read_regions(Path(args.regions))
    if driver is None:
        params = _driver_kwargs(args, mesh)
        if not args.method.startswith(("sslpa", "ltsa", "lle")):  # a baseline: the SSLPA options do not apply
            params = {"method": args.method, "anchors": params.get("anchors")}
    else:  # a prebuilt driver: only what animate_take itself needs to check it (no prior loaded again)
        params = {"method": args.method, "anchors": _anchors_option(args, mesh) if args.anchors else None}
    return dict(mesh_units=args.mesh_units, mesh_up_axis=args.mesh_up_axis, stabilise=not args.no_stabilise,
                stable_markers=stable, neutral_frames=args.neutral_frames,
                retarget=None if args.scaling == SCALING_OFF else args.scaling, regions=regions,
                align=not args.no_align, repose_head=args.repose, max_gap_frames=args.max_gap,
                empty_frames=args.empty_frames, **params)


def _check_markers_seen(take, mapping: dict, stable, *, stabilise: bool) -> None:
    """Name the markers missing in every frame: refuse if stabilisation needs them, else warn."""
    from .motion.stabilise import DEFAULT_STABLE_MARKERS

    never = [take.marker_names[j] for j in np.flatnonzero(~take.present.any(axis=0))]
    if not never:
        return
    rigid = stable if stable is not None else [m for m in DEFAULT_STABLE_MARKERS if m in take.marker_names]
    lost = [m for m in never if m in rigid] if stabilise else []
    if lost:
        raise FaceDriveError(
            f"{take.source}: stable marker {_quoted(lost)} is missing in every frame; choose others with "
            "--stable-markers or pass --no-stabilise"
        )
    unused = [m for m in never if m in mapping]
    if unused:
        _info(f"warning: {take.source}: marker {_quoted(unused)} is missing in every frame; "
              f"its vertex is not driven")


def _quoted(names, limit: int = 5) -> str:
    shown = ", ".join(f"'{n}'" for n in names[:limit])
    return shown + (f" and {len(names) - limit} more" if len(names) > limit else "")


def _frame_list(frames, limit: int = 10) -> str:
    shown = ", ".join(str(int(f)) for f in frames[:limit])
    return shown + (f" and {len(frames) - limit} more" if len(frames) > limit else "")


_METERS_PER_UNIT = {"mm": 0.001, "cm": 0.01, "m": 1.0}


def _write_animation(out: Path, kind: str, mesh, result, args, rig, progress, say) -> None:
    from .export import write_glb, write_obj_sequence, write_point_cache

    units = args.mesh_units
    scale = _METERS_PER_UNIT[units]
    if rig is not None:
        from .export.gltf import write_morph_glb
        from .export.rig import fit_rig, write_weights_csv

        fit = fit_rig(rig, mesh, result.frames)
        say(f"rig fit: {len(rig.names)} shapes, {fit.iterations} iterations in {fit.seconds:.2f} s; error against "
            f"the driven frames: RMS {fit.rms_error:.4g} {units}, largest {fit.max_error:.4g} {units}")
        if kind == ".csv" and args.curves == "weights":
            write_weights_csv(out, fit, result.frame_rate)
        elif not _write_fbx_or_curves(out, kind, mesh, result, args, rig, fit, progress, say):
            report = write_morph_glb(out, mesh, rig.deltas, fit.weights, result.frame_rate, target_names=rig.names,
                                     encoding=args.glb_encoding or "quantized", meters_per_unit=scale,
                                     progress=progress)
            say(f"GLB: {report.n_targets} rig targets, {report.file_bytes / 1e6:.2f} MB in {report.seconds:.2f} s")
    elif kind == ".fbx":
        _write_fbx_or_curves(out, kind, mesh, result, args, None, None, progress, say)
    elif kind == ".glb":
        report = write_glb(out, mesh, result.frames, result.frame_rate, targets=args.glb_targets,
                           max_targets=args.glb_max_targets, error_scale=args.glb_error_scale,
                           encoding=args.glb_encoding or "quantized", meters_per_unit=scale, progress=progress)
        chosen = (f"below the take's noise scale {report.error_scale:.4g} {units}" if report.error_scale is not None
                  and args.glb_error_scale is None else "as asked")
        say(f"GLB: {report.n_targets} morph targets ({chosen}), {report.encoding}, {report.file_bytes / 1e6:.2f} MB "
            f"in {report.seconds:.2f} s; error against the exact frames: RMS {report.rms_error:.4g} {units}, "
            f"largest {report.max_error:.4g} {units}")
    elif kind in (".usdc", ".usda"):
        from .export.usd import write_usd

        report = write_usd(out, mesh, result.frames, result.frame_rate, meters_per_unit=scale,
                           up_axis=args.mesh_up_axis, progress=progress)
        say(f"USD: {report.file_bytes / 1e6:.2f} MB in {report.seconds:.2f} s (every frame exact)")
    elif kind == ".npz":
        write_point_cache(out, mesh, result.frames, result.frame_rate)
    elif kind == ".raw":
        from .export.stream import RawFrameWriter

        with RawFrameWriter(out, mesh, len(result.frames), result.frame_rate) as writer:
            writer.write(result.frames)
    else:
        write_obj_sequence(out, mesh, result.frames, suffix="." + (args.frame_format or "obj"))


def _write_preview(path: Path, mesh, result, progress) -> None:
    from .export import contact_sheet, preview_gif, preview_mp4

    suffix = path.suffix.lower()
    if suffix == ".gif":
        preview_gif(path, result.frames, mesh.faces, result.frame_rate, progress=progress)
    elif suffix == ".mp4":
        preview_mp4(path, result.frames, mesh.faces, result.frame_rate, progress=progress)
    else:
        contact_sheet(path, result.frames, mesh.faces, frame_rate=result.frame_rate)


def cmd_view(args) -> int:
    from .export.review import write_review_page
    from .progress import stderr_progress

    glb = Path(args.glb)
    out = Path(args.output) if args.output else glb.with_suffix(".html")
    inputs = [glb, Path(args.take) if args.take else None, Path(args.map) if args.map else None,
              Path(args.mesh) if args.mesh else None]
    _check_output(out, inputs, (".html",))
    if (args.take is None) != (args.map is None):
        raise FaceDriveError("--take and --map: give both (the markers need the take and its map) or neither")
    if args.mesh and args.map is None:
        raise FaceDriveError("--mesh: places the markers of --take and --map; give those too")
    mesh = None
    if args.mesh:
        from .mesh import load_mesh

        mesh = load_mesh(args.mesh)
    with stderr_progress(disable=args.quiet) as bar:
        task = bar.add_task("review page", total=2)
        page = write_review_page(out, glb, take=args.take, marker_map=args.map, neutral_frames=args.neutral_frames,
                                 mesh=mesh,
                                 progress=lambda label, done, total: bar.update(task, description=label,
                                                                               completed=done, total=total))
    if page.residual_rms is not None and not args.quiet:
        _info(f"residual, markers to driven surface points: mean RMS {np.nanmean(page.residual_rms):.4g}, "
              f"largest {np.nanmax(page.residual_rms):.4g} (mesh units)")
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
    from .batch import read_manifest, run_batch
    from .progress import stderr_progress

    takes = read_manifest(args.manifest, args.output)
    with stderr_progress("{task.description}") as bar:
        task = bar.add_task(f"{len(takes)} takes", total=len(takes))

        def done(outcome) -> None:
            state = "skipped (output exists)" if outcome.skipped else "ok" if outcome.ok else "FAILED"
            bar.console.print(f"take {outcome.take.index} {outcome.take.name}: {state}", style=None, highlight=False)
            bar.advance(task)

        outcomes = run_batch(takes, args.output, scheduler=args.scheduler, workers=args.workers, progress=done)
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


def cmd_register(args) -> int:
    from .mesh import load_mesh
    from .motion import read_take, write_marker_map
    from .register import register_markers, render_registration

    mesh_path, motion_path, out = Path(args.mesh), Path(args.motion), Path(args.output)
    landmarks_path = Path(args.landmarks) if args.landmarks else None
    _check_output(out, [mesh_path, motion_path, landmarks_path], (".json", ".csv"))
    if args.preview:
        _check_output(Path(args.preview), [mesh_path, motion_path, landmarks_path, out], (".png", ".pdf", ".svg"))
    mesh = load_mesh(mesh_path)
    take = read_take(motion_path, units=args.units, up_axis=args.up_axis, frame_rate=args.frame_rate)
    landmarks = None
    if landmarks_path is not None:
        from .motion.markers import read_index_file

        names, values = read_index_file(landmarks_path, what="landmarks", names_required=True)
        landmarks = dict(zip(names, values, strict=False))
    stable = [s.strip() for s in args.stable_markers.split(",")] if args.stable_markers else None
    registration = register_markers(mesh, take, landmarks, neutral_frames=args.neutral_frames,
                                    stable_markers=stable, mesh_units=args.mesh_units,
                                    mesh_up_axis=args.mesh_up_axis, nonrigid=not args.rigid, snap=args.snap)
    _info(f"neutral frames {registration.neutral_frames.start}:{registration.neutral_frames.stop}")
    for line in registration.report().splitlines()[:-1]:
        _info(line)
    for warning in registration.warnings:
        _info(f"warning: {warning}")
    write_marker_map(out, registration.mapping)
    print(registration.summary())
    print(f"wrote {out}")
    if args.preview:
        render_registration(args.preview, mesh, registration)
        print(f"wrote {args.preview}")
    return EXIT_OK


def cmd_evaluate(args) -> int:
    from .drivers import driver_names
    from .evaluate import leave_one_out
    from .mesh import load_mesh
    from .motion import read_marker_map, read_take

    methods = driver_names() if args.methods == "all" else [m.strip() for m in args.methods.split(",")]
    known = driver_names()
    for method in methods:
        if method not in known:
            raise FaceDriveError(f"--methods: unknown driver '{method}'; choose from {', '.join(known)} or all")
    mesh = load_mesh(Path(args.mesh))
    take = read_take(Path(args.motion), units=args.units, up_axis=args.up_axis, frame_rate=args.frame_rate)
    mapping = read_marker_map(Path(args.map))
    stable = args.stable_markers
    if stable and stable != "auto":
        stable = [s.strip() for s in stable.split(",")]
    anchors = args.anchors
    if anchors not in ("auto", "none"):
        from .datasets.features import load_feature_file

        anchors = load_feature_file(anchors, mesh.n_vertices)[0]
    print("| method | leave-one-marker-out RMS | worst marker |")
    print("|---|---|---|")
    for i, method in enumerate(methods):
        cv = leave_one_out(mesh, take, mapping, method=method, frame_step=args.frame_step,
                           report=_info if i == 0 else None, mesh_units=args.mesh_units,
                           mesh_up_axis=args.mesh_up_axis, stabilise=not args.no_stabilise, stable_markers=stable,
                           neutral_frames=args.neutral_frames,
                           retarget=None if args.scaling == SCALING_OFF else args.scaling, anchors=anchors)
        worst = int(np.nanargmax(cv.errors))
        print(f"| {method} | {cv.rms:.4f} {args.mesh_units} | {cv.names[worst]} {cv.errors[worst]:.4f} |", flush=True)
    return EXIT_OK


def cmd_demo(args) -> int:
    from .demo import run_demo
    from .errors import non_negative_int

    non_negative_int(args.seed, "--seed")  # before any work
    return run_demo(Path(args.output), seed=args.seed)


# ----------------------------------------------------------------------------- entry point


def command_parser(name: str) -> argparse.ArgumentParser:
    """The parser of one command (``facedrive batch`` reads a manifest's options with ``animate``'s)."""
    parser = build_parser()
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            return action.choices[name]
    raise KeyError(name)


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

    from .animate import OUTPUT_KINDS
    from .export.gltf import GLB_ENCODINGS, GLB_MAX_TARGETS

    kinds = "; ".join(f"{'a folder' if k == 'folder' else 'OUT' + k}: {v}" for k, v in OUTPUT_KINDS.items())
    from .animate import REGIONS_AUTO, STABLE_AUTO
    from .motion import DEFAULT_STABLE_MARKERS, SCALINGS
    from .motion.auto import NEUTRAL_AUTO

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
    g.add_argument("--glb-error-scale", type=float, default=None, metavar="D",
                   help="RMS error in mesh units the chosen modes must reach (default: the take's own noise scale, "
                        "the RMS of its temporally white modes)")
    g.add_argument("--glb-encoding", choices=GLB_ENCODINGS, default=None,
                   help=f"vertex data: {GLB_ENCODINGS[0]} (KHR_mesh_quantization, Blender 3.4 and three.js read it), "
                        f"{GLB_ENCODINGS[1]} (every glTF reader) or {GLB_ENCODINGS[2]} (quantized and "
                        f"EXT_meshopt_compression: smaller, for the web; three.js reads it, Blender 3.4 cannot; "
                        f"needs pip install meshopt) (default {GLB_ENCODINGS[0]})")
    g.add_argument("--rig", metavar="RIG.npz", help="fit the user's blendshape rig (names (K,), deltas (K, N, 3)) with "
                   "weights in [0, 1]: OUT.glb and OUT.fbx get the rig's named shapes and weight curves, OUT.csv "
                   "the weights")
    g.add_argument("--curves", choices=CURVES_LAYOUTS, default=CURVES_LAYOUTS[0],
                   help="layout of a rig's OUT.csv: weights (frame, time_s, one column a shape) or livelink (Live "
                        "Link Face's Timecode, BlendShapeCount, ARKit's 52 curves, head and eye columns; "
                        "ARKit-style shape names map by themselves) (default weights)")
    g.add_argument("--curves-map", metavar="JSON", help="for --curves livelink: a JSON object rig shape name -> "
                   "ARKit name (null leaves a shape out), over the automatic mapping")
    g.add_argument("--blender", metavar="PATH", help="Blender executable for OUT.fbx (default: blender on PATH; "
                   "Debian: apt-get install blender python3-numpy)")
    g = _motion_file_options(p)
    g.add_argument("--max-gap", type=int, default=15, help="report gaps of a marker longer than this many frames (default 15)")
    g.add_argument("--empty-frames", choices=["hold", "error"], default="hold",
                   help="frames that cannot be solved: hold the nearest solved frame and report them, or refuse (default hold)")
    g = p.add_argument_group("processing")
    g.add_argument("--no-stabilise", action="store_true", help="do not remove the rigid head motion")
    g.add_argument("--stable-markers", metavar="auto|A,B,C",
                   help=f"markers on rigid parts of the head (default: {', '.join(DEFAULT_STABLE_MARKERS)} where "
                        f"present, else {STABLE_AUTO}: the most rigid subset of the take)")
    g.add_argument("--neutral-frames", default=NEUTRAL_AUTO, metavar="auto|A:B",
                   help=f"the actor's neutral frames (default {NEUTRAL_AUTO}: the window closest to the median pose)")
    g.add_argument("--scaling", choices=[*SCALINGS, SCALING_OFF], default="global",
                   help=f"retarget displacements with global, per-region or no scaling; '{SCALING_OFF}' uses the "
                        "marker positions as they are (they must sit on the mesh) (default global)")
    g.add_argument("--regions", metavar=f"{REGIONS_AUTO}|FILE",
                   help=f"regions for --scaling region: {REGIONS_AUTO} (default: groups of the marker layout) or a "
                        "JSON object region -> marker names")
    g.add_argument("--no-align", action="store_true", help="assume the take and the mesh share their axes")
    g.add_argument("--repose", action="store_true", help="put the head motion back on the driven meshes")
    from .drivers import driver_names

    _driver_options(p, methods=[*solve.METHODS, *driver_names()])
    p.set_defaults(func=cmd_animate)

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
                        "chin), JSON or name,index CSV; without it an automatic mode is tried")
    p.add_argument("--neutral-frames", default=NEUTRAL_AUTO, metavar="auto|A:B",
                   help=f"the actor's neutral frames (default {NEUTRAL_AUTO}: closest to the median pose)")
    p.add_argument("--stable-markers", metavar="A,B,C", help="markers for stabilisation (default: the most rigid)")
    p.add_argument("--snap", choices=SNAPS, default=SNAPS[0],
                   help=f"bind markers to surface points or to vertices (default {SNAPS[0]})")
    p.add_argument("--rigid", action="store_true", help="skip the non-rigid refinement after the similarity ICP")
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
    p.add_argument("--methods", default="sslpa-ltsa", metavar="A,B|all",
                   help="make_driver names, comma-separated, or all (default sslpa-ltsa)")
    p.add_argument("--frame-step", type=int, default=10, help="use every N-th frame (default 10)")
    p.add_argument("--neutral-frames", default=NEUTRAL_AUTO, metavar="auto|A:B", help="as for animate (default auto)")
    p.add_argument("--stable-markers", metavar="auto|A,B,C", help="as for animate")
    p.add_argument("--no-stabilise", action="store_true", help="as for animate")
    p.add_argument("--scaling", choices=[*SCALINGS, SCALING_OFF], default="global", help="as for animate")
    p.add_argument("--anchors", default="auto", metavar="auto|none|FILE", help="as for animate (default auto)")
    _motion_file_options(p)
    p.set_defaults(func=cmd_evaluate)

    p = sub.add_parser("batch", help="drive many takes on Dask distributed (a manifest of takes)",
                       description="Drive every take of MANIFEST (JSON {\"takes\": [...]} or CSV: take, mesh, map, "
                                   "output and any animate option by its long name) into OUTDIR. Takes sharing a "
                                   "mesh, map and options share one driver, built once and sent to each worker once; "
                                   "one task per take; a failed take is reported and the others go on; a rerun skips "
                                   "takes whose output exists. Exit code 2 (or 1 on an internal error) if any failed.")
    p.add_argument("manifest", metavar="MANIFEST", help="the takes: .json or .csv")
    p.add_argument("-o", "--output", required=True, metavar="OUTDIR", help="folder of the outputs (created if absent)")
    p.add_argument("--scheduler", metavar="ADDRESS", default=None,
                   help="a running Dask scheduler, e.g. tcp://host:8786 (default: a local cluster on this machine)")
    from .batch import DEFAULT_WORKERS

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
    p.add_argument("--neutral-frames", default="auto", metavar="A:B|auto",
                   help="the actor's neutral frames, as given to animate (default auto, as animate's)")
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
