"""``ez3d bench expressions``: its metrics on series with a known lag, jitter and error, the mono
peer's calibration, the user calibration of the rig, and the whole machinery on a tiny take."""
import numpy as np
import pytest

from ez3d.bench import expression_metrics as M
from ez3d.bench import expression_take as X
from tests.conftest import needs_model, shared_data


def _labels(cond="c", expr="jawOpen", pre=6, rise=4, hold=15, fall=4, rest=6):
    return ([f"test|{cond}|neutral|hold"] * pre + [f"test|{cond}|{expr}|rise"] * rise
            + [f"test|{cond}|{expr}|hold"] * hold + [f"test|{cond}|{expr}|fall"] * fall
            + [f"test|{cond}|{expr}|rest"] * rest)


def _truth(n_pre=6, rise=4, hold=15, fall=4, rest=6, peak=0.8):
    up = np.linspace(0, peak, rise + 1)[1:]
    return np.r_[np.zeros(n_pre), up, np.full(hold, peak), up[::-1] - peak / rise, np.zeros(rest)]


def test_metrics_on_a_series_with_known_lag_jitter_and_error():
    labels = _labels()
    truth = _truth()
    n = len(truth)
    lagged = np.r_[np.zeros(3), truth[:-3]]                  # 3 frames late, exact otherwise
    rng = np.random.default_rng(0)
    noisy = truth + np.where(np.array([l.endswith("|hold") and "jawOpen" in l for l in labels]),
                             rng.normal(0, 0.05, n), 0.0)
    offset = np.clip(truth + 0.1, 0, 1)
    acc = M.Accumulator(shapes=("jawOpen",))
    for name, s in (("lagged", lagged), ("noisy", noisy), ("offset", offset)):
        acc.add_take(labels, {"jawOpen": truth}, {name: {"jawOpen": s}}, {"jawOpen": {"jawOpen": 0.8}})
    out = acc.summary(solvers=("lagged", "noisy", "offset"))["shapes"]["jawOpen"]
    assert out["lagged"]["lag_frames"] == 3
    assert out["lagged"]["jitter"] < 1e-9
    assert out["noisy"]["lag_frames"] in (-1.0, 0.0, 1.0)
    assert 0.03 < out["noisy"]["jitter"] < 0.07
    assert out["offset"]["mae"] == pytest.approx(0.1, abs=1e-6)
    assert out["offset"]["lag_frames"] <= 0                  # reaches 90 % of the step early
    # a solver that only reaches half the truth step is timed to its own step and counted short
    half = 0.5 * lagged
    lag, short = M.lag_frames(truth, half, [3, 4, 5], list(range(6, 29)), list(range(10, 25)))
    assert short and lag == 3
    lag, short = M.lag_frames(truth, np.zeros(n), [3, 4, 5], list(range(6, 29)), list(range(10, 25)))
    assert short and lag is None


def test_condition_error_is_the_mean_over_shapes():
    labels = _labels()
    truth = _truth()
    acc = M.Accumulator(shapes=("jawOpen", "mouthPucker"))
    acc.add_take(labels, {"jawOpen": truth, "mouthPucker": np.zeros(len(truth))},
                 {"x": {"jawOpen": truth + 0.2, "mouthPucker": np.full(len(truth), 0.1)}}, {"jawOpen": {"jawOpen": 0.8}})
    assert acc.condition_error("x", "c") == pytest.approx(0.15)
    acc.add_geometry("exact", "c", 0.2)
    acc.add_geometry("exact", "c", None)
    s = acc.summary(solvers=("x",))
    assert s["conditions"]["c"]["landmarks3d_median_cm_exact"] == 0.2
    assert s["conditions"]["c"]["found_exact"] == 0.5


def test_mono_peer_calibration_maps_neutral_to_zero_and_peak_to_one():
    labels = ["cal|neutral|hold"] * 10 + ["cal|open_mouth|rise"] * 3 + ["cal|open_mouth|hold"] * 10
    rng = np.random.default_rng(1)
    scores = [{"jawOpen": 0.12 + rng.normal(0, 0.005), "eyeBlinkLeft": 0.3} for _ in range(10)] \
        + [{"jawOpen": 0.3, "eyeBlinkLeft": 0.3}] * 3 + [{"jawOpen": 0.55 + rng.normal(0, 0.005), "eyeBlinkLeft": 0.3}
                                                          for _ in range(10)]
    table = M.mono_table(scores, labels, {"open_mouth": ("jawOpen",)}, ("jawOpen", "eyeBlinkLeft"))
    neutral = [M.calibrate_scores(s, table)["jawOpen"] for s in scores[:10]]
    peak = [M.calibrate_scores(s, table)["jawOpen"] for s in scores[13:]]
    assert abs(np.median(neutral)) < 0.02 and abs(np.median(peak) - 1.0) < 0.02
    assert table["eyeBlinkLeft"] == (0.3, 1.0)               # no pose drives it: its peak stays 1


