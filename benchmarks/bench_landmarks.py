"""Landmark detection (facedrive.landmarks.find_landmarks) on every head we can make.

Heads: the ICT skin and several of its identities (same topology, other shapes), the
MakeHuman head (../shared/data/makehuman, skipped when absent), ICT heads and identities
remeshed by libigl at five densities (``igl.decimate``: other vertices, other triangles;
``igl.upsample``: denser), with the eye and mouth holes closed (a fan over each loop but
the neck's), in mm, cm and m, Y and Z up (a quarter turn about X), one mirrored and one
turned by an arbitrary rotation. (No isotropic remesher here: ``datasets.remesh`` only
closes holes, and libigl's Python bindings have none.)

Truth: ``benchmarks/data/landmarks_ict.json`` / ``landmarks_makehuman.json`` (the project's
landmark vertices: marker name -> vertex, mapped to the six names). A remeshed head's truth
is the nearest vertex to the true position. Errors are reported in cm whatever the head's
units. Target (issue 19): 0.5 cm mean and 1.0 cm max on each head.

    PYTHONPATH=src python benchmarks/bench_landmarks.py [--identities 4] [--markdown]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from facedrive.datasets import load_face_model
from facedrive.datasets.remesh import close_holes
from facedrive.landmarks import LANDMARK_NAMES, find_landmarks
from facedrive.mesh import Mesh, load_mesh

DATA = Path(__file__).parent / "data"
MAKEHUMAN = Path(__file__).resolve().parents[2] / "shared" / "data" / "makehuman" / "head_neutral.obj"
TRUE_POINTS: dict = {}  # remeshed head -> landmark -> its true point (the source mesh's landmark vertex)

#: the project's landmark files name the take's markers; these are the six landmarks they stand for
MARKER_LANDMARK = {"NoseHead": "nose_tip", "Chin": "chin", "Mouth_Lend": "mouth_left", "Mouth_Rend": "mouth_right",
                   "Leye_Outside": "eye_outer_left", "Reye_Outside": "eye_outer_right"}


def truth_file(name: str) -> dict:
    """The project's landmark file ``benchmarks/data/landmarks_<name>.json`` as landmark -> vertex."""
    marker_vertex = json.loads((DATA / f"landmarks_{name}.json").read_text())
    return {MARKER_LANDMARK[marker]: int(v) for marker, v in marker_vertex.items()}


def heads(identities: int, levels=(8000, 5000, 4000, 3000, 2000), remeshed_identities: int = 2):
    """(name, mesh, truth vertex per landmark, cm per mesh unit) for every test head.

    ``identities`` ICT identities (seeded), each of ``levels`` (igl.decimate targets) on the
    ICT head and on ``remeshed_identities`` identities, the MakeHuman head (as it is, in mm
    Z up, decimated), closed eyes and mouth in cm, m and mm, Y and Z up, a mirrored head
    (its subject's left is the original's right) and a turned one.
    """
    import igl

    model = load_face_model()
    ict_truth = truth_file("ict")
    base = model.mesh()
    tris = base.triangles()
    yield "ict", base, ict_truth, 1.0
    rng = np.random.default_rng(19)
    shapes = [model.face(identity_weights=rng.standard_normal(model.identities.shape[0]))
              for _ in range(max(identities, remeshed_identities))]
    for k in range(identities):
        yield f"ict identity {k + 1}", model.mesh(shapes[k]), ict_truth, 1.0

    def remeshed(name, vertices, faces, source_vertices, truth, unit):
        tree = cKDTree(vertices)
        carried = {lm: int(tree.query(source_vertices[v])[1]) for lm, v in truth.items()}
        # the true landmark points, kept to score how far from them any vertex of the remeshed head can be
        TRUE_POINTS[name] = {lm: source_vertices[v] for lm, v in truth.items()}
        return name, Mesh(vertices, faces), carried, unit

    for label, shape in [("ict", base.vertices)] + [(f"ict identity {k + 1}", shapes[k])
                                                     for k in range(remeshed_identities)]:
        for target in levels:
            v, f, *_ = igl.decimate(shape, tris, target)
            yield remeshed(f"{label} decimated to {len(v)}", v, f, shape, ict_truth, 1.0)
    v, f = igl.upsample(base.vertices, tris)
    yield remeshed(f"ict subdivided ({len(v)} vertices)", v, f, base.vertices, ict_truth, 1.0)
    if MAKEHUMAN.exists():
        mh = load_mesh(MAKEHUMAN)
        mh_truth = truth_file("makehuman")
        yield "makehuman", mh, mh_truth, 1.0
        yield "makehuman, mm, Z up", Mesh(10.0 * _z_up(mh.vertices), mh.faces), mh_truth, 0.1
        v, f, *_ = igl.decimate(mh.vertices, mh.triangles(), 2000)
        yield remeshed(f"makehuman decimated to {len(v)}", v, f, mh.vertices, mh_truth, 1.0)
        closed = close_holes(mh, keep_longest=False)
        yield "makehuman, mouth bag closed, in m", Mesh(0.01 * closed.vertices, closed.faces), mh_truth, 100.0
    closed = close_holes(base)
    yield "ict, eyes and mouth closed", closed, ict_truth, 1.0
    for k, (scale, unit, up) in enumerate(((0.01, 100.0, "m, Z up"), (10.0, 0.1, "mm, Y up"))):
        closed = close_holes(model.mesh(shapes[k]))
        vertices = scale * (_z_up(closed.vertices) if "Z" in up else closed.vertices)
        yield f"ict identity {k + 1}, closed, in {up}", Mesh(vertices, closed.faces), ict_truth, unit
    v, f, *_ = igl.decimate(shapes[0], tris, 3000)
    closed = close_holes(Mesh(v, f))
    yield remeshed(f"ict identity 1 decimated to {len(v)}, closed", closed.vertices, closed.faces, shapes[0],
                   ict_truth, 1.0)
    yield "ict in mm, Z up", Mesh(10.0 * _z_up(base.vertices), base.faces), ict_truth, 0.1
    yield "ict in m, Y up", Mesh(0.01 * base.vertices, base.faces), ict_truth, 100.0
    swap = {"mouth_left": "mouth_right", "mouth_right": "mouth_left", "eye_outer_left": "eye_outer_right",
            "eye_outer_right": "eye_outer_left"}
    mirrored_faces = np.ascontiguousarray(base.faces[:, ::-1])  # reversed winding (ICT: quads, no padding)
    yield ("ict identity 2, mirrored", Mesh(model.mesh(shapes[1]).vertices * [-1.0, 1.0, 1.0], mirrored_faces),
           {swap.get(lm, lm): v for lm, v in ict_truth.items()}, 1.0)
    turn = Rotation.from_euler("xyz", [31, -47, 112], degrees=True).as_matrix()
    yield "ict turned (31, -47, 112 deg)", Mesh(base.vertices @ turn.T + [3, -7, 20], base.faces), ict_truth, 1.0


