"""Fig. 20-22: every driver against the truth, on the dense face and the full surface.

The paper drives 50 dense pairs from 320 feature vertices (its 120 manual + 200 random)
with RBF interpolation, Laplacian editing and SSLPA with LLE and LTS patches, and reports
the mean RMS 1.6630 / 1.1567 / 1.1540 / 1.0783. Here every driver of
:func:`facedrive.drivers.driver_names` runs on the same pairs and feature sets, SSLPA with
the library defaults and also with the other formulation (eq. 16 taken literally, in
absolute coordinates, next to the displacement form), on the dense face and on the full
11,248-vertex ICT skin. Set-up and per-frame times are measured on the first pair with
every driver's defaults (SSLPA's N x m operator included). A few dense pairs are rendered:
source | each method | truth, with per-vertex error heat maps, front and side.

Writes ``compare.csv`` (one row per resolution, pair and method), ``compare_summary.csv``,
``timing.csv``, ``compare_<face>.png`` (fig. 20: RMS per pair), ``compare_summary.png``,
``timing.png`` and ``render_<face>_pair<k>.png`` / ``render_<face>_formulation.png``.
"""

from __future__ import annotations

import time

import numpy as np

from ..errors import FaceDriveError
from .config import BenchConfig, ExperimentResult
from .data import child_seed
from .methods import MethodSpec, drive_rms, sslpa_defaults
from .paper import PAPER_TO_OURS
from .plots import method_colour, new_figure, save_figure
from .progress import progress_bar, sweep
from .tables import markdown_table, write_csv
from .verdicts import best_configuration, method_ranking

__all__ = ["run", "SIZES", "comparison_methods"]

SIZES = {
    "full": {"resolutions": ("dense", "full"), "pairs": 50, "full_pairs": 50, "n_manual": 120, "n_extra": 200,
             "rendered_pairs_count": 3, "timing_frames": 50, "timing_repeats": 3},
    "quick": {"resolutions": ("dense", "full"), "pairs": 2, "full_pairs": 1, "n_manual": 120, "n_extra": 200,
              "rendered_pairs_count": 1, "timing_frames": 5, "timing_repeats": 1},
    "tiny": {"resolutions": ("sparse",), "pairs": 1, "full_pairs": 1, "n_manual": 30, "n_extra": 50,
             "rendered_pairs_count": 1, "timing_frames": 2, "timing_repeats": 1},
}

_NO_DRIVING = "source (no driving)"
_FACE_NAMES = {"sparse": "sparse face", "mediate": "mediate face", "dense": "dense face", "full": "full surface"}


def comparison_methods() -> list[MethodSpec]:
    """Every registered driver with its defaults, and SSLPA also in its other formulation.

    Returns
    -------
    list of MethodSpec
        E.g. ``sslpa-lle``, ``sslpa-lle (absolute)``, ``sslpa-ltsa``, ..., ``rbf``, ``arap``.
    """
    from ..drivers import driver_names

    default = sslpa_defaults()["formulation"]
    other = "absolute" if default == "displacement" else "displacement"
    specs = []
    for name in driver_names():
        specs.append(MethodSpec(name, name))
        if name.startswith("sslpa-"):
            specs.append(MethodSpec(f"{name} ({other})", name, (("formulation", other),)))
    return specs


