"""ZeroMQ CURVE keys: encryption and peer authentication across machines.

``ez3d keys --dir DIR`` makes one key pair per service name::

    DIR/<name>.key_secret      the service's own secret (keep it on its host only; mode 600)
    DIR/public/<name>.key      every public key: a host needs the public keys of the servers it
                               connects to, and a server the public keys of the clients it allows

With ``curve_dir`` set (``EZ3D_CURVE_DIR``), a server socket (capture's and solver's PUB and
ROUTER) encrypts and accepts only clients whose public key is in ``DIR/public/``; a client
socket (solver's, web's, desktop's, vmc's SUB/DEALER) proves its own key and checks the
server's. Unset, the bus is plain TCP: fine on one machine or a closed show network.
"""
from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import zmq
import zmq.auth

SERVICE_NAMES = ("capture", "solver", "web", "desktop", "vmc", "replay", "tools")


class KeysError(RuntimeError):
    """A key file that is missing or unreadable; the message names it."""


def make_keys(directory: str | os.PathLike, names=SERVICE_NAMES, overwrite: bool = False) -> list[Path]:
    """Create the key pairs (skipping existing ones unless ``overwrite``); returns files written."""
    d = Path(directory)
    pub = d / "public"
    pub.mkdir(parents=True, exist_ok=True)
    d.chmod(0o700)
    written = []
    for name in names:
        secret = d / f"{name}.key_secret"
        if secret.exists() and not overwrite:
            continue
        public_file, secret_file = zmq.auth.create_certificates(str(d), name)
        os.chmod(secret_file, 0o600)
        target = pub / f"{name}.key"
        os.replace(public_file, target)
        written += [Path(secret_file), target]
    return written


@dataclass
class Curve:
    """The keys of one service: its own pair and the folder of public keys it trusts."""

    name: str
    public: bytes
    secret: bytes
    public_dir: Path

    @classmethod
    def load(cls, directory: str | os.PathLike, name: str) -> "Curve":
        d = Path(directory)
        f = d / f"{name}.key_secret"
        if not f.is_file():
            raise KeysError(f"no CURVE secret key {f}: run `ez3d keys --dir {d}` and copy {f.name} to this host")
        try:
            public, secret = zmq.auth.load_certificate(str(f))
        except (ValueError, OSError) as e:
            raise KeysError(f"{f}: not a usable key file ({e})") from None
        if not secret:
            raise KeysError(f"{f}: holds no secret key")
        return cls(name, public, secret, d / "public")

    def server_public(self, server: str) -> bytes:
        f = self.public_dir / f"{server}.key"
        if not f.is_file():
            raise KeysError(f"no public key of {server!r} at {f}")
        return zmq.auth.load_certificate(str(f))[0]

    def as_server(self) -> dict:
        return {"public": self.public, "secret": self.secret}

    def as_client(self, server: str) -> dict:
        return {"public": self.public, "secret": self.secret, "server_public": self.server_public(server)}


_authenticators: dict[int, object] = {}


def authenticate(curve: Curve, ctx: zmq.Context | None = None):
    """Start (once per context) the ZAP handler that admits only clients whose public key is in
    ``curve.public_dir``. Must run before a server socket binds."""
    from zmq.auth.thread import ThreadAuthenticator

    ctx = ctx or zmq.Context.instance()
    auth = _authenticators.get(id(ctx))
    if auth is None:
        auth = ThreadAuthenticator(ctx)
        auth.start()
        _authenticators[id(ctx)] = auth
    auth.configure_curve(domain="*", location=str(curve.public_dir))
    return auth


def for_settings(settings, name: str) -> Curve | None:
    """The service's keys when ``settings.curve_dir`` is set, else None (plain TCP)."""
    if not getattr(settings, "curve_dir", None):
        return None
    return Curve.load(settings.curve_dir, name)


def server_options(settings, name: str, ctx: zmq.Context | None = None) -> dict | None:
    """CURVE options for the server sockets (PUB, ROUTER) of service ``name``, with the
    authenticator started (so call it before binding); None without ``curve_dir``.
    Raises :class:`KeysError` when the keys are missing."""
    c = for_settings(settings, name)
    if c is None:
        return None
    authenticate(c, ctx)
    return c.as_server()


def client_options(settings, name: str, server: str) -> dict | None:
    """CURVE options for a client socket of service ``name`` connecting to ``server``; None
    without ``curve_dir``. Raises :class:`KeysError` when a key is missing."""
    c = for_settings(settings, name)
    return c.as_client(server) if c is not None else None
