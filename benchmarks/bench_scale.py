"""Scale benchmark (issue 10): film-resolution heads, streamed takes, batches of takes.

Heads: the ICT skin triangulated and subdivided 0..3 times by ``igl.upsample``
(11k, 45k, 179k, 714k vertices; :mod:`facedrive.datasets.subdivided`), driven with the 68
Multi-PIE landmarks plus 200 seeded random vertices (268 markers, all original vertices, so
the same markers at every size). Ground truth is the model's own expression carried
through the same subdivision, so the RMS is exact.

Every measurement runs in a fresh child process, so its peak resident memory
(``ru_maxrss``, the whole process: Python, numpy, the head, the solver) is its own. Wall and
CPU seconds are both reported: this machine is shared, and CPU seconds are what a quiet
machine would show. A baseline's child is stopped after ``--cap`` CPU seconds and reported as
capped. Our own measurements come first and the report is rewritten after each phase, so
a run cut short still reports what it measured.

1. per size: facedrive set-up split into stages (patches, alignment matrix, factorisation,
   operator) with the backend that ran, one frame, RMS, peak memory; one ``igl.harmonic``
   call (k = 2, the same markers, one frame) in the same run; every baseline's set-up,
   frame and RMS; the growth exponent of each set-up time, fitted over the sizes;
2. the float32 operator against float64 (largest difference, relative to the head's size);
3. streamed takes on the largest head (default 3,000 frames to NPZ, 300 to USD value clips): peak
   memory and frames/s;
4. ``facedrive batch``: throughput with 1 and 2 workers and the time spent shipping the
   driver against driving;
5. a 3,000-frame batch against the same-shape float32 product at 100 and 268 markers,
   alternated in one process: core.md (77 %) and animation.md (98 %) measured this
   fraction in different runs, at different markers.

    python benchmarks/bench_scale.py --markdown docs/benchmarks/scale.md --json docs/benchmarks/scale.json
    python benchmarks/bench_scale.py --levels 0 1 --stream-frames 300 --batch-takes 4      # a few minutes
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))  # benchmarks/timing.py, also in the child processes
SEED = 0
N_RANDOM = 200


# ----------------------------------------------------------------------------- child side


def _case(level: int):
    from facedrive.datasets import random_features, sample_pair
    from facedrive.datasets.subdivided import subdivided_head

    head = subdivided_head(level)
    pair = sample_pair(head.model, seed=SEED)
    landmarks = head.model.landmarks
    markers = np.unique(np.concatenate([landmarks, random_features(head.model.n_vertices, N_RANDOM, SEED,
                                                                   exclude=landmarks)]))
    source, target = head.mesh(pair.source), head.lift(pair.target)
    return head, source, target, markers


def _clock():
    return time.perf_counter(), time.process_time()


def _peak_gb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024 / 1e9  # Linux: kilobytes


def _stage_timer():
    """Wrap the set-up stages in place (this child only) to split the set-up time by stage."""
    import facedrive.alignment as alignment
    import facedrive.solve as solve

    stages: dict[str, float] = {}

    def wrap(owner, name, stage):
        original = getattr(owner, name, None)
        if original is None:
            return

        def timed(*args, **kwargs):
            t, c = time.perf_counter(), time.process_time()
            try:
                return original(*args, **kwargs)
            finally:
                stages[stage] = stages.get(stage, 0.0) + time.perf_counter() - t
                stages[stage + " (CPU-s)"] = stages.get(stage + " (CPU-s)", 0.0) + time.process_time() - c

        setattr(owner, name, timed)

    wrap(solve, "make_patches", "patches")
    wrap(solve, "alignment_matrix", "alignment")
    wrap(alignment, "ltsa_patch_matrices", "local matrices (in alignment)")
    wrap(solve.FaceDriver, "_active_vertices", "components")
    wrap(solve.Factor, "__init__", "factorisation")
    wrap(solve.FaceDriver, "_check_translation", "singularity check")
    wrap(solve.FaceDriver, "_build_operator", "operator")
    return stages


def _child_facedrive(level: int, dtype: str, solver: str = "auto") -> dict:
    import facedrive as fd

    head, source, target, markers = _case(level)
    stages = _stage_timer()
    rss_before = _peak_gb()
    t0, c0 = _clock()
    driver = fd.FaceDriver(source, markers, dtype=dtype, memory_budget=_operator_budget(), solver=solver)
    t1, c1 = _clock()
    y = target[markers]
    driver.drive(y)
    frame = min(_timed(lambda: driver.drive(y)) for _ in range(5))
    batch = driver.drive(np.broadcast_to(y, (30,) + y.shape).copy())
    batch_frame = _timed(lambda: driver.drive(np.broadcast_to(y, (30,) + y.shape).copy())) / 30
    X = batch[0]
    return {"n": int(source.n_vertices), "m": int(len(markers)), "setup_s": t1 - t0, "setup_cpu_s": c1 - c0,
            "stages": stages, "frame_s": frame, "batch_frame_s": batch_frame,
            "rms": fd.rms(X, target), "undriven_rms": fd.rms(source.vertices, target),
            "backend": _backend(driver), "operator": driver.has_operator, "dtype": str(driver.dtype),
            "repr": repr(driver), "peak_gb": _peak_gb(), "rss_before_setup_gb": rss_before}


def _backend(driver) -> str:
    """The factorisation backend that ran, with CHOLMOD's ordering."""
    ordering = getattr(driver, "ordering", "")
    return driver.solver + (f" ({ordering})" if ordering else "")


