"""Synthetic mocap takes with ground truth, from the ICT-FaceKit face model.

An *actor* (one ICT identity, seeded identity weights) performs smooth expression curves:
speech-like jaw and lip motion (``jawOpen``, ``mouthClose``, ``mouthFunnel``,
``mouthPucker``, ... driven by band-limited noise around the syllable rate of ~4 Hz, in
utterances separated by pauses), blinks (short ``eyeBlink_L/R`` pulses every 2-6 s),
smiles and brow raises (slow bumps). The take opens with a neutral hold (all weights 0) so
that the actor's neutral can be read off it, as on a real capture day. An *expressive* take
(``performance="expressive"``) instead holds smiles, brow raises and lip purses one after
another and rests only in one hold, of any length, at its start, middle or end: the take
in which the pose closest to the median is an expression. The head moves
rigidly (smooth rotations up to about +-10 degrees about a neck pivot, translations up to
about +-2 cm), markers are sampled at named vertices of the actor's face, Gaussian noise is
added (in mm) and random occlusion runs drop samples. Units are mm like real mocap (the
model is in cm).

The ground truth is the *target* face: another identity with the same expression weights,
no head motion, in cm: what a face driver fed the retargeted take should produce on the
target's neutral mesh. Everything is recomputable from the seeds, or from the stored
weight curves (:func:`load_bundled_take`).

The default marker set (:func:`default_marker_set`) has about 100 named markers: the 68
Multi-PIE landmarks (``lm_jaw_00`` ... ``lm_mouth_19``), six cheek markers, six stable head
markers (``forehead_c/l/r``, ``nose_bridge``, ``temple_l/r``, the most expression-stable
vertices in boxes on the forehead, nose bridge and temples) and farthest-point samples of
the narrow face area, edges and under the chin included (``face_000`` ...), for the rest;
regions group them for per-region retargeting. ``_l`` is the actor's left (+x in the model).
Samples on the face's edges matter to a driver: with the same 100 markers restricted to
inside the jaw line, driving the bundled take's target with its exact feature positions
leaves an RMS error of 0.17 cm over the skin (mostly under the chin and on the neck),
against 0.065 cm with them.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from ..datasets.ict import FaceModel, load_face_model
from ..datasets.sampling import farthest_point_sample
from ..errors import FaceDriveError, one_of, positive_number
from ..limits import load_json, load_npz
from .io import Take, read_take
from .markers import read_marker_map
from .stabilise import DEFAULT_STABLE_MARKERS

__all__ = [
    "MarkerSet",
    "default_marker_set",
    "SyntheticTake",
    "synthesize_take",
    "BlendshapeTake",
    "synthesize_blendshape_take",
    "blendshape_marker_vertices",
    "NEUTRAL_PLACES",
    "load_bundled_take",
    "write_bundled_take",
    "bundled_take_paths",
    "BUNDLED_TAKE",
]

#: Base name of the bundled take files in ``facedrive/data/takes/`` (.c3d, _markers.json, _truth.npz).
BUNDLED_TAKE = "synthetic_talk_10s"

_FACE_AREA = 9409  # vertices 0..9408 are the face area of the ICT model
_NARROW_FACE = 6706  # vertices 0..6705: the narrow face area

# Multi-PIE 68 landmark groups: (name, first, last + 1, region)
_LANDMARK_GROUPS = (
    ("jaw", 0, 17, "jaw"),
    ("brow_r", 17, 22, "brows"),
    ("brow_l", 22, 27, "brows"),
    ("nose", 27, 36, "nose"),
    ("eye_r", 36, 42, "eyes"),
    ("eye_l", 42, 48, "eyes"),
    ("mouth", 48, 68, "mouth"),
)

# cheek markers: the face vertex nearest the midpoint of two landmarks (left side; mirrored)
_CHEEK_ANCHORS = ((46, 14), (35, 13), (54, 11))

# stable head markers: the vertex moved least by any expression inside a box (centre, half size), cm
_STABLE_BOXES = {
    "forehead_c": ((0.0, 8.75, None), (0.6, 0.75)),
    "forehead_l": ((3.25, 8.75, None), (0.75, 0.75)),
    "nose_bridge": ((0.0, 3.2, None), (0.5, 0.6)),
    "temple_l": ((6.85, 5.25, None), (0.65, 1.25)),
}


@dataclass(frozen=True)
class MarkerSet:
    """Named markers on vertices of the ICT skin, with regions.

    Attributes
    ----------
    names : tuple of str
    vertices : (m,) int64
        The vertex each marker sits on (the same index on every identity).
    regions : dict of str -> tuple of str
        Region name -> marker names (brows, eyes, nose, mouth, jaw, cheeks, head).
    stable : tuple of str
        The stable head markers (for :func:`facedrive.motion.stabilise`).
    """

    names: tuple[str, ...]
    vertices: np.ndarray
    regions: dict[str, tuple[str, ...]]
    stable: tuple[str, ...]

    @property
    def mapping(self) -> dict[str, int]:
        """Marker name -> vertex index (a marker map)."""
        return {n: int(v) for n, v in zip(self.names, self.vertices, strict=False)}

    def region_columns(self) -> dict[str, np.ndarray]:
        """Region name -> marker column indices, for :class:`facedrive.motion.Retargeter`."""
        lookup = {n: i for i, n in enumerate(self.names)}
        return {r: np.array([lookup[n] for n in names], dtype=np.int64) for r, names in self.regions.items()}


def _mirror_vertex(vertices: np.ndarray, index: int, candidates: np.ndarray) -> int:
    mirrored = vertices[index] * np.array([-1.0, 1.0, 1.0])
    return int(candidates[np.argmin(np.linalg.norm(vertices[candidates] - mirrored, axis=1))])


def default_marker_set(model: FaceModel | None = None, n_markers: int = 100) -> MarkerSet:
    """The default facial marker set: landmarks, cheeks, stable head markers, then samples.

    Deterministic for a model: landmarks and cheek markers from the Multi-PIE landmarks,
    stable markers as the least expression-affected vertices in fixed boxes, the rest by
    (Euclidean) farthest-point sampling of the narrow face area (vertices 0..6705) starting
    from those; each sample joins the region of its nearest named marker.

    Parameters
    ----------
    model : FaceModel, optional
        Default: the bundled ICT skin.
    n_markers : int
        Total count, at least 80 (68 landmarks + 6 cheek + 6 stable); e.g. 100 or 300.

    Returns
    -------
    MarkerSet

    Examples
    --------
    >>> from facedrive.motion import default_marker_set
    >>> markers = default_marker_set(n_markers=100)
    >>> len(markers.names), markers.names[:2], markers.stable[0]
    (100, ('lm_jaw_00', 'lm_jaw_01'), 'forehead_c')
    """
    model = load_face_model() if model is None else model
    base = 68 + 2 * len(_CHEEK_ANCHORS) + 6
    if isinstance(n_markers, bool) or int(n_markers) != n_markers or not base <= n_markers <= _NARROW_FACE:
        raise FaceDriveError(f"n_markers: expected a whole number from {base} to {_NARROW_FACE}, got {n_markers!r}")
    vertices = model.neutral
    landmarks = np.asarray(model.landmarks, dtype=np.int64)
    face = np.arange(_FACE_AREA)
    names: list[str] = []
    chosen: list[int] = []
    region_of: dict[str, str] = {}
    for group, first, stop, region in _LANDMARK_GROUPS:
        for k, lm in enumerate(range(first, stop)):
            names.append(f"lm_{group}_{k:02d}")
            chosen.append(int(landmarks[lm]))
            region_of[names[-1]] = region
    for k, (a, b) in enumerate(_CHEEK_ANCHORS):
        free = np.setdiff1d(face, chosen)
        target = 0.5 * (vertices[landmarks[a]] + vertices[landmarks[b]])
        left = int(free[np.argmin(np.linalg.norm(vertices[free] - target, axis=1))])
        right = _mirror_vertex(vertices, left, np.setdiff1d(free, [left]))
        for side, vertex in (("l", left), ("r", right)):
            names.append(f"cheek_{side}_{k}")
            chosen.append(vertex)
            region_of[names[-1]] = "cheeks"
    motion = np.linalg.norm(model.expressions[:, :_FACE_AREA], axis=2).max(axis=0)  # (face,)
    stable: dict[str, int] = {}
    for name, ((cx, cy, _), (hx, hy)) in _STABLE_BOXES.items():
        free = np.setdiff1d(face, chosen)
        inside = free[(np.abs(vertices[free, 0] - cx) <= hx) & (np.abs(vertices[free, 1] - cy) <= hy)]
        if not len(inside):
            raise FaceDriveError(f"default_marker_set: no free vertex in the box for '{name}' (not an ICT mesh?)")
        vertex = int(inside[np.argmin(motion[inside])])
        stable[name] = vertex
        chosen.append(vertex)
        if name.endswith("_l"):
            mirror = _mirror_vertex(vertices, vertex, np.setdiff1d(free, [vertex]))
            stable[name[:-2] + "_r"] = mirror
            chosen.append(mirror)
    for name in DEFAULT_STABLE_MARKERS:
        names.append(name)
        region_of[name] = "head"
    chosen = chosen[: len(names) - len(DEFAULT_STABLE_MARKERS)] + [stable[n] for n in DEFAULT_STABLE_MARKERS]
    # the whole narrow face, under the chin included: a driver needs the face's edges held too
    extra = farthest_point_sample(vertices, np.arange(_NARROW_FACE), np.array(chosen), int(n_markers) - len(chosen))
    named = np.array(chosen)
    for k, vertex in enumerate(extra):
        name = f"face_{k:03d}"
        nearest = int(np.argmin(np.linalg.norm(vertices[named] - vertices[vertex], axis=1)))
        names.append(name)
        region_of[name] = region_of[names[nearest]]
    all_vertices = np.concatenate([named, extra]).astype(np.int64)
    if len(np.unique(all_vertices)) != len(all_vertices):
        raise FaceDriveError("default_marker_set: two markers landed on one vertex (not an ICT mesh?)")
    regions: dict[str, tuple[str, ...]] = {}
    for name in names:
        regions.setdefault(region_of[name], ())
        regions[region_of[name]] += (name,)
    return MarkerSet(tuple(names), all_vertices, regions, tuple(DEFAULT_STABLE_MARKERS))


# --------------------------------------------------------------------------------------------
# motion curves


def _band_noise(rng: np.random.Generator, n_frames: int, fps: float, low_hz: float, high_hz: float,
                count: int) -> np.ndarray:
    """``count`` columns of unit-variance noise with power only in [low_hz, high_hz], shape (F, count)."""
    size = 2 * max(n_frames, 2)  # twice as long, then cropped: the FFT's wrap-around never shows
    frequencies = np.fft.rfftfreq(size, d=1.0 / fps)
    in_band = (frequencies >= low_hz) & (frequencies <= high_hz)
    spectrum = (rng.standard_normal((len(frequencies), count))
                + 1j * rng.standard_normal((len(frequencies), count))) * in_band[:, None]
    signal = np.fft.irfft(spectrum, n=size, axis=0)[:n_frames]
    std = signal.std(axis=0)
    return signal / np.where(std > 0, std, 1.0)


def _bumps(times: np.ndarray, centres: np.ndarray, widths: np.ndarray, heights: np.ndarray) -> np.ndarray:
    """Sum of Gaussian bumps over time, (F,)."""
    if not len(centres):
        return np.zeros_like(times)
    return (heights * np.exp(-0.5 * ((times[:, None] - centres) / widths) ** 2)).sum(axis=1)


def _event_times(rng: np.random.Generator, duration: float, low_s: float, high_s: float, start: float) -> np.ndarray:
    """Event times from ``start`` with gaps uniform in [low_s, high_s]."""
    gaps = rng.uniform(low_s, high_s, size=int(duration / low_s) + 2)
    times = start + np.cumsum(gaps) - gaps[0] * rng.uniform()
    return times[(times >= start) & (times < duration)]


def _expression_curves(rng: np.random.Generator, names: tuple[str, ...], n_frames: int, fps: float,
                       neutral_s: float) -> np.ndarray:
    """Expression weights (F, E) in [0, 1]: speech, blinks, smiles and brow raises after a neutral hold."""
    times = np.arange(n_frames) / fps
    duration = n_frames / fps
    weights = np.zeros((n_frames, len(names)))
    column = {n: i for i, n in enumerate(names)}

    # speech: utterances of 1.5-4 s with 0.4-1.2 s pauses, syllables from 3-5 Hz noise
    bounds, t = [], neutral_s + rng.uniform(0.1, 0.6)
    while t < duration:
        length = rng.uniform(1.5, 4.0)
        bounds.append((t, t + length))
        t += length + rng.uniform(0.4, 1.2)
    talking = np.zeros(n_frames)
    for start, stop in bounds:
        talking += 0.5 * (np.tanh((times - start) / 0.06) - np.tanh((times - stop) / 0.06))
    talking = np.clip(talking, 0.0, 1.0)
    syllables = _band_noise(rng, n_frames, fps, 3.0, 5.0, 1)[:, 0]
    shape = _band_noise(rng, n_frames, fps, 0.7, 2.5, 3)
    weights[:, column["jawOpen"]] = talking * np.clip(0.28 + 0.22 * syllables, 0.0, 0.75)
    weights[:, column["mouthClose"]] = talking * np.clip(0.35 * (-syllables - 0.8), 0.0, 0.5)
    weights[:, column["mouthFunnel"]] = talking * np.clip(0.3 * shape[:, 0] - 0.1, 0.0, 0.6)
    weights[:, column["mouthPucker"]] = talking * np.clip(0.35 * shape[:, 1] - 0.15, 0.0, 0.7)
    for side in ("L", "R"):
        weights[:, column[f"mouthLowerDown_{side}"]] = talking * np.clip(0.15 + 0.12 * syllables, 0.0, 0.4)
        weights[:, column[f"mouthStretch_{side}"]] = talking * np.clip(0.2 * shape[:, 2], 0.0, 0.4)

    # blinks: 0.08 s closing, 0.16 s opening, every 2-6 s, both eyes
    blink_times = _event_times(rng, duration, 2.0, 6.0, start=neutral_s)
    since = times[:, None] - blink_times
    closing = np.clip(since / 0.08 + 1.0, 0.0, 1.0) * (since < 0)
    opening = np.clip(1.0 - since / 0.16, 0.0, 1.0) * (since >= 0)
    blink = np.sin(0.5 * np.pi * (closing + opening)).max(axis=1) ** 2 if len(blink_times) else np.zeros(n_frames)
    weights[:, column["eyeBlink_L"]] = blink
    weights[:, column["eyeBlink_R"]] = np.clip(blink * rng.uniform(0.9, 1.0), 0.0, 1.0)

    # smiles and brow raises: slow bumps
    def slow(count_per_10s: float, width: tuple[float, float], height: tuple[float, float]) -> np.ndarray:
        count = rng.poisson(count_per_10s * duration / 10.0)
        centres = rng.uniform(neutral_s + 0.5, max(duration, neutral_s + 0.5), count)
        return _bumps(times, centres, rng.uniform(*width, count), rng.uniform(*height, count))

    smile = slow(1.2, (0.4, 1.0), (0.3, 0.8))
    asymmetry = rng.uniform(0.85, 1.0)
    weights[:, column["mouthSmile_L"]] = smile
    weights[:, column["mouthSmile_R"]] = smile * asymmetry
    weights[:, column["cheekSquint_L"]] = 0.4 * smile
    weights[:, column["cheekSquint_R"]] = 0.4 * smile * asymmetry
    brows = slow(1.5, (0.25, 0.6), (0.3, 0.8))
    for side in ("L", "R"):
        weights[:, column[f"browInnerUp_{side}"]] = brows
        weights[:, column[f"browOuterUp_{side}"]] = 0.8 * brows

    # the neutral hold: nothing moves before neutral_s, then a smooth 0.3 s onset
    onset = np.clip((times - neutral_s) / 0.3, 0.0, 1.0)
    return np.clip(weights * (onset * onset * (3.0 - 2.0 * onset))[:, None], 0.0, 1.0)


#: Held expressions of an "expressive" take (weights at full strength; each segment scales them).
_HELD_EXPRESSIONS = {
    "smile": {"mouthSmile_L": 1.0, "mouthSmile_R": 0.9, "cheekSquint_L": 0.4, "cheekSquint_R": 0.35},
    "brow raise": {"browInnerUp_L": 1.0, "browInnerUp_R": 1.0, "browOuterUp_L": 0.8, "browOuterUp_R": 0.8},
    "lip purse": {"mouthPucker": 1.0, "mouthFunnel": 0.35},
    "smile and brows": {"mouthSmile_L": 0.8, "mouthSmile_R": 0.75, "browInnerUp_L": 0.7, "browInnerUp_R": 0.7,
                        "browOuterUp_L": 0.55, "browOuterUp_R": 0.55},
}
#: Where the neutral hold of an "expressive" take sits.
NEUTRAL_PLACES = ("start", "middle", "end")


def _neutral_block(n_frames: int, fraction: float, place: str) -> slice:
    """The frames of the neutral hold: ``fraction`` of the take at its start, middle or end."""
    length = max(1, min(n_frames, int(round(fraction * n_frames))))
    start = {"start": 0, "middle": (n_frames - length) // 2, "end": n_frames - length}[place]
    return slice(start, start + length)


def _expressive_curves(rng: np.random.Generator, names: tuple[str, ...], n_frames: int, fps: float,
                       neutral: slice, held: dict | None = None,
                       blinks: tuple[str, ...] = ("eyeBlink_L", "eyeBlink_R")) -> np.ndarray:
    """Weights (F, E) in [0, 1]: held smiles, brow raises and lip purses, rest only in ``neutral``.

    Outside the neutral hold the face goes from one held expression (0.6-2 s, strength
    0.4-1, a slow 0.2-1 Hz wobble of +-0.05) to the next without resting; blinks every 2-6 s.
    The hold is exactly neutral; the expressions fade in and out over 0.3 s outside it.
    """
    held = _HELD_EXPRESSIONS if held is None else held
    times = np.arange(n_frames) / fps
    column = {n: i for i, n in enumerate(names)}
    unknown = sorted({n for shape in held.values() for n in shape} - set(column) | set(blinks) - set(column))
    if unknown:
        raise FaceDriveError(f"held_expressions: the model has no expression {unknown[0]!r}")
    kinds = list(held)
    # piecewise-constant targets, then a 0.3 s Hann smoothing for the transitions
    targets = np.zeros((n_frames, len(names)))
    t = -rng.uniform(0.0, 1.0)
    while t < times[-1] + 1.0 / fps:
        length = rng.uniform(0.6, 2.0)
        strength = rng.uniform(0.4, 1.0)
        inside = (times >= t) & (times < t + length)
        for name, value in held[kinds[rng.integers(len(kinds))]].items():
            targets[inside, column[name]] = strength * value
        t += length
    half = max(1, int(round(0.15 * fps)))
    kernel = np.hanning(2 * half + 1)
    kernel /= kernel.sum()
    padded = np.pad(targets, ((half, half), (0, 0)), mode="edge")
    weights = np.stack([np.convolve(padded[:, e], kernel, mode="valid") for e in range(len(names))], axis=1)
    active = weights > 0
    weights += 0.05 * active * _band_noise(rng, n_frames, fps, 0.2, 1.0, len(names))
    blink_times = _event_times(rng, n_frames / fps, 2.0, 6.0, start=0.0)
    since = times[:, None] - blink_times
    closing = np.clip(since / 0.08 + 1.0, 0.0, 1.0) * (since < 0)
    opening = np.clip(1.0 - since / 0.16, 0.0, 1.0) * (since >= 0)
    blink = np.sin(0.5 * np.pi * (closing + opening)).max(axis=1) ** 2 if len(blink_times) else np.zeros(n_frames)
    for name in blinks:
        weights[:, column[name]] = blink
    # the hold: zero inside, a smooth 0.3 s ramp on either side of it
    frames = np.arange(n_frames)
    gap = np.maximum(neutral.start - frames, frames - (neutral.stop - 1)) / fps  # s outside the hold, <= 0 in it
    ramp = np.clip(gap / 0.3, 0.0, 1.0)
    return np.clip(weights * (ramp * ramp * (3.0 - 2.0 * ramp))[:, None], 0.0, 1.0)


def _head_motion(rng: np.random.Generator, n_frames: int, fps: float, max_degrees: float,
                 max_translation_cm: float, pivot: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Smooth rigid head motion (R (F,3,3), t (F,3) in cm) about ``pivot``: ``p -> R p + t``."""
    def smooth(count: int, limit: float) -> np.ndarray:
        noise = _band_noise(rng, n_frames, fps, 0.0, 0.4, count)
        peak = np.abs(noise).max(axis=0)
        return noise / np.where(peak > 0, peak, 1.0) * limit * rng.uniform(0.5, 1.0, count)

    angles = smooth(3, max_degrees)
    shift = smooth(3, max_translation_cm)
    rotations = Rotation.from_euler("xyz", angles, degrees=True).as_matrix()
    translations = pivot - rotations @ pivot + shift
    return rotations, translations


