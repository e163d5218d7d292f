"""Fig. 9-11: manual against random feature vertices, on the three resolutions.

The paper drives one face per resolution from random vertices (fig. 9: sparse 30, 80, 120;
mediate 80, 120, 150; dense 120, 150, 200) and from the animator's manual set (30 / 60 /
120), runs random selection 10 times and plots the best draw against the manual set
(fig. 11: sparse 30 vs 30, mediate 80 vs 60, dense 120 vs 120). Here each resolution is
run on several pairs; random draw ``j`` is one vertex set used on every pair (so a draw's
mean over the pairs says how good that set is) and the sets of one draw are nested across
counts. Random counts always include the manual count, for the comparison at equal count.

Writes ``selection.csv`` (one row per pair, method, selection, count and draw),
``selection_summary.csv``, ``selection.png`` (fig. 11's bars) and
``selection_counts.png`` (error against the number of random vertices, fig. 9's counts).
"""

from __future__ import annotations

import numpy as np

from .config import BenchConfig, ExperimentResult
from .data import child_seed
from .methods import drive_rms, sslpa_methods
from .plots import method_colour, new_figure, save_figure
from .progress import sweep
from .tables import markdown_table, write_csv
from .verdicts import error_falls_with_labels, manual_beats_random

__all__ = ["run", "SIZES", "PAPER_RANDOM_COUNTS", "PAPER_FIG11_RANDOM_COUNT"]

#: Fig. 9's numbers of random feature vertices per resolution.
PAPER_RANDOM_COUNTS = {"sparse": (30, 80, 120), "mediate": (80, 120, 150), "dense": (120, 150, 200)}
#: Fig. 11's random bar per resolution (against 30 / 60 / 120 manual).
PAPER_FIG11_RANDOM_COUNT = {"sparse": 30, "mediate": 80, "dense": 120}

SIZES = {
    "full": {"resolutions": ("sparse", "mediate", "dense"), "pairs": 10, "draws": 10,
             "random_counts": {"sparse": (30, 80, 120), "mediate": (60, 80, 120, 150), "dense": (120, 150, 200)}},
    "quick": {"resolutions": ("sparse", "mediate", "dense"), "pairs": 2, "draws": 3,
              "random_counts": {"sparse": (30, 80), "mediate": (60, 80), "dense": (120,)}},
    "tiny": {"resolutions": ("sparse",), "pairs": 1, "draws": 2, "random_counts": {"sparse": (30, 80)}},
}


def run(config: BenchConfig) -> ExperimentResult:
    """Measure manual against random feature vertices; see the module docstring.

    Parameters
    ----------
    config : BenchConfig

    Returns
    -------
    ExperimentResult
    """
    from ..datasets.features import manual_features, random_features

    sizes = config.sizes(SIZES)
    methods = sslpa_methods()

    def jobs(resolution, model):
        manual, _ = manual_features(resolution, model=model)
        sets = [("manual", len(manual), -1, manual)]
        for draw in range(sizes["draws"]):
            seed = child_seed(config.seed, "selection", resolution, draw)
            for count in sizes["random_counts"][resolution]:
                sets.append(("random", count, draw, random_features(model.n_vertices, count, seed)))
        return [(s, spec) for s in sets for spec in methods]

    rows = []
    for case in sweep(config, "selection", {r: sizes["pairs"] for r in sizes["resolutions"]}, jobs):
        (selection, count, draw, markers), spec = case.job
        rows.append({"resolution": case.resolution, "n_vertices": case.model.n_vertices, "pair": case.index,
                     "pair_seed": config.seed + case.index, "method": spec.label, "selection": selection,
                     "count": count, "draw": draw, "rms": drive_rms(spec, case.mesh, markers, case.pair.target).rms})

    summary = _summary(rows)
    out = config.out
    write_csv(out / "selection.csv", rows)
    write_csv(out / "selection_summary.csv", summary)
    figures = [_plot_bars(summary, out / "selection.png"), _plot_counts(summary, out / "selection_counts.png")]
    verdicts = _verdicts(summary)

    table = []
    for s in summary:
        table.append(dict(s, label=("manual" if s["selection"] == "manual" else f"random ({s['draws']} draws)")))
    body = "\n".join([
        f"{sizes['pairs']} pairs per resolution; manual sets of 30 / 60 / 120 on the sparse / mediate / dense face; "
        f"random sets drawn {sizes['draws']} times from all vertices of the head (the same set on every pair, nested "
        "across counts). For random selection, *best* is the draw with the lowest mean over the pairs (what the "
        "paper plots) and *mean* the average over draws; SSLPA with the library defaults.",
        "",
        "![manual against random feature vertices, as in fig. 11](selection.png)",
        "",
        "![RMS against the number of random feature vertices, fig. 9's counts](selection_counts.png)",
        "",
        markdown_table(table, [("resolution", "face"), ("method", "method"), ("label", "selection"),
                               ("count", "feature vertices"), ("mean", "mean RMS (cm)"),
                               ("best", "best draw (cm)"), ("worst", "worst draw (cm)"),
                               ("draw_std", "std over draws (cm)")],
                       {"mean": ".5f", "best": ".5f", "worst": ".5f", "draw_std": ".5f"}),
    ])
    from .layouts import run_layouts

    layouts = run_layouts(config)
    body += "\n\n" + layouts["markdown"]
    return ExperimentResult(
        name="selection", title="Manual against random feature vertices (fig. 9-11), and planned layouts",
        sizes=sizes, tables={"selection.csv": rows, "selection_summary.csv": summary,
                             "selection_layouts.csv": layouts["rows"],
                             "selection_layouts_summary.csv": layouts["summary"]},
        figures=[f.name for f in figures] + [layouts["figure"]], markdown=body, verdicts=verdicts,
    )


