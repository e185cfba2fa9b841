"""Access control on a real router with the configuration `forkfleet security init` generates: who cannot connect
(no certificate, another CA's, an expired one, plain TCP, a wrong password), and what each identity cannot do once
connected (every forged put, subscription and queryable is dropped by the router), beside the legitimate traffic
that must still flow. The whole stack, secured, is driven end to end in ``test_up_secure_drives_a_goal``."""

from __future__ import annotations

import datetime as dt
import json
import os
import stat
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest

from schemas.acl import Fleet, access_control, grants
from services.common import tls
from services.common.zenoh_config import ZenohSettings, free_port
from tests.conftest import REPO, Process, wait_for
from tools import cli

VEHICLES = ("forklift-1", "forklift-2")


def secured(folder: Path, port: int, identity: str, *, plain: bool = False) -> Any:
    """A zenoh session as ``identity`` (its files in ``folder``); ``plain``: TCP instead of TLS."""
    import zenoh

    endpoint = f"{'tcp' if plain else 'tls'}/127.0.0.1:{port}"
    if plain:
        return zenoh.open(ZenohSettings(connect=(endpoint,)).build())
    return zenoh.open(ZenohSettings(connect=(endpoint,), tls=folder, identity=identity).build())


@pytest.fixture(scope="module")
def security(tmp_path_factory: pytest.TempPathFactory) -> Path:
    folder = tmp_path_factory.mktemp("security")
    fleet = folder / "site.json"
    fleet.write_text(json.dumps({"vehicles": list(VEHICLES), "operators": ["alice"]}))
    assert cli.main(["security", "init", "--fleet", str(fleet), "--out", str(folder / "sec")]) == 0
    return folder / "sec"


@pytest.fixture(scope="module")
def secure_router(security: Path, tmp_path_factory: pytest.TempPathFactory) -> Iterator[int]:
    port = free_port()
    log = tmp_path_factory.mktemp("router") / "router.log"
    proc = Process(["router", "--secure", str(security), "--listen", f"tls/127.0.0.1:{port}"], log)
    proc.wait_output("listening on")
    yield port
    proc.stop()


def test_init_writes_every_identity_with_private_keys(security: Path) -> None:
    from tools.security.pki import common_name

    identities = Fleet(VEHICLES, ("alice",)).identities()
    assert len(identities) == 3 * len(VEHICLES) + 6  # sim, dispatcher, recorder, viewer, vda5050, operator
    for identity in [*identities, "router"]:
        assert common_name(tls.cert_path(security, identity)) == identity
        mode = stat.S_IMODE(os.stat(tls.key_path(security, identity)).st_mode)
        assert mode == 0o600, f"{identity}: key mode {oct(mode)}"
    config = json.loads((security / "router.json5").read_text())
    assert config["access_control"]["default_permission"] == "deny"
    assert all(e.startswith("tls/") for e in config["listen"]["endpoints"])
    assert config["transport"]["link"]["tls"]["enable_mtls"] is True


def test_no_identity_touches_another_trucks_keys() -> None:
    fleet = Fleet(VEHICLES)
    for vehicle in VEHICLES:
        other = next(v for v in VEHICLES if v != vehicle)
        for role in ("localisation", "controller", "plc"):
            g = grants(f"{role}/{vehicle}", fleet)
            keys = [k for field in (g.put, g.subscribe, g.serve, g.query, g.token, g.watch) for k in field]
            assert keys and not [k for k in keys if f"/{other}/" in k or "*" in k], (role, vehicle, keys)
    acl = access_control(fleet)
    assert {s["id"] for s in acl["subjects"]} == set(fleet.identities())


def test_a_group_identity_has_its_trucks_rights_and_no_more() -> None:
    fleet = Fleet(("f-1", "f-2", "f-3"), groups=(("rack-a", ("f-1", "f-2")),))
    assert {"controller/rack-a", "plc/rack-a"} <= set(fleet.identities())
    group = grants("controller/rack-a", fleet)
    one, two = grants("controller/f-1", fleet), grants("controller/f-2", fleet)
    assert set(group.put) == set(one.put) | set(two.put) and set(group.serve) == set(one.serve) | set(two.serve)
    assert not [k for k in (*group.put, *group.subscribe, *group.serve) if "/f-3/" in k]
    for bad in ((("f-1", ("f-9",)),), (("rack b", ("f-1",)),), (("rack-c", ()),)):
        with pytest.raises(ValueError):
            Fleet(("f-1",), groups=bad)
    with pytest.raises(ValueError):
        grants("localisation/rack-a", fleet)


