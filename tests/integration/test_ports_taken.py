"""A port a service must listen on is already taken (a second `ez3d up`, another program): the
real service says which endpoint and what to do in one line and exits with 2 (which `ez3d up`
retries every 10 s), instead of a traceback or, as the solver once did, running on without a
bus."""
import os
import socket
import subprocess

import pytest

from ..conftest import ez3d_cmd

pytestmark = pytest.mark.integration


@pytest.mark.parametrize("service, port_key, words", [
    ("capture", "frames_port", "capture's publisher"),
    ("solver", "solver_port", "solver's publisher"),
    ("solver", "snapshot_port", "side channel"),
    ("web", "web_port", "(web)"),
])
def test_a_taken_port_is_a_clear_error_and_exit_2(ports, tmp_path, service, port_key, words):
    holder = socket.socket()
    holder.bind(("127.0.0.1", ports[port_key]))
    holder.listen()
    try:
        out = subprocess.run(ez3d_cmd(service), capture_output=True, text=True, timeout=90,
                             env={**os.environ, "EZ3D_DATA_DIR": str(tmp_path / "data")})
    finally:
        holder.close()
    text = out.stdout + out.stderr
    assert out.returncode == 2, text[-2000:]
    assert "cannot listen on" in text and str(ports[port_key]) in text and words in text, text[-2000:]
    assert "Address already in use" in text and "Traceback" not in text, text[-2000:]
