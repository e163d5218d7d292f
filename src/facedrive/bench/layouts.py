"""Planned layouts and the learned prior against the baseline layouts, on expressions never seen.

Part of ``facedrive bench selection`` (issue 8). Per head:

Split
    The expressions are split into training and held-out ones, keeping each left/right
    pair on the same side (a seeded third of the pairs is held out). Planning and the
    prior see the training expressions on a training identity only; the test faces are
    other identities (the identity modes of the other half) with random mixes of 1-3
    held-out expressions, weights uniform in 0.3-1.
Layouts, at every count
    random (``draws`` seeded draws: their mean and the best draw), farthest-point
    sampling, the manual set plus random extras (the paper's recipe: the largest manual
    set of at most half the count, the rest random; ICT only), the geometry-only plan and
    the plan from the training expressions (:func:`facedrive.planning.plan_markers`, for
    each driver with that driver's error).
Drivers
    SSLPA (library defaults) and biharmonic; the learned prior (:mod:`facedrive.prior`)
    on SSLPA with the random layouts and with the planned one.

The MakeHuman head (``--data DIR`` holding ``makehuman/``) has one identity and no manual
set: its test faces are the neutral head with held-out expressions.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .config import BenchConfig
from .data import child_seed
from .plots import new_figure, save_figure
from .progress import progress_bar
from .tables import markdown_table, write_csv

__all__ = ["run_layouts", "SIZES", "Head", "split_expressions", "TARGETS"]

SIZES = {
    "full": {"heads": ("ict", "makehuman"), "resolution": "full", "counts": (30, 60, 120, 268), "pairs": 8,
             "draws": 5, "drivers": ("sslpa-ltsa", "biharmonic")},
    "quick": {"heads": ("ict",), "resolution": "mediate", "counts": (30, 60), "pairs": 2, "draws": 3,
              "drivers": ("sslpa-ltsa",)},
    "tiny": {"heads": ("ict",), "resolution": "sparse", "counts": (30,), "pairs": 1, "draws": 2,
             "drivers": ("sslpa-ltsa",)},
}

#: The issue's targets: planned vs mean random (fraction lower), prior vs SSLPA at the largest count,
#: planned + prior vs the best baseline layout at 60.
TARGETS = {"planned_vs_random": 0.30, "prior_at_largest": 0.10, "planned_prior_at_60": 0.35}
_MANUAL_COUNTS = (30, 60, 120, 201)
_HELD_OUT_FRACTION = 1 / 3


@dataclass
class Head:
    """One face model split for the experiment."""

    name: str
    mesh_faces: np.ndarray
    planning_source: np.ndarray
    training: np.ndarray  # (T, N, 3) training displacements
    test_pairs: list  # [(source, target)]
    manual: object  # callable count -> indices, or None
    n_train: int
    n_test: int


def split_expressions(names, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Training and held-out expression indices, left/right pairs kept on one side.

    Examples
    --------
    >>> train, test = split_expressions(["a_L", "a_R", "b", "c", "d_L", "d_R"], seed=0)
    >>> sorted(train.tolist() + test.tolist())
    [0, 1, 2, 3, 4, 5]
    >>> bool(({0, 1} <= set(train.tolist())) or ({0, 1} <= set(test.tolist())))
    True
    """
    def group(name: str) -> str:
        for left, right in (("_L", "_R"), ("-left-", "-right-")):
            if name.endswith(left) or name.endswith(right):
                return name[: -len(left)]
            if left in name or right in name:
                return name.replace(left, "-side-").replace(right, "-side-")
        return name

    groups = [group(str(n)) for n in names]
    unique = sorted(set(groups))
    order = np.random.default_rng(seed).permutation(len(unique))
    held = {unique[i] for i in order[: max(1, round(len(unique) * _HELD_OUT_FRACTION))]}
    test = np.array([i for i, g in enumerate(groups) if g in held], dtype=np.int64)
    train = np.array([i for i, g in enumerate(groups) if g not in held], dtype=np.int64)
    return train, test


