"""Factorisation backends at film resolution (issue 21): each backend's set-up against igl.harmonic.

1. ``FaceDriver`` set-up on the subdivided ICT head (default level 2: 178,726 vertices, the
   268 markers of benchmarks/bench_scale.py) with every installed backend, and one
   ``igl.harmonic(k=2)`` call on the same head and markers, alternated ``--repeats`` times,
   each in a fresh child process (bench_scale.py's children); the fastest of each, with the
   set-up split by stage in wall and CPU seconds.
2. ``--other-python PY``: the same driving matrix ``L + beta S^T S`` (saved once) factored and
   solved for the 268 operator columns by every candidate backend importable by that
   interpreter (a separate virtual environment, so that trying a package never touches the
   project's own), against cholespy in the same child: pip-installable CHOLMOD wrappers
   (``sksparse-minimal``, cvxopt's ``cholmod``, ``scikit-sparse``) and MKL PARDISO
   (``pypardiso``).

    python benchmarks/bench_backends.py --markdown docs/benchmarks/backends.md
    python benchmarks/bench_backends.py --other-python /work/venv-speed/bin/python --repeats 2
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import bench_scale  # noqa: E402  (benchmarks/bench_scale.py: the head, its markers and the child processes)

# ----------------------------------------------------------------------------- the other interpreter's child
# Runs under --other-python, which need not have facedrive: numpy, scipy and the candidates only.
_CANDIDATE_CHILD = r'''
import json, sys, time
import numpy as np, scipy.sparse as sp

A = sp.load_npz(sys.argv[1]).tocsc()
labels = np.load(sys.argv[2])
which = sys.argv[3]
n, m = A.shape[0], len(labels)
rhs = np.zeros((n, m))
rhs[labels, np.arange(m)] = 1.0
known = np.random.default_rng(0).uniform(1.0, 2.0, n)


def clock():
    return time.perf_counter(), time.process_time()


def run(factor, solve):
    t0, c0 = clock()
    f = factor()
    t1, c1 = clock()
    x = solve(f, rhs)
    t2, c2 = clock()
    error = float(np.abs(solve(f, (A @ known)[:, None])[:, 0] - known).max())
    return {"factor_s": t1 - t0, "factor_cpu_s": c1 - c0, "solve_s": t2 - t1, "solve_cpu_s": c2 - c1,
            "columns": m, "check_error": error, "column_sum": float(x.sum())}


if which == "cholespy":
    import cholespy
    def factor():
        c = A.tocoo()
        return cholespy.CholeskySolverD(n, c.row.astype(np.int32), c.col.astype(np.int32), c.data,
                                        cholespy.MatrixType.COO)
    def solve(f, b):
        out = np.empty_like(b)
        f.solve(np.ascontiguousarray(b), out)
        return out
elif which == "sksparse-minimal":
    from sksparse_minimal import SparseCholesky
    def factor():
        return SparseCholesky(A)
    def solve(f, b):
        return f.solve_A(b)
elif which == "scikit-sparse":
    from sksparse.cholmod import cholesky
    def factor():
        return cholesky(A, ordering_method="amd", mode="supernodal")
    def solve(f, b):
        return f(b)
elif which == "cvxopt":
    import cvxopt, cvxopt.cholmod
    cvxopt.cholmod.options["supernodal"] = 2
    def factor():
        c = A.tocoo()
        lower = c.row >= c.col
        M = cvxopt.spmatrix(c.data[lower], c.row[lower].astype(int).tolist(), c.col[lower].astype(int).tolist(), (n, n))
        F = cvxopt.cholmod.symbolic(M)
        cvxopt.cholmod.numeric(M, F)
        return F
    def solve(f, b):
        B = cvxopt.matrix(np.asfortranarray(b))
        cvxopt.cholmod.solve(f, B)
        return np.array(B)
elif which == "pypardiso":
    import pypardiso
    def factor():
        s = pypardiso.PyPardisoSolver(mtype=2)  # real symmetric positive definite
        upper = sp.triu(A, format="csr")
        s.factorize(upper)
        s._upper = upper
        return s
    def solve(f, b):
        return f.solve(f._upper, b)
else:
    raise SystemExit(f"unknown candidate {which}")
print("RESULT " + json.dumps(run(factor, solve)))
'''

CANDIDATES = ("cholespy", "sksparse-minimal", "scikit-sparse", "cvxopt", "pypardiso")


def save_system(level: int, folder: Path) -> tuple[Path, Path, dict]:
    """The driver's ``L + beta S^T S`` at ``level`` and its label vertices, as files for other interpreters."""
    import scipy.sparse as sp

    import facedrive.solve as solve

    head, source, target, markers = bench_scale._case(level)
    captured = {}
    original = solve.Factor

    class Capture(Exception):
        pass

    def capture(A, solver="auto", **kw):  # the matrix FaceDriver would factor, then stop
        captured.update(A=A, last=kw.get("last"))
        raise Capture

    solve.Factor = capture
    try:
        solve.FaceDriver(source, markers, dtype="float32")
    except Capture:
        pass
    finally:
        solve.Factor = original
    matrix, labels = folder / f"system{level}.npz", folder / f"labels{level}.npy"
    sp.save_npz(matrix, sp.csc_matrix(captured["A"]))
    np.save(labels, np.asarray(captured["last"]))
    return matrix, labels, {"n": int(captured["A"].shape[0]), "nnz": int(captured["A"].nnz)}


