"""Stage 5: the semi-supervised solve (method.md, eq. 16-20), factored once, driven many times.

    min_X  trace(X L X^T) + beta ||S X - Y||_F^2                              (eq. 16)
    (L + beta S^T S) X = beta S^T Y                                           (eq. 19-20)

``S`` is the (m, N) constraint matrix: a selection of vertices for vertex markers, or
rows of corner weights for markers bound to points on the surface
(:class:`facedrive.surface_points.SurfacePoints`). The matrix ``L + beta S^T S`` depends
on the mesh, the markers and beta only, never on the motion data, so :class:`FaceDriver`
builds and factors it once (like libigl's ``arap_precomputation``) and every frame is then
cheap: triangular solves, or, when it fits a memory budget, one product with the
precomputed N x m operator ``K``. A whole batch of frames is one matrix product.

Constraint modes, one small object each, chosen once
    soft (finite beta)
        ``K = beta (L + beta S^T S)^-1 S^T`` (eq. 19-20).
    hard, vertex markers (``beta=inf``)
        the feature vertices' rows are eliminated, as gpytoolbox's
        ``min_quad_with_fixed_precompute`` does: ``L_uu X_u = -L_ul Y``.
    hard, surface points (``beta=inf``)
        ``S X = Y`` exactly, through the KKT saddle system. Adding ``rho S^T S`` to L
        changes nothing on the constraint set but makes the block ``M = L + rho S^T S``
        positive definite, so the multipliers follow from the m x m Schur complement
        ``G = S M^-1 S^T`` and ``K = M^-1 S^T G^-1``.
Formulations
    ``"absolute"`` solves eq. 19-20 as written. ``"displacement"`` solves the same system
    for ``D = X - X_s`` with labels ``Y - S X_s``: where ``L X_s != 0`` (LLE, LTSA with
    d < 3) the absolute form pulls unlabelled regions toward L's null space and loses the
    source's own shape; the displacement form keeps it.
Scale
    The solve runs on the source normalised by its centroid and bounding-box extent and
    maps the result back, so a face in kilometres or in nanometres gives the same relative
    result; extents float64 cannot hold are refused, and a non-finite result is an error.
Missing markers
    A frame whose markers are partly missing (NaN) is the solve of the same system with
    those labels removed. Instead of refactoring, the missing labels are replaced by the
    values for which the full system gives the same answer (a Woodbury / Schur-complement
    identity on m x m blocks computed once), then the frame goes through the ordinary
    path. The small systems of all frames missing the same number of markers are solved
    in one batch.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, fields

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp

from .alignment import METHODS, alignment_matrix
from .errors import (FaceDriveError, check_fields, choice, constrained, one_of, positive_int, positive_number,
                     real_array, vertex_indices)
from .factor import SOLVERS, Factor, backend_note
from .mesh import Mesh, as_mesh
from .patches import PATCH_KINDS, Patches, as_patches, make_patches
from .surface_points import constraint_matrix

__all__ = [
    "FaceDriver", "PatchModel", "Formulation", "SolveOptions", "rms", "validate_markers",
    "METHODS", "FORMULATIONS", "PATCH_KINDS", "UNLABELLED", "SOLVERS", "DTYPES", "MISSING", "DIMS",
    "DEFAULT_METHOD", "DEFAULT_DIM", "DEFAULT_BETA", "DEFAULT_PATCHES", "DEFAULT_K", "DEFAULT_REG",
    "DEFAULT_FORMULATION", "DEFAULT_UNLABELLED", "DEFAULT_MEMORY_BUDGET",
]

#: Unknowns of the solve: X itself (eq. 16 as written) or X - X_s.
FORMULATIONS = ("absolute", "displacement")
#: What to do with a connected component holding no marker: refuse, or leave it unchanged.
UNLABELLED = ("error", "keep")
#: Precision of the N x m operator.
DTYPES = ("float64", "float32")
#: What a NaN marker position means in :meth:`FaceDriver.drive`.
MISSING = ("error", "solve")
#: LTSA intrinsic dimensions.
DIMS = (1, 2, 3)

# Defaults chosen from benchmarks/bench_core.py across the ICT pairs (docs/method-choices.md).
DEFAULT_METHOD = "ltsa"
DEFAULT_DIM = 2
DEFAULT_BETA = 10.0  # the paper's value
DEFAULT_PATCHES = "face-ring"
DEFAULT_K = 2
DEFAULT_REG = 1e-3
DEFAULT_FORMULATION = "displacement"
DEFAULT_UNLABELLED = "error"
# Bytes the operator may take, its build's temporaries counted. With vertex markers the float32 operator is
# built from float64 rows of A^-1 (Factor.inverse_rows): 268 markers need 0.7 GB at 179k vertices and 2.85 GB at
# 714k, where a frame by triangular solves costs several times the 0.06 s of a frame through the operator
# (benchmarks/bench_scale.py); 3 GiB admits float32 up to about 800k vertices at 268 markers.
DEFAULT_MEMORY_BUDGET = 3 * 2**30

_IMPUTATION_CHUNK = 2_000_000  # entries of the exact (pattern, k, m) gain matrices held at once
_GAIN_LIMIT = 1e8  # an imputation gain this large means the reduced system is singular
_OPERATOR_BLOCK_COLUMNS = 256  # operator columns solved at once: bounds temporary memory
_OPERATOR_BLOCK_BYTES = 256 * 2**20  # ... and at most this many bytes of float64 columns (44 columns at 714k)
# float64 (N, block) arrays alive at once while a block is solved: the right-hand side S^T z, the factor's
# solution, the system's (N, block) result and the transposed copy into the operator
_OPERATOR_BLOCK_COPIES = 4
# A pure translation of every label must come back to 1e-10 per 100 vertices (at least 1e-8): round-off grows
# with the mesh (1e-11 measured at 11k vertices), while a rank-deficient system is off by O(1).
_TRANSLATION_TOLERANCE_PER_VERTEX = 1e-10
# A product bounded by this fraction of its dtype's largest value cannot overflow, its summation's round-off
# (a relative n * eps) included
_FINITE_MARGIN = 0.5
_COLUMN_SUM_BLOCK = 2**24  # operator entries whose absolute values are summed at once
_SADDLE_RHO = 1.0  # augmentation of the hard surface-point system (normalised coordinates)
_FLOAT32_RANGE = (1e-30, 1e30)  # extents a float32 result holds with its full 24-bit precision
_SMALLEST_EXTENT = 1e-290  # below this, normalising would leave subnormal coordinates
_SINGULAR = (
    "the driving system L + beta S is not positive definite: the feature vertices do not pin every motion the "
    "patches leave free (for example LTSA with dim=3 on patches of 4 or 5 vertices, such as one-ring patches "
    "of a quad mesh); use larger patches, a smaller dim, or more feature vertices"
)


def rms(X, truth) -> float:
    """The paper's error measure ``sqrt(||X - truth||_F^2 / N)``.

    Parameters
    ----------
    X, truth : (N, 3) arrays, or (F, N, 3) for the RMS over all frames

    Returns
    -------
    float

    Examples
    --------
    >>> import numpy as np, facedrive as fd
    >>> fd.rms(np.zeros((4, 3)), np.ones((4, 3)))
    1.7320508075688772
    """
    a = real_array(X, "rms: X")
    b = real_array(truth, "rms: truth")
    if a.shape != b.shape or a.ndim < 2 or a.shape[-1] != 3:
        raise FaceDriveError(f"rms: shapes must match and end in 3, got {a.shape} and {b.shape}")
    if a.size == 0:
        raise FaceDriveError(f"rms: no vertices to compare (shape {a.shape})")
    return float(np.sqrt(np.sum((a - b) ** 2) / (a.size // 3)))


def validate_markers(markers, n_vertices: int, *, name: str = "markers") -> np.ndarray:
    """Check feature-vertex indices: integers, in range, unique, at least one.

    Parameters
    ----------
    markers : (m,) array-like of int
    n_vertices : int

    Returns
    -------
    (m,) int64 array

    Examples
    --------
    >>> validate_markers([3, 1], 4)
    array([3, 1])
    """
    return vertex_indices(markers, n_vertices, name)


# ---------------------------------------------------------------------------- constraint modes
#
# Each mode holds one factorisation and maps label values z (labels, r) to the vertices they
# drive, K z (N, r), with ``solve``; ``columns`` gives K's columns, and ``imputation_blocks``
# the m x m matrices (A, B) with which the missing labels M of a frame solve
# ``A_MM z_M = B_Mk z_k`` (see FaceDriver._imputation_gains).


def _system_matrix(L, active, S, weight) -> sp.csc_matrix:
    """``L + weight S^T S`` on the active vertices, as CSC (``S`` already restricted to them).

    The sum is symmetric, so its CSR arrays are its CSC arrays: no conversion.
    """
    A = ((L if len(active) == L.shape[0] else L[active][:, active]) + weight * (S.T @ S)).tocsr()
    return sp.csc_matrix((A.data, A.indices, A.indptr), shape=A.shape)


class _System:
    """What every constraint mode offers besides ``solve``/``factor``/``imputation_blocks``."""

    def operator_scratch_bytes(self):
        """Bytes :meth:`operator_rows` needs besides its output; None where it cannot build the rows."""
        return None

    def operator_rows(self, out) -> bool:
        """Write the operator's rows (labels, N) into ``out`` by a route cheaper than solving per label.

        False where there is none: the caller then solves for unit labels, block by block.
        """
        return False


class _SoftSystem(_System):
    """``(L + beta S^T S) X = beta S^T Z`` on the active vertices (eq. 19-20)."""

    def __init__(self, L, S, active, beta, solver):
        self._active, self._beta = active, beta
        self._S = S[:, active].tocsr()
        self._St = self._S.T.tocsr()
        A = _system_matrix(L, active, self._S, beta)
        # vertex labels (S a selection): K's rows are beta times rows of A^-1, one backward solve each
        self._selection = bool((np.diff(self._S.indptr) == 1).all() and (self._S.data == 1.0).all())
        self.factor = Factor(A, solver, singular_message=_SINGULAR, last=self._S.indices if self._selection else None)
        self._n = L.shape[0]

    def solve(self, z):
        out = np.zeros((self._n, z.shape[1]))
        out[self._active] = self.factor.solve(self._beta * (self._St @ z))
        return out

    def operator_scratch_bytes(self):
        if not self._selection:
            return None
        return self.factor.inverse_rows_scratch_bytes() + (0 if len(self._active) == self._n else
                                                                 self._St.shape[0] * self._S.shape[0] * 8)

    def operator_rows(self, out) -> bool:
        """``K^T = beta S A^-1`` into ``out`` (labels, N); False where S is not a selection."""
        if not self._selection:
            return False
        if len(self._active) == self._n:
            self.factor.inverse_rows(out, scale=self._beta)
        else:
            out[:] = 0.0
            out[:, self._active] = self.factor.inverse_rows(scale=self._beta)
        return True

    def imputation_blocks(self, columns, S):
        # Woodbury: the imputed labels equal their own driven values, z_M = (S K)_M z
        driven = np.asarray(S @ columns)  # (labels, labels)
        return np.eye(len(driven)) - driven, driven


class _EliminatedSystem(_System):
    """Hard vertex labels: their rows are eliminated, ``L_uu X_u = -L_ul Z``."""

    def __init__(self, L, label_vertices, active, solver):
        is_label = np.zeros(L.shape[0], dtype=bool)
        is_label[label_vertices] = True
        self._labels = label_vertices
        self._unknown = active[~is_label[active]]
        L = L.tocsr()
        rows = L[self._unknown]
        self._L_ul = rows[:, label_vertices].tocsr()
        self._L_ll = L[label_vertices][:, label_vertices].toarray()
        self._L_lu = L[label_vertices][:, self._unknown].tocsr()
        self.factor = Factor(rows[:, self._unknown], solver, singular_message=_SINGULAR) if len(self._unknown) else None
        self._n = L.shape[0]

    def solve(self, z):
        out = np.zeros((self._n, z.shape[1]))
        out[self._labels] = z
        if self.factor is not None:
            out[self._unknown] = self.factor.solve(-(self._L_ul @ z))
        return out

    def imputation_blocks(self, columns, S):
        # Schur complement once the missing vertices become unknowns: H_MM z_M = -H_Mk z_k
        schur = self._L_ll + np.asarray(self._L_lu @ columns[self._unknown])
        return schur, -schur


class _SaddleSystem(_System):
    """Hard surface-point labels ``S X = Z`` through the KKT system's m x m Schur complement."""

    def __init__(self, L, S, active, solver):
        self._active = active
        self._S = S[:, active].tocsr()
        self._St = self._S.T.tocsr()
        # L + rho S^T S equals L on the constraint set, and is positive definite where S pins L's null space
        self.factor = Factor(_system_matrix(L, active, self._S, _SADDLE_RHO), solver, singular_message=_SINGULAR)
        m = S.shape[0]
        schur = np.empty((m, m))
        for start in range(0, m, _OPERATOR_BLOCK_COLUMNS):
            cols = slice(start, min(m, start + _OPERATOR_BLOCK_COLUMNS))
            schur[:, cols] = self._S @ self.factor.solve(self._St[:, cols].toarray())
        try:
            self._schur = sla.cho_factor((schur + schur.T) / 2)
            inverse = sla.cho_solve(self._schur, np.eye(m))
        except np.linalg.LinAlgError:
            raise FaceDriveError(
                "markers: the hard surface-point constraints are dependent (two markers on one point, or "
                "more markers than a polygon's corners can satisfy); use a finite beta"
            ) from None
        if not np.isfinite(inverse).all() or np.linalg.cond(schur) > 1e12:
            raise FaceDriveError("markers: the hard surface-point constraints are (nearly) dependent; use a "
                                 "finite beta")
        self._gain = inverse - _SADDLE_RHO * np.eye(m)  # -multipliers per unit label: H in H_MM z_M = -H_Mk z_k
        self._n = L.shape[0]

    def solve(self, z):
        out = np.zeros((self._n, z.shape[1]))
        out[self._active] = self.factor.solve(self._St @ sla.cho_solve(self._schur, z))
        return out

    def imputation_blocks(self, columns, S):
        return self._gain, -self._gain


