"""The expression rig: ARKit-named shapes as displacement fields on the tracker's mesh.

Each shape is built once per face from a few anatomical anchors (mouth corners, lid margins,
brows, the jaw's hinge) and spread over the skin by harmonic interpolation on the mesh graph
(:func:`.topology.harmonic`): the lips' and lids' openings are holes in the mesh, so an upper lip
never drags the lower one. ``jawOpen`` is a rotation about the hinge (plus the condyle's glide
forwards), blended per vertex by a jaw weight; every other shape is a linear blendshape.
Where the shipped shapes learned from real faces are present (:mod:`.learn`), ``jawOpen`` is
instead their field (lips, chin, jaw line and mouth corners as real faces move them, scaled to
:data:`.jaw.JAW_PARTING_CM`; the jaw bone's turn is fitted to it and carries only the teeth, tongue
and mouth floor), and each blink takes the real faces' motion around the eye (the outer corner's
drop, the skin above the lid following it down, the cheek under the eye rising) while its lid
margins close on the performer's own eye. The jaw's weight, hinge, bone fit and learned field
are in :mod:`.jaw`; the lids' closing and the learned blink in :mod:`.lids`.
With ``fields`` (the ICT FaceKit's shapes transferred onto this head, :mod:`.ict_shapes`: "ict",
independent of MediaPipe) those fields replace the built ones, ``jawOpen`` included (the bone
fitted to it as to the learned one) and every further ARKit shape they bring is driven too.
Units: cm, head frame (x to the performer's left, y down, z into the head; "forward" is −z).

Shapes: jawOpen, jawLeft, jawRight, mouthSmileLeft/Right, mouthFrownLeft/Right, mouthPucker,
mouthLeft/Right, cheekPuff, eyeBlinkLeft/Right, eyeSquintLeft/Right, eyeWideLeft/Right,
browOuterUpLeft/Right, browInnerUp, browDownLeft/Right. Pure numpy/scipy.
"""
from __future__ import annotations

import numpy as np

from . import jaw, learn, lids, topology as T
from .jaw import JAW_GLIDE_CM, JAW_OPEN_DEG, JAW_PARTING_CM, JAW_SIDE_CM  # noqa: F401  (re-exported)
from .lids import BLINK, BLINK_CORNER_SHARE, BLINK_LEARNED_GAIN  # noqa: F401  (re-exported)

JAW_CORNERS_IN = 0.4               # each mouth corner comes in this far (cm) at jawOpen = 1
SIDES = {"Left": ("left", 1.0), "Right": ("right", -1.0)}      # ARKit suffix → (side, x sign)
# The shapes the rig drives (ARKit names); any other name in a script is accepted and ignored.
SHAPES = ("jawOpen", "jawLeft", "jawRight", "mouthSmileLeft", "mouthSmileRight", "mouthFrownLeft",
          "mouthFrownRight", "mouthPucker", "mouthLeft", "mouthRight", "cheekPuff", "eyeBlinkLeft",
          "eyeBlinkRight", "eyeSquintLeft", "eyeSquintRight", "eyeWideLeft", "eyeWideRight",
          "browOuterUpLeft", "browOuterUpRight", "browInnerUp", "browDownLeft", "browDownRight")
# Where the shapes come from (``Rig(fields=...)``, ``Performer(shapes=...)``), as every report labels them.
SHAPE_SOURCES = {"builtin": "builtin shapes (hand-built; jawOpen and blinks learned from MediaPipe)",
                 "ict": "ICT shapes (the ICT FaceKit's, independent of MediaPipe)"}


class Rig:
    """Shapes for one face.

    Parameters
    ----------
    neutral : (478, 3)
        The face at rest (head frame, cm).
    tris : (852, 3)
        The tessellation.
    """

    def __init__(self, neutral: np.ndarray, tris: np.ndarray, learned: dict | None = None,
                 fields: dict[str, np.ndarray] | None = None):
        self.neutral = np.asarray(neutral, float)
        self.learned = learn.shapes() if learned is None else learned
        self.n = len(self.neutral)
        self.edges = T.edges(tris)
        self.L = T.laplacian(T.N_SURFACE, self.edges)
        lengths = np.linalg.norm(self.neutral[self.edges[:, 0]] - self.neutral[self.edges[:, 1]], axis=1)
        self.lengths = lengths
        self.fields: dict[str, np.ndarray] = {}
        self._build()
        self.source = "builtin"
        if fields is not None:
            self.fields = {k: np.asarray(v, float) for k, v in fields.items()}
            self.face_jaw_weight = np.zeros(self.n)
            self.jaw_fit = jaw.fit_bone(self.neutral, self.jaw_pivot, self.fields["jawOpen"])
            self.source = "ict"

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

        # jaw: weights and hinge (:mod:`.jaw`)
        self.jaw_weight = jaw.weight(P, self.L, mouth_c, half_w)
        self.jaw_pivot = jaw.pivot(P)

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
            brow = T.BROWS[side]
            closed = lids.closed(P, up, lo, brow)                   # (:mod:`.lids`)
            region = self.near(list(up) + list(lo), 0.9)
            if "eyeBlink" + suffix in self.learned:
                self.fields["eyeBlink" + suffix] = lids.learned_blink(self.learned["eyeBlink" + suffix], closed,
                                                                      up, lo, self.harmonic, self.near)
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
            self.fields["jawOpen"] = jaw.learned_field(P, self.learned["jawOpen"], mouth_c, half_w, self.harmonic)
            self.face_jaw_weight = np.zeros(self.n)
            self.jaw_fit = jaw.fit_bone(self.neutral, self.jaw_pivot, self.fields["jawOpen"])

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

    # -- use ----------------------------------------------------------------------------
    @property
    def shapes(self) -> tuple[str, ...]:
        return tuple(sorted(self.fields))

    def jaw_transform(self, weights: dict[str, float]) -> tuple[np.ndarray, np.ndarray]:
        """``(R, t)`` of the jaw bone (head frame): ``x' = R x + t`` for a fully jaw-bound point."""
        a = float(np.clip(weights.get("jawOpen", 0.0), 0.0, 1.0))
        deg, glide = self.jaw_fit
        R = jaw.rot_x(deg * a)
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
