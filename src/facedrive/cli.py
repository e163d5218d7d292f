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


def _check_output(out: Path, inputs: list[Path], suffixes: tuple[str, ...] | None = None) -> None:
    """Refuse an output that would overwrite an input, lacks a folder or has a wrong suffix."""
    for p in inputs:
        if p is None:
            continue
        # samefile also catches a hard link or a second path to the same file
        if out.resolve() == p.resolve() or (out.exists() and p.exists() and os.path.samefile(out, p)):
            raise FaceDriveError(f"-o {out}: the output path is the same file as the input {p}; refusing to overwrite it")
    if suffixes is not None and out.suffix.lower() not in suffixes:
        raise FaceDriveError(f"-o {out}: unknown output format '{out.suffix or '(none)'}'; use one of {', '.join(suffixes)}")
    parent = out.parent if str(out.parent) else Path(".")
    if not parent.is_dir():
        raise FaceDriveError(f"-o {out}: the folder {parent} does not exist")


def load_positions(path: Path, n_markers: int) -> np.ndarray:
    """Read a positions file: CSV (m rows ``x,y,z``, an optional header) or NPY of shape (m, 3).

    Raises
    ------
    FaceDriveError
        On a missing or unreadable file, a wrong row count or non-finite values.
    """
    path = Path(path)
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


def _driver_kwargs(args, n_vertices: int) -> dict:
    from .animate import ANCHORS_AUTO, ANCHORS_NONE

    kw = dict(method=args.method, beta=args.beta, patches=args.patches, k=args.k, dim=args.dim,
              formulation=args.formulation, solver=args.solver,
              unlabelled="keep" if args.keep_unlabelled else solve.DEFAULT_UNLABELLED)
    if args.anchors in (ANCHORS_AUTO, ANCHORS_NONE):
        kw["anchors"] = args.anchors
    elif args.anchors:
        from .datasets.features import load_feature_file

        kw["anchors"] = load_feature_file(args.anchors, n_vertices)[0]
    return kw


# ----------------------------------------------------------------------------- commands


def cmd_drive(args) -> int:
    from .datasets.features import load_feature_file
    from .mesh import MESH_SUFFIXES, load_mesh, save_mesh
    from .solve import FaceDriver, rms

    source_path = Path(args.source)
    out = Path(args.output)
    inputs = [source_path, Path(args.markers), Path(args.positions) if args.positions else None,
              Path(args.target) if args.target else None, Path(args.anchors) if args.anchors else None]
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
    driver = FaceDriver(source, markers, **_driver_kwargs(args, source.n_vertices))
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
    suffix = out.suffix.lower()
    if suffix in (".glb", ".npz"):
        return suffix
    if suffix == "" or out.is_dir():
        return "folder"
    raise FaceDriveError(f"-o {out}: unknown output '{suffix}'; use OUT.glb, OUT.npz or a folder for per-frame files")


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
    from .animate import ANCHORS_AUTO, ANCHORS_NONE, REGIONS_AUTO, STABLE_AUTO, animate_take
    from .mesh import load_mesh
    from .motion import read_marker_map, read_take
    from .progress import stderr_progress

    mesh_path, motion_path, map_path, out = Path(args.mesh), Path(args.motion), Path(args.map), Path(args.output)
    kind = _output_kind(out)
    anchors_file = Path(args.anchors) if args.anchors not in (None, ANCHORS_AUTO, ANCHORS_NONE) else None
    _check_output(out, [mesh_path, motion_path, map_path, anchors_file])
    if kind == "folder" and out.exists() and any(out.iterdir()):
        if not all(p.name.startswith("frame_") for p in out.iterdir()):
            raise FaceDriveError(f"-o {out}: the folder holds files other than frames; refusing to replace it")
    if args.preview:
        preview = Path(args.preview)
        _check_output(preview, [mesh_path, motion_path, map_path, out], (".gif", ".png"))
    mesh = load_mesh(mesh_path)
    take = read_take(motion_path, units=args.units, up_axis=args.up_axis, frame_rate=args.frame_rate)
    mapping = read_marker_map(map_path)
    stable = args.stable_markers
    if stable and stable != STABLE_AUTO:
        stable = [s.strip() for s in stable.split(",")]
    regions = args.regions if args.regions in (None, REGIONS_AUTO) else _read_regions(Path(args.regions))
    if regions is not None and args.scaling != "region":
        raise FaceDriveError(f"--regions: only used with --scaling region, not {args.scaling}")
    params = _driver_kwargs(args, mesh.n_vertices)
    if not args.method.startswith(("sslpa", "ltsa", "lle")):  # a baseline: the SSLPA options do not apply
        params = {"method": args.method, "anchors": params.get("anchors")}
    progress = stderr_progress(f"driving {take.n_frames} frames")
    with progress as bar:
        task = bar.add_task("drive", total=take.n_frames)
        result = animate_take(
            mesh, take, mapping, mesh_units=args.mesh_units, mesh_up_axis=args.mesh_up_axis,
            stabilise=not args.no_stabilise, stable_markers=stable, neutral_frames=args.neutral_frames,
            retarget=None if args.scaling == SCALING_OFF else args.scaling, regions=regions, align=not args.no_align,
            repose_head=args.repose, max_gap_frames=args.max_gap, empty_frames=args.empty_frames,
            progress=lambda done, total: bar.update(task, completed=done, total=total), report=_info,
            **params)
    if not result.gaps.ok:
        _info(f"gaps in {motion_path}: {result.gaps}")
    if len(result.held_frames):
        _info(f"{len(result.held_frames)} frames could not be solved and hold the nearest solved frame: "
              f"{_frame_list(result.held_frames)}")
    _write_animation(out, kind, mesh, result, args)
    if args.preview:
        _write_preview(Path(args.preview), mesh, result)
        print(f"wrote {args.preview}")
    t = result.timings
    print(f"wrote {out} ({take.n_frames} frames at {result.frame_rate:g} fps, {len(result.markers)} markers)")
    print(f"set-up {t['setup']:.2f} s, driving {t['drive']:.2f} s: {t['frames_per_second']:.0f} frames/s")
    return EXIT_OK


