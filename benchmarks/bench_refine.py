"""Registration refined by the take's motion (facedrive.refine) on the real jaw take, with held-out frames.

For each head (the ICT skin, the MakeHuman head) and each geometric registration (without
landmarks, what ``facedrive register`` writes by default; and from the project's hand-picked
landmarks, benchmarks/data/landmarks_<head>.json), the map is refined by
:func:`facedrive.refine.refine_map` and SSLPA-LTSA's leave-one-marker-out RMS is measured
(``neutral_frames="median"``, the protocol of docs/real-captures.md's tables; every
``--frame-step``-th frame):

* refined on the whole take, measured on the whole take (the refining take itself);
* the take has one take of its shoot only, so it is split in time: refined on the first half
  (frames 0:795, which holds the wide jaw openings of 5-8 s), measured on the second half
  (795:1590), each half a take of its own (its own median neutral, stabilisation,
  retargeting); and the other way round (refined on the second half, whose motion is smaller,
  measured on the first: extrapolation to a wider range of motion);
* refined on alternate 2-second blocks of the take (even ones), measured on the others (the
  same range of motion, other frames; the take prepared whole).

Reported: LOO before and after, the mean and largest distance the points moved (cm), how many
moved, the refinement's time (loaded 2-core machine).

    nice -n 10 python benchmarks/bench_refine.py [--frame-step 20] [--heads ict,makehuman] [--snap surface]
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
    parser.add_argument("--frame-step", type=int, default=20, help="leave-one-out: every N-th frame (default 20)")
    parser.add_argument("--heads", default="ict,makehuman")
    parser.add_argument("--snap", default="surface", help="surface or vertex maps (default surface)")
    parser.add_argument("--landmarks", default="none,hand", help="registrations: none (found), hand (default both)")
    args = parser.parse_args(argv)
    if not TAKE.exists() or not MAKEHUMAN.exists():
        print(f"needs {TAKE} and {MAKEHUMAN} (../shared); stopping", file=sys.stderr)
        return 1
    from facedrive.animate import TakePreparation, prepare_take
    from facedrive.drivers import make_driver
    from facedrive.loo import LeaveOneOut
    from facedrive.datasets import load_face_model
    from facedrive.evaluate import leave_one_out
    from facedrive.mesh import load_mesh
    from facedrive.motion import read_take
    from facedrive.refine import refine_map
    from facedrive.register import register_markers

    take = read_take(TAKE)
    half = take.n_frames // 2
    parts = {"whole": take, "first": take.select(frames=slice(0, half)), "second": take.select(frames=slice(half, None))}
    splits = (("whole", "whole"), ("first", "second"), ("second", "first"), ("even blocks", "odd blocks"))
    block = (np.arange(take.n_frames) // int(round(2 * take.frame_rate))) % 2
    alternate = {"even blocks": np.flatnonzero(block == 0), "odd blocks": np.flatnonzero(block == 1)}

    def measure(mesh, mapping, part):
        """SSLPA-LTSA's leave-one-out RMS on a part: a take of its own, or frames of the take prepared whole."""
        if part in parts:
            return leave_one_out(mesh, parts[part], mapping, frame_step=args.frame_step, neutral_frames="median").rms
        prepared = prepare_take(mesh, take, mapping, TakePreparation(neutral_frames="median"))
        frames = alternate[part][:: args.frame_step]
        driver = make_driver("sslpa-ltsa", mesh, prepared.binding.markers, anchors=prepared.anchors,
                             dtype="float64")
        y = prepared.positions[frames]
        return float(np.sqrt(np.mean(np.sum((LeaveOneOut(driver).predict(y) - y) ** 2, axis=2))))
    heads = {"ict": lambda: load_face_model().mesh(), "makehuman": lambda: load_mesh(MAKEHUMAN)}
    rows = []
    for head in args.heads.split(","):
        mesh = heads[head]()
        for how in args.landmarks.split(","):
            landmarks = (json.loads((ROOT / "benchmarks" / "data" / f"landmarks_{head}.json").read_text())
                         if how == "hand" else None)
            reg = register_markers(mesh, take, landmarks, snap=args.snap)
            geometric = {}
            for fit, held in splits:
                for part in (fit, held):
                    if part not in geometric:
                        geometric[part] = measure(mesh, reg.mapping, part)
                start = time.perf_counter()
                # the refinement prepares its take with the neutral the evaluation uses
                refined = refine_map(mesh, parts.get(fit, take), reg.mapping, allowed=reg.front,
                                     preparation=TakePreparation(neutral_frames="median"), frames=alternate.get(fit))
                seconds = time.perf_counter() - start
                after = measure(mesh, refined.mapping, held)
                rows.append((head, how, fit, held, geometric[held], after, refined, seconds))
                print(f"  {head} {how} refined on {fit}, measured on {held}: {geometric[held]:.4f} -> {after:.4f} cm "
                      f"({refined.summary('cm')}; {seconds:.1f} s)", file=sys.stderr, flush=True)
    print("| head | registration | refined on | measured on | LOO geometric (cm) | LOO refined (cm) | change | moved "
          "mean / max (cm) | markers moved | radius (cm) | rounds | refine (s) |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for head, how, fit, held, before, after, refined, seconds in rows:
        print(f"| {head} | {'hand landmarks' if how == 'hand' else 'no landmarks'} | {fit} | {held} | {before:.4f} | "
              f"{after:.4f} | {100 * (after / before - 1):+.1f}% | {refined.moved.mean():.3f} / "
              f"{refined.moved.max():.3f} | {np.count_nonzero(refined.moved)} of {len(refined.names)} | "
              f"{refined.radius:.3f} | {refined.rounds} | {seconds:.1f} |")
    print(f"\n({args.snap} maps; SSLPA-LTSA, every {args.frame_step}th frame, median-pose neutral; halves of the "
          f"{take.n_frames}-frame take at frame {half})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
