"""The desktop window (a projector): moderngl on a window of its own. Needs a display; the
headless path in :mod:`.app` needs none."""
from __future__ import annotations

import logging

log = logging.getLogger("ez3d.desktop")


def run_window(settings, size, endpoint) -> int:
    try:
        import moderngl_window  # noqa: F401
    except ImportError:
        log.error("a desktop window needs moderngl-window and a display: `.venv/bin/pip install moderngl-window`; "
                  "or use --headless")
        return 2
    raise SystemExit("window mode: see issue 5")
