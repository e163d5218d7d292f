"""Driver settings chosen by the take itself: cheap leave-one-out over a sample of its frames.

Once leave-one-marker-out prediction costs one set-up (:class:`facedrive.loo.LeaveOneOut`),
a take can score a driver setting by how well each of its markers is predicted from the
others, and choose among settings without ground truth. :func:`tune_driver` does so for the
SSLPA parameters of the registry (:data:`facedrive.drivers.SSLPA_PARAMETERS`: the patch
kind, its ring radius for ``k-ring``, the LTSA dimension and beta) and for the radius of the
automatic anchors, by coordinate descent from the defaults:

* a parameter with a list of ``choices`` in the registry tries each of them; a count (k)
  one either side; a number without choices (beta) the default times 0.1, 0.3, 1, 3 and 10
  (its check refuses what it does not allow);
* the anchors' radius (``anchors="auto"`` only) tries ``radius_factor`` times 0.6, 1 and
  1.6 of :func:`facedrive.anchors.auto_anchors`'s default, and no anchors;
* each trial is one driver set-up (float64, as the cleaning's) and one leave-one-out
  prediction of the sampled frames; its score is the RMS of the leave-one-out residuals
  over them (mesh units); a setting that leaves a marker unpredictable that the defaults
  predict, or that its driver refuses, is out;
* parameters are visited in the order above, each keeping the best value found so far;
  a second pass follows when the first moved something (a setting met again is not set up
  again); a change is kept only when it lowers the score by at least 0.5 %
  (:data:`MIN_GAIN`), so that noise does not move a default.

The frames are a seeded sample of the take's solved frames (``frames``, default 200).
A learned prior is not tuned: leave-one-out is exact only without it (the prior is fitted
to the full marker set), and :class:`facedrive.prior.LearnedPrior` chooses its own lambda by
cross-validation over its training shapes; the other settings are tuned without it and the
prior is kept. Measured gains and costs: docs/benchmarks/tune.md.
"""

from __future__ import annotations

import dataclasses
import inspect
import time
from dataclasses import dataclass, field

import numpy as np

from .errors import FaceDriveError, positive_int

__all__ = ["tune_driver", "tune_prepared", "TuneResult", "DEFAULT_TUNE_FRAMES", "MIN_GAIN"]

#: Frames scored per trial (a seeded sample of the solved frames).
DEFAULT_TUNE_FRAMES = 200
#: Smallest relative lowering of the score that moves a parameter off its value.
MIN_GAIN = 0.005
_PASSES = 2  # coordinate-descent passes at most
_NUMBER_STEPS = (0.1, 0.3, 1.0, 3.0, 10.0)  # a number without choices: its default times these
_RADIUS_STEPS = (0.6, 1.0, 1.6)  # the anchors' radius factor: auto_anchors' default times these
_TUNED = ("patches", "k", "dim", "beta")  # registry parameters tuned, in this order; the anchors' radius last
ANCHORS = "anchors"  # the name of the anchors' setting in trials
_RING = "k-ring"  # the patch kind whose ring radius is k
_LTSA = "sslpa-ltsa"  # the driver whose patches have a dimension


