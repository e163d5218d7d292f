"""Driver settings chosen by the take itself: the gain of ``tune_driver`` over the defaults, and its cost.

For each case, :func:`facedrive.tune.tune_prepared` chooses the SSLPA settings by
leave-one-out on a seeded sample of frames (the tuning frames). The choice is then scored on
*other* frames (a second seeded sample of the solved frames, disjoint from the first), so that
the figures are not the ones the choice was made on:

* leave-one-out RMS (cm), the defaults against the tuned settings;
* on the bundled synthetic take, which has ground truth, the RMS over every vertex of the
  driven face against the true target face (cm), the defaults against the tuned settings:
  a leave-one-out gain that does not lower the truth error is no gain;
* the cost: the tuning's time over one default set-up (float32, as ``animate`` builds it;
  the fastest of 3, in the same run);
* where there is ground truth, the truth error with the settings tuned on each *other* take
  (the real takes have no truth: does what their leave-one-out chose hurt a face whose truth
  is known?);
* where there is ground truth, whether leave-one-out orders the settings as the truth does:
  every setting the tuning tried is scored again on the held-out frames by both, and the
  rank correlation (Spearman) of the two scores is reported, with the truth error of the
  setting leave-one-out ranks first against the best truth error of any setting tried.

Takes: the bundled synthetic take (the ICT target head; 100 markers), a second synthetic take
(``synthetic-expressive``: :func:`facedrive.motion.synthesize_take` seed 1, the sparsest layout
it makes (80 markers), held expressions, other actor and target identities (seeds 5, 6)), and
the real animface jaw take
(../shared) on the ICT head and on the MakeHuman head, with the maps
benchmarks/bench_real_captures.py builds (``register_markers`` from
benchmarks/data/landmarks_<head>.json); the animate defaults (anchors auto).

    nice -n 10 python benchmarks/bench_tune.py [--cases bundled,synthetic-expressive,jaw-ict,jaw-makehuman] [--frames 200] [--seed 0]
        [--json docs/benchmarks/tune.json]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))
from bench_cleaning import JAW, MAKEHUMAN, load_case  # noqa: E402
from timing import best_time  # noqa: E402


def load_tune_case(name: str):
    """(mesh, take, map, options, ground truth of given frames or None) of a named case."""
    from facedrive.datasets import load_face_model
    from facedrive.motion import load_bundled_take, synthesize_take

    if name in ("bundled", "synthetic-expressive"):
        synthetic = (load_bundled_take() if name == "bundled" else
                     synthesize_take(seed=1, n_markers=80, performance="expressive", actor_identity_seed=5,
                                     target_identity_seed=6))
        mesh = load_face_model().mesh(synthetic.target_neutral())
        return mesh, synthetic.take, synthetic.marker_map, {}, lambda frames: synthetic.ground_truth(frames=frames)
    case = load_case(name)
    return None if case is None else (*case, None)


def trial_anchors(prepared, factor):
    """The anchors of a trial's radius factor, as tune_prepared chooses them."""
    from facedrive.anchors import auto_anchors

    if factor is None:
        return prepared.anchors
    if factor == "none":
        return np.zeros(0, dtype=np.int64)
    chosen = auto_anchors(prepared.mesh, prepared.binding.vertices, radius_factor=factor).vertices
    return np.setdiff1d(chosen, prepared.binding.vertices)


def held_out_frames(solved: np.ndarray, tuning: np.ndarray, count: int, seed: int) -> np.ndarray:
    """A seeded sample of the solved frames that were not tuned on."""
    rest = np.setdiff1d(solved, tuning)
    rng = np.random.default_rng([seed, 1])
    return np.sort(rng.choice(rest, size=min(count, len(rest)), replace=False))