def run(config: BenchConfig) -> ExperimentResult:
    """Compare every driver; see the module docstring.

    Parameters
    ----------
    config : BenchConfig

    Returns
    -------
    ExperimentResult
    """
    from ..datasets.features import manual_plus_random
    from ..solve import rms

    sizes = config.sizes(SIZES)
    methods = comparison_methods()
    out = config.out
    rows, timing, keep = [], [], {}
    render_res = next(r for r in sizes["resolutions"] if r != "full") if any(
        r != "full" for r in sizes["resolutions"]) else sizes["resolutions"][0]
    counts = {r: sizes["full_pairs"] if r == "full" else sizes["pairs"] for r in sizes["resolutions"]}
    n_features = {}

    def features(res, model, i, pair):
        return manual_plus_random(res, sizes["n_extra"], seed=child_seed(config.seed, "compare", i),
                                  count=sizes["n_manual"], model=model)[0]

    first = {}  # resolution -> (model, first pair, its feature vertices), for the timings
    for case in sweep(config, "compare", counts, methods, features):
        res, i, pair, markers, spec = case.resolution, case.index, case.pair, case.prepared, case.job
        n_features[res] = len(markers)
        base = {"resolution": res, "n_vertices": case.model.n_vertices, "pair": i, "pair_seed": config.seed + i,
                "n_features": len(markers)}
        rendered = res == render_res and i < sizes["rendered_pairs_count"] and config.pictures
        if case.job_index == 0:
            first.setdefault(res, (case.model, pair, markers))
            rows.append(dict(base, method=_NO_DRIVING, rms=rms(pair.source, pair.target), note=""))
            if rendered:
                keep[(res, i)] = {"source": pair.source, "truth": pair.target, "faces": case.model.faces,
                                  "results": {}, "errors": {}, "rms": {}}
        try:
            driven = drive_rms(spec, case.mesh, markers, pair.target)
            value, result, per_vertex, note = driven.rms, driven.result, driven.per_vertex, ""
        except FaceDriveError as exc:  # a configuration this set-up cannot solve: record, go on
            value, result, per_vertex, note = float("nan"), None, None, str(exc)
        rows.append(dict(base, method=spec.label, rms=value, note=note))
        if rendered and result is not None:
            keep[(res, i)]["results"][spec.label] = result
            keep[(res, i)]["errors"][spec.label] = per_vertex
            keep[(res, i)]["rms"][spec.label] = value
    with progress_bar(config.progress) as (add_task, advance):
        for res, (model, pair, markers) in first.items():
            timing += _timings(res, model, pair, markers, methods, sizes, config, add_task, advance)

    summary = _summary(rows)
    write_csv(out / "compare.csv", rows)
    write_csv(out / "compare_summary.csv", summary)
    write_csv(out / "timing.csv", timing)
    figures = [_plot_per_pair(rows, res, out / f"compare_{res}.png") for res in sizes["resolutions"]]
    figures += [_plot_summary(summary, out / "compare_summary.png"), _plot_timing(timing, out / "timing.png")]
    renders = _render(keep, out, config) if config.pictures else []

    verdicts, means_by_face, best_parts = [], {}, []
    for res in sizes["resolutions"]:
        face = _FACE_NAMES[res]
        means = {s["method"]: s["mean"] for s in summary if s["resolution"] == res}
        per_pair = {m: np.array([r["rms"] for r in rows if r["resolution"] == res and r["method"] == m])
                    for m in means}
        paper_means = {p: means[o] for p, o in PAPER_TO_OURS.items() if o in means}
        paper_pairs = {p: per_pair[o] for p, o in PAPER_TO_OURS.items() if o in per_pair}
        where = f", on the {face}"
        verdicts += method_ranking(paper_means, paper_pairs, where=where)
        sslpa = {m: v for m, v in means.items() if m.startswith("sslpa-") and np.isfinite(v)}
        label, text = best_configuration(sslpa, {m: per_pair[m] for m in sslpa})
        best_parts.append(f"On the {face}: {text}")
        means_by_face[f"{face} ({_vertex_count(rows, res):,} vertices)"] = means
    best_text = " ".join(best_parts) + (
        f" Library defaults used for both patch kinds: {', '.join(f'{k} = {v}' for k, v in sslpa_defaults().items())}.")

    body = _markdown(sizes, counts, n_features, summary, timing, figures, renders, rows)
    return ExperimentResult(
        name="compare", title="Comparison with other methods (fig. 20-22)",
        sizes=dict(sizes, n_features=n_features.get(sizes["resolutions"][0])),
        tables={"compare.csv": rows, "compare_summary.csv": summary, "timing.csv": timing},
        figures=[f.name for f in figures] + [p.name for p in renders], markdown=body, verdicts=verdicts,
        summary={"means": means_by_face, "best_text": best_text,
                 "pairs": {k: counts[r] for k, r in zip(means_by_face, sizes["resolutions"], strict=False)},
                 "n_features": {k: n_features[r] for k, r in zip(means_by_face, sizes["resolutions"], strict=False)}},
    )


