"""``ez3d desktop``: the avatar in a window (a projector) or headless through EGL."""
from __future__ import annotations

from ez3d.shared import settings as S

from ._common import add_common, settings_from


def register(sub) -> None:
    d = sub.add_parser("desktop", help="the avatar in a window (projector) or headless through EGL")
    add_common(d)
    d.add_argument("--avatar", help="pose-set folder or GLB (default: the built-in head)")
    d.add_argument("--size", help="WxH, e.g. 1280x720")
    d.add_argument("--fullscreen", action="store_true", default=None)
    d.add_argument("--monitor", type=int)
    d.add_argument("--headless", action="store_true", help="render offscreen (EGL), no window")
    d.add_argument("--frames", type=int, default=120, help="frames to render headless")
    d.add_argument("--out", help="folder for headless PNG frames")
    d.add_argument("--bench", action="store_true", help="render --frames with moving weights, print timing JSON")
    d.set_defaults(func=run)


def run(args) -> int:
    s = settings_from(S.DesktopSettings, args)
    from ez3d.renderer.desktop.app import main
    return main(s, headless=args.headless, frames=args.frames, out=args.out, bench=args.bench)
