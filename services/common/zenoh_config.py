"""Layered Zenoh configuration, as zenoh-python's examples do it: a config file, then ``--connect``,
``--listen``, ``--mode``, then ``--cfg key:json5`` overrides. Multicast scouting is off unless asked for.

The default endpoint comes from ``FORKFLEET_ZENOH_CONNECT`` (comma-separated) or ``tcp/127.0.0.1:7447``
(``tls/localhost:7447`` when secured). ``--tls DIR`` (or ``FORKFLEET_TLS``) connects with the files
``forkfleet security init`` wrote: mutual TLS as the process's identity (``controller/<v>``, ``dispatcher``, …,
``--identity`` to choose another), or TLS with that identity's password where the folder holds credentials.
"""

from __future__ import annotations

import argparse
import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from services.common import tls

DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"
DEFAULT_TLS_ENDPOINT = "tls/localhost:7447"
ENV_CONNECT = "FORKFLEET_ZENOH_CONNECT"
ENV_TLS = "FORKFLEET_TLS"
ENV_ROOT = "FORKFLEET_ROOT"


@dataclass(frozen=True)
class ZenohSettings:
    config_file: str | None = None
    mode: str = "client"
    connect: tuple[str, ...] = ()
    listen: tuple[str, ...] = ()
    overrides: tuple[tuple[str, str], ...] = ()
    scouting: bool = False
    root: str = "fleet"
    tls: Path | None = None
    """A security folder: connect securely, as ``identity``."""
    identity: str | None = None

    def endpoints(self) -> tuple[str, ...]:
        if self.connect:
            return self.connect
        if self.mode == "router" or self.listen:
            return ()
        env = os.environ.get(ENV_CONNECT, "")
        return tuple(e for e in env.split(",") if e) or (DEFAULT_TLS_ENDPOINT if self.tls else DEFAULT_ENDPOINT,)

    def build(self) -> Any:
        """The ``zenoh.Config`` (imported here so pure modules need not import zenoh)."""
        import zenoh

        config = zenoh.Config.from_file(self.config_file) if self.config_file else zenoh.Config()
        if not self.config_file:
            apply_queue_defaults(config)
        config.insert_json5("mode", json.dumps(self.mode))
        endpoints = self.endpoints()
        if endpoints:
            config.insert_json5("connect/endpoints", json.dumps(list(endpoints)))
        if self.listen:
            config.insert_json5("listen/endpoints", json.dumps(list(self.listen)))
        if not self.scouting:
            config.insert_json5("scouting/multicast/enabled", "false")
        if self.tls is not None:
            self._secure(config, endpoints)
        for key, value in self.overrides:
            config.insert_json5(key, value)
        return config

    def _secure(self, config: Any, endpoints: tuple[str, ...]) -> None:
        """TLS (mutual, or with a password) as ``identity``; ``ValueError`` / ``FileNotFoundError`` saying what
        is wrong, before any connection is tried."""
        assert self.tls is not None
        if self.identity is None:
            raise ValueError("--tls needs --identity (which certificate to connect with)")
        plain = [e for e in (*endpoints, *self.listen) if not e.startswith("tls/")]
        if plain:
            raise ValueError(f"--tls connects over tls/ endpoints only, not {', '.join(plain)}")
        credentials = tls.credentials_path(self.tls, self.identity)
        if not tls.cert_path(self.tls, self.identity).is_file() and credentials.is_file():
            user, password = tls.read_credentials(credentials)
            config.insert_json5("transport/link/tls/root_ca_certificate", json.dumps(str(self.tls / tls.CA_CERT)))
            config.insert_json5("transport/auth/usrpwd/user", json.dumps(user))
            config.insert_json5("transport/auth/usrpwd/password", json.dumps(password))
            return
        config.insert_json5("transport/link/tls", json.dumps(tls.client_tls(self.tls, self.identity)))


DATA_QUEUE_BATCHES = 16
"""Batches (of up to 64 KB) each link queues at data priority before a ``DROP`` message is dropped: Zenoh's
default absorbs a few ms of a stalled receiver, too little on a loaded 2-core machine, where the recorder lost
bursts at a fifth of the rate it can write (none at 0.57× the raw writer with this; ``forkfleet bench record``).
Only ever filled while a receiver lags; the most Zenoh allows."""


def apply_queue_defaults(config: Any) -> None:
    """forkfleet's transport defaults, on a session's or the router's ``zenoh.Config`` (a config file wins)."""
    config.insert_json5("transport/link/tx/queue/size/data", str(DATA_QUEUE_BATCHES))


UPLINK_RATES: dict[str, float] = {"pose": 2.0, "truth": 2.0, "state": 2.0, "cmd": 2.0, "feedback": 2.0}
"""Hz at most of a truck's high-rate topics that cross its Wi-Fi to the fleet (``forkfleet router --uplink``):
enough for the fleet's view and dispatching, a few tens of kbit/s in all. The truck's black box keeps them at full
rate, and replay merges the two. Goal statuses, health, liveliness, e-stops and queries are not thinned."""


