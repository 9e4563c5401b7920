"""The performer's whole head as one vertex set: face, shell, eyeballs and mouth interior.

Vertex order (fixed): the tracker's 478 face points first (so the first 478 rendered vertices
*are* the ground-truth mesh), then the shell rings, the two eyeballs, the mouth interior. Each
part knows how it moves:

- face: the rig's fields and the jaw (:class:`.rig.Rig`);
- shell: follows the oval vertex it grows from (``follow``), then blends head and body motion
  by its skin weight (the body turns with none of the head's rotation);
- eyeballs: rigid with the head (the lids slide over them);
- mouth interior: a cavity whose rim follows the inner lips, upper teeth rigid with the skull,
  lower teeth and tongue on the jaw.

Materials per triangle (see :data:`.render.KINDS`): photo, eye (the photo, shaded), eyelid (the
photo blended to its closed-eyed version as the lid closes), teeth, flesh.
"""
from __future__ import annotations

import numpy as np

from ez3d.solver.core.headpose import Pose   # the head pose x_cam = R x_head + t: one class for it

from . import topology as T
from .lift import FaceModel
from .rig import Rig

PHOTO, EYE, LID, TEETH, FLESH = 0, 1, 2, 3, 4       # materials, as render.KINDS
LID_REACH_CM = 1.1         # how far from the eye opening the closed-eye look reaches
CAVITY_LIT = 1.0               # brightness of the mouth's inside
LOWER_TEETH_EDGE = -0.10        # lower incisors' edge from the lip line at rest, cm (y down: just above it)


def _grid_tris(nu: int, nv: int, base: int) -> list[tuple[int, int, int]]:
    out = []
    for j in range(nv - 1):
        for i in range(nu - 1):
            a = base + j * nu + i
            out += [(a, a + 1, a + nu + 1), (a, a + nu + 1, a + nu)]
    return out