def test_unknown_identities_and_bad_fleets_are_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    fleet = Fleet(VEHICLES)
    for identity in ("controller/forklift-9", "operator/mallory", "admin", "recorder/x"):
        with pytest.raises(ValueError):
            grants(identity, fleet)
    bad = tmp_path / "fleet.json"
    bad.write_text(json.dumps({"vehicles": ["Forklift 1"]}))
    assert cli.main(["security", "init", "--fleet", str(bad), "--out", str(tmp_path / "s")]) == 2
    assert "invalid vehicle id" in capsys.readouterr().err


def _connects(opener: Callable[[], Any]) -> bool:
    import zenoh

    try:
        session = opener()
    except zenoh.ZError:
        return False
    session.close()
    return True


def _foreign(security: Path, folder: Path, identity: str, expired: bool = False) -> Path:
    """``security``'s layout for one ``identity`` signed by another CA (or by the fleet's CA but expired)."""
    from tools.security.pki import issue, load_authority, new_authority

    folder.mkdir(parents=True, exist_ok=True)
    (folder / tls.CA_CERT).write_bytes((security / tls.CA_CERT).read_bytes())  # trusts the real router
    if expired:
        ca = load_authority(security / tls.CA_CERT, security / "ca.key")
        issue(ca, identity, folder, days=1, not_before=dt.datetime.now(dt.UTC) - dt.timedelta(days=3))
    else:
        other = new_authority(folder / "other-ca", name="somebody else's CA")
        issue(other, identity, folder)
    return folder


def test_who_cannot_connect(security: Path, secure_router: int, tmp_path: Path) -> None:
    import zenoh

    port = secure_router
    assert _connects(lambda: secured(security, port, "viewer")), "the positive case: a fleet identity connects"
    refused = {
        "no certificate": lambda: zenoh.open(_config(port, {"root_ca_certificate": str(security / tls.CA_CERT)})),
        "another CA's certificate": lambda: secured(_foreign(security, tmp_path / "f", "viewer"), port, "viewer"),
        "an expired certificate": lambda: secured(
            _foreign(security, tmp_path / "e", "viewer", expired=True), port, "viewer"
        ),
        "plain TCP to the TLS port": lambda: secured(security, port, "viewer", plain=True),
    }
    accepted = [what for what, opener in refused.items() if _connects(opener)]
    assert accepted == [], f"accepted: {accepted}"


def _config(port: int, link_tls: dict[str, Any]) -> Any:
    import zenoh

    config = zenoh.Config()
    config.insert_json5("mode", '"client"')
    config.insert_json5("connect/endpoints", json.dumps([f"tls/127.0.0.1:{port}"]))
    config.insert_json5("scouting/multicast/enabled", "false")
    config.insert_json5("transport/link/tls", json.dumps(link_tls))
    return config


class Watch:
    """Every sample a session's subscriber on ``fleet/**`` receives, by key."""

    def __init__(self, session: Any, expr: str = "fleet/**") -> None:
        self.session = session  # a session nobody holds is closed
        self.keys: list[str] = []
        self._lock = threading.Lock()
        self.sub = session.declare_subscriber(expr, self._on)

    def _on(self, sample: Any) -> None:
        with self._lock:
            self.keys.append(str(sample.key_expr))

    def saw(self, key: str) -> int:
        with self._lock:
            return self.keys.count(key)


