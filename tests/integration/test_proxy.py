"""The reverse proxy of docker-compose.yml, for real: Debian's nginx with our own templates in front
of two `ez3d web` processes, over HTTP and HTTPS/WSS with a test certificate. Audience sockets
are balanced across the web processes and every one of them receives the live stream."""
import asyncio
import json
import os
import shutil
import signal
import ssl
import string
import subprocess

import pytest

from ..conftest import ROOT, free_port, http_json, needs_model, port_open, running, wait_for

pytestmark = [pytest.mark.integration, needs_model]
NGINX = shutil.which("nginx") or "/usr/sbin/nginx"


def render(template: str, **values) -> str:
    """envsubst as the nginx image does it: only the variables given are replaced."""
    return string.Template(template).safe_substitute(values)


@pytest.fixture
def nginx(tmp_path):
    if not os.path.exists(NGINX):
        pytest.skip("nginx is not installed (the test set-up installs Debian's nginx-light)")

    def start(upstreams, http_port, tls_port):
        tls = tmp_path / "tls"
        subprocess.run([str(ROOT / "scripts" / "make-test-cert"), str(tls)], check=True, capture_output=True)
        servers = " ".join(f"server 127.0.0.1:{p};" for p in upstreams)
        locations = tmp_path / "ez3d-locations.conf"
        locations.write_text((ROOT / "deploy/nginx/ez3d-locations.conf").read_text())
        conf = [render((ROOT / "deploy/nginx/templates/ez3d.conf.template").read_text(),
                       EZ3D_WEB_SERVERS=servers, EZ3D_PROXY_PORT=str(http_port)),
                render((ROOT / "deploy/nginx/tls-templates/ez3d-tls.conf.template").read_text(),
                       EZ3D_TLS_PORT=str(tls_port), EZ3D_TLS_CERT=str(tls / "cert.pem"), EZ3D_TLS_KEY=str(tls / "key.pem"))]
        body = "\n".join(conf).replace("/etc/nginx/ez3d-locations.conf", str(locations))
        main = tmp_path / "nginx.conf"
        main.write_text(f"""
daemon off; worker_processes 1; pid {tmp_path}/nginx.pid; error_log {tmp_path}/error.log warn;
events {{ worker_connections 256; }}
http {{ access_log off; client_body_temp_path {tmp_path}/body; proxy_temp_path {tmp_path}/proxy;
        fastcgi_temp_path {tmp_path}/fcgi; uwsgi_temp_path {tmp_path}/uwsgi; scgi_temp_path {tmp_path}/scgi;
        {body} }}
""")
        check = subprocess.run([NGINX, "-t", "-c", str(main)], capture_output=True, text=True)
        assert check.returncode == 0, check.stderr
        proc = subprocess.Popen([NGINX, "-c", str(main)], stderr=subprocess.DEVNULL)
        wait_for(lambda: port_open(http_port) and port_open(tls_port), 10, 0.1, "nginx")
        return proc, tls / "cert.pem"

    procs = []
    yield lambda *a: (lambda r: procs.append(r[0]) or r)(start(*a))
    for p in procs:
        p.send_signal(signal.SIGQUIT)
        p.wait(10)


async def audience(url, n_clients, n_msgs, cafile=None):
    import websockets
    ctx = ssl.create_default_context(cafile=str(cafile)) if cafile else None

    async def one():
        got = 0
        async with websockets.connect(url, ssl=ctx, open_timeout=10) as ws:
            while got < n_msgs:
                m = json.loads(await asyncio.wait_for(ws.recv(), 15))
                got += m.get("type") == "blendshapes"
        return got
    return await asyncio.gather(*(one() for _ in range(n_clients)))


def test_audience_sockets_are_balanced_over_two_web_processes_over_http_and_wss(ports, tmp_path, nginx):
    web2 = free_port()
    wait = (ports["rest_port"],)
    with running(["capture"], tmp_path / "capture.log"), \
            running(["solver"], tmp_path / "solver.log", wait), \
            running(["web"], tmp_path / "web1.log", (ports["web_port"],)), \
            running(["web", "--web-port", str(web2)], tmp_path / "web2.log", (web2,)):
        http_port, tls_port = free_port(), free_port()
        _, cert = nginx([ports["web_port"], web2], http_port, tls_port)
        wait_for(lambda: (http_json(f"http://127.0.0.1:{ports['rest_port']}/api/status") or {})
                 .get("counters", {}).get("ok", 0) > 3, 60, 0.3, "the solver to solve frames")

        async def both():
            return await asyncio.gather(
                audience(f"ws://127.0.0.1:{http_port}/ws", 3, 10),
                audience(f"wss://localhost:{tls_port}/ws", 3, 10, cafile=cert),
                watch_clients())

        async def watch_clients():
            # while the six sockets are open, each web process must hold some of them
            seen = {ports["web_port"]: 0, web2: 0}
            for _ in range(100):
                for p in seen:
                    st = await asyncio.to_thread(http_json, f"http://127.0.0.1:{p}/api/status")
                    seen[p] = max(seen[p], (st or {}).get("clients", 0))
                if all(seen.values()) and sum(seen.values()) >= 6:
                    break
                await asyncio.sleep(0.1)
            return seen

        plain, secure, seen = asyncio.run(both())
        assert plain == [10] * 3 and secure == [10] * 3
        assert all(v >= 1 for v in seen.values()), seen
        page = http_json(f"http://127.0.0.1:{http_port}/api/status")
        assert page and page["service"] == "web"