def uplink_downsampling(interface: str, root: str = "*") -> str:
    """The Zenoh ``downsampling`` setting that thins ``UPLINK_RATES``'s topics leaving on ``interface``."""
    rules = [{"key_expr": f"{root}/*/{name}", "freq": freq} for name, freq in UPLINK_RATES.items()]
    return json.dumps(
        [{"id": "uplink", "interfaces": [interface], "flows": ["egress"], "messages": ["put"], "rules": rules}]
    )


WIFI_LINK: tuple[tuple[str, str], ...] = (
    ("transport/link/tx/lease", "1000"),
    ("transport/link/tx/keep_alive", "4"),
    ("connect/retry", "{period_init_ms: 250, period_max_ms: 1000, period_increase_factor: 1.5}"),
)
"""A router on a link that drops out (a truck's Wi-Fi): the link is declared dead after 1 s without traffic
(keep-alives every 250 ms, so a lost few do not kill it), and a lost connection is retried every 0.25–1 s. With
Zenoh's defaults (a 10 s lease, retries backing off to 4 s) the fleet sees a truck go 10 s late and back up to
4 s late; set on both ends of the link (the fleet's router and each truck's). A connection begun during a dropout
also waits on the kernel's SYN retransmissions, which back off after the first few: docs/site.md says which
sysctl keeps them 1 s apart."""


def parse_override(text: str) -> tuple[str, str]:
    """``KEY:JSON5`` of a ``--cfg`` flag."""
    key, sep, value = text.partition(":")
    if not sep or not key:
        raise argparse.ArgumentTypeError(f"--cfg wants KEY:JSON5, got {text!r}")
    # The value is JSON5, looser than JSON: zenoh checks it when the session opens.
    return key, value


def add_zenoh_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the Zenoh flags, the same on every command: ``--config`` is always the Zenoh configuration file."""
    group = parser.add_argument_group("zenoh")
    group.add_argument(
        "--config", "--zenoh-config", dest="zenoh_config", metavar="FILE", help="Zenoh JSON5 configuration file"
    )
    group.add_argument(
        "--mode",
        dest="zenoh_mode",
        choices=("client", "peer", "router"),
        default="client",
        help="Zenoh session mode (default client)",
    )
    group.add_argument(
        "--connect",
        dest="zenoh_connect",
        action="append",
        default=[],
        metavar="ENDPOINT",
        help=f"endpoint to connect to (repeatable; default ${ENV_CONNECT} or {DEFAULT_ENDPOINT})",
    )
    group.add_argument(
        "--listen",
        dest="zenoh_listen",
        action="append",
        default=[],
        metavar="ENDPOINT",
        help="endpoint to listen on (repeatable)",
    )
    group.add_argument(
        "--cfg",
        dest="zenoh_cfg",
        action="append",
        default=[],
        type=parse_override,
        metavar="KEY:JSON5",
        help="Zenoh configuration override (repeatable)",
    )
    group.add_argument(
        "--tls",
        type=Path,
        default=os.environ.get(ENV_TLS) or None,
        metavar="DIR",
        help=f"connect securely with the files of `forkfleet security init` (default ${ENV_TLS})",
    )
    group.add_argument("--identity", help="with --tls: the identity to connect as (default: this process's own)")
    group.add_argument("--scouting", action="store_true", help="enable multicast scouting (off by default)")
    group.add_argument("--root", default=os.environ.get(ENV_ROOT, "fleet"), help="key root (default fleet)")


def settings_from_args(args: argparse.Namespace, identity: str | None = None) -> ZenohSettings:
    """The settings the flags say; ``identity``: this process's own, used with ``--tls`` unless ``--identity``."""
    folder = getattr(args, "tls", None)
    return ZenohSettings(
        tls=Path(folder) if folder else None,
        identity=getattr(args, "identity", None) or identity,
        config_file=args.zenoh_config,
        mode=args.zenoh_mode,
        connect=tuple(args.zenoh_connect),
        listen=tuple(args.zenoh_listen),
        overrides=tuple(args.zenoh_cfg),
        scouting=args.scouting,
        root=args.root,
    )


def client_config(endpoint: str) -> Any:
    """A client session's ``zenoh.Config`` for one router endpoint (tools, benchmarks, tests)."""
    return ZenohSettings(connect=(endpoint,)).build()


def free_port(host: str = "127.0.0.1") -> int:
    """A TCP port free on ``host`` right now (for routers and emulators started by tools and tests)."""
    import socket

    with socket.socket() as sock:
        sock.bind((host, 0))
        return int(sock.getsockname()[1])


def free_port_block(count: int, host: str = "127.0.0.1", low: int = 10_000, high: int = 30_000) -> int:
    """The first of ``count`` consecutive TCP ports all free right now (an even base, below the ephemeral range
    that ``free_port`` draws from, so the two never collide)."""
    import random
    import socket

    rng = random.Random()
    for _ in range(200):
        base = rng.randrange(low, high - count) // 2 * 2
        sockets = []
        try:
            for port in range(base, base + count):
                sock = socket.socket()
                sockets.append(sock)
                sock.bind((host, port))
            return base
        except OSError:
            continue
        finally:
            for sock in sockets:
                sock.close()
    raise RuntimeError(f"no block of {count} free ports on {host}")
