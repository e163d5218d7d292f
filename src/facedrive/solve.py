"""Stage 5: the semi-supervised solve (method.md, eq. 16-20), factored once, driven many times.

    min_X  trace(X L X^T) + beta ||X_l - Y||_F^2                              (eq. 16)
    (L + beta S) X^T = beta S Y_full^T                                         (eq. 19-20)

The matrix ``L + beta S`` depends on the mesh, the feature vertices and beta only, never on
the motion data, so :class:`FaceDriver` builds and factors it once (like libigl's
``arap_precomputation``) and every frame is then cheap (``arap_solve``): two triangular
solves, or, when it fits a memory budget, one product with the precomputed N x m operator
``K = beta (L + beta S)^-1 S_l``. A whole batch of frames is one matrix product.

Formulations
    ``"absolute"`` solves eq. 19-20 as written. ``"displacement"`` solves the same system
    for ``D = X - X_s`` with labels ``Y - X_s,l``: where ``L X_s != 0`` (LLE, LTSA with
    d < 3) the absolute form pulls unlabelled regions toward L's null space and loses the
    source's own shape; the displacement form keeps it.
Hard constraints
    ``beta=inf`` pins the feature vertices: their rows are eliminated and the free
    vertices solve ``L_uu X_u = -L_ul Y``.
Missing markers
    A frame whose markers are partly missing (NaN) is the solve of the same system with
    those labels removed, a rank-|M| change of the factored matrix. Instead of
    refactoring, the missing labels are replaced by the values for which the full
    system gives the same answer (a Woodbury / Schur-complement identity on m x m blocks
    computed once), then the frame goes through the ordinary path. The small |M| x |M|
    systems of all frames missing the same number of markers are solved in one batch.
"""

from __future__ import annotations

import math

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from .alignment import METHODS, alignment_matrix
from .errors import FaceDriveError, vertex_indices
from .mesh import Mesh, as_mesh
from .patches import PATCH_KINDS, Patches, as_patches, patches as make_patches

__all__ = ["FaceDriver", "rms", "validate_markers", "FORMULATIONS"]

FORMULATIONS = ("absolute", "displacement")
_IMPUTATION_CHUNK = 2_000_000  # entries of the per-frame gain matrices held at once
_GAIN_LIMIT = 1e8  # an imputation gain this large means the reduced system is singular
_SINGULAR = (
    "the driving system L + beta S is not positive definite: the feature vertices do not pin every motion the "
    "patches leave free (for example LTSA with dim=3 on patches of 4 or 5 vertices, such as one-ring patches "
    "of a quad mesh); use larger patches, a smaller dim, or more feature vertices"
)
_SOLVE_CHUNK_COLUMNS = 768  # right-hand sides per triangular solve, bounds temporary memory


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
    a = np.asarray(X, dtype=np.float64)
    b = np.asarray(truth, dtype=np.float64)
    if a.shape != b.shape or a.shape[-1] != 3:
        raise FaceDriveError(f"rms: shapes must match and end in 3, got {a.shape} and {b.shape}")
    n = a.size // 3
    return float(np.sqrt(np.sum((a - b) ** 2) / n))


def validate_markers(markers, n_vertices: int, *, name: str = "markers") -> np.ndarray:
    """Check feature-vertex indices: integers, in range, unique, at least one.

    Parameters
    ----------
    markers : (m,) array-like of int
    n_vertices : int

    Returns
    -------
    (m,) int64 array
    """
    return vertex_indices(markers, n_vertices, name)


