"""``ez3d bench TARGET``: benchmarks of the live show (figures for BENCHMARKS.md, never timed
tests). Each target is a module with ``add_arguments(parser)`` and ``run(args) -> int``."""
from __future__ import annotations

import importlib

# target → module; other services add theirs here.
TARGETS = {"solver": "ez3d.solver.bench"}


def register(sub) -> None:
    b = sub.add_parser("bench", help="benchmarks: `ez3d bench solver` (pairs/s, latency, per-stage timings)")
    targets = b.add_subparsers(dest="target", metavar="TARGET")
    for name, module in TARGETS.items():
        mod = importlib.import_module(module)
        t = targets.add_parser(name, help=(mod.__doc__ or "").strip().splitlines()[0])
        mod.add_arguments(t)
        t.set_defaults(func=mod.run)
    b.set_defaults(func=lambda args: (b.print_help(), 0)[1])
