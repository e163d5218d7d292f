"""Core benchmark (issue 2): accuracy of every SSLPA configuration and the speed of each stage.

On the 11,248-vertex ICT skin with the 68 Multi-PIE landmarks plus 200 random feature
vertices, over seeded source/target pairs (a random identity; a random mix of 1-4
expressions):

1. mean RMS for each patch kind x method x dim x formulation;
2. alignment-matrix build time against a per-patch Python loop like scikit-learn's
   (target: >= 50x faster and < 0.2 s);
3. set-up time (patches, alignment matrix, factorisation, operator) and one-frame time,
   with each factorisation backend;
4. throughput of a 3,000-frame batch against this machine's own float32 matrix product of
   the same shapes, measured in the same run (target: >= 70 %).

Times are the best of several repeats; ratios are what to compare across machines.

    python benchmarks/bench_core.py                 # 10 pairs, all configurations
    python benchmarks/bench_core.py --pairs 3 --quick
    python benchmarks/bench_core.py --markdown docs/benchmarks/core.md
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
import scipy.sparse as sp

import facedrive as fd
from facedrive.factor import available_solvers
from facedrive.datasets import load_face_model, sample_pair
from timing import best_time  # benchmarks/timing.py

PATCH_KINDS = [("one-ring", {}), ("face-ring", {}), ("2-ring", {"patches": "k-ring", "k": 2})]
METHODS = [("lle", None), ("ltsa", 1), ("ltsa", 2), ("ltsa", 3)]
FORMULATIONS = ["absolute", "displacement"]


def feature_vertices(model, seed: int, n_random: int = 200) -> np.ndarray:
    """The 68 landmarks plus ``n_random`` other skin vertices, drawn with ``seed``."""
    rng = np.random.default_rng(10_000 + seed)
    rest = np.setdiff1d(np.arange(model.n_vertices), model.landmarks)
    return np.concatenate([model.landmarks, rng.choice(rest, size=n_random, replace=False)])


# ----------------------------------------------------------------------------- accuracy


def accuracy_grid(model, n_pairs: int, quick: bool) -> list[dict]:
    rows = []
    kinds = PATCH_KINDS[1:2] if quick else PATCH_KINDS
    pairs = [sample_pair(model, seed) for seed in range(n_pairs)]
    markers = [feature_vertices(model, seed) for seed in range(n_pairs)]
    untouched = [fd.rms(p.source, p.target) for p in pairs]
    rows.append({"patches": "-", "method": "source (no driving)", "dim": "-", "formulation": "-",
                 "rms_mean": float(np.mean(untouched)), "rms_std": float(np.std(untouched))})
    for kind_name, kind_kw in kinds:
        patch_kw = kind_kw or {"patches": kind_name}
        for method, dim in METHODS:
            for form in FORMULATIONS:
                errs = []
                try:
                    for pair, mk in zip(pairs, markers, strict=True):
                        kw = dict(patch_kw, method=method, formulation=form)
                        if dim is not None:
                            kw["dim"] = dim
                        drv = fd.FaceDriver(model.mesh(pair.source), mk, **kw)
                        errs.append(fd.rms(drv.drive(pair.target[mk]), pair.target))
                except fd.FaceDriveError as exc:  # a configuration whose system is singular
                    rows.append({"patches": kind_name, "method": method, "dim": dim if dim else "-",
                                 "formulation": form, "rms_mean": float("nan"), "rms_std": float("nan"),
                                 "failed": str(exc)[:80]})
                    print(f"  {kind_name:9s} {method:4s} d={dim or '-'} {form:12s} FAILED: {exc}", file=sys.stderr)
                    continue
                rows.append({"patches": kind_name, "method": method, "dim": dim if dim else "-", "formulation": form,
                             "rms_mean": float(np.mean(errs)), "rms_std": float(np.std(errs)), "per_pair": errs})
                print(f"  {kind_name:9s} {method:4s} d={dim or '-'} {form:12s} rms {np.mean(errs):.5f} "
                      f"+- {np.std(errs):.5f}", file=sys.stderr)
    return rows


# ----------------------------------------------------------------------------- speed


def loop_alignment_matrix(x: np.ndarray, patches: fd.Patches, dim: int) -> sp.csr_matrix:
    """The reference: one Python iteration per patch, as scikit-learn's LTSA builds M.

    This is the lean version of that loop (triplets collected in lists, one sparse
    conversion at the end); scikit-learn itself writes into a LIL matrix inside the loop,
    which is slower still.
    """
    rows, cols, vals = [], [], []
    for patch in patches:
        xi = x[patch] - x[patch].mean(axis=0)
        u = np.linalg.svd(xi, full_matrices=False)[0][:, :dim]
        size = len(patch)
        local = np.eye(size) - 1.0 / size - u @ u.T
        rr, cc = np.meshgrid(patch, patch, indexing="ij")
        rows.append(rr.ravel())
        cols.append(cc.ravel())
        vals.append(local.ravel())
    n = len(x)
    return sp.coo_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(n, n)).tocsr()


def sklearn_style_alignment_matrix(x: np.ndarray, patches: fd.Patches, dim: int) -> sp.csr_matrix:
    """scikit-learn's own LTSA loop (sklearn/manifold/_locally_linear.py, method "ltsa"),
    given our patches as its neighbourhoods: full SVD per patch, written into a LIL matrix."""
    from scipy.linalg import svd

    n = len(x)
    M = sp.lil_array((n, n), dtype=np.float64)
    for patch in patches:
        k = len(patch)
        xi = x[patch] - x[patch].mean(0)
        v = svd(xi, full_matrices=True)[0]
        gi = np.zeros((k, dim + 1))
        gi[:, 1:] = v[:, :dim]
        gi[:, 0] = 1.0 / np.sqrt(k)
        nbrs_x, nbrs_y = np.meshgrid(patch, patch)
        M[nbrs_x, nbrs_y] -= gi @ gi.T
        M[patch, patch] += np.ones(k)
    return M.tocsr()


def speed(model, n_frames: int, repeats: int) -> dict:
    pair = sample_pair(model, 0)
    mk = feature_vertices(model, 0)
    mesh = model.mesh(pair.source)
    P = fd.patches(mesh, kind="face-ring")
    x = mesh.vertices
    out: dict = {"n_vertices": int(mesh.n_vertices), "n_markers": int(len(mk)), "n_frames": n_frames}

    # cold: fresh patches each time, so the assembly plan is rebuilt too; warm: plan reused
    cold = best_time(lambda: fd.alignment_matrix(x, fd.patches(mesh, kind="face-ring"), method="ltsa", dim=2), repeats)
    warm = best_time(lambda: fd.alignment_matrix(x, P, method="ltsa", dim=2), repeats)
    loop = best_time(lambda: loop_alignment_matrix(x, P, 2), max(1, repeats // 2))
    t0 = time.perf_counter()
    L_skl = sklearn_style_alignment_matrix(x, P, 2)
    sklearn_loop = time.perf_counter() - t0
    L_vec = fd.alignment_matrix(x, P, method="ltsa", dim=2)
    L_loop = loop_alignment_matrix(x, P, 2)
    out["alignment"] = {"cold_s": cold, "warm_s": warm, "lean_loop_s": loop, "sklearn_loop_s": sklearn_loop,
                        "speedup_vs_sklearn_loop_cold": sklearn_loop / cold,
                        "speedup_vs_lean_loop_cold": loop / cold, "speedup_vs_lean_loop_warm": loop / warm,
                        "max_abs_difference": float(max(abs(L_vec - L_loop).max(), abs(L_vec - L_skl).max()))}
    out["patches_s"] = best_time(lambda: fd.patches(mesh, kind="face-ring"), repeats)

    rng = np.random.default_rng(1)
    frames = (pair.target[mk][None] + 0.01 * rng.standard_normal((n_frames, len(mk), 3)))
    one = frames[0]
    out["setup"] = {}
    for solver in available_solvers():  # every installed backend, fastest first
        t_setup = best_time(lambda solver=solver: fd.FaceDriver(mesh, mk, solver=solver), max(1, repeats // 2))
        t_setup_nop = best_time(lambda solver=solver: fd.FaceDriver(mesh, mk, solver=solver, operator=False), max(1, repeats // 2))
        drv_nop = fd.FaceDriver(mesh, mk, solver=solver, operator=False)
        t_frame_solve = best_time(lambda drv_nop=drv_nop: drv_nop.drive(one), repeats)
        out["setup"][solver] = {"setup_with_operator_s": t_setup, "setup_factor_only_s": t_setup_nop,
                                "frame_by_triangular_solves_s": t_frame_solve}
    drv = fd.FaceDriver(mesh, mk)
    out["frame_by_operator_s"] = best_time(lambda: drv.drive(one), repeats * 4)

    # batch throughput against the same-shape float32 product measured now
    drv32 = fd.FaceDriver(mesh, mk, dtype="float32")
    K = drv32._K  # (m+3, N) float32, the operator the batch path multiplies by
    lhs = np.random.default_rng(2).standard_normal((3 * n_frames, K.shape[0])).astype(np.float32)
    t_gemm = best_time(lambda: lhs @ K, repeats)
    t_batch32 = best_time(lambda: drv32.drive(frames), repeats)
    t_batch64 = best_time(lambda: drv.drive(frames), max(1, repeats // 2))
    flops = 2.0 * lhs.shape[0] * K.shape[0] * K.shape[1]
    out["batch"] = {
        "gemm_float32_s": t_gemm, "gemm_gflops": flops / t_gemm / 1e9,
        "drive_float32_s": t_batch32, "drive_float64_s": t_batch64,
        "frames_per_s_float32": n_frames / t_batch32, "frames_per_s_float64": n_frames / t_batch64,
        "fraction_of_gemm_rate": t_gemm / t_batch32,
        "gemm_shape": f"({lhs.shape[0]} x {K.shape[0]}) @ ({K.shape[0]} x {K.shape[1]})",
    }
    return out


# ----------------------------------------------------------------------------- report


def markdown(acc: list[dict], spd: dict, n_pairs: int) -> str:
    lines = ["# Core benchmark", "",
             f"ICT skin, {spd['n_vertices']} vertices; {spd['n_markers']} feature vertices (68 Multi-PIE landmarks + "
             f"200 random, seeded per pair); {n_pairs} seeded pairs (random identity, random mix of 1-4 expressions); "
             "beta = 10. Generated by `python benchmarks/bench_core.py`.", "",
             "## Accuracy: mean RMS (cm) per configuration", "",
             "| patches | method | dim | formulation | mean RMS | std |", "|---|---|---|---|---|---|"]
    for r in acc:
        if "failed" in r:
            lines.append(f"| {r['patches']} | {r['method']} | {r['dim']} | {r['formulation']} | singular system | - |")
            continue
        lines.append(f"| {r['patches']} | {r['method']} | {r['dim']} | {r['formulation']} | {r['rms_mean']:.5f} | "
                     f"{r['rms_std']:.5f} |")
    a, s, b = spd["alignment"], spd["setup"], spd["batch"]
    lines += ["", "## Speed (best of repeats; ratios are measured in the same run)", "",
              "| measure | value |", "|---|---|",
              f"| face-ring patches | {1e3 * spd['patches_s']:.1f} ms |",
              f"| alignment matrix (LTSA d=2), vectorised, cold (new patches + assembly plan) | {1e3 * a['cold_s']:.1f} ms |",
              f"| alignment matrix, vectorised, warm (assembly plan of the patches reused) | {1e3 * a['warm_s']:.1f} ms |",
              f"| alignment matrix, scikit-learn's per-patch loop (SVD, LIL matrix) | {1e3 * a['sklearn_loop_s']:.0f} ms |",
              f"| alignment matrix, lean per-patch loop (SVD, triplet lists) | {1e3 * a['lean_loop_s']:.0f} ms |",
              f"| speed-up vs scikit-learn's loop, cold (target >= 50x, < 0.2 s) | {a['speedup_vs_sklearn_loop_cold']:.0f}x |",
              f"| speed-up vs the lean loop, cold / warm | {a['speedup_vs_lean_loop_cold']:.1f}x / "
              f"{a['speedup_vs_lean_loop_warm']:.1f}x |",
              f"| largest difference between the three matrices | {a['max_abs_difference']:.1e} |"]
    for solver, v in s.items():
        lines += [f"| set-up with {solver}: factor only | {v['setup_factor_only_s']:.3f} s |",
                  f"| set-up with {solver}: factor + N x m operator | {v['setup_with_operator_s']:.3f} s |",
                  f"| one frame by triangular solves ({solver}) | {1e3 * v['frame_by_triangular_solves_s']:.2f} ms |"]
    lines += [f"| one frame by the operator (float64) | {1e3 * spd['frame_by_operator_s']:.3f} ms |",
              f"| {spd['n_frames']}-frame batch, float32 | {b['drive_float32_s']:.3f} s "
              f"({b['frames_per_s_float32']:.0f} frames/s) |",
              f"| {spd['n_frames']}-frame batch, float64 | {b['drive_float64_s']:.3f} s "
              f"({b['frames_per_s_float64']:.0f} frames/s) |",
              f"| float32 product {b['gemm_shape']} | {b['gemm_float32_s']:.3f} s ({b['gemm_gflops']:.1f} GFLOP/s) |",
              f"| batch throughput / product rate (target >= 70 %) | {100 * b['fraction_of_gemm_rate']:.0f} % |", ""]
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--pairs", type=int, default=10, help="seeded source/target pairs (default 10)")
    ap.add_argument("--frames", type=int, default=3000, help="frames in the throughput batch (default 3000)")
    ap.add_argument("--repeats", type=int, default=5, help="timing repeats, best taken (default 5)")
    ap.add_argument("--quick", action="store_true", help="face-ring patches only in the accuracy grid")
    ap.add_argument("--skip-accuracy", action="store_true")
    ap.add_argument("--markdown", type=Path, help="write the report here")
    ap.add_argument("--json", type=Path, help="write the raw numbers here")
    args = ap.parse_args()
    model = load_face_model()
    acc = [] if args.skip_accuracy else accuracy_grid(model, args.pairs, args.quick)
    spd = speed(model, args.frames, args.repeats)
    report = markdown(acc, spd, args.pairs)
    print(report)
    if args.markdown:
        args.markdown.parent.mkdir(parents=True, exist_ok=True)
        args.markdown.write_text(report)
    if args.json:
        args.json.write_text(json.dumps({"accuracy": acc, "speed": spd}, indent=1))


if __name__ == "__main__":
    main()
