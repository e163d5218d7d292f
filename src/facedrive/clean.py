"""Clean a facial take with the face itself: swaps, spikes, slips, gaps and unlabelled trajectories.

Every marker is a measurement of one point of the face, and the SSLPA driver predicts each
marker from the others (:mod:`facedrive.loo`, one set-up for the whole take). Where a
sample disagrees with its prediction by much more than that marker's usual disagreement,
the sample is suspect; how the suspicion runs in time says what went wrong.

Pipeline (all in the driver's frame, as :func:`facedrive.animate.animate_take` prepares the
take; residuals are measured in mm in the actor's stabilised head frame)

1. **Suspects, leave-suspects-out.** Normalised residual ``t_fj = e_fj / (s_j c_f)``: the
   norm of the residual less the marker's median residual over the take (a constant offset,
   such as a marker glued beside its mesh point, is no corruption; the scale takes the
   smaller quartile with and without that offset, as a step over half the take puts the
   median between its levels) over the marker's scale ``s_j`` (lower quartile over the take
   of its residual norms, in median units) and the frame's scale ``c_f`` (median over the
   frame's markers of ``e/s``, at least 1: a fast expression raises every residual of its
   frame). Per frame, the marker with the largest ``t`` above the threshold becomes a
   suspect and is left out of every prediction; repeated until no marker of any frame is
   above it (a corrupted marker also pulls its neighbours' predictions: leaving it out
   removes that). The suspects are found again after each repair below (detect, repair,
   detect again).
2. **Swaps** (:func:`_swaps`): each marker with a suspect run longer than a spike, against
   its 4 nearest markers; both predicted from the rest with both left out, residuals in the
   *pair's* robust scale (two neighbours left out together are predicted less well than
   one); a swap is a run of frames where the exchanged labelling is the likelier (smaller
   sum of squared normalised residuals) holding a frame where the exchange removes both
   residuals (one past the threshold, both under it exchanged). Repair: the measured samples
   exchanged back.
3. **Slips** (:func:`_slip`, per marker, largest first): a step in the residual from some
   frame to the marker's last sample (medians over at least 0.5 s on each side), at least
   the threshold in the marker's scale, persisting (80 % of the frames after it on its side)
   and explaining them (80 % within the threshold once removed, and 80 % of those before it
   within the threshold of their own level). The step is a difference,
   so a slip before the neutral frames is found and undone the same way. Repair: the offset
   subtracted.
4. **Relabel.** Trajectories the map does not name (C3D's ``*12``, ``Unlabeled 1004``; not
   the stable head markers) are cut into runs of present frames; each run may continue a
   mapped marker that is missing over all of its frames. Cost: the median distance of the
   run from that marker's prediction (from the unsuspected markers, after the swaps and
   slips are repaired) over the scale of that prediction with the markers the run's frames
   lack; runs that overlap in time compete through a Hungarian assignment
   (:func:`scipy.optimize.linear_sum_assignment`), kept when the cost is under the
   threshold. The relabelled samples are the measured points, unchanged.
5. **Spikes**: a suspect run of at most ``max_spike_frames`` whose residual jumps off the
   chord of its residuals either side by more than the threshold (the model's own error
   grows and fades over many frames), and whose path relative to its unsuspected neighbours
   leaves its chord by more than the threshold in the robust scale of that statistic over
   windows of the same length (a fast motion of the mouth moves all its markers; a
   reflection one), unless another suspect of the same frames has about the same residual
   (one motion of several markers, such as a blink, is real). Other long runs are real
   motion the patches do not predict (an eyelid closing): left as measured, not reported.
6. **Fills** (spikes and gaps): the model's fill (the prediction plus the residual at the
   run's two ends interpolated linearly across it, so that it meets the marker's own
   samples) and a rigid-neighbour fill, combined with inverse mean-square-error weights
   measured on held-out windows of the same marker and length (seeded windows of its clean
   frames, hidden and refilled both ways); the combination's RMS there is the fill's
   ``expected_error_mm``. Untouched samples are copied bit for bit.

Threshold
    ``threshold`` (default 4) is in units of the robust scales above. For a residual that
    is Gaussian per coordinate, ``e / median(e)`` is a chi(3) variable over its median 1.54:
    4 is 6.2 standard deviations, a false alarm in about 1e-8 samples; real model error is
    heavier-tailed than that, and the temporal tests of step 3 reject most of what it lets
    through. Nothing is set from a particular take.

Too corrupt
    A marker whose median residual is beyond twice the threshold of a typical marker (its
    scale over ``2 threshold`` times the median scale; the pair bound of the swap test; on the
    real jaw take the largest is 2.9 times, an eyelid over 80 frames of the bundled take 4
    times, a marker with 15 mm of noise 35 times), or one suspect in most of its frames and not explained as a slip or a swap, or a
    frame with fewer than 4 markers left that are neither missing nor suspect, is refused
    with the markers and frames named; it is never "repaired" into garbage.
"""

from __future__ import annotations

import warnings
from dataclasses import asdict, dataclass, field

import numpy as np

from .drivers import DEFAULT_DRIVER
from .errors import FaceDriveError, positive_int, positive_number
from .motion.io import UNITS, Take

__all__ = ["clean_take", "cleaning_preparation", "CleanResult", "EVENT_KINDS", "DEFAULT_THRESHOLD"]

#: Kinds of events a cleaning reports.
EVENT_KINDS = ("swap", "spike", "slip", "gap", "relabelled")
DEFAULT_THRESHOLD = 4.0
_MAX_SUSPECT_ROUNDS = 8  # markers left out per frame at most (one per round)
_MERGE_FRAMES = 2  # suspect runs of a marker this close are one run
_MOST = 0.5  # a marker suspect in more than this fraction of its frames is too corrupt
_MIN_CLEAN = 4  # clean markers a frame needs
_HELD_OUT_TRIALS = 8  # held-out windows per fill estimate (and per weight of its two fills)
# chi(3)'s median over its lower quartile (1.538 / 1.102): a quartile of Gaussian residual norms in median units
_CHI3_MEDIAN_OVER_QUARTILE = 1.396
_PERSISTS = 0.8  # a slip's span: at least this fraction on the step's side, and explained by it
_SLIP_SECONDS = 0.5  # shortest span a slip is measured over
_SAME_DIRECTION = np.cos(np.pi / 4)  # residuals of one motion (see _moves_with_others)
# a marker's neighbourhood: a labeller exchanges markers that come close; a fast motion moves them together
_NEIGHBOURS = 4
_MIN_SCALE_SAMPLES = 20  # samples a robust scale is measured on, at least
_SCALE_FRAMES = 400  # frames a relabelling's scale is measured on, at most
_RIGID_NEIGHBOURS = 4  # markers a rigid-neighbour fill carries the gap's marker with