class _Factor:
    """A sparse SPD factorisation with a multi-right-hand-side solve.

    CHOLMOD-free: ``cholespy`` (a supernodal Cholesky that installs as a wheel) where
    available, else scipy's SuperLU.
    """

    def __init__(self, A: sp.spmatrix, solver: str = "auto"):
        A = sp.csr_matrix(A)
        self.n = A.shape[0]
        self.backend = None
        if solver in ("auto", "cholespy"):
            try:
                import cholespy
            except ImportError:
                if solver == "cholespy":
                    raise FaceDriveError("solver: 'cholespy' is not installed (pip install cholespy)") from None
            else:
                coo = A.tocoo()
                try:
                    self._chol = cholespy.CholeskySolverD(
                        self.n, coo.row.astype(np.int32), coo.col.astype(np.int32), coo.data.astype(np.float64),
                        cholespy.MatrixType.COO,
                    )
                except ValueError as exc:  # cholespy's word for a matrix that is not positive definite
                    raise FaceDriveError(_SINGULAR + f" ({exc})") from None
                self.backend = "cholespy"
        if self.backend is None:
            if solver not in ("auto", "scipy", "cholespy"):
                raise FaceDriveError(f"solver: unknown '{solver}'; choose auto, cholespy or scipy")
            try:
                self._lu = spla.splu(A.tocsc(), permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0,
                                     options={"SymmetricMode": True})
            except RuntimeError as exc:
                raise FaceDriveError(_SINGULAR + f" ({exc})") from None
            self.backend = "scipy"

    def solve(self, B: np.ndarray) -> np.ndarray:
        """Solve ``A X = B`` for B of shape (n,) or (n, r)."""
        B = np.ascontiguousarray(B, dtype=np.float64)
        if self.backend == "scipy":
            return self._lu.solve(B)
        out = np.empty_like(B)
        if B.ndim == 1:
            self._chol.solve(B, out)
            return out
        for s in range(0, B.shape[1], _SOLVE_CHUNK_COLUMNS):
            b = np.ascontiguousarray(B[:, s : s + _SOLVE_CHUNK_COLUMNS])
            x = np.empty_like(b)
            self._chol.solve(b, x)
            out[:, s : s + _SOLVE_CHUNK_COLUMNS] = x
        return out


