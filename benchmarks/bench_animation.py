"""Animation benchmark (issue 4): whole takes, accuracy and speed.

1. Per-frame RMS against the ground truth on the synthetic take (the bundled 10 s take:
   an actor with head motion, 0.3 mm marker noise and 1 % dropouts drives another
   identity), with and without head stabilisation and retargeting, and with anchors.
2. A 3,000-frame float32 take on the 11,248-vertex head with 268 markers (as
   benchmarks/bench_scale.py makes them) against the plain float32 (3F, m) x (m, N) product,
   complete and with 10 % of the samples missing (independently per frame, and in occlusion
   runs), all cases alternated in one process, fastest of ``--repeats`` (targets: at least
   90 % of the product's rate; missing markers at most 1.3x the complete take).
3. Frames per second of the whole pipeline (animate_take) with about 100 and 300 markers.
4. The cost of a frame with 10 % of its markers missing relative to a complete frame
   (target: at most 3x), one frame at a time and in a 3,000-frame batch in which every frame
   has its own pattern of missing markers (the worst case: no pattern is reused).

    python benchmarks/bench_animation.py [--frames 3000] [--repeats 5] [--markdown docs/benchmarks/animation.md]
    python benchmarks/bench_animation.py --rate-only      # section 2 alone, a minute
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

import facedrive as fd
from facedrive.animate import animate_take
from facedrive.datasets import load_face_model, random_features, static_vertices
from facedrive.motion import load_bundled_take, synthesize_take
from timing import best_time  # benchmarks/timing.py


def per_frame_rms(frames, truth) -> np.ndarray:
    return np.sqrt(((np.asarray(frames, dtype=np.float64) - truth) ** 2).sum(axis=2).mean(axis=1))


def accuracy(model) -> list[dict]:
    synthetic = load_bundled_take()
    mesh = model.mesh(synthetic.target_neutral(model))
    truth = synthetic.ground_truth(model)
    anchors = static_vertices(model, exclude=list(synthetic.marker_map.values()))
    neutral = f"{synthetic.neutral_frames.start}:{synthetic.neutral_frames.stop}"
    rows = [{"case": "undriven neutral of the driven identity", **_stats(per_frame_rms(
        np.broadcast_to(mesh.vertices, truth.shape), truth))}]
    cases = [
        ("stabilised + retargeted (global scale) + 48 anchors", dict(anchors=anchors)),
        ("stabilised + retargeted (global scale)", {}),
        ("stabilised + retargeted (per-region scale)", dict(retarget="region", regions={
            r: [synthetic.marker_set.names[i] for i in cols]
            for r, cols in synthetic.marker_set.region_columns().items()})),
        ("stabilised, not retargeted", dict(retarget=None)),
        ("retargeted, not stabilised", dict(stabilise=False)),
        ("neither", dict(stabilise=False, retarget=None)),
    ]
    for label, kw in cases:
        result = animate_take(mesh, synthetic.take, synthetic.marker_map, neutral_frames=neutral, **kw)
        rows.append({"case": label, **_stats(per_frame_rms(result.frames, truth))})
        print(f"  {label}: {rows[-1]['mean']:.4f} cm", file=sys.stderr)
    # the same pipeline fed the exact feature-vertex positions: what the driver alone loses
    markers = np.array(list(synthetic.marker_map.values()))
    drv = fd.FaceDriver(mesh, markers, anchors=anchors)
    rows.append({"case": "driver alone: exact feature positions, 48 anchors", **_stats(
        per_frame_rms(drv.drive(truth[:, markers]), truth))})
    return rows


def _stats(e: np.ndarray) -> dict:
    return {"mean": float(e.mean()), "median": float(np.median(e)), "max": float(e.max())}


def throughput(model, n_frames: int, n_markers: int) -> dict:
    """The whole pipeline (animate_take) on a synthetic take, and its driver's frames/s."""
    synthetic = synthesize_take(seed=7, duration_s=n_frames / 30.0, fps=30.0, n_markers=n_markers)
    mesh = model.mesh(synthetic.target_neutral(model))
    neutral = f"{synthetic.neutral_frames.start}:{synthetic.neutral_frames.stop}"
    result = animate_take(mesh, synthetic.take, synthetic.marker_map, neutral_frames=neutral)
    t_pipeline = best_time(lambda: animate_take(mesh, synthetic.take, synthetic.marker_map, neutral_frames=neutral), 2)
    drv = result.driver  # float32 operator, as animate uses
    complete = synthetic.ground_truth(model)[:, result.markers].astype(np.float64)
    t_drive = best_time(lambda: drv.drive(complete))
    return {"n_markers": int(len(result.markers)), "n_frames": n_frames, "setup_s": result.timings["setup"],
            "drive_s": t_drive, "fps_drive": n_frames / t_drive, "pipeline_s": t_pipeline - result.timings["setup"],
            "fps_pipeline": n_frames / (t_pipeline - result.timings["setup"]),
            "missing_in_take": float(np.isnan(synthetic.take.positions).mean())}


