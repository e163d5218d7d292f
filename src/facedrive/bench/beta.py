"""Fig. 7: the weight beta of the motion data (eq. 16), with LLE and LTSA patches.

The paper drives 10 dense pairs from "a fixed number of motion data" -- 60 / 120 / 150
vertices on the sparse / mediate / dense face, "selected from similar region of face" --
for beta in {0.1, 1, 10, 100} and finds the error stable for beta >= 1. Here the feature
set is the manual set of the resolution plus random extras up to that count (dense: the
120 manual vertices and 30 random ones), drawn per pair. Besides the RMS over the whole
face, the RMS over the feature vertices alone is recorded: the paper uses it (section 4.1)
to show that a small beta lets the labels drift.

Writes ``beta.csv`` (one row per pair, method and beta), ``beta_summary.csv``,
``beta.png`` (RMS against beta, log axis) and ``beta_per_pair.png`` (fig. 7's layout).
"""

from __future__ import annotations

import numpy as np

from .config import BenchConfig, ExperimentResult
from .data import child_seed, face_pairs
from .methods import MethodSpec, drive_rms, sslpa_configuration, sslpa_methods
from .plots import method_colour, new_figure, save_figure
from .progress import sweep
from .tables import markdown_table, summarise, write_csv
from .verdicts import beta_stability

__all__ = ["run", "SIZES", "BETAS", "FEATURE_COUNTS"]

#: The paper's betas.
BETAS = (0.1, 1.0, 10.0, 100.0)
#: Feature vertices per resolution in section 4.1 (sparse 60, mediate 120, dense 150).
FEATURE_COUNTS = {"sparse": 60, "mediate": 120, "dense": 150, "full": 150}

SIZES = {
    "full": {"resolution": "dense", "pairs": 10, "betas": BETAS},
    "quick": {"resolution": "dense", "pairs": 2, "betas": BETAS},
    "tiny": {"resolution": "sparse", "pairs": 1, "betas": BETAS},
}


def run(config: BenchConfig) -> ExperimentResult:
    """Measure RMS against beta; see the module docstring.

    Parameters
    ----------
    config : BenchConfig

    Returns
    -------
    ExperimentResult
    """
    from ..datasets.features import MANUAL_COUNTS, manual_plus_random
    from ..solve import rms

    sizes = config.sizes(SIZES)
    resolution, betas = sizes["resolution"], tuple(float(b) for b in sizes["betas"])
    n_extra = FEATURE_COUNTS[resolution] - MANUAL_COUNTS[resolution]
    methods = sslpa_methods()
    jobs = [(spec, beta) for spec in methods for beta in betas]

    def features(res, model, i, pair):
        return manual_plus_random(res, n_extra, seed=child_seed(config.seed, "beta", i), model=model)[0]

    rows = []
    for case in sweep(config, f"beta ({resolution})", {resolution: sizes["pairs"]}, jobs, features):
        spec, beta = case.job
        markers, pair = case.prepared, case.pair
        driven = drive_rms(MethodSpec(spec.label, spec.driver, (("beta", beta),)), case.mesh, markers, pair.target)
        rows.append({"resolution": resolution, "pair": case.index, "pair_seed": config.seed + case.index,
                     "method": spec.label, "beta": beta, "n_features": len(markers), "rms": driven.rms,
                     "rms_features": rms(driven.result[markers], pair.target[markers]),
                     "rms_no_driving": rms(pair.source, pair.target)})

    model, pairs = face_pairs(resolution, sizes["pairs"], config.seed)
    summary = summarise(rows, ["method", "beta"])
    at_features = {(r["method"], r["beta"]): r["mean"] for r in summarise(rows, ["method", "beta"], "rms_features")}
    for r in summary:
        r["mean_rms_features"] = at_features[(r["method"], r["beta"])]
    out = config.out
    write_csv(out / "beta.csv", rows)
    write_csv(out / "beta_summary.csv", summary)
    figures = [_plot_vs_beta(rows, summary, out / "beta.png"), _plot_per_pair(rows, betas, out / "beta_per_pair.png")]

    means = {m.label: {r["beta"]: r["mean"] for r in summary if r["method"] == m.label} for m in methods}
    verdict = beta_stability(means)
    table_rows = []
    for beta in betas:
        row = {"beta": f"{beta:g}"}
        for m in methods:
            s = next(r for r in summary if r["method"] == m.label and r["beta"] == beta)
            row[m.label] = f"{s['mean']:.4f} ± {s['std']:.4f}"
            row[m.label + " features"] = f"{s['mean_rms_features']:.2e}"
        table_rows.append(row)
    columns = [("beta", "beta")] + [(m.label, f"{m.label} RMS (cm)") for m in methods] + [
        (m.label + " features", f"{m.label} RMS at the features (cm)") for m in methods]
    body = "\n".join([
        f"{len(pairs)} {resolution} pairs ({model.n_vertices} vertices), {FEATURE_COUNTS[resolution]} feature "
        "vertices per pair "
        f"({MANUAL_COUNTS[resolution]} manual + {n_extra} random, drawn per pair); beta in "
        f"{{{', '.join(f'{b:g}' for b in betas)}}}; otherwise the library defaults "
        f"({sslpa_configuration('ltsa')}; LLE: {sslpa_configuration('lle').split(',')[0]}).",
        "",
        "![RMS against beta](beta.png)",
        "",
        "![RMS per pair for each beta, as in fig. 7](beta_per_pair.png)",
        "",
        "Mean ± std over the pairs; the last columns are the RMS over the feature vertices alone "
        "(how closely the driven face meets the motion data).",
        "",
        markdown_table(table_rows, columns),
    ])
    return ExperimentResult(
        name="beta", title="Influence of beta (fig. 7)", sizes=dict(sizes, n_features=len(markers)),
        tables={"beta.csv": rows, "beta_summary.csv": summary}, figures=[f.name for f in figures],
        markdown=body, verdicts=[verdict],
        summary={"mean_rms": {m: {f"{b:g}": v for b, v in d.items()} for m, d in means.items()}},
    )


