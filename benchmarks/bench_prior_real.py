"""The learned prior on the real jaw take, by leave-one-marker-out, with vertex and surface-point maps.

For each head, the take is registered from the project's hand-picked landmarks
(benchmarks/data/landmarks_<head>.json), as a surface-point map and snapped to vertices;
SSLPA-LTSA's leave-one-marker-out RMS (every ``--frame-step``-th frame) is measured without
and with ``prior=`` the head's own rig: the 53 ICT-FaceKit blendshapes (the bundled skin's)
and the 34 MakeHuman expression units (../shared/data/makehuman/makehuman_head.npz). The
prior's lambda is chosen by its own cross-validation over the rig's shapes, as ``animate
--prior`` does.

    nice -n 10 python benchmarks/bench_prior_real.py [--frame-step 40] [--heads ict,makehuman]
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
MAKEHUMAN = SHARED / "makehuman"


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frame-step", type=int, default=40)
    parser.add_argument("--heads", default="ict,makehuman")
    args = parser.parse_args(argv)
    if not TAKE.exists() or not (MAKEHUMAN / "makehuman_head.npz").exists():
        print(f"needs {TAKE} and {MAKEHUMAN} (../shared); stopping", file=sys.stderr)
        return 1
    from facedrive.datasets import load_face_model
    from facedrive.evaluate import leave_one_out
    from facedrive.mesh import load_mesh
    from facedrive.motion import read_take
    from facedrive.register import register_markers

    take = read_take(TAKE)
    rows = []
    for head in args.heads.split(","):
        if head == "ict":
            model = load_face_model()
            mesh, rig, rig_name = model.mesh(), model.expressions.astype(np.float64), "53 ICT blendshapes"
        else:
            mesh = load_mesh(MAKEHUMAN / "head_neutral.obj")
            rig, rig_name = np.load(MAKEHUMAN / "makehuman_head.npz")["deltas"].astype(np.float64), "34 MakeHuman units"
        landmarks = json.loads((ROOT / "benchmarks" / "data" / f"landmarks_{head}.json").read_text())
        for kind in ("vertex", "surface"):
            reg = register_markers(mesh, take, landmarks, snap=kind)
            result = {}
            for prior in (None, rig):
                start = time.perf_counter()
                options = {} if prior is None else {"prior": prior}
                result[prior is not None] = (leave_one_out(mesh, take, reg.mapping, method="sslpa-ltsa",
                                                           frame_step=args.frame_step, **options).rms,
                                             time.perf_counter() - start)
                print(f"  {head} {kind} prior={prior is not None}: {result[prior is not None][0]:.4f} cm",
                      file=sys.stderr, flush=True)
            rows.append((head, rig_name, kind, result[False], result[True]))
    print("| head | rig (prior) | markers | LOO without prior (cm) | LOO with prior (cm) | change | time without / "
          "with (s) |")
    print("|---|---|---|---|---|---|---|")
    for head, rig_name, kind, plain, prior in rows:
        print(f"| {head} | {rig_name} | {kind} points | {plain[0]:.4f} | {prior[0]:.4f} | "
              f"{100 * (prior[0] / plain[0] - 1):+.1f}% | {plain[1]:.0f} / {prior[1]:.0f} |")
    print(f"\n(SSLPA-LTSA, every {args.frame_step}th frame of the {take.n_frames}-frame take, maps registered from "
          f"the hand-picked landmarks)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