def _summary(rows: list[dict]) -> list[dict]:
    """Per resolution, method, selection and count: mean over pairs, and over draws best / mean / worst."""
    out = []
    keys = list(dict.fromkeys((r["resolution"], r["method"], r["selection"], r["count"]) for r in rows))
    for resolution, method, selection, count in keys:
        group = [r for r in rows if (r["resolution"], r["method"], r["selection"], r["count"])
                 == (resolution, method, selection, count)]
        draws = sorted({r["draw"] for r in group})
        per_draw = np.array([np.mean([r["rms"] for r in group if r["draw"] == d]) for d in draws])
        out.append({"resolution": resolution, "method": method, "selection": selection, "count": count,
                    "pairs": len({r["pair"] for r in group}), "draws": len(draws),
                    "mean": float(per_draw.mean()), "best": float(per_draw.min()), "worst": float(per_draw.max()),
                    "draw_std": float(per_draw.std()), "best_draw": int(draws[int(per_draw.argmin())])})
    return out


def _find(summary, resolution, method, selection, count=None):
    for s in summary:
        if (s["resolution"], s["method"], s["selection"]) == (resolution, method, selection) and (
                count is None or s["count"] == count):
            return s
    return None


def _verdicts(summary: list[dict]) -> list:
    equal, larger, curves = [], [], {}
    for s in summary:
        if s["selection"] != "manual":
            continue
        res, method = s["resolution"], s["method"]
        same = _find(summary, res, method, "random", s["count"])
        if same is not None:
            equal.append({"resolution": res, "method": method, "manual_count": s["count"],
                          "random_count": same["count"], "manual": s["mean"], "random_best": same["best"],
                          "random_mean": same["mean"]})
        more = PAPER_FIG11_RANDOM_COUNT.get(res)
        bigger = _find(summary, res, method, "random", more) if more and more > s["count"] else None
        if bigger is not None:
            larger.append({"resolution": res, "method": method, "manual_count": s["count"], "random_count": more,
                           "manual": s["mean"], "random_best": bigger["best"], "random_mean": bigger["mean"]})
        randoms = sorted((r["count"], r["mean"]) for r in summary
                         if (r["resolution"], r["method"], r["selection"]) == (res, method, "random"))
        if len(randoms) >= 2:
            curves[f"{res} {method}, random"] = tuple(zip(*randoms, strict=False))
    verdicts = [manual_beats_random(equal)]
    if larger:
        verdicts.append(manual_beats_random(
            larger, claim="on the mediate face 60 manual feature vertices beat 80 random ones (fig. 11)"))
    verdicts.append(error_falls_with_labels(
        curves, experiment="selection",
        claim="with random selection the result improves as the number of feature vertices grows (fig. 9)"))
    return verdicts


