"""The synthetic performer end to end: `ez3d performer` writes a take a user (and `ez3d solve`)
can read; the real tracker and the solver's pipeline recover its truth; the still face keeps
its size at every distance (the thesis' Table 4.4); `ez3d capture` streams it live with its
truth, and the photo source still works."""
import json
import os
import subprocess
import time

import cv2
import numpy as np
import pytest

from ez3d.shared.procs import stop_group

from ..conftest import ez3d_cmd, free_port, needs_model

pytestmark = [pytest.mark.integration, needs_model]


def _tracker(name):
    from ez3d.solver.tracking import FaceTracker
    return FaceTracker(name=name)


def test_take_on_disk_is_recovered_by_the_pipeline(tmp_path):
    from ez3d.capture.performer.evaluate import evaluate
    from ez3d.shared import calibfile

    out = tmp_path / "take"
    r = subprocess.run(ez3d_cmd("performer", "--out", str(out), "--frames", "90"), capture_output=True, text=True,
                       timeout=240, env={**os.environ, "EZ3D_DATA_DIR": str(tmp_path / "data")})
    assert r.returncode == 0, r.stderr[-800:]
    calib = calibfile.load(out / "calibration.json")
    assert calib.baseline_cm == pytest.approx(18.0) and calib.image_size == (640, 480)
    truth = [json.loads(line) for line in (out / "truth.jsonl").read_text().splitlines()]
    lefts, rights = sorted((out / "left").glob("*.png")), sorted((out / "right").glob("*.png"))
    assert len(truth) == len(lefts) == len(rights) == 90
    t0 = truth[0]
    assert {"frame", "weights", "head", "landmarks3d", "distance_cm"} <= set(t0)
    assert np.shape(t0["landmarks3d"]) == (68, 3) and len(t0["head"]["q"]) == 4 and len(t0["head"]["t"]) == 3
    assert t0["segment"] == "calibration:neutral" and json.loads((out / "script.json").read_text())["name"] == "default"

    frames = [(cv2.cvtColor(cv2.imread(str(a)), cv2.COLOR_BGR2RGB), cv2.cvtColor(cv2.imread(str(b)), cv2.COLOR_BGR2RGB), t)
              for a, b, t in zip(lefts, rights, truth)]
    rep = evaluate(frames, calib, _tracker)
    s = rep.summary()
    print("performer take:", json.dumps(s))
    assert s["found_ratio"] >= 0.99 and s["views_found_ratio"] >= 0.99
    assert s["landmarks2d_median_px"] < 2.0               # the tracker's points sit on the truth
    assert s["landmarks3d_median_cm"] <= 0.3
    assert s["head_pose_median_deg"] <= 2.0
    for k in ("jawOpen", "mouthSmileLeft", "mouthSmileRight", "eyeBlinkLeft", "eyeBlinkRight"):
        assert s["weights_mae"][k] <= 0.15, (k, s["weights_mae"])
    # realism: the tracker's own scores at each pose's peak (see docs/accuracy.md for the figures;
    # the right eye's blink falls short of 0.7 (0.60): the tracker drops its iris points under the
    # closed lids and holds the right lid a little high, and its model scores a right eye below
    # the same eye as a left one)
    sc = s["tracker_scores_at_peak"]
    assert sc["mouthSmileLeft"] >= 0.7 and sc["mouthSmileRight"] >= 0.7 and sc["jawOpen"] >= 0.7
    assert sc["eyeBlinkLeft"] >= 0.65 and sc["eyeBlinkRight"] >= 0.55


def test_tracker_finds_the_face_through_the_default_script():
    """Every 12th frame of a whole pass of the default script (head turns to ±20°, 45–85 cm)."""
    from ez3d.capture.performer.stage import Performer

    p = Performer()
    n = int(p.script.duration * 30)
    views, found = 0, 0
    with _tracker("l") as tl, _tracker("r") as trr:
        for k, i in enumerate(range(0, n, 12)):
            f = p.frame(i)
            for tr, img in ((tl, f.left), (trr, f.right)):
                views += 1
                found += tr.predict(img, i / 30.0).ok
    p.close()
    assert found / views >= 0.99, f"face found in {found} of {views} views"