FORGERIES = (
    ("localisation/forklift-1", "fleet/forklift-1/cmd"),
    ("operator/alice", "fleet/forklift-1/cmd"),
    ("controller/forklift-1", "fleet/forklift-2/cmd"),
    ("controller/forklift-1", "fleet/forklift-1/pose"),
    ("plc/forklift-2", "fleet/forklift-1/feedback"),
    ("recorder", "fleet/forklift-1/pose"),
    ("recorder", "fleet/forklift-1/estop"),
    ("viewer", "fleet/forklift-1/estop"),
    ("operator/alice", "fleet/forklift-2/estop"),
    ("sim", "fleet/forklift-1/cmd"),
    ("dispatcher", "fleet/forklift-1/cmd"),
    ("dispatcher", "fleet/forklift-1/goal/status"),
    ("localisation/forklift-2", "fleet/forklift-2/truth"),
    ("operator/alice", "fleet/_/heartbeat"),
    ("controller/forklift-2", "fleet/_/heartbeat"),
    ("vda5050", "fleet/forklift-1/cmd"),
    ("vda5050", "fleet/forklift-1/estop"),
    ("vda5050", "fleet/forklift-1/goal/status"),
    ("dispatcher", "fleet/forklift-1/vda5050/state"),
)
"""(who, the key it must not put on)."""
LEGITIMATE = (
    ("localisation/forklift-1", "fleet/forklift-1/pose"),
    ("controller/forklift-1", "fleet/forklift-1/cmd"),
    ("plc/forklift-2", "fleet/forklift-2/feedback"),
    ("dispatcher", "fleet/forklift-1/estop"),
    ("sim", "fleet/forklift-2/truth"),
    ("dispatcher", "fleet/_/heartbeat"),
    ("vda5050", "fleet/forklift-2/vda5050/state"),
)


def test_what_each_identity_cannot_put(security: Path, secure_router: int) -> None:
    port = secure_router
    names = {who for who, _ in FORGERIES + LEGITIMATE}
    sessions = {who: secured(security, port, who) for who in names}
    # Watchers: the recorder sees everything it may; each truck's own consumers see their keys.
    recorder = secured(security, port, "recorder")
    watchers = {
        "recorder": Watch(recorder),
        "plc/forklift-1": Watch(secured(security, port, "plc/forklift-1"), "fleet/forklift-1/cmd"),
        "controller/forklift-1": Watch(secured(security, port, "controller/forklift-1"), "fleet/forklift-1/pose"),
        "controller/forklift-2": Watch(secured(security, port, "controller/forklift-2"), "fleet/forklift-2/cmd"),
        "controller/forklift-1 heartbeat": Watch(secured(security, port, "controller/forklift-1"), "fleet/_/heartbeat"),
    }
    attempts = 20
    publishers = [(sessions[who].declare_publisher(key), who, key) for who, key in FORGERIES + LEGITIMATE]
    legitimate = [publisher for publisher, who, key in publishers if (who, key) in LEGITIMATE]
    wait_for(lambda: all(p.matching_status.matching for p in legitimate), 10, "routes for the legitimate publishers")
    for publisher, who, key in publishers:  # half the services' way (a declared publisher), half a bare put
        for i in range(attempts):
            (publisher.put(b"{}") if i % 2 else sessions[who].put(key, b"{}"))
    wait_for(lambda: all(watchers["recorder"].saw(k) >= attempts for _, k in LEGITIMATE), 5, "legitimate traffic")
    time.sleep(0.5)  # a refused put is an absence, with nothing to wait on: give a stray one time to arrive
    accepted = [(who, key) for who, key in FORGERIES if any(w.saw(key) for w in watchers.values() if w.saw(key))]
    forged_keys = {k for _, k in FORGERIES} - {k for _, k in LEGITIMATE}
    leaked = {k: watchers["recorder"].saw(k) for k in forged_keys if watchers["recorder"].saw(k)}
    assert watchers["plc/forklift-1"].saw("fleet/forklift-1/cmd") == attempts, "only the controller's own commands"
    assert watchers["controller/forklift-1"].saw("fleet/forklift-1/pose") == attempts, "only localisation's poses"
    assert watchers["controller/forklift-2"].saw("fleet/forklift-2/cmd") == 0, "a controller cannot read cmd"
    heartbeats = watchers["controller/forklift-1 heartbeat"].saw("fleet/_/heartbeat")
    assert heartbeats == attempts, "a controller hears the dispatcher's heartbeat, and no one else's"
    assert not leaked, f"forged puts that reached the recorder: {leaked} ({accepted})"
    for session in [*sessions.values(), *(w.session for w in watchers.values())]:
        session.close()


