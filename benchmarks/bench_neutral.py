"""Which automatic neutral: every policy of choose_neutral_frames against the exact neutral frames.

Synthetic takes (seeded, :func:`facedrive.motion.synthesize_take`): the actor is another
ICT identity than the mesh (identity seeds 3, 4, ... against the mesh's 2), head motion,
0.1 mm marker noise, 5 % dropouts, 100 markers, 30 fps.

* *expressive* takes: held smiles, brow raises and lip purses, at rest only in one hold of
  10 % .. 90 % of the take, at its start, middle or end;
* *talk* takes: speech, blinks and occasional smiles after a 1 s opening hold (the face
  rests for much of the take; the bundled take is one);
* the same expressive takes on the MakeHuman head (../shared; its own blendshapes, held
  expressions from benchmarks/data/held_expressions_makehuman.json, 60 markers from
  :func:`facedrive.motion.synthetic.blendshape_marker_vertices`), the actor the head 5 %
  larger under a seeded smooth 0.3 cm warp (one warp and motion per seed).

Each take is animated on the mesh (SSLPA-LTSA, automatic anchors, one driver built once
and shared) with the neutral each policy chooses and with the exact neutral frames (the
oracle); the score is the mean over frames of the per-frame RMS (cm) over all vertices
against the ground truth. "at rest" counts the takes where the policy's frames lie in the
true hold (every expression weight under 0.15: the first frames of a fade are within the
noise). The grid tables give the default's worst ratio to the oracle per neutral fraction
and place, per head.

Leave-one-marker-out against the truth: on each synthetic take the leave-one-marker-out
RMS (cm, every 10th frame) of SSLPA-LTSA with the oracle's, the default's and the median's
neutral, beside their error against the truth: whether the only figure a real take gives
ranks neutrals as the truth does.

The real jaw take (../shared/data/animface/jaw.c3d, skipped with a message when absent) is
registered on the ICT and MakeHuman heads as benchmarks/bench_real_captures.py does; it has
no truth, so the table gives each policy's window, the RMS distance (mm) of its pose from
the default's, and the leave-one-marker-out RMS (cm) of SSLPA-LTSA with that neutral.

    nice -n 10 python benchmarks/bench_neutral.py [--seeds 2] [--duration 10] [--heads ict,makehuman] [--no-real]
        [--no-loo]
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
JAW_TAKE = SHARED / "animface" / "jaw.c3d"
MAKEHUMAN = SHARED / "makehuman" / "head_neutral.obj"
MAKEHUMAN_MODEL = SHARED / "makehuman" / "makehuman_head.npz"
FRACTIONS = (0.1, 0.3, 0.5, 0.7, 0.9)
MESH_IDENTITY = 2


def _stabilised_driving_positions(take, marker_map, mesh):
    """The driving markers as animate_take stabilises them (its stable markers, mesh units cm)."""
    from facedrive.motion import DEFAULT_STABLE_MARKERS, resolve_marker_map, stabilise
    from facedrive.motion.auto import choose_stable_markers

    columns, binding = resolve_marker_map(take, marker_map, mesh)
    cm = take.to_units("cm").to_up_axis("y")
    stable = None if sum(n in cm.marker_names for n in DEFAULT_STABLE_MARKERS) >= 3 else (
        choose_stable_markers(cm).names)
    return stabilise(cm, stable_markers=stable).positions[:, columns], binding.points(mesh.vertices)


def _in_rest(weights: np.ndarray) -> bool:
    """Whether frames lie in the rest hold: the first frames of a fade (weights under 0.15) are within the noise."""
    return bool(weights.max() < 0.15)


def _ict_case(model, performance, fraction, place, seed, duration):
    """An ICT take: the actor is identity 3 + seed, the mesh identity 2."""
    from facedrive.motion import synthesize_take

    options = dict(performance=performance) if performance == "talk" else dict(
        performance=performance, neutral_fraction=fraction, neutral_at=place)
    synthetic = synthesize_take(seed=100 + seed, duration_s=duration, noise_mm=0.1, dropout_rate=0.05,
                                actor_identity_seed=3 + seed, target_identity_seed=MESH_IDENTITY, model=model,
                                **options)
    return synthetic, lambda: synthetic.ground_truth(model)


def _makehuman_case(head, fraction, place, seed, duration):
    """A MakeHuman take: the actor is the head under a seeded smooth warp (0.3 cm) and 5 % larger."""
    from facedrive.motion.synthetic import synthesize_blendshape_take

    synthetic = synthesize_blendshape_take(head["neutral"], head["deltas"], head["names"], head["markers"],
                                           head["held"], blinks=head["blinks"], seed=200 + seed,
                                           duration_s=duration, neutral_fraction=fraction, neutral_at=place,
                                           actor_scale=1.05, noise_mm=0.1, dropout_rate=0.05)
    return synthetic, synthetic.ground_truth


def _makehuman_head():
    from facedrive.mesh import load_mesh
    from facedrive.motion.synthetic import blendshape_marker_vertices

    with np.load(MAKEHUMAN_MODEL) as data:
        head = {"neutral": data["neutral"].astype(np.float64), "deltas": data["deltas"].astype(np.float64),
                "names": [str(n) for n in data["names"]]}
    head.update(json.loads((ROOT / "benchmarks" / "data" / "held_expressions_makehuman.json").read_text()))
    head["markers"] = blendshape_marker_vertices(head["neutral"], head["deltas"], count=60)
    head["mesh"] = load_mesh(MAKEHUMAN)
    return head


def _loo_rms(cv) -> float:
    """RMS over the markers that have a prediction (a marker missing in every sampled frame has none: NaN)."""
    return float(np.sqrt(np.nanmean(cv.errors**2)))


def synthetic_rows(seeds: int, duration: float, report, heads=("ict", "makehuman"), loo: bool = True) -> list[dict]:
    from facedrive.animate import DriverConfig, TakePreparation, animate_take, build_take_driver, prepare_take
    from facedrive.datasets import load_face_model
    from facedrive.evaluate import leave_one_out
    from facedrive.motion.auto import DEFAULT_NEUTRAL_POLICY, choose_neutral_frames
    from facedrive.motion.synthetic import NEUTRAL_PLACES

    model = load_face_model()
    cases = []
    if "ict" in heads:
        cases += [("ict", "talk", None, None, s) for s in range(seeds)]
        cases += [("ict", "expressive", f, at, s) for f in FRACTIONS for at in NEUTRAL_PLACES for s in range(seeds)]
    makehuman = None
    if "makehuman" in heads:
        if MAKEHUMAN_MODEL.exists():
            makehuman = _makehuman_head()
            cases += [("makehuman", "expressive", f, at, s) for f in FRACTIONS for at in NEUTRAL_PLACES
                      for s in range(seeds)]
        else:
            report(f"MakeHuman takes skipped: needs {MAKEHUMAN_MODEL} (../shared)")
    rows, drivers = [], {}
    for head, performance, fraction, place, seed in cases:
        if head == "ict":
            synthetic, truth_of = _ict_case(model, performance, fraction, place, seed, duration)
            mesh = drivers["ict"][0] if "ict" in drivers else model.mesh(synthetic.target_neutral(model))
        else:
            synthetic, truth_of = _makehuman_case(makehuman, fraction, place, seed, duration)
            mesh = makehuman["mesh"]
        if head not in drivers:  # one driver per head, shared by its takes
            prepared = prepare_take(mesh, synthetic.take, synthetic.marker_map,
                                    TakePreparation(neutral_frames=synthetic.neutral_frames))
            drivers[head] = (mesh, build_take_driver(DriverConfig("sslpa-ltsa"), prepared))
        driver = drivers[head][1]
        truth = truth_of()
        positions, mesh_points = _stabilised_driving_positions(synthetic.take, synthetic.marker_map, mesh)
        choice = choose_neutral_frames(positions, synthetic.take.frame_rate, mesh_points=mesh_points)
        windows = {**choice.candidates, "oracle": synthetic.neutral_frames}
        row = {"head": head, "performance": performance, "fraction": fraction, "place": place, "seed": seed,
               "windows": {k: [v.start, v.stop] for k, v in windows.items()}, "rms": {}, "hit": {}}
        driven = {}  # policies often choose the same frames: drive each choice once
        for name, window in windows.items():
            if (window.start, window.stop) not in driven:
                result = animate_take(mesh, synthetic.take, synthetic.marker_map, neutral_frames=window,
                                      driver=driver)
                per_frame = np.sqrt(((result.frames - truth) ** 2).sum(axis=2).mean(axis=1))
                driven[window.start, window.stop] = float(per_frame.mean())
            row["rms"][name] = driven[window.start, window.stop]
            row["hit"][name] = _in_rest(synthetic.expression_weights[window])
        # the bench's stabilisation must be animate's: its automatic choice is the default candidate
        auto = prepare_take(mesh, synthetic.take, synthetic.marker_map)
        default_text = next(c for c in auto.choices if c.startswith("neutral frames"))
        chosen = choice.candidates[DEFAULT_NEUTRAL_POLICY]
        assert f": {chosen.start}:{chosen.stop} by " in default_text, (default_text, chosen)
        row["disagree"] = bool(choice.disagreeing)
        row["confidence"] = choice.confidence
        if loo:  # the leave-one-marker-out figure of the oracle's, the default's and the median's neutral
            row["loo"] = {name: _loo_rms(leave_one_out(mesh, synthetic.take, synthetic.marker_map, frame_step=10,
                                                       neutral_frames=windows[name]))
                          for name in ("oracle", DEFAULT_NEUTRAL_POLICY, "median")}
        rows.append(row)
        report(f"{head} {performance} {fraction} {place} seed {seed}: " + ", ".join(
            f"{k} {v:.4f}" for k, v in row["rms"].items()))
    return rows


def real_rows(report) -> list[dict]:
    from facedrive.datasets import load_face_model
    from facedrive.evaluate import leave_one_out
    from facedrive.mesh import load_mesh
    from facedrive.motion import read_take
    from facedrive.motion.auto import DEFAULT_NEUTRAL_POLICY, NEUTRAL_POLICIES, choose_neutral_frames
    from facedrive.register import register_markers

    take = read_take(JAW_TAKE)
    heads = {"ict": load_face_model().mesh(), "makehuman": load_mesh(MAKEHUMAN)}
    rows = []
    for head, mesh in heads.items():
        landmarks = json.loads((ROOT / "benchmarks" / "data" / f"landmarks_{head}.json").read_text())
        mapping = register_markers(mesh, take, landmarks).mapping
        positions, mesh_points = _stabilised_driving_positions(take, mapping, mesh)
        choice = choose_neutral_frames(positions, take.frame_rate, mesh_points=mesh_points)
        default_pose = np.nanmean(positions[choice.candidates[DEFAULT_NEUTRAL_POLICY]], axis=0)
        for name in [p for p in NEUTRAL_POLICIES if p in choice.candidates]:
            window = choice.candidates[name]
            pose = np.nanmean(positions[window], axis=0)
            cv = leave_one_out(mesh, take, mapping, frame_step=20, neutral_frames=window)
            rows.append({"head": head, "policy": name, "window": [window.start, window.stop],
                         "apart_mm": 10.0 * float(np.sqrt(((pose - default_pose) ** 2).sum(axis=1).mean())),
                         "loo": _loo_rms(cv), "confidence": choice.confidence if name == choice.policy else None})
            report(f"jaw on {head}: {rows[-1]}")
    return rows


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=2, help="actors (ICT identities, MakeHuman warps) and motion "
                        "seeds per case")
    parser.add_argument("--duration", type=float, default=10.0, help="seconds per synthetic take")
    parser.add_argument("--heads", default="ict,makehuman", help="heads of the synthetic takes (default %(default)s)")
    parser.add_argument("--no-real", action="store_true", help="skip the real jaw take")
    parser.add_argument("--no-loo", action="store_true", help="skip leave-one-marker-out on the synthetic takes")
    parser.add_argument("--json", default=None, help="also write the rows to this JSON file")
    args = parser.parse_args(argv)
    from facedrive.motion.auto import DEFAULT_NEUTRAL_POLICY, NEUTRAL_POLICIES

    def report(text):
        print(f"  {text}", file=sys.stderr, flush=True)

    t0 = time.perf_counter()
    rows = synthetic_rows(args.seeds, args.duration, report, heads=tuple(args.heads.split(",")), loo=not args.no_loo)
    policies = [*NEUTRAL_POLICIES, "oracle"]
    print(f"Synthetic takes ({args.duration:g} s at 30 fps; ICT: {args.seeds} actor identities per case on mesh "
          f"identity {MESH_IDENTITY}; MakeHuman: {args.seeds} warped actors per case): mean per-frame RMS against the truth "
          f"(cm), SSLPA-LTSA, automatic anchors; (n) = takes")
    print()
    print("| case | " + " | ".join(policies) + " |")
    print("|---|" + "---|" * len(policies))
    groups = [("ICT talk (rests much of the take)", lambda r: r["performance"] == "talk")]
    for head, label in (("ict", "ICT"), ("makehuman", "MakeHuman")):
        groups += [(f"{label} expressive, neutral {int(100 * f)} %",
                    lambda r, f=f, h=head: r["head"] == h and r["fraction"] == f) for f in FRACTIONS]
        groups += [(f"{label} expressive, neutral at the {p}", lambda r, p=p, h=head: r["head"] == h and r["place"] == p)
                   for p in ("start", "middle", "end")]
    groups += [("all takes", lambda r: True)]
    for label, keep in groups:
        chosen = [r for r in rows if keep(r)]
        if not chosen:
            continue
        means = {p: np.mean([r["rms"][p] for r in chosen]) for p in policies}
        print(f"| {label} ({len(chosen)}) | " + " | ".join(f"{means[p]:.4f}" for p in policies) + " |")
    print()
    worst = {p: max(r["rms"][p] / r["rms"]["oracle"] for r in rows) for p in NEUTRAL_POLICIES}
    hits = {p: sum(r["hit"][p] for r in rows) for p in NEUTRAL_POLICIES}
    print("| policy | frames at rest | worst take / oracle | mean take / oracle |")
    print("|---|---|---|---|")
    for p in NEUTRAL_POLICIES:
        mean_ratio = np.mean([r["rms"][p] / r["rms"]["oracle"] for r in rows])
        print(f"| {p} | {hits[p]} of {len(rows)} | {worst[p]:.2f}x | {mean_ratio:.2f}x |")
    print()
    default = DEFAULT_NEUTRAL_POLICY
    for head, label in (("ict", "ICT"), ("makehuman", "MakeHuman")):
        grid = [r for r in rows if r["head"] == head and r["performance"] == "expressive"]
        if not grid:
            continue
        print(f"{label}: the default ({default}) against the oracle per neutral fraction and place, worst take "
              f"(mean per-frame RMS ratio)")
        print()
        print("| neutral fraction | start | middle | end |")
        print("|---|---|---|---|")
        for fraction in FRACTIONS:
            cells = []
            for place in ("start", "middle", "end"):
                ratios = [r["rms"][default] / r["rms"]["oracle"] for r in grid
                          if r["fraction"] == fraction and r["place"] == place]
                cells.append(f"{max(ratios):.2f}x" if ratios else "-")
            print(f"| {int(100 * fraction)} % | " + " | ".join(cells) + " |")
        print()
    if all("loo" in r for r in rows):
        print("Leave-one-marker-out RMS (cm, every 10th frame) against the truth (mean per-frame RMS, cm), with the "
              "oracle's, the default's and the median's neutral:")
        print()
        print("| take | oracle: truth / LOO | " + f"{default}: truth / LOO | median: truth / LOO |")
        print("|---|---|---|---|")
        misled = 0
        for r in rows:
            if r["rms"]["median"] > 1.25 * r["rms"]["oracle"]:  # the median's neutral is wrong on this take
                misled += r["loo"]["median"] < r["loo"]["oracle"]
                label = f"{r['head']} {r['performance']} {r['fraction'] or ''} {r['place'] or ''} seed {r['seed']}"
                print(f"| {label} | " + " | ".join(f"{r['rms'][k]:.4f} / {r['loo'][k]:.4f}"
                                                  for k in ("oracle", default, "median")) + " |")
        wrong = sum(r["rms"]["median"] > 1.25 * r["rms"]["oracle"] for r in rows)
        print()
        print(f"(the takes where the median's neutral is over 1.25x the oracle's error against the truth: {wrong}; "
              f"on {misled} of them leave-one-out scores the median's neutral better than the exact one)")
        print()
    flagged = [r for r in rows if r["disagree"]]
    print(f"The candidates disagreed (warning printed) on {len(flagged)} of {len(rows)} takes; confidence of the "
          f"default's choice: median {np.median([r['confidence'] for r in rows]):.2f}, lowest "
          f"{min(r['confidence'] for r in rows):.2f}.")
    real = []
    if not args.no_real:
        if JAW_TAKE.exists() and MAKEHUMAN.exists():
            real = real_rows(report)
            print()
            print("Real jaw take (no truth): each policy's window, its pose's RMS distance from the default's, and "
                  "the leave-one-marker-out RMS of SSLPA-LTSA with it (every 20th frame)")
            print()
            print("| head | policy | window | from the default (mm) | leave-one-out RMS (cm) |")
            print("|---|---|---|---|---|")
            for r in real:
                print(f"| {r['head']} | {r['policy']} | {r['window'][0]}:{r['window'][1]} | {r['apart_mm']:.2f} "
                      f"| {r['loo']:.4f} |")
        else:
            print(f"\n(real jaw take skipped: needs {JAW_TAKE} and {MAKEHUMAN} from ../shared)")
    if args.json:
        Path(args.json).write_text(json.dumps({"synthetic": rows, "real": real}, indent=1))
    print(f"\n({time.perf_counter() - t0:.0f} s)", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
