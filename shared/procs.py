"""Stopping child processes that run in their own session (``start_new_session=True``): the
benchmarks' and tests' services, each with its own process group."""
from __future__ import annotations

import os
import signal
import subprocess
from typing import Iterable


def stop_group(procs: subprocess.Popen | Iterable[subprocess.Popen | None], seconds: float = 10,
               sig: int = signal.SIGINT) -> None:
    """Send ``sig`` to every process group at once, wait up to ``seconds`` for each, then
    SIGKILL what is left. ``None`` entries and processes already gone are skipped."""
    group = [procs] if isinstance(procs, subprocess.Popen) else [p for p in procs if p is not None]
    for p in group:
        if p.poll() is None:
            _signal(p, sig)
    for p in group:
        try:
            p.wait(seconds)
        except subprocess.TimeoutExpired:
            _signal(p, signal.SIGKILL)
            p.wait(5)


def _signal(p: subprocess.Popen, sig: int) -> None:
    try:
        os.killpg(p.pid, sig)
    except ProcessLookupError:
        pass
