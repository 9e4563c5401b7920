"""``ez3d config show [SERVICE]``: the effective configuration and where each value came from."""
from __future__ import annotations

import json

from ez3d.shared import settings as S


def register(sub) -> None:
    cf = sub.add_parser("config", help="configuration: `ez3d config show` prints it with its sources")
    cf.add_argument("action", choices=["show"])
    cf.add_argument("service", nargs="?", choices=list(S.SERVICES))
    cf.add_argument("--config")
    cf.add_argument("--json", action="store_true")
    cf.set_defaults(func=run)


def run(args) -> int:
    services = [args.service] if args.service else list(S.SERVICES)
    out = {}
    for name in services:
        s, src = S.load(S.SERVICES[name], {}, args.config)
        values = s.model_dump(mode="json")
        if values.get("token"):
            values["token"] = "**********"
        out[name] = {k: {"value": values[k], "source": src[k]} for k in values}
    if args.json:
        print(json.dumps(out, indent=2))
    else:
        for name, fields in out.items():
            print(f"[{name}]")
            for k, v in fields.items():
                print(f"  {k:16s} = {json.dumps(v['value']):40s} # {v['source']}")
    return 0
