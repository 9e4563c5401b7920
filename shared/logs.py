"""Logging set-up shared by every service (one line per event, service name first).

Loggers that write request URLs (uvicorn's access log, httpx and httpcore, which the web
server's solver proxy uses) stay at WARNING whatever the level: a URL may carry the operator
token (``?token=``), and the token is never logged.
"""
from __future__ import annotations

import logging
import sys


def setup(service: str, level: str = "INFO") -> None:
    logging.basicConfig(
        level=getattr(logging, str(level).upper(), logging.INFO), stream=sys.stderr, force=True,
        format=f"%(asctime)s {service} %(levelname)s %(name)s: %(message)s", datefmt="%H:%M:%S")
    for name in QUIET:
        logging.getLogger(name).setLevel(logging.WARNING)


QUIET = ("uvicorn.access", "httpx", "httpcore")
