"""Animation benchmark (issue 4): whole takes, accuracy and speed.

1. Per-frame RMS against the ground truth on the synthetic take (the bundled 10 s take:
   an actor with head motion, 0.3 mm marker noise and 1 % dropouts drives another
   identity), with and without head stabilisation and retargeting, and with anchors.
2. Frames per second for a 3,000-frame take on the 11,248-vertex surface with about 100 and
   about 300 markers, against this machine's own float32 matrix product of the same shapes
   measured in the same run.
3. The cost of a frame with 10 % of its markers missing relative to a complete frame
   (target: at most 3x), one frame at a time and in a 3,000-frame batch in which every frame
   has its own pattern of missing markers (the worst case: no pattern is reused).

    python benchmarks/bench_animation.py [--frames 3000] [--markdown docs/benchmarks/animation.md]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

import facedrive as fd
from facedrive.animate import animate_take
from facedrive.datasets import load_face_model, static_vertices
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
    synthetic = synthesize_take(seed=7, duration_s=n_frames / 30.0, fps=30.0, n_markers=n_markers)
    mesh = model.mesh(synthetic.target_neutral(model))
    neutral = f"{synthetic.neutral_frames.start}:{synthetic.neutral_frames.stop}"
    result = animate_take(mesh, synthetic.take, synthetic.marker_map, neutral_frames=neutral)
    t_pipeline = best_time(lambda: animate_take(mesh, synthetic.take, synthetic.marker_map, neutral_frames=neutral), 2)
    drv = result.driver  # float32 operator, as animate uses
    markers = result.markers
    complete = synthetic.ground_truth(model)[:, markers].astype(np.float64)
    t_drive = best_time(lambda: drv.drive(complete))
    K = drv._K
    lhs = np.random.default_rng(0).standard_normal((3 * n_frames, K.shape[0])).astype(np.float32)
    t_gemm = best_time(lambda: lhs @ K)
    return {"n_markers": int(len(markers)), "n_frames": n_frames, "setup_s": result.timings["setup"],
            "drive_s": t_drive, "fps_drive": n_frames / t_drive, "pipeline_s": t_pipeline - result.timings["setup"],
            "fps_pipeline": n_frames / (t_pipeline - result.timings["setup"]),
            "gemm_s": t_gemm, "fraction_of_gemm": t_gemm / t_drive,
            "missing_in_take": float(np.isnan(synthetic.take.positions).mean())}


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
        holed = y.copy()
        n_miss = len(markers) // 10
        for f in range(n_frames):  # a different pattern in every frame
            holed[f, rng.choice(len(markers), n_miss, replace=False)] = np.nan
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


def markdown(acc, thr, miss, n_frames) -> str:
    lines = ["# Animation benchmark", "", "Generated by `python benchmarks/bench_animation.py`. Times are the best of "
             "repeats on a shared 2-core machine; ratios are measured in the same run.", "",
             "## Per-frame RMS on the bundled synthetic take (cm)", "",
             "300 frames at 30 fps, 100 markers, head motion up to 10 degrees and 2 cm, 0.3 mm marker noise, "
             "about 1 % of samples missing; the driven mesh is another ICT identity (ground truth: the take's "
             "expression weights on it).", "", "| case | mean | median | max |", "|---|---|---|---|"]
    lines += [f"| {r['case']} | {r['mean']:.4f} | {r['median']:.4f} | {r['max']:.4f} |" for r in acc]
    lines += ["", f"## Throughput, {n_frames}-frame take, 11,248 vertices", "",
              "| markers | set-up (s) | drive (s) | frames/s (drive) | frames/s (whole pipeline, no set-up) | "
              "float32 product (s) | drive / product rate |", "|---|---|---|---|---|---|---|"]
    for t in thr:
        lines.append(f"| {t['n_markers']} | {t['setup_s']:.2f} | {t['drive_s']:.3f} | {t['fps_drive']:.0f} | "
                     f"{t['fps_pipeline']:.0f} | {t['gemm_s']:.3f} | {100 * t['fraction_of_gemm']:.0f} % |")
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
    ap.add_argument("--markdown", type=Path)
    args = ap.parse_args()
    model = load_face_model()
    acc = accuracy(model)
    thr = [throughput(model, args.frames, n) for n in (100, 300)]
    miss = missing_cost(model, args.frames)
    report = markdown(acc, thr, miss, args.frames)
    print(report)
    if args.markdown:
        args.markdown.parent.mkdir(parents=True, exist_ok=True)
        args.markdown.write_text(report)


if __name__ == "__main__":
    main()
