"""Real captures on real heads: the animface jaw take on the ICT head and the MakeHuman head.

For each head: register the take's 41 markers from six landmarks (benchmarks/data/
landmarks_<head>.json, picked once on each mesh by looking), then drive the whole take and
measure

* marker-to-surface distance of the registration;
* static-region drift: RMS and largest motion of the vertices geodesically farther than the
  auto anchors' radius from every marker (the back of the head and the neck, which must not
  move in a stabilised take), with auto anchors and without, for ``--drift-methods``;
* triangle flips: driven triangles whose normal turns more than 90 degrees from rest;
* frames/s of the drive, set-up separate (absolute times are noisy on a shared machine:
  compare within one run);
* leave-one-marker-out RMS of every method (every ``--frame-step``-th frame), vertex
  markers (``snap="vertex"``) against surface-point markers.

Writes docs/real-captures.md's tables to stdout (markdown) and pictures to docs/img/.
The take is CC BY-SA and read from ../shared; the script stops with a message without it.

    nice -n 10 python benchmarks/bench_real_captures.py [--frame-step 20] [--methods a,b]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared" / "data"
TAKE = SHARED / "animface" / "jaw.c3d"
MAKEHUMAN = SHARED / "makehuman" / "head_neutral.obj"


def _heads():
    from facedrive.datasets import load_face_model
    from facedrive.mesh import load_mesh

    return {"ict": load_face_model().mesh(), "makehuman": load_mesh(MAKEHUMAN)}


def _flips(rest, frames, triangles):
    def normals(x):
        p = x[..., triangles, :]
        return np.cross(p[..., 1, :] - p[..., 0, :], p[..., 2, :] - p[..., 0, :])

    n0 = normals(rest)
    n = normals(frames)
    return int(((n * n0).sum(-1) < 0).any(axis=0).sum())


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frame-step", type=int, default=20, help="leave-one-out: every N-th frame (default 20)")
    parser.add_argument("--methods", default=None, help="leave-one-out: make_driver names (default: all)")
    parser.add_argument("--kinds", default="vertex,surface", help="leave-one-out marker kinds (default both)")
    parser.add_argument("--drift-methods", default="sslpa-ltsa,sslpa-lle,laplacian",
                        help="drive the whole take with these, anchors auto and none (default %(default)s)")
    parser.add_argument("--heads", default="ict,makehuman", help="heads to measure (default %(default)s)")
    parser.add_argument("--pictures", default=str(ROOT / "docs" / "img"))
    args = parser.parse_args(argv)
    if not TAKE.exists() or not MAKEHUMAN.exists():
        print(f"needs {TAKE} and {MAKEHUMAN} (../shared); stopping", file=sys.stderr)
        return 1
    from facedrive.animate import animate_take
    from facedrive.drivers import driver_names
    from facedrive.evaluate import leave_one_out
    from facedrive.export import contact_sheet
    from facedrive.motion import read_take
    from facedrive.geodesic import heat_distance
    from facedrive.register import register_markers, render_registration

    methods = driver_names() if args.methods is None else [m for m in args.methods.split(",") if m]
    kinds = args.kinds.split(",")
    take = read_take(TAKE)
    pictures = Path(args.pictures)
    reg_rows, drift_rows, cv_rows = [], [], []
    heads = args.heads.split(",")
    for head, mesh in _heads().items():
        if head not in heads:
            continue
        landmarks = json.loads((ROOT / "benchmarks" / "data" / f"landmarks_{head}.json").read_text())
        t0 = time.perf_counter()
        surface = register_markers(mesh, take, landmarks)
        t_register = time.perf_counter() - t0
        vertex = register_markers(mesh, take, landmarks, snap="vertex")
        rigid = register_markers(mesh, take, landmarks, nonrigid=False)
        render_registration(pictures / f"registered-{head}.png", mesh, surface)
        reg_rows.append((head, surface.distance.mean(), surface.distance.max(), rigid.distance.mean(),
                         rigid.distance.max(), np.linalg.norm(vertex.points - vertex.aligned, axis=1).mean(),
                         surface.landmark_error.mean(), t_register))
        print(f"  {reg_rows[-1]}", file=sys.stderr, flush=True)
        marker_vertices = np.unique(list(vertex.mapping.values()))
        # the static region: farther (geodesically) than auto anchors' radius from every marker
        distance = heat_distance(mesh.vertices, mesh.triangles(), marker_vertices)
        for method in [m for m in args.drift_methods.split(",") if m]:
            for anchors in ("auto", "none"):
                result = animate_take(mesh, take, vertex.mapping, anchors=anchors, method=method)
                if anchors == "auto":
                    radius = float(result.choices[-1].split("farther than ")[1].split(" ")[0])
                    static = np.flatnonzero(distance > radius)
                moved = np.sqrt(((result.frames[:, static] - mesh.vertices[static]) ** 2).sum(-1))
                drift_rows.append((head, method, anchors, float(np.sqrt((moved**2).mean())), float(moved.max()),
                                   _flips(mesh.vertices, result.frames[::10], mesh.triangles()),
                                   result.timings["setup"], result.timings["frames_per_second"],
                                   len(result.anchors)))
                print(f"  {drift_rows[-1]}", file=sys.stderr, flush=True)
                if head == "makehuman" and anchors == "auto" and method == "sslpa-ltsa":
                    contact_sheet(pictures / "driven-makehuman.png", result.frames, mesh.faces, n=12,
                                  frame_rate=result.frame_rate)
                del result
        for method in methods:
            for kind in kinds:
                reg = vertex if kind == "vertex" else surface
                cv = leave_one_out(mesh, take, reg.mapping, method=method, frame_step=args.frame_step)
                cv_rows.append((head, method, kind, cv.rms))
                print(f"  {head} {method} {kind}: {cv.rms:.4f}", file=sys.stderr, flush=True)
    print("| head | marker-surface mean / max (cm) | without the non-rigid step | vertex snap mean (cm) "
          "| landmarks off their vertex (cm) | register (s) |")
    print("|---|---|---|---|---|---|")
    for r in reg_rows:
        print(f"| {r[0]} | {r[1]:.3f} / {r[2]:.3f} | {r[3]:.3f} / {r[4]:.3f} | {r[5]:.3f} | {r[6]:.3f} | {r[7]:.2f} |")
    print()
    print("| head | method | anchors | static drift RMS / max (cm) | flipped triangles | set-up (s) | frames/s "
          "| anchors |")
    print("|---|---|---|---|---|---|---|---|")
    for r in drift_rows:
        print(f"| {r[0]} | {r[1]} | {r[2]} | {r[3]:.4f} / {r[4]:.3f} | {r[5]} | {r[6]:.2f} | {r[7]:.0f} | {r[8]} |")
    print()
    print("| head | method | " + " | ".join(f"{k} markers (cm)" for k in kinds) + " |")
    print("|---|---|" + "---|" * len(kinds))
    table = {(h, m, k): v for h, m, k, v in cv_rows}
    for head in heads:
        for method in methods:
            print(f"| {head} | {method} | " + " | ".join(f"{table[(head, method, k)]:.4f}" for k in kinds) + " |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
