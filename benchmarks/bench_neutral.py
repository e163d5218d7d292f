"""Which automatic neutral: every policy of choose_neutral_frames against the exact neutral frames.

Synthetic takes (seeded, :func:`facedrive.motion.synthesize_take`): the actor is another
ICT identity than the mesh (identity seeds 3, 4, ... against the mesh's 2), head motion,
0.1 mm marker noise, 5 % dropouts, 100 markers, 30 fps.

* *expressive* takes: held smiles, brow raises and lip purses, at rest only in one hold of
  10 % .. 90 % of the take, at its start, middle or end;
* *talk* takes: speech, blinks and occasional smiles after a 1 s opening hold (the face
  rests for much of the take; the bundled take is one).

Each take is animated on the mesh (SSLPA-LTSA, automatic anchors, one driver built once
and shared) with the neutral each policy chooses and with the exact neutral frames (the
oracle); the score is the mean over frames of the per-frame RMS (cm) over all vertices
against the ground truth. "hit" counts the takes where the policy's window lies inside the
true hold.

The real jaw take (../shared/data/animface/jaw.c3d, skipped with a message when absent) is
registered on the ICT and MakeHuman heads as benchmarks/bench_real_captures.py does; it has
no truth, so the table gives each policy's window, the RMS distance (mm) of its pose from
the default's, and the leave-one-marker-out RMS (cm) of SSLPA-LTSA with that neutral.

    nice -n 10 python benchmarks/bench_neutral.py [--seeds 2] [--duration 10] [--no-real]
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
FRACTIONS = (0.1, 0.3, 0.5, 0.7, 0.9)
MESH_IDENTITY = 2


def _stabilised_driving_positions(take, marker_map, mesh):
    """The driving markers as animate_take stabilises them (default stable markers, mesh units cm)."""
    from facedrive.motion import resolve_marker_map, stabilise

    columns, binding = resolve_marker_map(take, marker_map, mesh)
    cm = take.to_units("cm").to_up_axis("y")
    return stabilise(cm).positions[:, columns], binding.points(mesh.vertices)


def _inside(window: slice, truth: slice) -> bool:
    return truth.start <= window.start and window.stop <= truth.stop


def synthetic_rows(seeds: int, duration: float, report) -> list[dict]:
    from facedrive.animate import animate_take, build_driver
    from facedrive.datasets import load_face_model
    from facedrive.motion import synthesize_take
    from facedrive.motion.auto import NEUTRAL_POLICIES, choose_neutral_frames
    from facedrive.motion.synthetic import NEUTRAL_PLACES

    model = load_face_model()
    cases = [("talk", None, None, s) for s in range(seeds)]
    cases += [("expressive", f, at, s) for f in FRACTIONS for at in NEUTRAL_PLACES for s in range(seeds)]
    rows, driver, mesh = [], None, None
    for performance, fraction, place, seed in cases:
        options = dict(performance=performance) if performance == "talk" else dict(
            performance=performance, neutral_fraction=fraction, neutral_at=place)
        synthetic = synthesize_take(seed=100 + seed, duration_s=duration, noise_mm=0.1, dropout_rate=0.05,
                                    actor_identity_seed=3 + seed, target_identity_seed=MESH_IDENTITY,
                                    model=model, **options)
        if mesh is None:  # one mesh (identity 2), one driver for every take
            mesh = model.mesh(synthetic.target_neutral(model))
            prepared = animate_take(mesh, synthetic.take, synthetic.marker_map, prepare_only=True,
                                    neutral_frames=synthetic.neutral_frames)
            driver = build_driver("sslpa-ltsa", mesh, prepared.binding, prepared.anchors, {})
        truth = synthetic.ground_truth(model)
        positions, mesh_points = _stabilised_driving_positions(synthetic.take, synthetic.marker_map, mesh)
        choice = choose_neutral_frames(positions, synthetic.take.frame_rate, mesh_points=mesh_points)
        windows = {**choice.candidates, "oracle": synthetic.neutral_frames}
        row = {"performance": performance, "fraction": fraction, "place": place, "seed": seed,
               "windows": {k: [v.start, v.stop] for k, v in windows.items()}, "rms": {}, "hit": {}}
        for name, window in windows.items():
            result = animate_take(mesh, synthetic.take, synthetic.marker_map, neutral_frames=window, driver=driver)
            per_frame = np.sqrt(((result.frames - truth) ** 2).sum(axis=2).mean(axis=1))
            row["rms"][name] = float(per_frame.mean())
            row["hit"][name] = _inside(window, synthetic.neutral_frames)
        # the bench's stabilisation must be animate's: its automatic choice is the default candidate
        auto = animate_take(mesh, synthetic.take, synthetic.marker_map, prepare_only=True)
        default_text = next(c for c in auto.choices if c.startswith("neutral frames"))
        chosen = choice.candidates[NEUTRAL_POLICIES[0]]
        assert f": {chosen.start}:{chosen.stop}," in default_text, (default_text, chosen)
        row["disagree"] = bool(choice.disagreeing)
        row["confidence"] = choice.confidence
        rows.append(row)
        report(f"{performance} {fraction} {place} seed {seed}: " + ", ".join(
            f"{k} {v:.4f}" for k, v in row["rms"].items()))
    return rows


def real_rows(report) -> list[dict]:
    from facedrive.datasets import load_face_model
    from facedrive.evaluate import leave_one_out
    from facedrive.mesh import load_mesh
    from facedrive.motion import read_take
    from facedrive.motion.auto import NEUTRAL_POLICIES, choose_neutral_frames
    from facedrive.register import register_markers

    take = read_take(JAW_TAKE)
    heads = {"ict": load_face_model().mesh(), "makehuman": load_mesh(MAKEHUMAN)}
    rows = []
    for head, mesh in heads.items():
        landmarks = json.loads((ROOT / "benchmarks" / "data" / f"landmarks_{head}.json").read_text())
        mapping = register_markers(mesh, take, landmarks).mapping
        from facedrive.animate import animate_take

        prepared = animate_take(mesh, take, mapping, prepare_only=True, neutral_frames="0:1")
        # the stabilised driving markers, as animate_take makes them (automatic stable markers here)
        from facedrive.motion import resolve_marker_map, stabilise
        from facedrive.motion.auto import choose_stable_markers

        columns, binding = resolve_marker_map(take, mapping, mesh)
        cm = take.to_units("cm").to_up_axis("y")
        positions = stabilise(cm, stable_markers=choose_stable_markers(cm).names).positions[:, columns]
        del prepared
        choice = choose_neutral_frames(positions, take.frame_rate, mesh_points=binding.points(mesh.vertices))
        default_pose = np.nanmean(positions[choice.candidates[NEUTRAL_POLICIES[0]]], axis=0)
        for name in [p for p in NEUTRAL_POLICIES if p in choice.candidates]:
            window = choice.candidates[name]
            pose = np.nanmean(positions[window], axis=0)
            cv = leave_one_out(mesh, take, mapping, frame_step=20, neutral_frames=window)
            rows.append({"head": head, "policy": name, "window": [window.start, window.stop],
                         "apart_mm": 10.0 * float(np.sqrt(((pose - default_pose) ** 2).sum(axis=1).mean())),
                         "loo": float(cv.rms), "confidence": choice.confidence if name == choice.policy else None})
            report(f"jaw on {head}: {rows[-1]}")
    return rows


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=2, help="actor identities (and motion seeds) per case")
    parser.add_argument("--duration", type=float, default=10.0, help="seconds per synthetic take")
    parser.add_argument("--no-real", action="store_true", help="skip the real jaw take")
    parser.add_argument("--json", default=None, help="also write the rows to this JSON file")
    args = parser.parse_args(argv)
    from facedrive.motion.auto import NEUTRAL_POLICIES

    def report(text):
        print(f"  {text}", file=sys.stderr, flush=True)

    t0 = time.perf_counter()
    rows = synthetic_rows(args.seeds, args.duration, report)
    policies = [*NEUTRAL_POLICIES, "oracle"]
    print(f"Synthetic takes ({args.duration:g} s at 30 fps, {args.seeds} actor identities per case, mesh identity "
          f"{MESH_IDENTITY}): mean per-frame RMS against the truth (cm), SSLPA-LTSA, automatic anchors")
    print()
    print("| case | " + " | ".join(policies) + " |")
    print("|---|" + "---|" * len(policies))
    groups = [("talk (rests most of the take)", lambda r: r["performance"] == "talk")]
    groups += [(f"expressive, neutral {int(100 * f)} %", lambda r, f=f: r["fraction"] == f) for f in FRACTIONS]
    groups += [(f"expressive, neutral at the {p}", lambda r, p=p: r["place"] == p) for p in ("start", "middle", "end")]
    groups += [("all takes", lambda r: True)]
    for label, keep in groups:
        chosen = [r for r in rows if keep(r)]
        means = {p: np.mean([r["rms"][p] for r in chosen]) for p in policies}
        print(f"| {label} ({len(chosen)}) | " + " | ".join(f"{means[p]:.4f}" for p in policies) + " |")
    print()
    worst = {p: max(r["rms"][p] / r["rms"]["oracle"] for r in rows) for p in NEUTRAL_POLICIES}
    hits = {p: sum(r["hit"][p] for r in rows) for p in NEUTRAL_POLICIES}
    print("| policy | window inside the true hold | worst take / oracle | mean take / oracle |")
    print("|---|---|---|---|")
    for p in NEUTRAL_POLICIES:
        mean_ratio = np.mean([r["rms"][p] / r["rms"]["oracle"] for r in rows])
        print(f"| {p} | {hits[p]} of {len(rows)} | {worst[p]:.2f}x | {mean_ratio:.2f}x |")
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
