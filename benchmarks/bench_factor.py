"""Factorisation backends on SSLPA's system at growing resolution (issue 10).

Builds ``L + beta S^T S`` (LTSA, face-ring patches, beta 10) on the ICT skin and on
copies subdivided with ``igl.upsample``, with 268 evenly spread markers, and times
:class:`facedrive.factor.Factor` with every installed backend, printing each time as a
ratio to cholespy's measured in the same run (absolute times on a shared machine are noisy).

    OMP_NUM_THREADS=1 nice -n 10 python benchmarks/bench_factor.py [--levels 0 1 2]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import scipy.sparse as sp

sys.path.insert(0, str(Path(__file__).parent))

from timing import best_time  # noqa: E402

import facedrive as fd  # noqa: E402
from facedrive.datasets import load_face_model  # noqa: E402
from facedrive.factor import Factor, available_solvers  # noqa: E402


def _system(level: int, n_markers: int = 268):
    import igl

    mesh = load_face_model().mesh()
    v, f = mesh.vertices, mesh.triangles()
    if level:
        v, f = igl.upsample(v, f, level)
    mesh = fd.Mesh(v, f)
    L = fd.alignment_matrix(mesh, "face-ring", "ltsa", dim=2)
    markers = np.linspace(0, mesh.n_vertices - 1, n_markers).astype(np.int64)
    selection = sp.csr_matrix((np.full(n_markers, 10.0), (markers, markers)), shape=L.shape)
    return (L + selection).tocsc()


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--levels", type=int, nargs="+", default=[0, 1, 2], help="igl.upsample levels")
    parser.add_argument("--repeats", type=int, default=2)
    args = parser.parse_args(argv)
    backends = available_solvers()
    print(f"backends: {', '.join(backends)}")
    print(f"{'vertices':>9} " + " ".join(f"{b + ' s':>12}" for b in backends) + "   ratio to cholespy")
    for level in args.levels:
        A = _system(level)
        times = {b: best_time(lambda b=b, A=A: Factor(A, b), args.repeats) for b in backends
                 if not (b == "scipy" and A.shape[0] > 50_000)}  # SuperLU takes minutes above that
        ref = times.get("cholespy")
        ratios = "  ".join(f"{b} {t / ref:.2f}" for b, t in times.items()) if ref else ""
        print(f"{A.shape[0]:>9} " + " ".join(f"{times.get(b, np.nan):>12.3f}" for b in backends) + f"   {ratios}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