def _z_up(vertices: np.ndarray) -> np.ndarray:
    """Y up, facing +Z  ->  Z up, facing -Y (a quarter turn about X)."""
    return vertices @ np.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]]).T


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--identities", type=int, default=4)
    parser.add_argument("--markdown", action="store_true", help="print a Markdown table")
    args = parser.parse_args()
    short = {"nose_tip": "nose", "chin": "chin", "mouth_left": "mouth L", "mouth_right": "mouth R",
             "eye_outer_left": "eye L", "eye_outer_right": "eye R"}
    header = ["head", "vertices", "edge (cm)"] + [short[n] for n in LANDMARK_NAMES] + [
        "mean", "max", "to the true points: mean found / nearest vertex", "lowest conf.", "time (s)", "target"]
    if args.markdown:
        print("| " + " | ".join(header) + " |")
        print("|" + "---|" * len(header))
    else:
        print("  ".join(header))
    means, maxima = [], []
    for name, mesh, truth, unit in heads(args.identities):
        start = time.perf_counter()
        try:
            found = find_landmarks(mesh)
        except Exception as error:  # a failed head is a row of the table, not the end of it
            row = [name, str(mesh.n_vertices), "", f"FAILED: {error}"]
            print(("| " + " | ".join(row) + " |") if args.markdown else "  ".join(row))
            means.append(np.inf)
            maxima.append(np.inf)
            continue
        seconds = time.perf_counter() - start
        error = np.array([unit * np.linalg.norm(mesh.vertices[found.vertices[lm]] - mesh.vertices[truth[lm]])
                          for lm in LANDMARK_NAMES])
        means.append(error.mean())
        maxima.append(error.max())
        met = error.mean() <= 0.5 and error.max() <= 1.0
        low = min(found.confidence, key=found.confidence.get)
        points = TRUE_POINTS.get(name, {lm: mesh.vertices[truth[lm]] for lm in LANDMARK_NAMES})
        to_point = [unit * np.linalg.norm(mesh.vertices[found.vertices[lm]] - points[lm]) for lm in LANDMARK_NAMES]
        floor = [unit * np.linalg.norm(mesh.vertices[truth[lm]] - points[lm]) for lm in LANDMARK_NAMES]
        edge = unit * np.mean(np.linalg.norm(mesh.vertices[mesh.triangles()] - np.roll(mesh.vertices[mesh.triangles()],
                                                                                     1, axis=1), axis=2))
        row = [name, str(mesh.n_vertices), f"{edge:.2f}"] + [f"{e:.2f}" for e in error] + [
            f"{error.mean():.2f}", f"{error.max():.2f}", f"{np.mean(to_point):.2f} / {np.mean(floor):.2f}",
            f"{found.confidence[low]:.2f} ({short[low]})", f"{seconds:.2f}", "met" if met else "MISSED"]
        print(("| " + " | ".join(row) + " |") if args.markdown else "  ".join(row), flush=True)
    found = [(a, b) for a, b in zip(means, maxima, strict=True) if np.isfinite(a)]
    print(f"\n{len(means)} heads, {len(means) - len(found)} refused; errors in cm from the true landmark vertex; "
          f"worst mean {max(a for a, _ in found):.2f} cm, worst max {max(b for _, b in found):.2f} cm where found; "
          f"target (0.5 mean, 1.0 max) met on {sum(a <= 0.5 and b <= 1.0 for a, b in found)} of {len(means)}")


if __name__ == "__main__":
    main()
