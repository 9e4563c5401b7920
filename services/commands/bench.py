"""``ez3d bench TARGET``: benchmarks of the live show (figures for BENCHMARKS.md, never timed
tests). Each target names a module, its ``add_arguments(parser)`` and its ``run(args) -> int``."""
from __future__ import annotations

import importlib

# target → (module, add-arguments function, run function); other services add theirs here.
TARGETS = {
    "solver": ("ez3d.solver.bench", "add_arguments", "run"),
    "filters": ("ez3d.solver.benches", "add_filters_arguments", "run_filters"),
    "solvers": ("ez3d.solver.benches", "add_solvers_arguments", "run_solvers"),
}
HELP = {"solver": "the live show: stereo pairs/s, capture→publish latency, per-stage timings",
        "filters": "every filter design: jitter on still segments vs lag on fast moves (videos, truth)",
        "solvers": "ratio vs learned per shape: error against truth, consistency between views"}


def register(sub) -> None:
    b = sub.add_parser("bench", help="benchmarks: `ez3d bench solver` (pairs/s, latency, per-stage timings)")
    targets = b.add_subparsers(dest="target", metavar="TARGET")
    for name, (module, add, run) in TARGETS.items():
        mod = importlib.import_module(module)
        t = targets.add_parser(name, help=HELP.get(name, name))
        getattr(mod, add)(t)
        t.set_defaults(func=getattr(mod, run))
    b.set_defaults(func=lambda args: (b.print_help(), 0)[1])
