"""``forkfleet broker``: an MQTT broker for VDA 5050 on this machine (amqtt, a real broker in Python), for a lab
or a site without one of its own. A site with Mosquitto, EMQX or HiveMQ points the gateway at that instead.

Without ``--users`` any client may connect (keep it on loopback); with it, clients log in with a name and a
password kept as an Argon2 hash.

Examples::

    forkfleet broker                          # mqtt://127.0.0.1:1883, anonymous
    forkfleet broker --add-user fleet --users users.txt < password.txt   # add a login, then exit
    forkfleet broker --listen 0.0.0.0:8883 --cert broker.pem --key broker.key --users users.txt
"""

from __future__ import annotations

import argparse
import asyncio
import logging
import re
import signal
import sys
from pathlib import Path
from typing import Any

DEFAULT_LISTEN = "127.0.0.1:1883"
log = logging.getLogger(__name__)


def build_parser(parser: argparse.ArgumentParser | None = None) -> argparse.ArgumentParser:
    parser = parser or argparse.ArgumentParser(prog="forkfleet broker", description=__doc__)
    parser.add_argument("--listen", default=DEFAULT_LISTEN, help=f"HOST:PORT to listen on (default {DEFAULT_LISTEN})")
    parser.add_argument("--cert", type=Path, help="server certificate (PEM): TLS on")
    parser.add_argument("--key", type=Path, help="server private key (PEM)")
    parser.add_argument("--users", type=Path, help="logins (NAME:ARGON2-HASH per line): clients must log in")
    parser.add_argument("--add-user", metavar="NAME", help="add NAME to --users, the password read from stdin")
    parser.add_argument("--log-level", default="WARNING")
    return parser


def host_port(text: str) -> tuple[str, int]:
    """``HOST:PORT`` (``ValueError`` saying what is wrong)."""
    host, sep, port = text.rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise ValueError(f"--listen {text!r}: expected HOST:PORT with a port 1–65535")
    return host, int(port)


def broker_config(
    listen: str, cert: Path | None = None, key: Path | None = None, users: Path | None = None
) -> dict[str, Any]:
    """amqtt's configuration: one TCP listener (TLS with ``cert`` and ``key``); logins from ``users``, or
    anonymous clients without it."""
    host, port = host_port(listen)
    listener: dict[str, Any] = {"type": "tcp", "bind": f"{host}:{port}"}
    if cert is not None and key is not None:
        listener |= {"ssl": True, "certfile": str(cert), "keyfile": str(key)}
    plugins: dict[str, dict[str, Any]]
    if users is not None:
        plugins = {"amqtt.plugins.authentication.FileAuthPlugin": {"password_file": str(users)}}
    else:
        plugins = {"amqtt.plugins.authentication.AnonymousAuthPlugin": {"allow_anonymous": True}}
    return {"listeners": {"default": listener}, "plugins": plugins}


NAME = re.compile(r"^[A-Za-z0-9_.-]{1,64}$")


def add_user(users: Path, name: str, password: str) -> None:
    """Add (or replace) the login ``name`` in ``users`` with an Argon2 hash of ``password``."""
    from pwdlib import PasswordHash
    from pwdlib.hashers.argon2 import Argon2Hasher

    if not NAME.match(name):
        raise ValueError(f"--add-user {name!r}: a name of letters, digits, '_', '.', '-' (≤ 64)")
    if not password:
        raise ValueError("--add-user: no password on stdin")
    existing = users.read_text().splitlines() if users.exists() else []
    lines = [line for line in existing if not line.startswith(name + ":")]
    lines.append(f"{name}:{PasswordHash((Argon2Hasher(),)).hash(password)}")
    users.write_text("\n".join(lines) + "\n")
    users.chmod(0o600)


async def serve(config: dict[str, Any], stop: asyncio.Event) -> None:
    from amqtt.broker import Broker

    broker = Broker(config)
    await broker.start()
    print(f"[forkfleet broker] listening on {config['listeners']['default']['bind']}", flush=True)
    await stop.wait()
    await broker.shutdown()


def run(args: argparse.Namespace) -> int:
    if args.add_user is not None:
        if args.users is None:
            print("forkfleet broker: --add-user needs --users FILE", file=sys.stderr)
            return 2
        try:
            add_user(args.users, args.add_user, sys.stdin.readline().rstrip("\n"))
        except (ValueError, OSError) as problem:
            print(f"forkfleet broker: {problem}", file=sys.stderr)
            return 2
        print(f"forkfleet broker: {args.add_user} may log in ({args.users})")
        return 0
    if args.users is not None and not args.users.is_file():
        print(f"forkfleet broker: --users {args.users}: no such file", file=sys.stderr)
        return 2
    if (args.cert is None) != (args.key is None):
        print("forkfleet broker: --cert and --key go together", file=sys.stderr)
        return 2
    for flag, path in (("--cert", args.cert), ("--key", args.key)):
        if path is not None and not path.is_file():
            print(f"forkfleet broker: {flag} {path}: no such file", file=sys.stderr)
            return 2
    try:
        config = broker_config(args.listen, args.cert, args.key, args.users)
    except ValueError as problem:
        print(f"forkfleet broker: {problem}", file=sys.stderr)
        return 2
    logging.basicConfig(level=args.log_level)

    async def main() -> None:
        stop = asyncio.Event()
        loop = asyncio.get_running_loop()
        for signum in (signal.SIGINT, signal.SIGTERM):
            loop.add_signal_handler(signum, stop.set)
        await serve(config, stop)

    try:
        asyncio.run(main())
    except OSError as problem:
        print(f"forkfleet broker: cannot listen on {args.listen}: {problem.strerror or problem}", file=sys.stderr)
        return 1
    return 0
