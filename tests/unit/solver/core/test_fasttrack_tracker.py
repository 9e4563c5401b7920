"""FastTracker against the stock FaceLandmarker (``FaceTracker``), both in VIDEO mode on the same
frames with the same timestamps.

Tolerances are the project's targets, not bit-for-bit: the networks' float arithmetic differs
across CPUs (and XNNPACK kernels), so the two trackers are compared within measured margins.
Measured on the development machine (2-core Intel Xeon, KVM): landmark distance median
0.005–0.025 px / p99 ≤ 0.11 px on the astronaut and Grace Hopper photos, 0.01–0.06 px / ≤ 0.34 px on
../shared/data/videos, 0.01 px / 0.11 px on the synthetic performer; blendshape MAE 0.0002–0.0012
with ``precision="float"``, 0.0017–0.0027 with the default ``"int8-blendshapes"`` (the same
landmarks: only the blendshape network differs); yaw/pitch within 1.0°; the same frames found on
all clips (129 of 275 on short_hamilton_clip). The limits (median ≤ 0.3 px, p99 ≤ 1.5 px,
MAE ≤ 0.02, yaw/pitch ≤ 3°, ≥ 99 % found) leave a 5–10× margin over those figures. Both kept
precisions are checked; ``"int8"`` (the mesh network too: median 0.36–1.06 px) is not a kept one.
On the AVX2 path (QEMU ``-cpu Haswell``, no AVX-512) the float landmark output was bit-identical
to this machine's and the int8 blendshape scores within 0.017 (mean 3e-4) of them: inside the
score limit with the same margin.
"""
import math

import cv2
import numpy as np
import pytest

from ez3d.capture.faces import builtin_photo
from ez3d.solver.core.tracking import FaceTracker, TrackResult

from ....conftest import needs_model, shared_data

pytestmark = needs_model

MEDIAN_PX, P99_PX, SCORE_MAE, TURN_DEG, FOUND = 0.3, 1.5, 0.02, 3.0, 0.99
KEPT_PRECISIONS = ("int8-blendshapes", "float")       # the default first


def _fast(**kw):
    from ez3d.solver.core.fasttrack import FastTracker
    return FastTracker(**kw)


def agreement(frames, **fast_kw) -> dict:
    """Both trackers over ``frames`` (``(t, image)``): distances, score errors, turns, finds."""
    px, mae, turn = [], [], []
    found = {"stock": 0, "both": 0, "fast_only": 0}
    with FaceTracker() as stock, _fast(**fast_kw) as fast:
        for t, img in frames:
            a, b = stock.predict(img, t), fast.predict(img, t)
            found["stock"] += a.ok
            found["both"] += a.ok and b.ok
            found["fast_only"] += b.ok and not a.ok
            if a.ok and b.ok:
                assert b.mesh.shape == (478, 3) and b.mesh.dtype == np.float32
                px.append(np.linalg.norm(a.mesh[:, :2] - b.mesh[:, :2], axis=1))
                if b.scores:
                    assert list(b.scores) == [k for k in a.scores if k in b.scores]   # same names, same order
                    mae.append(np.mean([abs(a.scores[k] - b.scores[k]) for k in b.scores]))
                turn.append(max(abs(a.yaw_deg - b.yaw_deg), abs(a.pitch_deg - b.pitch_deg)))
                assert b.quality == pytest.approx(a.quality, abs=0.5)
    d = np.concatenate(px) if px else np.zeros(0)
    return {"median": float(np.median(d)) if len(d) else math.nan, "p99": float(np.percentile(d, 99)) if len(d) else math.nan,
            "mae": float(np.mean(mae)) if mae else 0.0, "turn": max(turn, default=0.0), **found}


def assert_agrees(r: dict, min_found: float = FOUND) -> None:
    assert r["stock"] > 0, "the stock graph found no face at all"
    assert r["median"] <= MEDIAN_PX and r["p99"] <= P99_PX, r
    assert r["mae"] <= SCORE_MAE and r["turn"] <= TURN_DEG, r
    assert r["both"] >= min_found * r["stock"], r


def drifting(img: np.ndarray, n: int, fps: float = 30.0):
    for i in range(n):
        yield i / fps, np.ascontiguousarray(np.roll(img, int(round(10 * math.sin(i / 6))), axis=1))


