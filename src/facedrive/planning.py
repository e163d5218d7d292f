"""Planned marker layouts: where the markers go so that the driven face comes out right.

The paper leaves the choice of feature vertices open (manual, random, or manual plus
random). :func:`plan_markers` chooses them to minimise the expected driven reconstruction
error over example deformations of the mesh.

The error identity
    A soft-constrained driver solves ``(Q + beta S) x = beta S d`` for a displacement field
    ``d`` given at the markers (SSLPA: Q = L, eq. 19-20 in the displacement formulation;
    biharmonic: Q = L_c M^-1 L_c with a penalty beta standing for hard constraints).
    Its residual then satisfies ``(Q + beta S)(d - x) = Q d``: the error of *every*
    training field under *every* marker set is one solve with that set's matrix,
    ``r = A^-1 Q d``. Adding marker j is the rank-one change ``A + beta e_j e_j^T``, so
    by Sherman-Morrison (``g_j = A^-1 e_j``, ``c_j = beta / (1 + beta g_jj)``)

        r' = r - c_j g_j r_j^T,   ||r'||^2 = ||r||^2 - 2 c_j g_j^T r r_j + c_j^2 ||g_j||^2 ||r_j||^2

    which is the exact gain of each candidate. ``A^-1 r`` is kept up to date by the same
    rank-one algebra, so its rows rank every vertex at once (the linear term of the gain);
    the exact gain is then evaluated on a shortlist (one multi-column solve with the
    factor), and the matrix is refactored only once per block of picks, never per
    candidate. Removing a marker is the opposite rank-one change, so one exchange pass
    follows: each planned marker is taken out in turn and the best vertex put back.

Training data
    ``training`` (T, N, 3) displacements are reduced to their PCA basis (columns scaled by
    the singular values, rank kept for 99.99 % of the energy): the summed error over the
    training shapes equals the error over these columns, and it is also the expected error
    over random zero-mean mixes of the shapes. Without training data the fields are smooth
    random deformations (white noise filtered twice by the graph heat operator with a
    seed) at the length scale the requested markers can resolve: a geometry-only plan
    (:func:`smooth_random_fields`).

Other drivers
    Drivers without a fast path are planned through the SSLPA surrogate, then the real
    driver decides between that plan and a farthest-point layout with the same ``keep``
    and ``exclude`` by its error on the fields (two set-ups).
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from .drivers import DEFAULT_DRIVER, driver_names, make_driver
from .errors import FaceDriveError, non_negative_int, one_of, positive_int, vertex_indices
from .mesh import Mesh, as_mesh

__all__ = ["plan_markers", "FAST_PLAN_DRIVERS", "training_fields", "smooth_random_fields", "planning_error"]

#: Drivers with an exact fast path (their system matrix is known in closed form).
FAST_PLAN_DRIVERS = ("sslpa-ltsa", "sslpa-lle", "biharmonic")

_ENERGY_KEPT = 1 - 1e-4  # PCA energy of the training deformations the planner keeps
_SHORTLIST = 24  # candidates whose exact gain is evaluated per pick
_REFACTOR_EVERY = 40  # picks between two factorisations (bounds the Woodbury term)
_SMOOTH_FIELDS = 96  # random fields of the geometry-only plan
_HARD_PENALTY = 1e8  # beta standing for hard constraints, relative to Q's mean diagonal
_RIDGE = 1e-10  # makes Q + beta S definite before any marker pins its null space
# One exchange pass after the greedy one: on ICT, m = 60, 34 training expressions, it lowered the
# training error by 11 % and the error on 4 held-out faces by 6 % (two passes: 13 % and 9 %)
# for about the cost of the greedy pass again.
_SWAP_PASSES = 1


def plan_markers(mesh, count, *, training=None, driver: str = DEFAULT_DRIVER, exclude=None, keep=None,
                 seed=0, driver_params: dict | None = None, progress=None) -> np.ndarray:
    """Choose ``count`` marker vertices that minimise the driven error over example deformations.

    Parameters
    ----------
    mesh : Mesh
        The neutral face the markers are planned on.
    count : int
        Markers in the plan (``keep`` included).
    training : (T, N, 3) array, optional
        Example displacements of this mesh (blendshapes, registered frames). Without it
        the plan is geometry-only (smooth random deformations, see the module docstring).
    driver : str
        A :func:`facedrive.driver_names` entry whose error is minimised; ``sslpa-ltsa``,
        ``sslpa-lle`` and ``biharmonic`` have a fast exact path, others go through the
        SSLPA surrogate.
    exclude : (e,) int array, optional
        Vertices that may never be chosen (eyelids, inner lips, hair).
    keep : (k,) int array, optional
        Vertices that must be in the plan (markers already glued, landmarks).
    seed : int
        Seeds the random fields of the geometry-only plan; the same seed gives the same plan.
    driver_params : dict, optional
        Constructor parameters of the driver (for SSLPA: beta, dim, patches, ...).
    progress : callable, optional
        Called as ``progress(chosen, count)`` after every pick (for progress bars).

    Returns
    -------
    (count,) int64 array
        Distinct vertex indices: ``keep`` first, then the planned vertices in the order chosen.

    Examples
    --------
    >>> import numpy as np, facedrive as fd
    >>> from facedrive.datasets import load_face_model
    >>> model = load_face_model()
    >>> plan = fd.plan_markers(model.mesh(), 20, training=model.expressions[:10], keep=model.landmarks[:4])
    >>> len(np.unique(plan)), bool(np.all(plan[:4] == model.landmarks[:4]))
    (20, True)
    """
    mesh = as_mesh(mesh, name="mesh")
    n = mesh.n_vertices
    count = positive_int(count, "count")
    seed = non_negative_int(seed, "seed")
    one_of(driver, driver_names(), "driver")
    keep = np.zeros(0, np.int64) if keep is None else vertex_indices(keep, n, "keep", allow_empty=True)
    exclude = np.zeros(0, np.int64) if exclude is None else vertex_indices(exclude, n, "exclude", allow_empty=True,
                                                                          unique=False)
    both = np.intersect1d(keep, exclude)
    if len(both):
        raise FaceDriveError(f"keep: vertex {int(both[0])} is also in exclude")
    if len(keep) > count:
        raise FaceDriveError(f"count: {count} is fewer than the {len(keep)} vertices to keep")
    allowed = np.ones(n, dtype=bool)
    allowed[exclude] = False
    allowed[keep] = False
    if int(allowed.sum()) < count - len(keep):
        raise FaceDriveError(f"count: only {int(allowed.sum())} vertices may be chosen besides keep, "
                             f"fewer than the {count - len(keep)} wanted")
    params = dict(driver_params or {})
    fields = training_fields(training, n) if training is not None else smooth_random_fields(mesh, count, seed=seed)
    if count == len(keep):
        return keep.copy()
    if driver in FAST_PLAN_DRIVERS:
        Q, beta = _system(driver, mesh, params)
        return _greedy(Q, beta, fields, keep, allowed, count, progress, _SWAP_PASSES)
    Q, beta = _system("sslpa-ltsa", mesh, {})
    greedy = _greedy(Q, beta, fields, keep, allowed, count, progress, _SWAP_PASSES)
    spread = _farthest_point_plan(mesh.vertices, keep, allowed, count)
    errors = [planning_error(make_driver(driver, mesh, plan, **params), mesh, plan, fields)
              for plan in (greedy, spread)]
    return greedy if errors[0] <= errors[1] else spread


# ----------------------------------------------------------------------------- fields


def training_fields(training, n_vertices: int, *, name: str = "training") -> np.ndarray:
    """The PCA columns of training displacements: their summed driven error is the fields' error.

    Parameters
    ----------
    training : (T, N, 3) array
    n_vertices : int
    name : str
        What to call the argument in messages.

    Returns
    -------
    (N, r) float64 array
        ``U_r S_r`` of the (N, 3T) matrix of displacement coordinates, r of them keeping
        99.99 % of its energy.

    Examples
    --------
    >>> import numpy as np
    >>> fields = training_fields(np.random.default_rng(0).normal(size=(4, 10, 3)), 10)
    >>> fields.shape[0], fields.shape[1] <= 10
    (10, True)
    """
    from .prior import validated_training

    d = validated_training(training, n_vertices, name=name)
    columns = d.transpose(1, 0, 2).reshape(n_vertices, -1)
    u, s, _ = np.linalg.svd(columns, full_matrices=False)
    if not s.size or s[0] == 0:
        raise FaceDriveError(f"{name}: every displacement is zero")
    energy = np.cumsum(s**2) / np.sum(s**2)
    rank = int(np.searchsorted(energy, _ENERGY_KEPT) + 1)
    return u[:, :rank] * s[:rank]


def smooth_random_fields(mesh: Mesh, count: int, *, seed=0, n_fields: int = _SMOOTH_FIELDS) -> np.ndarray:
    """Seeded smooth random scalar fields on the mesh at the scale ``count`` markers resolve.

    White noise filtered twice by the graph heat operator ``(I + t L_g)^-1`` (combinatorial
    Laplacian of the edge graph) with ``t = N / count``: smooth over about the number of
    edge hops between ``count`` evenly spread markers. Smoothness is measured in vertices,
    not in area, so regions the mesh models densely (where faces move: lips, eyelids) get
    markers in proportion, as the per-vertex RMS weighs them. On ICT (11,248 vertices,
    m = 60 and 268) the area-based cotangent version planned layouts 6 % and 36 % worse
    than the mean random layout, this one 35 % and 33 % better; t from N/(4 count) to
    4 N/count changed the error by under 5 % (docs/planning.md).

    Parameters
    ----------
    mesh : Mesh
    count : int
    seed : int
    n_fields : int

    Returns
    -------
    (N, n_fields) float64 array, each column of unit RMS

    Examples
    --------
    >>> from facedrive.datasets import load_face_model
    >>> fields = smooth_random_fields(load_face_model().mesh(), 60, seed=0, n_fields=4)
    >>> fields.shape
    (11248, 4)
    """
    from .mesh import edges
    from .factor import Factor

    count = positive_int(count, "count")
    n_fields = positive_int(n_fields, "n_fields")
    n = mesh.n_vertices
    pairs = edges(mesh.faces)
    adjacency = sp.csr_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
    adjacency = ((adjacency + adjacency.T) > 0).astype(np.float64)
    graph_laplacian = sp.diags(np.asarray(adjacency.sum(axis=1)).ravel()) - adjacency
    heat = Factor(sp.identity(n, format="csr") + (n / count) * graph_laplacian)
    noise = np.random.default_rng(non_negative_int(seed, "seed")).standard_normal((n, n_fields))
    fields = heat.solve(heat.solve(noise))
    fields -= fields.mean(axis=0)  # a rigid shift is no information about where markers go
    return fields / np.sqrt(np.mean(fields**2, axis=0))


def planning_error(driver, mesh: Mesh, markers, fields: np.ndarray) -> float:
    """RMS driven error of scalar displacement fields (N, C), each used as x, y and z in turn.

    Parameters
    ----------
    driver : object with ``drive``, set up on ``mesh`` and ``markers``
    mesh : Mesh
    markers : (m,) int array
    fields : (N, C) array

    Returns
    -------
    float
        ``sqrt(sum ||driven - field||^2 / (N C))``.

    Examples
    --------
    >>> import numpy as np, facedrive as fd
    >>> from facedrive.datasets import load_face_model
    >>> model = load_face_model()
    >>> markers = np.arange(0, 11248, 100)
    >>> drv = fd.FaceDriver(model.mesh(), markers)
    >>> planning_error(drv, model.mesh(), markers, np.ones((11248, 3))) < 1e-9
    True
    """
    markers = np.asarray(markers)
    n, c = fields.shape
    groups = -(-c // 3)
    padded = np.zeros((n, groups * 3))
    padded[:, :c] = fields
    disp = padded.reshape(n, groups, 3).transpose(1, 0, 2)  # (G, N, 3): three fields a frame
    driven = driver.drive(mesh.vertices[markers] + disp[:, markers]) - mesh.vertices
    return float(np.sqrt(np.sum((driven - disp) ** 2) / (n * c)))


# ----------------------------------------------------------------------------- systems


def _cotangent_operators(mesh: Mesh) -> tuple[sp.csr_matrix, sp.csr_matrix]:
    """Positive semi-definite cotangent Laplacian and Voronoi mass matrix (libigl)."""
    import igl

    v = np.ascontiguousarray(mesh.vertices, dtype=np.float64)
    f = np.ascontiguousarray(mesh.triangles(), dtype=np.int64)
    laplacian = -sp.csr_matrix(igl.cotmatrix(v, f))
    mass = sp.csr_matrix(igl.massmatrix(v, f, igl.MASSMATRIX_TYPE_VORONOI))
    return laplacian, mass


def _system(driver: str, mesh: Mesh, params: dict) -> tuple[sp.csr_matrix, float]:
    """The driver's quadratic form Q and label weight beta: it solves ``(Q + beta S) x = beta S d``."""
    if driver == "biharmonic":
        laplacian, mass = _cotangent_operators(mesh)
        inverse_mass = sp.diags(1.0 / mass.diagonal())
        Q = sp.csr_matrix(laplacian @ inverse_mass @ laplacian)
        return Q, _HARD_PENALTY * float(np.mean(Q.diagonal()))
    # the alignment matrix exactly as the driver builds it (a few spread markers make it solvable)
    probe = _farthest_point_plan(mesh.vertices, np.zeros(0, np.int64), np.ones(mesh.n_vertices, bool), 8)
    drv = make_driver(driver, mesh, probe, operator=False, unlabelled="keep", **params)
    beta = drv.beta
    if np.isinf(beta):
        beta = _HARD_PENALTY * float(np.mean(drv.L.diagonal()))
    return sp.csr_matrix(drv.L), float(beta)