def _occlusion_mask(rng: np.random.Generator, n_frames: int, n_markers: int, rate: float, fps: float) -> np.ndarray:
    """(F, m) bool, True where occluded: runs of 2 frames to 0.6 s covering about ``rate`` of the samples."""
    if rate <= 0:
        return np.zeros((n_frames, n_markers), dtype=bool)
    longest = max(3, int(round(0.6 * fps)))
    mean_length = 0.5 * (2 + longest)
    counts = rng.poisson(rate * n_frames / mean_length, size=n_markers)
    marker = np.repeat(np.arange(n_markers), counts)
    start = rng.integers(0, n_frames, size=len(marker))
    stop = np.minimum(start + rng.integers(2, longest + 1, size=len(marker)), n_frames)
    edges = np.zeros((n_frames + 1, n_markers), dtype=np.int64)
    np.add.at(edges, (start, marker), 1)
    np.add.at(edges, (stop, marker), -1)
    return np.cumsum(edges[:-1], axis=0) > 0


def _capture(face_cm: np.ndarray, fps: float, rngs, head_motion: bool, max_head_degrees: float,
             max_head_shift_mm: float, noise_mm: float, dropout_rate: float, pivot_cm: np.ndarray):
    """What a mocap system records of markers ``face_cm`` (F, m, 3): head motion, noise, dropouts, in mm.

    Returns the positions (F, m, 3) in mm (NaN where dropped), and the head motion: rotations
    (F, 3, 3) and translations (F, 3) in cm.
    """
    head_rng, noise_rng, dropout_rng = rngs
    n_frames, n_markers = face_cm.shape[:2]
    if head_motion:
        rotations, translations_cm = _head_motion(head_rng, n_frames, fps, max_head_degrees,
                                                  max_head_shift_mm / 10.0, pivot_cm)
    else:
        rotations, translations_cm = np.broadcast_to(np.eye(3), (n_frames, 3, 3)).copy(), np.zeros((n_frames, 3))
    positions = 10.0 * (np.einsum("fij,fmj->fmi", rotations, face_cm) + translations_cm[:, None, :])
    positions += noise_mm * noise_rng.standard_normal(positions.shape)
    positions[_occlusion_mask(dropout_rng, n_frames, n_markers, dropout_rate, fps)] = np.nan
    return positions, rotations, translations_cm