@dataclass
class CleanResult:
    """A cleaned take and what was done to it.

    Attributes
    ----------
    take : Take
        The repaired take: the input's markers, frames, units and axes.
    events : list of dict
        ``{"marker", "kind", "start", "end", "partner"?, "size_mm", "confidence",
        "expected_error_mm"?}`` per event, ``end`` inclusive.
    residual_mm : (F, m) float64
        Each mapped marker's final leave-one-out residual norm (mm), NaN where missing.
    names : list of str
        The mapped markers (columns of ``residual_mm``).
    changed : (F, M) bool
        Samples of the take that were changed (M: all the take's markers).
    """

    take: Take
    events: list
    residual_mm: np.ndarray
    names: list
    changed: np.ndarray
    timings: dict = field(default_factory=dict)

    def report(self) -> dict:
        """The JSON-ready report: events, counts per kind, and the settings' scale."""
        counts = {kind: sum(e["kind"] == kind for e in self.events) for kind in EVENT_KINDS}
        return {"source": self.take.source, "frames": self.take.n_frames, "markers": self.names,
                "counts": counts, "changed_samples": int(self.changed.sum()), "events": self.events}


def _runs(mask: np.ndarray, merge: int = 0) -> list[tuple[int, int]]:
    """(start, end inclusive) of the True runs of a 1-D mask; runs separated by <= merge False frames joined."""
    padded = np.concatenate([[False], mask, [False]])
    edges = np.flatnonzero(np.diff(padded.astype(np.int8)))
    runs = list(zip(edges[::2], edges[1::2] - 1, strict=True))
    if merge and runs:
        joined = [runs[0]]
        for a, b in runs[1:]:
            if a - joined[-1][1] - 1 <= merge:
                joined[-1] = (joined[-1][0], b)
            else:
                joined.append((a, b))
        runs = joined
    return [(int(a), int(b)) for a, b in runs]


class _Frames:
    """The affine map, per frame and marker, between the take's samples and the driver's positions.

    ``y = x_j + s_j Rr (R_f^T (C p - t_f) - a_j)``: units and up axis (C), stabilisation
    (R_f, t_f), retargeting (Rr, s_j, x_j, a_j), as animate_take applies them.
    """

    def __init__(self, take: Take, mesh_units: str, mesh_up_axis: str, prepared):
        eye = Take(np.eye(3)[None], ["x", "y", "z"], take.frame_rate, units=take.units, up_axis=take.up_axis)
        self.C = eye.to_units(mesh_units).to_up_axis(mesh_up_axis).positions[0].T
        self.C_inv = np.linalg.inv(self.C)
        n = take.n_frames
        st = prepared.stabilisation
        self.R = st.rotations if st is not None else np.broadcast_to(np.eye(3), (n, 3, 3))
        self.t = st.translations if st is not None else np.zeros((n, 3))
        rt = prepared.retargeter
        m = len(prepared.binding.names)
        if rt is not None:
            self.Rr, self.s, self.x, self.a = rt.rotation, rt.scales, rt.mesh_feature_positions, rt.actor_neutral
        else:
            self.Rr, self.s, self.x, self.a = np.eye(3), np.ones(m), np.zeros((m, 3)), np.zeros((m, 3))
        self.mm = UNITS[mesh_units] / UNITS["mm"]  # mm per mesh (and converted take) unit

    def to_mesh(self, p: np.ndarray, frames: np.ndarray, j: np.ndarray) -> np.ndarray:
        """Driver positions of take samples p (n, 3) of markers j (n,) in frames (n,)."""
        stab = np.einsum("nji,nj->ni", self.R[frames], p @ self.C.T - self.t[frames])
        return self.x[j] + self.s[j, None] * ((stab - self.a[j]) @ self.Rr.T)

    def to_take(self, y: np.ndarray, frames: np.ndarray, j: np.ndarray) -> np.ndarray:
        """Take samples of driver positions y (n, 3): the inverse of :meth:`to_mesh`."""
        stab = (y - self.x[j]) @ self.Rr / self.s[j, None] + self.a[j]
        return (np.einsum("nij,nj->ni", self.R[frames], stab) + self.t[frames]) @ self.C_inv.T

    def residual_mm(self, r: np.ndarray, j=None) -> np.ndarray:
        """Residual vectors (..., m, 3) in the driver's frame -> mm in the stabilised actor frame.

        With ``j``, ``r`` is (n, 3) for markers ``j`` (n,) (or one marker index).
        """
        scales = self.s[None, :, None] if j is None else np.reshape(self.s[j], (-1, 1))
        return (r @ self.Rr) / scales * self.mm


#: TakePreparation fields that concern the drive, not the cleaning (held frames, gap limits, reposing).
_DRIVE_ONLY_FIELDS = ("repose_head", "max_gap_frames", "empty_frames")


def cleaning_preparation(preparation) -> dict:
    """A :class:`~facedrive.animate.TakePreparation` as the keyword options of :func:`clean_take`.

    Examples
    --------
    >>> from facedrive.animate import TakePreparation
    >>> options = cleaning_preparation(TakePreparation(neutral_frames="0:30"))
    >>> options["neutral_frames"], "empty_frames" in options
    ('0:30', False)
    """
    return {k: v for k, v in asdict(preparation).items() if k not in _DRIVE_ONLY_FIELDS}


