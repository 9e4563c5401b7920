"""The expression rig: ARKit-named shapes as displacement fields on the tracker's mesh.

Each shape is built once per face from a few anatomical anchors (mouth corners, lid margins,
brows, the jaw's hinge) and spread over the skin by harmonic interpolation on the mesh graph
(:func:`.topology.harmonic`): the lips' and lids' openings are holes in the mesh, so an upper lip
never drags the lower one. ``jawOpen`` is a rotation about the hinge (plus the condyle's glide
forwards), blended per vertex by a jaw weight; every other shape is a linear blendshape.
Where the shipped shapes learned from real faces are present (:mod:`.learn`), ``jawOpen`` is
instead their field (lips, chin, jaw line and mouth corners as real faces move them, scaled to
:data:`JAW_PARTING_CM`; the jaw bone's turn is fitted to it and carries only the teeth, tongue
and mouth floor), and each blink takes the real faces' motion around the eye (the outer corner's
drop, the skin above the lid following it down, the cheek under the eye rising) while its lid
margins close on the performer's own eye.
Units: cm, head frame (x to the performer's left, y down, z into the head; "forward" is −z).

Shapes: jawOpen, jawLeft, jawRight, mouthSmileLeft/Right, mouthFrownLeft/Right, mouthPucker,
mouthLeft/Right, cheekPuff, eyeBlinkLeft/Right, eyeSquintLeft/Right, eyeWideLeft/Right,
browOuterUpLeft/Right, browInnerUp, browDownLeft/Right. Pure numpy/scipy.
"""
from __future__ import annotations

import math

import numpy as np

from . import learn, topology as T

JAW_OPEN_DEG = 16.0                # the jaw's turn at jawOpen = 1 (with the glide: ≈ 3.5 cm between the lips)
JAW_SIDE_CM = 0.9                  # the jaw's shift at jawLeft/jawRight = 1
JAW_CORNERS_IN = 0.4               # each mouth corner comes in this far (cm) at jawOpen = 1
JAW_GLIDE_CM = (0.0, 1.9, -1.0)    # the condyles' glide at jawOpen = 1 (down and forwards)
# Closed lids meet at the lower lid (line: fraction of the opening above it), the upper lid a
# little past it (overshoot, cm) so no slit of eye remains; forward: how far the lid comes out.
BLINK = {"line": -0.02, "overshoot": 0.07, "forward": 0.0}
# With the learned shapes: the parting of the inner lips at jawOpen = 1 (cm; the real faces'
# widest frames here part them by 1.7 cm, a wide-open mouth by 4 or more), and the gain on the
# real faces' motion around a closing eye (1: as far as the real blinks went, per full closing).
JAW_PARTING_CM = 4.0
BLINK_LEARNED_GAIN = 1.5
BLINK_CORNER_SHARE = (0.6, 0.3)    # how much of a corner's motion the next two margin points take
SIDES = {"Left": ("left", 1.0), "Right": ("right", -1.0)}      # ARKit suffix → (side, x sign)
# The shapes the rig drives (ARKit names); any other name in a script is accepted and ignored.
SHAPES = ("jawOpen", "jawLeft", "jawRight", "mouthSmileLeft", "mouthSmileRight", "mouthFrownLeft",
          "mouthFrownRight", "mouthPucker", "mouthLeft", "mouthRight", "cheekPuff", "eyeBlinkLeft",
          "eyeBlinkRight", "eyeSquintLeft", "eyeSquintRight", "eyeWideLeft", "eyeWideRight",
          "browOuterUpLeft", "browOuterUpRight", "browInnerUp", "browDownLeft", "browDownRight")


def _rot_x(deg: float) -> np.ndarray:
    a = math.radians(deg)
    return np.array([[1, 0, 0], [0, math.cos(a), -math.sin(a)], [0, math.sin(a), math.cos(a)]])