def occlusion_runs(rng, n_frames: int, n_markers: int, fraction: float, mean_run: float) -> np.ndarray:
    """(frames, markers) bool: each marker hidden in runs of mean length ``mean_run`` frames, ``fraction``
    of the time (a two-state Markov chain per marker, started in its stationary distribution)."""
    hide = fraction / ((1 - fraction) * mean_run)  # per-frame chance that a visible marker disappears
    show = 1.0 / mean_run
    hidden = np.empty((n_frames, n_markers), dtype=bool)
    hidden[0] = rng.random(n_markers) < fraction
    flips = rng.random((n_frames, n_markers))
    for f in range(1, n_frames):  # data generation, not the measured path
        hidden[f] = np.where(hidden[f - 1], flips[f] >= show, flips[f] < hide)
    return hidden


def take_rate(model, n_frames: int, repeats: int) -> dict:
    """drive() of a whole float32 take against the plain (3F, m) x (m, N) float32 product, 268 markers.

    Markers as benchmarks/bench_scale.py makes them (68 landmarks + 200 seeded random
    vertices). Complete frames, 10 % of the samples missing independently (every frame its
    own pattern: nothing to share) and 10 % missing in occlusion runs of 30 frames, all
    alternated ``repeats`` times in this process; the fastest of each.
    """
    pair = fd.datasets.sample_pair(model, 0)
    landmarks = model.landmarks
    markers = np.unique(np.concatenate([landmarks, random_features(model.n_vertices, 200, 0, exclude=landmarks)]))
    m = len(markers)
    drv = fd.FaceDriver(model.mesh(pair.source), markers, dtype="float32")
    rng = np.random.default_rng(11)
    complete = pair.target[markers][None] + 0.01 * rng.standard_normal((n_frames, m, 3))
    independent = complete.copy()
    independent[rng.random((n_frames, m)) < 0.1] = np.nan
    runs = complete.copy()
    runs[occlusion_runs(rng, n_frames, m, 0.1, 30.0)] = np.nan
    lhs = rng.standard_normal((3 * n_frames, m)).astype(np.float32)
    K = np.ascontiguousarray(drv.affine_operator()[0].T, dtype=np.float32)  # (m, N)
    drv.drive(independent[:2], missing="solve")  # the m x m imputation blocks are made once, at first need
    cases = {"product": lambda: lhs @ K, "complete": lambda: drv.drive(complete),
             "independent": lambda: drv.drive(independent, missing="solve"),
             "runs": lambda: drv.drive(runs, missing="solve")}
    times = {name: [] for name in cases}
    for _ in range(repeats):
        for name, fn in cases.items():
            times[name].append(best_time(fn, 1))
    best = {name: min(t) for name, t in times.items()}
    patterns = {name: len(np.unique(np.isnan(arr[:, :, 0]), axis=0)) for name, arr in
                (("independent", independent), ("runs", runs))}
    return {"n_frames": n_frames, "n_markers": m, "n_vertices": model.n_vertices, "repeats": repeats,
            "best_s": best, "all_s": times, "rate_of_product": best["product"] / best["complete"],
            "independent_ratio": best["independent"] / best["complete"], "runs_ratio": best["runs"] / best["complete"],
            "patterns": patterns, "missing_fraction": {"independent": float(np.isnan(independent).mean()),
                                                       "runs": float(np.isnan(runs).mean())}}


def missing_cost(model, n_frames: int) -> dict:
    rng = np.random.default_rng(3)
    pair = fd.datasets.sample_pair(model, 0)
    rest = np.setdiff1d(np.arange(model.n_vertices), model.landmarks)
    markers = np.concatenate([model.landmarks, rng.choice(rest, 32, replace=False)])  # 100 markers
    mesh = model.mesh(pair.source)
    out = {}
    for label, dtype in (("float32", "float32"), ("float64", "float64")):
        drv = fd.FaceDriver(mesh, markers, dtype=dtype)
        y = pair.target[markers][None] + 0.01 * rng.standard_normal((n_frames, len(markers), 3))
        n_miss = len(markers) // 10
        holed = y.copy()
        chosen = np.argsort(rng.random((n_frames, len(markers))), axis=1)[:, :n_miss]  # a new pattern every frame
        holed[np.arange(n_frames)[:, None], chosen] = np.nan
        drv.drive(holed[:1], missing="solve")  # the m x m blocks are computed once, at first need
        t_full = best_time(lambda drv=drv, y=y: drv.drive(y))
        t_holed = best_time(lambda drv=drv, holed=holed: drv.drive(holed, missing="solve"))

        def one_by_one(batch, missing, drv=drv):
            for f in range(50):
                drv.drive(batch[f], missing=missing)

        t_one_full = best_time(lambda y=y: one_by_one(y, "error")) / 50
        t_one_holed = best_time(lambda holed=holed: one_by_one(holed, "solve")) / 50
        out[label] = {"batch_complete_s": t_full, "batch_missing_s": t_holed, "batch_ratio": t_holed / t_full,
                      "frame_complete_ms": 1e3 * t_one_full, "frame_missing_ms": 1e3 * t_one_holed,
                      "frame_ratio": t_one_holed / t_one_full, "n_missing": n_miss, "n_markers": int(len(markers))}
    return out


