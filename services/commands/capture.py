"""``ez3d capture``: publish synchronised stereo frames (``frame.stereo`` on :5550)."""
from __future__ import annotations

from ez3d.shared import settings as S

from ._common import add_common, settings_from


def register(sub) -> None:
    c = sub.add_parser("capture", help="publish synchronised stereo frames (frame.stereo on :5550)")
    add_common(c)
    c.add_argument("--source", choices=["performer", "photo", "files", "cameras"])
    c.add_argument("--left", help="left video file")
    c.add_argument("--right", help="right video file")
    c.add_argument("--cameras", type=int, nargs=2, metavar=("LEFT", "RIGHT"), help="two camera indices")
    c.add_argument("--fps", type=float)
    c.add_argument("--width", type=int)
    c.add_argument("--height", type=int)
    c.add_argument("--encoding", choices=["auto", "jpeg", "png", "raw"],
                   help="frames on the bus (default auto: raw on loopback, jpeg across machines)")
    c.add_argument("--jpeg-quality", dest="jpeg_quality", type=int)
    c.add_argument("--script", help="performer script: built-in name (default, calibration, expressions, head, "
                                     "talk, still) or a JSON/CSV timeline")
    c.add_argument("--photo", help="performer photo (a file, or astronaut / grace_hopper)")
    c.add_argument("--rig", dest="performer_rig", help="performer cameras: thesis, ideal, thesis:baseline=12,k1=-0.2 "
                                                        "or a calibration file")
    c.add_argument("--effects", dest="performer_effects", help="performer camera faults, e.g. "
                                                               "noise=2,blur=0.6,exposure=0.15,drop=0.02,late=0.02")
    c.add_argument("--calib", help="calibration file of the cameras")
    c.set_defaults(func=run)


def run(args) -> int:
    if args.cameras:
        args.source = "cameras"
    elif args.left or args.right:
        args.source = "files"
    s = settings_from(S.CaptureSettings, args)
    from ez3d.capture.service import main
    return main(s)
