"""``ez3d ping capture|solver|web``: is the service up and healthy? Exit 0 when it is (for
container health checks and operators); prints its status JSON."""
from __future__ import annotations

import json
import urllib.request

from ez3d.shared import settings as S

from ._common import add_common


def register(sub) -> None:
    p = sub.add_parser("ping", help="check that a service answers (exit status 0 when healthy)")
    p.add_argument("service", choices=["capture", "solver", "web"])
    p.add_argument("--timeout", type=float, default=2.0, help="seconds to wait for an answer")
    add_common(p)
    p.set_defaults(func=run)


def run(args) -> int:
    s, _ = S.load(S.Common, vars(args), args.config)
    host = lambda h: "127.0.0.1" if h in ("0.0.0.0", "::") else h
    try:
        if args.service == "capture":
            from ez3d.shared import bus, keys
            reply = bus.request(f"tcp://{host(s.capture_host)}:{s.clock_port}", "status",
                                timeout_ms=int(args.timeout * 1000), curve=keys.client_options(s, "tools", "capture"))
            if not reply or "error" in reply:
                print(json.dumps({"service": "capture", "up": False}))
                return 1
        else:
            port = s.rest_port if args.service == "solver" else s.web_port
            h = host(s.solver_host) if args.service == "solver" else "127.0.0.1"
            with urllib.request.urlopen(f"http://{h}:{port}/api/status", timeout=args.timeout) as r:
                reply = json.loads(r.read())
    except (OSError, ValueError, RuntimeError) as e:      # KeysError is a RuntimeError
        print(json.dumps({"service": args.service, "up": False, "error": str(e)[:200]}))
        return 1
    print(json.dumps({"up": True, **reply})[:2000])
    return 0 if not reply.get("error") else 1