# --------------------------------------------------------------------------------------------
# the take


@dataclass(frozen=True)
class SyntheticTake:
    """A synthetic mocap take and everything needed to score a face driver on it.

    Attributes
    ----------
    take : Take
        Marker positions in mm (Y-up, the model's frame moved by the head motion), with noise
        and dropouts.
    marker_set : MarkerSet
        Marker names, vertices and regions.
    marker_map : dict of str -> int
        Marker name -> vertex index on the (same-topology) target mesh.
    expression_weights : (F, E) float64
        Expression blendshape weights per frame (the model's expression order).
    actor_identity_weights, target_identity_weights : (I,) float64
    actor_neutral : (m, 3) float64
        The actor's markers on its neutral face, in mm, without head motion.
    head_rotations : (F, 3, 3), head_translations : (F, 3)
        The applied head motion (translations in mm): ``marker = R actor_marker + t``.
    neutral_frames : slice
        The neutral hold (the opening one of a talk), for :func:`facedrive.motion.neutral_pose`.
    settings : dict
        The arguments of :func:`synthesize_take` (seeds included).
    """

    take: Take
    marker_set: MarkerSet
    marker_map: dict[str, int]
    expression_weights: np.ndarray
    actor_identity_weights: np.ndarray
    target_identity_weights: np.ndarray
    actor_neutral: np.ndarray
    head_rotations: np.ndarray
    head_translations: np.ndarray
    neutral_frames: slice
    settings: dict = field(default_factory=dict)

    def target_neutral(self, model: FaceModel | None = None, target_identity=None) -> np.ndarray:
        """The target's neutral face (N, 3) in cm: the mesh to drive."""
        model = load_face_model() if model is None else model
        weights = self.target_identity_weights if target_identity is None else target_identity
        return model.face(weights)

    def ground_truth(self, model: FaceModel | None = None, target_identity=None, frames=None) -> np.ndarray:
        """The target face per frame, (F, N, 3) in cm: target neutral + the take's expressions.

        Parameters
        ----------
        model : FaceModel, optional
            Default: the bundled ICT skin (the model the take was made with).
        target_identity : (I',) array, optional
            Identity weights of the target; default :attr:`target_identity_weights`.
        frames : slice or index array, optional
            Only these frames (a long take's full ground truth is F * N * 3 floats).

        Examples
        --------
        >>> from facedrive.motion import synthesize_take
        >>> synthetic = synthesize_take(seed=0, duration_s=1.0)
        >>> synthetic.ground_truth(frames=slice(0, 2)).shape
        (2, 11248, 3)
        """
        model = load_face_model() if model is None else model
        weights = self.expression_weights if frames is None else self.expression_weights[frames]
        if weights.shape[-1] != len(model.expressions):
            raise FaceDriveError(
                f"model: has {len(model.expressions)} expressions, the take's weights have {weights.shape[-1]}"
            )
        neutral = self.target_neutral(model, target_identity)
        deltas = model.expressions.reshape(len(model.expressions), -1)
        return neutral + (np.atleast_2d(weights) @ deltas).reshape(-1, *neutral.shape)