def test_take_keys_label_every_stretch():
    conds = X.conditions(quick=True)
    scr = X.script(conds)
    labels = {scr.sample(i / 30).segment for i in range(int(scr.duration * 30))}
    assert {"cal|neutral|hold", "cal|smile|hold", "test|yaw+30|blink|hold", "test|yaw-30|neutral|hold"} <= labels
    hold = [scr.sample(i / 30) for i in range(int(scr.duration * 30)) if scr.sample(i / 30).segment == "test|yaw+30|smile|hold"]
    assert hold and all(s.weights.get("mouthSmileLeft") == 0.8 and s.head["yaw"] == 30 for s in hold)
    assert len(X.conditions()) == 14


def test_user_calibration_differs_from_the_exact_rig_but_little():
    from ez3d.capture.performer import cameras
    exact = cameras.parse_rig("thesis")
    got, err = X.user_calibration(exact, pairs=12)
    assert err["pairs_used"] >= 10
    assert not np.allclose(got.K1, exact.K1)                          # a fit, not a copy
    assert 0 < err["max_focal_error_percent"] < 1.0
    assert err["rotation_error_deg"] < 0.3 and abs(err["baseline_error_percent"]) < 1.0


@needs_model
def test_the_machinery_on_a_tiny_take():
    from ez3d.bench import expressions as E
    conds = [c for c in X.conditions() if c.name in ("yaw+0", "yaw+30")]
    timing = X.Timing(cal_neutral=0.3, cal_ramp=0.1, cal_hold=0.3, cal_rest=0.1, move=0.3, settle=0.1,
                      neutral=0.2, ease=0.1, hold=0.3, rest=0.1)
    out = E.measure([("astronaut", "astronaut", True)], ("exact", "user"), board_pairs=12, conds=conds,
                    expressions=("jawOpen", "blink"), timing=timing, shapes=("builtin", "ict"))
    assert out["results"] is out["results_by_shapes"]["builtin"] and set(out["must_show"]) == {"builtin", "ict"}
    for shp, key in [(a, b) for a in ("builtin", "ict") for b in ("tuned|exact", "tuned|user", "all|exact", "all|user")]:
        s = out["results_by_shapes"][shp][key]
        assert set(s["conditions"]) == {"yaw+0", "yaw+30"}
        for row in s["conditions"].values():
            for solver in M.SOLVERS:
                assert row[solver] is not None and 0 <= row[solver] < 1, (key, solver, row)
        assert set(s["shapes"]["jawOpen"]) == set(M.SOLVERS)
        assert 0 < s["landmarks3d_median_cm"]["exact"] < 1.0 and 0 < s["landmarks3d_median_cm"]["user"] < 1.5
        regions = s["landmarks3d_regions_cm"]
        assert regions["user"]["all68"] == pytest.approx(s["landmarks3d_median_cm"]["user"], abs=1e-3)
        assert M.TRUTH_GAP in regions and s["landmarks3d_frontal_offset_cm"]["user/independent"]["frames"] > 0
    mono = out["calibrations"]["astronaut"]["mono_peer"]
    assert mono["jawOpen"][1] > mono["jawOpen"][0]
    text = "\n".join(E.report(out))
    assert "default ÷ mono cal." in text and "yaw +30°" in text
    assert "Truth: ICT shapes" in text and "Truth: builtin shapes" in text and "must-show" in text
    # two renders of different shapes: the solvers' errors are not the same numbers
    rows = [out["results_by_shapes"][k]["all|user"]["conditions"]["yaw+0"] for k in ("builtin", "ict")]
    assert rows[0]["default"] != rows[1]["default"]