def test_what_each_identity_cannot_serve_or_ask(security: Path, secure_router: int) -> None:
    port = secure_router
    impostor = secured(security, port, "localisation/forklift-1")
    calls: list[str] = []
    queryable = impostor.declare_queryable(
        "fleet/forklift-1/goal", lambda q: (calls.append("asked"), q.reply(q.key_expr, b"{}"))
    )
    dispatcher = secured(security, port, "dispatcher")
    alice = secured(security, port, "operator/alice")
    time.sleep(0.8)  # a refused declaration is an absence, with nothing to wait on: give it time to arrive
    replies = [r for r in dispatcher.get("fleet/forklift-1/goal", payload=b"{}", timeout=1.0) if r.ok]
    assert replies == [] and calls == [], "a localisation identity served the truck's goal queryable"
    real = secured(security, port, "controller/forklift-1")
    real_q = real.declare_queryable("fleet/forklift-1/goal", lambda q: q.reply(q.key_expr, b"{}"))
    querier = dispatcher.declare_querier("fleet/forklift-1/goal", timeout=2.0)
    wait_for(lambda: querier.matching_status.matching, 10, "the real queryable's route")
    assert [r for r in querier.get(payload=b"{}") if r.ok], "the real one"
    assert [r for r in alice.get("fleet/forklift-1/goal", payload=b"{}", timeout=1.0) if r.ok] == [], (
        "an operator goes through the dispatcher, never to a truck directly"
    )
    querier.undeclare()
    for s in (real_q, queryable):
        s.undeclare()
    for session in (impostor, dispatcher, alice, real):
        session.close()


def test_password_identities_and_a_wrong_password(tmp_path: Path) -> None:
    fleet = tmp_path / "site.json"
    fleet.write_text(json.dumps({"vehicles": ["forklift-1"]}))
    folder = tmp_path / "sec"
    assert cli.main(["security", "init", "--fleet", str(fleet), "--out", str(folder), "--auth", "password"]) == 0
    port = free_port()
    proc = Process(["router", "--secure", str(folder), "--listen", f"tls/127.0.0.1:{port}"], tmp_path / "router.log")
    try:
        proc.wait_output("listening on")
        assert _connects(lambda: secured(folder, port, "viewer")), "the right password connects"
        (tmp_path / "wrong").mkdir()
        (tmp_path / "wrong" / tls.CA_CERT).write_bytes((folder / tls.CA_CERT).read_bytes())
        (tmp_path / "wrong" / "viewer.credentials").write_text("viewer:not-the-password\n")
        assert not _connects(lambda: secured(tmp_path / "wrong", port, "viewer")), "a wrong password connected"
    finally:
        proc.stop()


def test_a_service_without_its_certificate_says_so(security: Path, tmp_path: Path) -> None:
    empty = tmp_path / "empty"
    empty.mkdir()
    out = subprocess.run(
        [sys.executable, "-m", "tools.cli", "dispatcher", "--tls", str(empty), "--connect", "tls/127.0.0.1:1"],
        cwd=REPO, capture_output=True, text=True, timeout=60, check=False,
    )  # fmt: skip
    assert out.returncode == 2 and "no TLS files for dispatcher" in out.stderr, out.stderr
    out = subprocess.run(
        [sys.executable, "-m", "tools.cli", "status", "--tls", str(security), "--connect", "tcp/127.0.0.1:1"],
        cwd=REPO, capture_output=True, text=True, timeout=60, check=False,
    )  # fmt: skip
    assert out.returncode == 2 and "tls/ endpoints only" in out.stderr, out.stderr


