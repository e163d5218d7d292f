"""Leave-one-marker-out accuracy: how well a driver predicts a marker it was not given.

A real take has no ground truth for the mesh, but every marker is a measurement of one
point of it. Drive the mesh with all markers but one, and compare the left-out marker's
point on the driven mesh with the position the take (stabilised and retargeted, exactly as
:func:`facedrive.animate.animate_take` prepares it) gives that marker. Repeated for every
marker, the RMS of those errors compares layouts, registrations and methods on the take
itself; it is what ``facedrive evaluate`` prints.

SSLPA drivers are set up once: leaving a marker out is an exact rank-one downdate of the
factored system, and :class:`facedrive.loo.LeaveOneOut` predicts every marker of every
sampled frame from that one set-up, with the operator in float64 (the numbers equal m
separate set-ups to rounding). With a learned prior, lambda is chosen as ``animate`` chooses
it (by this leave-one-out, over the prior's grid) and the prior is refitted without each
marker exactly (:func:`facedrive.loo.prior_left_out`). Other drivers are set up once per
left-out marker (m set-ups), and ``note`` says so. The neutral and the other
automatic choices are made on the whole take; frames where a marker is missing do not count.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .animate import TakePreparation, prepare_take, split_options
from .drivers import DEFAULT_DRIVER, make_driver
from .errors import FaceDriveError, positive_int
from .loo import LeaveOneOut, prior_left_out

__all__ = ["CrossValidation", "leave_one_out"]


@dataclass(frozen=True)
class CrossValidation:
    """Leave-one-marker-out errors of one method on one take.

    Attributes
    ----------
    method : str
    names : list of str
    errors : (m,) float64
        RMS over the sampled frames of each left-out marker's error, mesh units.
    frames : (k,) int64
        The frames used.
    fast : bool
        Whether one set-up served every marker (:class:`facedrive.loo.LeaveOneOut`).
    """

    method: str
    names: list
    errors: np.ndarray
    frames: np.ndarray
    fast: bool = False

    @property
    def rms(self) -> float:
        """RMS over markers and frames."""
        return float(np.sqrt(np.mean(self.errors**2)))

    def __str__(self) -> str:
        worst = int(np.argmax(self.errors))
        return (f"{self.method}: leave-one-marker-out RMS {self.rms:.4f} over {len(self.names)} markers and "
                f"{len(self.frames)} frames (worst {self.names[worst]} {self.errors[worst]:.4f})")


def leave_one_out(mesh, take, marker_map, *, method: str = DEFAULT_DRIVER, frame_step: int = 10, report=None,
                  preparation: TakePreparation | None = None, progress=None, note=None, downdate: bool = True,
                  **options) -> CrossValidation:
    """Leave-one-marker-out accuracy of a driver on a take.

    Parameters
    ----------
    mesh, take, marker_map
        As for :func:`facedrive.animate.animate_take`.
    method : str
        Any :func:`facedrive.make_driver` name.
    frame_step : int
        Use every ``frame_step``-th frame of the take.
    report : callable, optional
        Receives the automatic choices, as in ``animate_take``.
    preparation : TakePreparation, optional
        How the take is prepared: pass the one it was animated with, so the positions and
        anchors are exactly the animation's.
    progress : callable, optional
        ``progress(done, total)`` after each left-out marker (the slow path).
    note : callable, optional
        Receives one line when the driver has no fast leave-one-out and is set up once per
        marker (the slow path).
    downdate : bool
        Use the one-set-up downdate where the driver allows; False sets the driver up once
        per left-out marker (the reference the downdate is tested against).
    **options
        :class:`~facedrive.animate.TakePreparation` fields (when ``preparation`` is not
        given) and the driver's own parameters, as for :func:`~facedrive.animate.animate_take`.

    Returns
    -------
    CrossValidation

    Examples
    --------
    >>> from facedrive.datasets import load_face_model
    >>> from facedrive.motion import load_bundled_take
    >>> synthetic = load_bundled_take()
    >>> mesh = load_face_model().mesh(synthetic.target_neutral())
    >>> cv = leave_one_out(mesh, synthetic.take.select(frames=slice(0, 40)), synthetic.marker_map,
    ...                    method="rbf", frame_step=10, neutral_frames="0:30", anchors="none")
    >>> cv.errors.shape == (len(synthetic.marker_map),) and cv.rms > 0
    True
    """
    frame_step = positive_int(frame_step, "frame_step")
    frames = np.arange(0, take.n_frames, frame_step)
    given, config = split_options(options, method)
    preparation = given if preparation is None else preparation
    method = config.method
    # the pipeline of animate up to the driver: positions, binding and anchors as animating
    prepared = prepare_take(mesh, take, marker_map, preparation, report=report)
    binding, positions, mesh = prepared.binding, prepared.positions[frames], prepared.mesh
    if binding.n_markers < 4:
        raise FaceDriveError(f"marker map: leave-one-out needs at least 4 markers, got {binding.n_markers}")
    errors = np.full(binding.n_markers, np.nan)
    driver_params = config.driver_params()
    why_slow = ("downdate=False" if not downdate else "it has no exact downdate" if not method.startswith("sslpa-")
                else "")
    if not why_slow:
        # float64: the downdate then equals separate set-ups to rounding
        training = driver_params.pop("prior", None)
        driver = make_driver(method, mesh, binding.markers, anchors=prepared.anchors,
                             **{**driver_params, "dtype": "float64"})
        complete = np.isfinite(positions).all(axis=(1, 2))
        if complete.any() and training is not None:
            # the prior as animate fits it: lambda by the take's leave-one-out, refitted without each marker
            from .prior import check_prior_inputs

            training = check_prior_inputs(training, mesh.n_vertices, None)
            options = prior_left_out(driver, training, positions[complete])
            squared = {lam: np.sum((p - positions[complete]) ** 2, axis=2) for lam, p in options.items()}
            lam = min(squared, key=lambda k: float(np.mean(squared[k])))
            if report is not None:
                report(f"prior: lambda {lam:g} by the take's leave-one-marker-out")
            errors = np.sqrt(np.mean(squared[lam], axis=0))
        elif complete.any():
            predicted = LeaveOneOut(driver).predict(positions[complete])
            squared = np.sum((predicted - positions[complete]) ** 2, axis=2)
            errors = np.sqrt(np.mean(squared, axis=0))  # NaN for a marker the others cannot predict
        return CrossValidation(method, list(binding.names), errors, frames, fast=True)
    if note is not None:
        note(f"{method}: {why_slow}, so leave-one-out sets the driver up once per marker ({binding.n_markers} "
             f"set-ups)")
    for j in range(binding.n_markers):  # one set-up per left-out marker
        others = np.arange(binding.n_markers) != j
        seen = np.isfinite(positions[:, j]).all(axis=1) & np.isfinite(positions[:, others]).all(axis=(1, 2))
        if seen.any():
            reduced = binding.subset(others)
            anchors = np.setdiff1d(prepared.anchors, reduced.vertices)
            driver = make_driver(method, mesh, reduced.markers, anchors=anchors, **driver_params)
            driven = driver.drive(positions[seen][:, others])
            predicted = binding.points(driven)[:, j]  # the left-out marker's point: its vertex or surface point
            errors[j] = float(np.sqrt(np.mean(np.sum((predicted - positions[seen, j]) ** 2, axis=1))))
        if progress is not None:
            progress(j + 1, binding.n_markers)
    return CrossValidation(method, list(binding.names), errors, frames)