def evaluate(prepared, params: dict, anchors: np.ndarray, frames: np.ndarray, truth=None) -> dict:
    """Leave-one-out RMS on ``frames`` and, with ``truth`` (F, N, 3), the driven face's RMS against it."""
    import dataclasses

    from facedrive.animate import DriverConfig, build_take_driver
    from facedrive.loo import LeaveOneOut

    trial = dataclasses.replace(prepared, anchors=anchors)
    driver = build_take_driver(DriverConfig(params={**params, "dtype": "float64"}), trial)
    positions = prepared.positions[frames]
    residual = np.linalg.norm(positions - LeaveOneOut(driver).predict(positions), axis=2)
    out = {"loo_cm": float(np.sqrt(np.nanmean(residual**2)))}
    if truth is not None:
        driven = driver.drive(positions, missing="solve")
        out["truth_cm"] = float(np.sqrt(np.mean(np.sum((driven - truth) ** 2, axis=2))))
    return out


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cases", default="bundled,synthetic-expressive,jaw-ict,jaw-makehuman")
    parser.add_argument("--frames", type=int, default=200, help="tuning frames, and held-out frames (default 200)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", type=Path, help="also write the figures here")
    args = parser.parse_args(argv)
    from scipy.stats import spearmanr

    from facedrive.animate import DriverConfig, TakePreparation, build_take_driver, prepare_take
    from facedrive.tune import tune_prepared

    rows, truths = [], {}
    for name in args.cases.split(","):
        case = load_tune_case(name)
        if case is None:
            print(f"{name}: needs {JAW} and {MAKEHUMAN} (../shared); skipped", file=sys.stderr)
            continue
        mesh, take, mapping, options, ground_truth = case
        prepared = prepare_take(mesh, take, mapping, TakePreparation(**options))
        started = time.perf_counter()
        tuned = tune_prepared(prepared, DriverConfig(), frames=args.frames, seed=args.seed,
                              progress=lambda done, total, name=name: print(f"  {name}: trial {done}/{total}",
                                                                            file=sys.stderr, end="\r"))
        print(f"{name}: {tuned.summary()} ({time.perf_counter() - started:.1f} s)", file=sys.stderr)
        setup = best_time(lambda prepared=prepared: build_take_driver(DriverConfig(), prepared))
        frames = held_out_frames(prepared.solved_frames, tuned.frames, args.frames, args.seed)
        truth = ground_truth(frames) if ground_truth is not None else None
        before = evaluate(prepared, {}, prepared.anchors, frames, truth)
        after = evaluate(prepared, tuned.params, tuned.anchors, frames, truth)
        ranking = None
        if truth is not None:  # does leave-one-out order the settings as the truth does?
            scores = [evaluate(prepared, t["params"], trial_anchors(prepared, t["anchors"]), frames, truth)
                      for t in tuned.trials if np.isfinite(t["loo"])]
            loo = np.array([s["loo_cm"] for s in scores])
            error = np.array([s["truth_cm"] for s in scores])
            ranking = {"settings": len(scores), "spearman": float(spearmanr(loo, error).statistic),
                       "truth_of_loo_best_cm": float(error[np.argmin(loo)]), "best_truth_cm": float(error.min())}
            truths[name] = (prepared, frames, truth)
        row = {"case": name, "vertices": prepared.mesh.n_vertices, "markers": prepared.binding.n_markers,
               "frames": take.n_frames, "tuning_frames": len(tuned.frames), "held_out_frames": len(frames),
               "changed": {k: [str(a), str(b)] for k, (a, b) in tuned.changed.items()},
               "tuning_loo_cm": [tuned.default_loo, tuned.tuned_loo], "held_out_loo_cm": [before["loo_cm"],
                                                                                           after["loo_cm"]],
               "truth_cm": [before["truth_cm"], after["truth_cm"]] if truth is not None else None,
               "ranking": ranking, "trials": len(tuned.trials), "tune_s": tuned.seconds, "setup_s": setup,
               "cost_x_setup": tuned.seconds / setup, "setting": (tuned.params, tuned.anchor_radius)}
        rows.append(row)

    print("| take / head | changed | LOO, tuning frames (cm) | LOO, held-out frames (cm) | truth RMS (cm) | trials "
          "| tuning / set-up |")
    print("|---|---|---|---|---|---|---|")
    for r in rows:
        changed = ", ".join(f"{k} {a} -> {b}" for k, (a, b) in r["changed"].items()) or "none (defaults kept)"
        tuning, held = r["tuning_loo_cm"], r["held_out_loo_cm"]
        truth = (f"{r['truth_cm'][0]:.4f} -> {r['truth_cm'][1]:.4f}" if r["truth_cm"] else "no ground truth")
        print(f"| {r['case']} ({r['vertices']:,} vertices, {r['markers']} markers) | {changed} "
              f"| {tuning[0]:.4f} -> {tuning[1]:.4f} | {held[0]:.4f} -> {held[1]:.4f} "
              f"({100 * (1 - held[1] / held[0]):+.1f} %) | {truth} | {r['trials']} "
              f"| {r['tune_s']:.1f} s / {r['setup_s']:.2f} s = {r['cost_x_setup']:.1f}x |")
    ranked = [r for r in rows if r["ranking"]]
    if ranked:
        print("\n| take | settings scored | Spearman (held-out LOO vs truth) | truth RMS of the LOO-best setting (cm) "
              "| best truth RMS of any (cm) |")
        print("|---|---|---|---|---|")
        for r in ranked:
            k = r["ranking"]
            print(f"| {r['case']} | {k['settings']} | {k['spearman']:.2f} | {k['truth_of_loo_best_cm']:.4f} "
                  f"| {k['best_truth_cm']:.4f} |")
    if truths:
        import inspect

        from facedrive.anchors import auto_anchors

        default_radius = inspect.signature(auto_anchors).parameters["radius_factor"].default
        print("\n| take with truth | settings tuned on | those settings | truth RMS, defaults -> those (cm) |")
        print("|---|---|---|---|")
        for name, (prepared, frames, truth) in truths.items():
            own = next(r for r in rows if r["case"] == name)
            for other in rows:
                params, radius = other["setting"]
                if other["case"] == name or (not params and radius in (None, default_radius)):
                    continue  # its own, or the defaults again
                score = evaluate(prepared, params, trial_anchors(prepared, radius), frames, truth)
                other.setdefault("truth_elsewhere_cm", {})[name] = [own["truth_cm"][0], score["truth_cm"]]
                described = ", ".join(f"{k} {v}" for k, v in params.items()) + f", anchors radius factor {radius}"
                print(f"| {name} | {other['case']} | {described} | {own['truth_cm'][0]:.4f} -> "
                      f"{score['truth_cm']:.4f} |")
    for r in rows:
        r.pop("setting")
    if args.json:
        args.json.write_text(json.dumps({"frames": args.frames, "seed": args.seed, "cases": rows}, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