class Head:
    """Geometry, attributes and motion of the whole head.

    Attributes
    ----------
    rest : (N, 3)   rest positions (head frame)
    uv, color, aux : (N, 2), (N, 3), (N, 3)   static render attributes
    tris : (T, 3), tri_kind : (T,)
    """

    def __init__(self, model: FaceModel, fields: dict | None = None):
        self.model = model
        self.rig = Rig(model.neutral, model.tris, fields=fields)     # fields: the ICT shapes (Rig)
        P = model.neutral
        parts_pos, parts_uv, parts_col, parts_aux, tris, kinds = [], [], [], [], [], []
        n = 0

        def add(pos, uv, col, aux, tri, kind):
            nonlocal n
            parts_pos.append(np.asarray(pos, float))
            parts_uv.append(np.asarray(uv, np.float32))
            parts_col.append(np.asarray(col, np.float32))
            parts_aux.append(np.asarray(aux, np.float32))
            tri = np.asarray(tri, int).reshape(-1, 3)
            tris.append(tri)
            kinds.append(np.asarray(kind, int) if np.ndim(kind) else np.full(len(tri), kind, int))
            first = n
            n += len(pos)
            return first

        # face: the lids' triangles get the eyelid material and coordinates
        aux_face, kind_face = self._lid_attributes(P, model.tris)
        self.face_first = add(P, model.uv, np.ones((T.N_MESH, 3)), aux_face, model.tris, kind_face)

        # shell
        S = model.shell
        stris = model.shell_tris
        self.shell_first = add(S, model.shell_uv, np.ones((len(S), 3)), np.zeros((len(S), 4)), stris + n, PHOTO)
        self.shell_skin = model.shell_skin
        self.shell_follow = model.shell_follow
        self.shell_src = model.shell_src

        # eyeballs (rigid with the head, just behind the lid margins)
        self.eye_ranges = []
        for side in ("right", "left"):
            e = T.EYES[side]
            up, lo = P[list(e["upper"])], P[list(e["lower"])]
            x0, x1 = min(up[0, 0], up[-1, 0]), max(up[0, 0], up[-1, 0])
            y0, y1 = up[:, 1].min() - 0.30, lo[:, 1].max() + 0.12
            nu, nv = 11, 7
            gx, gy = np.meshgrid(np.linspace(x0 - 0.12, x1 + 0.12, nu), np.linspace(y0, y1, nv))
            mx = np.r_[up[:, 0], lo[:, 0]]
            mz = np.r_[up[:, 2], lo[:, 2]]
            o = np.argsort(mx)
            gz = np.interp(gx, mx[o], mz[o]) + 0.14
            pos = np.stack([gx.ravel(), gy.ravel(), gz.ravel()], axis=1)
            shade = np.clip(0.78 + 0.22 * (gy.ravel() - y0) / (y1 - y0) * 2.0, 0.78, 1.0)
            first = add(pos, model.uv_of(pos), np.repeat(shade[:, None], 3, 1), np.zeros((len(pos), 4)),
                        np.array(_grid_tris(nu, nv, n)), EYE)
            self.eye_ranges.append((first, len(pos)))

        # mouth interior
        self.mouth_first, mouth = n, self._mouth(P)
        m_pos, m_col, m_aux, m_tris, m_kind, self.mouth_jaw, self.mouth_src, self.mouth_follow = mouth
        self.mouth_rim = (self.mouth_src >= 0) & (self.mouth_follow >= 1.0)      # the ring on the inner lips
        add(m_pos, np.zeros((len(m_pos), 2)), m_col, m_aux, m_tris + n, m_kind)

        self.rest = np.concatenate(parts_pos)
        self.uv = np.concatenate(parts_uv)
        self.color = np.concatenate(parts_col)
        self.aux = np.concatenate(parts_aux)
        self.tris = np.concatenate(tris).astype(np.int32)
        self.tri_kind = np.concatenate(kinds)
        self.n = len(self.rest)

    # -- the eyelids ------------------------------------------------------------------------
    def _lid_attributes(self, P, tris):
        """Eyelid material: ``aux = (eye, weight, u_closed, v_closed)`` per vertex of each lid
        (eye 1 right, 2 left): the texture coordinate its fully closed position covers in
        :func:`.eyes.closed_texture`, and how much of that look it takes as the eye closes
        (0 on the region's edge, so nothing shows a seam)."""
        aux = np.zeros((T.N_MESH, 4), np.float32)
        kind = np.full(len(tris), PHOTO, int)
        surface = np.arange(T.N_MESH) < T.N_SURFACE
        self.closed_face = self.rig.deform({"eyeBlinkLeft": 1.0, "eyeBlinkRight": 1.0})
        uv_closed = self.model.uv_of(self.closed_face)
        for code, side in enumerate(("right", "left"), start=1):
            e = T.EYES[side]
            loop = list(e["upper"]) + list(e["lower"])
            d = T.graph_distance(T.N_SURFACE, self.rig.edges, loop, self.rig.lengths)
            dist = np.r_[d, np.full(T.N_MESH - T.N_SURFACE, np.inf)]
            region = surface & (dist <= LID_REACH_CM)
            on = np.all(region[tris], axis=1)
            verts = np.unique(tris[on])
            wt = 1.0 - np.clip((dist - 0.5 * LID_REACH_CM) / (0.5 * LID_REACH_CM), 0, 1)
            aux[verts, 0] = code
            aux[verts, 1] = wt[verts]
            aux[verts, 2:] = uv_closed[verts]
            kind[on] = LID
        return aux, kind

    # -- the mouth's inside ---------------------------------------------------------------
    def _mouth(self, P):
        rig = self.rig
        mc = P[[13, 14]].mean(axis=0)
        inner = list(T.UPPER_INNER_LIP) + list(T.LOWER_INNER_LIP[1:-1][::-1])
        ring = P[inner]
        half = 0.5 * abs(P[308, 0] - P[78, 0])
        z_front = float(P[[13, 14], 2].mean())
        z_corner = float(P[[78, 308], 2].mean())
        pos, col, aux, tris, kind, jaw, src, follow = [], [], [], [], [], [], [], []

        def put(p, c, a, j, s=-1, fw=0.0):
            pos.append(p)
            col.append(c)
            aux.append(a)
            jaw.append(j)
            src.append(s)
            follow.append(fw)
            return len(pos) - 1

        # cavity: rings from just outside the lip opening back to the throat; its rim follows
        # the inner lips (so it never tears from them), its floor goes with the jaw
        nr = len(inner)
        depths = (0.0, 0.2, 0.45, 0.7, 1.0)
        base = len(pos)
        for k, d in enumerate(depths):
            for i, v in enumerate(inner):
                p = P[v].copy()
                out = p[:2] - mc[:2]
                out /= max(np.linalg.norm(out), 1e-6)
                shrink = 1.0 - 0.45 * d ** 1.3
                xy = mc[:2] + (p[:2] - mc[:2]) * shrink + out * (0.35 + 0.6 * d) * shrink
                z = p[2] + 0.5 + 4.2 * d
                below = xy[1] - mc[1]
                j = float(rig.face_jaw_weight[v]) if d == 0 else float(np.clip((below + 0.3) / 1.0, 0, 1))
                # flesh darkening into the throat; the palate (above) darker than the floor
                lit = CAVITY_LIT * (1.0 - 0.9 * d ** 0.6) * (0.7 if below < 0 else 0.9)
                put(np.array([xy[0], xy[1], z]), (0.36 * lit + 0.02, 0.11 * lit + 0.008, 0.11 * lit + 0.008),
                    (0, 0, 0, 0), j, v, 1.0 if d == 0 else max(0.0, 1 - 2.5 * d))
        for k in range(len(depths) - 1):
            for i in range(nr):
                a, b = base + k * nr + i, base + k * nr + (i + 1) % nr
                c, d_ = a + nr, b + nr
                tris += [(a, b, d_), (a, d_, c)]
                kind += [FLESH, FLESH]
        last = base + (len(depths) - 1) * nr
        back = put(np.mean(pos[last:last + nr], axis=0) + np.array([0, 0, 0.3]), col[last], (0, 0, 0, 0), 0.5)
        for i in range(nr):
            tris.append((last + i, last + (i + 1) % nr, back))
            kind.append(FLESH)

        # teeth: two arches following the lips' curve, behind them. The upper incisors' edge
        # sits a few mm below the lip line (hidden by the lower lip at rest), the lower ones
        # just behind it; both show as the mouth opens.
        def arch_x_z(s, behind):
            x = mc[0] + s * (half * 1.02)
            z = z_front + behind + (z_corner - z_front + 0.7) * s * s
            return x, z

        ns = 25
        S = np.linspace(-1.0, 1.0, ns)
        tooth = np.sign(S) * 4.6 * np.abs(S) ** 1.12        # tooth index along the arch (incisors wider)
        for upper in (True, False):
            base = len(pos)
            rows = (-0.75, -0.05, 0.52) if upper else (LOWER_TEETH_EDGE, 0.6, 1.1)   # y offsets from the lip line
            hv = (1.0, 0.55, 0.0) if upper else (0.0, 0.55, 1.0)           # 0 at the biting edge
            for r, y in enumerate(rows):
                for i, s_ in enumerate(S):
                    x, z = arch_x_z(s_, 0.45 if upper else 0.62)
                    ao = (0.95 - 0.6 * abs(s_) ** 1.5) * (0.95 if upper else 0.8)
                    put(np.array([x, mc[1] + y, z]), (ao, ao, ao), (tooth[i], hv[r], 0, 0), 0.0 if upper else 1.0)
            for r in range(len(rows) - 1):
                for i in range(ns - 1):
                    a = base + r * ns + i
                    tris += [(a, a + 1, a + ns + 1), (a, a + ns + 1, a + ns)]
                    kind += [TEETH, TEETH]

        # tongue: a rounded surface on the jaw, lying in the floor behind the lower teeth and
        # falling away towards the throat
        base = len(pos)
        nu, nd = 15, 7
        for jd, d in enumerate(np.linspace(0, 1, nd)):
            for i, s_ in enumerate(np.linspace(-1, 1, nu)):
                x = mc[0] + s_ * half * (0.85 - 0.25 * d)
                hump = 1.0 - s_ * s_
                y = mc[1] + 0.55 - 0.22 * hump + 1.5 * d ** 1.5 + 0.35 * s_ * s_
                z = z_front + 0.85 + 3.2 * d + 0.5 * s_ * s_
                sh = (1.0 - 0.85 * d ** 0.7) * (0.5 + 0.5 * hump)
                groove = 1.0 - 0.15 * np.exp(-(s_ / 0.12) ** 2)
                put(np.array([x, y, z]), (0.70 * sh * groove, 0.33 * sh * groove, 0.33 * sh * groove), (0, 0, 0, 0), 1.0)
        for jd in range(nd - 1):
            for i in range(nu - 1):
                a = base + jd * nu + i
                tris += [(a, a + 1, a + nu + 1), (a, a + nu + 1, a + nu)]
                kind += [FLESH, FLESH]
        return (np.array(pos), np.array(col, np.float32), np.array(aux, np.float32), np.array(tris, int),
                np.array(kind, int), np.array(jaw), np.array(src), np.array(follow))

    # -- motion -------------------------------------------------------------------------------
    def pose_points(self, weights: dict[str, float], pose: Pose) -> tuple[np.ndarray, np.ndarray]:
        """All vertices in the camera frame for ``weights`` and ``pose``.

        Returns
        -------
        positions : (N, 3) cm, left camera frame (render these)
        face : (478, 3) cm, left camera frame (the ground-truth mesh; the first 478 positions)
        """
        rig = self.rig
        face_lin = rig.linear(weights)
        face = rig.apply_jaw(face_lin, rig.face_jaw_weight, weights, sideways=False)   # jawLeft/Right are fields
        delta = face - rig.neutral
        # what the mouth's inside follows of the lips: all of it at the rim; deeper in, not a
        # learned jawOpen field (the jaw bone's turn carries the inside there)
        inner = face_lin - rig.neutral
        jaw_field = None
        if rig.jaw_learned and weights.get("jawOpen"):
            jaw_field = float(weights["jawOpen"]) * rig.fields["jawOpen"]
            inner = inner - jaw_field

        X = self.rest.copy()
        X[: T.N_MESH] = face
        s0, ns = self.shell_first, len(self.shell_src)
        X[s0:s0 + ns] += self.shell_follow[:, None] * delta[self.shell_src]
        m0 = self.mouth_first
        mouth = X[m0:]
        has = self.mouth_src >= 0
        mouth[has] += inner[self.mouth_src[has]] * self.mouth_follow[has, None]
        X[m0:] = rig.apply_jaw(mouth, self.mouth_jaw, weights)
        if jaw_field is not None:
            X[m0:][self.mouth_rim] += jaw_field[self.mouth_src[self.mouth_rim]]

        cam = X @ pose.R.T + pose.t
        # the shell blends towards the body, which takes the head's translation but not its turn
        body = X[s0:s0 + ns] + pose.t
        w = self.shell_skin[:, None]
        cam[s0:s0 + ns] = w * cam[s0:s0 + ns] + (1 - w) * body
        return cam, cam[: T.N_MESH]
