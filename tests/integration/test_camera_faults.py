"""One camera stalling or delivering late, with the real processes: `ez3d capture` (the synthetic
performer, its right camera dropping and repeating frames: `--effects drop=…,late=…`, and a stall
injected over the clock port) and `ez3d solver`. The capture keeps publishing the view it has and
reports each camera's state; the solver falls back to one view and says so in its status; when
the camera is back, stereo frames come back by themselves."""
import time

import pytest

from ez3d.shared import bus, topics as T

from ..conftest import http_json, needs_model, running, wait_for

pytestmark = [pytest.mark.integration, needs_model]


def test_a_stalling_and_late_camera_leaves_the_other_view_publishing_and_the_solver_mono(ports, tmp_path):
    env = {"EZ3D_DATA_DIR": str(tmp_path / "data"), "EZ3D_FAULT_INJECTION": "1"}
    base = f"http://127.0.0.1:{ports['rest_port']}"
    clock = f"tcp://127.0.0.1:{ports['clock_port']}"
    capture = lambda: bus.request(clock, "status", timeout_ms=1000) or {}
    with running(["capture", "--fps", "30", "--script", "talk", "--effects", "drop=0.1,late=0.1,side=right,seed=7"],
                 tmp_path / "capture.log", env=env), \
            running(["solver"], tmp_path / "solver.log", (ports["rest_port"],), env=env):
        sub = bus.Subscriber(f"tcp://127.0.0.1:{ports['solver_port']}", [T.BLENDSHAPES], hwm=1000)
        try:
            wait_for(lambda: (http_json(base + "/api/status") or {}).get("counters", {}).get("ok", 0) > 20, 90, 0.3,
                     "the solver to solve frames")
            # the performer's late frames are found from the pixels: all but those after a drop or
            # another late frame (they show a frame the capture never saw), and nothing it did not delay
            before = wait_for(lambda: (lambda c: c if c.get("late.right", 0) >= 12 else None)(capture()), 30, 0.2,
                              "a dozen late frames from the performer")
            detected = before["cameras"]["right"]["late"]
            assert 0.5 * before["late.right"] <= detected <= before["late.right"], before
            assert before["cameras"]["left"]["late"] == 0
            # a stall: the right camera delivers nothing for 2.5 s
            assert bus.request(clock, "fault", stall="right", seconds=2.5)["stalled"] == "right"
            st = wait_for(lambda: (lambda s: s if s.get("input", {}).get("faults") == {"right": "stalled"} else None)(
                http_json(base + "/api/status") or {}), 5, 0.1, "the solver to report the stalled camera")
            assert st["input"]["missing"] == ["right"] and st["tracking"]["mono"] is True
            cap = capture()
            assert cap["cameras"]["right"]["state"] == "stalled" and cap["degraded"] == ["right"]
            assert cap["cameras"]["left"]["state"] == "ok"
            # … and it comes back: stereo frames again
            seen = {"mono": 0, "stereo_after": 0}
            t_back = time.monotonic() + 3.0

            def stereo_again():
                m = sub.recv(200)
                if m is not None and m.header.get("ok"):
                    seen["mono"] += bool(m.header["mono"])
                    if not m.header["mono"] and time.monotonic() > t_back:
                        seen["stereo_after"] += 1
                return seen["stereo_after"] >= 5
            wait_for(stereo_again, 20, 0.0, f"stereo frames after the stall ({seen})")
        finally:
            sub.close()
        cap = capture()
        st = http_json(base + "/api/status")
    right, left = cap["cameras"]["right"], cap["cameras"]["left"]
    assert left["missing"] == left["late"] == 0 and left["fresh"] == cap["published"]
    assert right["stalls"] >= 1 and right["state"] in ("ok", "missing", "late")
    assert right["late"] <= cap["late.right"]
    assert right["missing"] >= cap["dropped.right"] + 30          # the drops and the 2.5 s stall
    assert st["counters"]["input.missing.right"] >= right["missing"] * 0.5
    assert st["input"]["missing_frames"]["left"] == 0 and st["counters"]["mono"] >= 30
    assert seen["mono"] >= 10
    log = (tmp_path / "capture.log").read_text()
    assert "right camera stalled" in log and "right camera is back" in log
