"""Edge-collapse decimation of a face model that keeps its landmarks, its openings and its moving parts.

How the decimation works
------------------------
*Half-edge collapses*: an edge ``(r, k)`` is collapsed by deleting vertex ``r`` and
re-attaching its triangles to ``k``, which keeps its original position. Every decimated
vertex is therefore one vertex of the full mesh, and the barycentric embedding of the
decimated mesh in the full one is a selection: the transfer matrix ``T`` of shape
``(n_low, 11248)`` has a single 1 per row, and ``low_shape = T @ full_shape`` carries the
neutral, all identity modes and all blendshapes over with no interpolation error.

The cost of a collapse is ``(edge length + quadric error) * importance``: the quadric
error (Garland and Heckbert 1997, area-weighted, with extra planes through the boundary
edges) keeps the shape, the edge length keeps triangles well shaped, and the importance
``1 + motion_gain * motion`` -- ``motion`` the RMS displacement of a vertex over the 53
expression blendshapes, scaled to [0, 1] -- keeps the mesh dense where the face moves
(lips, eyelids, brows, cheeks, jaw) and coarse on the skull and neck. A collapse is refused
if it would delete a Multi-PIE landmark (so all 68 landmarks survive at every resolution),
break manifoldness (link condition), flip or fold a triangle, leave a triangle much thinner
than before, move a boundary vertex off its boundary, or shrink a boundary loop (the mouth
opening, the two eye openings, the neck) below ``min_loop`` vertices. Collapses are applied
in rounds of vertex-disjoint edges that are cheapest in their neighbourhood, all vectorised.

Why not a library simplifier: on this mesh ``fast_simplification`` moves vertices off the
surface and leaves slivers (smallest angles of 1 to 3 degrees) or, with borders preserved,
keeps all 212 boundary vertices (a third of a 620-vertex face); ``igl.decimate`` collapses
to midpoints and shrinks each eye opening to 5 vertices at 620. Neither keeps landmarks.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from ..errors import FaceDriveError
from ..mesh import triangulate, vertex_normals
from .ict import FaceModel

__all__ = ["collapse_edges", "triangle_frames"]

def collapse_edges(model: FaceModel, targets, params: dict) -> list[tuple[np.ndarray, np.ndarray]]:
    """One sequence of half-edge collapses, read off at each target vertex count.

    Parameters
    ----------
    model : FaceModel
        The full face model (its expressions set where the mesh stays dense).
    targets : sequence of int
        Vertex counts to read off.
    params : dict
        ``motion_gain, geometry_weight, boundary_weight, min_loop, max_normal_turn_deg,
        min_angle_deg, batch_quantile`` (see the module docstring).

    Returns
    -------
    list of (kept (n,), faces (F, 3))
        In the order of ``targets``; a coarser result is a decimation of every finer one, so
        its vertices are a subset of theirs.
    """
    points = np.asarray(model.neutral, dtype=np.float64)
    tris = triangulate(model.faces)
    n = len(points)
    protected = np.zeros(n, dtype=bool)
    protected[model.landmarks] = True
    importance = 1.0 + params["motion_gain"] * _motion(model.expressions)

    quadric, quadric_weight = _initial_quadrics(points, tris, params["boundary_weight"])
    normals0 = vertex_normals(points, tris)
    alive = np.zeros(n, dtype=bool)
    alive[tris.ravel()] = True
    cos_turn = np.cos(np.radians(params["max_normal_turn_deg"]))
    min_angle = np.radians(params["min_angle_deg"])
    n_alive = int(alive.sum())
    snapshots: dict[int, tuple[np.ndarray, np.ndarray]] = {}
    for n_target in sorted(set(int(t) for t in targets), reverse=True):
        while n_alive > n_target:
            step = _collapse_round(points, tris, n, protected, importance, quadric, quadric_weight,
                                   normals0, cos_turn, min_angle, params, n_alive - n_target)
            if step is None:
                raise FaceDriveError(
                    f"decimation stopped at {n_alive} vertices, above the requested {n_target}: "
                    "no valid collapse is left (lower min_angle_deg or min_loop)"
                )
            r_sel, k_sel = step
            remap = np.arange(n)
            remap[r_sel] = k_sel
            tris = remap[tris]
            tris = tris[(tris[:, 0] != tris[:, 1]) & (tris[:, 1] != tris[:, 2]) & (tris[:, 0] != tris[:, 2])]
            quadric[k_sel] += quadric[r_sel]
            quadric_weight[k_sel] += quadric_weight[r_sel]
            alive[r_sel] = False
            n_alive -= len(r_sel)
        kept = np.flatnonzero(alive)
        inverse = np.full(n, -1, dtype=np.int64)
        inverse[kept] = np.arange(len(kept))
        snapshots[n_target] = (kept.astype(np.int64), inverse[tris])
    return [snapshots[int(t)] for t in targets]


def _collapse_round(points, tris, n, protected, importance, quadric, quadric_weight, normals0,
                    cos_turn, min_angle, params, need):
    """Vertex-disjoint collapses (deleted (c,), kept (c,)) to apply now, or None if none is valid."""
    edges, boundary_edge = _edges_with_multiplicity(tris, n)
    on_boundary = np.zeros(n, dtype=bool)
    on_boundary[edges[boundary_edge].ravel()] = True
    loop_size = _boundary_loop_sizes(edges[boundary_edge], n)
    adjacency = _adjacency(edges, n)
    common = np.asarray(adjacency[edges[:, 0]].multiply(adjacency[edges[:, 1]]).sum(axis=1)).ravel()

    # every edge in both directions: delete `r`, keep `k`
    n_edges = len(edges)
    e = np.concatenate([np.arange(n_edges), np.arange(n_edges)])
    r = np.concatenate([edges[:, 0], edges[:, 1]])
    k = np.concatenate([edges[:, 1], edges[:, 0]])
    is_bnd = boundary_edge[e]
    allowed = ~protected[r]
    # a boundary vertex may only slide along its own loop, never into the interior
    allowed &= np.where(is_bnd, loop_size[r] > params["min_loop"], ~on_boundary[r])
    allowed &= common[e] == np.where(is_bnd, 1, 2)  # link condition: the mesh stays manifold
    e, r, k = e[allowed], r[allowed], k[allowed]
    if len(e) == 0:
        return None
    cost = _collapse_cost(points, quadric, quadric_weight, importance, r, k, params["geometry_weight"])
    order = np.argsort(cost, kind="stable")
    quantile = params["batch_quantile"]
    while True:
        # only the cheapest candidates compete in a round; widen if none of them is valid
        n_try = max(1, int(np.ceil(quantile * len(order))))
        trial = order[:n_try]
        trial = trial[_collapse_is_valid(points, tris, n, r[trial], k[trial], normals0, cos_turn, min_angle)]
        if len(trial) or n_try == len(order):
            break
        quantile = min(1.0, quantile * 4)
    if len(trial) == 0:
        return None
    chosen = trial[_independent_collapses(edges, e[trial], n, need)]
    return r[chosen], k[chosen]


def _motion(expressions: np.ndarray) -> np.ndarray:
    """Per-vertex RMS displacement over the blendshapes, scaled to [0, 1] (95th percentile)."""
    e = np.asarray(expressions, dtype=np.float64)
    if e.shape[0] == 0:
        return np.zeros(e.shape[1])
    rms = np.sqrt((e**2).sum(axis=2).mean(axis=0))
    scale = np.percentile(rms, 95)
    return np.clip(rms / scale, 0.0, 1.0) if scale > 0 else np.zeros_like(rms)


def _edges_with_multiplicity(tris: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Unique sorted edges (E, 2) and whether each lies on one triangle only (boundary)."""
    half = tris[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2)
    lo, hi = half.min(axis=1), half.max(axis=1)
    key, counts = np.unique(lo * n + hi, return_counts=True)
    return np.stack([key // n, key % n], axis=1), counts == 1


def _boundary_loop_sizes(boundary_edges: np.ndarray, n: int) -> np.ndarray:
    graph = sp.coo_matrix((np.ones(len(boundary_edges)), (boundary_edges[:, 0], boundary_edges[:, 1])), shape=(n, n))
    _, labels = sp.csgraph.connected_components(graph, directed=False)
    return np.bincount(labels)[labels]


def _adjacency(edges: np.ndarray, n: int) -> sp.csr_matrix:
    rows = np.concatenate([edges[:, 0], edges[:, 1]])
    cols = np.concatenate([edges[:, 1], edges[:, 0]])
    return sp.csr_matrix((np.ones(len(rows)), (rows, cols)), shape=(n, n))


def triangle_frames(p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Cross products (T, 3) and smallest angle (T,) of triangles given as (T, 3, 3)."""
    a, b, c = p[:, 0], p[:, 1], p[:, 2]
    cross = np.cross(b - a, c - a)
    sides = [b - a, c - b, a - c]
    lengths = [np.linalg.norm(s, axis=1) for s in sides]
    angles = []
    for i in range(3):
        u, v = sides[i], -sides[i - 1]
        denom = np.maximum(lengths[i] * lengths[i - 1], 1e-300)
        angles.append(np.arccos(np.clip((u * v).sum(axis=1) / denom, -1.0, 1.0)))
    return cross, np.min(angles, axis=0)


def _initial_quadrics(points: np.ndarray, tris: np.ndarray, boundary_weight: float):
    """Area-weighted plane quadrics (N, 4, 4) plus planes along the boundary, and weights (N,)."""
    n = len(points)
    cross, _ = triangle_frames(points[tris])
    area2 = np.linalg.norm(cross, axis=1)
    normal = cross / np.maximum(area2, 1e-300)[:, None]
    plane = np.concatenate([normal, -(normal * points[tris[:, 0]]).sum(axis=1, keepdims=True)], axis=1)
    tri_q = 0.5 * area2[:, None, None] * plane[:, :, None] * plane[:, None, :]
    quadric = np.zeros((n, 4, 4))
    weight = np.zeros(n)
    for j in range(3):
        np.add.at(quadric, tris[:, j], tri_q)
        np.add.at(weight, tris[:, j], 0.5 * area2)
    # planes through each boundary edge, perpendicular to its triangle, keep openings in shape
    half = tris[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2)
    lo, hi = half.min(axis=1), half.max(axis=1)
    _, inverse, counts = np.unique(lo * n + hi, return_inverse=True, return_counts=True)
    bnd = np.flatnonzero(counts[inverse] == 1)
    if len(bnd):
        u, v = half[bnd, 0], half[bnd, 1]
        edge = points[v] - points[u]
        m = np.cross(edge, normal[bnd // 3])
        m /= np.maximum(np.linalg.norm(m, axis=1, keepdims=True), 1e-300)
        bplane = np.concatenate([m, -(m * points[u]).sum(axis=1, keepdims=True)], axis=1)
        w = boundary_weight * (edge**2).sum(axis=1)
        bq = w[:, None, None] * bplane[:, :, None] * bplane[:, None, :]
        for end in (u, v):
            np.add.at(quadric, end, bq)
            np.add.at(weight, end, w)
    return quadric, weight


def _collapse_cost(points, quadric, quadric_weight, importance, r, k, geometry_weight):
    """(edge length + RMS distance of the kept vertex to the merged planes) * importance."""
    p = np.concatenate([points[k], np.ones((len(k), 1))], axis=1)
    q = quadric[r] + quadric[k]
    error = np.maximum(np.einsum("ci,cij,cj->c", p, q, p), 0.0)
    distance = np.sqrt(error / np.maximum(quadric_weight[r] + quadric_weight[k], 1e-300))
    length = np.linalg.norm(points[r] - points[k], axis=1)
    return (length + geometry_weight * distance) * 0.5 * (importance[r] + importance[k])


def _collapse_is_valid(points, tris, n, r, k, normals0, cos_turn, min_angle) -> np.ndarray:
    """For each candidate (delete r, keep k): no moved triangle flips, folds or thins out."""
    corner_vertex = tris.ravel()
    order = np.argsort(corner_vertex, kind="stable")
    degree = np.bincount(corner_vertex, minlength=n)
    start = np.cumsum(degree) - degree
    # gather every triangle around each deleted vertex (ragged, flattened)
    count = degree[r]
    owner = np.repeat(np.arange(len(r)), count)
    offset = np.arange(count.sum()) - np.repeat(np.cumsum(count) - count, count)
    corner = order[start[r][owner] + offset]
    tri, slot = corner // 3, corner % 3
    old = tris[tri]
    keep = k[owner]
    moved = ~(old == keep[:, None]).any(axis=1)  # triangles holding k vanish
    old, keep, slot, owner = old[moved], keep[moved], slot[moved], owner[moved]
    new = old.copy()
    new[np.arange(len(new)), slot] = keep
    old_cross, old_angle = triangle_frames(points[old])
    new_cross, new_angle = triangle_frames(points[new])
    old_len = np.linalg.norm(old_cross, axis=1)
    new_len = np.linalg.norm(new_cross, axis=1)
    scale = np.maximum(old_len, 1e-300)
    degenerate = new_len <= 1e-12 * np.maximum(scale, 1.0)
    new_unit = new_cross / np.maximum(new_len, 1e-300)[:, None]
    turned = (old_cross * new_unit).sum(axis=1) < cos_turn * scale
    # against the original surface too, so that small turns cannot add up to a fold
    against_surface = (np.einsum("ti,tvi->tv", new_unit, normals0[new]) <= 0.0).any(axis=1)
    thin = new_angle < np.minimum(min_angle, old_angle)
    bad = degenerate | turned | against_surface | thin
    return np.bincount(owner[bad], minlength=len(r)) == 0


def _independent_collapses(edges: np.ndarray, cand_edge: np.ndarray, n: int, need: int) -> np.ndarray:
    """Positions (into the candidate list, sorted by cost) of collapses to apply together.

    A candidate is taken when it is the cheapest of the candidates touching any vertex
    within one ring of its two ends; two taken edges are then at least two edges apart, so
    they touch disjoint triangles and their checks stay valid when both are collapsed.
    After each pass the one-rings of the taken edges are locked and the remaining
    candidates compete again (Luby-style), so one round collapses many edges.
    """
    big = np.iinfo(np.int64).max
    # candidates come sorted by cost; the first per edge is that edge's best direction
    _, first = np.unique(cand_edge, return_index=True)
    first.sort()
    cand = cand_edge[first]
    a, b = edges[:, 0], edges[:, 1]
    locked = np.zeros(n, dtype=bool)
    taken: list[np.ndarray] = []
    n_taken = 0
    for _ in range(8):
        free = ~locked[a[cand]] & ~locked[b[cand]]
        cand, first = cand[free], first[free]
        if len(cand) == 0 or n_taken >= need:
            break
        rank = np.full(len(edges), big)
        rank[cand] = np.arange(len(cand))
        ring1 = np.full(n, big)
        np.minimum.at(ring1, a, rank)
        np.minimum.at(ring1, b, rank)
        ring2 = ring1.copy()
        np.minimum.at(ring2, a, ring1[b])
        np.minimum.at(ring2, b, ring1[a])
        own = rank[cand]
        is_min = (own == ring2[a[cand]]) & (own == ring2[b[cand]])
        pick = first[is_min][: need - n_taken]
        taken.append(pick)
        n_taken += len(pick)
        ends = np.zeros(n, dtype=bool)
        ends[a[cand_edge[pick]]] = True
        ends[b[cand_edge[pick]]] = True
        locked |= ends
        locked[a[ends[b]]] = True
        locked[b[ends[a]]] = True
    out = np.concatenate(taken) if taken else np.empty(0, dtype=np.int64)
    return np.sort(out)