def _identity_weights(model: FaceModel, seed: int) -> np.ndarray:
    return np.random.default_rng(seed).standard_normal(len(model.identities))


def synthesize_take(seed: int = 0, duration_s: float = 10.0, fps: float = 30.0, n_markers: int = 100,
                    head_motion: bool = True, noise_mm: float = 0.3, dropout_rate: float = 0.01,
                    actor_identity_seed: int = 1, target_identity_seed: int = 2, actor_scale: float = 1.0,
                    neutral_s: float = 1.0, max_head_degrees: float = 10.0, max_head_shift_mm: float = 20.0,
                    model: FaceModel | None = None, performance: str = "talk", neutral_fraction: float = 0.2,
                    neutral_at: str = "start") -> SyntheticTake:
    """A seeded synthetic mocap take with ground truth.

    Parameters
    ----------
    seed : int
        Seeds the expression curves, head motion, noise and dropouts (each its own stream,
        so switching noise off leaves the motion unchanged).
    duration_s, fps : float
        Length and frame rate.
    n_markers : int
        Size of the :func:`default_marker_set` (about 100, or e.g. 300).
    head_motion : bool
        Move the head rigidly (up to ``max_head_degrees`` about each axis and
        ``max_head_shift_mm`` along each, about a neck pivot).
    noise_mm : float
        Standard deviation of Gaussian marker noise per coordinate, mm.
    dropout_rate : float
        Expected fraction of samples lost in occlusion runs (2 frames to 0.6 s).
    actor_identity_seed, target_identity_seed : int
        Seeds of the actor's and the target's ICT identity weights (N(0, 1)).
    actor_scale : float
        Scale of the actor's whole face (a larger or smaller person); the target is not scaled.
    neutral_s : float
        Seconds of neutral hold at the start (``performance="talk"``).
    model : FaceModel, optional
        Default: the bundled ICT skin.
    performance : {"talk", "expressive"}
        ``"talk"``: speech, blinks, occasional smiles and brow raises after a neutral hold
        of ``neutral_s``; the face rests for much of the take. ``"expressive"``: held
        smiles, brow raises and lip purses one after another, at rest only in a hold of
        ``neutral_fraction`` of the take at its ``neutral_at`` (a take in which the median
        pose is an expression).
    neutral_fraction : float
        In (0, 1]: the share of an expressive take spent at rest.
    neutral_at : {"start", "middle", "end"}
        Where an expressive take's neutral hold sits.

    Returns
    -------
    SyntheticTake

    Examples
    --------
    >>> from facedrive.motion import synthesize_take
    >>> synthetic = synthesize_take(seed=3, duration_s=2.0, fps=30.0)
    >>> synthetic.take.positions.shape, synthetic.take.units
    ((60, 100, 3), 'mm')
    """
    model = load_face_model() if model is None else model
    _check_take_options({"duration_s": duration_s, "fps": fps, "actor_scale": actor_scale},
                        {"noise_mm": noise_mm, "neutral_s": neutral_s, "max_head_degrees": max_head_degrees,
                         "max_head_shift_mm": max_head_shift_mm}, dropout_rate, neutral_at, neutral_fraction)
    one_of(performance, ("talk", "expressive"), "performance")
    n_frames = int(round(duration_s * fps))
    if n_frames < 1:
        raise FaceDriveError(f"duration_s: {duration_s} s at {fps} fps is no frame")
    markers = default_marker_set(model, n_markers)
    curve_rng, head_rng, noise_rng, dropout_rng = (
        np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(4))
    if performance == "talk":
        neutral = slice(0, max(1, int(neutral_s * fps)))
        weights = _expression_curves(curve_rng, model.expression_names, n_frames, fps, neutral_s)
    else:
        neutral = _neutral_block(n_frames, neutral_fraction, neutral_at)
        weights = _expressive_curves(curve_rng, model.expression_names, n_frames, fps, neutral)
    actor_weights = _identity_weights(model, actor_identity_seed)
    target_weights = _identity_weights(model, target_identity_seed)
    idx = markers.vertices
    actor_neutral_cm = actor_scale * (model.neutral[idx] + np.tensordot(actor_weights, model.identities[:, idx], 1))
    deltas = model.expressions[:, idx].reshape(len(model.expressions), -1).astype(np.float64)
    face_cm = actor_neutral_cm + actor_scale * (weights @ deltas).reshape(n_frames, len(idx), 3)
    pivot = np.array([0.0, -8.0, 0.0]) * actor_scale  # about the top of the neck
    positions, rotations, translations_cm = _capture(face_cm, fps, (head_rng, noise_rng, dropout_rng), head_motion,
                                                     max_head_degrees, max_head_shift_mm, noise_mm, dropout_rate, pivot)
    settings = dict(seed=seed, duration_s=duration_s, fps=fps, n_markers=n_markers, head_motion=head_motion,
                    noise_mm=noise_mm, dropout_rate=dropout_rate, actor_identity_seed=actor_identity_seed,
                    target_identity_seed=target_identity_seed, actor_scale=actor_scale, neutral_s=neutral_s,
                    max_head_degrees=max_head_degrees, max_head_shift_mm=max_head_shift_mm, performance=performance,
                    neutral_fraction=neutral_fraction, neutral_at=neutral_at)
    return SyntheticTake(
        take=Take(positions, list(markers.names), fps, "mm", "y", source=f"synthetic take (seed {seed})"),
        marker_set=markers,
        marker_map=markers.mapping,
        expression_weights=weights,
        actor_identity_weights=actor_weights,
        target_identity_weights=target_weights,
        actor_neutral=10.0 * actor_neutral_cm,
        head_rotations=rotations,
        head_translations=10.0 * translations_cm,
        neutral_frames=neutral,
        settings=settings,
    )