class Rig:
    """Shapes for one face.

    Parameters
    ----------
    neutral : (478, 3)
        The face at rest (head frame, cm).
    tris : (852, 3)
        The tessellation.
    """

    def __init__(self, neutral: np.ndarray, tris: np.ndarray, learned: dict | None = None):
        self.neutral = np.asarray(neutral, float)
        self.learned = learn.shapes() if learned is None else learned
        self.n = len(self.neutral)
        self.edges = T.edges(tris)
        self.L = T.laplacian(T.N_SURFACE, self.edges)
        lengths = np.linalg.norm(self.neutral[self.edges[:, 0]] - self.neutral[self.edges[:, 1]], axis=1)
        self.lengths = lengths
        self.fields: dict[str, np.ndarray] = {}
        self._build()

    # -- helpers ------------------------------------------------------------------------
    def near(self, sources, radius_cm: float) -> np.ndarray:
        d = T.graph_distance(T.N_SURFACE, self.edges, sources, self.lengths)
        return d <= radius_cm

    def harmonic(self, fixed: dict[int, np.ndarray], region: np.ndarray) -> np.ndarray:
        """Displacements ``(478, 3)``: ``fixed`` where given, 0 outside ``region``, harmonic
        in between (on the 468 surface vertices; the iris points do not move)."""
        cons = {int(k): np.asarray(v, float) for k, v in fixed.items()}
        for v in np.nonzero(~region)[0]:
            cons.setdefault(int(v), np.zeros(3))
        out = np.zeros((self.n, 3))
        out[: T.N_SURFACE] = T.harmonic(self.L, cons, T.N_SURFACE)
        return out

    def _gauss(self, centre, sigma, region=None) -> np.ndarray:
        d2 = np.sum((self.neutral - centre) ** 2, axis=1)
        g = np.exp(-d2 / (2 * sigma * sigma))
        g[T.N_SURFACE:] = 0.0
        if region is not None:
            g = g * region
        return g

    # -- the shapes ---------------------------------------------------------------------
    def _build(self) -> None:
        P = self.neutral
        mouth_c = P[[13, 14]].mean(axis=0)
        half_w = 0.5 * float(np.linalg.norm(P[61] - P[291]))
        eye_h = {side: float(np.mean(P[list(e["lower"][2:-2]), 1] - P[list(e["upper"][2:-2]), 1]))
                 for side, e in T.EYES.items()}
        self.mouth_centre, self.mouth_half_width, self.eye_height = mouth_c, half_w, eye_h
        oval = list(T.FACE_OVAL)
        nose_base_y = float(P[2, 1])

        # jaw: weights and hinge. The lower lip follows the jaw fully at its middle and less
        # towards the corners, so the opening is an oval rather than a box.
        w = {}
        for v in T.LOWER_INNER_LIP[1:-1] + T.LOWER_OUTER_LIP[1:-1]:
            u = min(1.0, abs(P[v, 0] - mouth_c[0]) / half_w)
            w[v] = 1.0 - 0.5 * u ** 2.2
        w.update({v: 0.0 for v in T.UPPER_INNER_LIP[1:-1] + T.UPPER_OUTER_LIP[1:-1]})
        w.update({78: 0.35, 308: 0.35, 61: 0.3, 291: 0.3})
        # along the jaw line, from the chin (all the way) to the jaw's angle (hardly at all:
        # it sits near the hinge, and the skin there slides over the bone)
        along = {152: 1.0, 148: 1.0, 377: 1.0, 176: 0.9, 400: 0.9, 149: 0.72, 378: 0.72, 150: 0.5, 379: 0.5,
                 136: 0.3, 365: 0.3, 172: 0.15, 397: 0.15, 58: 0.05, 288: 0.05, 132: 0.0, 361: 0.0, 93: 0.0, 323: 0.0}
        w.update(along)
        for v in oval:
            w.setdefault(v, 0.0)
        for v in range(T.N_SURFACE):
            if P[v, 1] < nose_base_y and v not in w:
                w[v] = 0.0
        jw = T.harmonic(self.L, w, T.N_SURFACE)[:, 0]
        self.jaw_weight = np.zeros(self.n)
        self.jaw_weight[: T.N_SURFACE] = np.clip(jw, 0.0, 1.0)
        # the jaw turns about the condyles (between the eyes' and the nose tip's level, about
        # 0.63 face widths behind the nose tip) while they glide forwards: the lower lip goes
        # down, the chin further down and a little back
        width = float(np.linalg.norm(P[234] - P[454]))
        eye_y = float(P[[33, 133, 263, 362], 1].mean())
        self.jaw_pivot = np.array([0.0, 0.5 * (eye_y + float(P[T.NOSE_TIP, 1])),
                                   float(P[T.NOSE_TIP, 2]) + 0.63 * width])

        # smiles and frowns
        lips = [T.UPPER_INNER_LIP, T.LOWER_INNER_LIP, T.UPPER_OUTER_LIP, T.LOWER_OUTER_LIP]
        keep_zero = {v: np.zeros(3) for v in oval + [1, 2, 4, 5, 195, 168, 6]}
        for suffix, (side, sx) in SIDES.items():
            corner = 291 if sx > 0 else 61
            other = 61 if sx > 0 else 291
            e = T.EYES[side]
            for name, D, cheek_up, lid_up in (("mouthSmile", np.array([0.55 * sx, -0.62, 0.35]), 0.35, 0.10),
                                              ("mouthFrown", np.array([0.15 * sx, 0.45, 0.05]), -0.05, 0.0)):
                fixed = dict(keep_zero)
                for loop in lips:
                    for v in loop:
                        u = (P[v, 0] - mouth_c[0]) / half_w * sx         # 1 at this corner, -1 at the other
                        fixed[v] = D * max(0.0, u) ** 1.6
                fixed[corner] = D
                fixed[other] = np.zeros(3)
                if name == "mouthSmile":        # a broad smile parts the lips over the upper teeth
                    for loop, lift_y in ((T.UPPER_INNER_LIP, -0.16), (T.LOWER_INNER_LIP, 0.10)):
                        for v in loop[1:-1]:
                            u = (P[v, 0] - mouth_c[0]) / half_w * sx
                            fixed[v] = fixed[v] + np.array([0.0, lift_y * 0.5 * (1 - abs(u) ** 2), 0.0])
                for v in e["lower"][1:-1]:
                    fixed[v] = np.array([0.0, -lid_up * eye_h[side] / 0.8, 0.0])
                for v in e["upper"]:
                    fixed[v] = np.zeros(3)
                region = self.near([corner], 4.5) | self.near(list(e["lower"]), 0.6)
                f = self.harmonic(fixed, region)
                cheek_c = 0.5 * (P[corner] + P[e["lower"][0]]) + np.array([0.6 * sx, 0.0, 0.0])
                g = self._gauss(cheek_c, 1.3)
                f += g[:, None] * np.array([0.0, -cheek_up, -0.4 * cheek_up])
                self.fields[name + suffix] = f

            # blink, squint, wide
            up, lo = np.array(e["upper"]), np.array(e["lower"])
            closed = {}
            for v in up[1:-1]:
                y_lo = np.interp(P[v, 0], *self._sorted_x(P[lo]))
                target_y = y_lo - BLINK["line"] * (y_lo - P[v, 1])
                closed[v] = np.array([0.0, target_y - P[v, 1] + BLINK["overshoot"], -BLINK["forward"]])
            for v in lo[1:-1]:
                y_up = np.interp(P[v, 0], *self._sorted_x(P[up]))
                closed[v] = np.array([0.0, -(BLINK["line"] - 0.02) * (P[v, 1] - y_up), 0.0])
            closed[int(up[0])] = closed[int(up[-1])] = np.zeros(3)
            brow = T.BROWS[side]
            for v in brow["upper"] + brow["lower"]:
                closed[v] = np.zeros(3)
            region = self.near(list(up) + list(lo), 0.9)
            if "eyeBlink" + suffix in self.learned:
                self.fields["eyeBlink" + suffix] = self._learned_blink(suffix, closed, up, lo)
            else:
                self.fields["eyeBlink" + suffix] = self.harmonic(closed, region)
            squint = {v: d * (0.25 if d[1] > 0 else 1.6) for v, d in closed.items()}
            squint.update({v: np.zeros(3) for v in brow["upper"] + brow["lower"]})
            self.fields["eyeSquint" + suffix] = self.harmonic(squint, region)
            wide = {int(v): np.array([0.0, -0.3 * eye_h[side], -0.03]) for v in up[1:-1]}
            wide.update({int(v): np.zeros(3) for v in lo})
            wide.update({v: np.zeros(3) for v in brow["upper"] + brow["lower"]})
            self.fields["eyeWide" + suffix] = self.harmonic(wide, region)

            # brows
            bro = brow["upper"] + brow["lower"]
            xs = P[list(bro), 0]
            x_out, x_in = xs.max() if sx > 0 else xs.min(), xs.min() if sx > 0 else xs.max()
            outer = {}
            down = {}
            for v in bro:
                a = (P[v, 0] - x_in) / (x_out - x_in)          # 0 inner end .. 1 outer end
                outer[v] = np.array([0.05 * sx * a, -0.85 * (0.25 + 0.75 * a), 0.0])
                down[v] = np.array([-0.22 * sx * (1 - a), 0.45 + 0.15 * (1 - a), -0.05])
            for v in list(up) + list(lo):
                outer.setdefault(int(v), np.zeros(3))
                down.setdefault(int(v), np.zeros(3))
            region_b = self.near(list(bro), 3.2)
            for v in (10, 338, 109, 297, 67, 332, 103):
                outer[v] = np.zeros(3)
            self.fields["browOuterUp" + suffix] = self.harmonic(outer, region_b)
            self.fields["browDown" + suffix] = self.harmonic(down, region_b)

            # jaw and mouth sideways
            self.fields["jaw" + suffix] = self.jaw_weight[:, None] * np.array([JAW_SIDE_CM * sx, 0.0, 0.0])
            mouth = {v: np.array([0.6 * sx, 0.0, 0.0]) for loop in lips for v in loop}
            mouth.update({v: np.zeros(3) for v in oval})
            self.fields["mouth" + suffix] = self.harmonic(mouth, self.near([13, 14], 3.5))

        # inner brows
        inner = {}
        for side, sx in (("left", 1.0), ("right", -1.0)):
            brow = T.BROWS[side]
            bro = brow["upper"] + brow["lower"]
            xs = P[list(bro), 0]
            x_out, x_in = (xs.max(), xs.min()) if sx > 0 else (xs.min(), xs.max())
            for v in bro:
                a = (P[v, 0] - x_in) / (x_out - x_in)
                inner[v] = np.array([-0.08 * sx * (1 - a), -0.75 * (1 - a) ** 1.5, 0.0])
            for v in T.EYES[side]["upper"] + T.EYES[side]["lower"]:
                inner[v] = np.zeros(3)
        for v in (10, 338, 109, 297, 67, 332, 103):
            inner[v] = np.zeros(3)
        self.fields["browInnerUp"] = self.harmonic(inner, self.near([9, 107, 336], 3.5))

        # the lips as the jaw opens (its rotation is applied on top): the corners come in a
        # little and the upper lip lifts off the teeth
        jo = {}
        for loop in (T.UPPER_INNER_LIP, T.UPPER_OUTER_LIP):
            for v in loop[1:-1]:
                u = (P[v, 0] - mouth_c[0]) / half_w
                jo[v] = np.array([-0.08 * u, -0.14 * (1 - u * u), 0.0])
        for v, sx in ((61, -1), (78, -1), (291, 1), (308, 1)):
            jo[v] = np.array([-JAW_CORNERS_IN * sx, 0.0, 0.0])
        jo.update({v: np.zeros(3) for v in oval + [1, 2, 4]})
        self.fields["jawOpen"] = self.harmonic(jo, self.near([13, 14, 61, 291], 2.5))
        # the face's own jaw weight: with a learned jawOpen the field is the whole motion
        self.face_jaw_weight = self.jaw_weight
        self.jaw_fit = (JAW_OPEN_DEG, np.asarray(JAW_GLIDE_CM, float))
        self.jaw_learned = "jawOpen" in self.learned
        if self.jaw_learned:
            self.fields["jawOpen"] = self._learned_jaw()
            self.face_jaw_weight = np.zeros(self.n)
            self.jaw_fit = self._fit_jaw_bone(self.fields["jawOpen"])

        # pucker: lips gather to the centre and come forwards
        pk = {}
        for loop in lips:
            for v in loop:
                u = (P[v, 0] - mouth_c[0]) / half_w
                pk[v] = np.array([-0.38 * (P[v, 0] - mouth_c[0]), 0.0, -0.55 - 0.25 * (1 - abs(u))])
        pk.update({v: np.zeros(3) for v in oval + [1, 2, 4]})
        self.fields["mouthPucker"] = self.harmonic(pk, self.near([13, 14, 61, 291], 2.6))

        # cheek puff: both cheeks out and forwards
        puff = np.zeros((self.n, 3))
        for sx, corner in ((1.0, 291), (-1.0, 61)):
            c = 0.5 * (P[corner] + P[323 if sx > 0 else 93]) + np.array([0, 0.3, 0])
            g = self._gauss(c, 1.5)
            puff += g[:, None] * np.array([0.75 * sx, 0.0, -0.35])
        mouth_lock = self._gauss(mouth_c, 0.9)
        puff *= (1 - mouth_lock)[:, None]
        self.fields["cheekPuff"] = puff

    # -- shapes learned from real faces (:mod:`.learn`) ---------------------------------------
    def _learned_jaw(self) -> np.ndarray:
        """``jawOpen`` from real faces: their field (cm per cm of parting) at
        :data:`JAW_PARTING_CM`, spread harmonically to zero at the eyes' level. What hangs from
        the jaw (lower lip, chin, corners, cheeks) goes on as far as the parting; the upper
        lip's middle, which hangs from the skull, only as far as in the widest real frame, and
        along the lip it joins the corners' drop (as a wide-open mouth is an oval, not a box)."""
        P = self.neutral
        L = self.learned["jawOpen"]
        at = {int(v): d for v, d in zip(L.vertices, L.delta)}
        held = min(JAW_PARTING_CM, L.measure_max)
        # the lower lip's drop for a parting of JAW_PARTING_CM, the upper lip's being held
        up, lo = (at.get(v, np.zeros(3))[1] for v in (13, 14))
        full = (JAW_PARTING_CM + held * up) / lo if lo > 0 else JAW_PARTING_CM
        fixed = {v: full * d for v, d in at.items()}
        mc, half = self.mouth_centre, self.mouth_half_width
        upper_lip = set(T.UPPER_OUTER_LIP + T.UPPER_INNER_LIP)
        for v in range(T.N_SURFACE):              # the skin between the nose and the upper lip
            if (v in fixed and v not in upper_lip and abs(P[v, 0] - mc[0]) < 0.4 * half
                    and P[2, 1] <= P[v, 1] < P[0, 1]):
                fixed[v] = fixed[v] * held / full
        for lip, corner in ((T.UPPER_OUTER_LIP, (61, 291)), (T.UPPER_INNER_LIP, (78, 308))):
            for v in lip[1:-1]:
                if v not in fixed:
                    continue
                r = min(1.0, abs(P[v, 0] - mc[0]) / half)
                c = fixed.get(corner[0] if P[v, 0] < mc[0] else corner[1], np.zeros(3))
                own = fixed[v] * held / full
                fixed[v] = np.array([own[0], own[1] + (c[1] - own[1]) * r * r, own[2]])
        lids = [v for e in T.EYES.values() for v in e["lower"]]
        above = P[: T.N_SURFACE, 1] < P[lids, 1].max()
        for v in np.nonzero(above)[0]:
            fixed.setdefault(int(v), np.zeros(3))
        return self.harmonic(fixed, np.ones(T.N_SURFACE, bool))

    def _learned_blink(self, suffix, closed, up, lo) -> np.ndarray:
        """A blink: the lid margins close on this eye (``closed``), the corners and the skin
        around follow the real faces' blinks; zero beyond the learned region."""
        L = self.learned["eyeBlink" + suffix]
        idx, delta = L.vertices, L.delta
        fixed = {int(v): BLINK_LEARNED_GAIN * d for v, d in zip(idx, delta)}
        corners = {int(up[0]): fixed.get(int(up[0]), np.zeros(3)), int(up[-1]): fixed.get(int(up[-1]), np.zeros(3))}
        for v in list(up[1:-1]) + list(lo[1:-1]):
            fixed[int(v)] = closed[int(v)] + np.array([fixed.get(int(v), np.zeros(3))[0], 0.0, 0.0])
        # the margins next to the corners go with them (the lid's ends are the corners' own)
        for loop in (up, lo):
            for end, nxt in ((0, (1, 2)), (-1, (-2, -3))):
                for k, share in zip(nxt, BLINK_CORNER_SHARE):
                    fixed[int(loop[k])] = fixed[int(loop[k])] + share * corners[int(loop[end])]
        region = np.zeros(T.N_SURFACE, bool)
        region[idx[idx < T.N_SURFACE]] = True
        region[list(up) + list(lo)] = True
        return self.harmonic(fixed, region | self.near(list(up) + list(lo), 0.5))

    def _fit_jaw_bone(self, field: np.ndarray) -> tuple[float, np.ndarray]:
        """``(degrees, glide)`` of the jaw bone's turn about :attr:`jaw_pivot` that best carries
        the lower lip's middle and the chin as ``field`` (jawOpen = 1) moves them: what the
        teeth, tongue and mouth floor ride on."""
        pts = [14, 87, 317, 178, 402, 17, 84, 314, 152, 148, 377]
        wts = np.array([2.0, 2, 2, 1, 1, 1, 1, 1, 1, 1, 1])
        P, target = self.neutral[pts], field[pts]
        best = None
        for deg in np.linspace(0.0, 40.0, 401):
            R = _rot_x(deg)
            moved = (P - self.jaw_pivot) @ R.T + self.jaw_pivot - P
            glide = np.average(target - moved, axis=0, weights=wts)
            glide[0] = 0.0
            err = float(np.sum(wts[:, None] * (moved + glide - target) ** 2))
            if best is None or err < best[0]:
                best = (err, float(deg), glide)
        return best[1], best[2]

    @staticmethod
    def _sorted_x(pts):
        o = np.argsort(pts[:, 0])
        return pts[o, 0], pts[o, 1]

    # -- use ----------------------------------------------------------------------------
    @property
    def shapes(self) -> tuple[str, ...]:
        return tuple(sorted(self.fields))

    def jaw_transform(self, weights: dict[str, float]) -> tuple[np.ndarray, np.ndarray]:
        """``(R, t)`` of the jaw bone (head frame): ``x' = R x + t`` for a fully jaw-bound point."""
        a = float(np.clip(weights.get("jawOpen", 0.0), 0.0, 1.0))
        deg, glide = self.jaw_fit
        R = _rot_x(deg * a)
        t = self.jaw_pivot - R @ self.jaw_pivot + a * glide
        return R, t

    def linear(self, weights: dict[str, float]) -> np.ndarray:
        """The neutral face plus the linear shapes of ``weights`` (the jaw's turn not applied)."""
        P = self.neutral.copy()
        for k, v in weights.items():
            f = self.fields.get(k)
            if f is not None and v:
                P += float(v) * f
        return P

    def deform(self, weights: dict[str, float]) -> np.ndarray:
        """The face ``(478, 3)`` with ``weights`` (ARKit names, 0..1; unknown names ignored)."""
        return self.apply_jaw(self.linear(weights), self.face_jaw_weight, weights, sideways=False)

    def apply_jaw(self, pts: np.ndarray, jaw_weight: np.ndarray, weights: dict[str, float],
                  sideways: bool = True) -> np.ndarray:
        """Move points ``(N, 3)`` bound to the jaw by ``jaw_weight`` ``(N,)``: its turn and glide
        (jawOpen) and, with ``sideways``, its shift (jawLeft/Right; the face has those as fields)."""
        if not (weights.get("jawOpen") or (sideways and (weights.get("jawLeft") or weights.get("jawRight")))):
            return pts
        R, t = self.jaw_transform(weights)
        moved = pts @ R.T + t
        if sideways:
            side = float(weights.get("jawLeft", 0.0)) - float(weights.get("jawRight", 0.0))
            moved = moved + np.array([JAW_SIDE_CM * side, 0.0, 0.0])
        return pts + jaw_weight[:, None] * (moved - pts)
