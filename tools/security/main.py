"""``forkfleet security``: identities, certificates and the router's ACL for a fleet.

Examples::

    forkfleet security init --fleet site.json --out security        # a development CA and every identity
    forkfleet security init --fleet site.json --out security --ca-cert site-ca.pem --ca-key site-ca.key
    forkfleet security init --fleet site.json --out security --auth password   # no PKI: TLS + user/password
    forkfleet security issue --out security --identity controller/forklift-1  # rotate one certificate
    forkfleet security acl --fleet site.json --out security         # the router's config again (an identity revoked)
    forkfleet security show --out security                          # what the folder holds, and when it expires
    forkfleet security init --fleet site.json --out security --truck-routers tls/fleet-server:7447 --host fleet-server

With ``--truck-routers`` every truck runs its own router: ``router/<v>.json5`` is its configuration (TLS on board
and to the fleet's router as ``router/<v>``, the truck's own ACL), and the fleet's ACL lets each truck's router do
what that truck's processes may, no more.

The folder then holds ``ca.pem``, a certificate and key per identity (``controller/forklift-1.pem`` / ``.key``,
keys 0600), the router's ``router.pem`` / ``router.key`` and ``router.json5`` (TLS-only listener, default-deny
ACL by certificate name, size limits per key class). Give every process ``--tls FOLDER``.
"""

from __future__ import annotations

import argparse
import datetime as dt
import sys
from dataclasses import replace
from pathlib import Path

from schemas.acl import Fleet
from services.common.tls import CA_CERT, ROUTER, check_identity
from tools.security import folder
from tools.security.config import DEFAULT_LISTEN, load_fleet
from tools.security.pki import CA_KEY, Authority, identity_hosts, issue, issue_router, load_authority, router_hosts


