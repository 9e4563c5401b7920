"""The learned solver's fusion and normalisation, and the ratio rules (Table 3.1 and the new ones)."""
import numpy as np
import pytest

from ez3d.shared.names import ARKIT_52
from ez3d.solver.core import rules as X, score_fusion
from ez3d.solver.core.modes import SolverModes, allowed, default_mode


def test_fusion_weights_views_by_quality_frontalness_and_side():
    a = {"jawOpen": 0.8, "eyeBlinkLeft": 1.0}
    b = {"jawOpen": 0.2, "eyeBlinkLeft": 0.0}
    assert score_fusion.fuse([(a, 10, 1.0, 0.0), (b, 10, 1.0, 0.0)])["jawOpen"] == pytest.approx(0.5)
    assert score_fusion.fuse([(a, 10, 1.0, 0.0), (b, 2.5, 1.0, 0.0)])["jawOpen"] == pytest.approx(0.68)
    assert score_fusion.fuse([(a, 10, 1.0, 0.0), (b, 10, 0.25, 0.0)])["jawOpen"] == pytest.approx(0.68)
    # view b turned its left half away (yaw > 0): its left-eye score counts less
    f = score_fusion.fuse([(a, 10, 1.0, 0.0), (b, 10, 1.0, 40.0)])
    assert f["eyeBlinkLeft"] > 0.6 and f["jawOpen"] == pytest.approx(0.5)
    assert score_fusion.fuse([(a, 0, 1.0, 0.0)]) == {} and score_fusion.fuse([]) == {}


def test_normalisation_maps_neutral_to_0_and_peak_to_1():
    out = score_fusion.normalise({"eyeBlinkLeft": 0.35, "jawOpen": 0.9, "cheekPuff": 0.1},
                            {"eyeBlinkLeft": (0.1, 0.6), "jawOpen": (0.05, 0.5)})
    assert out == {"eyeBlinkLeft": pytest.approx(0.5), "jawOpen": 1.0, "cheekPuff": pytest.approx(0.1)}
    assert score_fusion.normalise({"jawOpen": float("nan")}, {}) == {"jawOpen": 0.0}


def test_thesis_rules_with_table_4_5():
    pts = np.zeros((68, 3))
    pts[54] = (6.9, 0, 0)                      # lip width 6.9 cm: half-way between 5.9 and 7.9
    pts[66] = (0, 4.3, 0)                      # lip gap 4.3 cm: fully open
    pts[43] = pts[44] = (0, 0.45, 0)           # lids 0.45 cm apart: half closed
    w = X.weights_from_distances(X.features(pts))
    assert w["mouthSmileLeft"] == pytest.approx(0.5) and w["jawOpen"] == pytest.approx(1.0)
    assert w["eyeBlinkLeft"] == pytest.approx(0.5)
    assert X.neutral_weight({"a": 0.3, "b": 0.9}) == 0.0 and X.neutral_weight({"a": 0.25}) == 0.75
    assert X.ratio(0.2, 0.3, 4.3) == 0.0       # below neutral is neutral (not |d − d_min|)


def test_every_rule_moves_only_with_its_feature():
    rng = np.random.default_rng(0)
    pts, mesh = rng.normal(0, 3, (68, 3)), rng.normal(0, 3, (478, 3))
    base = X.features(pts, mesh)
    table = {r.name: (base[r.feature], base[r.feature] + (r.peak - r.neutral)) for r in X.RULES}
    w0 = X.weights_from_features(base, table)
    assert all(v == 0.0 for v in w0.values())
    for r in X.RULES:
        f = dict(base)
        f[r.feature] = r.peak - r.neutral + base[r.feature]
        w = X.weights_from_features(f, table)
        for s in r.shapes:
            if X.SHAPE_RULE[s] == r.name:
                assert w[s] == pytest.approx(1.0), (r.name, s)
        moved = {s for s, v in w.items() if v > 0}
        sharing = {s for q in X.RULES if q.feature == r.feature for s in q.shapes} | set(X.DERIVED_SHAPES)
        assert moved <= sharing, (r.name, moved - sharing)