@pytest.mark.parametrize("precision", KEPT_PRECISIONS)
@pytest.mark.parametrize("photo", ["astronaut", "grace_hopper"])
def test_agrees_with_the_stock_graph_on_photos(photo, precision):
    img = builtin_photo(photo)
    assert_agrees(agreement([(i / 30, img) for i in range(3)], precision=precision))   # detection, then tracking
    assert_agrees(agreement(drifting(img, 24), precision=precision))                     # a moving face


def test_agrees_on_a_wide_frame_with_the_face_at_the_edge():
    img = builtin_photo("astronaut")
    wide = np.zeros((360, 640, 3), np.uint8)
    wide[:, :337] = img[60:420, 175:]              # face at the left edge: its ROI crosses x = 0
    r = agreement([(i / 30, wide) for i in range(4)])
    assert_agrees(r)


@pytest.mark.slow
def test_agrees_on_the_synthetic_performer():
    from ez3d.capture.performer.stage import Performer

    perf = Performer()
    try:
        frames = [perf.frame(i) for i in range(20)]
    finally:
        perf.close()
    for side in ("left", "right"):
        assert_agrees(agreement([(f.t, getattr(f, side)) for f in frames]))


def _video(path, limit):
    cap = cv2.VideoCapture(str(path))
    fps = cap.get(cv2.CAP_PROP_FPS) or 30.0
    out = []
    while len(out) < limit:
        ok, bgr = cap.read()
        if not ok:
            break
        out.append((len(out) / fps, cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)))
    cap.release()
    return out


@pytest.mark.slow
@pytest.mark.parametrize("precision", KEPT_PRECISIONS)
def test_agrees_on_a_video(precision):
    assert_agrees(agreement(_video(shared_data("videos", "1.mp4"), 60), precision=precision))


@pytest.mark.slow
def test_finds_the_face_where_the_stock_graph_does_on_the_hard_clip():
    r = agreement(_video(shared_data("videos", "short_hamilton_clip.mp4"), 275), blendshapes=False)
    assert_agrees(r, min_found=FOUND)
    assert r["fast_only"] <= 0.01 * r["stock"] + 1, r


# -- behaviour as FaceTracker ------------------------------------------------------------------
@pytest.mark.parametrize("bad", [None, "image", np.zeros((64, 64), np.uint8), np.zeros((64, 64, 4), np.uint8),
                                 np.zeros((64, 64, 3), np.float32), np.zeros((1, 1, 3), np.uint8),
                                 np.zeros((0, 10, 3), np.uint8)])
def test_bad_images_are_values_not_exceptions(bad):
    with _fast() as t:
        r = t.predict(bad, 0.0)
    assert isinstance(r, TrackResult) and not r.ok and r.reason.startswith("bad image")


def test_a_black_image_is_no_face_and_bad_times_are_tolerated():
    with _fast() as t:
        r = t.predict(np.zeros((240, 320, 3), np.uint8), float("nan"))
        assert not r.ok and r.reason == "no face" and t.lost_frames == 1
        st = t.status()
        assert {k: st[k] for k in ("quality", "lost_frames", "resets")} == {"quality": 0.0, "lost_frames": 1, "resets": 0}
        assert st["runtime"] in ("litert", "openvino"), st     # the mesh network's, chosen by "auto"
        assert t.predict(builtin_photo(), None).ok


def test_the_same_states_as_face_tracker_through_losses_and_resets():
    face = builtin_photo()
    black = np.zeros_like(face)
    tiny = cv2.resize(face, (96, 96), interpolation=cv2.INTER_AREA)
    seq = [face, face, black, black, black, face, tiny, face, face]
    with FaceTracker(reinit_after=3) as stock, _fast(reinit_after=3) as fast:
        for i, img in enumerate(seq):
            a, b = stock.predict(img, i / 30), fast.predict(img, i / 30)
            assert (a.ok, a.reason.split(" ")[:2], a.reinit) == (b.ok, b.reason.split(" ")[:2], b.reinit), i
            assert (stock.lost_frames, stock.resets) == (fast.lost_frames, fast.resets), i
        fast.reset()
        assert fast.resets == stock.resets + 1
        assert fast.predict(face, 1.0).reinit and not fast.predict(face, 1.1).reinit