def test_must_show_takes_the_turned_yaws_and_the_unseen_ratio():
    def summary(d0, ratios, geo):
        conds = {"yaw+0": {"default": d0, "default_over_mono_calibrated": 0.5}}
        conds.update({f"yaw{y:+d}": {"default": 0.1, "default_over_mono_calibrated": r} for y, r in ratios.items()})
        conds["pitch+25"] = {"default": 0.2, "default_over_mono_calibrated": 3.0}      # not a yaw: left out
        return {"conditions": conds, "landmarks3d_median_cm": {"user": geo, "user/independent": geo + 0.1}}
    res = {"tuned|user": summary(0.02, {-45: 0.7, -30: 0.75, -15: 2.0, 15: 2.0, 30: 0.6, 45: 0.79}, 0.3),
           "unseen|user": summary(0.03, {-45: 0.9, 30: 0.7}, 0.33)}
    ms = M.must_show(res)
    assert ms["tuned"]["turned_worst_ratio"] == 0.79                 # ±15° are not in 25–45°
    assert set(ms["tuned"]["turned_default_over_mono_calibrated"]) == {"yaw-45", "yaw-30", "yaw+30", "yaw+45"}
    assert ms["tuned"]["yaw0_default"] == 0.02 and ms["tuned"]["landmarks3d_median_cm_independent"] == pytest.approx(0.4)
    assert ms["unseen_over_tuned"]["yaw0_default"] == 1.5
    assert ms["unseen_over_tuned"]["turned_worst_ratio"] == round(0.9 / 0.79, 3)
    table = M.must_show_table({"ict": ms}, {"ict": "ICT shapes"})
    assert len(table) == 5 and "ICT shapes" in table[2]
    assert ms["tuned"]["landmarks3d_inner51_median_cm_independent"] is None     # no regions in these summaries


@needs_model
def test_twente_disagreement_of_the_two_pairs_and_the_two_cameras():
    from ez3d.bench import expressions as E
    out = E.twente(shared_data("stereo-faces-twente").parent / "stereo-faces-twente")
    assert out and "error" not in out, out
    for key in ("mono_left_vs_middle", "learned_lm_vs_mr", "ratio_lm_vs_mr", "default_lm_vs_mr"):
        assert 0 <= out[key]["mean"] < 0.5 and set(out[key]["shapes"]) == set(M.SCORED)
    assert out["moments"] == ["smile", "neutral_a", "tongue_left", "tongue_out"]


def _residuals(frames=200, seed=1):
    """Synthetic (frames, 68, 3) solved − truth: the jaw contour 1 cm off along x, the inner 51
    points a fixed 0.3 cm off along y (the mouth 0.6 cm), and 0.05 cm of noise on every axis."""
    rng = np.random.default_rng(seed)
    fixed = np.zeros((68, 3))
    fixed[0:17, 0] = 1.0
    fixed[17:68, 1] = 0.3
    fixed[48:68, 1] = 0.6
    return fixed + rng.normal(0, 0.05, (frames, 68, 3))


def test_region_medians_split_the_68_points():
    r = M.region_medians(_residuals())
    assert r["contour"] == pytest.approx(1.0, abs=0.02)
    assert r["mouth"] == pytest.approx(0.6, abs=0.02)
    for k in ("brows", "nose", "eyes"):
        assert r[k] == pytest.approx(0.3, abs=0.02), k
    assert 0.3 < r["inner51"] < 0.6 and r["all68"] > r["inner51"]
    assert set(r) == {"all68", *M.REGIONS}


def test_offset_split_separates_the_fixed_part_from_the_spread():
    o = M.offset_split(_residuals())
    assert o["offset_median_inner51"] == pytest.approx(0.3, abs=0.02)
    # the spread of a point: 0.05 cm per axis, sqrt(3)·0.05 as a 3D RMS
    assert o["spread_median_all68"] == pytest.approx(0.05 * np.sqrt(3), abs=0.01)
    assert o["median_all68_offset_removed"] < 0.1 < o["median_all68"]
    assert o["median_inner51_offset_removed"] < 0.1 < o["median_inner51"]


def test_summary_reports_regions_and_the_frontal_offset_only_from_frontal_frames():
    acc = M.Accumulator(shapes=("jawOpen",))
    front, turned = _residuals(60, seed=2), _residuals(60, seed=3) + np.array([0.0, 0.0, 2.0])
    for cond, res in (("yaw+0", front), ("yaw+30", turned)):
        for d in res:
            acc.add_geometry("user/independent", cond, M.region_medians(d[None])["all68"], d)
    s = acc.summary(solvers=())
    assert s["landmarks3d_regions_cm"]["user/independent"]["contour"] > 1.0      # the turned frames count
    assert s["landmarks3d_frontal_offset_cm"]["user/independent"]["frames"] == 60
    assert s["landmarks3d_frontal_offset_cm"]["user/independent"]["offset_median_inner51"] == pytest.approx(0.3, abs=0.03)
    assert s["conditions"]["yaw+30"]["landmarks3d_inner51_median_cm_user/independent"] > 1.9
    assert "| user/independent |" in "\n".join(M.region_table(s))