def blendshape_marker_vertices(neutral, deltas, count: int = 60, static_count: int = 8,
                               moving_cm: float = 0.05) -> np.ndarray:
    """Marker vertices for a blendshape head: where the expressions move the skin, plus a few that stay.

    ``count - static_count`` by farthest-point sampling of the vertices some blendshape moves
    by more than ``moving_cm``, and ``static_count`` of the least-moving tenth of the front
    of the head (the quarter of the vertices with the largest z: the head faces +Z), for
    head stabilisation.
    Deterministic.

    Parameters
    ----------
    neutral : (N, 3) array
    deltas : (E, N, 3) array
    count, static_count : int
    moving_cm : float

    Returns
    -------
    (count,) int64

    Examples
    --------
    >>> from facedrive.datasets import load_face_model
    >>> model = load_face_model()
    >>> len(blendshape_marker_vertices(model.neutral, model.expressions, count=40))
    40
    """
    from ..errors import positive_int

    neutral = np.asarray(neutral, dtype=np.float64)
    count = positive_int(count, "count", minimum=4)
    static_count = positive_int(static_count, "static_count", minimum=0)
    motion = np.linalg.norm(np.asarray(deltas), axis=2).max(axis=0)  # (N,)
    moving = np.flatnonzero(motion > moving_cm)
    front = neutral[:, 2] >= np.quantile(neutral[:, 2], 0.75)
    static = np.flatnonzero(front & (motion <= np.quantile(motion[front], 0.1)))
    if len(moving) < count - static_count or len(static) < static_count:
        raise FaceDriveError(f"blendshape_marker_vertices: {len(moving)} moving and {len(static)} static front "
                             f"vertices, too few for {count} markers")
    start = moving[np.argmax(neutral[moving, 1])]
    chosen = np.concatenate([[start], farthest_point_sample(neutral, moving, np.array([start]),
                                                            count - static_count - 1)])
    if static_count:
        chosen = np.concatenate([chosen, farthest_point_sample(neutral, static, chosen, static_count)])
    return chosen.astype(np.int64)


