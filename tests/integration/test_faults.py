"""Faults with the real processes on 127.0.0.1: a killed solver comes back under `ez3d up` and the
same audience socket resumes; a video file that ends early or is truncated leaves the other view
publishing, the solver falls back to one view, and both say so in their status."""
import asyncio
import os
import signal
import time

import cv2
import pytest

from ez3d.shared import bus, topics as T

from ..conftest import http_json, needs_model, running, wait_for

pytestmark = [pytest.mark.integration, needs_model]


async def watch(url, seconds, on_message):
    import websockets
    gaps, last, n = [], None, 0
    async with websockets.connect(url) as ws:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            try:
                raw = await asyncio.wait_for(ws.recv(), 0.5)
            except asyncio.TimeoutError:
                continue
            now = time.monotonic()
            n += 1
            if last is not None:
                gaps.append(now - last)
            last = now
            await on_message(n)
    return n, max(gaps or [0]), time.monotonic() - (last or 0)


def test_killed_solver_is_restarted_and_the_same_audience_socket_resumes(show):
    proc, ports = show
    rest = f"http://127.0.0.1:{ports['rest_port']}/api/status"
    wait_for(lambda: (http_json(rest) or {}).get("counters", {}).get("ok", 0) > 3, 60, 0.3, "frames solved")
    first = http_json(rest)["pid"]
    killed = {}

    async def on_message(n):
        if n == 30 and not killed:
            os.kill(first, signal.SIGKILL)
            killed["t"] = time.monotonic()

    n, max_gap, since_last = asyncio.run(watch(f"ws://127.0.0.1:{ports['web_port']}/ws", 14, on_message))
    assert killed, f"only {n} messages before the kill"
    second = wait_for(lambda: (http_json(rest) or {}).get("pid"), 10, 0.2, "a new solver")
    assert second != first
    assert max_gap < 5.0, f"the stream stopped for {max_gap:.1f} s"
    assert since_last < 1.5, "the socket did not resume after the restart"


def write_clip(path, frames):
    h, w = frames[0].shape[:2]
    out = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 30, (w, h))
    for f in frames:
        out.write(cv2.cvtColor(f, cv2.COLOR_RGB2BGR))
    out.release()


@pytest.fixture(scope="module")
def clips(tmp_path_factory):
    """A stereo pair of clips of the photo performer: left 90 frames, right 30 (it ends early)."""
    from ez3d.capture.sources import PhotoSource
    src = PhotoSource(fps=30)
    pairs = [src.read() for _ in range(90)]
    d = tmp_path_factory.mktemp("clips")
    write_clip(d / "left.avi", [p.left for p in pairs])
    write_clip(d / "right.avi", [p.right for p in pairs[:30]])
    full = d / "right_full.avi"
    write_clip(full, [p.right for p in pairs])
    data = full.read_bytes()
    (d / "right_truncated.avi").write_bytes(data[: len(data) // 3])    # a copy cut off mid-file
    calib = d / "calib.json"
    from ez3d.shared import calibfile
    calibfile.save(calib, src.calibration)
    return d


@pytest.mark.parametrize("right", ["right.avi", "right_truncated.avi"])
def test_a_view_that_ends_leaves_the_other_publishing_and_the_solver_goes_mono(ports, tmp_path, clips, right):
    # the rig's calibration given to the capture (the first case) or to the solver (the second):
    # either way the solver uses it
    calib = ["--calib", str(clips / "calib.json")]
    on_capture = right == "right.avi"
    with running(["capture", "--left", str(clips / "left.avi"), "--right", str(clips / right), "--fps", "30",
                  *(calib if on_capture else [])], tmp_path / "capture.log"), \
            running(["solver", *([] if on_capture else calib)], tmp_path / "solver.log", (ports["rest_port"],)):
        sub = bus.Subscriber(f"tcp://127.0.0.1:{ports['solver_port']}", [T.BLENDSHAPES], hwm=1000)
        seen = {"stereo": 0, "mono": 0}
        try:
            def count():
                m = sub.recv(200)
                if m is not None and m.header.get("ok"):
                    seen["mono" if m.header.get("mono") else "stereo"] += 1
                return seen["stereo"] >= 5 and seen["mono"] >= 5
            wait_for(count, 60, 0.0, f"stereo then mono frames (seen {seen})")
        finally:
            sub.close()
        st = http_json(f"http://127.0.0.1:{ports['rest_port']}/api/status")
        assert st["counters"].get("mono", 0) >= 5
        assert st["calibration"]["source"].startswith("capture" if on_capture else "file"), st["calibration"]
        cap = bus.request(f"tcp://127.0.0.1:{ports['clock_port']}", "status")
        assert cap and cap.get("missing.right", 0) > 0, cap