# ---------------------------------------------------------------------------- the driver


def _dim(value, name):
    return one_of(positive_int(value, name), DIMS, name)


def _patches(value, name):
    return one_of(value, PATCH_KINDS, name) if isinstance(value, str) else value  # explicit patches: as_patches


def _dtype(value, name):
    return np.dtype(one_of(np.dtype(value).name if _is_dtype(value) else value, DTYPES, name)).name


@dataclass(frozen=True, eq=False)
class PatchModel:
    """The local model: which patches (from the mesh's connectivity) and how each is modelled.

    Attributes
    ----------
    method : {"ltsa", "lle"}
        Local patch model (eq. 25-30 or eq. 21-24).
    dim : {1, 2, 3}
        LTSA intrinsic dimension d.
    patches : {"face-ring", "one-ring", "k-ring"}, Patches or sequence of index arrays
        Local patches (centre first).
    k : int
        Ring radius for ``patches="k-ring"`` (>= 2).
    reg : float
        LLE Gram regulariser relative to its trace.

    Examples
    --------
    >>> PatchModel().method, PatchModel(method="lle").dim
    ('ltsa', 2)
    """

    method: str = constrained(DEFAULT_METHOD, check=choice(METHODS), help="local patch model")
    dim: int = constrained(DEFAULT_DIM, check=_dim, help="LTSA intrinsic dimension")
    patches: object = constrained(DEFAULT_PATCHES, check=_patches, help="patch neighbourhood")
    k: int = DEFAULT_K
    reg: float = DEFAULT_REG

    def __post_init__(self) -> None:
        check_fields(self)
        if isinstance(self.patches, str) and self.patches == "k-ring":
            object.__setattr__(self, "k", positive_int(self.k, "k", minimum=2))


