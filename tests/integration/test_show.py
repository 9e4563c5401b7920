"""The walking skeleton end to end: `ez3d up` as a user runs it, real processes on 127.0.0.1,
weights arriving at /ws, and a clean stop on Ctrl-C."""
import asyncio
import json
import os
import signal
import time
import urllib.request

import pytest

from ..conftest import http_json, needs_model, port_open, wait_for

pytestmark = [pytest.mark.integration, needs_model]


async def collect(url, seconds):
    import websockets
    out = []
    async with websockets.connect(url) as ws:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            try:
                raw = await asyncio.wait_for(ws.recv(), 2)
            except asyncio.TimeoutError:
                continue
            out.append((time.monotonic(), json.loads(raw)))
    return out


def test_weights_reach_the_audience_socket_and_ctrl_c_frees_every_port(show):
    proc, ports = show
    base = f"http://127.0.0.1:{ports['rest_port']}"
    wait_for(lambda: (http_json(base + "/api/status") or {}).get("counters", {}).get("ok", 0) > 5, 60, 0.3,
             "the solver to solve frames")
    msgs = asyncio.run(collect(f"ws://127.0.0.1:{ports['web_port']}/ws", 4.0))
    live = [m for _, m in msgs if not m.get("snapshot")]
    assert len(live) >= 40, f"only {len(live)} messages in 4 s"
    m = live[-1]
    assert m["type"] == "blendshapes" and isinstance(m["seq"], int) and isinstance(m["t_capture"], float)
    assert set(m["head"]) == {"q", "t"} and len(m["head"]["q"]) == 4
    assert {"jawOpen", "eyeBlinkLeft", "mouthSmileLeft"} <= set(m["weights"])
    spread = {k: max(x["weights"][k] for x in live) - min(x["weights"][k] for x in live) for k in m["weights"]}
    assert max(spread.values()) > 0.05, f"weights do not move: {spread}"
    seqs = [x["seq"] for x in live]
    assert seqs == sorted(seqs)
    # latency from capture to this process (same host, same monotonic clock)
    lat = sorted((t - x["t_capture"]) * 1000 for t, x in msgs if not x.get("snapshot"))
    assert lat[len(lat) // 2] < 200
    page = urllib.request.urlopen(f"http://127.0.0.1:{ports['web_port']}/", timeout=5)
    assert page.status == 200 and b"importmap" in page.read()

    os.killpg(proc.pid, signal.SIGINT)
    proc.wait(15)
    assert proc.returncode == 0
    wait_for(lambda: not any(port_open(p) for p in ports.values()), 5, 0.2, "every port to be free")