def test_interface_and_blendshape_choices():
    img = builtin_photo()
    with _fast(name="left", min_confidence=0.5, min_quality=0.5, reinit_after=15) as t:
        assert t.name == "left" and t.model_path.name == "face_landmarker.task"
        r = t.predict(img, 0.0)
        assert r.ok and len(r.scores) == 51 and "_neutral" not in r.scores
        assert r.matrix.shape == (4, 4) and 0 < r.frontal <= 1 and 0 < t.last_quality <= 10
    with _fast(blendshapes=False) as t:
        r = t.predict(img, 0.0)
        assert r.ok and r.scores == {} and t._blend_net is None
    with _fast(blendshapes={"jawOpen", "eyeBlinkLeft"}) as t:
        assert set(t.predict(img, 0.0).scores) == {"jawOpen", "eyeBlinkLeft"}
    t.close()
    assert not t.predict(img, 1.0).ok


def test_precisions_the_default_and_bad_choices():
    from ez3d.solver.core.fasttrack import runtime, tracker

    assert tracker.DEFAULT_PRECISION == "int8-blendshapes" and tracker.DEFAULT_PRECISION in runtime.PRECISIONS
    with _fast() as t:
        assert t.precision == "int8-blendshapes"
    with pytest.raises(ValueError, match="precision"):
        _fast(precision="int4")
    with pytest.raises(ValueError, match="litert"):
        _fast(backend="openvino", precision="int8")
    assert tracker._default_precision("openvino", "cam") == "float"     # the default where int8 cannot run
    assert tracker._default_precision("litert", "cam") == "int8-blendshapes"


def test_the_bench_reports_the_precisions_side_by_side(capsys):
    import argparse
    import json

    from ez3d.bench import tracker as bench

    p = argparse.ArgumentParser()
    bench.add_arguments(p)
    assert bench.BENCH_PRECISIONS == ("float", "int8-blendshapes")
    assert bench.run(p.parse_args(["--source", "astronaut", "--frames", "4"])) == 0
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert out["precision"] == "float" and list(out["by_precision"]) == ["float", "int8-blendshapes"]
    assert out["agreement"] == out["by_precision"]["float"]["agreement"]
    for r in out["by_precision"].values():
        assert r["agreement"]["views"] == 4 and r["agreement"]["px_median"] <= MEDIAN_PX, r
        assert r["fast"]["ms_p50"] > 0 and r["stock_over_fast"]["cpu"] > 0
    assert set(out["per_source"]["astronaut"]["by_precision"]) == {"float", "int8-blendshapes"}
    assert bench.run(p.parse_args(["--source", "astronaut", "--precision", "float,int4"])) == 2


def test_a_roi_hint_replaces_the_detector_when_there_is_no_track():
    from ez3d.solver.core.fasttrack import FastTracker

    assert FastTracker.takes_roi_hint and issubclass(FastTracker, FaceTracker)
    img = builtin_photo()
    with _fast() as ref:
        truth = ref.predict(img, 0.0).mesh
    with _fast() as t:
        r = t.predict(img, 0.0, roi_hint=truth[:, :2] + 3.0)         # e.g. the other view, a little off
        assert r.ok and t.detections == 0
        assert np.median(np.linalg.norm(r.mesh[:, :2] - truth[:, :2], axis=1)) < 1.0
        assert t.predict(img, 0.1, roi_hint=np.full((478, 2), np.nan)).ok and t.detections == 0  # tracking
    with _fast() as t:
        corner = np.random.default_rng(0).uniform(0, 30, (478, 2))     # nothing there
        assert t.predict(img, 0.0, roi_hint=corner).ok and t.detections == 1
    for useless in (np.full((478, 2), np.nan), "nonsense", np.zeros((5, 3)), [[1, 2], [3]]):
        with _fast() as t:
            assert t.predict(img, 0.0, roi_hint=useless).ok and t.detections == 1, useless


@needs_model
def test_the_solver_setting_picks_the_mesh_runtime():
    from ez3d.shared import settings as S
    from ez3d.solver.core import trackers
    from ez3d.solver.core.fasttrack import runtime

    assert S.SolverSettings().tracker_runtime == "litert"                 # the default, BENCHMARKS.md
    with trackers.make("fast", name="l", runtime="litert") as t:
        assert t.status()["runtime"] == "litert" and t.backend_cpu_ms == {}
    with trackers.make("fast", name="a", runtime="auto") as t:            # measured: the cheaper one
        chosen, cpu = runtime.fastest_backend(runtime.read_task(t.model_path).landmarks)
        assert t.status()["runtime"] == chosen and t.status()["runtime_cpu_ms"] == cpu
    with pytest.raises(ValueError):
        trackers.make("fast", name="x", runtime="nonsense")
