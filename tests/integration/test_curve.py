"""ZeroMQ CURVE end to end, with the real processes: `ez3d keys` makes the keys, `ez3d up` runs the
whole show with EZ3D_CURVE_DIR, weights reach the audience socket. On every bus server of the
show (capture's PUB and clock ROUTER, the solver's PUB and snapshot ROUTER) a client with the
show's key is served while a client with a key the show does not know, and a plain one, get
nothing."""
import asyncio
import json
import subprocess
import time

import pytest

from ez3d.shared import bus, keys, topics as T

from ..conftest import ez3d_cmd, needs_model, running, wait_for

pytestmark = [pytest.mark.integration, needs_model]


async def audience(url, n):
    import websockets
    out = []
    async with websockets.connect(url) as ws:
        while len(out) < n:
            out.append(json.loads(await asyncio.wait_for(ws.recv(), 20)))
    return out


def test_the_show_with_curve_delivers_weights_and_admits_only_its_own_keys(ports, tmp_path):
    show_keys, other_keys = tmp_path / "keys", tmp_path / "other"
    subprocess.run(ez3d_cmd("keys", "--dir", str(show_keys)), check=True, capture_output=True)
    subprocess.run(ez3d_cmd("keys", "--dir", str(other_keys), "--names", "tools"), check=True, capture_output=True)
    assert (show_keys / "public" / "solver.key").is_file() and (show_keys / "capture.key_secret").is_file()
    env = {"EZ3D_CURVE_DIR": str(show_keys), "EZ3D_DATA_DIR": str(tmp_path / "data"), "EZ3D_TOKEN": "curve-token-1"}
    with running(["up"], tmp_path / "show.log", (ports["web_port"], ports["rest_port"]), env=env):
        msgs = asyncio.run(audience(f"ws://127.0.0.1:{ports['web_port']}/ws", 15))
        live = [m for m in msgs if not m.get("snapshot")]
        assert live and live[-1]["type"] == "blendshapes" and len(live[-1]["weights"]) == 52
        assert any(m["ok"] for m in live), "weights arrived but no frame was solved"

        good = keys.Curve.load(show_keys, "tools")
        stranger = keys.Curve.load(other_keys, "tools")
        stranger.public_dir = good.public_dir            # it knows the servers' public keys, not theirs
        for port, server, topic in ((ports["frames_port"], "capture", T.FRAME_STEREO),
                                    (ports["solver_port"], "solver", T.BLENDSHAPES)):
            ep = f"tcp://127.0.0.1:{port}"
            subs = {"show key": bus.Subscriber(ep, [topic], curve=good.as_client(server)),
                    "unknown key": bus.Subscriber(ep, [topic], curve=stranger.as_client(server)),
                    "plain": bus.Subscriber(ep, [topic])}
            got = dict.fromkeys(subs, 0)
            try:
                end = time.monotonic() + 3.0
                while time.monotonic() < end:
                    for name, s in subs.items():
                        got[name] += s.recv(10) is not None
            finally:
                for s in subs.values():
                    s.close()
            assert got["show key"] >= 10, (server, got)
            assert got["unknown key"] == 0 and got["plain"] == 0, (server, got)
        for port, server in ((ports["snapshot_port"], "solver"), (ports["clock_port"], "capture")):
            ep = f"tcp://127.0.0.1:{port}"
            assert bus.request(ep, "time", curve=good.as_client(server), timeout_ms=2000), server
            assert bus.request(ep, "time", curve=stranger.as_client(server), timeout_ms=500) is None, server
            assert bus.request(ep, "time", timeout_ms=500) is None, server
        snap = bus.request(f"tcp://127.0.0.1:{ports['snapshot_port']}", "snapshot", curve=good.as_client("solver"))
        assert snap and len(snap["weights"]) == 52
    log = (tmp_path / "show.log").read_text()
    assert "(CURVE)" in log


def test_a_service_without_its_key_refuses_to_start_and_says_why(ports, tmp_path):
    empty = tmp_path / "nokeys"
    empty.mkdir()
    env = {"EZ3D_CURVE_DIR": str(empty), "EZ3D_DATA_DIR": str(tmp_path / "data")}
    with running(["capture", "--source", "photo"], tmp_path / "capture.log", env=env) as proc:
        wait_for(lambda: proc.poll() is not None, 60, 0.2, "capture to give up")
    assert proc.returncode == 2
    assert "ez3d keys" in (tmp_path / "capture.log").read_text()