def _frame_list(frames, limit: int = 10) -> str:
    shown = ", ".join(str(int(f)) for f in frames[:limit])
    return shown + (f" and {len(frames) - limit} more" if len(frames) > limit else "")


def _write_animation(out: Path, kind: str, mesh, result, args) -> None:
    import warnings

    from .export import write_glb, write_obj_sequence, write_point_cache

    if kind == ".glb":
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            report = _write_glb(out, mesh, result, args, write_glb)
        for w in caught:
            _info(f"warning: {w.message}")
        _info(f"GLB: {report.n_targets} morph targets, largest reconstruction error {report.max_error:.4g} "
              f"{args.mesh_units} (tolerance {report.tolerance:.4g})")
    elif kind == ".npz":
        write_point_cache(out, mesh, result.frames, result.frame_rate)
    else:
        write_obj_sequence(out, mesh, result.frames, suffix="." + (args.frame_format or "obj"))


def _write_glb(out: Path, mesh, result, args, write_glb):
    tolerance = args.glb_tolerance
    if tolerance is None:  # relative to the head's size, so the default means the same in any unit
        tolerance = 1e-3 * float(np.linalg.norm(np.ptp(mesh.vertices, axis=0)))
    return write_glb(out, mesh, result.frames, result.frame_rate, tolerance=tolerance,
                     max_targets=args.glb_max_targets,
                     meters_per_unit={"mm": 0.001, "cm": 0.01, "m": 1.0}[args.mesh_units])


def _write_preview(path: Path, mesh, result) -> None:
    from .export import contact_sheet, preview_gif

    faces = mesh.triangles()
    if path.suffix.lower() == ".gif":
        preview_gif(path, result.frames, faces, result.frame_rate)
    else:
        contact_sheet(path, result.frames, faces, frame_rate=result.frame_rate)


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

    return run_demo(Path(args.output), seed=args.seed)