@dataclass(frozen=True)
class BlendshapeTake:
    """A synthetic take of any blendshape head, with its ground truth (see :func:`synthesize_blendshape_take`).

    Attributes
    ----------
    take : Take
        Marker positions in mm, with head motion, noise and dropouts.
    marker_map : dict of str -> int
        Marker name -> the mesh vertex it drives.
    expression_weights : (F, E) float64
    neutral_frames : slice
        The neutral hold.
    neutral : (N, 3) float64
        The mesh (cm).
    deltas : (E, N, 3)
        The head's expression blendshapes (cm).
    """

    take: Take
    marker_map: dict
    expression_weights: np.ndarray
    neutral_frames: slice
    neutral: np.ndarray
    deltas: np.ndarray

    def ground_truth(self, frames=None) -> np.ndarray:
        """The mesh per frame, (F, N, 3) in cm: neutral + the take's expressions (``frames``: a slice or indices).

        Examples
        --------
        >>> from facedrive.datasets import load_face_model
        >>> from facedrive.motion.synthetic import synthesize_blendshape_take
        >>> model = load_face_model()
        >>> synthetic = synthesize_blendshape_take(model.neutral, model.expressions, model.expression_names,
        ...                                        model.landmarks, {"purse": {"mouthPucker": 1.0}}, duration_s=1.0)
        >>> synthetic.ground_truth(frames=slice(0, 2)).shape
        (2, 11248, 3)
        """
        weights = self.expression_weights if frames is None else self.expression_weights[frames]
        flat = self.deltas.reshape(len(self.deltas), -1)
        return self.neutral + (np.atleast_2d(weights) @ flat).reshape(-1, *self.neutral.shape)