def _plot_vs_beta(rows, summary, path):
    methods = list(dict.fromkeys(r["method"] for r in rows))
    figure = new_figure(4.2 * len(methods), 3.4)
    axes = figure.subplots(1, len(methods), sharey=True, squeeze=False)[0]
    for ax, method in zip(axes, methods, strict=False):
        for pair in sorted({r["pair"] for r in rows}):
            pts = sorted((r["beta"], r["rms"]) for r in rows if r["method"] == method and r["pair"] == pair)
            ax.plot(*zip(*pts, strict=False), color="0.75", lw=0.8, zorder=1)
        s = sorted((r["beta"], r["mean"], r["std"]) for r in summary if r["method"] == method)
        b, mean, std = (np.array(v) for v in zip(*s, strict=False))
        ax.errorbar(b, mean, yerr=std, color=method_colour(method), marker="o", lw=2, capsize=3,
                    label="mean ± std over pairs", zorder=2)
        ax.plot([], [], color="0.75", lw=0.8, label="one pair")
        ax.set_xscale("log")
        ax.set_xlabel("beta (weight of the motion data)")
        ax.set_title(f"SSLPA with {method.split('-')[1].upper()} patches")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8)
    axes[0].set_ylabel("RMS error (cm)")
    return save_figure(figure, path)


def _plot_per_pair(rows, betas, path):
    methods = list(dict.fromkeys(r["method"] for r in rows))
    figure = new_figure(4.2 * len(methods), 3.4)
    axes = figure.subplots(1, len(methods), sharey=True, squeeze=False)[0]
    pairs = sorted({r["pair"] for r in rows})
    for ax, method in zip(axes, methods, strict=False):
        for beta in betas:
            values = [next(r["rms"] for r in rows if r["method"] == method and r["pair"] == p and r["beta"] == beta)
                      for p in pairs]
            ax.plot(np.array(pairs) + 1, values, marker="o", ms=4, label=f"beta = {beta:g}")
        ax.set_xlabel("sample ID")
        ax.set_xticks(np.array(pairs) + 1)
        ax.set_title(f"SSLPA with {method.split('-')[1].upper()} patch")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8)
    axes[0].set_ylabel("RMS error (cm)")
    return save_figure(figure, path)
