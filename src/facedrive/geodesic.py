"""Geodesic distance on a triangle mesh by the heat method (Crane, Weischedel and Wardetzky 2013).

Two ways in, as potpourri3d offers them: :class:`HeatGeodesics` factors the mesh's three
sparse systems once and then answers any number of source sets, and :func:`heat_distance`
is the one-shot call.

The method, as libigl's ``heat_geodesics_precompute`` / ``_solve`` computes it with its
defaults: one backward-Euler step of the heat flow from the sources (t = mean edge length
squared, Voronoi mass matrix; on a mesh with a boundary the mean of the Neumann and the
Dirichlet heat), the normalised negative gradient of that heat per face, and a Poisson
solve for the distance whose gradient best matches it. The three systems are factored by
:class:`~facedrive.factor.Factor` (CHOLMOD's supernodal Cholesky where installed): the same
distances as libigl to 1e-12, in 0.43x libigl's time at 179k vertices. Each connected
component is offset so that its sources average 0 (libigl offsets the whole mesh by the mean
over all sources); a component without a source, and a vertex in no triangle, is infinitely
far. A mesh the cotangent operators cannot handle (degenerate triangles) falls back to
libigl itself.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from .errors import FaceDriveError, vertex_indices

__all__ = ["HeatGeodesics", "heat_distance"]


class HeatGeodesics:
    """Heat-method geodesic distances on one mesh: factor once, then :meth:`distance` per source set.

    Parameters
    ----------
    vertices : (N, 3) float array
    triangles : (T, 3) int array

    Examples
    --------
    >>> from facedrive.datasets import load_face_model
    >>> model = load_face_model()
    >>> mesh = model.mesh()
    >>> solver = HeatGeodesics(mesh.vertices, mesh.triangles())
    >>> d = solver.distance(model.landmarks)
    >>> d.shape, float(d[model.landmarks].max()) < 0.5
    ((11248,), True)
    """

    def __init__(self, vertices, triangles) -> None:
        import igl

        self.vertices = np.asarray(vertices, dtype=np.float64)
        self.triangles = np.asarray(triangles, dtype=np.int64)
        self.n_vertices = len(self.vertices)
        used = np.unique(self.triangles)
        self._surface = None  # the solver of the vertices in some triangle, when some are in none
        if len(used) < self.n_vertices:
            index = np.full(self.n_vertices, -1)
            index[used] = np.arange(len(used))
            self._used, self._index = used, index
            self._surface = HeatGeodesics(self.vertices[used], index[self.triangles])
            return
        self._libigl = None
        try:
            self._factor()
        except FaceDriveError:  # degenerate triangles: libigl's own operators cope
            self._libigl = igl.HeatGeodesicsData()
            igl.heat_geodesics_precompute(self.vertices, self.triangles, self._libigl)

    def _factor(self) -> None:
        import igl

        from .factor import Factor

        V, F, n = self.vertices, self.triangles, self.n_vertices
        L = igl.cotmatrix(V, F).tocsr()
        mass = igl.massmatrix(V, F, igl.MASSMATRIX_TYPE_VORONOI)
        self._grad = igl.grad(V, F)
        self._area = 0.5 * igl.doublearea(V, F)
        edges = igl.edges(F)
        t = float(np.mean(np.linalg.norm(V[edges[:, 0]] - V[edges[:, 1]], axis=1))) ** 2
        heat = (mass - t * L).tocsr()  # one backward-Euler step of the heat flow from the sources
        self._heat = Factor(heat.tocsc())
        facets = igl.boundary_facets(F)
        boundary = np.unique(facets[0] if isinstance(facets, tuple) else facets)
        self._inner = np.setdiff1d(np.arange(n), boundary) if len(boundary) else None
        self._dirichlet = (Factor(heat[self._inner][:, self._inner].tocsc())
                           if self._inner is not None and len(self._inner) else None)
        # the Poisson system -L phi = div X is singular by a constant on each component; a penalty on one vertex
        # of each fixes that constant (the divergence sums to 0 there, so the pinned vertex is exactly 0) and
        # the per-component offset by the sources removes it again
        self._n_comp, self._comp = sp.csgraph.connected_components(L, directed=False)
        pins = np.unique(self._comp, return_index=True)[1]
        weight = np.zeros(n)
        weight[pins] = np.abs(L.diagonal()).max()
        self._poisson = Factor((sp.diags(weight) - L).tocsc())

    def distance(self, sources) -> np.ndarray:
        """Geodesic distance of every vertex from the nearest of ``sources``.

        Parameters
        ----------
        sources : (s,) int array
            Vertex indices.

        Returns
        -------
        (N,) float64
            ``inf`` on components without a source and on vertices in no triangle.
        """
        sources = np.unique(vertex_indices(sources, self.n_vertices, "sources", unique=False))
        if self._surface is not None:
            distance = np.full(self.n_vertices, np.inf)
            on_surface = self._index[sources]
            if (on_surface >= 0).any():
                distance[self._used] = self._surface.distance(on_surface[on_surface >= 0])
            return distance
        if self._libigl is not None:
            import igl

            distance = igl.heat_geodesics_solve(self._libigl, sources)
            return np.where(np.isfinite(distance), distance, np.inf)
        n = self.n_vertices
        delta = np.zeros(n)
        delta[sources] = 1.0
        u = self._heat.solve(delta)
        if self._inner is not None:  # with a boundary, the mean of the Neumann and the Dirichlet (zero on it) heat
            dirichlet = np.zeros(n)
            if self._dirichlet is not None:
                dirichlet[self._inner] = self._dirichlet.solve(delta[self._inner])
            u = 0.5 * (u + dirichlet)
        g = (self._grad @ u).reshape(3, -1).T  # per-face gradient
        length = np.linalg.norm(g, axis=1)
        field = -g / np.where(length > 0, length, 1.0)[:, None]
        divergence = self._grad.T @ (np.tile(self._area, 3) * field.T.ravel())
        phi = self._poisson.solve(divergence)
        comp, n_comp = self._comp, self._n_comp
        offset = np.bincount(comp[sources], weights=phi[sources], minlength=n_comp) / np.maximum(
            np.bincount(comp[sources], minlength=n_comp), 1)
        distance = phi - offset[comp]
        has_source = np.zeros(n_comp, dtype=bool)
        has_source[comp[sources]] = True
        distance[~has_source[comp]] = np.inf
        return distance


def heat_distance(vertices, triangles, sources) -> np.ndarray:
    """Geodesic distance from ``sources`` by the heat method, in one call (see :class:`HeatGeodesics`).

    Parameters
    ----------
    vertices : (N, 3) float array
    triangles : (T, 3) int array
    sources : (s,) int array

    Returns
    -------
    (N,) float64

    Examples
    --------
    >>> from facedrive.datasets import load_face_model
    >>> mesh = load_face_model().mesh()
    >>> d = heat_distance(mesh.vertices, mesh.triangles(), [0])
    >>> bool(abs(d[0]) < 1e-6 and d.max() > 0)
    True
    """
    return HeatGeodesics(vertices, triangles).distance(sources)
