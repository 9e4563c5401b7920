"""Expression shapes independent of the tracker: the ICT FaceKit's FACS-based expression deltas
transferred onto one lifted head through the 68-point landmark correspondence.

The ICT FaceKit (USC ICT, MIT licence) ships a generic neutral face and one mesh per expression
(ARKit-like names, ``_L``/``_R`` being the performer's own left and right), with the vertex ids of
the Multi-PIE 68 landmarks: the same scheme as dlib's 68 points that :mod:`.anchors` fixes to the
head's skin. Nothing here comes from MediaPipe: the correspondence is landmark to anchor, the
motion is ICT's.

1. ICT's frame (y up, z out of the face, cm) is turned into the head frame (x to the performer's
   left, y down, z into the head: a half turn about x) and brought onto the head by the
   similarity that best fits its 68 landmarks to the head's anchors, then by a regularised 3D
   thin-plate spline (:class:`Warp`) from the landmarks to the anchors.
2. Each head vertex takes the ICT delta at the closest point of the warped ICT face
   (barycentric on the closest triangle), mapped through the warp's local linear part (its
   Jacobian at that point, the stretches clamped to :data:`STRETCH`). Near the mouth and eye openings a vertex samples only the same side
   of the opening (upper lip from ICT's upper lip, lower lid from its lower lid), on both meshes
   split by geodesic distance to the two halves of the opening's boundary.
3. Each blink's upper lid margin is then made to meet the lower one on the head's own eye (ICT's
   eye is not this eye: a transferred blink may leave a slit or cut through), the correction
   spread harmonically over the lid.

Pure numpy/scipy: the caller reads the ICT folder (:mod:`.ict_shapes`).
"""
from __future__ import annotations

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components, dijkstra
from scipy.spatial import cKDTree

from . import lids, topology as T

FLIP = np.array([1.0, -1.0, -1.0])     # ICT (x left, y up, z out) → head frame (x left, y down, z in)
TPS_SMOOTH = 0.5                       # the spline's regularisation (cm² per landmark: anchors are noisy)
OPENING_REACH_CM = 2.0                 # head vertices this near an opening (along the skin) keep to its side
FADE_CM = (0.8, 2.0)                   # a head vertex this far from the warped ICT face fades out
JAC_STEP_CM = 0.05
# The deltas' local linear map: the Jacobian of a smoother spline than the positions' (JAC_SMOOTH),
# its stretches clamped to STRETCH × the overall scale. Where two landmarks of the head coincide
# (a closed mouth's inner lips, both at dlib's one point) the positions' spline squashes ICT's lips
# flat, and its own Jacobian there would flatten the lips' motion too.
STRETCH = (0.8, 1.25)
JAC_SMOOTH = 20.0                      # the local linear part is taken from a smoother spline
# iBUG 68 points of each opening: (corners, a point of the upper half, one of the lower half)
OPENINGS = {"mouth": ((60, 64), 62, 66), "eye_right": ((36, 39), 37, 41), "eye_left": ((42, 45), 43, 47)}
# ICT expression → ARKit name ('' left out: the eyes' gaze and the pupils, which the performer's
# rigid eyeballs cannot show; cheekRaiser has no ARKit name). browInnerUp and cheekPuff are one
# shape in ARKit: the two ICT halves are summed.
SKIP = ("eyeLook", "PupilDilate", "cheekRaiser")
SUMMED = {"browInnerUp": ("browInnerUp_L", "browInnerUp_R"), "cheekPuff": ("cheekPuff_L", "cheekPuff_R")}


def arkit_name(ict: str) -> str:
    """``mouthSmile_L`` → ``mouthSmileLeft``; '' for the shapes left out or summed."""
    if ict.startswith(SKIP) or any(ict in parts for parts in SUMMED.values()):
        return ""
    if ict.endswith("_L"):
        return ict[:-2] + "Left"
    if ict.endswith("_R"):
        return ict[:-2] + "Right"
    return ict