def test_iris_gaze_feature_is_in_eye_widths():
    mesh = np.zeros((478, 3))
    mesh[362], mesh[263] = (1.5, 0, 0), (4.5, 0, 0)          # left eye, 3 cm wide
    mesh[473] = (3.0 + 0.6, 0.3, 0)                          # iris 0.6 cm out, 0.3 down
    f = X.features(np.zeros((68, 3)), mesh)
    assert f["gaze_left_x"] == pytest.approx(0.2) and f["gaze_left_y"] == pytest.approx(0.1)
    w = X.weights_from_features(f)
    assert w["eyeLookOutLeft"] == pytest.approx(1.0) and w["eyeLookInLeft"] == 0.0
    assert w["eyeLookDownLeft"] == pytest.approx(1.0)


def test_modes_per_shape():
    m = SolverModes()
    assert set(m.mode) == set(ARKIT_52)
    assert default_mode("tongueOut") == "detector" and allowed("tongueOut") == ("detector", "off")
    assert m.set("eyeBlink_L", "ratio") == "eyeBlinkLeft" and m.mode["eyeBlinkLeft"] == "ratio"
    assert m.overrides().get("eyeBlinkLeft") in (None, "ratio")
    with pytest.raises(KeyError):
        m.set("shape", "ratio")
    with pytest.raises(ValueError):
        m.set("tongueOut", "learned")
    with pytest.raises(ValueError):
        m.set("jawOpen", "magic")


def test_features_at_once_are_each_features_value():
    rng = np.random.default_rng(4)
    pts, mesh = rng.normal(0, 3, (68, 3)), rng.normal(0, 3, (478, 3))
    mesh[362] = mesh[263]                                      # a zero eye width: gaze is NaN
    for m in (mesh, None):
        got = X.features(pts, m)
        ref = {f.name: f.value(pts, m) for f in X.FEATURES.values()}
        assert set(ref) <= set(got)
        for n, v in ref.items():
            assert (np.isnan(v) and np.isnan(got[n])) or abs(got[n] - v) <= 1e-12, n
        assert all(got[r.name] == got[r.feature] for r in X.THESIS_RULES)
    assert list(X.features(pts, mesh, which=["jaw_side", "lip_gap"])) == ["jaw_side", "lip_gap", "open_mouth"]


def test_fusion_is_the_weighted_mean_of_the_views():
    rng = np.random.default_rng(5)
    views = [({n: float(rng.uniform()) for n in score_fusion.SCORED if rng.uniform() < 0.9}, q, f, y)
             for q, f, y in ((9.0, 0.8, 25.0), (6.5, 0.02, -70.0), (10.0, 1.0, float("nan")))]

    def visibility(yaw, side):                                 # the formula, with numpy's clip
        away = yaw if side == "left" else -yaw
        return float(np.clip(1.0 - max(0.0, away - 10.0) / 50.0, 0.2, 1.0))

    for yaw in (-90.0, -10.0, 0.0, 12.5, 35.0, 60.0, 200.0, float("inf"), float("-inf"), float("nan")):
        for side in ("left", "right"):
            assert score_fusion.side_visibility(yaw, side) == visibility(yaw, side)
    got = score_fusion.fuse(views)
    for n in set().union(*(s for s, *_ in views)):
        side = score_fusion.side_of(n)
        ws = [(q / 10.0) * max(f, 1e-6) * (visibility(y, side) if side else 1.0) for s, q, f, y in views if n in s]
        ref = sum(w * s[n] for w, (s, *_) in zip(ws, [v for v in views if n in v[0]])) / sum(ws)
        assert got[n] == pytest.approx(ref, rel=1e-15, abs=0)


def test_ratio_clips_as_numpy_does():
    for d, n, p in ((0.5, 0.0, 1.0), (-3.0, 0.0, 1.0), (9.0, 0.0, 1.0), (0.3, 0.6, 0.3), (0.0, 0.0, 1.0),
                    (1.0, float("nan"), 2.0), (float("inf"), 0.0, 1.0), (0.2, 0.2, 0.2)):
        span = p - n
        ref = 0.0 if abs(span) < 1e-9 or not np.isfinite(d) else float(np.clip((d - n) / span, 0.0, 1.0)) + 0.0
        got = X.ratio(d, n, p)
        assert (np.isnan(ref) and np.isnan(got)) or (got == ref and str(got) == str(ref)), (d, n, p)
