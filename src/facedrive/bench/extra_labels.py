"""Fig. 14-15: random extra labels added to the manual set.

The paper keeps the 30 / 60 / 120 manual vertices of the sparse / mediate / dense face and
adds a growing group of random vertices from the whole head (fig. 14: up to 50 / 500 /
1,000 extras, one face each; fig. 15: the dense curve averaged over 50 pairs), finding the
error falls and then levels off beyond 50 / 150 / 200 extras -- its final choice of
80 / 210 / 320 feature vertices. Here the extras of a pair are one seeded permutation of
the non-manual vertices, so a larger group contains every smaller one and a curve shows
the effect of adding labels, not of redrawing them.

Writes ``extra_labels.csv`` (one row per pair, method and count), ``extra_labels_summary.csv``,
``extra_labels.png`` (fig. 14: one face per resolution, with the mean over pairs) and
``extra_labels_dense.png`` (fig. 15: the dense mean over pairs).
"""

from __future__ import annotations

import numpy as np

from .config import BenchConfig, ExperimentResult
from .data import child_seed
from .methods import drive_rms, sslpa_methods
from .plots import method_colour, new_figure, save_figure
from .progress import sweep
from .tables import markdown_table, summarise, write_csv
from .verdicts import error_falls_with_labels, error_levels_off

__all__ = ["run", "SIZES", "PAPER_KNEES"]

#: Extras beyond which the paper finds the error stable, and uses: 30+50, 60+150, 120+200.
PAPER_KNEES = {"sparse": 50, "mediate": 150, "dense": 200}

SIZES = {
    "full": {"resolutions": ("sparse", "mediate", "dense"), "pairs": 10, "dense_pairs": 50,
             "extras": {"sparse": tuple(range(0, 51, 5)), "mediate": tuple(range(0, 501, 50)),
                        "dense": tuple(range(0, 1001, 100))}},
    "quick": {"resolutions": ("sparse", "mediate", "dense"), "pairs": 2, "dense_pairs": 2,
              "extras": {"sparse": (0, 25, 50), "mediate": (0, 150, 300), "dense": (0, 200, 400)}},
    "tiny": {"resolutions": ("sparse",), "pairs": 1, "dense_pairs": 1, "extras": {"sparse": (0, 25, 50, 75)}},
}


def run(config: BenchConfig) -> ExperimentResult:
    """Measure RMS against the number of extra labels; see the module docstring.

    Parameters
    ----------
    config : BenchConfig

    Returns
    -------
    ExperimentResult
    """
    from ..datasets.features import manual_plus_random

    sizes = config.sizes(SIZES)
    methods = sslpa_methods()

    def n_pairs(res):
        return sizes["dense_pairs"] if res == "dense" else sizes["pairs"]

    def features(res, model, i, pair):
        every, names = manual_plus_random(res, max(sizes["extras"][res]), seed=child_seed(
            config.seed, "extra-labels", res, i), model=model)
        return every, sum(not n.startswith("random_") for n in names)

    def jobs(res, model):
        return [(extra, spec) for extra in sorted(sizes["extras"][res]) for spec in methods]

    rows = []
    pairs = {res: n_pairs(res) for res in sizes["resolutions"]}
    for case in sweep(config, "extra labels", pairs, jobs, features):
        (every, n_manual), (extra, spec) = case.prepared, case.job
        markers = every[: n_manual + extra]
        rows.append({"resolution": case.resolution, "pair": case.index, "pair_seed": config.seed + case.index,
                     "method": spec.label, "n_manual": n_manual, "n_extra": extra, "n_features": len(markers),
                     "rms": drive_rms(spec, case.mesh, markers, case.pair.target).rms})

    summary = summarise(rows, ["resolution", "method", "n_extra"])
    out = config.out
    write_csv(out / "extra_labels.csv", rows)
    write_csv(out / "extra_labels_summary.csv", summary)
    figures = [_plot_per_resolution(rows, summary, out / "extra_labels.png")]
    if "dense" in sizes["resolutions"]:
        figures.append(_plot_dense(summary, sizes["dense_pairs"], out / "extra_labels_dense.png"))

    curves, knees = {}, {}
    for res in sizes["resolutions"]:
        for spec in methods:
            pts = sorted((s["n_extra"], s["mean"]) for s in summary
                         if s["resolution"] == res and s["method"] == spec.label)
            label = f"{res} {spec.label}"
            curves[label] = tuple(zip(*pts, strict=False))
            knees[label] = PAPER_KNEES[res]
    verdicts = [error_falls_with_labels(curves), error_levels_off(curves, knees)]

    table = []
    for res in sizes["resolutions"]:
        for extra in sorted(sizes["extras"][res]):
            row = {"resolution": res, "n_extra": extra}
            for spec in methods:
                s = next(x for x in summary if (x["resolution"], x["method"], x["n_extra"]) == (res, spec.label, extra))
                row[spec.label] = f"{s['mean']:.5f} ± {s['std']:.5f}"
                row["n_features"] = next(r["n_features"] for r in rows
                                         if r["resolution"] == res and r["n_extra"] == extra)
            table.append(row)
    pairs_text = ", ".join(f"{res} {n_pairs(res)}" for res in sizes["resolutions"])
    body = "\n".join([
        f"The manual set of each resolution plus a growing group of random extras from the rest of the head, "
        f"nested per pair; pairs per resolution: {pairs_text}. SSLPA with the library defaults.",
        "",
        "![RMS against the number of extra labels, as in fig. 14](extra_labels.png)",
        "",
    ] + (["![dense face, mean over pairs, as in fig. 15](extra_labels_dense.png)", ""]
         if "dense" in sizes["resolutions"] else []) + [
        "Mean ± std over the pairs (cm):",
        "",
        markdown_table(table, [("resolution", "face"), ("n_extra", "extra labels"), ("n_features", "feature vertices")]
                       + [(m.label, m.label) for m in methods]),
    ])
    return ExperimentResult(
        name="extra-labels", title="Extra labels: manual plus random feature vertices (fig. 14-15)", sizes=sizes,
        tables={"extra_labels.csv": rows, "extra_labels_summary.csv": summary}, figures=[f.name for f in figures],
        markdown=body, verdicts=verdicts,
    )