@dataclass(frozen=True, eq=False)
class Formulation:
    """The semi-supervised problem (eq. 16): the weight of the motion data and the unknowns.

    Attributes
    ----------
    beta : float or inf
        Weight of the motion-data term (paper: 10); ``inf`` pins the labels.
    unknowns : {"displacement", "absolute"}
        Solve for X - X_s, or for X (eq. 16 exactly); the ``formulation=`` keyword.
    unlabelled : {"error", "keep"}
        A connected component without a feature vertex (singular there): refuse, or keep it.

    Examples
    --------
    >>> Formulation().unknowns, Formulation(beta=float("inf")).beta
    ('displacement', inf)
    """

    beta: float = constrained(DEFAULT_BETA, check=lambda v, n: positive_number(v, n, allow_inf=True),
                              help="weight of the motion data")
    unknowns: str = constrained(DEFAULT_FORMULATION, check=lambda v, n: one_of(v, FORMULATIONS, "formulation"),
                                help="solve for X - X_s or for X")
    unlabelled: str = constrained(DEFAULT_UNLABELLED, check=choice(UNLABELLED), help="an unmarked component")

    def __post_init__(self) -> None:
        check_fields(self)


@dataclass(frozen=True, eq=False)
class SolveOptions:
    """How the factored system is solved and applied; none of it changes the result beyond round-off.

    Attributes
    ----------
    operator : {"auto", True, False}
        Precompute the N x m operator (one matrix product per batch); ``"auto"``: when it
        fits ``memory_budget``.
    memory_budget : float
        Bytes the operator may take while it is built (default 3 GiB).
    dtype : {"float64", "float32"}
        Precision of the operator product.
    solver : {"auto", "cholmod", "cholespy", "scipy"}
        Sparse factorisation backend (:class:`facedrive.factor.Factor`).

    Examples
    --------
    >>> SolveOptions(dtype="float32").dtype
    'float32'
    """

    operator: object = constrained("auto", check=choice(("auto", True, False)), help="precompute the operator")
    memory_budget: float = constrained(DEFAULT_MEMORY_BUDGET, check=lambda v, n: positive_number(v, n, allow_inf=True),
                                       help="bytes the operator may take")
    dtype: str = constrained("float64", check=_dtype, help="precision of the operator")
    solver: str = constrained("auto", check=choice(SOLVERS), help="sparse Cholesky backend")

    def __post_init__(self) -> None:
        check_fields(self)


#: The flat keywords of FaceDriver -> (group, field): the groups' fields under their old names.
_FLAT_KEYWORDS = {**{f.name: (PatchModel, f.name) for f in fields(PatchModel)},
                  "beta": (Formulation, "beta"), "formulation": (Formulation, "unknowns"),
                  "unlabelled": (Formulation, "unlabelled"),
                  **{f.name: (SolveOptions, f.name) for f in fields(SolveOptions)}}


def _grouped(patch_model, formulation, solve_options, flat: dict):
    """The three groups from group objects and/or the flat keywords (each setting given once)."""
    given = {PatchModel: patch_model, Formulation: formulation, SolveOptions: solve_options}
    values: dict = {PatchModel: {}, Formulation: {}, SolveOptions: {}}
    for key, value in flat.items():
        if key not in _FLAT_KEYWORDS:
            raise TypeError(f"FaceDriver() got an unexpected keyword argument {key!r}")
        group, name = _FLAT_KEYWORDS[key]
        if given[group] is not None:
            raise FaceDriveError(f"{key}: given both on its own and in {group.__name__}; give it once")
        values[group][name] = value
    out = []
    for group, obj in given.items():
        if obj is not None and not isinstance(obj, group):
            raise FaceDriveError(f"{group.__name__.lower()}: expected a {group.__name__}, got {type(obj).__name__}")
        out.append(obj if obj is not None else group(**values[group]))
    return out