@dataclass(frozen=True)
class TuneResult:
    """What :func:`tune_driver` chose and how much it gained.

    Attributes
    ----------
    params : dict
        The driver parameters to drive the take with: the given ones with the tuned ones
        replaced (a prior given is kept).
    changed : dict
        Parameter -> (default, chosen), for those that moved (``"anchors"``: the radius
        factor, or ``"none"``).
    anchors : (a,) int64
        The anchor vertices to drive with.
    default_loo, tuned_loo : float
        RMS leave-one-out residual over the sampled frames, defaults and chosen (mesh units).
    units : str
        The mesh's units.
    frames : (S,) int64
        The frames scored.
    trials : list of dict
        Every setting tried: ``{"name", "value", "loo", "seconds", "params", "anchors"}``
        (the setting moved, its value, the score (inf where refused), the whole setting: the
        tuned parameters and the anchors' radius factor, ``"none"``, or None when the anchors
        were given).
    setup_seconds : float
        One set-up of the default driver as ``animate`` builds it (its take defaults).
    seconds : float
        The whole tuning.
    anchor_radius : float, "none" or None
        The automatic anchors' radius factor chosen (``"none"``: no anchors; None: the
        anchors were given, not chosen).
    """

    params: dict
    changed: dict
    anchors: np.ndarray
    default_loo: float
    tuned_loo: float
    units: str
    frames: np.ndarray
    trials: list = field(default_factory=list)
    setup_seconds: float = 0.0
    seconds: float = 0.0
    anchor_radius: object = None

    @property
    def gain(self) -> float:
        """Relative lowering of the leave-one-out RMS (0.05: 5 % lower than the defaults')."""
        return 1.0 - self.tuned_loo / self.default_loo if self.default_loo > 0 else 0.0

    @property
    def cost(self) -> float:
        """The tuning's time over one default set-up."""
        return self.seconds / self.setup_seconds if self.setup_seconds > 0 else float("inf")

    def summary(self) -> str:
        """One line: the gain in the mesh's units and in percent, what changed, the cost."""
        moved = ", ".join(f"{k} {a} -> {b}" for k, (a, b) in self.changed.items()) or "the defaults kept"
        return (f"tuning: leave-one-out RMS {self.default_loo:.4g} -> {self.tuned_loo:.4g} {self.units} "
                f"({100 * self.gain:.1f} % lower) on {len(self.frames)} frames; {moved}; {len(self.trials)} trials, "
                f"{self.seconds:.1f} s = {self.cost:.1f}x the set-up")


def tune_driver(mesh, take, marker_map, *, method: str | None = None, frames: int = DEFAULT_TUNE_FRAMES,
                seed: int = 0, report=None, progress=None, **options) -> TuneResult:
    """Choose an SSLPA driver's settings for a take by leave-one-out on a sample of its frames.

    Parameters
    ----------
    mesh, take, marker_map
        As for :func:`facedrive.animate.animate_take`.
    method : str, optional
        An SSLPA driver (default :data:`facedrive.drivers.DEFAULT_DRIVER`).
    frames : int
        Frames scored per trial (a seeded sample of the take's solved frames).
    seed : int
        Seeds the sample.
    report : callable, optional
        ``report(text)``: the preparation's automatic choices, then the summary line.
    progress : callable, optional
        ``progress(done, total)`` after each trial.
    **options
        :class:`~facedrive.animate.TakePreparation`'s fields and the driver's parameters (the
        given values are the starting point, instead of the defaults).

    Returns
    -------
    TuneResult

    Examples
    --------
    >>> from facedrive.datasets import load_face_model
    >>> from facedrive.motion import load_bundled_take
    >>> synthetic = load_bundled_take()
    >>> mesh = load_face_model().mesh(synthetic.target_neutral())
    >>> tuned = tune_driver(mesh, synthetic.take.select(frames=slice(0, 60)), synthetic.marker_map,
    ...                     neutral_frames="0:30", frames=20)  # doctest: +SKIP
    >>> tuned.tuned_loo <= tuned.default_loo  # a dozen set-ups of the 11,248-vertex head: 15 s  # doctest: +SKIP
    True
    """
    from .animate import prepare_take, split_options
    from .drivers import DEFAULT_DRIVER

    preparation, config = split_options(options, method or DEFAULT_DRIVER)
    prepared = prepare_take(mesh, take, marker_map, preparation, report=report)
    result = tune_prepared(prepared, config, frames=frames, seed=seed, progress=progress)
    if report is not None:
        report(result.summary())
    return result