def _plot_per_resolution(rows, summary, path):
    resolutions = list(dict.fromkeys(r["resolution"] for r in rows))
    methods = list(dict.fromkeys(r["method"] for r in rows))
    figure = new_figure(6.4, 2.4 * len(resolutions))
    axes = figure.subplots(len(resolutions), 1, squeeze=False)[:, 0]
    for ax, res in zip(axes, resolutions, strict=False):
        several = len({r["pair"] for r in rows if r["resolution"] == res}) > 1
        for method in methods:
            colour = method_colour(method)
            first = sorted((r["n_extra"], r["rms"]) for r in rows
                           if r["resolution"] == res and r["method"] == method and r["pair"] == 0)
            ax.plot(*zip(*first, strict=False), color=colour, marker=".", label=f"{method.split('-')[1]} patch, pair 1")
            if several:
                mean = sorted((s["n_extra"], s["mean"]) for s in summary
                              if s["resolution"] == res and s["method"] == method)
                ax.plot(*zip(*mean, strict=False), color=colour, ls="--",
                        label=f"{method.split('-')[1]} patch, mean over pairs")
        if res in PAPER_KNEES:
            ax.axvline(PAPER_KNEES[res], color="0.5", ls=":", lw=1, label="the paper's choice")
        ax.set_title(f"{res.capitalize()}", fontsize=10)
        ax.set_ylabel("RMS error (cm)")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7)
    axes[-1].set_xlabel("number of extra labels")
    figure.tight_layout()
    return save_figure(figure, path)


def _plot_dense(summary, n_pairs, path):
    figure = new_figure(6.4, 3.0)
    ax = figure.add_subplot(1, 1, 1)
    for method in dict.fromkeys(s["method"] for s in summary):
        pts = sorted((s["n_extra"], s["mean"], s["std"]) for s in summary
                     if s["resolution"] == "dense" and s["method"] == method)
        c, mean, std = (np.array(v) for v in zip(*pts, strict=False))
        colour = method_colour(method)
        ax.plot(c, mean, color=colour, marker="o", ms=4, label=f"{method.split('-')[1]} patch")
        ax.fill_between(c, mean - std, mean + std, color=colour, alpha=0.15)
    ax.axvline(PAPER_KNEES["dense"], color="0.5", ls=":", lw=1, label="the paper's choice (200)")
    ax.set_xlabel("number of extra labels")
    ax.set_ylabel("average RMS error (cm)")
    ax.set_title(f"Dense face, mean ± std over {n_pairs} pairs", fontsize=10)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    return save_figure(figure, path)
