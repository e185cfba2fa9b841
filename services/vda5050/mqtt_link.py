"""One truck's MQTT connection (paho-mqtt): its own client, so the broker can publish that truck's
``connection`` last will (CONNECTIONBROKEN) when the gateway dies, as the standard asks of every vehicle.

The client reconnects by itself with backoff; on every (re)connection it subscribes to the truck's order and
instantActions topics and calls ``on_online`` (which republishes connection, factsheet and state).
"""

from __future__ import annotations

import contextlib
import logging
import ssl
import threading
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any
from urllib.parse import urlsplit

import paho.mqtt.client as mqtt
from paho.mqtt.enums import CallbackAPIVersion

log = logging.getLogger(__name__)
QOS = {"order": 0, "instantActions": 0, "state": 0, "visualization": 0, "connection": 1, "factsheet": 0}
"""The standard's quality of service per topic."""
KEEPALIVE = 10
"""s: the broker declares the connection broken after 1.5× this without a packet."""


@dataclass(frozen=True)
class BrokerSettings:
    """Where the broker is and how to log in: ``mqtt://host:port`` or ``mqtts://host:port`` (TLS)."""

    host: str
    port: int
    tls: bool = False
    username: str | None = None
    password: str | None = None
    ca: Path | None = None
    cert: Path | None = None
    key: Path | None = None
    insecure: bool = False
    """TLS without checking the broker's name (a lab broker with a self-made certificate)."""

    @classmethod
    def from_url(cls, url: str, **options: Any) -> BrokerSettings:
        """Parse ``mqtt://host[:port]`` / ``mqtts://host[:port]`` (``ValueError`` saying what is wrong)."""
        parts = urlsplit(url)
        if parts.scheme not in ("mqtt", "mqtts", "tcp", "ssl"):
            raise ValueError(f"broker URL {url!r}: expected mqtt://HOST:PORT or mqtts://HOST:PORT")
        if not parts.hostname:
            raise ValueError(f"broker URL {url!r} names no host")
        tls = parts.scheme in ("mqtts", "ssl")
        try:
            port = parts.port or (8883 if tls else 1883)
        except ValueError as error:
            raise ValueError(f"broker URL {url!r}: {error}") from None
        username = options.pop("username", None) or parts.username
        password = options.pop("password", None) or parts.password
        return cls(parts.hostname, port, tls or bool(options.get("ca")), username, password, **options)

    def describe(self) -> str:
        return f"{'mqtts' if self.tls else 'mqtt'}://{self.host}:{self.port}"


class MqttLink:
    """A paho client for one truck: subscribe, publish, a last will, reconnection."""

    def __init__(
        self,
        client_id: str,
        broker: BrokerSettings,
        subscriptions: list[str],
        on_message: Callable[[str, bytes], None],
        on_online: Callable[[], None],
        will: tuple[str, bytes],
    ) -> None:
        self.broker = broker
        self.subscriptions = subscriptions
        self._on_message = on_message
        self._on_online = on_online
        self.connected = threading.Event()
        self.connections = 0
        self.client = mqtt.Client(
            CallbackAPIVersion.VERSION2, client_id=client_id, clean_session=True, protocol=mqtt.MQTTv311
        )
        if broker.username:
            self.client.username_pw_set(broker.username, broker.password)
        if broker.tls:
            self.client.tls_set(
                ca_certs=str(broker.ca) if broker.ca else None,
                certfile=str(broker.cert) if broker.cert else None,
                keyfile=str(broker.key) if broker.key else None,
                cert_reqs=ssl.CERT_REQUIRED,
            )
            self.client.tls_insecure_set(broker.insecure)
        topic, payload = will
        self.client.will_set(topic, payload, qos=1, retain=True)
        self.client.reconnect_delay_set(min_delay=1, max_delay=8)
        self.client.on_connect = self._connected
        self.client.on_disconnect = self._disconnected
        self.client.on_message = self._message

    def start(self) -> None:
        self.client.connect_async(self.broker.host, self.broker.port, keepalive=KEEPALIVE)
        self.client.loop_start()

    def stop(self, last: tuple[str, bytes] | None = None) -> None:
        """Publish ``last`` (the OFFLINE connection) if connected, then disconnect cleanly (no will)."""
        if last is not None and self.connected.is_set():
            info = self.client.publish(last[0], last[1], qos=1, retain=True)
            with contextlib.suppress(RuntimeError, ValueError):
                info.wait_for_publish(timeout=2.0)
        self.client.disconnect()
        self.client.loop_stop()

    def publish(self, topic: str, payload: bytes, qos: int = 0, retain: bool = False) -> bool:
        """Send one message; False when not connected (the state is sent again on reconnection)."""
        if not self.connected.is_set():
            return False
        return self.client.publish(topic, payload, qos=qos, retain=retain).rc == mqtt.MQTT_ERR_SUCCESS

    # -- paho callbacks (its network thread) -----------------------------------------------------------------
    def _connected(self, client: Any, userdata: Any, flags: Any, reason: Any, properties: Any) -> None:
        if reason.is_failure:
            log.warning("mqtt %s refused the connection: %s", self.broker.describe(), reason)
            return
        self.connections += 1
        for topic in self.subscriptions:
            client.subscribe(topic, qos=QOS.get(topic.rsplit("/", 1)[-1], 0))
        self.connected.set()
        log.info("mqtt connected to %s (%d)", self.broker.describe(), self.connections)
        try:
            self._on_online()
        except Exception:
            log.exception("announcing on %s failed", self.broker.describe())

    def _disconnected(self, client: Any, userdata: Any, flags: Any, reason: Any, properties: Any) -> None:
        if self.connected.is_set():
            log.warning("mqtt connection to %s lost: %s; reconnecting", self.broker.describe(), reason)
        self.connected.clear()

    def _message(self, client: Any, userdata: Any, message: Any) -> None:
        try:
            self._on_message(message.topic, bytes(message.payload))
        except Exception:  # a bad message must not end the network thread
            log.exception("handling %s failed", message.topic)