def test_still_face_keeps_its_lip_width_at_every_distance():
    """The thesis' Table 4.4 (lip width 48–54 of a still face, 40–80 cm): spread ≤ 2 %, std ≤ 0.05 cm.
    Each distance is its own recording, as in the thesis (the tracker smooths its landmarks over
    about ten frames, so a jump in distance inside one recording reads as a slow drift)."""
    from ez3d.capture.performer.evaluate import evaluate
    from ez3d.capture.performer.stage import Performer

    p = Performer(script="still")
    by = {}
    for d in (40.0, 50.0, 60.0, 70.0, 80.0):
        take = []
        for i in range(6):
            s = p.script.sample(i / 30.0)
            s.head["distance"] = d
            f = p.frame_of(s, i)
            take.append((f.left, f.right, f.truth))
        by.update(evaluate(take, p.calib, _tracker).lip_width_by_distance())
    truth = np.linalg.norm(np.subtract(take[0][2]["landmarks3d"][48], take[0][2]["landmarks3d"][54]))
    p.close()
    means = [m for m, _ in by.values()]
    spread = 100 * (max(means) - min(means)) / np.mean(means)
    print("lip width by distance:", {d: (round(m, 3), round(sd, 4)) for d, (m, sd) in by.items()},
          f"spread {spread:.2f} %, truth {truth:.3f} cm")
    assert len(by) == 5 and spread <= 2.0 and max(sd for _, sd in by.values()) <= 0.05
    assert abs(np.mean(means) - truth) / truth < 0.03


def _frames_from(port, n, timeout=60):
    from ez3d.shared import topics as T
    from ez3d.shared.bus import Subscriber
    from ez3d.shared.codec import decode_image

    sub = Subscriber(f"tcp://127.0.0.1:{port}", [T.FRAME_STEREO], hwm=50)
    got, end = [], time.monotonic() + timeout
    while len(got) < n and time.monotonic() < end:
        m = sub.recv(200)
        if m is not None:
            got.append(m)
    sub.close()
    return got, decode_image


def _capture(args, port, tmp_path):
    log = open(tmp_path / f"capture-{port}.log", "w")
    return subprocess.Popen(ez3d_cmd("capture", "--frames-port", str(port), *args), stdout=log, stderr=subprocess.STDOUT,
                            start_new_session=True, env={**os.environ, "EZ3D_DATA_DIR": str(tmp_path / "data")})


def test_live_capture_streams_the_performer_with_its_truth(tmp_path):
    port = free_port()
    proc = _capture(["--effects", "drop=0.25,seed=3"], port, tmp_path)
    try:
        msgs, decode_image = _frames_from(port, 40)
    finally:
        stop_group(proc, 15)
    assert len(msgs) >= 40, (tmp_path / f"capture-{port}.log").read_text()[-600:]
    assert proc.returncode == 0, (tmp_path / f"capture-{port}.log").read_text()[-1500:]
    h = msgs[-1].header
    assert "calib_id" in h and any("calib" in m.header for m in msgs)
    t = h["truth"]
    assert np.shape(t["landmarks3d"]) == (68, 3) and set(t["head"]) == {"q", "t"} and t["segment"].startswith("calibration")
    assert 55 < t["distance_cm"] < 65
    missing = [m for m in msgs if m.header["missing"]]
    assert missing and all(m.header["missing"] == ["right"] for m in missing)
    full = next(m for m in msgs if not m.header["missing"])
    assert decode_image(full.buffers[1], full.header["buffers"][1]).shape == (480, 640, 3)


def test_photo_source_still_works(tmp_path):
    port = free_port()
    proc = _capture(["--source", "photo"], port, tmp_path)
    try:
        msgs, _ = _frames_from(port, 10)
    finally:
        stop_group(proc, 15)
    assert len(msgs) >= 10 and "truth" not in msgs[-1].header
