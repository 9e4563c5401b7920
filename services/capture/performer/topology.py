"""Facts about the tracker's 478-point face mesh that the performer builds on.

The triangles are MediaPipe's own face tessellation (``FaceLandmarksConnections.
FACE_LANDMARKS_TESSELATION``: 2556 directed edges, three per triangle in order, so 852
triangles over vertices 0–467; the ten iris points 468–477 belong to no triangle). The mesh has
four boundary loops: the face oval, the mouth opening (inner lips) and the two eye openings.
Every index list here is in the tracker's numbering; "left" is the performer's left.
"""
from __future__ import annotations

from functools import lru_cache

import numpy as np

N_MESH = 478
N_SURFACE = 468          # vertices of the tessellation (the rest are the iris points)

# Boundary loops, ordered (checked against the tessellation in the tests).
FACE_OVAL = (10, 338, 297, 332, 284, 251, 389, 356, 454, 323, 361, 288, 397, 365, 379, 378, 400, 377,
             152, 148, 176, 149, 150, 136, 172, 58, 132, 93, 234, 127, 162, 21, 54, 103, 67, 109)
# Inner lip contour, from the performer's right corner (78) to the left one (308).
UPPER_INNER_LIP = (78, 191, 80, 81, 82, 13, 312, 311, 310, 415, 308)
LOWER_INNER_LIP = (78, 95, 88, 178, 87, 14, 317, 402, 318, 324, 308)
UPPER_OUTER_LIP = (61, 185, 40, 39, 37, 0, 267, 269, 270, 409, 291)
LOWER_OUTER_LIP = (61, 146, 91, 181, 84, 17, 314, 405, 321, 375, 291)
MOUTH_CORNERS = (61, 291)            # (right, left) outer corners

# Eye openings, from the outer to the inner corner: upper lid margin and lower lid margin.
EYES = {
    "right": {"upper": (33, 246, 161, 160, 159, 158, 157, 173, 133),
              "lower": (33, 7, 163, 144, 145, 153, 154, 155, 133),
              "iris": (468, 469, 470, 471, 472)},
    "left": {"upper": (263, 466, 388, 387, 386, 385, 384, 398, 362),
             "lower": (263, 249, 390, 373, 374, 380, 381, 382, 362),
             "iris": (473, 474, 475, 476, 477)},
}
# Eyebrows: upper and lower edge, from the outer end to the inner end.
BROWS = {
    "right": {"upper": (70, 63, 105, 66, 107), "lower": (46, 53, 52, 65, 55)},
    "left": {"upper": (300, 293, 334, 296, 336), "lower": (276, 283, 282, 295, 285)},
}
NOSE_TIP = 1
CHIN = 152
FOREHEAD = 10


@lru_cache(maxsize=1)
def triangles() -> np.ndarray:
    """``(852, 3) int32``: the tessellation's triangles (vertex order as MediaPipe lists it)."""
    from mediapipe.tasks.python.vision import FaceLandmarksConnections as C

    e = np.array([(c.start, c.end) for c in C.FACE_LANDMARKS_TESSELATION], np.int32).reshape(-1, 3, 2)
    closed = (e[:, 0, 1] == e[:, 1, 0]) & (e[:, 1, 1] == e[:, 2, 0]) & (e[:, 2, 1] == e[:, 0, 0])
    if not closed.all():
        raise RuntimeError("the tracker's tessellation is no longer listed as triangle triples")
    return np.ascontiguousarray(e[:, :, 0])


def edges(tris: np.ndarray) -> np.ndarray:
    """``(E, 2)`` unique undirected edges of ``tris``."""
    e = np.concatenate([tris[:, [0, 1]], tris[:, [1, 2]], tris[:, [2, 0]]])
    return np.unique(np.sort(e, axis=1), axis=0)


def boundary_edges(tris: np.ndarray) -> np.ndarray:
    """Edges used by one triangle only (the mesh's holes and outline)."""
    e = np.sort(np.concatenate([tris[:, [0, 1]], tris[:, [1, 2]], tris[:, [2, 0]]]), axis=1)
    u, n = np.unique(e, axis=0, return_counts=True)
    return u[n == 1]


def laplacian(n: int, edge_list: np.ndarray):
    """The graph Laplacian ``L = D − A`` (scipy CSR) of ``n`` vertices and undirected edges."""
    import scipy.sparse as sp

    i, j = edge_list[:, 0], edge_list[:, 1]
    A = sp.coo_matrix((np.ones(2 * len(i)), (np.r_[i, j], np.r_[j, i])), shape=(n, n)).tocsr()
    return (sp.diags(np.asarray(A.sum(axis=1)).ravel()) - A).tocsr()


def harmonic(L, fixed: dict[int, np.ndarray | float], n: int) -> np.ndarray:
    """Harmonic interpolation on a mesh graph: values at ``fixed`` vertices, the smoothest
    continuation elsewhere (``L x = 0`` at the free vertices). Returns ``(n, D)``."""
    import scipy.sparse.linalg as spla

    idx = np.array(sorted(fixed), int)
    vals = np.array([np.atleast_1d(np.asarray(fixed[k], float)) for k in idx])
    free = np.setdiff1d(np.arange(n), idx)
    out = np.zeros((n, vals.shape[1]))
    out[idx] = vals
    if len(free):
        Lff = L[free][:, free].tocsc()
        rhs = -(L[free][:, idx] @ vals)
        solve = spla.factorized(Lff)
        out[free] = np.column_stack([solve(rhs[:, d]) for d in range(vals.shape[1])])
    return out


def graph_distance(n: int, edge_list: np.ndarray, sources, weights: np.ndarray | None = None) -> np.ndarray:
    """Shortest-path distance along mesh edges from any of ``sources`` (``weights``: edge lengths)."""
    import scipy.sparse as sp
    from scipy.sparse.csgraph import dijkstra

    w = np.ones(len(edge_list)) if weights is None else weights
    i, j = edge_list[:, 0], edge_list[:, 1]
    G = sp.coo_matrix((np.r_[w, w], (np.r_[i, j], np.r_[j, i])), shape=(n, n)).tocsr()
    return dijkstra(G, indices=list(sources), min_only=True)