def _mixes(expressions, chosen, count, rng):
    out = np.zeros((count,) + expressions.shape[1:])
    for i in range(count):
        pick = rng.choice(chosen, size=int(rng.integers(1, min(3, len(chosen)) + 1)), replace=False)
        out[i] = np.tensordot(rng.uniform(0.3, 1.0, len(pick)), expressions[pick], axes=1)
    return out


def _ict_head(resolution: str, data: Path | None, pairs: int, seed: int) -> Head:
    from ..datasets import load_face_model, load_resolution, manual_features

    root = data / "ict-facekit" if data is not None and (data / "ict-facekit" / "ict_face_model.npz").is_file() \
        else None
    model = load_face_model(root) if resolution == "full" and root is not None else load_resolution(resolution)
    expressions = model.expressions.astype(np.float64)
    train, test = split_expressions(model.expression_names, child_seed(seed, "layouts", "ict"))
    rng = np.random.default_rng(child_seed(seed, "layouts", "ict", "faces"))
    n_id = len(model.identities)
    half = n_id // 2
    planning_source = model.face(np.concatenate([rng.standard_normal(half), np.zeros(n_id - half)]))
    test_pairs = []
    for disp in _mixes(expressions, test, pairs, rng):
        source = model.face(np.concatenate([np.zeros(half), rng.standard_normal(n_id - half)]))
        test_pairs.append((source, source + disp))

    def manual(count):
        size = max([c for c in _MANUAL_COUNTS if c <= max(count // 2, 30)])
        size = min(size, count)
        indices, _ = manual_features(resolution, size, model=None if resolution == "full" else model)
        return indices

    return Head(f"ICT {model.n_vertices} vertices" + (" (80 identities)" if root is not None and resolution == "full"
                                                      else ""),
                model.faces, planning_source, expressions[train], test_pairs, manual, len(train), len(test))


def _makehuman_head(data: Path | None, pairs: int, seed: int) -> Head | None:
    path = None if data is None else data / "makehuman" / "makehuman_head.npz"
    if path is None or not path.is_file():
        return None
    with np.load(path) as d:
        neutral, faces = d["neutral"].astype(np.float64), d["faces"].astype(np.int64)
        expressions, names = d["deltas"].astype(np.float64), [str(n) for n in d["names"]]
    train, test = split_expressions(names, child_seed(seed, "layouts", "makehuman"))
    rng = np.random.default_rng(child_seed(seed, "layouts", "makehuman", "faces"))
    test_pairs = [(neutral, neutral + disp) for disp in _mixes(expressions, test, pairs, rng)]
    return Head(f"MakeHuman {len(neutral)} vertices", faces, neutral, expressions[train], test_pairs, None,
                len(train), len(test))


def run_layouts(config: BenchConfig, heads: tuple[str, ...] | None = None, counts: tuple[int, ...] | None = None,
                name: str = "selection_layouts") -> dict:
    """Run the held-out comparison; returns tables, figures, markdown and the targets' status.

    Parameters
    ----------
    config : BenchConfig
    heads : tuple of {"ict", "makehuman"}, optional
        Instead of the size level's heads (to run one head on its own).
    counts : tuple of int, optional
        Instead of the size level's marker counts (to split a long run).
    name : str
        Stem of the files written.
    """
    from ..datasets.features import random_features
    from ..datasets.sampling import farthest_point_sample
    from ..drivers import make_driver
    from ..mesh import Mesh
    from ..planning import plan_markers
    from ..solve import rms

    sizes = config.sizes(SIZES)
    if counts is not None:
        sizes["counts"] = tuple(counts)
    chosen = sizes["heads"] if heads is None else heads
    heads = [_ict_head(sizes["resolution"], config.data, sizes["pairs"], config.seed)] if "ict" in chosen else []
    if "makehuman" in chosen:
        mh = _makehuman_head(config.data, sizes["pairs"], config.seed)
        if mh is not None:
            heads.append(mh)
    rows = []
    drivers = sizes["drivers"]
    with progress_bar(config.progress) as (add_task, advance):
        task = add_task("selection: planned layouts", len(heads) * len(sizes["counts"]))
        for head in heads:
            plan_mesh = Mesh(head.planning_source, head.mesh_faces)
            n = len(head.planning_source)
            for count in sizes["counts"]:
                layouts = []
                for draw in range(sizes["draws"]):
                    layouts.append(("random", draw, random_features(n, count, child_seed(
                        config.seed, "layouts", head.name, count, draw))))
                start = int(np.argmax(np.linalg.norm(head.planning_source - head.planning_source.mean(0), axis=1)))
                layouts.append(("farthest-point", -1, np.concatenate(
                    [[start], farthest_point_sample(head.planning_source, np.arange(n), np.array([start]),
                                                    count - 1)])))
                if head.manual is not None:
                    manual = head.manual(count)
                    extra = random_features(n, count - len(manual), child_seed(config.seed, "layouts", "manual", count),
                                            exclude=manual)
                    layouts.append(("manual + random", -1, np.concatenate([manual, extra])))
                layouts.append(("geometry-only plan", -1, plan_markers(plan_mesh, count, seed=config.seed)))
                planned = {d: plan_markers(plan_mesh, count, training=head.training, driver=d) for d in drivers}
                for i, (source, target) in enumerate(head.test_pairs):
                    mesh = Mesh(source, head.mesh_faces)
                    for driver in drivers:
                        sets = layouts + [("planned", -1, planned[driver])]
                        for layout, draw, markers in sets:
                            with_prior = driver == "sslpa-ltsa" and layout in ("random", "planned")
                            # without the prior, SSLPA gives the same answer without its operator
                            params = {"prior": head.training} if with_prior else (
                                {"operator": False} if driver.startswith("sslpa") else {})
                            drv = make_driver(driver, mesh, markers, **params)
                            driven = drv.drive(target[markers])
                            plain = driven - drv.prior.correction((target - source)[markers][None])[0] \
                                if with_prior else driven
                            rows.append({"head": head.name, "driver": driver, "layout": layout, "count": count,
                                         "draw": draw, "pair": i, "rms": rms(plain, target)})
                            if with_prior:
                                rows.append({"head": head.name, "driver": "sslpa-ltsa + prior", "layout": layout,
                                             "count": count, "draw": draw, "pair": i, "rms": rms(driven, target)})
                advance(task)
    summary = _summary(rows)
    write_csv(config.out / f"{name}.csv", rows)
    write_csv(config.out / f"{name}_summary.csv", summary)
    figure = _plot(summary, config.out / f"{name}.png")
    targets = _targets(summary)
    return {"rows": rows, "summary": summary, "figure": figure.name, "targets": targets,
            "markdown": _markdown(heads, sizes, summary, targets, figure.name)}


def _summary(rows):
    """Per head, driver, layout and count: mean over pairs; over draws mean and best."""
    out = []
    keys = list(dict.fromkeys((r["head"], r["driver"], r["layout"], r["count"]) for r in rows))
    for key in keys:
        group = [r for r in rows if (r["head"], r["driver"], r["layout"], r["count"]) == key]
        draws = sorted({r["draw"] for r in group})
        per_draw = np.array([np.mean([r["rms"] for r in group if r["draw"] == d]) for d in draws])
        out.append(dict(zip(("head", "driver", "layout", "count"), key, strict=True), pairs=len(
            {r["pair"] for r in group}), draws=len(draws), mean=float(per_draw.mean()), best=float(per_draw.min())))
    return out


def _find(summary, head, driver, layout, count):
    return next((s for s in summary if (s["head"], s["driver"], s["layout"], s["count"]) == (head, driver, layout,
                                                                                          count)), None)


def _targets(summary) -> list[dict]:
    """Each target of the issue, per head and driver, with the numbers that decide it."""
    out = []
    for head in dict.fromkeys(s["head"] for s in summary):
        counts = sorted({s["count"] for s in summary if s["head"] == head})
        for driver in dict.fromkeys(s["driver"] for s in summary if s["head"] == head and "prior" not in s["driver"]):
            for count in counts:
                rand = _find(summary, head, driver, "random", count)
                planned = _find(summary, head, driver, "planned", count)
                geo = _find(summary, head, driver, "geometry-only plan", count)
                manual = _find(summary, head, driver, "manual + random", count)
                gain = 1 - planned["mean"] / rand["mean"]
                out.append({"head": head, "driver": driver, "count": count,
                            "target": f"planned >= {TARGETS['planned_vs_random']:.0%} below mean random",
                            "measured": f"{gain:.1%} lower ({planned['mean']:.4g} vs {rand['mean']:.4g} cm)",
                            "met": gain >= TARGETS["planned_vs_random"]})
                if manual is not None:
                    out.append({"head": head, "driver": driver, "count": count,
                                "target": "planned better than manual + random",
                                "measured": f"{planned['mean']:.4g} vs {manual['mean']:.4g} cm",
                                "met": planned["mean"] < manual["mean"]})
                out.append({"head": head, "driver": driver, "count": count,
                            "target": "geometry-only plan no worse than mean random",
                            "measured": f"{geo['mean']:.4g} vs {rand['mean']:.4g} cm "
                                        f"({1 - geo['mean'] / rand['mean']:.1%} below)",
                            "met": geo["mean"] <= rand["mean"]})
        for count in counts:
            for layout in ("random", "planned"):
                base = _find(summary, head, "sslpa-ltsa", layout, count)
                prior = _find(summary, head, "sslpa-ltsa + prior", layout, count)
                if base is None or prior is None:
                    continue
                gain = 1 - prior["mean"] / base["mean"]
                needed = TARGETS["prior_at_largest"] if count == counts[-1] and count >= 268 else 0.0
                out.append({"head": head, "driver": "sslpa-ltsa + prior", "count": count,
                            "target": f"prior on {layout} layouts >= {needed:.0%} below default SSLPA",
                            "measured": f"{gain:.1%} lower ({prior['mean']:.4g} vs {base['mean']:.4g} cm)",
                            "met": gain >= needed})
                biharmonic = _find(summary, head, "biharmonic", layout, count)
                if biharmonic is not None:
                    out.append({"head": head, "driver": "sslpa-ltsa + prior", "count": count,
                                "target": f"prior on {layout} layouts below biharmonic on them",
                                "measured": f"{1 - prior['mean'] / biharmonic['mean']:.1%} lower "
                                            f"({prior['mean']:.4g} vs {biharmonic['mean']:.4g} cm)",
                                "met": prior["mean"] < biharmonic["mean"]})
        if 60 in counts:
            both = _find(summary, head, "sslpa-ltsa + prior", "planned", 60)
            baselines = [s for s in summary if (s["head"], s["driver"], s["count"]) == (head, "sslpa-ltsa", 60)
                         and s["layout"] in ("random", "farthest-point", "manual + random")]
            if both is not None and baselines:
                best = min(baselines, key=lambda s: s["best"])
                gain = 1 - both["mean"] / best["best"]
                out.append({"head": head, "driver": "sslpa-ltsa + prior", "count": 60,
                            "target": f"planned + prior >= {TARGETS['planned_prior_at_60']:.0%} below the best "
                                      "baseline layout with SSLPA",
                            "measured": f"{gain:.1%} lower ({both['mean']:.4g} vs {best['best']:.4g} cm, "
                                        f"{best['layout']})",
                            "met": gain >= TARGETS["planned_prior_at_60"]})
    return out


_STYLE = {"random": ("o", "-", "tab:orange"), "farthest-point": ("s", ":", "tab:purple"),
          "manual + random": ("*", "-.", "tab:olive"), "geometry-only plan": ("^", "--", "0.45"),
          "planned": ("D", "-", "tab:blue")}


def _plot(summary, path):
    heads = list(dict.fromkeys(s["head"] for s in summary))
    drivers = list(dict.fromkeys(s["driver"] for s in summary))
    from matplotlib.ticker import NullLocator

    figure = new_figure(4.2 * len(drivers), 3.8 * len(heads))
    axes = figure.subplots(len(heads), len(drivers), squeeze=False)
    figure.subplots_adjust(hspace=0.45, wspace=0.25)
    for row, head in enumerate(heads):
        for col, driver in enumerate(drivers):
            ax = axes[row][col]
            for layout, (marker, line, colour) in _STYLE.items():
                points = sorted((s["count"], s["mean"], s["best"]) for s in summary
                                if (s["head"], s["driver"], s["layout"]) == (head, driver, layout))
                if not points:
                    continue
                counts, mean, best = (np.array(v) for v in zip(*points, strict=True))
                ax.plot(counts, mean, marker=marker, ls=line, label=layout + (" (mean of draws)" if layout == "random"
                                                                              else ""), color=colour)
                if layout == "random":
                    ax.plot(counts, best, marker=".", ls="--", color=colour, alpha=0.6, label="random (best draw)")
            counts_here = sorted({s["count"] for s in summary if s["head"] == head})
            ax.set_xscale("log")
            ax.set_yscale("log")
            ax.set_xticks(counts_here)
            ax.set_xticklabels([str(c) for c in counts_here])
            ax.xaxis.set_minor_locator(NullLocator())
            ax.set_title(f"{head}\n{driver}", fontsize=9)
            ax.set_xlabel("markers")
            ax.grid(True, which="both", alpha=0.3)
        axes[row][0].set_ylabel("RMS on held-out expressions (cm)")
    handles, labels = axes[0][0].get_legend_handles_labels()
    figure.legend(handles, labels, loc="upper center", bbox_to_anchor=(0.5, 0.0), ncol=3, fontsize=8, frameon=False)
    return save_figure(figure, path)


def _markdown(heads, sizes, summary, targets, figure_name) -> str:
    lines = ["### Planned layouts and the learned prior on held-out expressions (issue 8)", ""]
    for head in heads:
        lines.append(f"- {head.name}: {head.n_train} training and {head.n_test} held-out expressions (left/right "
                     f"pairs on one side), {len(head.test_pairs)} test faces"
                     + (" of other identities" if head.manual is not None else "") + ".")
    lines += ["", f"Random layouts: {sizes['draws']} seeded draws (mean, and the best draw). Plans: "
              "`fd.plan_markers` on a training identity with the training expressions (planned) or with the mesh "
              "alone (geometry-only plan). The prior: `facedrive.prior` with the training expressions, lambda by "
              "cross-validation over them.", "", f"![RMS against the number of markers]({figure_name})", "",
              markdown_table(summary, [("head", "head"), ("driver", "driver"), ("layout", "layout"),
                                       ("count", "markers"), ("mean", "mean RMS (cm)"), ("best", "best draw (cm)")],
                             {"mean": ".5f", "best": ".5f"}), "", "Targets:", "",
              markdown_table([dict(t, status="met" if t["met"] else "**missed**") for t in targets],
                             [("head", "head"), ("driver", "driver"), ("count", "markers"), ("target", "target"),
                              ("measured", "measured"), ("status", "status")])]
    manual = [t for t in targets if t["target"] == "planned better than manual + random"]
    if manual:
        wins = sum(t["met"] for t in manual)
        lines += ["", f"**The paper's question.** An optimised layout beats the paper's manual-plus-random recipe in "
                  f"{wins} of {len(manual)} cases (head, driver, count): "
                  + "; ".join(f"{t['count']} markers, {t['driver']}: {t['measured']}" for t in manual) + "."]
    return "\n".join(lines)