def clean_take(mesh, take: Take, marker_map: dict, *, threshold: float = DEFAULT_THRESHOLD,
               max_spike_frames: int = 3, fill_gaps: bool = True, blend: bool = True, seed: int = 0, report=None,
               **animate_options) -> CleanResult:
    """Find and repair swapped labels, spikes, slipped markers, unlabelled trajectories and gaps.

    Parameters
    ----------
    mesh, take, marker_map
        As for :func:`facedrive.animate.animate_take`; the driver is SSLPA.
    threshold : float
        Suspicion threshold in robust-scale units (module docstring).
    max_spike_frames : int
        Longest run of bad samples called a spike.
    fill_gaps : bool
        Fill missing samples of mapped markers from the prediction.
    blend : bool
        Join each fill to the marker's own neighbouring samples (the default); False fills
        with the bare prediction, which is what the driver's missing-marker solve gives.
    seed : int
        Seeds the held-out windows of the expected-error estimates.
    report : callable, optional
        Receives the automatic choices of the preparation.
    **animate_options
        Passed to :func:`animate_take` (stabilisation, retargeting, anchors, driver parameters).

    Returns
    -------
    CleanResult

    Raises
    ------
    FaceDriveError
        When the take is too corrupt to clean (module docstring).

    Examples
    --------
    >>> import numpy as np
    >>> from facedrive.datasets import load_face_model
    >>> from facedrive.motion import load_bundled_take, Take
    >>> synthetic = load_bundled_take()
    >>> mesh = load_face_model().mesh(synthetic.target_neutral())
    >>> take = synthetic.take.select(frames=slice(0, 150))
    >>> spiked = take.positions.copy()
    >>> spiked[60, 10] += 12.0  # a 12 mm spike on one marker in one frame
    >>> dirty = Take(spiked, take.marker_names, take.frame_rate, units=take.units, up_axis=take.up_axis)
    >>> result = clean_take(mesh, dirty, synthetic.marker_map, neutral_frames="0:30")
    >>> ("spike", "lm_jaw_10", 60) in [(e["kind"], e["marker"], e["start"]) for e in result.events]
    True
    >>> bool(abs(result.take.positions[60, 10] - take.positions[60, 10]).max() < 3.0)  # repaired, mm
    True
    """
    import time

    from .animate import DriverConfig, build_take_driver, prepare_take, split_options
    from .loo import LeaveOneOut
    from .motion import resolve_marker_map

    threshold = positive_number(threshold, "threshold")
    max_spike_frames = positive_int(max_spike_frames, "max_spike_frames")
    preparation, config = split_options({k: v for k, v in animate_options.items() if k != "method"},
                                        animate_options.get("method", DEFAULT_DRIVER))
    if not config.method.startswith("sslpa-"):
        raise FaceDriveError(f"method: cleaning needs an SSLPA driver (sslpa-ltsa or sslpa-lle), got {config.method}")
    # float64: the leave-one-out downdates divide by small differences of the label model
    config = DriverConfig(config.method, {**config.params, "dtype": "float64"})
    timings = {}
    t0 = time.perf_counter()
    mesh_units, mesh_up_axis = preparation.mesh_units, preparation.mesh_up_axis
    prepared = prepare_take(mesh, take, marker_map, preparation, report=report)
    mesh = prepared.mesh
    columns, _ = resolve_marker_map(take, marker_map, mesh)
    names = list(prepared.binding.names)
    driver = build_take_driver(config, prepared)
    loo = LeaveOneOut(driver)
    frames_map = _Frames(take, mesh_units, mesh_up_axis, prepared)
    timings["setup"] = time.perf_counter() - t0

    n, m = take.n_frames, len(names)
    Y = prepared.positions.copy()  # (F, m, 3) driver frame
    P_take = take.positions.copy()  # the repaired take, original units and axes
    changed = np.zeros((n, take.n_markers), dtype=bool)
    pose_ok = np.isfinite(frames_map.R).all(axis=(1, 2))
    events: list[dict] = []
    every_frame = np.arange(n)

    centre = np.zeros((m, 3))  # each marker's median residual (mm): a constant offset is no corruption

    def residuals(Yc):
        predicted = loo.predict(Yc)
        return predicted, frames_map.residual_mm(Yc - predicted) - centre

    # ---- scales from the take as it is
    predicted, r = residuals(Y)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        centre = np.nan_to_num(np.nanmedian(r, axis=0))
    # a marker's scale: its lower quartile residual in median units, so that corruption over up to three quarters
    # of the take (a slip early on, a long swap) does not inflate the scale it is detected against; the smaller of
    # the quartiles with and without the median offset (a step over half of the take puts the median between its
    # two levels, a constant offset is no corruption)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        scale = np.fmin(np.nanpercentile(np.linalg.norm(r, axis=2), 25, axis=0),
                        np.nanpercentile(np.linalg.norm(r - centre, axis=2), 25, axis=0)) * _CHI3_MEDIAN_OVER_QUARTILE
    r = r - centre
    e = np.linalg.norm(r, axis=2)
    # every marker is measured by the same cameras: no marker's scale is below the take's typical one
    typical = float(np.nanmedian(scale))
    wrong = np.flatnonzero(scale > 2 * threshold * typical)
    if len(wrong):  # its median residual is past twice the threshold of a typical marker: wrong in most frames
        raise FaceDriveError(
            f"{take.source}: too corrupt to clean: markers {', '.join(names[j] for j in wrong[:8])} disagree with "
            f"the rest of the face in most of their frames (median leave-one-out residual "
            f"{', '.join(f'{scale[j]:.1f}' for j in wrong[:8])} mm against {typical:.1f} mm for a typical marker); "
            f"check their labels or the marker map")
    scale = np.where(np.isfinite(scale), np.maximum(scale, typical), typical)

    # ---- 2. suspects, left out of every prediction
    def find_suspects(Y):
        present = np.isfinite(Y).all(axis=2)
        suspect = np.zeros((n, m), dtype=bool)
        for _ in range(_MAX_SUSPECT_ROUNDS):
            Yc = np.where(suspect[..., None], np.nan, Y)
            predicted, r = residuals(Yc)
            r = np.where(suspect[..., None], frames_map.residual_mm(Y - predicted) - centre, r)
            e = np.linalg.norm(r, axis=2)
            t = _normalised(e, scale, suspect)
            candidate = np.where(present & ~suspect & np.isfinite(t), t, -np.inf)
            worst = np.argmax(candidate, axis=1)
            new = candidate[every_frame, worst] > threshold
            if not new.any():
                break
            suspect[every_frame[new], worst[new]] = True
        return present, suspect, predicted, r, e, _normalised(e, scale, suspect)

    present, suspect, predicted, r, e, t = find_suspects(Y)

    # ---- 3. swaps (first: a long swap is also a step in both residuals), then detect again on the repaired take
    handled = np.zeros((n, m), dtype=bool)
    explained = np.zeros((n, m), dtype=bool)  # suspect samples a swap or a slip accounts for
    margin = max(max_spike_frames + 1, int(round(_SLIP_SECONDS * take.frame_rate)))
    neighbours = _neighbours(Y)
    swaps = _swaps(Y, P_take, suspect, present, _frame_scale(e, scale, suspect), frames_map, loo, scale, threshold,
                   max_spike_frames, columns, margin, neighbours)
    for i, j, frames, confidence in swaps:
        ci, cj = columns[i], columns[j]
        P_take[frames, ci], P_take[frames, cj] = take.positions[frames, cj], take.positions[frames, ci]
        for marker, column in ((i, ci), (j, cj)):  # each marker's own retargeting, not its partner's
            Y[frames, marker] = frames_map.to_mesh(P_take[frames, column], frames, np.full(len(frames), marker))
        changed[frames, ci] = changed[frames, cj] = True
        explained[frames, i] = explained[frames, j] = True
        size = float(np.median(np.linalg.norm(take.positions[frames, ci] - take.positions[frames, cj],
                                              axis=1))) * UNITS[take.units] / UNITS["mm"]
        events.append({"marker": names[j], "kind": "swap", "start": int(frames[0]), "end": int(frames[-1]),
                       "partner": names[i], "size_mm": size, "confidence": confidence})
    if swaps:  # a swapped pair polluted its neighbours' predictions: find the suspects again
        present, suspect, predicted, r, e, t = find_suspects(Y)

    # ---- 4. slips, 5. spikes
    suspected = suspect.copy()
    shortest_slip = max(2 * max_spike_frames + 1, int(round(_SLIP_SECONDS * take.frame_rate)))
    slipped = np.zeros(m, dtype=bool)
    for _ in range(2 * m):  # the largest slip first: it also steps its neighbours' predictions, which it then leaves
        found = [(j, _slip(j, present & ~handled, r, scale, threshold, shortest_slip, typical))
                 for j in np.flatnonzero(~slipped)]
        found = [(j, slip) for j, slip in found if slip is not None]
        if not found:
            break
        j, (span, offset_mm, confidence, units) = max(found, key=lambda item: item[1][3])
        slipped[j] = True
        if _step_from_a_neighbour(j, span, offset_mm, np.linalg.norm(offset_mm) / units * threshold, Y,
                                  suspect & ~handled, present & ~handled, neighbours[j], loo, frames_map, centre):
            continue  # a neighbour's slip pulled this marker's prediction: that neighbour is found in its turn
        # the offset back in the driver's frame: the inverse of residual_mm's linear map
        offset = (offset_mm / frames_map.mm * frames_map.s[j]) @ frames_map.Rr.T
        Y[span, j] -= offset
        P_take[span, columns[j]] = frames_map.to_take(Y[span, j], span, np.full(len(span), j))
        changed[span, columns[j]] = True
        handled[span, j] = explained[span, j] = True
        events.append({"marker": names[j], "kind": "slip", "start": int(span[0]), "end": int(span[-1]),
                       "size_mm": float(np.linalg.norm(offset_mm)), "confidence": confidence})
        predicted, r = residuals(np.where(suspect[..., None] & ~handled[..., None], np.nan, Y))
        r = np.where(suspect[..., None] & ~handled[..., None], frames_map.residual_mm(Y - predicted) - centre, r)
    if slipped.any():  # detect again on the repaired take (a slip pulled its neighbours' predictions)
        present, suspect, predicted, r, e, t = find_suspects(Y)
        handled[:] = False  # the slipped samples are repaired: a spike among them is found like any other
        suspected = suspect.copy()
    # ---- relabel unlabelled trajectories (after swaps and slips, which would pull their predictions), against
    # predictions from the unsuspected markers
    stable = set(prepared.stabilisation.stable_markers) if prepared.stabilisation is not None else set()
    mapped = set(int(c) for c in columns)
    candidates = [c for c in range(take.n_markers) if c not in mapped and take.marker_names[c] not in stable]
    segments = []  # (column, start, end)
    for c in candidates:
        seen = np.isfinite(take.positions[:, c]).all(axis=1) & pose_ok
        segments += [(c, a, b) for a, b in _runs(seen)]
    if segments:
        events += _relabel(segments, take, Y, predicted, scale, frames_map, threshold, names, P_take, changed,
                           columns, loo, suspect)
        present, suspect, predicted, r, e, t = find_suspects(Y)
        suspected = suspect.copy()

    frame_scale = _frame_scale(e, scale, suspect)
    for j in range(m):
        for a, b in _runs(suspect[:, j] & ~handled[:, j], _MERGE_FRAMES):
            if b - a + 1 > max_spike_frames:
                # neither a swap nor a slip: real motion the patches do not predict (an eyelid), left as measured
                continue
            frames = np.arange(a, b + 1)
            frames = frames[suspect[frames, j]]
            if (_moves_with_others(j, frames, suspected, r, neighbours[j], max_spike_frames)
                    or not _residual_jumps(j, a, b, r, scale, frame_scale, threshold)
                    or not _leaves_own_path(j, a, b, Y, suspected, frames_map, threshold, neighbours[j])):
                suspect[frames, j] = False  # real motion (a blink; or the marker's own path is smooth there)
                continue
            events.append({"marker": names[j], "kind": "spike", "start": a, "end": b,
                           "size_mm": float(np.median(e[frames, j])),
                           "confidence": float(np.clip(np.median(t[frames, j]) / (2 * threshold), 0, 1))})
            Y[a : b + 1, j] = np.nan  # refilled below, with the gaps
            handled[a : b + 1, j] = True

    # ---- fills: spikes and gaps, from the prediction joined to the marker's own samples
    to_fill = ~np.isfinite(Y).all(axis=2) & pose_ok[:, None]
    gap_events = []
    if fill_gaps:
        originally_missing = ~present & pose_ok[:, None]
        for j in range(m):
            for a, b in _runs(originally_missing[:, j] & ~np.isfinite(Y[:, j]).all(axis=1)):
                gap_events.append({"marker": names[j], "kind": "gap", "start": a, "end": b, "size_mm": 0.0,
                                   "confidence": 1.0})
    else:
        to_fill &= present
    filled, expected = _fill_all(Y, to_fill, loo, suspect, frames_map, _neighbours(Y, None), seed, blend)
    fill_frames, fill_markers = np.nonzero(to_fill & np.isfinite(filled).all(axis=2))
    Y[fill_frames, fill_markers] = filled[fill_frames, fill_markers]
    P_take[fill_frames, columns[fill_markers]] = frames_map.to_take(filled[fill_frames, fill_markers], fill_frames,
                                                                    fill_markers)
    changed[fill_frames, columns[fill_markers]] = True
    events += gap_events
    index = {name: j for j, name in enumerate(names)}
    for event in events:
        if event["kind"] in ("spike", "gap"):
            event["expected_error_mm"] = expected.get((index[event["marker"]], event["end"] - event["start"] + 1))
    _check_corruption(suspect & ~explained, present, names, take.source, threshold)

    final_pred, final_r = residuals(Y)
    events.sort(key=lambda ev: (ev["start"], ev["marker"], ev["kind"]))
    timings["total"] = time.perf_counter() - t0
    cleaned = Take(P_take, list(take.marker_names), take.frame_rate, units=take.units, up_axis=take.up_axis,
                   source=take.source)
    return CleanResult(cleaned, events, np.linalg.norm(final_r, axis=2), names, changed, timings)