def _vertex_count(rows, res) -> int:
    return next(r["n_vertices"] for r in rows if r["resolution"] == res)


def _timings(res, model, pair, markers, methods, sizes, config, add_task, advance) -> list[dict]:
    """Set-up and per-frame times on one pair with every driver's own defaults."""
    mesh = model.mesh(pair.source)
    one = pair.target[markers]
    rng = np.random.default_rng(child_seed(config.seed, "timing"))
    frames = one[None] + 0.01 * rng.standard_normal((sizes["timing_frames"], len(markers), 3))
    rows = []
    task = add_task(f"timing ({model.n_vertices} vertices)", len(methods))
    for spec in methods:
        setup = np.inf
        try:
            for _ in range(sizes["timing_repeats"]):
                start = time.perf_counter()
                driver = spec.build(mesh, markers, fast=False)
                setup = min(setup, time.perf_counter() - start)
        except FaceDriveError:
            advance(task)
            continue
        frame = np.inf
        for _ in range(max(3, sizes["timing_repeats"])):
            start = time.perf_counter()
            driver.drive(one)
            frame = min(frame, time.perf_counter() - start)
        start = time.perf_counter()
        driver.drive(frames)
        batch = (time.perf_counter() - start) / len(frames)
        rows.append({"resolution": res, "n_vertices": model.n_vertices, "n_features": len(markers),
                     "method": spec.label, "setup_s": setup, "frame_s": frame, "batch_frame_s": batch,
                     "batch_frames": len(frames), "frame_ms": 1e3 * frame, "batch_frame_ms": 1e3 * batch})
        advance(task)
    return rows


def _summary(rows: list[dict]) -> list[dict]:
    out = []
    for res in dict.fromkeys(r["resolution"] for r in rows):
        ref = np.array([r["rms"] for r in rows if r["resolution"] == res and r["method"] == "sslpa-ltsa"])
        for method in dict.fromkeys(r["method"] for r in rows if r["resolution"] == res):
            v = np.array([r["rms"] for r in rows if r["resolution"] == res and r["method"] == method])
            ok = np.isfinite(v)
            row = {"resolution": res, "method": method, "pairs": int(ok.sum()), "failed": int((~ok).sum())}
            if ok.any():
                row.update(mean=float(v[ok].mean()), std=float(v[ok].std()), median=float(np.median(v[ok])),
                           min=float(v[ok].min()), max=float(v[ok].max()))
            else:
                row.update(mean=float("nan"), std=float("nan"), median=float("nan"), min=float("nan"),
                           max=float("nan"))
            if len(ref) == len(v) and np.isfinite(ref).all() and ok.all():
                row["ratio_to_ltsa"] = float(v.mean() / ref.mean())
                row["below_ltsa"] = int(np.sum(v < ref))
            out.append(row)
    return out


