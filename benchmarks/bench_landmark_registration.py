"""Registration with no hand work against registration from hand-picked landmarks, on the real jaw take.

For each head (the ICT skin, the MakeHuman head): ``register_markers`` from the project's
hand-picked landmark file (benchmarks/data/landmarks_<head>.json: six marker -> vertex
pairs picked by looking at renders) and without any (``facedrive.landmarks`` finds the six
on the mesh and the nose tip, chin and mouth corners among the markers). Reported: the
landmarks used, the registration time (the landmark-free one includes finding them), the
marker-to-surface distance, how far the landmark-free map's points sit from the
hand-landmark map's, and the leave-one-marker-out RMS of SSLPA-LTSA (every
``--frame-step``-th frame) with surface-point and vertex (``snap="vertex"``) maps. Then the
left/right swap diagnosis: the hand landmarks with both pairs swapped.

The take is CC BY-SA and read from ../shared; the script stops with a message without it.
Times come from a shared, loaded machine: compare them within a row.

    nice -n 10 python benchmarks/bench_landmark_registration.py [--frame-step 40] [--heads ict,makehuman]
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


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frame-step", type=int, default=40, help="leave-one-out: every N-th frame (default 40)")
    parser.add_argument("--heads", default="ict,makehuman")
    parser.add_argument("--kinds", default="surface,vertex")
    args = parser.parse_args(argv)
    if not TAKE.exists() or not MAKEHUMAN.exists():
        print(f"needs {TAKE} and {MAKEHUMAN} (../shared); stopping", file=sys.stderr)
        return 1
    from facedrive.datasets import load_face_model
    from facedrive.errors import FaceDriveError
    from facedrive.evaluate import leave_one_out
    from facedrive.mesh import load_mesh
    from facedrive.motion import read_take
    from facedrive.register import register_markers

    take = read_take(TAKE)
    heads = {"ict": lambda: load_face_model().mesh(), "makehuman": lambda: load_mesh(MAKEHUMAN)}
    rows, swaps = [], []
    for head in args.heads.split(","):
        mesh = heads[head]()
        hand_landmarks = json.loads((ROOT / "benchmarks" / "data" / f"landmarks_{head}.json").read_text())
        maps = {}
        for how, landmarks in (("hand landmarks", hand_landmarks), ("none (found)", None)):
            start = time.perf_counter()
            surface = register_markers(mesh, take, landmarks)
            seconds = time.perf_counter() - start
            vertex = register_markers(mesh, take, landmarks, snap="vertex")
            maps[how] = surface
            used = (", ".join(hand_landmarks) if landmarks else
                    next(w for w in surface.warnings if w.startswith("landmarks found")).split(": ")[1].split(";")[0])
            loo = {}
            for kind in args.kinds.split(","):
                reg = surface if kind == "surface" else vertex
                loo[kind] = leave_one_out(mesh, take, reg.mapping, method="sslpa-ltsa", frame_step=args.frame_step).rms
                print(f"  {head} {how} {kind}: LOO {loo[kind]:.4f} cm", file=sys.stderr, flush=True)
            apart = np.linalg.norm(surface.points - maps["hand landmarks"].points, axis=1)
            rows.append((head, how, used, seconds, surface.distance.mean(), apart.mean(), apart.max(), loo))
        swapped = dict(hand_landmarks)
        for a, b in (("Mouth_Lend", "Mouth_Rend"), ("Leye_Outside", "Reye_Outside")):
            swapped[a], swapped[b] = hand_landmarks[b], hand_landmarks[a]
        try:
            register_markers(mesh, take, swapped)
            swaps.append((head, "registered (no diagnosis)"))
        except FaceDriveError as error:
            swaps.append((head, str(error)))
    kinds = args.kinds.split(",")
    print("| head | landmarks | used | register (s) | marker-surface mean (cm) | apart from the hand-landmark map, "
          "mean / max (cm) | " + " | ".join(f"LOO SSLPA-LTSA, {k} markers (cm)" for k in kinds) + " |")
    print("|" + "---|" * (6 + len(kinds)))
    for head, how, used, seconds, distance, mean, largest, loo in rows:
        print(f"| {head} | {how} | {used} | {seconds:.1f} | {distance:.3f} | {mean:.3f} / {largest:.3f} | "
              + " | ".join(f"{loo[k]:.4f}" for k in kinds) + " |")
    print()
    for head, message in swaps:
        print(f"* {head}, hand landmarks with left and right swapped: `{message}`")
    print(f"\n(every {args.frame_step}th frame of the {take.n_frames}-frame take)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
