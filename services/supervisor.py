"""``ez3d up``: start the services of one machine as child processes, keep them running, stop
them all on Ctrl-C.

A child that exits or is killed is restarted at once the first time, then with exponential
back-off (0.5 s doubling to 10 s; reset after it has run for 30 s), and the reason is logged.
A child that exits with status 2 (it cannot run as configured: no camera, no display) is retried
every 10 s only. SIGINT/SIGTERM stop every child
(SIGTERM, then SIGKILL after a grace period) so every port is free when ``up`` returns.
"""
from __future__ import annotations

import logging
import os
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field

log = logging.getLogger("ez3d.up")

ROLES = {
    "all": ("capture", "solver", "web"),
    "operator": ("capture", "solver"),
    "web": ("web",),
    "projector": ("desktop",),
}
STABLE_S = 30.0
MAX_BACKOFF_S = 10.0
USAGE_ERROR = 2          # the exit status of a service that cannot run as configured
GRACE_S = 4.0


@dataclass
class Child:
    name: str
    argv: list[str]
    proc: subprocess.Popen | None = None
    restarts: int = 0
    backoff: float = 0.0
    started: float = 0.0
    next_start: float = 0.0
    history: list[str] = field(default_factory=list)

    def start(self, env) -> None:
        self.proc = subprocess.Popen(self.argv, env=env, start_new_session=False)
        self.started = time.monotonic()
        log.info("started %s (pid %d)", self.name, self.proc.pid)


def describe_exit(code: int) -> str:
    if code < 0:
        try:
            return f"killed by {signal.Signals(-code).name}"
        except ValueError:
            return f"killed by signal {-code}"
    return f"exited with status {code}"


class Supervisor:
    def __init__(self, children: list[Child], env: dict[str, str]):
        self.children = children
        self.env = env
        self.stopping = False

    def _on_signal(self, signum, frame):
        self.stopping = True

    def run(self) -> int:
        signal.signal(signal.SIGINT, self._on_signal)
        signal.signal(signal.SIGTERM, self._on_signal)
        for c in self.children:
            c.start(self.env)
        try:
            while not self.stopping:
                now = time.monotonic()
                for c in self.children:
                    if c.proc is not None:
                        code = c.proc.poll()
                        if code is None:
                            if now - c.started > STABLE_S:
                                c.backoff = 0.0
                            continue
                        reason = describe_exit(code)
                        c.history.append(reason)
                        if code == USAGE_ERROR:
                            # it cannot run as configured (no camera, no display...): its own log
                            # says why; retry slowly in case the cause goes away (a camera plugged in)
                            c.backoff = MAX_BACKOFF_S
                        log.warning("%s %s; restarting in %.1f s", c.name, reason, c.backoff)
                        c.proc = None
                        c.next_start = now + c.backoff
                        c.backoff = min(max(c.backoff * 2, 0.5), MAX_BACKOFF_S)
                    elif now >= c.next_start:
                        c.restarts += 1
                        c.start(self.env)
                time.sleep(0.1)
        finally:
            self.stop_all()
        return 0

    def stop_all(self) -> None:
        live = [c for c in self.children if c.proc and c.proc.poll() is None]
        for c in live:
            try:
                c.proc.send_signal(signal.SIGTERM)
            except ProcessLookupError:
                pass
        end = time.monotonic() + GRACE_S
        for c in live:
            try:
                c.proc.wait(max(0.1, end - time.monotonic()))
            except subprocess.TimeoutExpired:
                log.warning("%s did not stop in %.0f s: killing it", c.name, GRACE_S)
                c.proc.kill()
                c.proc.wait(2)
        log.info("all stopped")


def child_argv(name: str, passthrough: list[str]) -> list[str]:
    return [sys.executable, "-m", "ez3d", name, *passthrough]


def main(role: str, desktop: bool, passthrough: dict[str, list[str]], env: dict[str, str]) -> int:
    names = list(ROLES[role])
    if desktop and "desktop" not in names:
        names.append("desktop")
    children = [Child(n, child_argv(n, passthrough.get(n, []))) for n in names]
    return Supervisor(children, env).run()
