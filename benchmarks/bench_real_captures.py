"""Real captures on real heads: the animface jaw take on the ICT head and the MakeHuman head.

For each head: register the take's 41 markers from six landmarks (benchmarks/data/
landmarks_<head>.json, picked once on each mesh by looking), then drive the whole take and
measure

* marker-to-surface distance of the registration;
* static-region drift: RMS motion of the vertices geodesically far from every marker (the
  back of the head and the neck, which must not move in a stabilised take), with auto
  anchors and without;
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
    parser.add_argument("--frame-step", type=int, default=20)
    parser.add_argument("--methods", default=None, help="comma-separated make_driver names (default: all)")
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
    from facedrive.register import _heat_distance, register_markers, render_registration

    methods = args.methods.split(",") if args.methods else driver_names()
    take = read_take(TAKE)
    pictures = Path(args.pictures)
    rows, cv_rows = [], []
    for head, mesh in _heads().items():
        landmarks = json.loads((ROOT / "benchmarks" / "data" / f"landmarks_{head}.json").read_text())
        t0 = time.perf_counter()
        surface = register_markers(mesh, take, landmarks)
        t_register = time.perf_counter() - t0
        vertex = register_markers(mesh, take, landmarks, snap="vertex")
        render_registration(pictures / f"registered-{head}.png", mesh, surface)
        marker_vertices = np.unique(vertex.mapping and list(vertex.mapping.values()))
        distance = _heat_distance(mesh.vertices, mesh.triangles(), marker_vertices)
        spacing = float(np.median(np.sort(np.linalg.norm(
            surface.points[:, None] - surface.points[None], axis=-1), axis=1)[:, 1]))
        static = np.flatnonzero(distance > 2.5 * spacing)
        for anchors in ("auto", "none"):
            result = animate_take(mesh, take, vertex.mapping, anchors=anchors)
            drift = np.sqrt(((result.frames[:, static] - mesh.vertices[static]) ** 2).sum(-1).mean())
            rows.append((head, anchors, surface.distance.mean(), surface.distance.max(),
                         np.linalg.norm(vertex.points - vertex.aligned, axis=1).mean(), float(drift),
                         _flips(mesh.vertices, result.frames[::10], mesh.triangles()), result.timings["setup"],
                         result.timings["frames_per_second"], t_register, len(result.anchors)))
            if head == "makehuman" and anchors == "auto":
                contact_sheet(pictures / "driven-makehuman.png", result.frames, mesh.faces, n=12,
                              frame_rate=result.frame_rate)
        for method in methods:
            for kind, reg in (("vertex", vertex), ("surface", surface)):
                cv = leave_one_out(mesh, take, reg.mapping, method=method, frame_step=args.frame_step)
                cv_rows.append((head, method, kind, cv.rms))
                print(f"  {head} {method} {kind}: {cv.rms:.4f}", file=sys.stderr, flush=True)
    print("| head | anchors | marker-surface mean / max (cm) | vertex snap mean (cm) | static drift RMS (cm) "
          "| flipped triangles | set-up (s) | frames/s | register (s) | anchors |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r[0]} | {r[1]} | {r[2]:.3f} / {r[3]:.3f} | {r[4]:.3f} | {r[5]:.4f} | {r[6]} | {r[7]:.2f} | "
              f"{r[8]:.0f} | {r[9]:.2f} | {r[10]} |")
    print()
    print("| head | method | vertex markers (cm) | surface-point markers (cm) |")
    print("|---|---|---|---|")
    table = {(h, m, k): v for h, m, k, v in cv_rows}
    for head in ("ict", "makehuman"):
        for method in methods:
            print(f"| {head} | {method} | {table[(head, method, 'vertex')]:.4f} | "
                  f"{table[(head, method, 'surface')]:.4f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