# ----------------------------------------------------------------------------- entry point


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="facedrive",
        description="Drive a neutral 3D face mesh from sparse motion data by semi-supervised local patch alignment.",
    )
    from . import __version__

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
    p.add_argument("-o", "--output", required=True, metavar="OUT", help="output mesh (.obj, .ply, .off, .stl, .vtk)")
    _driver_options(p)
    p.set_defaults(func=cmd_drive)

    p = sub.add_parser("demo", help="drive the bundled head with a bundled expression and compare methods",
                       description="Drive the bundled ICT neutral head with motion data from a bundled expression; "
                                   "writes source, results and truth meshes and a summary to DIR.")
    p.add_argument("-o", "--output", default="facedrive-demo", metavar="DIR", help="output folder (default: facedrive-demo)")
    p.add_argument("--seed", type=int, default=0, help="seed of the face pair and the random markers (default: 0)")
    p.set_defaults(func=cmd_demo)

    from .animate import REGIONS_AUTO, STABLE_AUTO
    from .motion import DEFAULT_STABLE_MARKERS, SCALINGS
    from .motion.auto import NEUTRAL_AUTO

    p = sub.add_parser("animate", help="drive a mesh with a whole motion-capture take",
                       description="Drive MESH with the markers of MOTION (C3D, TRC, CSV, NPY/NPZ): stabilise the head, "
                                   "retarget the actor's displacements onto the mesh, factor once, drive every frame "
                                   "(missing markers solved per frame), write OUT.glb, OUT.npz or a folder of frames.")
    p.add_argument("mesh", metavar="MESH", help="neutral mesh to animate (.obj, .ply, ...)")
    p.add_argument("motion", metavar="MOTION", help="motion file: .c3d, .trc, .csv, .npy or .npz")
    p.add_argument("--map", required=True, metavar="MAP", help="marker name -> mesh vertex index (JSON or CSV)")
    p.add_argument("-o", "--output", required=True, metavar="OUT",
                   help="OUT.glb (animated glTF), OUT.npz (point cache) or a folder (one file per frame)")
    p.add_argument("--frame-format", choices=["obj", "ply"], default=None, help="per-frame files in a folder (default obj)")
    p.add_argument("--preview", metavar="FILE", help="also render a preview: .gif (animated) or .png (contact sheet)")
    g = p.add_argument_group("motion file")
    g.add_argument("--units", choices=["mm", "cm", "m"], help="units of the motion file (when it does not say)")
    g.add_argument("--up-axis", choices=["y", "z"], help="up axis of the motion file (when it does not say)")
    g.add_argument("--frame-rate", type=float, help="frames per second (when the file does not say)")
    g.add_argument("--mesh-units", choices=["mm", "cm", "m"], default="cm", help="units of MESH (default cm)")
    g.add_argument("--mesh-up-axis", choices=["y", "z"], default="y", help="up axis of MESH (default y)")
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
    g.add_argument("--glb-tolerance", type=float, default=None,
                   help="largest GLB reconstruction error in mesh units (default: 0.1%% of the mesh's bounding-box "
                        "diagonal, 0.04 cm on the ICT head)")
    g.add_argument("--glb-max-targets", type=int, default=256,
                   help="most morph targets in the GLB (default 256; 3 x markers + 1 is always exact)")
    from .drivers import driver_names

    _driver_options(p, methods=[*solve.METHODS, *driver_names()])
    p.set_defaults(func=cmd_animate)

    from .motion.io import UNITS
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
    g = p.add_argument_group("motion file")
    g.add_argument("--units", choices=list(UNITS), help="units of the motion file (when it does not say)")
    g.add_argument("--up-axis", choices=["y", "z"], help="up axis of the motion file (when it does not say)")
    g.add_argument("--frame-rate", type=float, help="frames per second (when the file does not say)")
    g.add_argument("--mesh-units", choices=list(UNITS), default="cm", help="units of MESH (default cm)")
    g.add_argument("--mesh-up-axis", choices=["y", "z"], default="y", help="up axis of MESH (default y)")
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
    g = p.add_argument_group("motion file")
    g.add_argument("--units", choices=list(UNITS), help="units of the motion file (when it does not say)")
    g.add_argument("--up-axis", choices=["y", "z"], help="up axis of the motion file (when it does not say)")
    g.add_argument("--frame-rate", type=float, help="frames per second (when the file does not say)")
    g.add_argument("--mesh-units", choices=list(UNITS), default="cm", help="units of MESH (default cm)")
    g.add_argument("--mesh-up-axis", choices=["y", "z"], default="y", help="up axis of MESH (default y)")
    p.set_defaults(func=cmd_evaluate)

    from .bench.cli import register as register_bench

    register_bench(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except FaceDriveError as exc:
        _err(str(exc))
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        _err("interrupted")
        return 130
    except Exception as exc:  # an internal error: one line, the traceback only on request
        if os.environ.get("FACEDRIVE_DEBUG"):
            raise
        _err(f"internal error: {exc.__class__.__name__}: {exc} (set FACEDRIVE_DEBUG=1 for the traceback)")
        return EXIT_INTERNAL


if __name__ == "__main__":
    sys.exit(main())