def build_parser(parser: argparse.ArgumentParser | None = None) -> argparse.ArgumentParser:
    parser = parser or argparse.ArgumentParser(
        prog="forkfleet security", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    commands = parser.add_subparsers(dest="command", required=True)
    init = commands.add_parser("init", help="a CA (or yours), every identity's certificate, the router's config")
    init.add_argument("--fleet", type=Path, required=True, metavar="FLEET.json", help="vehicles, operators, root")
    init.add_argument("--out", type=Path, required=True, metavar="DIR")
    init.add_argument("--ca-cert", type=Path, help="your CA's certificate (PEM) instead of a development CA")
    init.add_argument("--ca-key", type=Path, help="your CA's private key (PEM, unencrypted)")
    init.add_argument("--auth", choices=("tls", "password"), default="tls", help="mutual TLS (default) or passwords")
    init.add_argument("--days", type=int, default=365, help="validity of the certificates issued (default 365)")
    init.add_argument("--bench", action="store_true", help=argparse.SUPPRESS)  # the benchmarks' own identity
    init.add_argument(
        "--keep", action="store_true", help="do nothing when DIR already holds this fleet's certificates (compose)"
    )
    _router_arguments(init)
    again = commands.add_parser("issue", help="a new certificate for one identity (rotation)")
    again.add_argument("--out", type=Path, required=True, metavar="DIR")
    again.add_argument("--identity", required=True, help="e.g. controller/forklift-1, operator/alice, router")
    again.add_argument("--days", type=int, default=365)
    again.add_argument("--host", action="append", default=[], help="with --identity router: a name it is reached by")
    acl = commands.add_parser("acl", help="the router's config again from the fleet (after adding or revoking)")
    acl.add_argument("--fleet", type=Path, required=True, metavar="FLEET.json")
    acl.add_argument("--out", type=Path, required=True, metavar="DIR")
    acl.add_argument("--auth", choices=("tls", "password"), default="tls")
    _router_arguments(acl)
    show = commands.add_parser("show", help="the identities in a folder and when each expires")
    show.add_argument("--out", type=Path, required=True, metavar="DIR")
    return parser


def _router_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--listen", action="append", default=[], help=f"router endpoint (default {DEFAULT_LISTEN})")
    parser.add_argument("--host", action="append", default=[], help="a name the router is reached by (repeatable)")
    parser.add_argument("--paths-as", type=Path, help="where DIR is mounted for the router (e.g. in a container)")
    parser.add_argument(
        "--truck-routers",
        metavar="ENDPOINT",
        help="each truck runs its own router, connecting to the fleet's at ENDPOINT (tls/HOST:PORT)",
    )


def _authority(args: argparse.Namespace) -> Authority | None:
    """The site's CA when given (its certificate copied into the folder), else None: the folder's own."""
    if (args.ca_cert is None) != (args.ca_key is None):
        raise ValueError("--ca-cert and --ca-key go together")
    if args.ca_cert is None:
        return None
    ca = load_authority(args.ca_cert, args.ca_key)
    args.out.mkdir(parents=True, exist_ok=True, mode=0o700)
    (args.out / CA_CERT).write_bytes(args.ca_cert.read_bytes())
    return ca


def init(args: argparse.Namespace) -> int:
    fleet = _onboard(load_fleet(args.fleet), args)
    if args.bench:
        fleet = replace(fleet, bench=True)
    if args.keep and folder.holds(args.out, fleet):
        print(f"{args.out}: certificates for this fleet already there (--keep): nothing done")
        return 0
    hosts = folder.make(
        args.out,
        fleet,
        _authority(args),
        tuple(args.listen),
        tuple(args.host),
        args.auth,
        args.days,
        args.paths_as,
        args.truck_routers,
    )
    identities = fleet.identities()
    print(
        f"{args.out}: CA {'(yours)' if args.ca_cert else '(development)'}, router certificate for "
        f"{', '.join(hosts)}, {len(identities)} identities by {'certificate' if args.auth == 'tls' else 'password'} "
        f"({', '.join(identities[:4])}, …), router.json5"
    )
    return 0


def reissue(args: argparse.Namespace) -> int:
    identity = args.identity if args.identity == ROUTER else check_identity(args.identity)
    ca = load_authority(args.out / CA_CERT, args.out / CA_KEY)
    if identity == ROUTER:
        path = issue_router(ca, args.out, hosts=router_hosts(tuple(args.host)), days=args.days)
    else:
        path = issue(ca, identity, args.out, days=args.days, hosts=identity_hosts(identity, tuple(args.host)))
    print(f"{path}: new certificate and key for {identity}; restart that process to use them")
    return 0


def _onboard(fleet: Fleet, args: argparse.Namespace) -> Fleet:
    return replace(fleet, onboard_routers=True) if args.truck_routers else fleet


def acl(args: argparse.Namespace) -> int:
    fleet = _onboard(load_fleet(args.fleet), args)
    folder.write_config(args.out, fleet, tuple(args.listen), args.auth, args.paths_as, args.truck_routers)
    print(f"{args.out / 'router.json5'}: {len(fleet.identities())} identities; restart the router to apply it")
    return 0


def show(args: argparse.Namespace) -> int:
    from tools.security.pki import common_name

    now = dt.datetime.now(dt.UTC)
    from cryptography import x509

    for path in sorted(args.out.rglob("*.pem")):
        cert = x509.load_pem_x509_certificate(path.read_bytes())
        left = (cert.not_valid_after_utc - now).days
        expires = cert.not_valid_after_utc
        print(f"{common_name(path):36s} {path.relative_to(args.out)}  expires {expires:%Y-%m-%d} ({left} d)")
    return 0


def run(args: argparse.Namespace) -> int:
    handlers = {"init": init, "issue": reissue, "acl": acl, "show": show}
    try:
        return handlers[args.command](args)
    except (ValueError, OSError) as error:
        print(f"forkfleet security {args.command}: {error}", file=sys.stderr)
        return 2


def main(argv: list[str] | None = None) -> int:
    return run(build_parser().parse_args(argv))
