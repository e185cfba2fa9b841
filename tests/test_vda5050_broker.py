"""`forkfleet broker` with TLS and logins, and the gateway reaching it with `--ca`, `--username` and
`--password-file`: the right login is let in, a wrong one, a plain connection and an unknown CA are not."""

from __future__ import annotations

import json
import ssl
import threading
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

from services.common.tls import CA_CERT
from services.common.zenoh_config import free_port
from tests.conftest import Process, wait_for
from tools.broker import add_user
from tools.security import pki

pytestmark = pytest.mark.timeout(120)


@pytest.fixture
def secure_broker(tmp_path: Path, spawn: Callable[..., Process]) -> tuple[int, Path]:
    """A broker on TLS (a certificate for 127.0.0.1 from a fresh CA) that takes the login fleet / s3cret."""
    ca = pki.new_authority(tmp_path)
    cert = pki.issue(ca, "broker", tmp_path, hosts=("localhost", "127.0.0.1"))
    users = tmp_path / "users.txt"
    add_user(users, "fleet", "s3cret")
    assert users.stat().st_mode & 0o077 == 0, "the logins file is the owner's only"
    port = free_port()
    spawn("broker", "--listen", f"127.0.0.1:{port}", "--cert", str(cert), "--key", str(cert.with_suffix(".key")),
          "--users", str(users)).wait_output("listening on")  # fmt: skip
    return port, tmp_path / CA_CERT


def _connect(port: int, ca: Path | None, username: str | None, password: str | None) -> tuple[bool, Any]:
    """Whether a paho client gets CONNACK success, and the client (to listen on)."""
    import paho.mqtt.client as mqtt
    from paho.mqtt.enums import CallbackAPIVersion

    client = mqtt.Client(CallbackAPIVersion.VERSION2)
    if ca is not None:
        client.tls_set(ca_certs=str(ca), cert_reqs=ssl.CERT_REQUIRED)
    if username is not None:
        client.username_pw_set(username, password)
    done, result = threading.Event(), []
    client.on_connect = lambda c, u, f, reason, p: (result.append(not reason.is_failure), done.set())
    try:
        client.connect("127.0.0.1", port)
    except (OSError, ssl.SSLError):
        return False, client
    client.loop_start()
    done.wait(5)
    return bool(result and result[0]), client


def _close(client: Any) -> None:
    client.disconnect()
    client.loop_stop()
    sock = client.socket()
    if sock is not None:
        sock.close()


# paho leaves the socket of a TLS handshake it gave up on (another CA) to the garbage collector.
@pytest.mark.filterwarnings("ignore::pytest.PytestUnraisableExceptionWarning")
def test_the_broker_lets_in_the_right_login_only(secure_broker: tuple[int, Path], tmp_path: Path) -> None:
    port, ca = secure_broker
    ok, client = _connect(port, ca, "fleet", "s3cret")
    assert ok, "the right login over TLS"
    _close(client)
    (tmp_path / "other").mkdir()
    pki.new_authority(tmp_path / "other")
    for who, (ca_file, user, password) in {
        "a wrong password": (ca, "fleet", "guess"),
        "an unknown user": (ca, "mallory", "s3cret"),
        "no login": (ca, None, None),
        "plain TCP on the TLS port": (None, "fleet", "s3cret"),
        "another CA": (tmp_path / "other" / CA_CERT, "fleet", "s3cret"),
    }.items():
        ok, client = _connect(port, ca_file, user, password)
        _close(client)
        assert not ok, f"{who} was let in"


def test_the_gateway_logs_in_over_tls(
    secure_broker: tuple[int, Path], router: str, spawn: Callable[..., Process], tmp_path: Path
) -> None:
    port, ca = secure_broker
    secret = tmp_path / "password"
    secret.write_text("s3cret\n")
    ok, listener = _connect(port, ca, "fleet", "s3cret")
    assert ok
    seen: list[dict[str, Any]] = []
    listener.on_message = lambda c, u, m: seen.append(json.loads(m.payload))
    listener.subscribe("uagv/v2/forkfleet/forklift-1/connection", qos=1)
    wrong = tmp_path / "wrong"
    wrong.write_text("guess\n")
    refused = spawn("vda5050", "--broker", f"mqtts://127.0.0.1:{port}", "--ca", str(ca), "--username", "fleet",
                    "--password-file", str(wrong), "--vehicle", "forklift-1", "--connect", router)  # fmt: skip
    refused.wait_output("refused the connection", timeout=20)
    assert not seen, "a gateway with a wrong password said it was online"
    spawn("vda5050", "--broker", f"mqtts://127.0.0.1:{port}", "--ca", str(ca), "--username", "fleet",
          "--password-file", str(secret), "--vehicle", "forklift-1", "--connect", router)  # fmt: skip
    wait_for(lambda: any(m.get("connectionState") == "ONLINE" for m in seen), 20, "ONLINE over TLS")
    _close(listener)
