"""Expression weights from metric geometry: the thesis' distance-ratio rules (Table 3.1,
eq. 3.2–3.4) in the ARKit vocabulary, extended with rules for the poses the thesis' artist made
but never drove (mouth press, cheek puff, angry brows, flared nose, jaw and mouth sideways,
pucker/funnel, eye gaze from the iris points, ...).

Two layers:

- **Features**: scalars measured on the face in the *head frame* (after the rigid head pose is
  removed, so turning the head changes nothing): a distance between two point groups (cm), or
  the signed offset of one group from another along a head axis (cm), or such an offset divided
  by a reference length (unitless, the iris). Head frame axes (:func:`ez3d.solver.core.headpose.head_frame`):
  x towards the performer's left, y down the face, z into the head (away from the cameras).
- **Rules**: a rule reads one feature and drives one or more ARKit shapes with the thesis' ratio
  ``w = (f − neutral)/(peak − neutral)`` clipped to 0..1, where ``neutral`` and ``peak`` are the
  performer's calibrated values of that feature (one row of the calibration table, the thesis'
  Table 4.5 for its six poses). A rule whose peak lies below its neutral (closing an eye) comes out
  right by the same formula: this replaces the thesis' separate eq. 3.3 and its absolute value
  (which made a distance *below* neutral look like an expression). Two rules may share a feature
  in opposite directions (lid distance: ``left_eye`` closes, ``left_eye_wide`` opens wide).

``mouthClose`` (lips together while the jaw is open) is derived: jaw drop minus lip gap.

Pure numpy: no I/O.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from . import visibility

# -- features ---------------------------------------------------------------------------------
IBUG, MESH = "ibug", "mesh"


@dataclass(frozen=True)
class Feature:
    """A scalar on the head-frame face.

    ``a``/``b``: point groups (each averaged) in ``space`` (``ibug``: the 68 iBUG points, ``mesh``:
    the tracker's 478 points). ``axis`` None: the Euclidean distance |a − b|; 0/1/2: the signed
    offset (a − b) along head x/y/z. ``per``: optional pair of groups whose distance divides the
    value (makes it unitless, e.g. the iris offset per eye width).
    """

    name: str
    a: tuple[int, ...]
    b: tuple[int, ...]
    axis: int | None = None
    space: str = IBUG
    per: tuple[tuple[int, ...], tuple[int, ...]] | None = None
    unit: str = "cm"

    def value(self, pts68: np.ndarray, mesh: np.ndarray | None) -> float:
        p = pts68 if self.space == IBUG else mesh
        if p is None:
            return float("nan")
        d = p[list(self.a)].mean(axis=0) - p[list(self.b)].mean(axis=0)
        v = float(np.linalg.norm(d)) if self.axis is None else float(d[self.axis])
        if self.per is not None:
            ref = float(np.linalg.norm(p[list(self.per[0])].mean(axis=0) - p[list(self.per[1])].mean(axis=0)))
            v = v / ref if ref > 1e-6 else float("nan")
        return v


# Midline of the face: the nose bridge (iBUG 27–30), where sideways offsets are measured from.
_MID = (27, 28, 29, 30)
# Iris centres in the tracker's mesh (468: the performer's right iris, 473: the left one) and the
# eye corners they are measured against.
_IRIS_R, _IRIS_L = (468,), (473,)
_EYE_R, _EYE_L = (33, 133), (362, 263)

FEATURES: dict[str, Feature] = {f.name: f for f in (
    # the thesis' six (Table 3.1; eyes: mean of both lid pairs, steadier than one)
    Feature("lip_width", (54,), (48,)),
    Feature("lip_gap", (62,), (66,)),
    Feature("brow_left", (24,), (42,)),
    Feature("brow_right", (19,), (39,)),
    Feature("lid_left", (43, 44), (47, 46)),
    Feature("lid_right", (37, 38), (41, 40)),
    # new ones
    Feature("corner_left", (54,), (45,)),            # mouth corner ↔ outer eye corner: smiling shortens it
    Feature("corner_right", (48,), (36,)),
    Feature("corner_drop_left", (54,), (62, 66), axis=1),   # corner below the lips' centre: frown
    Feature("corner_drop_right", (48,), (62, 66), axis=1),
    Feature("brow_inner", (21, 22), (39, 42)),      # inner brows ↔ inner eye corners
    Feature("brow_inner_left", (22,), (42,)),
    Feature("brow_inner_right", (21,), (39,)),
    Feature("jaw_drop", (8,), (33,)),               # chin ↔ nose base: the jaw, whatever the lips do
    Feature("lip_thick_left", (52, 65), (63, 56)),  # upper + lower lip thickness, left half
    Feature("lip_thick_right", (50, 67), (61, 58)),
    Feature("cheek_width", (425,), (205,), space=MESH),
    Feature("cheek_forward", (205, 425), (1, 4, 168, 6), axis=2, space=MESH),
    Feature("sneer_left", (35,), (42,)),            # nostril wing ↔ inner eye corner
    Feature("sneer_right", (31,), (39,)),
    Feature("upper_lip_left", (52,), (35,)),        # upper lip ↔ nostril: raising the lip shortens it
    Feature("upper_lip_right", (50,), (31,)),
    Feature("jaw_side", (8,), _MID, axis=0),        # chin sideways (+: performer's left)
    Feature("jaw_forward", (8,), _MID, axis=2),     # chin forwards (−: towards the cameras)
    Feature("mouth_side", (48, 54), _MID, axis=0),  # mouth sideways
    Feature("lip_forward", (51, 57, 62, 66), _MID, axis=2),   # lips forwards (pucker/funnel)
    Feature("lower_lid_left", (46, 47), (42, 45), axis=1),    # lower lid above the corners: squint
    Feature("lower_lid_right", (40, 41), (36, 39), axis=1),
    Feature("gaze_left_x", _IRIS_L, _EYE_L, axis=0, space=MESH, per=(_EYE_L[:1], _EYE_L[1:]), unit="eye widths"),
    Feature("gaze_left_y", _IRIS_L, _EYE_L, axis=1, space=MESH, per=(_EYE_L[:1], _EYE_L[1:]), unit="eye widths"),
    Feature("gaze_right_x", _IRIS_R, _EYE_R, axis=0, space=MESH, per=(_EYE_R[:1], _EYE_R[1:]), unit="eye widths"),
    Feature("gaze_right_y", _IRIS_R, _EYE_R, axis=1, space=MESH, per=(_EYE_R[:1], _EYE_R[1:]), unit="eye widths"),
)}


def features(pts68: np.ndarray, mesh: np.ndarray | None = None, which=None) -> dict[str, float]:
    """``{feature: value}`` for head-frame points: ``pts68`` ``(68, 3)`` cm and optionally the
    tracker's ``mesh`` ``(478, 3)`` cm (features on the mesh are NaN without it). The thesis' six
    distances are also given under its pose names (``smile``, ``open_mouth``, ``left_brow``, …:
    Table 3.1's ``{pose: cm}``, which ``ez3d solve`` reports). Each value is
    :meth:`Feature.value`'s, all features of a point set computed at once."""
    values = {**_IBUG_TABLE.values(pts68), **_MESH_TABLE.values(mesh)}
    names = FEATURES if which is None else [FEATURES[n].name for n in which]
    out = {n: values[n] for n in names}
    for r in THESIS_RULES:
        if r.feature in out:
            out.setdefault(r.name, out[r.feature])
    return out


_ONES3 = np.ones(3)


class _FeatureTable:
    """The features of one point set, as index arrays: every group's mean in one gather and one
    sum per group (the same sums as :meth:`Feature.value`'s means), then the differences."""

    def __init__(self, feats):
        self.names = [f.name for f in feats]
        groups: dict[tuple[int, ...], int] = {}

        def group(g):
            return groups.setdefault(tuple(g), len(groups))

        ab = [(group(f.a), group(f.b)) for f in feats]
        per = [(k, group(f.per[0]), group(f.per[1])) for k, f in enumerate(feats) if f.per is not None]
        order = sorted(groups, key=groups.get)
        self.index = np.array([i for g in order for i in g], int)
        self.starts = np.cumsum([0] + [len(g) for g in order[:-1]])
        self.counts = np.array([len(g) for g in order], float)[:, None]
        self.a, self.b = (np.array(c, int) for c in zip(*ab)) if ab else (np.zeros(0, int),) * 2
        self.axis = [f.axis for f in feats]
        self.per_of = [k for k, _, _ in per]                   # the features divided by a length,
        self.per_a = np.array([i for _, i, _ in per], int)     # the length's groups
        self.per_b = np.array([j for _, _, j in per], int)

    def values(self, p: np.ndarray | None) -> dict[str, float]:
        if p is None or not self.names:
            return dict.fromkeys(self.names, float("nan"))
        means = np.add.reduceat(p[self.index], self.starts, axis=0) / self.counts
        d = means[self.a] - means[self.b]
        dist = np.sqrt((d * d) @ _ONES3).tolist()
        rows = d.tolist()
        v = [dist[k] if ax is None else rows[k][ax] for k, ax in enumerate(self.axis)]
        if self.per_of:
            e = means[self.per_a] - means[self.per_b]
            for k, ref in zip(self.per_of, np.sqrt((e * e) @ _ONES3).tolist()):
                v[k] = v[k] / ref if ref > 1e-6 else float("nan")
        return dict(zip(self.names, v))


_IBUG_TABLE = _FeatureTable([f for f in FEATURES.values() if f.space == IBUG])
_MESH_TABLE = _FeatureTable([f for f in FEATURES.values() if f.space != IBUG])


# -- rules ------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Rule:
    """One row of the calibration table: ``feature`` drives ``shapes`` from ``neutral`` to
    ``peak`` (the defaults here; a performer's calibration replaces them).

    ``rest`` says where the resting face sits in the feature's range, for auto-calibration:
    ``low`` (the feature only grows: a mouth opens), ``high`` (it only shrinks: an eye closes) or
    ``mid`` (it moves both ways: the lip width grows in a smile and shrinks in a pucker).
    ``thesis``: one of Table 3.1's six.
    """

    name: str
    feature: str
    shapes: tuple[str, ...]
    neutral: float
    peak: float
    rest: str = "low"
    thesis: bool = False

    @property
    def pose(self) -> str:
        """The row's name, as the thesis called its poses (Table 3.1)."""
        return self.name

    @property
    def min_span(self) -> float:
        """The smallest |peak − neutral| a calibration may set: a quarter of the default span
        (below it, noise would drive the shape)."""
        return 0.25 * abs(self.peak - self.neutral)


RULES: tuple[Rule, ...] = (
    # Table 3.1 with Table 4.5's hand-calibrated cm (neutral, peak; the eyes' neutral is open)
    Rule("smile", "lip_width", ("mouthSmileLeft", "mouthSmileRight"), 5.9, 7.9, "mid", True),
    Rule("left_brow", "brow_left", ("browOuterUpLeft",), 2.4, 3.7, "mid", True),
    Rule("right_brow", "brow_right", ("browOuterUpRight",), 2.4, 3.6, "mid", True),
    Rule("left_eye", "lid_left", ("eyeBlinkLeft",), 0.6, 0.3, "high", True),
    Rule("right_eye", "lid_right", ("eyeBlinkRight",), 0.6, 0.3, "high", True),
    Rule("open_mouth", "lip_gap", ("jawOpen",), 0.3, 4.3, "low", True),
    # new rules (defaults: an average adult face, cm; spans from the poses' typical travel)
    Rule("smile_left", "corner_left", ("mouthSmileLeft",), 7.2, 6.4, "mid"),
    Rule("smile_right", "corner_right", ("mouthSmileRight",), 7.2, 6.4, "mid"),
    Rule("frown_left", "corner_drop_left", ("mouthFrownLeft",), 0.0, 0.4, "mid"),
    Rule("frown_right", "corner_drop_right", ("mouthFrownRight",), 0.0, 0.4, "mid"),
    Rule("pucker", "lip_width", ("mouthPucker",), 5.9, 4.4, "mid"),
    Rule("funnel", "lip_forward", ("mouthFunnel",), -1.0, -1.8, "mid"),
    Rule("brow_inner_up", "brow_inner", ("browInnerUp",), 2.0, 2.8, "mid"),
    Rule("brow_down_left", "brow_inner_left", ("browDownLeft",), 2.0, 1.4, "mid"),
    Rule("brow_down_right", "brow_inner_right", ("browDownRight",), 2.0, 1.4, "mid"),
    Rule("left_eye_wide", "lid_left", ("eyeWideLeft",), 0.6, 0.9, "high"),
    Rule("right_eye_wide", "lid_right", ("eyeWideRight",), 0.6, 0.9, "high"),
    Rule("squint_left", "lower_lid_left", ("eyeSquintLeft", "cheekSquintLeft"), 0.25, 0.0, "mid"),
    Rule("squint_right", "lower_lid_right", ("eyeSquintRight", "cheekSquintRight"), 0.25, 0.0, "mid"),
    Rule("jaw_drop", "jaw_drop", ("jawOpen",), 6.3, 8.3, "low"),
    Rule("press_left", "lip_thick_left", ("mouthPressLeft",), 1.6, 1.0, "mid"),
    Rule("press_right", "lip_thick_right", ("mouthPressRight",), 1.6, 1.0, "mid"),
    Rule("cheek_puff", "cheek_width", ("cheekPuff",), 9.5, 10.3, "low"),
    Rule("sneer_left", "sneer_left", ("noseSneerLeft",), 3.6, 3.2, "mid"),
    Rule("sneer_right", "sneer_right", ("noseSneerRight",), 3.6, 3.2, "mid"),
    Rule("upper_lip_up_left", "upper_lip_left", ("mouthUpperUpLeft",), 1.6, 1.1, "mid"),
    Rule("upper_lip_up_right", "upper_lip_right", ("mouthUpperUpRight",), 1.6, 1.1, "mid"),
    Rule("jaw_left", "jaw_side", ("jawLeft",), 0.0, 1.0, "mid"),
    Rule("jaw_right", "jaw_side", ("jawRight",), 0.0, -1.0, "mid"),
    Rule("jaw_forward", "jaw_forward", ("jawForward",), -1.0, -1.6, "mid"),
    Rule("mouth_left", "mouth_side", ("mouthLeft",), 0.0, 0.8, "mid"),
    Rule("mouth_right", "mouth_side", ("mouthRight",), 0.0, -0.8, "mid"),
    # gaze: the iris centre from the middle of its eye, in eye widths (+x: performer's left)
    Rule("look_out_left", "gaze_left_x", ("eyeLookOutLeft",), 0.0, 0.18, "mid"),
    Rule("look_in_left", "gaze_left_x", ("eyeLookInLeft",), 0.0, -0.18, "mid"),
    Rule("look_out_right", "gaze_right_x", ("eyeLookOutRight",), 0.0, -0.18, "mid"),
    Rule("look_in_right", "gaze_right_x", ("eyeLookInRight",), 0.0, 0.18, "mid"),
    Rule("look_up_left", "gaze_left_y", ("eyeLookUpLeft",), 0.0, -0.1, "mid"),
    Rule("look_down_left", "gaze_left_y", ("eyeLookDownLeft",), 0.0, 0.1, "mid"),
    Rule("look_up_right", "gaze_right_y", ("eyeLookUpRight",), 0.0, -0.1, "mid"),
    Rule("look_down_right", "gaze_right_y", ("eyeLookDownRight",), 0.0, 0.1, "mid"),
)
RULES_BY_NAME: dict[str, Rule] = {r.name: r for r in RULES}
THESIS_RULES: tuple[Rule, ...] = tuple(r for r in RULES if r.thesis)

# The rule each shape follows in ``ratio`` mode. A shape two rules can drive takes the one that
# measured better (`ez3d bench solvers`, docs/solver.md): the thesis' lip width for the smiles
# (MAE 0.19 against 0.24–0.27 for the sided corner rules on the photo rig) and its lip gap for
# jawOpen (the jaw drop is within 0.005 of it, and the lip gap is what the thesis calibrated).
SHAPE_RULE: dict[str, str] = {}
for _r in RULES:
    for _s in _r.shapes:
        SHAPE_RULE.setdefault(_s, _r.name)
SHAPE_RULE["mouthSmileLeft"] = SHAPE_RULE["mouthSmileRight"] = "smile"
SHAPE_RULE["jawOpen"] = "open_mouth"
DERIVED_SHAPES = ("mouthClose",)
RATIO_SHAPES: tuple[str, ...] = tuple(SHAPE_RULE) + DERIVED_SHAPES

# Table 4.5: the thesis' hand-calibrated distances, as (neutral, peak) cm.
TABLE_4_5: dict[str, tuple[float, float]] = {r.name: (r.neutral, r.peak) for r in THESIS_RULES}
DEFAULT_TABLE: dict[str, tuple[float, float]] = {r.name: (r.neutral, r.peak) for r in RULES}


def ratio(d: float, neutral: float, peak: float) -> float:
    """0 at the neutral value, 1 at the peak, linear between, clipped (eq. 3.2/3.3)."""
    span = peak - neutral
    if abs(span) < 1e-9 or not math.isfinite(d):
        return 0.0
    return _clip01((d - neutral) / span)


def _clip01(x: float) -> float:
    """``x`` clipped to 0..1 as a float, NaN kept (``np.clip``'s value, without -0.0)."""
    return float(x) if x != x else min(1.0, max(0.0, float(x))) + 0.0


def rule_weights(feats: dict[str, float], table: dict[str, tuple[float, float]], rules=RULES) -> dict[str, float]:
    """``{rule: weight}`` from features and a ``{rule: (neutral, peak)}`` table (rules missing
    from the table use their defaults)."""
    out = {}
    for r in rules:
        d = feats.get(r.feature)
        if d is None:
            continue
        n, p = table.get(r.name, (r.neutral, r.peak))
        out[r.name] = ratio(d, n, p)
    return out


def weights_from_features(feats: dict[str, float], table: dict[str, tuple[float, float]] | None = None,
                          shape_rule: dict[str, str] | None = None) -> dict[str, float]:
    """``{ARKit name: weight}`` for every shape the ratio solver drives. Where ``feats`` carry the
    halves' visibility (:data:`.visibility.VISIBLE`, the pipeline's), the weights lean on the
    half both views see (:func:`.visibility.lean`)."""
    table = DEFAULT_TABLE if table is None else table
    shape_rule = SHAPE_RULE if shape_rule is None else shape_rule
    rw = rule_weights(feats, table)
    out = {s: rw[r] for s, r in shape_rule.items() if r in rw}
    if visibility.VISIBLE["left"] in feats:
        out = visibility.lean(out, rw, feats)
    if "jaw_drop" in rw and "open_mouth" in rw:
        out["mouthClose"] = _clip01(rw["jaw_drop"] - rw["open_mouth"])
    return out


def weights_from_distances(dist: dict[str, float], table: dict[str, tuple[float, float]] = TABLE_4_5,
                           rules=THESIS_RULES) -> dict[str, float]:
    """The thesis' six rules alone: ``{ARKit name: weight}``."""
    rw = rule_weights(dist, table, rules)
    return {s: rw[r.name] for r in rules if r.name in rw for s in r.shapes}


def neutral_weight(weights: dict[str, float]) -> float:
    """Eq. 3.4: w_neutral = 1 − Σ w_k, floored at 0."""
    return max(0.0, 1.0 - float(sum(weights.values())))