def _operator_budget() -> float:
    from facedrive.solve import DEFAULT_MEMORY_BUDGET

    return float(os.environ.get("FACEDRIVE_BENCH_BUDGET", DEFAULT_MEMORY_BUDGET))  # the library's default


def _timed(fn) -> float:
    t = time.perf_counter()
    fn()
    return time.perf_counter() - t


def _child_harmonic(level: int) -> dict:
    import igl

    head, source, target, markers = _case(level)
    v, f = source.vertices, source.triangles()
    t0, c0 = _clock()
    # one frame from scratch, as libigl does it: the markers' displacements, k = 2 (what BiharmonicDriver
    # precomputes for every marker at once)
    x = v + igl.harmonic(v, f, markers.astype(np.int64), target[markers] - v[markers], 2)
    t1, c1 = _clock()
    import facedrive as fd

    return {"n": int(source.n_vertices), "call_s": t1 - t0, "call_cpu_s": c1 - c0, "rms": fd.rms(x, target),
            "peak_gb": _peak_gb()}


def _child_baseline(level: int, name: str) -> dict:
    import facedrive as fd
    from facedrive.baselines import BASELINES

    head, source, target, markers = _case(level)
    t0, c0 = _clock()
    driver = BASELINES[name](source, markers)
    t1, c1 = _clock()
    y = target[markers]
    driver.drive(y)
    frame = min(_timed(lambda: driver.drive(y)) for _ in range(3))
    return {"n": int(source.n_vertices), "setup_s": t1 - t0, "setup_cpu_s": c1 - c0, "frame_s": frame,
            "rms": fd.rms(driver.drive(y), target), "peak_gb": _peak_gb()}


def _child_precision(level: int) -> dict:
    import facedrive as fd

    head, source, target, markers = _case(level)
    y = target[markers]
    single = fd.FaceDriver(source, markers, dtype="float32", memory_budget=np.inf).drive(y)
    double = fd.FaceDriver(source, markers, dtype="float64", memory_budget=np.inf).drive(y)
    size = float(np.linalg.norm(np.ptp(source.vertices, axis=0)))
    diff = float(np.abs(single.astype(np.float64) - double).max())
    return {"n": int(source.n_vertices), "max_diff": diff, "relative_to_head": diff / size,
            "rms_float32": fd.rms(single, target), "rms_float64": fd.rms(double, target)}


