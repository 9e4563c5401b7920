"""``ez3d up``: run the show (capture, solver, web; ``--desktop`` too) as supervised processes."""
from __future__ import annotations

import os

from ez3d.shared import logs
from ez3d.shared import settings as S

# ``up`` takes unknown flags and passes them to the capture service (e.g. --script, --photo).
PASSES_UNKNOWN = True


def register(sub) -> None:
    up = sub.add_parser("up", help="run the show: capture, solver and web as supervised processes")
    up.add_argument("--role", choices=["all", "operator", "projector", "web"], default="all",
                    help="which services this machine runs")
    up.add_argument("--desktop", action="store_true", help="also open the desktop renderer")
    up.add_argument("--config")
    up.set_defaults(func=run)


def run(args, passthrough: list[str]) -> int:
    from ez3d import supervisor
    from ez3d.shared.auth import new_token

    logs.setup("up", "INFO")
    env = dict(os.environ)
    made = False
    if not env.get("EZ3D_TOKEN"):
        env["EZ3D_TOKEN"] = new_token()
        made = True
    if args.config:
        env["EZ3D_CONFIG"] = args.config
    s, _ = S.load(S.WebSettings, {}, args.config)
    host = s.bind if s.bind not in ("0.0.0.0", "::") else "127.0.0.1"
    roles = supervisor.ROLES[args.role]
    print("EZ3D is starting:", flush=True)
    if "web" in roles:
        print(f"  audience   http://{host}:{s.web_port}/", flush=True)
        print(f"  operator   http://{host}:{s.web_port}/operator", flush=True)
        print(f"  stream     ws://{host}:{s.web_port}/ws", flush=True)
    if "solver" in roles:
        print(f"  solver API http://{host}:{s.rest_port}/docs", flush=True)
    if made:
        print(f"  operator token (EZ3D_TOKEN was unset): {env['EZ3D_TOKEN']}", flush=True)
    print("Ctrl-C stops everything.", flush=True)
    return supervisor.main(args.role, args.desktop, {"capture": passthrough}, env)