class FaceDriver:
    """Drive a neutral face from the new positions of its feature vertices (SSLPA).

    Set-up (patches, alignment matrix, factorisation, optional operator) happens once in
    the constructor; :meth:`drive` then maps motion data to meshes without refactoring.

    Parameters
    ----------
    mesh : Mesh or (N, 3) array
        The neutral source face X_s; an array needs ``faces``.
    markers : (m,) int array
        Feature-vertex indices (the labelled vertices), in the order of the motion data.
    faces : (F, K) int array, optional
        Polygons, when ``mesh`` is a vertex array.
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
        Bytes the operator may take (default 512 MB).
    dtype : {"float64", "float32"}
        Precision of the operator product; float32 halves its memory and time, with
        errors of about 1e-7 relative to the face's size.
    solver : {"auto", "cholespy", "scipy"}
        Sparse factorisation backend.
    anchors : (a,) int array, optional
        Vertices held at their source positions: labels that are not in the motion data.
        Useful where no marker reaches but nothing should move (the back of the head, the
        neck of a stabilised take), which SSLPA would otherwise extrapolate into.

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

    def __init__(self, mesh, markers, *, faces=None, method: str = "ltsa", dim: int = 2, beta: float = 10.0,
                 patches="face-ring", k: int = 2, reg: float = 1e-3, formulation: str = "displacement",
                 unlabelled: str = "error", operator="auto", memory_budget: float = 512e6,
                 dtype="float64", solver: str = "auto", anchors=None):
        self.mesh: Mesh = as_mesh(mesh, faces, name="mesh")
        x_s = self.mesh.vertices
        n = x_s.shape[0]
        self.markers = validate_markers(markers, n)
        if anchors is None:
            self.anchors = np.zeros(0, dtype=np.int64)
        else:
            self.anchors = validate_markers(anchors, n, name="anchors")
            both = np.intersect1d(self.markers, self.anchors)
            if len(both):
                raise FaceDriveError(f"anchors: vertex {int(both[0])} is also a marker; a vertex is one or the other")
        # anchors are labels whose value is always their source position
        self._labels = np.concatenate([self.markers, self.anchors])
        if method not in METHODS:
            raise FaceDriveError(f"method: unknown '{method}'; choose one of {', '.join(METHODS)}")
        if formulation not in FORMULATIONS:
            raise FaceDriveError(f"formulation: unknown '{formulation}'; choose one of {', '.join(FORMULATIONS)}")
        if unlabelled not in ("error", "keep"):
            raise FaceDriveError(f"unlabelled: expected 'error' or 'keep', got {unlabelled!r}")
        try:
            beta = float(beta)
        except (TypeError, ValueError):
            raise FaceDriveError(f"beta: expected a positive number or inf, got {beta!r}") from None
        if not beta > 0:
            raise FaceDriveError(f"beta: must be positive (or inf for hard constraints), got {beta}")
        self.dtype = np.dtype(dtype)
        if self.dtype not in (np.float32, np.float64):
            raise FaceDriveError(f"dtype: expected float32 or float64, got {dtype!r}")
        self.method, self.dim, self.beta, self.formulation = method, dim, beta, formulation
        self.hard = math.isinf(beta)

        if isinstance(patches, str):
            if patches not in PATCH_KINDS:
                raise FaceDriveError(f"patches: unknown kind '{patches}'; choose one of {', '.join(PATCH_KINDS)}")
            self.patches: Patches = make_patches(self.mesh, patches, k=k)
        else:
            self.patches = as_patches(patches, n)
        self.L = alignment_matrix(x_s, self.patches, method, dim=dim, reg=reg)

        self._choose_active_vertices(unlabelled)
        self._factor_system(solver)
        self._offset = x_s[self._labels] if formulation == "displacement" else np.zeros((len(self._labels), 3))
        base = np.zeros_like(x_s)
        if formulation == "displacement":
            base[:] = x_s
        base[~self._active] = x_s[~self._active]  # components left unchanged
        self._base = base
        bytes_needed = n * (len(self._labels) + 3) * self.dtype.itemsize
        if operator == "auto":
            operator = bytes_needed <= memory_budget
        self._K = self._build_operator() if operator else None
        self._blocks = None

    # ------------------------------------------------------------------ set-up

    def _choose_active_vertices(self, unlabelled: str) -> None:
        graph = self.L.copy()
        graph.data = np.ones_like(graph.data)
        n_comp, comp = sp.csgraph.connected_components(graph, directed=False)
        labelled = np.zeros(n_comp, dtype=bool)
        labelled[comp[self._labels]] = True
        if not labelled.all():
            missing = np.flatnonzero(~labelled)
            sizes = np.bincount(comp, minlength=n_comp)
            if unlabelled == "error":
                c = int(missing[0])
                first = int(np.flatnonzero(comp == c)[0])
                raise FaceDriveError(
                    f"markers: connected component {c} ({int(sizes[c])} vertices, first vertex {first}) holds no "
                    f"feature vertex, so the system is singular there"
                    + (f" ({len(missing)} such components)" if len(missing) > 1 else "")
                    + "; add a marker on it or pass unlabelled='keep' (--keep-unlabelled) to leave it unchanged"
                )
        self._active = labelled[comp]
        if self.method == "ltsa" and self.dim == 3:
            # with d = 3 every affine map is free: each component needs 4 non-coplanar labels
            for c in np.unique(comp[self._labels]):
                pts = self.mesh.vertices[self._labels[comp[self._labels] == c]]
                if len(pts) < 4 or np.linalg.matrix_rank(pts[1:] - pts[0], tol=1e-9 * max(np.ptp(pts), 1e-300)) < 3:
                    raise FaceDriveError(
                        f"markers: LTSA with dim=3 leaves affine motion free, so component {int(c)} needs at least "
                        f"4 non-coplanar feature vertices (it has {len(pts)})"
                    )

    def _factor_system(self, solver: str) -> None:
        n = self.mesh.n_vertices
        active = np.flatnonzero(self._active)
        is_label = np.zeros(n, dtype=bool)
        is_label[self._labels] = True
        L = self.L
        if self.hard:
            unknown = active[~is_label[active]]
            self._unknown = unknown
            self._L_ul = L[unknown][:, self._labels]  # (u, m), columns in marker order
            A = L[unknown][:, unknown]
        else:
            self._unknown = active
            sel = sp.csr_matrix((np.full(len(self._labels), self.beta), (self._labels, self._labels)), shape=(n, n))
            A = (L + sel)[active][:, active]
        self._position_in_system = np.full(n, -1, dtype=np.int64)
        self._position_in_system[self._unknown] = np.arange(len(self._unknown))
        self._factor = _Factor(A, solver) if len(self._unknown) else None
        self.solver = self._factor.backend if self._factor else "none"

    def _label_columns(self, cols: np.ndarray) -> np.ndarray:
        """Columns ``cols`` of the operator, shape (N, len(cols)), by triangular solves."""
        n = self.mesh.n_vertices
        out = np.zeros((n, len(cols)))
        if self.hard:
            out[self._labels[cols], np.arange(len(cols))] = 1.0
            if self._factor is not None:
                rhs = -self._L_ul[:, cols].toarray()
                out[self._unknown] = self._factor.solve(rhs)
        else:
            rhs = np.zeros((len(self._unknown), len(cols)))
            rhs[self._position_in_system[self._labels[cols]], np.arange(len(cols))] = self.beta
            out[self._unknown] = self._factor.solve(rhs)
        return out

    def _build_operator(self) -> np.ndarray:
        # [K | base]: one matrix product with [Y; e_c] then gives K Y + base in one go
        K = self._label_columns(np.arange(len(self._labels)))
        return np.ascontiguousarray(np.concatenate([K, self._base], axis=1).T, dtype=self.dtype)  # (m+3, N)

    # ------------------------------------------------------------------ properties

    @property
    def n_markers(self) -> int:
        """Number of markers: the rows of :meth:`drive`'s positions (anchors not counted)."""
        return len(self.markers)

    @property
    def _n_labels(self) -> int:
        return len(self._labels)

    @property
    def has_operator(self) -> bool:
        """Whether frames go through the precomputed N x m operator."""
        return self._K is not None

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
        if self._K is not None:
            K_all = self._K[: self._n_labels].T.astype(np.float64)
            base = self._K[self._n_labels :].T.astype(np.float64)
        else:
            K_all = self._label_columns(np.arange(self._n_labels))
            base = self._base
        m = self.n_markers
        z_fixed = self._anchor_values()  # (a, 3)
        b = base - K_all[:, :m] @ self._offset[:m] + K_all[:, m:] @ z_fixed
        return K_all[:, :m], b

    def _anchor_values(self) -> np.ndarray:
        """Label values of the anchors in the formulation's coordinates (0 as displacements)."""
        m = self.n_markers
        return self.mesh.vertices[self.anchors] - self._offset[m:]

    # ------------------------------------------------------------------ driving

    def drive(self, positions, *, missing: str = "error", out: np.ndarray | None = None) -> np.ndarray:
        """Drive the source face with new feature-vertex positions.

        Parameters
        ----------
        positions : (m, 3) or (F, m, 3) array
            New positions of the feature vertices, in the order of ``markers``.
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
        """
        y = np.asarray(positions, dtype=np.float64)
        single = y.ndim == 2
        if single:
            y = y[None]
        m = self.n_markers
        if y.ndim != 3 or y.shape[1:] != (m, 3):
            raise FaceDriveError(
                f"positions: expected shape ({m}, 3) or (F, {m}, 3) for the {m} markers, got {np.shape(positions)}"
            )
        if missing not in ("error", "solve"):
            raise FaceDriveError(f"missing: expected 'error' or 'solve', got {missing!r}")
        z = y - self._offset[None, :m]
        if len(self.anchors):
            z = np.concatenate([z, np.broadcast_to(self._anchor_values(), (len(z), len(self.anchors), 3))], axis=1)
        finite = np.isfinite(z)
        if not finite.all():
            if missing == "error" or np.isinf(y).any():
                f, j, _ = np.argwhere(~finite)[0]
                raise FaceDriveError(
                    f"positions: non-finite value for marker {int(j)} (vertex {int(self._labels[j])})"
                    + (f" in frame {int(f)}" if not single else "")
                )
            z = self._impute_missing(z, (~finite).any(axis=2))
        if out is not None and (single or out.shape != (len(z), self.mesh.n_vertices, 3)):
            raise FaceDriveError(f"out: expected shape ({len(z)}, {self.mesh.n_vertices}, 3) for a batch, got "
                                 f"{getattr(out, 'shape', None)}")
        result = self._apply(z, out)
        return result[0] if single else result

    def _apply(self, z: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """X = base + K z for label values z (F, m, 3) in the formulation's coordinates."""
        f, m, _ = z.shape
        n = self.mesh.n_vertices
        if self._K is not None:
            # rows (frame, coordinate); columns: the m labels, then 3 unit columns selecting base
            lhs = np.zeros((f, 3, m + 3), dtype=self.dtype)
            lhs[:, :, :m] = z.transpose(0, 2, 1)
            lhs[:, [0, 1, 2], [m, m + 1, m + 2]] = 1.0
            block = None
            if out is not None:
                candidate = out.transpose(0, 2, 1)
                if candidate.flags.c_contiguous and candidate.dtype == self.dtype:
                    block = candidate.reshape(f * 3, n)
            product = np.matmul(lhs.reshape(f * 3, m + 3), self._K, out=block)  # (3F, N): the one big product
            result = product.reshape(f, 3, n).transpose(0, 2, 1)
            if out is not None and block is None:
                out[...] = result
                return out
            return result
        result = np.empty((f, n, 3))
        result[:] = self._base
        cols = z.transpose(1, 0, 2).reshape(m, f * 3)  # label values, one column per (frame, coordinate)
        if self._factor is not None:
            if self.hard:
                sol = self._factor.solve(-(self._L_ul @ cols))
            else:
                rhs = np.zeros((len(self._unknown), f * 3))
                rhs[self._position_in_system[self._labels]] = self.beta * cols
                sol = self._factor.solve(rhs)
            result[:, self._unknown] += sol.reshape(len(self._unknown), f, 3).transpose(1, 0, 2)
        if self.hard:
            result[:, self._labels] = self._base[self._labels] + z
        if out is not None:
            out[...] = result
            return out
        return result

    def _impute_missing(self, z: np.ndarray, gone: np.ndarray) -> np.ndarray:
        """Replace missing label values by those that make the full system solve the reduced one.

        Frames are grouped by how many markers they miss; each group's small systems are
        solved in one batched call, so there is no Python loop over frames or patterns.
        """
        z = np.where(gone[..., None], 0.0, z)
        all_gone = gone[:, : self.n_markers].all(axis=1)
        if all_gone.any():
            raise FaceDriveError(f"positions: every marker is missing in frame {int(np.flatnonzero(all_gone)[0])}")
        n_missing = gone.sum(axis=1)
        n_labels = self._n_labels
        for k in np.unique(n_missing[n_missing > 0]):
            frames = np.flatnonzero(n_missing == k)
            step = max(1, int(_IMPUTATION_CHUNK // (k * n_labels)))  # bounds the (F, k, m) gains in memory
            for s in range(0, len(frames), step):
                chunk = frames[s : s + step]
                miss = np.nonzero(gone[chunk])[1].reshape(len(chunk), k)  # (F_c, k), sorted per frame
                gain = self._imputation_gains(miss, chunk)  # (F_c, k, m)
                z[chunk[:, None], miss] = np.einsum("fkl,flc->fkc", gain, z[chunk])
        return z

    def _label_blocks(self) -> tuple[np.ndarray, np.ndarray]:
        """The m x m blocks every missing-marker pattern is solved from (computed once).

        Soft labels: ``K_ll``, the operator's rows at the feature vertices. Hard labels: ``L_ll`` and ``L_lu K_u``, the coupling
        of the labels to the free vertices through the factored block.
        """
        if self._blocks is None:
            if self._K is not None:
                k_marker_rows = self._K[: self._n_labels, self._labels].T.astype(np.float64)  # K[labels, :]
                k_unknown = self._K[: self._n_labels, self._unknown].T.astype(np.float64) if self.hard else None
            else:
                full = self._label_columns(np.arange(self._n_labels))
                k_marker_rows, k_unknown = full[self._labels], full[self._unknown]
            if self.hard:
                l_ll = self.L[self._labels][:, self._labels].toarray()
                coupling = np.asarray(self.L[self._labels][:, self._unknown] @ k_unknown)  # (m, m)
                self._blocks = (l_ll, coupling)
            else:
                self._blocks = (k_marker_rows, None)
        return self._blocks

    def _imputation_gains(self, miss: np.ndarray, frames: np.ndarray) -> np.ndarray:
        """Gains G with ``z_M = G z`` for each row of missing-label indices ``miss`` (P, k)."""
        first, second = self._label_blocks()
        p, k = miss.shape
        rows = np.arange(p)[:, None, None]
        if self.hard:
            # Schur complement once the missing feature vertices become unknowns:
            # (L_MM + L_Mu K_uM) z_M = -(L_Ml + L_Mu K_ul) z_l
            rhs = -(first[miss] + second[miss])  # (P, k, m)
            system = -rhs[rows, np.arange(k)[None, :, None], miss[:, None, :]]
        else:
            # Woodbury: the imputed labels equal their own driven positions, z_M = K_Ml z
            rhs = first[miss].copy()
            system = np.eye(k)[None] - rhs[rows, np.arange(k)[None, :, None], miss[:, None, :]]
        rhs[rows, np.arange(k)[None, :, None], miss[:, None, :]] = 0.0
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

    def __repr__(self) -> str:
        return (f"FaceDriver(N={self.mesh.n_vertices}, m={self.n_markers}, anchors={len(self.anchors)}, method={self.method!r}, dim={self.dim}, "
                f"beta={self.beta}, patches={self.patches.kind!r}, formulation={self.formulation!r}, "
                f"solver={self.solver!r}, operator={self.has_operator})")
