"""Planning benchmark (issue 8): time of ``fd.plan_markers`` beside one driver set-up.

On the 11,248-vertex ICT skin: a plan of 120 markers from 40 training expressions
(target: < 60 s on the project's 2-core machine), the geometry-only plan, and the
biharmonic fast path, each reported as seconds and as a ratio to one SSLPA driver set-up
with 120 markers measured in the same run (absolute times are noisy on a shared machine;
ratios hold).

    python benchmarks/bench_planning.py
    python benchmarks/bench_planning.py --count 60 --training-shapes 20
"""

from __future__ import annotations

import argparse
import time

import numpy as np

import facedrive as fd
from facedrive.datasets import load_face_model
from facedrive.planning import plan_markers
from timing import best_time  # benchmarks/timing.py


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--count", type=int, default=120)
    parser.add_argument("--training-shapes", type=int, default=40)
    args = parser.parse_args()
    model = load_face_model()
    mesh = model.mesh()
    training = model.expressions[: args.training_shapes].astype(np.float64)
    markers = np.random.default_rng(0).choice(model.n_vertices, args.count, replace=False)
    setup = best_time(lambda: fd.FaceDriver(mesh, markers), repeats=3)
    print(f"ICT skin, N = {model.n_vertices}, {args.count} markers, {len(training)} training shapes")
    print(f"one SSLPA driver set-up (with its N x m operator): {setup:.2f} s")
    for label, kwargs in (("planned, sslpa-ltsa, training", dict(training=training)),
                          ("planned, biharmonic, training", dict(training=training, driver="biharmonic")),
                          ("geometry-only, sslpa-ltsa", {})):
        start = time.perf_counter()
        plan = plan_markers(mesh, args.count, **kwargs)
        seconds = time.perf_counter() - start
        assert len(np.unique(plan)) == args.count
        verdict = "meets" if seconds < 60 else "MISSES"
        print(f"{label:32s} {seconds:6.1f} s = {seconds / setup:5.1f} driver set-ups ({verdict} the < 60 s target)")


if __name__ == "__main__":
    main()
