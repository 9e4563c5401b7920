"""The ``ez3d`` command: one entry point, a subcommand per service or tool (see
:mod:`ez3d.commands`). Settings are built once per command from flags → environment
(``EZ3D_…``) → ``ez3d.toml`` → defaults, and passed down to each service's ``main``.
"""
from __future__ import annotations

import argparse
import importlib
import sys

from ez3d.commands import COMMANDS
from ez3d.shared.bus import BindError


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="ez3d", description="EZ3D: markerless stereo facial capture for live puppetry.")
    sub = p.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMANDS:
        importlib.import_module(f"ez3d.commands.{name}").register(sub)
    return p


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    parser = build_parser()
    mod = importlib.import_module(f"ez3d.commands.{argv[0]}") if argv and argv[0] in COMMANDS else None
    try:
        if mod is not None and getattr(mod, "PASSES_UNKNOWN", False):
            args, rest = parser.parse_known_args(argv)
            return int(args.func(args, rest) or 0)
        args = parser.parse_args(argv)
        if not getattr(args, "func", None):
            parser.print_help()
            return 0
        return int(args.func(args) or 0)
    except KeyboardInterrupt:
        return 130
    except BindError as e:              # a port taken: one clear line, exit 2 (`ez3d up` retries)
        print(f"ez3d {argv[0] if argv else ''}: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    raise SystemExit(main())