def _markdown(sizes, counts, n_features, summary, timing, figures, renders, rows) -> str:
    lines = [
        f"{n_features.get(sizes['resolutions'][0])} feature vertices per pair ({sizes['n_manual']} manual + "
        f"{sizes['n_extra']} random, drawn per pair, the same for every method); pairs: "
        + ", ".join(f"{_FACE_NAMES[r]} {counts[r]}" for r in sizes["resolutions"])
        + ". Every driver with its defaults; `(absolute)` / `(displacement)` is SSLPA in the formulation that is "
        "not the library default. *ratio* is the mean over SSLPA-LTSA's mean; *below LTSA* counts the pairs "
        "where the method beats `sslpa-ltsa`.",
        "",
    ]
    for res in sizes["resolutions"]:
        face_rows = [s for s in summary if s["resolution"] == res]
        face_rows.sort(key=lambda s: (s["method"] == _NO_DRIVING, s["mean"] if np.isfinite(s["mean"]) else np.inf))
        lines += [f"**{_FACE_NAMES[res]}** ({_vertex_count(rows, res):,} vertices, {counts[res]} "
                  f"pair{'s' if counts[res] != 1 else ''}):", "",
                  markdown_table(face_rows, [("method", "method"), ("mean", "mean RMS (cm)"), ("std", "std"),
                                             ("median", "median"), ("max", "max"), ("ratio_to_ltsa", "ratio"),
                                             ("below_ltsa", "below LTSA"), ("failed", "failed")],
                                 {"mean": ".5f", "std": ".5f", "median": ".5f", "max": ".5f",
                                  "ratio_to_ltsa": ".3f"}), ""]
    for f in figures:
        if f.name.startswith("compare_") and f.name != "compare_summary.png":
            res = f.stem.split("_", 1)[1]
            lines += [f"![RMS per pair on the {_FACE_NAMES[res]}, as in fig. 20]({f.name})", ""]
    lines += ["![mean RMS per method](compare_summary.png)", "",
              "**Time** (first pair; best of repeats; set-up = everything done once per mesh and feature set, "
              "SSLPA's N x m operator included; per frame = one (m, 3) frame, and a frame of a batch):", "",
              markdown_table(timing, [("resolution", "face"), ("method", "method"), ("setup_s", "set-up (s)"),
                                      ("frame_ms", "one frame (ms)"), ("batch_frame_ms", "per frame in a batch (ms)"),
                                      ("batch_frames", "batch")],
                             {"setup_s": ".3f", "frame_ms": ".2f", "batch_frame_ms": ".2f"}), "",
              "![set-up and per-frame time](timing.png)", ""]
    if renders:
        lines += ["**Pictures** (fig. 21-22): source | each method | truth, front and side; below each shape its "
                  "per-vertex error (distance to the truth, cm) on one colour scale per picture, capped at the "
                  "99th percentile of the errors shown.", ""]
        lines += [f"![rendered comparison]({p.name})" for p in renders]
        lines.append("")
    return "\n".join(lines)


def _plot_per_pair(rows, res, path):
    methods = [m for m in dict.fromkeys(r["method"] for r in rows if r["resolution"] == res)
               if not _is_variant(m) and m != _NO_DRIVING]
    figure = new_figure(7.5, 3.6)
    ax = figure.add_subplot(1, 1, 1)
    for method in methods:
        pts = sorted((r["pair"], r["rms"]) for r in rows if r["resolution"] == res and r["method"] == method)
        x, y = zip(*pts, strict=False)
        paper = method in PAPER_TO_OURS.values()
        ax.plot(np.array(x) + 1, y, color=method_colour(method), marker="o" if paper else ".", ms=4 if paper else 3,
                lw=1.5 if paper else 0.8, ls="-" if paper else "--", label=method)
    ax.set_xlabel("sample ID")
    ax.set_ylabel("RMS error (cm)")
    ax.set_title(f"{_FACE_NAMES[res].capitalize()}: RMS per pair")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7, ncol=2)
    return save_figure(figure, path)


def _is_variant(method: str) -> bool:
    return method.endswith(("(absolute)", "(displacement)"))


def _plot_summary(summary, path):
    from matplotlib.patches import Patch

    resolutions = list(dict.fromkeys(s["resolution"] for s in summary))
    methods = list(dict.fromkeys(s["method"] for s in summary))
    figure = new_figure(7.0, 0.32 * len(methods) * max(1, len(resolutions)) + 1.2)
    ax = figure.add_subplot(1, 1, 1)
    height = 0.8 / len(resolutions)
    for k, res in enumerate(resolutions):
        for j, method in enumerate(methods):
            s = next((x for x in summary if x["resolution"] == res and x["method"] == method), None)
            if s is None or not np.isfinite(s["mean"]):
                continue
            y = j + (k - (len(resolutions) - 1) / 2) * height
            colour = method_colour(method) if method != _NO_DRIVING else "0.6"
            ax.barh(y, s["mean"], height * 0.9, xerr=s["std"] if s["pairs"] > 1 else None, color=colour,
                    alpha=1.0 if k == 0 else 0.5, capsize=2, hatch="//" if _is_variant(method) else None,
                    edgecolor="k", lw=0.3)
            ax.text((s["mean"] + (s["std"] if s["pairs"] > 1 else 0.0)) * 1.04, y, f"{s['mean']:.4f}", va="center",
                    fontsize=6)
    ax.set_yticks(range(len(methods)))
    ax.set_yticklabels(methods, fontsize=8)
    ax.invert_yaxis()
    ax.set_xscale("log")
    ax.set_xlabel("mean RMS error over pairs (cm, log scale), ± std")
    ax.legend(handles=[Patch(facecolor="0.3", alpha=1.0 if k == 0 else 0.5, label=_FACE_NAMES[r])
                       for k, r in enumerate(resolutions)], fontsize=8, loc="lower right")
    ax.grid(True, axis="x", which="both", alpha=0.3)
    return save_figure(figure, path)