@pytest.mark.timeout(240)
def test_up_secure_drives_a_goal(tmp_path: Path, spawn: Callable[..., Process]) -> None:
    """The positive path, whole: `up --secure` makes the certificates, every process connects as itself, an operator
    drives a goal, e-stops and records through the ACL."""
    from mcap.reader import make_reader

    from services.common.zenoh_config import free_port_block

    router = f"tls/127.0.0.1:{free_port()}"
    config = tmp_path / "site.json"
    config.write_text(json.dumps({"vehicles": ["forklift-1"], "router": router, "base_port": free_port_block(4)}))
    folder = tmp_path / "security"
    mqtt = free_port()
    up = spawn("up", "--site", str(config), "--secure", str(folder), "--record", str(tmp_path / "rec"),
               "--logs", str(tmp_path / "logs"), "--vda5050", f"127.0.0.1:{mqtt}")  # fmt: skip
    up.wait_output("fleet up in", timeout=90)
    assert "certificates and the router's ACL made" in up.output()
    secure = ["--tls", str(folder), "--connect", router]
    goal = subprocess.run(
        [sys.executable, "-m", "tools.cli", "goal", "forklift-1", "--pose=-1.5,0.5,0", "--wait", *secure],
        cwd=REPO, capture_output=True, text=True, timeout=120, check=False,
    )  # fmt: skip
    assert goal.returncode == 0 and "succeeded" in goal.stdout, goal.stdout + goal.stderr
    _vda5050_order_through_the_acl(mqtt)
    estop = subprocess.run(
        [sys.executable, "-m", "tools.cli", "estop", "forklift-1", *secure],
        cwd=REPO, capture_output=True, text=True, timeout=60, check=False,
    )  # fmt: skip
    assert estop.returncode == 0 and "engaged" in estop.stdout, estop.stdout + estop.stderr
    plain = subprocess.run(
        [sys.executable, "-m", "tools.cli", "status", "--connect", router.replace("tls/", "tcp/")],
        cwd=REPO, capture_output=True, text=True, timeout=60, check=False,
    )  # fmt: skip
    assert plain.returncode == 3, "the secured router takes no plain TCP"
    assert up.stop() == 0
    topics: dict[str, int] = {}
    for path in sorted((tmp_path / "rec").glob("*.mcap")):
        with path.open("rb") as stream:
            for _, channel, _ in make_reader(stream).iter_messages():
                topics[channel.topic] = topics.get(channel.topic, 0) + 1
    for key in ("pose", "cmd", "state", "feedback", "goal/status", "estop", "truth", "vda5050/order", "vda5050/state"):
        assert topics.get(f"fleet/forklift-1/{key}", 0) > 0, f"{key} not recorded through the ACL: {topics}"


def _vda5050_order_through_the_acl(port: int) -> None:
    """The gateway, as its own identity, drives an order through the dispatcher and mirrors its traffic."""
    from tests.vda5050_harness import Listener, header, node, order

    listener = Listener(port, "uagv/v2/forkfleet/forklift-1/")
    try:
        wait_for(lambda: "agvPosition" in (listener.latest("state") or {}), 30, "the gateway's state")
        p = listener.latest("state")["agvPosition"]  # type: ignore[index]
        nodes = [node("v0", 0, p["x"], p["y"]), node("v1", 2, p["x"] + 1.0, p["y"], 0.0)]
        listener.send("order", {**header(), **order("secure", nodes)})
        done = lambda: (listener.latest("state") or {}).get("lastNodeId") == "v1"  # noqa: E731
        wait_for(done, 60, "the order driven through the ACL")
    finally:
        listener.close()


@pytest.mark.timeout(240)
def test_the_demo_runs_secured(tmp_path: Path) -> None:
    """`forkfleet demo --secure`: the whole demo (two goals, the recording, the Rerun file) over mutual TLS and
    the ACL, the operator's session included."""
    out = subprocess.run(
        [sys.executable, "-m", "tools.cli", "demo", "--secure", "--out", str(tmp_path / "demo")],
        cwd=REPO, capture_output=True, text=True, timeout=220, check=False,
    )  # fmt: skip
    assert out.returncode == 0, (out.stdout + out.stderr)[-3000:]
    assert out.stdout.count("succeeded") == 2 and "tls/127.0.0.1" in out.stdout, out.stdout
    summary = json.loads((tmp_path / "demo" / "summary.json").read_text())
    assert summary and (tmp_path / "demo" / "demo.rrd").stat().st_size > 10_000
