"""Separate machines, for real: capture + solver in one network namespace, web + a headless
desktop renderer in another, joined by a veth pair with their own addresses. Weights must flow
across the link to the audience socket and the renderer, over ZeroMQ CURVE (keys made by
`ez3d keys`, as docs/operations.md tells a show across machines to do). Skips where namespaces
are not allowed."""
import json
import os
import shutil
import subprocess
import sys
import uuid

import pytest

from ez3d.shared.procs import stop_group

from ..conftest import ROOT, needs_model, wait_for

pytestmark = [pytest.mark.integration, needs_model]

PROBE = r"""
import asyncio, json, sys, time, websockets
async def main():
    out = []
    end = time.monotonic() + 90
    while True:                       # the web server of this host may still be starting
        try:
            ws = await websockets.connect(sys.argv[1], open_timeout=5)
            break
        except OSError:
            if time.monotonic() > end:
                raise
            await asyncio.sleep(0.3)
    async with ws:
        while len(out) < int(sys.argv[2]):
            out.append(json.loads(await asyncio.wait_for(ws.recv(), 20)))
    print(json.dumps({"n": len(out), "last": out[-1]}))
asyncio.run(main())
"""


PLAIN_PROBE = r"""
import sys, zmq
s = zmq.Context().socket(zmq.SUB)
s.setsockopt(zmq.SUBSCRIBE, b"")
s.setsockopt(zmq.LINGER, 0)
s.connect(sys.argv[1])
print(int(s.poll(3000) != 0))
"""


def sh(*cmd, check=True):
    return subprocess.run(cmd, capture_output=True, text=True, check=check)


@pytest.fixture
def hosts():
    if os.geteuid() != 0 or not shutil.which("ip"):
        pytest.skip("network namespaces need root and iproute2")
    tag = uuid.uuid4().hex[:6]
    a, b = f"ez3d-a-{tag}", f"ez3d-b-{tag}"
    octet = int(tag[:2], 16) % 200 + 20
    ip_a, ip_b = f"10.77.{octet}.1", f"10.77.{octet}.2"
    try:
        sh("ip", "netns", "add", a)
    except subprocess.CalledProcessError as e:
        pytest.skip(f"network namespaces are not permitted here: {e.stderr.strip()}")
    try:
        sh("ip", "netns", "add", b)
        sh("ip", "link", "add", f"va{tag}", "type", "veth", "peer", "name", f"vb{tag}")
        sh("ip", "link", "set", f"va{tag}", "netns", a)
        sh("ip", "link", "set", f"vb{tag}", "netns", b)
        for ns, dev, ip in ((a, f"va{tag}", ip_a), (b, f"vb{tag}", ip_b)):
            sh("ip", "-n", ns, "addr", "add", f"{ip}/24", "dev", dev)
            sh("ip", "-n", ns, "link", "set", dev, "up")
            sh("ip", "-n", ns, "link", "set", "lo", "up")
        yield {"a": a, "b": b, "ip_a": ip_a, "ip_b": ip_b}
    finally:
        for ns in (a, b):
            sh("ip", "netns", "del", ns, check=False)


def start(ns, args, log, env):
    return subprocess.Popen(["ip", "netns", "exec", ns, sys.executable, "-m", "ez3d", *args], stdout=log,
                            stderr=subprocess.STDOUT, env=env, start_new_session=True)


def test_weights_cross_from_the_operator_host_to_the_audience_and_projector_hosts(hosts, tmp_path):
    env = {k: v for k, v in os.environ.items() if not k.startswith("EZ3D_")}
    keys = tmp_path / "keys"
    subprocess.run([sys.executable, "-m", "ez3d", "keys", "--dir", str(keys)], check=True, capture_output=True)
    env.update(EZ3D_DATA_DIR=str(tmp_path / "data"), EZ3D_TOKEN="netns-test-token", EZ3D_CURVE_DIR=str(keys))
    a, b, ip_a, ip_b = hosts["a"], hosts["b"], hosts["ip_a"], hosts["ip_b"]
    procs = []
    log = open(tmp_path / "hosts.log", "w")
    try:
        # operator host: capture and solver listen on its own address (default ports: the
        # namespaces have their own port spaces)
        procs.append(start(a, ["capture", "--bind", ip_a], log, env))
        procs.append(start(a, ["solver", "--bind", ip_a, "--capture-host", ip_a], log, env))
        # audience host and projector host (one namespace): web and a headless desktop renderer
        procs.append(start(b, ["web", "--bind", ip_b, "--solver-host", ip_a], log, env))
        out = tmp_path / "frames"
        desk = start(b, ["desktop", "--headless", "--solver-host", ip_a, "--frames", "90", "--size", "320x240",
                         "--out", str(out)], log, env)
        probe = subprocess.run(["ip", "netns", "exec", b, sys.executable, "-c", PROBE, f"ws://{ip_b}:8080/ws", "30"],
                               capture_output=True, text=True, timeout=120, env=env)
        assert probe.returncode == 0, probe.stderr[-500:] + (tmp_path / "hosts.log").read_text()[-1500:]
        got = json.loads(probe.stdout.strip().splitlines()[-1])
        assert got["n"] == 30 and got["last"]["type"] == "blendshapes" and got["last"]["weights"]
        # the bus across the link is CURVE: a plain subscriber on the audience host gets nothing
        r = subprocess.run(["ip", "netns", "exec", b, sys.executable, "-c", PLAIN_PROBE, f"tcp://{ip_a}:5551"],
                           capture_output=True, text=True, timeout=30, env=env)
        assert r.stdout.strip() == "0", r.stderr[-500:]
        # the web server of host B is not reachable as 127.0.0.1 from host A: it really crossed the link
        r = subprocess.run(["ip", "netns", "exec", a, sys.executable, "-c",
                            "import socket; s=socket.socket(); print(s.connect_ex(('127.0.0.1', 8080)))"],
                           capture_output=True, text=True, timeout=30)
        assert r.stdout.strip() != "0"
        desk.wait(120)
        pngs = sorted(out.glob("*.png"))
        assert len(pngs) == 90
        assert desk.returncode == 0
    finally:
        stop_group(procs + [locals().get("desk")], 10)
        log.close()