def markdown(acc, rate, thr, miss, n_frames) -> str:
    lines = ["# Animation benchmark", "", "Generated by `python benchmarks/bench_animation.py`. Times are the best of "
             "repeats on a shared 2-core machine; ratios are measured in the same run.", "",
             "## Per-frame RMS on the bundled synthetic take (cm)", "",
             "300 frames at 30 fps, 100 markers, head motion up to 10 degrees and 2 cm, 0.3 mm marker noise, "
             "about 1 % of samples missing; the driven mesh is another ICT identity (ground truth: the take's "
             "expression weights on it).", "", "| case | mean | median | max |", "|---|---|---|---|"]
    lines += [f"| {r['case']} | {r['mean']:.4f} | {r['median']:.4f} | {r['max']:.4f} |" for r in acc]
    b = rate["best_s"]
    lines += ["", f"## A whole take against the plain matrix product ({rate['n_frames']} frames, "
              f"{rate['n_vertices']:,} vertices, {rate['n_markers']} markers, float32)", "",
              "The reference is the plain float32 product of a (3F, m) by an (m, N) matrix, the least any "
              "operator-based driver must do. Each case was timed "
              f"{rate['repeats']} times, alternated in one process; the fastest is shown (all times in the JSON "
              "printed on stderr).", "",
              "| case | seconds | frames/s | against the product |", "|---|---|---|---|",
              f"| plain product (3F x m) @ (m x N) | {b['product']:.3f} | {rate['n_frames'] / b['product']:.0f} | "
              "1.00 |",
              f"| `drive`, complete frames | {b['complete']:.3f} | {rate['n_frames'] / b['complete']:.0f} | "
              f"{100 * rate['rate_of_product']:.0f} % of its rate |",
              f"| `drive(missing=\"solve\")`, {100 * rate['missing_fraction']['independent']:.1f} % of samples "
              f"missing independently ({rate['patterns']['independent']} distinct patterns) | {b['independent']:.3f} "
              f"| {rate['n_frames'] / b['independent']:.0f} | {rate['independent_ratio']:.2f}x the complete take |",
              f"| `drive(missing=\"solve\")`, {100 * rate['missing_fraction']['runs']:.1f} % missing in occlusion "
              f"runs of 30 frames on average ({rate['patterns']['runs']} distinct patterns) | {b['runs']:.3f} | "
              f"{rate['n_frames'] / b['runs']:.0f} | {rate['runs_ratio']:.2f}x the complete take |"]
    lines += ["", f"## Throughput of the whole pipeline, {n_frames}-frame synthetic take, 11,248 vertices", "",
              "| markers | set-up (s) | drive (s) | frames/s (drive) | frames/s (whole pipeline, no set-up) |",
              "|---|---|---|---|---|"]
    for t in thr:
        lines.append(f"| {t['n_markers']} | {t['setup_s']:.2f} | {t['drive_s']:.3f} | {t['fps_drive']:.0f} | "
                     f"{t['fps_pipeline']:.0f} |")
    lines += ["", "## A frame with 10 % of its markers missing, relative to a complete frame (target <= 3x)", "",
              "| operator | markers missing | one frame: complete / missing (ms) | ratio | "
              f"{n_frames}-frame batch, a new pattern every frame: complete / missing (s) | ratio |",
              "|---|---|---|---|---|---|"]
    for dtype, m in miss.items():
        lines.append(f"| {dtype} | {m['n_missing']} of {m['n_markers']} | {m['frame_complete_ms']:.3f} / "
                     f"{m['frame_missing_ms']:.3f} | {m['frame_ratio']:.2f}x | {m['batch_complete_s']:.3f} / "
                     f"{m['batch_missing_s']:.3f} | {m['batch_ratio']:.2f}x |")
    return "\n".join(lines) + "\n"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--frames", type=int, default=3000)
    ap.add_argument("--repeats", type=int, default=5, help="alternated repeats of the take-rate cases")
    ap.add_argument("--markdown", type=Path)
    ap.add_argument("--rate-only", action="store_true", help="only the take against the plain product")
    args = ap.parse_args()
    model = load_face_model()
    rate = take_rate(model, args.frames, args.repeats)
    print(json.dumps(rate, indent=1), file=sys.stderr)
    if args.rate_only:
        print(markdown([], rate, [], {}, args.frames))
        return
    acc = accuracy(model)
    thr = [throughput(model, args.frames, n) for n in (100, 300)]
    miss = missing_cost(model, args.frames)
    report = markdown(acc, rate, thr, miss, args.frames)
    print(report)
    if args.markdown:
        args.markdown.parent.mkdir(parents=True, exist_ok=True)
        args.markdown.write_text(report)


if __name__ == "__main__":
    main()
