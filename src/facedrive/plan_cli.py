"""``facedrive plan-markers``: a planned marker layout written as a marker map.

Kept free of heavy imports: :func:`register` runs whenever the ``facedrive`` parser is built.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

__all__ = ["register", "cmd_plan_markers"]

_PREVIEW_RADIUS = 0.006  # marker dots in the preview, relative to the bounding-box diagonal


def register(subparsers) -> None:
    """Add the ``plan-markers`` command to the ``facedrive`` subparsers.

    Parameters
    ----------
    subparsers : argparse._SubParsersAction

    Examples
    --------
    >>> import argparse
    >>> parser = argparse.ArgumentParser(prog="facedrive")
    >>> register(parser.add_subparsers(dest="command"))
    >>> parser.parse_args(["plan-markers", "head.obj", "--count", "60", "-o", "layout.json"]).count
    60
    """
    from .cli_options import method_option

    p = subparsers.add_parser(
        "plan-markers", help="plan where the markers go on a face (from example deformations or geometry)",
        description="Choose --count marker vertices on MESH that minimise the driven reconstruction error over "
                    "example deformations (--training), or over smooth random deformations without them, and write "
                    "them as a JSON marker map name -> vertex index (readable by --markers and --map).")
    p.add_argument("mesh", metavar="MESH", help="neutral mesh (.obj, .ply, ...)")
    p.add_argument("--count", type=int, required=True, metavar="M", help="markers in the layout (--keep included)")
    p.add_argument("--training", metavar="FILE.npz|DIR",
                   help="example displacements: an NPZ holding one (T, N, 3) array, or a folder of OBJ/PLY meshes in "
                        "MESH's vertex order (displacement = mesh - MESH)")
    p.add_argument("--exclude", metavar="FILE", help="vertices never to choose (same formats as --markers)")
    p.add_argument("--keep", metavar="FILE", help="vertices that must be in the layout (same formats as --markers; "
                                                  "their names are kept)")
    method_option(p, aliases=("--driver",))  # the driver whose error is minimised
    p.add_argument("--seed", type=int, default=0, help="seed of the geometry-only plan's random fields (default: 0)")
    p.add_argument("-o", "--output", required=True, metavar="LAYOUT.json", help="the layout, a JSON marker map")
    p.add_argument("--preview", metavar="PNG", help="also render the layout on the head, front and side")
    p.set_defaults(func=cmd_plan_markers)


def cmd_plan_markers(args) -> int:
    """Plan the layout, write it, print the file(s) written to stdout."""
    from .pipeline import check_output as _check_output
    from .datasets.features import load_feature_file
    from .errors import FaceDriveError, positive_int
    from .mesh import load_mesh
    from .motion import write_marker_map
    from .planning import plan_markers
    from .prior import load_training
    from .progress import stderr_progress

    out = Path(args.output)
    preview = Path(args.preview) if args.preview else None
    inputs = [Path(args.mesh)] + [Path(x) for x in (args.training, args.exclude, args.keep) if x]
    _check_output(out, inputs, (".json",))
    if preview is not None:
        _check_output(preview, inputs + [out], (".png",))
    count = positive_int(args.count, "--count")
    mesh = load_mesh(args.mesh)
    training = load_training(args.training, mesh) if args.training else None
    exclude = load_feature_file(args.exclude, mesh.n_vertices)[0] if args.exclude else None
    keep, keep_names = load_feature_file(args.keep, mesh.n_vertices) if args.keep else (None, None)
    start = time.perf_counter()
    with stderr_progress() as bar:
        task = bar.add_task("planning markers", total=count)
        plan = plan_markers(mesh, count, training=training, driver=args.method, exclude=exclude, keep=keep,
                            seed=args.seed, progress=lambda done, total: bar.update(task, completed=done))
    n_keep = 0 if keep is None else len(keep)
    names = list(keep_names) if keep_names else [f"keep_{i:03d}" for i in range(n_keep)]
    names += [f"marker_{i:03d}" for i in range(len(plan) - n_keep)]
    if len(set(names)) != len(names):
        raise FaceDriveError(f"--keep {args.keep}: a name of the form marker_NNN clashes with a planned marker")
    write_marker_map(out, dict(zip(names, (int(v) for v in plan), strict=True)))
    print(f"planned {len(plan)} markers ({n_keep} kept) for {args.method} in {time.perf_counter() - start:.1f} s, "
          + ("from {} training shapes".format(len(training)) if training is not None else "geometry only"),
          file=sys.stderr)
    print(f"wrote {out}")
    if preview is not None:
        _write_preview(preview, mesh, plan)
        print(f"wrote {preview}")
    return 0


def _write_preview(path: Path, mesh, plan) -> None:
    """Front and side views with the planned vertices painted as dots."""
    import numpy as np
    from scipy.spatial import cKDTree

    from .bench.plots import new_figure, save_figure
    from .export import render_mesh

    size = float(np.linalg.norm(np.ptp(mesh.vertices, axis=0)))
    distance, _ = cKDTree(mesh.vertices[plan]).query(mesh.vertices)
    dots = (distance < _PREVIEW_RADIUS * size).astype(np.float64)
    figure = new_figure(8.0, 4.2)
    for i, view in enumerate(("front", "left")):
        ax = figure.add_subplot(1, 2, i + 1)
        render_mesh(mesh, values=dots, view=view, cmap="Reds", vmin=-0.15, vmax=1.0, ax=ax)
        ax.set_title(f"{len(plan)} markers, {'front' if view == 'front' else 'side'}")
    save_figure(figure, path)