def synthesize_blendshape_take(neutral, deltas, expression_names, marker_vertices, held_expressions, *,
                               blinks=(), seed: int = 0, duration_s: float = 10.0, fps: float = 30.0,
                               neutral_fraction: float = 0.2, neutral_at: str = "start",
                               actor_warp_cm: float = 0.3, actor_scale: float = 1.0, head_motion: bool = True,
                               noise_mm: float = 0.1, dropout_rate: float = 0.05, max_head_degrees: float = 10.0,
                               max_head_shift_mm: float = 20.0) -> BlendshapeTake:
    """An expressive take of any blendshape head: :func:`synthesize_take`'s expressive take off ICT.

    The face holds the ``held_expressions`` one after another and rests only in one hold
    (``neutral_fraction`` of the take at its ``neutral_at``), as with
    ``synthesize_take(performance="expressive")``. The actor is not the mesh: its neutral
    markers are the mesh's, scaled by ``actor_scale`` and moved by a seeded smooth warp (three
    random plane waves over the marker layout, ``actor_warp_cm`` along each axis); its
    expressions are the mesh's blendshape deltas at the markers. The capture adds head
    motion, Gaussian noise and dropout runs, as :func:`synthesize_take` does.

    Parameters
    ----------
    neutral : (N, 3) array
        The head (cm).
    deltas : (E, N, 3) array
        Its expression blendshapes (cm).
    expression_names : sequence of str, length E
    marker_vertices : (m,) int array
        The vertices the markers sit on (named ``m000``, ``m001``, ...).
    held_expressions : dict of str -> dict of str -> float
        Expression kind -> blendshape name -> weight at full strength.
    blinks : sequence of str
        Blendshapes pulsed together as blinks every 2-6 s.
    seed : int
        Seeds the curves, the actor's warp, head motion, noise and dropouts.
    duration_s, fps, neutral_fraction, neutral_at, actor_scale, head_motion, noise_mm, dropout_rate, \
max_head_degrees, max_head_shift_mm
        As for :func:`synthesize_take`.
    actor_warp_cm : float
        Amplitude of the actor's smooth difference from the mesh, cm.

    Returns
    -------
    BlendshapeTake

    Examples
    --------
    >>> from facedrive.datasets import load_face_model
    >>> from facedrive.motion.synthetic import synthesize_blendshape_take
    >>> model = load_face_model()
    >>> held = {"smile": {"mouthSmile_L": 1.0, "mouthSmile_R": 1.0}, "purse": {"mouthPucker": 1.0}}
    >>> synthetic = synthesize_blendshape_take(model.neutral, model.expressions, model.expression_names,
    ...                                        model.landmarks, held, duration_s=2.0, neutral_at="end")
    >>> synthetic.take.positions.shape, synthetic.neutral_frames
    ((60, 68, 3), slice(48, 60, None))
    """
    neutral = np.asarray(neutral, dtype=np.float64)
    deltas = np.asarray(deltas)
    names = tuple(str(n) for n in expression_names)
    if neutral.ndim != 2 or neutral.shape[1] != 3:
        raise FaceDriveError(f"neutral: expected shape (N, 3), got {neutral.shape}")
    if deltas.shape != (len(names), *neutral.shape):
        raise FaceDriveError(f"deltas: expected shape ({len(names)}, {len(neutral)}, 3), got {deltas.shape}")
    vertices = np.asarray(marker_vertices, dtype=np.int64)
    if vertices.ndim != 1 or len(vertices) < 4 or (vertices < 0).any() or (vertices >= len(neutral)).any():
        raise FaceDriveError(f"marker_vertices: expected at least 4 vertex indices below {len(neutral)}")
    _check_take_options({"duration_s": duration_s, "fps": fps, "actor_scale": actor_scale},
                        {"noise_mm": noise_mm, "actor_warp_cm": actor_warp_cm, "max_head_degrees": max_head_degrees,
                         "max_head_shift_mm": max_head_shift_mm}, dropout_rate, neutral_at, neutral_fraction)
    n_frames = int(round(duration_s * fps))
    if n_frames < 1:
        raise FaceDriveError(f"duration_s: {duration_s} s at {fps} fps is no frame")
    curve_rng, warp_rng, head_rng, noise_rng, dropout_rng = (
        np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(5))
    hold = _neutral_block(n_frames, neutral_fraction, neutral_at)
    weights = _expressive_curves(curve_rng, names, n_frames, fps, hold, held=dict(held_expressions),
                                 blinks=tuple(blinks))
    rest = neutral[vertices]
    size = float(np.sqrt(((rest - rest.mean(axis=0)) ** 2).sum(axis=1).mean()))
    directions = warp_rng.standard_normal((3, 3))
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    phases = warp_rng.uniform(0.0, 2.0 * np.pi, 3)
    amplitudes = warp_rng.uniform(-1.0, 1.0, (3, 3)) * actor_warp_cm
    waves = np.sin((rest - rest.mean(axis=0)) @ directions.T / size * np.pi + phases)  # (m, 3), one wave a column
    actor_cm = actor_scale * (rest + waves @ amplitudes)
    marker_deltas = deltas[:, vertices].reshape(len(names), -1).astype(np.float64)
    face_cm = actor_cm + actor_scale * (weights @ marker_deltas).reshape(n_frames, len(vertices), 3)
    pivot = actor_cm.mean(axis=0) - [0.0, np.ptp(actor_cm[:, 1]), 0.0]  # below the face: about the neck
    positions, _, _ = _capture(face_cm, fps, (head_rng, noise_rng, dropout_rng), head_motion, max_head_degrees,
                               max_head_shift_mm, noise_mm, dropout_rate, pivot)
    marker_names = [f"m{k:03d}" for k in range(len(vertices))]
    return BlendshapeTake(Take(positions, marker_names, fps, "mm", "y", source=f"synthetic take (seed {seed})"),
                          dict(zip(marker_names, (int(v) for v in vertices), strict=True)), weights, hold,
                          neutral, deltas)