class FaceDriver:
    """Drive a neutral face from the new positions of its markers (SSLPA).

    Set-up (patches, alignment matrix, factorisation, optional operator) happens once in
    the constructor; :meth:`drive` then maps motion data to meshes without refactoring.

    The constructor reads as the method does: the local patch model (:class:`PatchModel`),
    the semi-supervised problem (:class:`Formulation`) and how it is solved
    (:class:`SolveOptions`); each group's fields may also be given as flat keywords
    (``method=``, ``beta=``, ``formulation="absolute"``, ``dtype=``, ...).

    Parameters
    ----------
    mesh : Mesh or (N, 3) array
        The neutral source face X_s; an array needs ``faces``.
    markers : (m,) int array or SurfacePoints
        Feature-vertex indices (the labelled vertices), or points on the surface
        (a polygon and corner weights each), in the order of the motion data.
    faces : (F, K) int array, optional
        Polygons, when ``mesh`` is a vertex array.
    patch_model : PatchModel, optional
        ``method``, ``dim``, ``patches``, ``k``, ``reg`` in one object.
    formulation : Formulation or str, optional
        ``beta``, the unknowns and ``unlabelled`` in one object; a string is the flat
        ``formulation=`` keyword below.
    solve_options : SolveOptions, optional
        ``operator``, ``memory_budget``, ``dtype``, ``solver`` in one object.
    method : {"ltsa", "lle"}
        Local patch model (eq. 25-30 or eq. 21-24).
    dim : {1, 2, 3}
        LTSA intrinsic dimension d.
    beta : float or inf
        Weight of the motion-data term in eq. 16 (paper: 10); ``inf`` pins the labels.
    patches : {"face-ring", "one-ring", "k-ring"}, Patches or sequence of index arrays
        Local patches (centre first).
    k : int
        Ring radius for ``patches="k-ring"``.
    reg : float
        LLE Gram regulariser relative to its trace.
    formulation : {"displacement", "absolute"}
        Solve for X (eq. 16 exactly) or for X - X_s; see the module docstring.
    unlabelled : {"error", "keep"}
        What to do with a connected component that holds no feature vertex (the system is
        singular there): refuse, or leave its vertices unchanged.
    operator : {"auto", True, False}
        Precompute the N x m operator (one matrix product per batch). ``"auto"`` does so
        when it fits ``memory_budget``.
    memory_budget : float
        Bytes the operator may take while it is built: the operator and its build's float64
        workspace (the (m, N) rows of the inverse with vertex markers, one block of columns
        in the copies a solve makes otherwise; default 3 GiB, :data:`DEFAULT_MEMORY_BUDGET`).
        Over it, ``"auto"`` skips the operator with a ``RuntimeWarning`` (and
        ``operator_note`` says why).
    dtype : {"float64", "float32"}
        Precision of the operator product; float32 halves its memory and time, with
        errors of about 1e-7 relative to the face's size.
    solver : {"auto", "cholmod", "cholespy", "scipy"}
        Sparse factorisation backend (:class:`facedrive.factor.Factor`).
    anchors : (a,) int array, optional
        Vertices held at their source positions: labels that are not in the motion data.
        Useful where no marker reaches but nothing should move (the back of the head, the
        neck of a stabilised take), which SSLPA would otherwise extrapolate into.
    prior : (T, N, 3) array, optional
        Example displacements of this mesh (blendshapes, earlier takes): a learned prior
        (:mod:`facedrive.prior`) fitted once to this driver's operator, which adds one fixed
        rank-r product per frame. :meth:`affine_operator` stays the SSLPA part; ``prior``
        then holds the fitted :class:`~facedrive.prior.LearnedPrior`.

    Examples
    --------
    >>> import numpy as np, facedrive as fd
    >>> from facedrive.datasets import load_face_model, sample_pair
    >>> model = load_face_model()
    >>> pair = sample_pair(model, seed=0)
    >>> markers = np.concatenate([model.landmarks, np.arange(0, 11248, 50)])  # 68 landmarks + 225 more
    >>> drv = fd.FaceDriver(model.mesh(pair.source), np.unique(markers))
    >>> markers = drv.markers
    >>> X = drv.drive(pair.target[markers])
    >>> X.shape
    (11248, 3)
    >>> fd.rms(X, pair.target) < fd.rms(pair.source, pair.target)
    True
    """

    #: Every SSLPA driver solves frames with missing markers (``drive(..., missing="solve")``).
    solves_missing = True

    def __init__(self, mesh, markers, *, faces=None, patch_model: PatchModel | None = None,
                 formulation: Formulation | str | None = None, solve_options: SolveOptions | None = None,
                 anchors=None, prior=None, **keywords):
        # ---- validation: everything before any work
        self.mesh: Mesh = as_mesh(mesh, faces, name="mesh")
        n = self.mesh.n_vertices
        if isinstance(formulation, str):  # the flat keyword formulation="absolute" / "displacement"
            keywords["formulation"], formulation = formulation, None
        self.patch_model, self.formulation_options, self.solve_options = _grouped(patch_model, formulation,
                                                                                  solve_options, keywords)
        model, problem, options = self.patch_model, self.formulation_options, self.solve_options
        self.method, self.dim = model.method, model.dim
        patches, k, reg = model.patches, model.k, model.reg
        self.beta, self.formulation, unlabelled = problem.beta, problem.unknowns, problem.unlabelled
        operator, memory_budget, solver = options.operator, options.memory_budget, options.solver
        self.dtype = np.dtype(options.dtype)
        self.hard = math.isinf(self.beta)
        marker_matrix, marker_vertices = constraint_matrix(markers, self.mesh)
        if prior is not None:
            from .prior import check_prior_inputs

            prior = check_prior_inputs(prior, n, marker_vertices)
        self.markers = markers if marker_vertices is None else marker_vertices
        self.anchors = (np.zeros(0, dtype=np.int64) if anchors is None
                        else validate_markers(anchors, n, name="anchors"))
        if marker_vertices is not None:
            both = np.intersect1d(marker_vertices, self.anchors)
            if len(both):
                raise FaceDriveError(f"anchors: vertex {int(both[0])} is also a marker; a vertex is one or the other")
        anchor_matrix = sp.csr_matrix((np.ones(len(self.anchors)), (np.arange(len(self.anchors)), self.anchors)),
                                      shape=(len(self.anchors), n))
        # anchors are labels whose value is always their source position
        self._S = sp.vstack([marker_matrix, anchor_matrix]).tocsr()  # (labels, N), rows sum to 1
        self._label_vertices = (None if marker_vertices is None
                                else np.concatenate([marker_vertices, self.anchors]))

        # ---- composition
        self._centre, self._scale = _normalisation(self.mesh.vertices, self.mesh.source)
        largest = float(np.max(np.abs(self.mesh.vertices)))
        if self.dtype == np.float32 and not (_FLOAT32_RANGE[0] <= self._scale and largest <= _FLOAT32_RANGE[1]):
            raise FaceDriveError(f"{self.mesh.source}: float32 cannot hold the mesh's coordinates (extent "
                                 f"{self._scale:.3g}, largest {largest:.3g}; the driver's dtype); scale the mesh, or "
                                 "pass dtype='float64'")
        x_n = (self.mesh.vertices - self._centre) / self._scale
        self.patches: Patches = (make_patches(self.mesh, patches, k=k) if isinstance(patches, str)
                                 else as_patches(patches, n))
        self.L = alignment_matrix(x_n, self.patches, self.method, dim=self.dim, reg=reg)
        self._active = self._active_vertices(x_n, unlabelled)
        active = np.flatnonzero(self._active)
        if self.hard and self._label_vertices is not None:
            self._system = _EliminatedSystem(self.L, self._label_vertices, active, solver)
        elif self.hard:
            self._system = _SaddleSystem(self.L, self._S, active, solver)
        else:
            self._system = _SoftSystem(self.L, self._S, active, self.beta, solver)
        factor = self._system.factor
        self.solver = factor.backend if factor is not None else "none"
        self.ordering = factor.ordering if factor is not None else ""  # CHOLMOD's fill-reducing ordering, if it ran
        self._check_translation()

        label_source = np.asarray(self._S @ x_n)
        self._offset = label_source if self.formulation == "displacement" else np.zeros_like(label_source)
        base = x_n.copy() if self.formulation == "displacement" else np.zeros_like(x_n)
        base[~self._active] = x_n[~self._active]  # components left unchanged
        self._base = base
        self._x_n = x_n
        # the budget counts what is resident while the operator is built: the operator itself and its build's
        # float64 workspace, not only the final (m + 3) x N array
        scratch = self._system.operator_scratch_bytes()
        if scratch is None:  # unit labels solved block by block
            scratch = _OPERATOR_BLOCK_COPIES * n * self._operator_block() * 8
        bytes_needed = n * (self._n_labels + 3) * self.dtype.itemsize + scratch
        self.operator_note = ""
        if operator == "auto":
            operator = bytes_needed <= memory_budget
            if not operator:
                self.operator_note = (f"the N x m operator ({n} x {self._n_labels} {self.dtype.name}, "
                                      f"{bytes_needed / 1e9:.2f} GB while built) exceeds memory_budget "
                                      f"({memory_budget / 1e9:.2f} GB): frames go through triangular solves")
                warnings.warn(f"FaceDriver: {self.operator_note}", RuntimeWarning, stacklevel=2)
        # rows: the operator K's columns (one per label), then the base X_0; so [z | 1] @ it = K z + X_0
        self._operator_rows = self._build_operator() if operator else None
        if self._operator_rows is not None:
            # every path now goes through the operator (frames and missing-marker imputation alike), so the
            # sparse factor, as large as the operator or larger on a big head, is let go
            self._system.factor = None
        self._imputation = None
        self.prior = None
        if prior is not None:
            from .prior import LearnedPrior

            self.prior = LearnedPrior.for_driver(self, prior)

    # ------------------------------------------------------------------ set-up

    def _active_vertices(self, x_n: np.ndarray, unlabelled: str) -> np.ndarray:
        graph = self.L.copy()
        graph.data = np.ones_like(graph.data)
        n_comp, comp = sp.csgraph.connected_components(graph, directed=False)
        label_rows, label_cols = self._S.nonzero()
        labelled = np.zeros(n_comp, dtype=bool)
        labelled[comp[label_cols]] = True
        if not labelled.all() and unlabelled == "error":
            missing = np.flatnonzero(~labelled)
            sizes = np.bincount(comp, minlength=n_comp)
            c = int(missing[0])
            first = int(np.flatnonzero(comp == c)[0])
            raise FaceDriveError(
                f"markers: connected component {c} ({int(sizes[c])} vertices, first vertex {first}) holds no "
                f"feature vertex, so the system is singular there"
                + (f" ({len(missing)} such components)" if len(missing) > 1 else "")
                + "; add a marker on it or pass unlabelled='keep' (--keep-unlabelled) to leave it unchanged"
            )
        if self.method == "ltsa" and self.dim == 3:
            # with d = 3 every affine map is free: each component needs 4 non-coplanar labels
            points = np.asarray(self._S @ x_n)
            label_comp = np.zeros(self._S.shape[0], dtype=np.int64)
            label_comp[label_rows] = comp[label_cols]
            for c in np.unique(label_comp):
                pts = points[label_comp == c]
                if len(pts) < 4 or np.linalg.matrix_rank(pts[1:] - pts[0], tol=1e-9 * max(np.ptp(pts), 1e-300)) < 3:
                    raise FaceDriveError(
                        f"markers: LTSA with dim=3 leaves affine motion free, so component {int(c)} needs at least "
                        f"4 non-coplanar feature vertices (it has {len(pts)})"
                    )
        return labelled[comp]

    def _check_translation(self) -> None:
        # L annihilates constants and S's rows sum to 1, so moving every label by one unit must move every
        # driven vertex by exactly one unit; round-off pivots of a rank-deficient system break this first.
        moved = self._system.solve(np.ones((self._n_labels, 1)))[self._active, 0]
        tolerance = _TRANSLATION_TOLERANCE_PER_VERTEX * max(self.mesh.n_vertices, 100)
        if not np.max(np.abs(moved - 1.0), initial=0.0) <= tolerance:
            raise FaceDriveError(_SINGULAR)

    def _columns(self, cols: np.ndarray) -> np.ndarray:
        """Columns ``cols`` of the operator K, shape (N, len(cols)), by multi-right-hand-side solves."""
        unit = np.zeros((self._n_labels, len(cols)))
        unit[cols, np.arange(len(cols))] = 1.0
        return self._system.solve(unit)

    def _operator_block(self) -> int:
        """Operator columns solved at once: a few hundred, fewer on a large mesh so a block stays small."""
        return max(8, min(_OPERATOR_BLOCK_COLUMNS, _OPERATOR_BLOCK_BYTES // (8 * self.mesh.n_vertices)))

    def _build_operator(self) -> np.ndarray:
        n, m = self.mesh.n_vertices, self._n_labels
        rows = np.empty((m + 3, n), dtype=self.dtype)
        if not self._system.operator_rows(rows[:m]):
            block = self._operator_block()
            for start in range(0, m, block):  # solved in float64, kept in the operator's dtype
                cols = np.arange(start, min(m, start + block))
                rows[cols] = self._columns(cols).T
        # the base rows hold X_0 + centre / scale, so that [scale z | scale] @ rows is the face in the
        # source's units: the denormalisation is inside the one product, not two more passes over its result
        rows[m:] = (self._base + self._centre / self._scale).T
        self._operator_bound = _largest_column_sum(rows)
        return rows

    def _operator_columns(self) -> np.ndarray:
        """The whole operator K, (N, labels) float64."""
        if self._operator_rows is not None:
            return self._operator_rows[: self._n_labels].T.astype(np.float64)
        return self._columns(np.arange(self._n_labels))

    # ------------------------------------------------------------------ properties

    @property
    def n_markers(self) -> int:
        """Number of markers: the rows of :meth:`drive`'s positions (anchors not counted)."""
        return self._S.shape[0] - len(self.anchors)

    @property
    def _n_labels(self) -> int:
        return self._S.shape[0]

    @property
    def backend_note(self) -> str:
        """Which factorisation backend ran and what the ``fast`` one would cost; empty where moot.

        The backend itself is :attr:`solver` (``"cholmod"``, ``"cholespy"``, ``"scipy"``).
        """
        return backend_note(self.solver, self.mesh.n_vertices)

    @property
    def has_operator(self) -> bool:
        """Whether frames go through the precomputed N x m operator."""
        return self._operator_rows is not None

    @property
    def constraint_matrix(self) -> sp.csr_matrix:
        """The markers' (m, N) constraint matrix S (eq. 16): a selection, or surface-point weights."""
        return self._S[: self.n_markers]

    def affine_operator(self) -> tuple[np.ndarray, np.ndarray]:
        """The driver as one affine map of the marker positions: ``X = K @ Y + b``.

        Returns
        -------
        K : (N, m) float64
            Weight of each marker's position in each vertex (the same for x, y and z).
        b : (N, 3) float64
            The constant part (source shape, anchors, unlabelled components).

        Examples
        --------
        >>> import numpy as np, facedrive as fd
        >>> from facedrive.datasets import load_face_model
        >>> model = load_face_model()
        >>> drv = fd.FaceDriver(model.mesh(), model.landmarks)
        >>> K, b = drv.affine_operator()
        >>> y = model.neutral[model.landmarks] + 0.1
        >>> bool(np.allclose(K @ y + b, drv.drive(y)))
        True
        """
        K_all = self._operator_columns()
        m = self.n_markers
        K = K_all[:, :m]
        normalised = self._base - K @ self._offset[:m] + K_all[:, m:] @ self._anchor_values()
        b = self._centre + self._scale * normalised - K.sum(axis=1)[:, None] * self._centre
        return K, b

    def _anchor_values(self) -> np.ndarray:
        """Label values of the anchors in the formulation's normalised coordinates (0 as displacements)."""
        return self._x_n[self.anchors] - self._offset[self.n_markers :]

    def _describe_label(self, j: int) -> str:
        if self._label_vertices is not None:
            return f"vertex {int(self._label_vertices[j])}"
        return f"face {int(self.markers.faces[j])}"

    # ------------------------------------------------------------------ driving

    def drive(self, positions, *, missing: str = "error", out: np.ndarray | None = None) -> np.ndarray:
        """Drive the source face with new marker positions.

        Parameters
        ----------
        positions : (m, 3) or (F, m, 3) array
            New positions of the markers, in the order of ``markers``.
        missing : {"error", "solve"}
            What a NaN position means: bad input (default), or a missing marker; then
            that frame is solved from the markers it has, without refactoring.
        out : (F, N, 3) array, optional
            Where to write a batch. When it is the transposed view ``block.transpose(0, 2, 1)``
            of a C-contiguous (F, 3, N) block of the operator's dtype, the one matrix
            product writes straight into it (no copy of the result at all).

        Returns
        -------
        (N, 3) or (F, N, 3) array
            The driven face(s), in the source's vertex order. A batch may be returned as a
            transposed view of one contiguous block (no copy is made).

        Raises
        ------
        FaceDriveError
            On positions that are not real numbers of the right shape, on NaN with
            ``missing="error"``, and where the result would not be finite in float64.
        """
        y = real_array(positions, "positions")
        one_of(missing, MISSING, "missing")
        single = y.ndim == 2
        if single:
            y = y[None]
        m = self.n_markers
        if y.ndim != 3 or y.shape[1:] != (m, 3):
            raise FaceDriveError(
                f"positions: expected shape ({m}, 3) or (F, {m}, 3) for the {m} markers, got {y.shape}"
            )
        if out is not None and (single or out.shape != (len(y), self.mesh.n_vertices, 3)):
            raise FaceDriveError(f"out: expected shape ({len(y)}, {self.mesh.n_vertices}, 3) for a batch, got "
                                 f"{getattr(out, 'shape', None)}")
        if np.isinf(y).any() or (missing == "error" and np.isnan(y).any()):
            f, j, _ = np.argwhere(~np.isfinite(y))[0]
            raise FaceDriveError(f"positions: non-finite value for marker {int(j)} ({self._describe_label(j)})"
                                 + (f" in frame {int(f)}" if not single else ""))
        z = self._label_values(y)
        gone = np.isnan(z)
        if gone.any():
            if (np.isnan(y) != gone[:, :m]).any():
                raise FaceDriveError("positions: too large to normalise by the face's size in float64")
            z = self._impute_missing(z, gone.any(axis=2))
        result, finite = self._apply(z, out)
        if self.prior is not None:  # marker displacements, missing ones imputed, through the prior's product
            rest = self.constraint_matrix @ self.mesh.vertices  # the markers' rest points (vertices or on faces)
            result += self.prior.correction((z[:, :m] + self._offset[None, :m]) * self._scale + self._centre
                                            - rest, dtype=result.dtype)
            finite = False
        if not (finite or np.isfinite(result).all()):
            raise FaceDriveError("positions: the driven face is not finite in float64 (positions too far from the "
                                 f"face, whose size is {self._scale:.3g})")
        return result[0] if single else result

    def _label_values(self, y: np.ndarray) -> np.ndarray:
        """Normalised label values z (F, labels, 3) of marker positions y (F, m, 3), the anchors' appended."""
        with np.errstate(over="ignore", invalid="ignore"):
            z = (y - self._centre) / self._scale - self._offset[None, : self.n_markers]
        if len(self.anchors):
            z = np.concatenate([z, np.broadcast_to(self._anchor_values(), (len(z), len(self.anchors), 3))], axis=1)
        return z

    def label_model(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, float, np.ndarray]:
        """The driver seen from its markers: the matrix that predicts each marker from the others.

        Every constraint mode reduces, on the labels, to one matrix ``H`` (labels x labels):
        the labels M of a frame that are missing take the values that solve ``(H z)_M = 0``,
        and with them the full system gives exactly the solve without those labels (see
        the module docstring). So ``H`` is to the markers what a precision matrix is to a
        Gaussian: marker j left out is predicted from the others as
        ``z_j - (H z)_j / H_jj`` (:mod:`facedrive.loo`). It is computed once, from the
        operator's columns (in the operator's precision), and shared with
        missing-marker imputation.

        Returns
        -------
        H : (m, m) float64
            The markers' block of ``H``.
        anchor_term : (m, 3) float64
            ``H_ma z_a``: the anchors' fixed contribution to ``H z`` (zero without anchors).
        offset : (m, 3) float64
            The normalised label value of a marker at position y is ``(y - centre) / scale - offset``.
        scale : float
        centre : (3,) float64

        Examples
        --------
        >>> import numpy as np, facedrive as fd
        >>> from facedrive.datasets import load_face_model
        >>> model = load_face_model()
        >>> drv = fd.FaceDriver(model.mesh(), model.landmarks)
        >>> H, anchor_term, offset, scale, centre = drv.label_model()
        >>> H.shape, bool(np.allclose(H.sum(axis=1), 0.0, atol=1e-6))  # a translation is predicted exactly
        ((68, 68), True)
        """
        if self._imputation is None:
            self._imputation = self._system.imputation_blocks(self._operator_columns(), self._S)
        full = np.asarray(self._imputation[0], dtype=np.float64)
        m = self.n_markers
        anchor_term = full[:m, m:] @ self._anchor_values() if len(self.anchors) else np.zeros((m, 3))
        return full[:m, :m].copy(), anchor_term, self._offset[:m].copy(), float(self._scale), self._centre.copy()

    def _apply(self, z: np.ndarray, out: np.ndarray | None = None) -> tuple[np.ndarray, bool]:
        """X = centre + scale (X_0 + K z) for normalised label values z (F, labels, 3).

        Returns the faces and whether they are known to be finite without looking at them.
        """
        f, m, _ = z.shape
        n = self.mesh.n_vertices
        with np.errstate(over="ignore", invalid="ignore"):
            if self._operator_rows is not None:
                # rows (frame, coordinate); columns: the labels, then 3 columns selecting the base rows, all
                # times the scale, so the product is the face itself (see _build_operator)
                lhs = np.zeros((f, 3, m + 3), dtype=self.dtype)
                lhs[:, :, :m] = (self._scale * z).transpose(0, 2, 1)
                lhs[:, [0, 1, 2], [m, m + 1, m + 2]] = self._scale
                block = None
                if out is not None:
                    candidate = out.transpose(0, 2, 1)
                    if candidate.flags.c_contiguous and candidate.dtype == self.dtype:
                        block = candidate.reshape(f * 3, n)
                product = np.matmul(lhs.reshape(f * 3, m + 3), self._operator_rows, out=block)  # the one big product
                result = product.reshape(f, 3, n).transpose(0, 2, 1)
                finite = self._product_is_finite(lhs)
                if out is not None and block is None:
                    out[...] = result
                    return out, finite
                return result, finite
            cols = z.transpose(1, 0, 2).reshape(m, f * 3)  # label values, one column per (frame, coordinate)
            driven = self._system.solve(cols).reshape(n, f, 3).transpose(1, 0, 2)
            result = self._centre + self._scale * (self._base + driven)
        if out is not None:
            out[...] = result
            return out, False
        return result, False

    def _product_is_finite(self, lhs: np.ndarray) -> bool:
        """Whether ``lhs @ operator`` cannot overflow: every entry is at most max|lhs| times the largest
        column sum of |operator|, so a bound well inside the dtype's range proves the product finite
        without a pass over it (a pass costs a third of the product itself)."""
        largest = float(np.max(np.abs(lhs), initial=0.0))
        return bool(np.isfinite(largest) and largest * self._operator_bound < _FINITE_MARGIN * np.finfo(lhs.dtype).max)

    def _impute_missing(self, z: np.ndarray, gone: np.ndarray) -> np.ndarray:
        """Replace missing label values by those that make the full system solve the reduced one.

        The missing labels M of a frame solve ``A_MM z_M = (B z)_M`` with ``z_M = 0`` on the
        right (A and B from the constraint mode, computed once). ``B z`` is one matrix product
        for every frame with a hole. ``A_MM`` depends on the pattern of missing labels only, so
        its inverse is computed once per distinct pattern and shared by every frame with that
        pattern (a marker hidden for a stretch of frames). Patterns missing the same number of
        labels are inverted in one batched call: no Python loop over frames or patterns.
        """
        z[gone] = 0.0  # z is the caller's own array
        all_gone = gone[:, : self.n_markers].all(axis=1)
        if all_gone.any():
            raise FaceDriveError(f"positions: every marker is missing in frame {int(np.flatnonzero(all_gone)[0])}")
        if self._imputation is None:
            self._imputation = self._system.imputation_blocks(self._operator_columns(), self._S)
        labels = self._n_labels
        holed = np.flatnonzero(gone.any(axis=1))
        # distinct patterns, compared as packed bits (8x fewer bytes to sort than the boolean rows)
        _, first, pattern_of = np.unique(np.packbits(gone[holed], axis=1), axis=0, return_index=True,
                                         return_inverse=True)
        pattern_of = pattern_of.reshape(-1)
        patterns = gone[holed[first]]  # (P, labels)
        count = patterns.sum(axis=1)
        # (B z) of every holed frame, as (frame, coordinate, label): one product
        rhs_block = self._imputation[1]
        driven = (z[holed].transpose(0, 2, 1).reshape(-1, labels) @ rhs_block.T).reshape(len(holed), 3, labels)
        by_count = np.argsort(count[pattern_of], kind="stable")  # holed frames, grouped by their count
        bounds = np.searchsorted(count[pattern_of][by_count], np.unique(count), side="right")
        for k, frames in zip(np.unique(count), np.split(by_count, bounds[:-1]), strict=True):
            group = np.flatnonzero(count == k)  # the patterns missing k labels
            miss = np.nonzero(patterns[group])[1].reshape(len(group), k)  # (P_k, k), increasing
            inverse = self._pattern_inverses(miss, holed[first[group]])  # (P_k, k, k)
            slot = np.searchsorted(group, pattern_of[frames])  # each frame's pattern within the group
            rhs = np.take_along_axis(driven[frames], miss[slot][:, None, :], axis=2)  # (F_k, 3, k)
            z[holed[frames, None], miss[slot]] = inverse[slot] @ rhs.transpose(0, 2, 1)
        return z

    def _pattern_inverses(self, miss: np.ndarray, first_frames: np.ndarray) -> np.ndarray:
        """``A_MM^-1`` (P, k, k) for each row of missing-label indices ``miss`` (P, k), checked.

        A pattern whose gains ``A_MM^-1 B_Mk`` reach ``_GAIN_LIMIT`` leaves part of the face
        without labels. The bound ``|A_MM^-1| max|B|`` on those gains clears almost every
        pattern at the cost of k x k products; the patterns it does not clear get their exact
        gains (:meth:`_imputation_gains`), which refuse the frame where one is singular.
        ``first_frames`` (P,) names a frame with each pattern in that refusal.
        """
        system_block, rhs_block = self._imputation
        system = system_block[miss[:, :, None], miss[:, None, :]]  # (P, k, k)
        try:
            inverse = np.linalg.inv(system)
        except np.linalg.LinAlgError:  # an exactly singular pattern: the exact gains find it and refuse its frame
            inverse = None
            unclear = np.arange(len(miss))
        else:
            largest_rhs = np.abs(rhs_block).max(axis=1)[miss]  # (P, k): max |B| in each missing row
            with np.errstate(over="ignore", invalid="ignore"):
                bound = np.einsum("pij,pj->pi", np.abs(inverse), largest_rhs).max(axis=1)
            unclear = np.flatnonzero(~(bound < _GAIN_LIMIT))
        step = max(1, int(_IMPUTATION_CHUNK // (miss.shape[1] * self._n_labels)))  # bounds the (P, k, m) gains
        for start in range(0, len(unclear), step):
            chunk = unclear[start : start + step]
            self._imputation_gains(miss[chunk], first_frames[chunk])
        if inverse is None:  # LAPACK's exact zero pivot, which the gains did not see
            raise FaceDriveError(f"positions: frame {int(first_frames[0])} misses {miss.shape[1]} markers, which "
                                 "leaves part of the face without any feature vertex; the frame cannot be solved")
        return inverse

    def _imputation_gains(self, miss: np.ndarray, frames: np.ndarray) -> np.ndarray:
        """Gains G with ``z_M = G z`` for each row of missing-label indices ``miss`` (P, k), checked.

        The constraint mode gives two m x m blocks (A, B), computed once, with which the
        missing labels M of a frame solve ``A_MM z_M = B_Mk z_k``; ``frames`` (P,) names the
        frame refused where a pattern's gains reach ``_GAIN_LIMIT``.
        """
        system_block, rhs_block = self._imputation
        p, k = miss.shape
        rows, rank = np.arange(p)[:, None, None], np.arange(k)[None, :, None]
        rhs = rhs_block[miss]  # (P, k, m), a copy
        system = system_block[miss[:, :, None], miss[:, None, :]]  # (P, k, k)
        rhs[rows, rank, miss[:, None, :]] = 0.0
        try:
            gain = np.linalg.solve(system, rhs)
        except np.linalg.LinAlgError:
            gain = None
        bad = np.ones(p, dtype=bool) if gain is None else ~(np.abs(gain) < _GAIN_LIMIT).all(axis=(1, 2))
        if bad.any():
            frame = int(frames[np.flatnonzero(bad)[0]])
            raise FaceDriveError(
                f"positions: frame {frame} misses {k} markers, which leaves part of the face without any feature "
                f"vertex; the frame cannot be solved"
            )
        return gain

    def __getstate__(self) -> dict:
        """Pickle support (``facedrive batch`` ships drivers to workers): the arrays, not the factor.

        The sparse factor is a C object that cannot be pickled, and once the operator exists no
        path needs it (frames and missing-marker imputation both go through the operator), so
        a driver with an operator travels without it; one without an operator cannot travel.
        """
        if self._operator_rows is None:
            raise TypeError("a FaceDriver without its N x m operator holds only its sparse factor, which cannot be "
                            "pickled; build it on the other side (or give it the memory_budget for the operator)")
        return dict(self.__dict__)  # the factor is already gone (see __init__)

    def __repr__(self) -> str:
        return (f"FaceDriver(N={self.mesh.n_vertices}, m={self.n_markers}, anchors={len(self.anchors)}, "
                f"markers={'vertices' if self._label_vertices is not None else 'surface points'}, "
                f"method={self.method!r}, dim={self.dim}, beta={self.beta}, patches={self.patches.kind!r}, "
                f"formulation={self.formulation!r}, solver={self.solver!r}"
                + (f", ordering={self.ordering!r}" if self.ordering else "") + f", operator={self.has_operator})")


def _largest_column_sum(rows: np.ndarray) -> float:
    """``max_j sum_i |rows[i, j]|`` in float64, a block of columns at a time (no copy of ``rows``)."""
    step = max(1, _COLUMN_SUM_BLOCK // max(1, rows.shape[0]))
    return max((float(np.abs(rows[:, start:start + step]).sum(axis=0, dtype=np.float64).max())
                for start in range(0, rows.shape[1], step)), default=0.0)


def _is_dtype(value) -> bool:
    try:
        np.dtype(value)
    except TypeError:
        return False
    return True


def _normalisation(x: np.ndarray, where: str = "mesh") -> tuple[np.ndarray, float]:
    """Centre (bounding-box middle) and extent (largest side) that map the face into [-1/2, 1/2]^3."""
    with np.errstate(over="ignore", invalid="ignore"):
        low, high = x.min(axis=0), x.max(axis=0)
        centre = low / 2 + high / 2
        extent = float(np.max(high - low))
    if not math.isfinite(extent):
        raise FaceDriveError(f"{where}: the mesh's extent does not fit in float64; scale the mesh down")
    if extent < _SMALLEST_EXTENT:
        raise FaceDriveError(f"{where}: the mesh's extent {extent:.3g} is too small for float64 (every vertex at one "
                             "point?)")
    return centre, extent

