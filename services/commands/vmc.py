"""``ez3d vmc``: send the live weights and head as VMC protocol (OSC/UDP, default port 39539)."""
from __future__ import annotations

from ez3d.shared import settings as S

from ._common import add_common, settings_from


def register(sub) -> None:
    v = sub.add_parser("vmc", help="send the live weights as VMC protocol OSC (VSeeFace, Warudo, Unity, Blender)")
    add_common(v)
    v.add_argument("--host", dest="vmc_host", help="VMC receiver host (default 127.0.0.1)")
    v.add_argument("--port", dest="vmc_port", type=int, help="VMC receiver UDP port (default 39539)")
    v.add_argument("--names", choices=["arkit", "vrm"], help="blendshape names: ARKit's or VRM presets")
    v.set_defaults(func=run)


def run(args) -> int:
    s = settings_from(S.VmcSettings, args)
    from ez3d.renderer.vmc import main
    return main(s, s.vmc_host, s.vmc_port, s.names)