def _plot_bars(summary, path):
    methods = list(dict.fromkeys(s["method"] for s in summary))
    resolutions = list(dict.fromkeys(s["resolution"] for s in summary))
    figure = new_figure(4.6 * len(methods), 3.8)
    axes = figure.subplots(1, len(methods), sharey=True, squeeze=False)[0]
    kinds = [("manual", "manual selection", "0.25"), ("best", "random, best draw", "tab:orange"),
             ("mean", "random, mean of draws (± std)", "tab:olive"), ("fig11", "random, best draw, fig. 11's count",
                                                                      "tab:red")]
    width = 0.2
    for ax, method in zip(axes, methods, strict=False):
        used = set()
        for x, res in enumerate(resolutions):
            manual = _find(summary, res, method, "manual")
            same = _find(summary, res, method, "random", manual["count"]) if manual else None
            fig11 = PAPER_FIG11_RANDOM_COUNT.get(res)
            extra = _find(summary, res, method, "random", fig11) if fig11 and manual and fig11 != manual["count"] \
                else None
            bars = []
            if manual:
                bars.append(("manual", manual["mean"], 0.0, manual["count"]))
            if same:
                bars += [("best", same["best"], 0.0, same["count"]), ("mean", same["mean"], same["draw_std"],
                                                                       same["count"])]
            if extra:
                bars.append(("fig11", extra["best"], 0.0, extra["count"]))
            offsets = (np.arange(len(bars)) - (len(bars) - 1) / 2) * width
            for (kind, value, err, count), dx in zip(bars, offsets, strict=False):
                label, colour = next((lab, col) for k, lab, col in kinds if k == kind)
                ax.bar(x + dx, value, width * 0.95, yerr=err if err else None, color=colour, capsize=2,
                       label=label if kind not in used else None)
                used.add(kind)
                ax.text(x + dx, value + err, str(count), ha="center", va="bottom", fontsize=7)
        ax.set_xticks(range(len(resolutions)))
        ax.set_xticklabels(resolutions)
        ax.set_xlabel("type of face")
        ax.set_title(f"SSLPA with {method.split('-')[1].upper()} patch")
        ax.grid(True, axis="y", alpha=0.3)
    axes[0].set_ylabel("RMS error (cm)")
    handles = {}
    for ax in axes:  # one legend below the panels, so it hides no bar
        for handle, label in zip(*ax.get_legend_handles_labels(), strict=False):
            handles.setdefault(label, handle)
    figure.legend(list(handles.values()), list(handles), loc="upper center", bbox_to_anchor=(0.5, 0.0),
                  ncol=len(handles), fontsize=8, frameon=False)
    return save_figure(figure, path)


def _plot_counts(summary, path):
    resolutions = list(dict.fromkeys(s["resolution"] for s in summary))
    methods = list(dict.fromkeys(s["method"] for s in summary))
    figure = new_figure(4.0 * len(resolutions), 3.4)
    axes = figure.subplots(1, len(resolutions), squeeze=False)[0]
    for ax, res in zip(axes, resolutions, strict=False):
        for method in methods:
            colour = method_colour(method)
            randoms = sorted(((s["count"], s["mean"], s["best"], s["draw_std"]) for s in summary
                              if (s["resolution"], s["method"], s["selection"]) == (res, method, "random")))
            if randoms:
                c, mean, best, std = (np.array(v) for v in zip(*randoms, strict=False))
                ax.plot(c, mean, color=colour, marker="o", label=f"{method} random, mean of draws")
                ax.fill_between(c, mean - std, mean + std, color=colour, alpha=0.15)
                ax.plot(c, best, color=colour, ls="--", marker=".", label=f"{method} random, best draw")
            manual = _find(summary, res, method, "manual")
            if manual:
                ax.plot([manual["count"]], [manual["mean"]], color=colour, marker="*", ms=14, ls="none",
                        markeredgecolor="k", label=f"{method} manual")
        ax.set_title(f"{res} face")
        ax.set_xlabel("number of feature vertices")
        ax.grid(True, alpha=0.3)
    axes[0].set_ylabel("RMS error (cm)")
    handles, labels = axes[0].get_legend_handles_labels()
    figure.legend(handles, labels, loc="upper center", bbox_to_anchor=(0.5, 0.0), ncol=len(methods) * 3 // 2 or 1,
                  fontsize=8, frameon=False)
    return save_figure(figure, path)