def run_candidate(python: str, which: str, matrix: Path, labels: Path) -> dict:
    threads = os.environ.get("OMP_NUM_THREADS", str(os.cpu_count()))
    env = dict(os.environ, OMP_NUM_THREADS=threads, OPENBLAS_NUM_THREADS=threads, MKL_NUM_THREADS=threads)
    done = subprocess.run([python, "-c", _CANDIDATE_CHILD, str(matrix), str(labels), which], capture_output=True,
                          text=True, env=env)
    for line in done.stdout.splitlines():
        if line.startswith("RESULT "):
            return json.loads(line[len("RESULT "):])
    tail = (done.stderr.strip().splitlines() or [f"no output (exit {done.returncode})"])[-1]
    return {"error": tail}


def fastest(runs: list[dict], key: str) -> dict:
    timed = [r for r in runs if key in r]
    if not timed:
        return runs[0] if runs else {"error": "not run"}
    best = dict(min(timed, key=lambda r: r[key]))
    best["all_" + key] = [r[key] for r in timed]
    return best


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--level", type=int, default=2, help="subdivision level of the head (2: 178,726 vertices)")
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--solvers", nargs="+", default=None, help="FaceDriver backends (default: every installed)")
    ap.add_argument("--other-python", help="an interpreter whose candidate backends are measured on the same matrix")
    ap.add_argument("--candidates", nargs="+", default=list(CANDIDATES))
    ap.add_argument("--skip-drivers", action="store_true", help="only the candidates on the saved matrix")
    ap.add_argument("--markdown", type=Path)
    ap.add_argument("--json", type=Path)
    ap.add_argument("--from-json", type=Path, nargs="+",
                    help="only write the report, from the JSON of earlier runs (a drivers run and a candidates run)")
    args = ap.parse_args()
    if args.from_json:
        merged: dict = {"argv": [], "repeats": 0}
        for path in args.from_json:
            run = json.loads(path.read_text())
            merged["argv"].append(" ".join(run["argv"]) or "(defaults)")
            merged["repeats"] = max(merged["repeats"], run["repeats"])
            merged.setdefault("machine", run["machine"])
            merged.update({k: v for k, v in run.items() if k in ("harmonic", "drivers", "candidates", "system")})
        merged["argv"] = ["; then".join(merged["argv"])]
        text = report(merged)
        print(text)
        if args.markdown:
            args.markdown.write_text(text)
        return
    from facedrive.factor import available_solvers

    solvers = args.solvers or [s for s in available_solvers() if s != "scipy"]
    results = {"argv": sys.argv[1:], "level": args.level, "repeats": args.repeats, "machine":
               f"{os.cpu_count()} cores, {os.uname().machine}, load average {os.getloadavg()[0]:.1f} at the start"}
    if not args.skip_drivers:
        runs: dict = {"harmonic": [], **{s: [] for s in solvers}}
        for r in range(args.repeats):
            runs["harmonic"].append(bench_scale._run_child(["harmonic", args.level], None))
            print(f"repeat {r}: igl.harmonic {runs['harmonic'][-1]}", file=sys.stderr, flush=True)
            for s in solvers:
                runs[s].append(bench_scale._run_child(["facedrive", args.level, "float32", s], None))
                print(f"repeat {r}: {s} {runs[s][-1].get('setup_s')} s {runs[s][-1].get('stages')}", file=sys.stderr,
                      flush=True)
        results["harmonic"] = fastest(runs["harmonic"], "call_s")
        results["drivers"] = {s: fastest(runs[s], "setup_s") for s in solvers}
    if args.other_python:
        with tempfile.TemporaryDirectory() as folder:
            matrix, labels, shape = save_system(args.level, Path(folder))
            results["system"] = shape
            cand: dict = {c: [] for c in args.candidates}
            for _ in range(args.repeats):
                for c in args.candidates:
                    cand[c].append(run_candidate(args.other_python, c, matrix, labels))
                    print(f"{c}: {cand[c][-1]}", file=sys.stderr, flush=True)
            results["candidates"] = {c: fastest(v, "factor_s") for c, v in cand.items()}
    text = report(results)
    print(text)
    if args.markdown:
        args.markdown.write_text(text)
    if args.json:
        args.json.write_text(json.dumps(results, indent=1))


