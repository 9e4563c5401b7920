"""Logging set-up shared by every service (one line per event, service name first)."""
from __future__ import annotations

import logging
import sys


def setup(service: str, level: str = "INFO") -> None:
    logging.basicConfig(
        level=getattr(logging, str(level).upper(), logging.INFO), stream=sys.stderr, force=True,
        format=f"%(asctime)s {service} %(levelname)s %(name)s: %(message)s", datefmt="%H:%M:%S")
    logging.getLogger("uvicorn.access").setLevel(logging.WARNING)
