"""The ICT-FaceKit face model: the bundled skin subset, or the full model from a folder.

A face of the model is ``neutral + sum_i a_i identities[i] + sum_j b_j expressions[j]``.
A *pair* is a neutral source face of a random person (a_i ~ N(0, 1)) and the same person
with an expression (some b_j > 0): the experiments of the paper drive the source with the
target's feature vertices and compare the result with the whole target.

The bundled subset (``facedrive/data/ict_skin.npz``, built by
``scripts/build_bundled_data.py``) holds the 11,248-vertex skin surface, all 53
expressions and the first 20 identity modes; pass ``root=`` (the ``ict-facekit`` folder
with ``ict_face_model.npz``) to use all 80 identity modes.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from importlib import resources
from pathlib import Path

import numpy as np

from ..errors import FaceDriveError, one_of
from ..limits import load_npz
from ..mesh import Mesh

__all__ = [
    "FaceModel",
    "FacePair",
    "load_face_model",
    "sample_pair",
    "sample_pairs",
    "PRESETS",
    "N_SKIN",
    "static_vertices",
]

N_SKIN = 11248
_F_SKIN = 11144

#: Named expression presets: blendshape name -> weight.
PRESETS: dict[str, dict[str, float]] = {
    "smile": {"mouthSmile_L": 1.0, "mouthSmile_R": 1.0, "cheekSquint_L": 0.4, "cheekSquint_R": 0.4},
    "jaw-open": {"jawOpen": 1.0},
    "pucker": {"mouthPucker": 1.0, "mouthFunnel": 0.3},
    "brows-up": {"browInnerUp_L": 1.0, "browInnerUp_R": 1.0, "browOuterUp_L": 0.8, "browOuterUp_R": 0.8},
    "blink": {"eyeBlink_L": 1.0, "eyeBlink_R": 1.0},
    "sneer": {"noseSneer_L": 1.0, "noseSneer_R": 1.0, "mouthUpperUp_L": 0.4, "mouthUpperUp_R": 0.4},
    "mouth-left": {"mouthLeft": 1.0},
    "mouth-right": {"mouthRight": 1.0},
}


@dataclass(frozen=True)
class FaceModel:
    """A linear face model restricted to the skin surface.

    Attributes
    ----------
    neutral : (N, 3) float64
    faces : (F, 4) int64, quads
    identities : (I, N, 3) float32, identity modes as deltas
    expressions : (E, N, 3) float32, expression blendshapes as deltas
    expression_names : tuple of str, length E
    landmarks : (68,) int64, the Multi-PIE landmark vertices
    uv, face_uv : texture coordinates and per-corner indices (may be None)
    """

    neutral: np.ndarray
    faces: np.ndarray
    identities: np.ndarray
    expressions: np.ndarray
    expression_names: tuple[str, ...]
    landmarks: np.ndarray
    uv: np.ndarray | None = None
    face_uv: np.ndarray | None = None

    @property
    def n_vertices(self) -> int:
        return int(self.neutral.shape[0])

    def face(self, identity_weights=None, expression_weights=None) -> np.ndarray:
        """Vertices (N, 3) of ``neutral + identities^T a + expressions^T b``.

        Parameters
        ----------
        identity_weights : (I',) array, I' <= I, optional
        expression_weights : (E,) array or dict name -> weight, optional
        """
        x = self.neutral.copy()
        if identity_weights is not None:
            a = np.asarray(identity_weights, dtype=np.float64)
            if a.ndim != 1 or len(a) > len(self.identities):
                raise FaceDriveError(
                    f"identity_weights: expected at most {len(self.identities)} weights, got shape {a.shape}"
                )
            x += np.tensordot(a, self.identities[: len(a)], axes=1)
        if expression_weights is not None:
            x += np.tensordot(self.expression_vector(expression_weights), self.expressions, axes=1)
        return x

    def expression_vector(self, weights) -> np.ndarray:
        """Expression weights as a dense (E,) vector; accepts a dict name -> weight."""
        if isinstance(weights, dict):
            b = np.zeros(len(self.expression_names))
            for name, w in weights.items():
                if name not in self.expression_names:
                    raise FaceDriveError(f"unknown expression blendshape '{name}'")
                b[self.expression_names.index(name)] = w
            return b
        b = np.asarray(weights, dtype=np.float64)
        if b.shape != (len(self.expression_names),):
            raise FaceDriveError(
                f"expression_weights: expected {len(self.expression_names)} weights, got shape {b.shape}"
            )
        return b

    def mesh(self, vertices=None) -> Mesh:
        """A :class:`~facedrive.Mesh` of the skin with these vertices (default: neutral)."""
        v = self.neutral if vertices is None else vertices
        return Mesh(v, self.faces, self.uv, self.face_uv, source="ICT-FaceKit skin")


@lru_cache(maxsize=4)
def load_face_model(root: str | Path | None = None) -> FaceModel:
    """Load the ICT face model's skin surface.

    Parameters
    ----------
    root : str or Path, optional
        The ``ict-facekit`` folder holding ``ict_face_model.npz`` (all 80 identity modes).
        By default the subset bundled with the package (20 identity modes).

    Returns
    -------
    FaceModel

    Examples
    --------
    >>> from facedrive.datasets import load_face_model
    >>> model = load_face_model()
    >>> model.neutral.shape, model.faces.shape
    ((11248, 3), (11144, 4))
    """
    if root is None:
        with resources.as_file(resources.files("facedrive") / "data" / "ict_skin.npz") as p:
            d = np.load(p)
            return FaceModel(
                neutral=d["neutral"].astype(np.float64),
                faces=d["faces"].astype(np.int64),
                identities=d["identities"],
                expressions=d["expressions"],
                expression_names=tuple(str(s) for s in d["expression_names"]),
                landmarks=d["landmarks_multipie68"].astype(np.int64),
                uv=d["uv"].astype(np.float64),
                face_uv=d["face_uv"].astype(np.int64),
            )
    path = Path(root) / "ict_face_model.npz"
    if not path.exists():
        raise FaceDriveError(f"{path}: no such file (root= must be the ict-facekit folder)")
    d = load_npz(path)  # a user's file: checked sizes, no pickle
    return FaceModel(
        neutral=d["neutral"][:N_SKIN].astype(np.float64),
        faces=d["faces"][:_F_SKIN].astype(np.int64),
        identities=d["identities"][:, :N_SKIN],
        expressions=d["expressions"][:, :N_SKIN],
        expression_names=tuple(str(s) for s in d["expression_names"]),
        landmarks=d["landmarks_multipie68"].astype(np.int64),
    )


@dataclass(frozen=True)
class FacePair:
    """A neutral source face and the same person with an expression.

    Attributes
    ----------
    source, target : (N, 3) float64
    identity_weights : (I,) float64
    expression_weights : (E,) float64
    seed : int or None
    """

    source: np.ndarray
    target: np.ndarray
    identity_weights: np.ndarray
    expression_weights: np.ndarray
    seed: int | None = None


def sample_pair(model: FaceModel, seed: int, *, preset: str | None = None,
                n_expressions: tuple[int, int] = (1, 4), weight_range: tuple[float, float] = (0.3, 1.0),
                n_identity_modes: int | None = None) -> FacePair:
    """Sample a seeded source/target pair.

    Source: neutral plus identity modes with N(0, 1) weights. Target: the same person with
    a mix of 1 to 4 random expression blendshapes, weights uniform in ``weight_range``, or a
    named :data:`PRESETS` expression.

    Parameters
    ----------
    model : FaceModel
    seed : int
        The same seed gives the same pair.
    preset : str, optional
        One of :data:`PRESETS`.
    n_identity_modes : int, optional
        How many identity modes to use (default: all the model has).

    Examples
    --------
    >>> from facedrive.datasets import load_face_model, sample_pair
    >>> pair = sample_pair(load_face_model(), seed=0)
    >>> pair.source.shape == pair.target.shape == (11248, 3)
    True
    """
    rng = np.random.default_rng(seed)
    n_id = len(model.identities) if n_identity_modes is None else int(n_identity_modes)
    a = rng.standard_normal(n_id)
    if preset is not None:
        one_of(preset, PRESETS, "preset")
        b = model.expression_vector(PRESETS[preset])
    else:
        lo, hi = n_expressions
        count = int(rng.integers(lo, hi + 1))
        chosen = rng.choice(len(model.expression_names), size=count, replace=False)
        b = np.zeros(len(model.expression_names))
        b[chosen] = rng.uniform(*weight_range, size=count)
    source = model.face(a)
    target = source + np.tensordot(b, model.expressions, axes=1)
    return FacePair(source, target, a, b, seed)


def sample_pairs(model: FaceModel, n: int, seed: int = 0, **kwargs) -> list[FacePair]:
    """``n`` pairs with seeds ``seed, seed+1, ...``; see :func:`sample_pair`."""
    return [sample_pair(model, seed + i, **kwargs) for i in range(n)]


def static_vertices(model: FaceModel, count: int = 48, tolerance: float = 1e-3, exclude=None) -> np.ndarray:
    """Vertices that no expression moves, spread over the head: anchors for a stabilised take.

    The back of the head and the neck carry no markers in a facial capture, and SSLPA
    extrapolates the markers' motion into such regions; holding a few of their vertices
    at the source (``FaceDriver(..., anchors=...)``) stops that.

    Parameters
    ----------
    model : FaceModel
    count : int
        How many to pick (farthest-point sampling, deterministic).
    tolerance : float
        Largest displacement, in model units (cm), that any expression blendshape may give
        a vertex for it to count as static.
    exclude : (k,) int array, optional
        Vertices not to pick (the markers).

    Returns
    -------
    (count,) int64 array

    Examples
    --------
    >>> from facedrive.datasets import load_face_model, static_vertices
    >>> model = load_face_model()
    >>> anchors = static_vertices(model)
    >>> len(anchors), bool(np.abs(model.expressions[:, anchors]).max() <= 1e-3)
    (48, True)
    """
    from .sampling import farthest_point_sample

    motion = np.linalg.norm(model.expressions, axis=2).max(axis=0)
    candidates = np.flatnonzero(motion <= tolerance)
    if exclude is not None:
        candidates = np.setdiff1d(candidates, np.asarray(exclude, dtype=np.int64))
    if len(candidates) < count:
        raise FaceDriveError(f"static_vertices: only {len(candidates)} vertices move less than {tolerance}, "
                             f"fewer than the {count} wanted")
    # start from the static vertex farthest from the face's landmarks
    centre = model.neutral[model.landmarks].mean(0)
    start = candidates[np.argmax(np.linalg.norm(model.neutral[candidates] - centre, axis=1))]
    rest = farthest_point_sample(model.neutral, candidates, np.array([start]), count - 1)
    return np.concatenate([[start], rest]).astype(np.int64)