def report(results: dict) -> str:
    lines = ["# Factorisation backends at film resolution (issue 21)", "",
             f"Generated by `benchmarks/bench_backends.py` ({' '.join(results['argv'])}). Machine: "
             f"{results['machine']}; shared with other jobs, so wall seconds are upper bounds and the CPU seconds "
             "(in brackets) are what a quiet machine would show for single-threaded code. Each measurement is a "
             f"fresh child process; the fastest of {results['repeats']} alternated repeats is shown.", ""]
    h = results.get("harmonic")
    if h and "call_s" in h:
        lines += [f"## `FaceDriver` set-up against one `igl.harmonic(k=2)` call ({h['n']:,} vertices, 268 markers)",
                  "", f"One `igl.harmonic` call: **{h['call_s']:.2f} s** ({h['call_cpu_s']:.1f} CPU-s; all runs: "
                  f"{', '.join(f'{t:.1f}' for t in h['all_call_s'])} s).", "",
                  "| backend | set-up | / igl.harmonic (wall) | / igl.harmonic (CPU) | peak | RMS | all runs |",
                  "|---|---|---|---|---|---|---|"]
        for s, r in results["drivers"].items():
            if "setup_s" not in r:
                lines.append(f"| {s} | failed: {r.get('error', '')[:80]} | | | | | |")
                continue
            lines.append(f"| {r['backend']} | {r['setup_s']:.2f} s ({r['setup_cpu_s']:.1f} CPU-s) "
                         f"| {r['setup_s'] / h['call_s']:.2f}x | {r['setup_cpu_s'] / h['call_cpu_s']:.2f}x "
                         f"| {r['peak_gb']:.2f} GB | {r['rms']:.4f} cm "
                         f"| {', '.join(f'{t:.1f}' for t in r['all_setup_s'])} s |")
        lines += ["", "Stage split of each backend's fastest set-up (wall seconds, CPU seconds in brackets):", ""]
        lines += bench_scale.stage_table(list(results["drivers"].values()), "backend",
                                         key=lambda r: r.get("backend", ""))
    c = results.get("candidates")
    if c:
        sysinfo = results["system"]
        lines += ["", f"## Candidate backends on the same matrix ({sysinfo['n']:,} unknowns, {sysinfo['nnz']:,} "
                  "entries)", "",
                  "Factorisation, then the 268 operator columns as one multi-right-hand-side solve (full forward "
                  "and backward solves: what any of them can do without partial solves).", "",
                  "| backend | factorisation | 268 columns | total | / cholespy (wall) | / cholespy (CPU) | check |",
                  "|---|---|---|---|---|---|---|"]
        ref = c.get("cholespy", {})
        ref_total = ref.get("factor_s", np.nan) + ref.get("solve_s", np.nan)
        ref_cpu = ref.get("factor_cpu_s", np.nan) + ref.get("solve_cpu_s", np.nan)
        for name, r in c.items():
            if "factor_s" not in r:
                lines.append(f"| {name} | not available: {r.get('error', '')[:100]} | | | | | |")
                continue
            total, cpu = r["factor_s"] + r["solve_s"], r["factor_cpu_s"] + r["solve_cpu_s"]
            lines.append(f"| {name} | {r['factor_s']:.2f} s ({r['factor_cpu_s']:.1f}) | {r['solve_s']:.2f} s "
                         f"({r['solve_cpu_s']:.1f}) | {total:.2f} s ({cpu:.1f}) | {total / ref_total:.2f}x "
                         f"| {cpu / ref_cpu:.2f}x | {r['check_error']:.1e} |")
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    main()