def _child_stream(level: int, n_frames: int, folder: str, suffix: str = ".npz") -> dict:
    from dataclasses import replace

    from facedrive.animate import animate_take
    from facedrive.export.registry import open_frame_writer
    from facedrive.motion import load_bundled_take

    head, source, target, markers = _case(level)
    synthetic = load_bundled_take()
    take = synthetic.take
    reps = -(-n_frames // take.n_frames)
    positions = np.concatenate([take.positions] * reps)[:n_frames]  # the bundled 10 s take, looped
    take = replace(take, positions=positions)
    mesh = head.mesh(synthetic.target_neutral(head.model))  # its markers sit on original vertices of every head
    path = Path(folder) / f"streamed{suffix}"
    t0, c0 = _clock()
    with open_frame_writer(path, mesh, n_frames, take.frame_rate) as out:
        result = animate_take(mesh, take, synthetic.marker_map, neutral_frames="0:30", writer=out,
                              memory_budget=_operator_budget())
    t1, c1 = _clock()
    written = [path, *Path(folder).glob(f"{path.name}.clips-*/*")]  # USD value clips beside the output
    size = sum(p.stat().st_size for p in written)
    clips = sum(1 for p in written if p.name.startswith("clip_"))
    return {"n": int(mesh.n_vertices), "frames": n_frames, "format": suffix, "clips": clips,
            "total_s": t1 - t0, "cpu_s": c1 - c0,
            "setup_s": result.timings["setup"], "drive_s": result.timings["drive"],
            "frames_per_second": result.timings["frames_per_second"], "file_gb": size / 1e9,
            "frames_in_memory_gb": n_frames * mesh.n_vertices * 12 / 1e9, "peak_gb": _peak_gb(),
            "operator": result.driver.has_operator, "backend": _backend(result.driver)}


def _child_product_rate(n_frames: int) -> dict:
    """Drive / product rate at 100 and 268 markers, alternated so that both see the same machine."""
    import facedrive as fd
    from facedrive.datasets import load_face_model, sample_pair
    from timing import best_time

    model = load_face_model()
    pair = sample_pair(model, seed=SEED)
    rng = np.random.default_rng(SEED)
    rest = np.setdiff1d(np.arange(model.n_vertices), model.landmarks)
    rows = []
    for _ in range(3):
        for m in (100, 268):
            markers = np.unique(np.concatenate([model.landmarks, rng.choice(rest, m - len(model.landmarks),
                                                                            replace=False)]))
            driver = fd.FaceDriver(model.mesh(pair.source), markers, dtype="float32")
            frames = pair.target[markers][None] + 0.01 * rng.standard_normal((n_frames, m, 3))
            lhs = rng.standard_normal((3 * n_frames, m + 3)).astype(np.float32)
            operator = driver._operator_rows  # (m + 3, N) float32: what drive multiplies by
            product = best_time(lambda: lhs @ operator, 3)  # noqa: B023 - timed at once
            drive = best_time(lambda: driver.drive(frames), 3)  # noqa: B023
            rows.append({"markers": m, "product_s": product, "drive_s": drive, "fraction": product / drive})
    return {"n_frames": n_frames, "rows": rows}


def _child(argv) -> None:
    kind, level = argv[0], int(argv[1])
    if kind == "facedrive":
        out = _child_facedrive(level, *argv[2:])
    elif kind == "harmonic":
        out = _child_harmonic(level)
    elif kind == "baseline":
        out = _child_baseline(level, argv[2])
    elif kind == "precision":
        out = _child_precision(level)
    elif kind == "product-rate":
        out = _child_product_rate(level)
    elif kind == "stream":
        out = _child_stream(level, int(argv[2]), argv[3], argv[4])
    else:
        raise SystemExit(f"unknown child {kind}")
    print("RESULT " + json.dumps(out))


# ----------------------------------------------------------------------------- parent side


def _run_child(args, cap: float | None) -> dict:
    """Run one measurement in a fresh process; a capped one is stopped after ``cap`` CPU seconds.

    The cap counts CPU time (RLIMIT_CPU), not wall time: on a shared machine a wall-clock cap
    would stop a baseline because of other people's load.
    """
    import signal

    threads = os.environ.get("OMP_NUM_THREADS", "1")
    env = dict(os.environ, OMP_NUM_THREADS=threads, OPENBLAS_NUM_THREADS=threads)

    def limit() -> None:
        if cap:
            resource.setrlimit(resource.RLIMIT_CPU, (int(cap), int(cap) + 10))

    t = time.perf_counter()
    done = subprocess.run([sys.executable, __file__, "--child", *map(str, args)], capture_output=True, text=True,
                          env=env, preexec_fn=limit)
    for line in done.stdout.splitlines():
        if line.startswith("RESULT "):
            return json.loads(line[len("RESULT "):])
    if cap and done.returncode in (-signal.SIGXCPU, -signal.SIGKILL):
        return {"capped_cpu_s": cap, "after_s": time.perf_counter() - t}
    tail = (done.stderr.strip().splitlines() or [f"no output (exit {done.returncode})"])[-1]
    return {"error": tail, "after_s": time.perf_counter() - t}


def _facedrive_setup(level: int, repeats: int) -> dict:
    """The facedrive child, run ``repeats`` times: the fastest set-up, with every run's time listed."""
    runs = [_run_child(["facedrive", level, "float32"], None) for _ in range(max(1, repeats))]
    timed = [r for r in runs if "setup_s" in r]
    if not timed:
        return runs[0]
    best = dict(min(timed, key=lambda r: r["setup_s"]))
    best["repeats_setup_s"] = [r["setup_s"] for r in timed]
    return best


def _growth(ns, times) -> float | None:
    pairs = [(n, t) for n, t in zip(ns, times, strict=True) if n and t]
    if len(pairs) < 2:
        return None
    x, y = np.log([p[0] for p in pairs]), np.log([p[1] for p in pairs])
    return float(np.polyfit(x, y, 1)[0])


def _batch(level: int, n_takes: int, frames: int, folder: Path) -> dict:
    import facedrive as fd
    from facedrive.batch import read_manifest, run_batch
    from facedrive.datasets.subdivided import subdivided_head
    from facedrive.motion import load_bundled_take, write_c3d

    head = subdivided_head(level)
    synthetic = load_bundled_take()
    fd.save_mesh(folder / "head.obj", head.mesh(synthetic.target_neutral(head.model)))
    (folder / "map.json").write_text(json.dumps(synthetic.marker_map))
    rows = []
    for i in range(n_takes):
        write_c3d(folder / f"take{i}.c3d", synthetic.take.select(frames=slice(0, frames)))
        rows.append({"take": f"take{i}.c3d", "mesh": "head.obj", "map": "map.json", "output": f"take{i}.npz",
                     "neutral_frames": "0:30"})
    (folder / "manifest.json").write_text(json.dumps({"takes": rows}))
    result = {"n": int(head.n_vertices), "takes": n_takes, "frames_per_take": frames}
    for workers in (1, 2):
        out = folder / f"out{workers}"
        t = time.perf_counter()
        stats: dict = {}
        outcomes = run_batch(read_manifest(folder / "manifest.json", out), out, workers=workers, processes=True,
                             stats=stats)
        wall = time.perf_counter() - t
        failed = [o.error for o in outcomes if not o.ok]
        if failed:
            raise SystemExit(f"batch failed: {failed[0]}")
        result[f"workers_{workers}"] = {
            "wall_s": wall, "cluster_start_s": stats["cluster_start_s"], "tasks_s": stats["tasks_s"],
            "frames_per_second": n_takes * frames / stats["tasks_s"],
            "setup_s": sum(o.setup_seconds for o in outcomes),
            "scatter_s": sum(o.timings.get("scatter", 0.0) for o in outcomes),
            "task_s": [o.seconds for o in outcomes], "drive_s": [o.timings["drive"] for o in outcomes]}
    return result


def _fmt(x, unit="s", digits=2):
    if x is None:
        return "—"
    return f"{x:,.{digits}f} {unit}".strip()


def _repeats(r: dict) -> str:
    runs = r.get("repeats_setup_s", [])
    return f", fastest of {len(runs)}: {', '.join(f'{t:.1f}' for t in runs)} s" if len(runs) > 1 else ""


def _time_cell(r: dict, key: str, cpu_key: str) -> str:
    if "capped_cpu_s" in r:
        return f"capped at {r['capped_cpu_s']:.0f} CPU-s"
    if "error" in r:
        return f"failed: {r['error'][:60]}"
    return f"{r[key]:,.2f} s ({r[cpu_key]:,.1f} CPU-s)"


def stage_table(runs: list[dict], label: str = "vertices", key=lambda r: r.get("n", "")) -> list[str]:
    """Markdown rows of the set-up's stages (wall, CPU in brackets) of facedrive children ``runs``."""
    names = sorted({k for r in runs for k in r.get("stages", {}) if not k.endswith(" (CPU-s)")})
    lines = [f"| {label} | " + " | ".join(names) + " |", "|---" * (len(names) + 1) + "|"]
    for r in runs:
        st = r.get("stages", {})
        cells = [_fmt(st.get(k)) + (f" ({st[k + ' (CPU-s)']:.2f})" if k + " (CPU-s)" in st else "") for k in names]
        lines.append(f"| {key(r)} | " + " | ".join(cells) + " |")
    return lines


def report(results: dict) -> str:
    sizes = results["sizes"]
    lines = ["# Scale benchmark (issue 10)", "",
             "Generated by `benchmarks/bench_scale.py` "
             f"({' '.join(results['argv'])}), one run per size, each measurement in its own child process. "
             f"Machine: {results['machine']}. Wall seconds with CPU seconds in brackets: the machine is shared, so "
             "wall times are upper bounds; peak memory is the child's whole resident set (`ru_maxrss`).", "",
             "## Set-up, frame and accuracy by size", "",
             "| vertices | facedrive set-up | peak | frame | RMS | one `igl.harmonic` (k=2) | set-up / harmonic |"
             " backend |", "|---|---|---|---|---|---|---|---|"]
    for s in sizes:
        f, h = s["facedrive"], s["harmonic"]
        ratio = f["setup_s"] / h["call_s"] if "call_s" in h and "setup_s" in f else None
        cpu_ratio = f["setup_cpu_s"] / h["call_cpu_s"] if ratio is not None else None
        lines.append(
            f"| {f.get('n', s['level']):,} | {_time_cell(f, 'setup_s', 'setup_cpu_s')}{_repeats(f)} "
            f"| {_fmt(f.get('peak_gb'), 'GB')} "
            f"| {_fmt(f.get('frame_s') and 1e3 * f['frame_s'], 'ms', 1)} | {_fmt(f.get('rms'), 'cm', 4)} "
            f"| {_time_cell(h, 'call_s', 'call_cpu_s')} (RMS {_fmt(h.get('rms'), 'cm', 4)}) "
            f"| {_fmt(ratio, 'x')} ({_fmt(cpu_ratio, 'x')} in CPU-s) "
            f"| {f.get('backend', '')}, operator {'yes' if f.get('operator') else 'no'} ({f.get('dtype', '')}) |")
    lines += ["", "## Stage split of the facedrive set-up (wall seconds, CPU seconds in brackets)", ""]
    lines += stage_table([s["facedrive"] for s in sizes])
    names = results["baselines"]
    lines += ["", "## Baselines in the same run (set-up, frame, RMS, peak)", "",
              "| vertices | " + " | ".join(names) + " |", "|---" * (len(names) + 1) + "|"]
    for s in sizes:
        cells = []
        for name in names:
            r = s["baselines"].get(name, {})
            if "setup_s" in r:
                cells.append(f"{_time_cell(r, 'setup_s', 'setup_cpu_s')}, frame {1e3 * r['frame_s']:.0f} ms, "
                             f"RMS {r['rms']:.4f}, {r['peak_gb']:.1f} GB")
            else:
                cells.append(_time_cell(r, "", "") if r else "not run")
        lines.append(f"| {s['facedrive'].get('n', '')} | " + " | ".join(cells) + " |")
    g = results["growth"]
    lines += ["", "## Growth exponents (set-up time ~ N^k, least squares over the sizes run)", "",
              "| method | k (wall) | k (CPU) |", "|---|---|---|"]
    for name, (kw, kc) in g.items():
        lines.append(f"| {name} | {_fmt(kw, '', 2)} | {_fmt(kc, '', 2)} |")
    if results.get("precision"):
        lines += ["", "## float32 operator against float64", "",
                  "| vertices | largest difference | relative to the head's size | RMS float32 | RMS float64 |",
                  "|---|---|---|---|---|"]
        for p in results["precision"]:
            lines.append(f"| {p['n']:,} | {p['max_diff']:.2e} cm | {p['relative_to_head']:.1e} "
                         f"| {p['rms_float32']:.6f} | {p['rms_float64']:.6f} |")
    streams = [st for st in (results.get("stream"), results.get("stream_usd")) if st]
    if streams:
        lines += ["", "## Streamed takes", ""]
    for st in streams:
        if "frames" in st and st.get("format") in (".usdc", ".usda"):
            lines += [f"- {st['frames']:,} frames on the {st['n']:,}-vertex head, streamed to USD ({st['format']}, "
                      f"{st['clips']} value clips; {st['file_gb']:.1f} GB written, holding the frames would take "
                      f"{st['frames_in_memory_gb']:.1f} GB): peak memory **{st['peak_gb']:.2f} GB**, set-up "
                      f"{st['setup_s']:.1f} s, driving {st['drive_s']:.1f} s ({st['frames_per_second']:.1f} frames/s, "
                      f"writing included), {st['total_s']:.0f} s in all ({st['cpu_s']:.0f} CPU-s)."]
        elif "frames" in st:
            lines += [f"- {st['frames']:,} frames on the {st['n']:,}-vertex head, streamed to an NPZ point cache "
                      f"({st['file_gb']:.1f} GB written; holding the frames would take {st['frames_in_memory_gb']:.1f} "
                      f"GB): peak memory **{st['peak_gb']:.2f} GB**, set-up {st['setup_s']:.1f} s, driving "
                      f"{st['drive_s']:.1f} s ({st['frames_per_second']:.1f} frames/s, writing included), "
                      f"{st['total_s']:.0f} s in all ({st['cpu_s']:.0f} CPU-s); backend {st['backend']}, operator "
                      f"{'yes' if st['operator'] else 'no'}."]
        else:
            lines += [f"- not measured: {st}"]
    b = results.get("batch")
    if b:
        w1, w2 = b["workers_1"], b["workers_2"]
        lines += ["", "## facedrive batch", "",
                  f"{b['takes']} takes of {b['frames_per_take']} frames on the {b['n']:,}-vertex head, one shared "
                  "driver, LocalCluster with worker processes:", "",
                  "| workers | wall (cluster start) | set-up + tasks | frames/s | driver set-up | shipping the driver "
                  "(scatter) | driving per take |", "|---|---|---|---|---|---|---|"]
        for k, w in (("1", w1), ("2", w2)):
            lines.append(f"| {k} | {w['wall_s']:.1f} s ({w['cluster_start_s']:.1f} s) | {w['tasks_s']:.1f} s "
                         f"| {w['frames_per_second']:.0f} | {w['setup_s']:.2f} s "
                         f"| {w['scatter_s']:.2f} s | {np.mean(w['drive_s']):.2f} s "
                         f"(task {np.mean(w['task_s']):.2f} s) |")
        lines += ["", f"2 workers against 1: {w1['tasks_s'] / w2['tasks_s']:.2f}x the throughput once the cluster "
                  f"is up ({w1['wall_s'] / w2['wall_s']:.2f}x counting its start). frames/s counts the driver's "
                  "set-up, shipping and driving (set-up + tasks), not the cluster's start."]
    lines += ["", "## Pointing facedrive batch at a real cluster", "",
              "Start a scheduler and workers on the cluster's machines (`dask scheduler` on one, "
              "`dask worker tcp://SCHEDULER:8786 --nthreads 1 --nworkers N` on each; or dask-jobqueue / "
              "dask-kubernetes), "
              "with facedrive installed in the same version everywhere and the manifest's meshes, maps, takes and "
              "OUTDIR on a file system every worker sees (paths in the manifest are resolved on the client, so use "
              "absolute paths or a shared mount point). Then:", "",
              "    facedrive batch takes.json -o /shared/out --scheduler tcp://SCHEDULER:8786", "",
              "Each distinct driver (mesh, map, options, markers) is built once on the client and sent once to every "
              "worker, so the time to expect is about: set-up per distinct driver + shipping it (the operator's "
              "N x (m + 3) float32 bytes at the network's speed, the `scatter` column above on this machine) + "
              "(frames of all takes / workers) / (frames/s of one worker). One thread per worker is right: each "
              "take's drive is one large matrix product that already saturates a core's memory bandwidth.", ""]
    pr = results.get("product_rate")
    if pr and "rows" in pr:
        lines += ["", "## Drive rate against the same-shape float32 product (11,248 vertices)", "",
                  f"A {pr['n_frames']:,}-frame batch, 100 and 268 markers alternated three times in one process "
                  "(best of 3 each):", "", "| markers | product | drive | drive / product rate |", "|---|---|---|---|"]
        for r in pr["rows"]:
            lines.append(f"| {r['markers']} | {r['product_s']:.3f} s | {r['drive_s']:.3f} s "
                         f"| {100 * r['fraction']:.0f} % |")
        by_m = {m: [100 * r["fraction"] for r in pr["rows"] if r["markers"] == m] for m in (100, 268)}
        spread = max(max(v) - min(v) for v in by_m.values())
        gap = abs(np.mean(by_m[100]) - np.mean(by_m[268]))
        lines += ["", f"Mean {np.mean(by_m[100]):.0f} % at 100 markers and {np.mean(by_m[268]):.0f} % at 268; "
                  f"repeats of one configuration spread over {spread:.0f} points. core.md's 77 % (268 markers) and "
                  "animation.md's 98 % (100 and 300 markers) were measured in different runs of different scripts: "
                  + ("the gap between marker counts measured side by side is smaller than this spread, so their "
                     "difference is the run-to-run variation of this shared machine, not a property of the driver."
                     if gap < spread else
                     "measured side by side the marker counts still differ by more than the spread, so part of the "
                     "difference is real.")]
    return "\n".join(lines) + "\n"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--levels", type=int, nargs="+", default=[0, 1, 2, 3], help="subdivision levels (default 0-3)")
    ap.add_argument("--baselines", nargs="*", default=None, help="baselines to run (default: all)")
    ap.add_argument("--cap", type=float, default=600.0,
                    help="CPU seconds after which a baseline is stopped and reported as capped (default 600)")
    ap.add_argument("--precision-levels", type=int, nargs="*", default=[0, 1, 2])
    ap.add_argument("--stream-frames", type=int, default=3000, help="frames of the streamed NPZ take (0: skip)")
    ap.add_argument("--stream-usd-frames", type=int, default=300, help="frames of the streamed USD take (0: skip)")
    ap.add_argument("--threads", type=int, default=os.cpu_count(),
                    help="BLAS / OpenMP threads of every measurement (default: every core)")
    ap.add_argument("--batch-takes", type=int, default=6, help="takes in the batch benchmark (0: skip)")
    ap.add_argument("--batch-level", type=int, default=1)
    ap.add_argument("--batch-frames", type=int, default=300)
    ap.add_argument("--repeats", type=int, default=1,
                    help="facedrive set-ups per size; the fastest is reported, with every run's time (default 1)")
    ap.add_argument("--markdown", type=Path)
    ap.add_argument("--json", type=Path)
    args = ap.parse_args()
    from facedrive.baselines import BASELINES

    names = list(BASELINES) if args.baselines is None else args.baselines
    os.environ["OMP_NUM_THREADS"] = str(args.threads)  # inherited by every child (_run_child)
    results = {"argv": sys.argv[1:], "sizes": [],
               "machine": f"{os.cpu_count()} cores, {os.uname().machine}, {args.threads} BLAS/OpenMP threads",
               "baselines": names, "growth": {}, "precision": []}

    def save() -> None:  # after every phase: a run cut short keeps what it measured
        results["growth"] = _growths(results, names)
        text = report(results)
        if args.markdown:
            args.markdown.write_text(text)
        if args.json:
            args.json.write_text(json.dumps(results, indent=1))

    for level in args.levels:  # facedrive and the one-call libigl reference first, in the same run
        entry = {"level": level, "facedrive": _facedrive_setup(level, args.repeats),
                 "harmonic": _run_child(["harmonic", level], args.cap), "baselines": {}}
        print(f"level {level}: facedrive {entry['facedrive']}", file=sys.stderr, flush=True)
        print(f"level {level}: igl.harmonic {entry['harmonic']}", file=sys.stderr, flush=True)
        results["sizes"].append(entry)
        save()
    if args.stream_frames:
        with tempfile.TemporaryDirectory() as folder:
            results["stream"] = _run_child(["stream", max(args.levels), args.stream_frames, folder, ".npz"], None)
        print(f"stream {results['stream']}", file=sys.stderr, flush=True)
        save()
    if args.stream_usd_frames:
        with tempfile.TemporaryDirectory() as folder:
            results["stream_usd"] = _run_child(["stream", max(args.levels), args.stream_usd_frames, folder, ".usdc"],
                                               None)
        print(f"stream USD {results['stream_usd']}", file=sys.stderr, flush=True)
        save()
    if args.batch_takes:
        with tempfile.TemporaryDirectory() as folder:
            results["batch"] = _batch(args.batch_level, args.batch_takes, args.batch_frames, Path(folder))
        print(f"batch {results['batch']}", file=sys.stderr, flush=True)
        save()
    results["precision"] = [_run_child(["precision", lv], None) for lv in args.precision_levels]
    results["product_rate"] = _run_child(["product-rate", 3000], None)
    save()
    for entry in results["sizes"]:
        for name in names:
            entry["baselines"][name] = _run_child(["baseline", entry["level"], name], args.cap)
            print(f"level {entry['level']}: {name} {entry['baselines'][name]}", file=sys.stderr, flush=True)
            save()
    print(report(results))


def _growths(results: dict, names) -> dict:
    sizes = results["sizes"]
    ns = [s["facedrive"].get("n") for s in sizes]

    def fit(get):
        return _growth(ns, [get(s, "setup_s") for s in sizes]), _growth(ns, [get(s, "setup_cpu_s") for s in sizes])

    growth = {"facedrive": fit(lambda s, k: s["facedrive"].get(k)),
              "igl.harmonic (one call)": fit(lambda s, k: s["harmonic"].get(k.replace("setup", "call")))}
    for name in names:
        growth[name] = fit(lambda s, k, name=name: s["baselines"].get(name, {}).get(k))
    return growth


if __name__ == "__main__":
    if len(sys.argv) > 1 and sys.argv[1] == "--child":
        _child(sys.argv[2:])
    else:
        main()