def tune_prepared(prepared, config, *, frames: int = DEFAULT_TUNE_FRAMES, seed: int = 0,
                  progress=None) -> TuneResult:
    """:func:`tune_driver` on a take already prepared (:func:`facedrive.animate.prepare_take`).

    Parameters
    ----------
    prepared : PreparedTake
    config : DriverConfig
        An SSLPA driver and its given parameters (the starting point).
    frames, seed, progress
        As for :func:`tune_driver`.

    Returns
    -------
    TuneResult

    Examples
    --------
    >>> import numpy as np, facedrive as fd
    >>> from facedrive.animate import DriverConfig, TakePreparation, prepare_take
    >>> from facedrive.motion import Take
    >>> u, v = (a.ravel() for a in np.meshgrid(np.linspace(0, 1, 10), np.linspace(0, 1, 10)))
    >>> vertices = np.stack([u, v, 0.3 * np.sin(np.pi * u)], axis=1)  # a curved 10 x 10 grid
    >>> index = np.arange(100).reshape(10, 10)
    >>> quads = np.stack([index[:-1, :-1], index[:-1, 1:], index[1:, 1:], index[1:, :-1]], axis=-1).reshape(-1, 4)
    >>> markers = np.arange(0, 100, 4)
    >>> motion = vertices[markers] + np.linspace(0, 0.1, 20)[:, None, None] * vertices[markers] ** 2  # (20, 25, 3)
    >>> take = Take(motion * 10, [f"m{i}" for i in range(25)], 30.0, units="mm")
    >>> prepared = prepare_take(fd.Mesh(vertices, quads), take, {f"m{i}": int(j) for i, j in enumerate(markers)},
    ...                         TakePreparation(stabilise=False, retarget=None, align=False, neutral_frames="0:2",
    ...                                         anchors="none"))
    >>> tuned = tune_prepared(prepared, DriverConfig(params={"dim": 1}), frames=10)
    >>> tuned.tuned_loo < tuned.default_loo, tuned.params["dim"]
    (True, 2)
    """
    from .anchors import ANCHORS_AUTO, auto_anchors
    from .animate import DriverConfig, build_take_driver
    from .drivers import driver_spec
    from .loo import LeaveOneOut

    frames = positive_int(frames, "frames")
    spec = driver_spec(config.method)
    if not spec.name.startswith("sslpa-"):
        raise FaceDriveError(f"method: tuning scores settings by leave-one-out, which needs an SSLPA driver "
                             f"(sslpa-ltsa or sslpa-lle), not {config.method}")
    started = time.perf_counter()
    registry = {p.name: p for p in spec.parameters}
    given = dict(config.params)
    prior = given.pop("prior", None)  # not tuned (module docstring); kept for the drive
    current = {name: given.get(name, registry[name].default) for name in _TUNED}
    solved = prepared.solved_frames
    if len(solved) == 0:
        raise FaceDriveError(f"{prepared.source}: no frame can be solved; nothing to tune on")
    rng = np.random.default_rng(seed)
    sample = np.sort(rng.choice(solved, size=min(frames, len(solved)), replace=False))
    positions = prepared.positions[sample]
    present = np.isfinite(positions).all(axis=2)

    # the set-up the drive would pay: the default driver as animate builds it (the registry's take defaults)
    t0 = time.perf_counter()
    build_take_driver(DriverConfig(spec.name, {k: v for k, v in config.params.items() if k != "prior"}), prepared)
    setup_seconds = time.perf_counter() - t0

    auto = isinstance(prepared.preparation.anchors, str) and prepared.preparation.anchors == ANCHORS_AUTO
    default_factor = inspect.signature(auto_anchors).parameters["radius_factor"].default
    anchor_sets = {default_factor: prepared.anchors}
    trials: list[dict] = []

    def anchors_of(factor):
        if factor is None:  # anchors given, not chosen: kept
            return prepared.anchors
        if factor == "none":
            return np.zeros(0, dtype=np.int64)
        if factor not in anchor_sets:
            chosen = auto_anchors(prepared.mesh, prepared.binding.vertices, radius_factor=factor).vertices
            anchor_sets[factor] = np.setdiff1d(chosen, prepared.binding.vertices)
        return anchor_sets[factor]

    scored = {}  # setting -> (loo, predictable, seconds): a setting met again is not set up again

    def score(params, factor):
        key = (tuple(sorted((k, str(v)) for k, v in params.items())), str(factor))
        if key not in scored:
            scored[key] = _score(params, factor)
        return scored[key]

    def _score(params, factor):
        t = time.perf_counter()
        try:
            trial = dataclasses.replace(prepared, anchors=anchors_of(factor))
            driver = build_take_driver(DriverConfig(spec.name, {**given, **params, "dtype": "float64"}), trial)
            predicted = LeaveOneOut(driver).predict(positions)
        except FaceDriveError:
            return np.inf, None, time.perf_counter() - t
        residual = np.linalg.norm(positions - predicted, axis=2)
        predictable = np.isfinite(residual)
        value = float(np.sqrt(np.mean(residual[predictable] ** 2))) if predictable.any() else np.inf
        return value, predictable, time.perf_counter() - t

    factor = default_factor if auto else None
    best, reference, seconds = score(current, factor)
    if not np.isfinite(best):
        raise FaceDriveError(f"{prepared.source}: the starting settings cannot predict the markers from each other "
                             f"(too few markers?); nothing to tune")
    default_loo = best
    trials.append({"name": "defaults", "value": None, "loo": best, "seconds": seconds, "params": dict(current),
                   "anchors": factor})
    for _ in range(_PASSES):  # coordinate descent: again while a pass moves something
        moved = False
        plan = _plan(registry, current, auto, default_factor, spec.name)
        total, done = sum(len(values) for _, values in plan), 0
        for name, values in plan:
            for value in values:
                done += 1
                if name == "k" and current["patches"] != _RING:
                    continue  # the ring radius only means something for k-ring patches
                if (factor if name == ANCHORS else current[name]) == value:
                    continue
                params = current if name == ANCHORS else {**current, name: value}
                trial_factor = value if name == ANCHORS else factor
                fresh = (tuple(sorted((k, str(v)) for k, v in params.items())), str(trial_factor)) not in scored
                loo, predictable, seconds = score(params, trial_factor)
                if fresh:
                    trials.append({"name": name, "value": value, "loo": loo, "seconds": seconds,
                                   "params": dict(params), "anchors": trial_factor})
                # a setting that loses markers the defaults predict is out; one that predicts more is fine
                covers = predictable is not None and (predictable | ~present | ~reference).all()
                if covers and loo < best * (1.0 - MIN_GAIN):
                    best, moved = loo, True
                    if name == ANCHORS:
                        factor = value
                    else:
                        current = params
                if progress is not None:
                    progress(done, total)
        if not moved:
            break
    start = {name: given.get(name, registry[name].default) for name in _TUNED}
    changed = {name: (start[name], current[name]) for name in _TUNED if current[name] != start[name]}
    if auto and factor != default_factor:
        changed[ANCHORS] = (f"radius factor {default_factor:g}",
                            "none" if factor == "none" else f"radius factor {factor:g}")
    params = {**given, **{name: current[name] for name in changed if name != ANCHORS}}
    if prior is not None:
        params["prior"] = prior
    anchors = anchors_of(factor)
    units = prepared.preparation.mesh_units
    return TuneResult(params, changed, anchors, default_loo, best, units, sample, trials, setup_seconds,
                      time.perf_counter() - started, factor)


def _plan(registry: dict, current: dict, auto: bool, default_factor: float, method: str) -> list[tuple[str, tuple]]:
    """(name, candidate values) per setting, in the order they are visited."""
    plan = []
    for name in _TUNED:
        parameter = registry[name]
        if name == "dim" and method != _LTSA:
            continue  # LLE patches have no dimension
        if parameter.choices:
            values = tuple(parameter.choices)
        elif parameter.type is int:  # a count: one either side
            values = tuple(v for v in (current[name] - 1, current[name], current[name] + 1) if v >= 1)
        else:
            values = tuple(float(current[name]) * step for step in _NUMBER_STEPS)
        plan.append((name, values))
    if auto:
        plan.append((ANCHORS, (*(default_factor * step for step in _RADIUS_STEPS), "none")))
    return plan