def _farthest_point_plan(vertices, keep, allowed, count) -> np.ndarray:
    from .datasets.sampling import farthest_point_sample

    candidates = np.flatnonzero(allowed)
    seeds = keep if len(keep) else candidates[:1]
    rest = farthest_point_sample(vertices, candidates, seeds, count - len(seeds))
    return np.concatenate([seeds, rest]).astype(np.int64)


# ----------------------------------------------------------------------------- greedy


class _Residuals:
    """The driven residual of the fields under the current marker set, kept exact by rank-one updates.

    ``A = Q + beta S`` for the chosen set; ``A^-1 = A_0^-1 - sum_t c_t z_t z_t^T`` since the
    last factorisation (Sherman-Morrison terms: c > 0 adds a marker, c < 0 removes one).
    The residual ``r = A^-1 (Q d)`` and ``A^-1 r`` follow each term; the factor is rebuilt
    after ``_REFACTOR_EVERY`` terms.
    """

    def __init__(self, Q, beta, fields, chosen):
        n = Q.shape[0]
        ridge = _RIDGE * float(np.mean(np.abs(Q.diagonal())))
        self.system = sp.csr_matrix(Q + ridge * sp.identity(n))
        self.source = self.system @ fields  # (Q + ridge) d: the residual is A^-1 of it
        self.beta, self.n = beta, n
        self.chosen = list(chosen)
        self._refactor()

    def _refactor(self):
        from .factor import Factor

        selector = sp.csr_matrix((np.full(len(self.chosen), self.beta), (self.chosen, self.chosen)),
                                 shape=(self.n, self.n))
        self.factor = Factor(self.system + selector)
        self.residual = self.factor.solve(self.source)  # (N, C)
        self.smoothed = self.factor.solve(self.residual)  # A^-1 r: its rows give every vertex's linear gain
        self.updates, self.weights = [], []

    def _inverse(self, B):
        """A^-1 B for the current set, from the factor and the rank-one terms."""
        out = self.factor.solve(B)
        if self.updates:
            z = np.stack(self.updates, axis=1)
            out -= z @ (np.asarray(self.weights)[:, None] * (z.T @ B))
        return out

    def columns(self, rows):
        """Columns ``rows`` of A^-1: the rank-one terms need only the rows of z (z^T e_j = z_j), not a product."""
        unit = np.zeros((self.n, len(rows)))
        unit[rows, np.arange(len(rows))] = 1.0
        out = self.factor.solve(unit)
        if self.updates:
            z = np.stack(self.updates, axis=1)
            out -= z @ (np.asarray(self.weights)[:, None] * z[rows].T)
        return out

    def error(self) -> float:
        return float(np.sum(self.residual**2))

    def best_addition(self, free, shortlist, must=None):
        """(vertex, its column, its c, exact gain) of the best free vertex on the shortlist."""
        linear = np.where(free, np.einsum("nc,nc->n", self.smoothed, self.residual), -np.inf)
        size = np.where(free, np.einsum("nc,nc->n", self.residual, self.residual), -np.inf)
        half = max(1, shortlist // 2)
        parts = [np.argpartition(-linear, shortlist - 1)[:shortlist], np.argpartition(-size, half - 1)[:half]]
        if must is not None:
            parts.append(np.array([must]))
        rows = np.unique(np.concatenate(parts))
        rows = rows[free[rows]]
        cols = self.columns(rows)
        g_jj = cols[rows, np.arange(len(rows))]
        c = self.beta / (1.0 + self.beta * g_jj)
        h = cols.T @ self.residual  # (s, C): g_j^T r
        r_rows = self.residual[rows]
        gain = 2 * c * np.einsum("sc,sc->s", h, r_rows) - c**2 * np.sum(cols**2, axis=0) * np.sum(r_rows**2, 1)
        best = int(np.argmax(gain))
        return int(rows[best]), cols[:, best].copy(), float(c[best]), float(gain[best])

    def add(self, j, z, c):
        self._rank_one(j, z, c)
        self.chosen.append(j)
        self._maybe_refactor()

    def remove(self, j):
        z = self.columns(np.array([j]))[:, 0]
        self._rank_one(j, z, -self.beta / (1.0 - self.beta * z[j]))
        self.chosen.remove(j)
        self._maybe_refactor()

    def _rank_one(self, j, z, c):
        # A'^-1 = A^-1 - c z z^T, r' = r - c z r_j^T, and A'^-1 r' expanded
        rj, hj = self.residual[j].copy(), z @ self.residual
        w = self._inverse(z[:, None])[:, 0]
        self.smoothed += -c * np.outer(w, rj) - c * np.outer(z, hj) + c**2 * float(z @ z) * np.outer(z, rj)
        self.residual -= c * np.outer(z, rj)
        self.updates.append(z)
        self.weights.append(c)

    def _maybe_refactor(self):
        if len(self.updates) >= _REFACTOR_EVERY:
            self._refactor()


def _greedy(Q: sp.csr_matrix, beta: float, fields: np.ndarray, keep: np.ndarray, allowed: np.ndarray,
            count: int, progress=None, swap_passes: int = 0) -> np.ndarray:
    """Greedy picks by exact rank-one gains (module docstring), then optional exchange passes.

    An exchange pass takes each planned marker out in turn and puts back the best vertex,
    which may be the same one, so the error never rises.
    """
    chosen = list(keep)
    free = allowed.copy()
    if not chosen:  # start where the fields move most
        first = int(np.argmax(np.where(free, np.sum(fields**2, axis=1), -np.inf)))
        chosen.append(first)
        free[first] = False
    state = _Residuals(Q, beta, fields, chosen)
    shortlist = min(_SHORTLIST, int(free.sum()))
    while len(state.chosen) < count:
        j, z, c, _ = state.best_addition(free, shortlist)
        state.add(j, z, c)
        free[j] = False
        if progress is not None:
            progress(len(state.chosen), count)
    for _ in range(swap_passes):
        moved = 0
        for j in list(state.chosen[len(keep):]):
            state.remove(j)
            free[j] = True
            i, z, c, _ = state.best_addition(free, shortlist, must=j)
            state.add(i, z, c)
            free[i] = False
            moved += i != j
        if not moved:
            break
    return np.asarray(state.chosen, dtype=np.int64)  # keep is never taken out, so it stays first