def arkit_deltas(deltas: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """ICT's named deltas → ARKit-named ones (see :data:`SKIP`, :data:`SUMMED`)."""
    out = {arkit_name(k): v for k, v in deltas.items() if arkit_name(k)}
    for name, parts in SUMMED.items():
        if all(p in deltas for p in parts):
            out[name] = sum(deltas[p] for p in parts)
    return dict(sorted(out.items()))


# -- the warp -----------------------------------------------------------------------------------
def similarity(src: np.ndarray, dst: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
    """``(s, R, t)`` with ``dst ≈ s R src + t`` in least squares (Umeyama)."""
    ca, cb = src.mean(0), dst.mean(0)
    a, b = src - ca, dst - cb
    U, S, Vt = np.linalg.svd(b.T @ a)
    d = np.sign(np.linalg.det(U @ Vt))
    D = np.diag([1.0, 1.0, d])
    R = U @ D @ Vt
    s = float(np.trace(np.diag(S) @ D) / np.sum(a * a))
    return s, R, cb - s * R @ ca


class Warp:
    """A similarity then a regularised 3D thin-plate spline (kernel ``−r``) taking ``src`` points
    ``(K, 3)`` to ``dst`` ``(K, 3)``."""

    def __init__(self, src: np.ndarray, dst: np.ndarray, smooth: float = TPS_SMOOTH):
        self.s, self.R, self.t = similarity(src, dst)
        self.ctrl = self._sim(src)
        K = len(src)
        # the kernel −r: conditionally positive definite in 3D, so the smoothing adds to it
        A = -np.linalg.norm(self.ctrl[:, None] - self.ctrl[None], axis=2) + smooth * np.eye(K)
        P = np.c_[np.ones(K), self.ctrl]
        M = np.zeros((K + 4, K + 4))
        M[:K, :K], M[:K, K:], M[K:, :K] = A, P, P.T
        rhs = np.zeros((K + 4, 3))
        rhs[:K] = dst
        sol = np.linalg.solve(M, rhs)
        self.w, self.a = sol[:K], sol[K:]

    def _sim(self, X: np.ndarray) -> np.ndarray:
        return self.s * X @ self.R.T + self.t

    def __call__(self, X: np.ndarray) -> np.ndarray:
        Y = self._sim(np.atleast_2d(X))
        U = -np.linalg.norm(Y[:, None] - self.ctrl[None], axis=2)
        return U @ self.w + np.c_[np.ones(len(Y)), Y] @ self.a

    def jacobian(self, X: np.ndarray, h: float = JAC_STEP_CM) -> np.ndarray:
        """``(N, 3, 3)``: d warp / d x at each point (central differences)."""
        X = np.atleast_2d(X)
        J = np.empty((len(X), 3, 3))
        for k in range(3):
            e = np.zeros(3)
            e[k] = h
            J[:, :, k] = (self(X + e) - self(X - e)) / (2 * h)
        return J

    def local_linear(self, X: np.ndarray) -> np.ndarray:
        """``(N, 3, 3)``: the Jacobian with its stretches clamped to :data:`STRETCH` × the scale."""
        U, sv, Vt = np.linalg.svd(self.jacobian(X))
        sv = np.clip(sv, STRETCH[0] * self.s, STRETCH[1] * self.s)
        return np.einsum("nij,nj,njk->nik", U, sv, Vt)


# -- mesh helpers -------------------------------------------------------------------------------
def triangulate(faces) -> np.ndarray:
    """Triangles and quads (vertex id lists) → ``(T, 3)`` triangles."""
    out = []
    for f in faces:
        out += [(f[0], f[i], f[i + 1]) for i in range(1, len(f) - 1)]
    return np.asarray(out, np.int64)


def _graph(tris: np.ndarray, X: np.ndarray, n: int):
    e = np.r_[tris[:, [0, 1]], tris[:, [1, 2]], tris[:, [2, 0]]]
    w = np.linalg.norm(X[e[:, 0]] - X[e[:, 1]], axis=1)
    return coo_matrix((np.r_[w, w], (np.r_[e[:, 0], e[:, 1]], np.r_[e[:, 1], e[:, 0]])), shape=(n, n)).tocsr()


def boundary_loops(tris: np.ndarray, n: int) -> list[np.ndarray]:
    """The boundary loops of a triangle mesh, each its vertex ids in order."""
    e = np.sort(np.r_[tris[:, [0, 1]], tris[:, [1, 2]], tris[:, [2, 0]]], axis=1)
    uniq, count = np.unique(e, axis=0, return_counts=True)
    b = uniq[count == 1]
    nb: dict[int, list[int]] = {}
    for a, c in b:
        nb.setdefault(int(a), []).append(int(c))
        nb.setdefault(int(c), []).append(int(a))
    adj = coo_matrix((np.ones(len(b)), (b[:, 0], b[:, 1])), shape=(n, n))
    _, comp = connected_components(adj, directed=False)
    loops = []
    for c in np.unique(comp[list(nb)]):
        members = [v for v in nb if comp[v] == c]
        start = members[0]
        loop, prev, cur = [start], -1, start
        while True:
            nxt = [v for v in nb[cur] if v != prev]
            if not nxt or nxt[0] == start:
                break
            prev, cur = cur, nxt[0]
            loop.append(cur)
            if len(loop) > len(members):
                break
        loops.append(np.asarray(loop))
    return loops


def split_loop(loop: np.ndarray, X: np.ndarray, corners: tuple[np.ndarray, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """``(upper, lower)`` halves of a boundary ``loop`` (head frame: y down) between the two loop
    vertices nearest the ``corners`` points; the upper half is the one higher up in the middle
    (not a landmark: a closed mouth's or eye's upper and lower points may coincide)."""
    P = X[loop]
    i, j = (int(np.argmin(np.linalg.norm(P - c, axis=1))) for c in corners)
    i, j = min(i, j), max(i, j)
    a, b = loop[i:j + 1], np.r_[loop[j:], loop[:i + 1]]
    mid_y = [float(np.median(X[h[len(h) // 4: max(len(h) // 4 + 1, 3 * len(h) // 4)], 1])) for h in (a, b)]
    return (a, b) if mid_y[0] <= mid_y[1] else (b, a)


def sides(graph, upper: np.ndarray, lower: np.ndarray, reach: float) -> np.ndarray:
    """Per vertex: +1 nearer (along the mesh) the opening's upper half, −1 the lower, 0 further
    than ``reach`` from both."""
    du = dijkstra(graph, indices=upper, min_only=True, limit=reach * 1.5)
    dl = dijkstra(graph, indices=lower, min_only=True, limit=reach * 1.5)
    out = np.where(du <= dl, 1, -1)
    out[~(np.minimum(du, dl) <= reach)] = 0
    return out


def closest_on_triangles(Q: np.ndarray, A: np.ndarray, B: np.ndarray, C: np.ndarray):
    """Closest points of triangles ``(N, 3)`` each (``A, B, C``) to ``Q`` ``(N, 3)``:
    ``(barycentrics (N, 3), distance (N,))`` (Ericson's region tests, vectorised)."""
    ab, ac, ap = B - A, C - A, Q - A
    d1, d2 = np.einsum("ij,ij->i", ab, ap), np.einsum("ij,ij->i", ac, ap)
    bp = Q - B
    d3, d4 = np.einsum("ij,ij->i", ab, bp), np.einsum("ij,ij->i", ac, bp)
    cp = Q - C
    d5, d6 = np.einsum("ij,ij->i", ab, cp), np.einsum("ij,ij->i", ac, cp)
    va, vb, vc = d3 * d6 - d5 * d4, d5 * d2 - d1 * d6, d1 * d4 - d3 * d2
    denom = np.where(np.abs(va + vb + vc) > 1e-18, va + vb + vc, 1e-18)
    v, w = vb / denom, vc / denom
    lam = np.c_[1 - v - w, v, w]
    tiny = 1e-18

    def put(mask, l0, l1, l2):
        lam[mask] = np.c_[l0, l1, l2][mask]

    m = (va <= 0) & (d4 - d3 >= 0) & (d5 - d6 >= 0)             # edge BC
    t = (d4 - d3) / np.maximum((d4 - d3) + (d5 - d6), tiny)
    put(m, 0 * t, 1 - t, t)
    m = (vb <= 0) & (d2 >= 0) & (d6 <= 0)                        # edge AC
    t = d2 / np.maximum(d2 - d6, tiny)
    put(m, 1 - t, 0 * t, t)
    m = (d6 >= 0) & (d5 <= d6)                                   # vertex C
    put(m, 0 * d6, 0 * d6, 1 + 0 * d6)
    m = (vc <= 0) & (d1 >= 0) & (d3 <= 0)                        # edge AB
    t = d1 / np.maximum(d1 - d3, tiny)
    put(m, 1 - t, t, 0 * t)
    m = (d3 >= 0) & (d4 <= d3)                                   # vertex B
    put(m, 0 * d3, 1 + 0 * d3, 0 * d3)
    m = (d1 <= 0) & (d2 <= 0)                                    # vertex A
    put(m, 1 + 0 * d1, 0 * d1, 0 * d1)
    P = lam[:, :1] * A + lam[:, 1:2] * B + lam[:, 2:] * C
    return lam, np.linalg.norm(Q - P, axis=1)


def closest_points(Q: np.ndarray, X: np.ndarray, tris: np.ndarray, allowed: np.ndarray | None = None,
                   k: int = 12):
    """Per query point, the closest point on the mesh ``(X, tris)`` among triangles incident to
    its ``k`` nearest vertices (``allowed`` ``(N, T)`` bool: which triangles each query may use):
    ``(triangle (N,), barycentrics (N, 3), distance (N,))``."""
    inc: list[list[int]] = [[] for _ in range(len(X))]
    for ti, tri in enumerate(tris):
        for v in tri:
            inc[int(v)].append(ti)
    tree = cKDTree(X)
    best_t = np.zeros(len(Q), np.int64)
    best_l = np.zeros((len(Q), 3))
    best_d = np.full(len(Q), np.inf)
    for qi, q in enumerate(Q):
        kk = k
        while True:
            _, near = tree.query(q, k=min(kk, len(X)))
            cand = np.unique(np.concatenate([inc[int(v)] for v in np.atleast_1d(near)]))
            if allowed is not None:
                cand = cand[allowed[qi][cand]]
            if len(cand) or kk >= len(X):
                break
            kk *= 4
        if not len(cand):
            continue
        tr = tris[cand]
        lam, dist = closest_on_triangles(np.repeat(q[None], len(cand), 0), X[tr[:, 0]], X[tr[:, 1]], X[tr[:, 2]])
        j = int(np.argmin(dist))
        best_t[qi], best_l[qi], best_d[qi] = cand[j], lam[j], dist[j]
    return best_t, best_l, best_d


# -- the transfer -------------------------------------------------------------------------------
def _head_openings(P: np.ndarray) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    return {"mouth": (np.array(T.UPPER_INNER_LIP), np.array(T.LOWER_INNER_LIP[1:-1])),
            "eye_right": (np.array(T.EYES["right"]["upper"]), np.array(T.EYES["right"]["lower"][1:-1])),
            "eye_left": (np.array(T.EYES["left"]["upper"]), np.array(T.EYES["left"]["lower"][1:-1]))}


def _ict_openings(X: np.ndarray, tris: np.ndarray, L68: np.ndarray):
    """The ICT face's mouth and eye openings, each split into (upper, lower) boundary halves."""
    loops = boundary_loops(tris, len(X))
    out = {}
    for name, ((c0, c1), up, lo) in OPENINGS.items():
        centre = 0.5 * (L68[up] + L68[lo])
        loop = min(loops, key=lambda lp: float(np.min(np.linalg.norm(X[lp] - centre, axis=1))))
        out[name] = split_loop(loop, X, (L68[c0], L68[c1]))
    return out


def _close_blinks(P: np.ndarray, fields: dict[str, np.ndarray], tris: np.ndarray) -> None:
    """Make each blink's upper margin meet the lower margin's moved line on this eye."""
    edges = T.edges(tris)
    L = T.laplacian(T.N_SURFACE, edges)
    lengths = np.linalg.norm(P[edges[:, 0]] - P[edges[:, 1]], axis=1)
    for suffix, side in (("Left", "left"), ("Right", "right")):
        f = fields.get("eyeBlink" + suffix)
        if f is None:
            continue
        e = T.EYES[side]
        up, lo = np.array(e["upper"]), np.array(e["lower"])
        Q = P + f
        o = np.argsort(Q[lo, 0])
        fixed = {}
        for v in up[1:-1]:
            y_lo = np.interp(Q[v, 0], Q[lo[o], 0], Q[lo[o], 1])
            fixed[int(v)] = np.array([0.0, y_lo + lids.BLINK["overshoot"] - Q[v, 1], 0.0])
        for v in list(lo) + [int(up[0]), int(up[-1])]:
            fixed[int(v)] = np.zeros(3)
        d = T.graph_distance(T.N_SURFACE, edges, list(up) + list(lo), lengths)
        for v in np.nonzero(d > 0.9)[0]:
            fixed.setdefault(int(v), np.zeros(3))
        corr = np.zeros_like(f)
        corr[: T.N_SURFACE] = T.harmonic(L, fixed, T.N_SURFACE)
        fields["eyeBlink" + suffix] = f + corr


def transfer(ict_neutral: np.ndarray, ict_tris: np.ndarray, ict_landmarks: np.ndarray,
             ict_deltas: dict[str, np.ndarray], head: np.ndarray, head_tris: np.ndarray,
             head68: np.ndarray) -> tuple[dict[str, np.ndarray], dict]:
    """ICT's expressions on one head.

    Parameters
    ----------
    ict_neutral : (N, 3)    ICT's face area at rest (ICT frame, cm)
    ict_tris : (T, 3)       its triangles
    ict_landmarks : (68,)   its Multi-PIE 68 landmark vertex ids
    ict_deltas : {name: (N, 3)}   expression − neutral, ICT names
    head : (478, 3)         the head's face at rest (head frame, cm)
    head_tris : (852, 3)    its tessellation
    head68 : (68, 3)        the head's 68 anchors at rest (head frame)

    Returns ``({ARKit name: (478, 3) displacement at weight 1}, info)``; info holds the warp's
    landmark residual and how far the head's vertices are from the warped ICT face.
    """
    X0 = np.asarray(ict_neutral, float) * FLIP
    warp = Warp(X0[ict_landmarks], np.asarray(head68, float))
    X = warp(X0)
    S = np.asarray(head, float)[: T.N_SURFACE]
    L68 = X[ict_landmarks]

    # which side of each opening each vertex is on, on both meshes
    g_ict = _graph(ict_tris, X, len(X))
    g_head = _graph(np.asarray(head_tris, np.int64), S, len(S))
    allowed = np.ones((len(S), len(ict_tris)), bool)
    ict_open = _ict_openings(X, ict_tris, L68)
    for name, (hu, hl) in _head_openings(S).items():
        iu, il = ict_open[name]
        side_h = sides(g_head, hu, hl, OPENING_REACH_CM)
        side_i = sides(g_ict, iu, il, OPENING_REACH_CM + 1.0)
        tri_side = side_i[ict_tris]
        for s in (1, -1):
            bad_tri = np.any(tri_side == -s, axis=1)
            allowed[np.ix_(side_h == s, bad_tri)] = False

    tri, lam, dist = closest_points(S, X, ict_tris, allowed)
    idx = ict_tris[tri]
    at0 = np.einsum("nj,njd->nd", lam, X0[idx])                  # the sampled points, before the warp
    J = Warp(X0[ict_landmarks], np.asarray(head68, float), JAC_SMOOTH).local_linear(at0)
    fade = 1.0 - np.clip((dist - FADE_CM[0]) / (FADE_CM[1] - FADE_CM[0]), 0.0, 1.0)
    fields = {}
    for name, D in arkit_deltas(ict_deltas).items():
        d = np.einsum("nj,njd->nd", lam, np.asarray(D, float)[idx] * FLIP)
        f = np.zeros((len(head), 3))
        f[: T.N_SURFACE] = np.einsum("nij,nj->ni", J, d) * fade[:, None]
        fields[name] = f
    _close_blinks(np.asarray(head, float), fields, np.asarray(head_tris, np.int64))
    info = {"landmark_residual_cm": float(np.median(np.linalg.norm(L68 - head68, axis=1))),
            "landmark_residual_max_cm": float(np.max(np.linalg.norm(L68 - head68, axis=1))),
            "surface_distance_cm": {"median": float(np.median(dist)), "p95": float(np.percentile(dist, 95)),
                                    "max": float(np.max(dist))},
            "scale": warp.s}
    return fields, info