# --------------------------------------------------------------------------------------------
# the bundled take


def _bundled_dir():
    return resources.files("facedrive") / "data" / "takes"


def bundled_take_paths(folder=None) -> dict[str, Path]:
    """Paths of the bundled take's files: 'take' (.c3d), 'markers' (.json), 'truth' (.npz)."""
    folder = Path(str(_bundled_dir())) if folder is None else Path(folder)
    return {"take": folder / f"{BUNDLED_TAKE}.c3d", "markers": folder / f"{BUNDLED_TAKE}_markers.json",
            "truth": folder / f"{BUNDLED_TAKE}_truth.npz"}


def load_bundled_take(folder=None) -> SyntheticTake:
    """The synthetic take shipped with the package (10 s at 30 fps, 100 markers).

    Read from ``facedrive/data/takes/``: the C3D take, the JSON marker map, and an NPZ of
    the expression weight curves, identity weights, head motion and settings, from which
    :meth:`SyntheticTake.ground_truth` is recomputed. Built by
    ``scripts/build_bundled_take.py``.

    Parameters
    ----------
    folder : str or Path, optional
        Where the three files are (default: the package's own).

    Returns
    -------
    SyntheticTake

    Examples
    --------
    >>> from facedrive.motion import load_bundled_take
    >>> synthetic = load_bundled_take()
    >>> synthetic.take.n_frames, synthetic.take.n_markers, synthetic.take.frame_rate
    (300, 100, 30.0)
    """
    paths = bundled_take_paths(folder)
    for path in paths.values():
        if not path.is_file():
            raise FaceDriveError(f"{path}: no such file (run scripts/build_bundled_take.py)")
    take = read_take(paths["take"])
    mapping = read_marker_map(paths["markers"])
    truth = load_npz(paths["truth"])
    settings = load_json(paths["truth"], f"{paths['truth']}: settings", text=str(truth["settings"]))
    regions = {r: tuple(names) for r, names in
               load_json(paths["truth"], f"{paths['truth']}: regions", text=str(truth["regions"])).items()}
    if list(mapping) != take.marker_names:
        raise FaceDriveError(f"{paths['markers']}: its markers are not the take's markers, in order")
    markers = MarkerSet(tuple(take.marker_names), np.array(list(mapping.values()), dtype=np.int64), regions,
                        tuple(str(s) for s in truth["stable"]))
    neutral_stop = int(truth["neutral_frames"])
    neutral_start = int(truth["neutral_start"]) if "neutral_start" in truth else 0  # older files: the opening hold
    return SyntheticTake(
        take=take,
        marker_set=markers,
        marker_map=mapping,
        expression_weights=truth["expression_weights"].astype(np.float64),
        actor_identity_weights=truth["actor_identity_weights"].astype(np.float64),
        target_identity_weights=truth["target_identity_weights"].astype(np.float64),
        actor_neutral=truth["actor_neutral"].astype(np.float64),
        head_rotations=truth["head_rotations"].astype(np.float64),
        head_translations=truth["head_translations"].astype(np.float64),
        neutral_frames=slice(neutral_start, neutral_stop),
        settings=settings,
    )


def write_bundled_take(synthetic: SyntheticTake, folder) -> dict[str, Path]:
    """Write a synthetic take as the bundled-take files (C3D, marker-map JSON, truth NPZ) into ``folder``."""
    from ..files import atomic_write
    from .io import write_c3d
    from .markers import write_marker_map

    paths = bundled_take_paths(folder)
    write_c3d(paths["take"], synthetic.take)
    write_marker_map(paths["markers"], synthetic.marker_map)

    def write_truth(tmp: Path) -> None:
        with open(tmp, "wb") as handle:
            np.savez_compressed(
                handle,
                expression_weights=synthetic.expression_weights,
                expression_names=np.array(load_face_model().expression_names),
                actor_identity_weights=synthetic.actor_identity_weights,
                target_identity_weights=synthetic.target_identity_weights,
                actor_neutral=synthetic.actor_neutral,
                head_rotations=synthetic.head_rotations,
                head_translations=synthetic.head_translations,
                neutral_frames=np.int64(synthetic.neutral_frames.stop),
                neutral_start=np.int64(synthetic.neutral_frames.start),
                stable=np.array(synthetic.marker_set.stable),
                regions=np.array(json.dumps(synthetic.marker_set.regions)),
                settings=np.array(json.dumps(synthetic.settings)),
            )

    atomic_write(paths["truth"], write_truth)
    return paths


def _check_take_options(positive: dict, non_negative: dict, dropout_rate, neutral_at, neutral_fraction) -> None:
    """The options every synthetic take generator shares, each refused by name."""
    for name, value in positive.items():
        positive_number(value, name)
    for name, value in non_negative.items():
        if not np.isfinite(value) or value < 0:
            raise FaceDriveError(f"{name}: must be >= 0, got {value!r}")
    if not 0 <= dropout_rate < 1:
        raise FaceDriveError(f"dropout_rate: must be in [0, 1), got {dropout_rate!r}")
    one_of(neutral_at, NEUTRAL_PLACES, "neutral_at")
    if not 0 < neutral_fraction <= 1:
        raise FaceDriveError(f"neutral_fraction: must be in (0, 1], got {neutral_fraction!r}")