def _frame_scale(e: np.ndarray, scale: np.ndarray, suspect: np.ndarray) -> np.ndarray:
    """``c_f`` (F,): the median over the frame's unsuspected markers of ``e / s``, at least 1."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        frame_scale = np.nanmedian(np.where(suspect, np.nan, e / scale[None, :]), axis=1)
    return np.where(np.isfinite(frame_scale), np.maximum(frame_scale, 1.0), 1.0)


def _normalised(e: np.ndarray, scale: np.ndarray, suspect: np.ndarray) -> np.ndarray:
    """``e / (s_j c_f)``: c_f the median over the frame's unsuspected markers of ``e / s``, at least 1."""
    return e / scale[None, :] / _frame_scale(e, scale, suspect)[:, None]


def _dilate(mask: np.ndarray, frames: int) -> np.ndarray:
    """A (F, ...) boolean mask grown by ``frames`` frames each way in time."""
    cum = np.concatenate([np.zeros((1, *mask.shape[1:]), dtype=np.int64), np.cumsum(mask, axis=0)])
    n = len(mask)
    hi = np.minimum(np.arange(n) + frames + 1, n)
    lo = np.maximum(np.arange(n) - frames, 0)
    return (cum[hi] - cum[lo]) > 0


def _neighbours(Y: np.ndarray, count: int | None = _NEIGHBOURS) -> list:
    """Each marker's ``count`` nearest markers (median positions over the take; None: all), nearest first."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        rest = np.nanmedian(Y, axis=0)
    distance = np.linalg.norm(rest[:, None] - rest[None], axis=2)
    distance[~np.isfinite(distance)] = np.inf
    np.fill_diagonal(distance, np.inf)
    order = np.argsort(distance, axis=1)[:, :count]
    return [[int(i) for i in row if np.isfinite(distance[j, i])] for j, row in enumerate(order)]


def _swaps(Y, P_take, suspect, present, frame_scale, frames_map, loo, scale, threshold, shortest, columns, margin,
           neighbours):
    """Pairs of neighbouring markers whose labels were exchanged over a frame range: ``[(i, j, frames, confidence)]``.

    Candidates: a marker with a suspect run longer than ``shortest`` frames and each of its
    nearest markers (:func:`_neighbours`). For a pair (i, j), over its
    suspect frames and ``margin`` frames around them, both are predicted from the rest with
    both left out (and the frame's other suspects): ``d`` is the sum of their squared
    normalised residuals as labelled, ``x`` exchanged. The normalisation is the pair's own
    robust scale, measured on the window's frames where neither is suspect (and on up to
    ``_SCALE_FRAMES`` such frames across the take when the window has fewer): two neighbours
    left out together are predicted less well than one, and a fixed allowance for that
    (twice the threshold) missed the pairs of the cheeks. A frame *shows* the exchange when it
    removes both residuals: one was past the threshold as labelled, both are under it
    exchanged, and ``x <= d / 4`` (the exchange at least halves the pair's residual); it
    *favours* the exchange when ``x < d`` (the likelihood ratio of the two labellings under
    Gaussian residuals). A swap is a run of favouring frames that holds a showing one
    (hysteresis: the exchange ends where the labelling stops being the likelier), longer than
    ``shortest`` (shorter ones are spikes of two markers). Overlapping candidates: the one
    with the larger evidence ``sum(d - x)`` wins.
    """
    n, m, _ = Y.shape
    long_run = np.array([any(b - a + 1 > shortest for a, b in _runs(suspect[:, j], _MERGE_FRAMES)) for j in range(m)])
    pairs = sorted({(min(j, int(i)), max(j, int(i))) for j in np.flatnonzero(long_run) for i in neighbours[j]})
    found = []
    for i, j in pairs:
        k = np.array([i, j])
        window = _dilate(suspect[:, i] | suspect[:, j], margin) & present[:, i] & present[:, j]
        if window.sum() <= shortest:
            continue
        # the pair's scale: on the window's clean frames, and on clean frames across the take while the window has
        # fewer than _SCALE_FRAMES (a marker suspect over a long stretch beside the swap leaves it few, at its edges)
        elsewhere = np.flatnonzero(present[:, i] & present[:, j] & ~suspect[:, i] & ~suspect[:, j] & ~window)
        extra = elsewhere[np.linspace(0, len(elsewhere) - 1, min(_SCALE_FRAMES, len(elsewhere))).astype(int)] \
            if len(elsewhere) and (window & ~suspect[:, i] & ~suspect[:, j]).sum() < _SCALE_FRAMES else elsewhere[:0]
        frames = np.union1d(np.flatnonzero(window), extra)
        inside = window[frames]
        others = np.where(suspect[frames][..., None], np.nan, Y[frames])
        others[:, k] = np.nan
        pair = loo.predict(others)[:, k]  # (f, 2, 3): both from the rest
        exchanged = np.stack([frames_map.to_mesh(P_take[frames, columns[b]], frames, np.full(len(frames), a))
                              for a, b in ((i, j), (j, i))], axis=1)
        direct_mm = _pair_mm(frames_map, Y[frames][:, k] - pair, k)
        exchanged_mm = _pair_mm(frames_map, exchanged - pair, k)
        clean = ~suspect[frames][:, k].any(axis=1) & np.isfinite(direct_mm).all(axis=(1, 2))
        offset, pair_scale = np.zeros((2, 3)), scale[k]
        # the larger of the scales near the suspect stretch and across the take: near a corrupted stretch the pair is
        # predicted less well than elsewhere, and the window alone may hold too few clean frames
        # (each about its own offset; the offset is the window's where it has enough frames)
        for part in (clean, clean & inside):
            if part.sum() >= _MIN_SCALE_SAMPLES:
                offset = np.median(direct_mm[part], axis=0)
                pair_scale = np.maximum(pair_scale, np.percentile(np.linalg.norm(direct_mm[part] - offset, axis=2),
                                                                  25, axis=0) * _CHI3_MEDIAN_OVER_QUARTILE)
        norm = pair_scale[None, :] * frame_scale[frames, None]
        direct_t = np.linalg.norm(direct_mm - offset, axis=2) / norm
        exchanged_t = np.linalg.norm(exchanged_mm - offset, axis=2) / norm
        d, x = (direct_t**2).sum(axis=1), (exchanged_t**2).sum(axis=1)
        shows = np.zeros(n, dtype=bool)
        favours = np.zeros(n, dtype=bool)
        gain = np.zeros(n)
        shows[frames] = inside & (exchanged_t.max(axis=1) < threshold) & (direct_t.max(axis=1) > threshold) & (
            x <= 0.25 * d)
        favours[frames] = inside & (x < d)
        gain[frames] = np.nan_to_num(d - x)
        for a, b in _runs(favours):
            if b - a + 1 > shortest and shows[a : b + 1].any():
                found.append((float(gain[a : b + 1].sum()), i, j, a, b, float(shows[a : b + 1].mean())))
    used = np.zeros((n, m), dtype=bool)
    swaps = []
    for _, i, j, a, b, confidence in sorted(found, reverse=True):
        if used[a : b + 1, [i, j]].any():
            continue
        used[a : b + 1, [i, j]] = True
        swaps.append((i, j, np.arange(a, b + 1), confidence))
    return swaps


def _slip(j, present, r, scale, threshold, shortest, floor=0.0):
    """A persistent step in marker j's residual, from some frame to its last sample, or None.

    The step at a candidate start is the median residual (mm) after it minus the median
    before it (each over at least ``shortest`` frames); starts are scanned on a grid of a
    quarter of ``shortest`` (means of block medians, by prefix sums) and the largest refined
    to the frame with exact medians. It is a slip when it
    is at least the threshold in the marker's scale (half of it let steps of the model's own
    error through on the real jaw take), when most frames after the start lie on the step's side
    (their residual projected on it beyond half of it: the step persists) and when removing
    it leaves most of them within the threshold.

    Returns
    -------
    (span frames, offset (3,) mm, confidence, size in the marker's scale) or None
    """
    seen = np.flatnonzero(present[:, j])
    if len(seen) < 2 * shortest:
        return None
    values = r[seen, j]
    # candidate starts on a grid of a quarter of ``shortest``, scanned over the blocks' own medians
    stride = max(1, shortest // 4)
    n_blocks = len(seen) // stride
    blocks = np.median(values[: n_blocks * stride].reshape(n_blocks, stride, 3), axis=1)  # (B, 3)
    edge = shortest // stride
    candidates = np.arange(edge, n_blocks - edge + 1)
    if not len(candidates):
        return None
    # coarse scan: the blocks' medians averaged before and after each candidate (prefix sums); the best candidate
    # is then measured exactly, with medians of the samples
    prefix = np.concatenate([np.zeros((1, 3)), np.cumsum(blocks, axis=0)])
    before = prefix[candidates] / candidates[:, None]
    after = (prefix[-1] - prefix[candidates]) / (n_blocks - candidates)[:, None]
    sizes = np.linalg.norm(after - before, axis=1)
    if sizes.max() < 0.5 * threshold * scale[j]:  # the coarse scan only nominates; the exact step decides
        return None
    centre = int(candidates[np.argmax(sizes)]) * stride

    def step_at(i):
        return np.median(values[i:], axis=0) - np.median(values[:i], axis=0)

    fine = np.arange(max(shortest, centre - stride), min(len(seen) - shortest, centre + stride) + 1)
    if not len(fine):
        return None
    start = int(fine[np.argmax([np.linalg.norm(step_at(i)) for i in fine])])
    # the frame it starts on: the split that puts each sample with the nearer of the two levels (least squares with
    # the levels fixed, each sample's cost capped at the threshold so that a spike does not move it); twice, the
    # levels measured again about the new split (the medians' step is flat near the true start)
    cap = (threshold * scale[j]) ** 2
    splits = np.arange(shortest, len(seen) - shortest + 1)
    for _ in range(2):
        low, high = np.median(values[:start], axis=0), np.median(values[start:], axis=0)
        to_low = np.minimum(np.sum((values - low) ** 2, axis=1), cap)
        to_high = np.minimum(np.sum((values - high) ** 2, axis=1), cap)
        cost = np.concatenate([[0.0], np.cumsum(to_low)])[splits] + (
            np.sum(to_high) - np.concatenate([[0.0], np.cumsum(to_high)])[splits])
        start = int(splits[np.argmin(cost)])
    step = step_at(start)
    size = float(np.linalg.norm(step))
    level = np.median(values[:start], axis=0)
    # the scale about the two levels: a slip over much of the take inflates the marker's scale about one median
    # (the smaller of the two; never under the take's typical marker scale)
    within = np.concatenate([np.linalg.norm(values[:start] - level, axis=1),
                             np.linalg.norm(values[start:] - level - step, axis=1)])
    own = min(scale[j], max(float(np.percentile(within, 25)) * _CHI3_MEDIAN_OVER_QUARTILE, floor))
    if size < threshold * own:
        return None
    along = (values[start:] - level) @ (step / size)
    persists = float(np.mean(along > 0.5 * size))
    explained = float(np.mean(np.linalg.norm(values[start:] - level - step, axis=1) / own < threshold))
    # and the samples before it hold one level too: a step out of a corrupted stretch (a swap left in place) back to
    # the marker's own level is no slip, and subtracting it would corrupt every sample after it
    steady = float(np.mean(np.linalg.norm(values[:start] - level, axis=1) / own < threshold))
    explained = min(explained, steady)
    if persists >= _PERSISTS and explained >= _PERSISTS:
        return seen[start:], step, min(persists, explained), size / own
    return None


def _step_from_a_neighbour(j, span, step_mm, bound_mm, Y, hidden, present, neighbours, loo, frames_map, centre):
    """Whether marker j's step vanishes (under ``bound_mm``) once one of its neighbours is left out too.

    A slipped marker is below suspicion, so it stays in its neighbours' predictions and
    steps their residuals as well as its own; the step that belongs to j survives leaving out
    any one neighbour, one that a neighbour causes does not.
    """
    after = np.zeros(len(Y), dtype=bool)
    after[span] = True
    before = present[:, j] & ~after
    after &= present[:, j]
    for k in neighbours:
        Yc = np.where(hidden[..., None], np.nan, Y)
        Yc[:, k] = np.nan
        residual = frames_map.residual_mm(Y[:, j] - loo.predict(Yc)[:, j], j) - centre[j]
        ok = np.isfinite(residual).all(axis=1)
        if (before & ok).sum() < _MIN_SCALE_SAMPLES or (after & ok).sum() < _MIN_SCALE_SAMPLES:
            continue
        step = np.median(residual[after & ok], axis=0) - np.median(residual[before & ok], axis=0)
        if np.linalg.norm(step) < bound_mm and np.linalg.norm(step - step_mm) > np.linalg.norm(step):
            return True
    return False


def _path_off(path, k, a, b, usable, frames_map):
    """How far samples a..b of a path (F, 3) leave the chord between its samples a-1 and b+1.

    In the robust scale of the same statistic (the largest distance from the chord over a
    window of the same length, every window of the path whose samples are ``usable`` (F,):
    lower quartile in median units; a smooth path curves away from a longer chord more); mm by
    marker k's map. NaN without both ends or enough windows for the scale.
    """
    n, length = len(path), b - a + 1
    if a == 0 or b + 1 >= n or not (np.isfinite(path[a - 1]).all() and np.isfinite(path[b + 1]).all()):
        return np.nan

    def off(first, last, inside):  # (W, 3) chord ends, (W, length, 3) samples -> (W,) largest distance, mm
        w = np.arange(1, length + 1) / (length + 1)
        chord = (1 - w)[None, :, None] * first[:, None] + w[None, :, None] * last[:, None]
        return np.linalg.norm(frames_map.residual_mm((inside - chord).reshape(-1, 3), k), axis=1).reshape(
            len(first), length).max(axis=1)

    starts = np.arange(n - length - 1)  # window frames s .. s + length + 1
    ok = np.convolve((usable & np.isfinite(path).all(axis=1)).astype(float), np.ones(length + 2), "valid") \
        == length + 2
    starts = starts[ok[: len(starts)]]
    if len(starts) < _MIN_SCALE_SAMPLES:
        return np.nan
    inside = path[starts[:, None] + 1 + np.arange(length)[None, :]]
    scale = np.percentile(off(path[starts], path[starts + length + 1], inside), 25) * _CHI3_MEDIAN_OVER_QUARTILE
    value = off(path[a - 1][None], path[b + 1][None], path[a : b + 1][None])[0]
    return float(value / max(scale, 1e-12))


def _residual_jumps(j, a, b, r, scale, frame_scale, threshold) -> bool:
    """Whether marker j's residual (F, m, 3) mm over a..b jumps off the chord of its residuals at a-1 and b+1.

    By more than the threshold in the detection's own scale ``s_j c_f``: a spike is a jump,
    while the model's own error (an expression the patches do not predict) grows and fades
    over many frames, so that the residual either side is nearly as large. With a residual on
    one side only (the take's end, a gap), against that one; True with none.
    """
    n = len(r)
    before = a > 0 and np.isfinite(r[a - 1, j]).all()
    after = b + 1 < n and np.isfinite(r[b + 1, j]).all()
    if before and after:
        w = (np.arange(a, b + 1) - (a - 1)) / (b + 2 - a)
        chord = (1 - w)[:, None] * r[a - 1, j] + w[:, None] * r[b + 1, j]
    elif before or after:  # at the take's end or beside a gap: against the one neighbouring residual
        chord = r[a - 1, j] if before else r[b + 1, j]
    else:
        return True
    off = np.linalg.norm(r[a : b + 1, j] - chord, axis=1) / (scale[j] * frame_scale[a : b + 1])
    return bool(off.max() > threshold)


def _leaves_own_path(j, a, b, Y, suspect, frames_map, threshold, neighbours=()) -> bool:
    """Whether samples a..b of marker j leave its own path, relative to its neighbourhood.

    A spike is short *and* large: besides disagreeing with the face, it jumps off the
    marker's own trajectory and back. The trajectory is taken relative to the mean of its
    nearest ``neighbours`` (those present and unsuspected there): a fast motion of the mouth takes every mouth
    marker off its line together, a reflection takes one. It leaves the path when it is off
    the line between the samples either side by more than the threshold in the robust scale
    of that statistic (:func:`_path_off`). Without a sample on each side there is nothing to
    compare with: True.
    """
    around = [k for k in neighbours if np.isfinite(Y[a - 1 : b + 2, k]).all() and not suspect[a - 1 : b + 2, k].any()
              ] if a > 0 else []  # neighbours measured and unsuspected there (one spiking would move the mean)
    path = Y[:, j] - Y[:, around].mean(axis=1) if around else Y[:, j]
    usable = ~suspect[:, j] & (~suspect[:, around].any(axis=1) if around else True)
    off = _path_off(path, j, a, b, usable, frames_map)
    return bool(not np.isfinite(off) or off > threshold)


def _moves_with_others(j, frames, suspected, r, neighbours=None, longest=None) -> bool:
    """Whether a neighbour suspect over these frames has about the same residual: one motion, not one bad marker.

    A labelling error or a reflection corrupts one marker; an eyelid closing moves several
    neighbouring markers together in a way the patches do not predict. Residual vectors (mm)
    that agree within 45 degrees and a factor of 2 in size in every shared frame are one
    motion (frame by frame: a reflection's direction changes from frame to frame, and an
    average over frames could match anything). Only the marker's ``neighbours`` (all when
    None) whose suspicion there is as short (a run of at most ``longest`` frames) count: a
    marker off over a long run, or across the face, is another matter, and agreeing with it
    in one or two frames is chance.
    """
    candidates = np.flatnonzero(suspected[frames].mean(axis=0) >= 0.5)
    if neighbours is not None:
        candidates = [i for i in candidates if i in set(neighbours)]
    for i in candidates:
        if i == j:
            continue
        if longest is not None and any(a <= frames[-1] and b >= frames[0] and b - a + 1 > longest
                                       for a, b in _runs(suspected[:, i], _MERGE_FRAMES)):
            continue
        shared = frames[suspected[frames, i]]
        other, own = r[shared, i], r[shared, j]
        a, b = np.linalg.norm(other, axis=1), np.linalg.norm(own, axis=1)
        with np.errstate(divide="ignore", invalid="ignore"):
            same = (np.sum(other * own, axis=1) / (a * b) > _SAME_DIRECTION) & (a / b > 0.5) & (a / b < 2.0)
        if len(shared) and same.all():
            return True
    return False


def _pair_mm(frames_map, r, k):
    """Residuals (F, 2, 3) of the marker pair k in mm."""
    return (r @ frames_map.Rr) / frames_map.s[k][None, :, None] * frames_map.mm


def _fill(Y, to_fill, loo, suspect, blend=True):
    """Fill the True samples of ``to_fill``: prediction plus the end residuals interpolated across each run."""
    Yc = np.where((to_fill | suspect)[..., None], np.nan, Y)
    predicted = loo.predict(Yc)
    offset = Yc - predicted  # the marker's own residual where it is measured
    out = np.full_like(Y, np.nan)
    n = len(Y)
    for j in np.flatnonzero(to_fill.any(axis=0)):
        for a, b in _runs(to_fill[:, j]):
            before = offset[a - 1, j] if a > 0 and np.isfinite(offset[a - 1, j]).all() else None
            after = offset[b + 1, j] if b + 1 < n and np.isfinite(offset[b + 1, j]).all() else None
            if not blend or (before is None and after is None):
                joined = np.zeros((b - a + 1, 3))
            elif before is None or after is None:
                joined = np.broadcast_to(before if after is None else after, (b - a + 1, 3))
            else:
                w = (np.arange(a, b + 1) - (a - 1)) / (b + 1 - (a - 1))
                joined = (1 - w)[:, None] * before + w[:, None] * after
            out[a : b + 1, j] = predicted[a : b + 1, j] + joined
    return out


def _relational(Y, j, a, b, order, usable):
    """Rigid-neighbour ("relational") fill of marker j over frames a..b: (b - a + 1, 3), or None.

    From each end frame (a - 1, b + 1) where j is measured, the rigid motion (Kabsch, batched
    over the frames) of its ``_RIGID_NEIGHBOURS`` nearest markers usable there and over the
    whole run carries j's end sample; the two ends are blended linearly across the run.
    """
    n, length = len(Y), b - a + 1
    t = (np.arange(a, b + 1) - (a - 1)) / (length + 1)
    total, weight = np.zeros((length, 3)), np.zeros(length)
    for f, w in ((a - 1, 1 - t), (b + 1, t)):
        if not (0 <= f < n and usable[f, j]):
            continue
        order = np.asarray(order, dtype=int)
        ok = order[usable[f, order] & usable[a : b + 1][:, order].all(axis=0)][:_RIGID_NEIGHBOURS]
        if len(ok) < 3:
            continue
        src, dst = Y[f, ok], Y[a : b + 1][:, ok]  # (k, 3), (L, k, 3)
        cs, cd = src.mean(axis=0), dst.mean(axis=1)
        U, _, Vt = np.linalg.svd(np.einsum("ki,lkj->lij", src - cs, dst - cd[:, None]))
        V, Ut = Vt.transpose(0, 2, 1), U.transpose(0, 2, 1)
        flip = np.ones((length, 3))
        flip[:, 2] = np.sign(np.linalg.det(V @ Ut))
        R = (V * flip[:, None, :]) @ Ut
        total += w[:, None] * (R @ (Y[f, j] - cs) + cd)
        weight += w
    if not weight.any():
        return None
    return total / weight[:, None]


def _fill_all(Y, to_fill, loo, suspect, frames_map, order, seed, blend=True):
    """Fill the True samples of ``to_fill``; returns the fills (F, m, 3) and ``{(j, length): expected error, mm}``.

    Each run: the model's fill (:func:`_fill`) and, with ``blend``, the rigid-neighbour fill
    (:func:`_relational`), combined with inverse mean-square-error weights. Both errors are
    measured on the take itself: ``_HELD_OUT_TRIALS`` seeded windows of the marker's clean
    samples of the same length, hidden and refilled both ways (their RMS against the hidden
    samples); so is the combination's, which is the run's expected error. Which fill is
    better depends on the take and the marker (the rigid neighbours win where the skin
    around a marker moves rigidly over the run, the face model where it deforms).
    """
    rng = np.random.default_rng(seed)
    n = len(Y)
    unusable = suspect | ~np.isfinite(Y).all(axis=2)
    model = _fill(Y, to_fill, loo, suspect, blend)
    usable = ~(unusable | to_fill)
    stats = {}

    def held_out(j, length):
        clean = ~unusable[:, j]
        window_ok = np.convolve(clean.astype(float), np.ones(length + 2), "valid") == length + 2
        starts = np.flatnonzero(window_ok) + 1
        errors = []  # (model, relational) mm per hidden sample
        for s in rng.choice(starts, size=min(_HELD_OUT_TRIALS, len(starts)), replace=False) if len(starts) else []:
            lo, hi = max(0, s - 1), min(n, s + length + 1)
            hide = np.zeros((hi - lo, Y.shape[1]), dtype=bool)
            hide[s - lo : s - lo + length, j] = True
            part = Y[lo:hi]
            truth = part[s - lo : s - lo + length, j]
            refilled = _fill(part, hide, loo, unusable[lo:hi] & ~hide, blend)[s - lo : s - lo + length, j]
            hidden = ~unusable
            hidden[s : s + length, j] = False
            rigid = _relational(Y, j, s, s + length - 1, order[j], hidden) if blend else None
            rigid = truth + np.nan if rigid is None else rigid
            errors.append(np.stack([frames_map.residual_mm(refilled - truth, j),
                                    frames_map.residual_mm(rigid - truth, j)], axis=1))
        if not errors:
            return 1.0, None
        errors = np.concatenate(errors)  # (samples, 2, 3)
        mse = np.mean(np.sum(errors**2, axis=2), axis=0)
        w = 1.0 if not np.isfinite(mse[1]) else float(mse[1] / max(mse[0] + mse[1], 1e-300))
        combined = w * errors[:, 0] + (1 - w) * np.nan_to_num(errors[:, 1]) if w < 1 else errors[:, 0]
        return w, float(np.sqrt(np.mean(np.sum(combined**2, axis=1))))

    out = model.copy()
    for j in np.flatnonzero(to_fill.any(axis=0)):
        for a, b in _runs(to_fill[:, j]):
            key = (j, b - a + 1)
            if key not in stats:
                stats[key] = held_out(*key)
            w = stats[key][0]
            if w < 1 and np.isfinite(model[a : b + 1, j]).all():
                rigid = _relational(Y, j, a, b, order[j], usable)
                if rigid is not None:
                    out[a : b + 1, j] = w * model[a : b + 1, j] + (1 - w) * rigid
    return out, {key: value[1] for key, value in stats.items()}


def _relabel(segments, take, Y, predicted, scale, frames_map, threshold, names, P_take, changed, columns, loo,
             suspect):
    """Give unlabelled runs back to the missing markers they continue (Hungarian within overlapping runs).

    The cost of continuing marker j is the run's median distance from j's prediction over the
    scale of that prediction *with the markers the run's frames lack*: a neighbour missing or
    suspect over the same frames (a gap beside it) predicts j less well than the take's
    leave-one-out scale says. That scale is measured like the others (lower quartile of the
    residual norms in median units, about its median offset) on up to ``_SCALE_FRAMES``
    frames where j is measured, with those markers hidden.
    """
    from scipy.optimize import linear_sum_assignment

    m = len(names)
    missing = ~np.isfinite(Y).all(axis=2)
    lacking = missing | suspect
    measured = np.flatnonzero(~missing.any(axis=1) & ~suspect.any(axis=1))
    sample = measured[np.linspace(0, len(measured) - 1, min(_SCALE_FRAMES, len(measured))).astype(int)] \
        if len(measured) else measured
    cost = np.full((len(segments), m), np.inf)
    distance = np.full((len(segments), m), np.nan)  # median distance from the prediction, mm
    for s, (c, a, b) in enumerate(segments):
        frames = np.arange(a, b + 1)
        gone = lacking[frames].mean(axis=0) > 0.5
        for j in np.flatnonzero(missing[frames].all(axis=0)):
            y = frames_map.to_mesh(take.positions[frames, c], frames, np.full(len(frames), j))
            d = frames_map.residual_mm(y - predicted[frames, j], j)
            own = scale[j]
            hidden = gone.copy()
            hidden[j] = False
            if hidden.any() and len(sample) >= _MIN_SCALE_SAMPLES:
                Yc = Y[sample].copy()
                Yc[:, hidden] = np.nan
                Yc[:, j] = np.nan  # j from the others: its imputation is its prediction
                residual = frames_map.residual_mm(Y[sample, j] - loo.predict(Yc)[:, j], j)
                residual = residual[np.isfinite(residual).all(axis=1)]
                if len(residual) >= _MIN_SCALE_SAMPLES:
                    spread = np.linalg.norm(residual - np.median(residual, axis=0), axis=1)
                    own = max(own, float(np.percentile(spread, 25)) * _CHI3_MEDIAN_OVER_QUARTILE)
            distance[s, j] = float(np.median(np.linalg.norm(d, axis=1)))
            cost[s, j] = distance[s, j] / own
    order = sorted(range(len(segments)), key=lambda s: segments[s][1])
    groups, end = [], -1
    for s in order:  # runs overlapping in time compete
        if not groups or segments[s][1] > end:
            groups.append([])
        groups[-1].append(s)
        end = max(end, segments[s][2])
    events = []
    for group in groups:
        sub = cost[group]
        feasible = np.where(np.isfinite(sub), sub, 1e12)
        rows, cols = linear_sum_assignment(feasible)
        for row, j in zip(rows, cols, strict=True):
            if not sub[row, j] <= threshold:
                continue
            c, a, b = segments[group[row]]
            frames = np.arange(a, b + 1)
            Y[frames, j] = frames_map.to_mesh(take.positions[frames, c], frames, np.full(len(frames), j))
            P_take[frames, columns[j]] = take.positions[frames, c]
            P_take[frames, c] = np.nan
            changed[frames, columns[j]] = changed[frames, c] = True
            events.append({"marker": names[j], "kind": "relabelled", "start": a, "end": b,
                           "partner": take.marker_names[c], "size_mm": float(distance[group[row], j]),
                           "confidence": float(np.clip(1 - sub[row, j] / threshold, 0, 1))})
    return events


def _check_corruption(suspect, present, names, source, threshold):
    """Refuse a take with a marker wrong in most of its frames, or frames with fewer than 4 clean markers."""
    counts = present.sum(axis=0)
    bad = np.flatnonzero(suspect.sum(axis=0) > _MOST * np.maximum(counts, 1))
    if len(bad):
        raise FaceDriveError(
            f"{source}: too corrupt to clean: markers {', '.join(names[j] for j in bad[:8])} disagree with the "
            f"rest of the face (threshold {threshold:g} robust scales) in most of their frames; check their "
            f"labels or the marker map")
    clean = (present & ~suspect).sum(axis=1)
    few = np.flatnonzero((clean < _MIN_CLEAN) & present.any(axis=1))
    if len(few):
        shown = ", ".join(str(int(f)) for f in few[:8]) + (f" and {len(few) - 8} more" if len(few) > 8 else "")
        raise FaceDriveError(f"{source}: too corrupt to clean: frames {shown} have fewer than {_MIN_CLEAN} markers "
                             f"that are present and agree with the face")
