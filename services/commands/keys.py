"""``ez3d keys --dir DIR``: make the ZeroMQ CURVE key pairs for a show across machines."""
from __future__ import annotations

from pathlib import Path


def register(sub) -> None:
    k = sub.add_parser("keys", help="make ZeroMQ CURVE key pairs (encryption + peer authentication)")
    k.add_argument("--dir", required=True, help="folder for the keys (DIR/<name>.key_secret, DIR/public/)")
    k.add_argument("--names", nargs="+", help="service names (default: all)")
    k.add_argument("--overwrite", action="store_true", help="replace existing keys")
    k.set_defaults(func=run)


def run(args) -> int:
    from ez3d.shared.keys import SERVICE_NAMES, make_keys

    written = make_keys(args.dir, args.names or SERVICE_NAMES, args.overwrite)
    d = Path(args.dir)
    for f in written:
        print(f)
    if not written:
        print(f"keys already in {d} (use --overwrite to replace them)")
    print(f"\nOn each host set EZ3D_CURVE_DIR to a folder holding that host's <service>.key_secret files and "
          f"the whole public/ folder. Secret keys never leave their host.")
    return 0