def _plot_timing(timing, path):
    from matplotlib.patches import Patch

    resolutions = list(dict.fromkeys(t["resolution"] for t in timing))
    methods = list(dict.fromkeys(t["method"] for t in timing))
    figure = new_figure(10.0, 0.28 * len(methods) * max(1, len(resolutions)) + 1.4)
    axes = figure.subplots(1, 2, sharey=True)
    height = 0.8 / max(1, len(resolutions))
    for ax, key, title in ((axes[0], "setup_s", "set-up time (s)"), (axes[1], "frame_s", "time per frame (s)")):
        for k, res in enumerate(resolutions):
            for j, method in enumerate(methods):
                t = next((x for x in timing if x["resolution"] == res and x["method"] == method), None)
                if t is None:
                    continue
                y = j + (k - (len(resolutions) - 1) / 2) * height
                ax.barh(y, t[key], height * 0.9, color=method_colour(method), alpha=1.0 if k == 0 else 0.5,
                        hatch="//" if _is_variant(method) else None, edgecolor="k", lw=0.3)
        ax.set_xscale("log")
        ax.set_xlabel(title + ", log scale")
        ax.grid(True, axis="x", which="both", alpha=0.3)
    axes[0].set_yticks(range(len(methods)))
    axes[0].set_yticklabels(methods, fontsize=8)
    axes[0].invert_yaxis()
    axes[1].legend(handles=[Patch(facecolor="0.3", alpha=1.0 if k == 0 else 0.5,
                                  label=f"{_FACE_NAMES[r]} "
                                        f"({next(t['n_vertices'] for t in timing if t['resolution'] == r):,} "
                                        "vertices)") for k, r in enumerate(resolutions)], fontsize=8)
    figure.suptitle(f"Time per method, {timing[0]['n_features'] if timing else 0} feature vertices (first pair, "
                    "best of repeats)", fontsize=10)
    return save_figure(figure, path)


def _render(keep, out, config) -> list:
    from ..export.render import render_comparison

    pictures = []
    for (res, i), data in keep.items():
        shown = [m for m in data["results"] if not _is_variant(m)]
        pictures.append(_render_one(render_comparison, out / f"render_{res}_pair{i + 1}.png", data, shown,
                                    f"{res}, pair {i + 1}"))
        if i == 0:
            variants = [m for m in data["results"] if m.startswith("sslpa-")]
            pictures.append(_render_one(render_comparison, out / f"render_{res}_formulation.png", data, variants,
                                        f"{res}, pair 1"))
    return pictures


def _render_one(render_comparison, path, data, labels, title):
    meshes = {"source": data["source"]}
    errors = {}
    for label in labels:
        key = f"{label}\nRMS {data['rms'][label]:.4f} cm"
        meshes[key] = data["results"][label]
        errors[key] = data["errors"][label]
    meshes["truth"] = data["truth"]
    vmax = float(np.percentile(np.concatenate(list(errors.values())), 99)) if errors else None
    # the title goes into the source column's label: render_comparison's suptitle would overlap two-line labels
    meshes = {f"source\n{title}" if k == "source" else k: v for k, v in meshes.items()}
    picture = render_comparison(path, meshes, data["faces"], errors, views=("front", "side"), vmax=vmax, units="cm",
                                panel_inches=1.9, dpi=100)
    return picture.path
