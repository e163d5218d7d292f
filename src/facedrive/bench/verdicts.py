"""The paper's qualitative claims, decided from measured numbers.

Each function takes numbers (mean RMS values, curves) and returns a :class:`Verdict`
whose status and evidence sentence are computed from them; nothing is hand-written per
run. The tolerances are fixed here, in the open:

- ``BETA_TOLERANCE``: "stable for beta >= 1" means the mean RMS over those betas varies by
  at most 10 % of its smallest value, for every method;
- ``EQUAL_TOLERANCE``: two methods "share a similar error" when their means differ by at
  most 5 % of the smaller;
- ``LEVEL_TOLERANCE``: the error "tends to be stable" beyond the paper's count of extra
  labels when adding more takes at most another 10 % off.

Status words: ``holds`` (every case agrees), ``partly holds`` (some do), ``does not hold``
(none does), ``not tested`` (the run lacked the numbers).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = [
    "Verdict",
    "STATUSES",
    "BETA_TOLERANCE",
    "EQUAL_TOLERANCE",
    "LEVEL_TOLERANCE",
    "beta_stability",
    "manual_beats_random",
    "error_falls_with_labels",
    "error_levels_off",
    "method_ranking",
    "paired_wins",
    "best_configuration",
]

STATUSES = ("holds", "partly holds", "does not hold", "not tested")
BETA_TOLERANCE = 0.10
EQUAL_TOLERANCE = 0.05
LEVEL_TOLERANCE = 0.10


@dataclass(frozen=True)
class Verdict:
    """A claim of the paper and whether the measurements bear it out.

    Attributes
    ----------
    claim : str
        The claim, as the paper makes it.
    status : str
        One of :data:`STATUSES`.
    evidence : str
        The numbers that decided it, as a sentence.
    experiment : str
        Which experiment measured it.
    """

    claim: str
    status: str
    evidence: str
    experiment: str = ""


def _status(agree: list[bool]) -> str:
    if not agree:
        return "not tested"
    if all(agree):
        return "holds"
    return "does not hold" if not any(agree) else "partly holds"


def _cm(x: float) -> str:
    return f"{x:.4g} cm"


def _pct(x: float) -> str:
    return f"{100 * x:.1f} %"


def beta_stability(mean_rms: dict, tolerance: float = BETA_TOLERANCE, experiment: str = "beta") -> Verdict:
    """Fig. 7: "when beta >= 1, the RMS error tends to be stable".

    Parameters
    ----------
    mean_rms : dict method -> dict beta -> float
        Mean RMS over the pairs for each beta.
    tolerance : float
        Largest relative spread ``(max - min) / min`` over beta >= 1 that counts as stable.

    Returns
    -------
    Verdict

    Examples
    --------
    >>> beta_stability({"lle": {0.1: 2.0, 1: 1.0, 10: 1.02, 100: 1.01}}).status
    'holds'
    """
    claim = "beta >= 1 is stable: the RMS error changes little for beta in {1, 10, 100} (fig. 7)"
    agree, parts = [], []
    for method, by_beta in mean_rms.items():
        high = {b: v for b, v in by_beta.items() if b >= 1}
        if len(high) < 2:
            continue
        values = np.array(list(high.values()), dtype=float)
        spread = float((values.max() - values.min()) / values.min())
        agree.append(spread <= tolerance)
        text = (f"{method}: {_cm(values.min())} to {_cm(values.max())} over beta in "
                f"{{{', '.join(f'{b:g}' for b in sorted(high))}}} (spread {_pct(spread)}, "
                f"{'within' if spread <= tolerance else 'beyond'} the {_pct(tolerance)} limit)")
        low = {b: v for b, v in by_beta.items() if b < 1}
        if low:
            b0 = min(low)
            text += f"; beta = {b0:g} gives {_cm(low[b0])} ({low[b0] / values.mean():.2f}x the beta >= 1 mean)"
        parts.append(text)
    evidence = "; ".join(parts) if parts else "fewer than two values of beta >= 1 were run"
    return Verdict(claim, _status(agree), evidence + ".", experiment)


def manual_beats_random(cases: list[dict], claim: str | None = None, experiment: str = "selection") -> Verdict:
    """Fig. 11: manual feature vertices give less error than random ones.

    Parameters
    ----------
    cases : list of dict
        Each with ``resolution, method, manual_count, random_count, manual`` (mean RMS of
        the manual set), ``random_best`` (the best of the random draws, as the paper plots)
        and ``random_mean`` (the mean over the draws).
    claim : str, optional
        The claim's wording (default: at equal count).

    Returns
    -------
    Verdict
        ``holds`` when the manual set beats even the best random draw in every case,
        ``does not hold`` when it does not even beat the average draw in any case.

    Examples
    --------
    >>> manual_beats_random([{"resolution": "sparse", "method": "lle", "manual_count": 30, "random_count": 30,
    ...                       "manual": 1.0, "random_best": 1.5, "random_mean": 2.0}]).status
    'holds'
    """
    claim = claim or "manual feature vertices beat random ones at equal count (fig. 11)"
    if not cases:
        return Verdict(claim, "not tested", "no resolution had both a manual and a random set of these counts.",
                       experiment)
    beats_best = [c["manual"] < c["random_best"] for c in cases]
    beats_mean = [c["manual"] < c["random_mean"] for c in cases]
    if all(beats_best):
        status = "holds"
    elif not any(beats_mean):
        status = "does not hold"
    else:
        status = "partly holds"
    parts = []
    for c, best, mean in zip(cases, beats_best, beats_mean, strict=False):
        outcome = "below the best draw" if best else "below the mean draw only" if mean else "above the mean draw"
        parts.append(f"{c['resolution']} {c['method']}: manual {c['manual_count']} {_cm(c['manual'])} vs random "
                     f"{c['random_count']} best {_cm(c['random_best'])} / mean {_cm(c['random_mean'])} ({outcome})")
    evidence = (f"manual below the best random draw in {sum(beats_best)} of {len(cases)} cases, below the mean draw "
                f"in {sum(beats_mean)} of {len(cases)}: " + "; ".join(parts) + ".")
    return Verdict(claim, status, evidence, experiment)


def _spearman(x: np.ndarray, y: np.ndarray) -> float:
    from scipy.stats import spearmanr

    if len(x) < 3 or np.ptp(y) == 0:
        return float("nan")
    return float(spearmanr(x, y).statistic)


def error_falls_with_labels(curves: dict, experiment: str = "extra-labels", claim: str | None = None) -> Verdict:
    """Fig. 14-15: "the general trend of the RMS error decreases" with more extra labels.

    Parameters
    ----------
    curves : dict label -> (counts, mean_rms)
        One curve per resolution and method: numbers of extra labels and the mean RMS.
    claim : str, optional
        The claim's wording (default: fig. 14-15's).

    Returns
    -------
    Verdict
        A curve agrees when its error at the largest count is below that at the smallest.

    Examples
    --------
    >>> error_falls_with_labels({"dense lle": ([0, 100, 200], [2.0, 1.5, 1.4])}).status
    'holds'
    """
    claim = claim or "the RMS error falls as random extra labels are added to the manual set (fig. 14-15)"
    agree, parts = [], []
    for label, (counts, values) in curves.items():
        counts = np.asarray(counts, dtype=float)
        values = np.asarray(values, dtype=float)
        if len(counts) < 2:
            continue
        order = np.argsort(counts)
        counts, values = counts[order], values[order]
        start, end = values[0], values[-1]
        agree.append(bool(end < start))
        steps_down = int(np.sum(np.diff(values) < 0))
        rho = _spearman(counts, values)
        parts.append(f"{label}: {_cm(start)} at {counts[0]:g} -> {_cm(end)} at {counts[-1]:g} "
                     f"({_pct(abs(start - end) / start)} "
                     f"{'lower' if end < start else 'higher' if end > start else 'same'}"
                     f"; {steps_down} of {len(values) - 1} steps down"
                     + (f", Spearman rho {rho:+.2f}" if np.isfinite(rho) else "") + ")")
    evidence = "; ".join(parts) if parts else "no curve had two or more counts"
    return Verdict(claim, _status(agree), evidence + ".", experiment)


def error_levels_off(curves: dict, knees: dict, tolerance: float = LEVEL_TOLERANCE,
                     experiment: str = "extra-labels") -> Verdict:
    """Fig. 14-15: beyond 50 / 150 / 200 extras (sparse / mediate / dense) the error is stable.

    Parameters
    ----------
    curves : dict label -> (counts, mean_rms)
    knees : dict label -> int
        The paper's count for that curve's resolution.
    tolerance : float
        Largest further relative decrease, from the knee to the largest count, that counts
        as stable.

    Returns
    -------
    Verdict

    Examples
    --------
    >>> error_levels_off({"d": ([0, 200, 1000], [2.0, 1.0, 0.95])}, {"d": 200}).status
    'holds'
    """
    claim = ("the error tends to be stable beyond 50 / 150 / 200 extra labels on the sparse / mediate / dense face "
             "(fig. 14-15)")
    agree, parts = [], []
    for label, (counts, values) in curves.items():
        knee = knees.get(label)
        counts = list(np.asarray(counts, dtype=float))
        if knee is None or float(knee) not in counts or max(counts) <= knee:
            continue
        values = np.asarray(values, dtype=float)
        at_knee = values[counts.index(float(knee))]
        at_end = values[int(np.argmax(counts))]
        further = float((at_knee - at_end) / at_knee)
        agree.append(further <= tolerance)
        parts.append(f"{label}: {_cm(at_knee)} at {knee} -> {_cm(at_end)} at {max(counts):g} extras "
                     f"(a further {_pct(further)}, limit {_pct(tolerance)})")
    evidence = "; ".join(parts) if parts else "no curve went beyond the paper's count"
    return Verdict(claim, _status(agree), evidence + ".", experiment)


def paired_wins(a, b) -> tuple[int, int, float]:
    """How often ``a`` is below ``b`` pair by pair, and a two-sided Wilcoxon p-value.

    Parameters
    ----------
    a, b : (P,) arrays
        Per-pair errors of two methods on the same pairs.

    Returns
    -------
    wins : int
        Pairs where ``a < b``.
    total : int
    p_value : float
        Wilcoxon signed-rank test; NaN with fewer than 6 pairs or identical errors.

    Examples
    --------
    >>> paired_wins([1, 2, 3], [2, 3, 1])[:2]
    (2, 3)
    """
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    wins = int(np.sum(a < b))
    p = float("nan")
    if len(a) >= 6 and np.any(a != b):
        from scipy.stats import wilcoxon

        p = float(wilcoxon(a, b).pvalue)
    return wins, len(a), p


def method_ranking(means: dict, per_pair: dict | None = None, tolerance: float = EQUAL_TOLERANCE,
                   experiment: str = "compare", where: str = "") -> list[Verdict]:
    """Fig. 20: "LTS patch < LLE patch ~ Laplacian < RBF" in mean RMS.

    Parameters
    ----------
    means : dict
        Mean RMS of ``"RBF"``, ``"Laplacian"``, ``"LLE patch"`` and ``"LTS patch"``.
    per_pair : dict, optional
        The same keys -> per-pair RMS arrays, for win counts in the evidence.
    tolerance : float
        Relative difference up to which two means count as similar.
    where : str
        Appended to the claims, e.g. ``", on the full surface"``.

    Returns
    -------
    list of Verdict
        The whole ranking first, then its three parts: RBF largest, Laplacian ~ LLE
        patch, LTS patch smallest.

    Examples
    --------
    >>> v = method_ranking({"RBF": 1.66, "Laplacian": 1.157, "LLE patch": 1.154, "LTS patch": 1.078})
    >>> [x.status for x in v]
    ['holds', 'holds', 'holds', 'holds']
    """
    names = ("RBF", "Laplacian", "LLE patch", "LTS patch")
    missing = [n for n in names if n not in means]
    if missing:
        return [Verdict(f"LTS patch < LLE patch ~ Laplacian < RBF in mean RMS{where} (fig. 20)", "not tested",
                        f"missing {', '.join(missing)}.", experiment)]

    def versus(x: str, y: str) -> str:
        if per_pair is None or x not in per_pair or y not in per_pair:
            return ""
        wins, total, p = paired_wins(per_pair[x], per_pair[y])
        return f" ({x} lower on {wins}/{total} pairs" + (f", Wilcoxon p = {p:.2g})" if np.isfinite(p) else ")")

    rbf, lap, lle, lts = (means[n] for n in names)
    others = {n: means[n] for n in names if n != "RBF"}
    rbf_largest = rbf > max(others.values())
    rbf_text = (f"RBF {_cm(rbf)} against the largest of the others, {max(others, key=others.get)} "
                f"{_cm(max(others.values()))}" + versus("RBF", max(others, key=others.get)))
    gap = abs(lle - lap) / min(lle, lap)
    similar = gap <= tolerance
    sim_text = (f"LLE patch {_cm(lle)} vs Laplacian {_cm(lap)}: {_pct(gap)} apart "
                f"({'within' if similar else 'beyond'} {_pct(tolerance)})" + versus("LLE patch", "Laplacian"))
    rest = {n: means[n] for n in names if n != "LTS patch"}
    lts_smallest = lts < min(rest.values())
    best_other = min(rest, key=rest.get)
    lts_text = (f"LTS patch {_cm(lts)} against the smallest of the others, {best_other} {_cm(rest[best_other])}"
                + versus("LTS patch", best_other))
    order = sorted(names, key=lambda n: means[n])
    parts = [
        Verdict(f"RBF has the largest error of the four{where}", _status([rbf_largest]), rbf_text + ".", experiment),
        Verdict(f"Laplacian and LLE patch share a similar error{where}", _status([similar]), sim_text + ".",
                experiment),
        Verdict(f"LTS patch has the smallest error of the four{where}", _status([lts_smallest]), lts_text + ".",
                experiment),
    ]
    overall = Verdict(
        f"LTS patch < LLE patch ~ Laplacian < RBF in mean RMS{where} (fig. 20)",
        _status([rbf_largest, similar, lts_smallest]),
        "measured order, lowest first: " + " < ".join(f"{n} {_cm(means[n])}" for n in order) + ".",
        experiment,
    )
    return [overall] + parts


def best_configuration(means: dict, per_pair: dict | None = None) -> tuple[str, str]:
    """The SSLPA configuration with the lowest mean RMS, and why, in numbers.

    Parameters
    ----------
    means : dict label -> float
        Mean RMS per SSLPA configuration. A label ``"X"`` (the library default) and its
        variant ``"X (absolute)"`` or ``"X (displacement)"`` are paired up to compare the
        two formulations.
    per_pair : dict label -> (P,) array, optional

    Returns
    -------
    label : str
    text : str
        Sentences computed from the numbers.

    Examples
    --------
    >>> best_configuration({"sslpa-lle": 1.2, "sslpa-ltsa": 1.1})[0]
    'sslpa-ltsa'
    """
    if not means:
        return "", "no SSLPA configuration was measured."
    ranked = sorted(means, key=means.get)
    best = ranked[0]
    sentences = [f"{best} has the lowest mean RMS of the {len(means)} SSLPA configurations measured "
                 f"({_cm(means[best])})"]
    if len(ranked) > 1:
        second = ranked[1]
        text = f"next is {second} ({_cm(means[second])}, {_pct(means[second] / means[best] - 1)} higher"
        if per_pair and best in per_pair and second in per_pair:
            wins, total, p = paired_wins(per_pair[best], per_pair[second])
            text += f"; {best} is lower on {wins} of {total} pairs"
            if np.isfinite(p):
                text += f", Wilcoxon p = {p:.2g}"
        sentences.append(text + ")")
    worse_absolute = False
    for label in ranked:
        for other in ("absolute", "displacement"):
            variant = f"{label} ({other})"
            if variant not in means:
                continue
            ratio = means[variant] / means[label]
            sentences.append(f"for {label} the {other} formulation"
                             + (" (eq. 16 literally)" if other == "absolute" else "")
                             + f" gives {_cm(means[variant])}, {ratio:.2g}x the {_cm(means[label])} of its default")
            worse_absolute |= other == "absolute" and ratio > 1
    if worse_absolute:
        sentences.append("the reason: in absolute coordinates L X_s != 0 (LLE patches, LTSA with d < 3), so eq. 16 "
                         "also pulls the unlabelled vertices toward L's null space and away from the source's own "
                         "shape, which solving for the displacement X - X_s avoids")
    return best, "; ".join(sentences) + "."
