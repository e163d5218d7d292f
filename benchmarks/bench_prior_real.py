"""The learned prior on the real jaw take, by leave-one-marker-out, with vertex and surface-point maps.

For each head, the take is registered from the project's hand-picked landmarks
(benchmarks/data/landmarks_<head>.json) and without landmarks (what ``facedrive register``
writes), as a surface-point map and snapped to vertices. SSLPA-LTSA's leave-one-marker-out
RMS (every ``--frame-step``-th frame, median-pose neutral) is measured without the prior and
with ``prior=`` the head's own rig: the 53 ICT-FaceKit blendshapes (the bundled skin's) and
the 34 MakeHuman expression units (../shared/data/makehuman/makehuman_head.npz), for every
lambda of the prior's grid, exactly (:func:`facedrive.loo.prior_left_out`: the prior refitted
to the other markers with that lambda, from one set-up). Reported:

* the lambda the prior's own cross-validation over the rig's shapes picks (what
  ``FaceDriver(prior=)`` and ``animate --prior`` use) and the LOO with it;
* the best lambda by the take's own LOO, and the LOO with it;
* held out: lambda chosen by the LOO of the first half of the take (frames 0:795), the LOO of
  the second half with it (each half prepared as a take of its own), against the second half's
  LOO with the rig's lambda and with its own best.

    nice -n 10 python benchmarks/bench_prior_real.py [--frame-step 10] [--heads ict,makehuman]
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared" / "data"
TAKE = SHARED / "animface" / "jaw.c3d"
MAKEHUMAN = SHARED / "makehuman"


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frame-step", type=int, default=10)
    parser.add_argument("--heads", default="ict,makehuman")
    parser.add_argument("--landmarks", default="hand,none", help="registrations: hand, none (default both)")
    args = parser.parse_args(argv)
    if not TAKE.exists() or not (MAKEHUMAN / "makehuman_head.npz").exists():
        print(f"needs {TAKE} and {MAKEHUMAN} (../shared); stopping", file=sys.stderr)
        return 1
    from facedrive.animate import TakePreparation, prepare_take
    from facedrive.datasets import load_face_model
    from facedrive.drivers import make_driver
    from facedrive.loo import prior_left_out
    from facedrive.mesh import load_mesh
    from facedrive.motion import read_take
    from facedrive.prior import LAMBDA_GRID, LearnedPrior
    from facedrive.register import register_markers

    take = read_take(TAKE)
    half = take.n_frames // 2
    parts = {"whole": take, "first": take.select(frames=slice(0, half)), "second": take.select(frames=slice(half, None))}

    def sweep(mesh, part, mapping, rig):
        """LOO RMS for every lambda on a part of the take, and the lambda the rig's cross-validation picks."""
        prepared = prepare_take(mesh, parts[part], mapping, TakePreparation(neutral_frames="median"))
        driver = make_driver("sslpa-ltsa", mesh, prepared.binding.markers, anchors=prepared.anchors, dtype="float64")
        y = prepared.positions[:: args.frame_step]
        y = y[np.isfinite(y).all(axis=(1, 2))]
        predicted = prior_left_out(driver, rig, y, lambdas=LAMBDA_GRID)
        rms = {lam: float(np.sqrt(np.mean(np.sum((p - y) ** 2, axis=2)))) for lam, p in predicted.items()}
        return rms, LearnedPrior.for_driver(driver, rig).lam

    rows = []
    for head in args.heads.split(","):
        if head == "ict":
            model = load_face_model()
            mesh, rig, rig_name = model.mesh(), model.expressions.astype(np.float64), "53 ICT blendshapes"
        else:
            mesh = load_mesh(MAKEHUMAN / "head_neutral.obj")
            rig, rig_name = np.load(MAKEHUMAN / "makehuman_head.npz")["deltas"].astype(np.float64), "34 MakeHuman units"
        for how in args.landmarks.split(","):
            landmarks = (json.loads((ROOT / "benchmarks" / "data" / f"landmarks_{head}.json").read_text())
                         if how == "hand" else None)
            for kind in ("vertex", "surface"):
                mapping = register_markers(mesh, take, landmarks, snap=kind).mapping
                whole, cv_lam = sweep(mesh, "whole", mapping, rig)
                first, _ = sweep(mesh, "first", mapping, rig)
                second, second_cv_lam = sweep(mesh, "second", mapping, rig)
                best = min(whole, key=whole.get)
                chosen = min(first, key=first.get)
                rows.append((head, rig_name, how, kind, whole, cv_lam, best, second, chosen, second_cv_lam))
                print(f"  {head} {how} {kind}: plain {whole[np.inf]:.4f}, rig-CV lambda {cv_lam:g} "
                      f"{whole[cv_lam]:.4f}, best lambda {best:g} {whole[best]:.4f} cm", file=sys.stderr, flush=True)
    print("| head | rig (prior) | registration | markers | LOO without prior (cm) | prior, lambda by the rig's CV | "
          "prior, lambda by the take's LOO | second half: without prior / lambda from the first half's LOO / "
          "lambda by the rig's CV / by its own LOO |")
    print("|---|---|---|---|---|---|---|---|")

    def cell(rms, lam, plain):
        return f"{rms[lam]:.4f} ({100 * (rms[lam] / plain - 1):+.1f}%, lambda {lam:g})"

    for head, rig_name, how, kind, whole, cv_lam, best, second, chosen, second_cv_lam in rows:
        plain = whole[np.inf]
        print(f"| {head} | {rig_name} | {'hand landmarks' if how == 'hand' else 'no landmarks'} | {kind} points | "
              f"{plain:.4f} | {cell(whole, cv_lam, plain)} | {cell(whole, best, plain)} | "
              f"{second[np.inf]:.4f} / {cell(second, chosen, second[np.inf])} / "
              f"{cell(second, second_cv_lam, second[np.inf])} / "
              f"{cell(second, min(second, key=second.get), second[np.inf])} |")
    print(f"\n(SSLPA-LTSA, every {args.frame_step}th frame of the {take.n_frames}-frame take, median-pose neutral; "
          f"lambda is relative, on the grid {', '.join(f'{x:g}' for x in LAMBDA_GRID)}; inf = no prior)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
