"""The Zenoh side of a service: session, liveliness token, typed publishers and subscribers, 1 Hz health.

Callbacks never block and never raise: a payload that fails validation is dropped and counted in
``Health.rejected`` by reason (and logged once per reason per second).
"""

from __future__ import annotations

import gc
import logging
import queue
import signal
import sys
import threading
import time
from collections.abc import Callable
from types import FrameType, TracebackType
from typing import Any, TypeVar

from schemas import Message, MessageRejected, decode
from schemas.keys import ALIVE, HEALTH, KeySpec, check_vehicle
from services.common.health import HealthTracker
from services.common.zenoh_config import ZenohSettings

log = logging.getLogger(__name__)
M = TypeVar("M", bound=Message)


class ServiceRuntime:
    """Context manager around one service's Zenoh session.

    ``with ServiceRuntime("localisation", "forklift-1", settings) as rt: ...`` opens the session, declares
    ``<root>/<vehicle>/alive/<service>``, publishes ``Health`` every ``health_period`` seconds, and on exit
    undeclares everything and closes the session.
    """

    def __init__(
        self,
        service: str,
        vehicle: str,
        settings: ZenohSettings,
        health_period: float = 1.0,
        session: Any = None,
        stop_event: threading.Event | None = None,
        announce: bool = True,
    ) -> None:
        self.service = service
        self.vehicle = vehicle
        self.settings = settings
        self.root = settings.root
        self.health = HealthTracker(service, vehicle)
        self.stop_event = stop_event or threading.Event()
        self._health_period = health_period
        self._shared_session = session is not None
        """A session shared by the runtimes of several vehicles in one process: opened and closed by its owner."""
        self._session: Any = session
        self._announce = announce
        """Declare the liveliness token on entry; a service that must subscribe first calls ``announce()``."""
        self._declared: list[Any] = []
        self._publishers: dict[str, Any] = {}
        self._publisher_of: dict[tuple[str, str | None], Any] = {}
        """(key spec, vehicle) → publisher: ``publish`` formats and checks a key once, not per message."""
        self._health_thread: threading.Thread | None = None
        self._lock = threading.Lock()
        self._workers: list[threading.Thread] = []

    # -- lifecycle -------------------------------------------------------------------------------------------
    def __enter__(self) -> ServiceRuntime:
        import zenoh

        if not self._shared_session:
            zenoh.init_log_from_env_or("error")
            self._session = zenoh.open(self.settings.build())
        if self._announce:
            self.announce()
        self._health_thread = threading.Thread(target=self._health_loop, name=f"{self.service}-health", daemon=True)
        self._health_thread.start()
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.stop_event.set()
        if self._health_thread is not None:
            self._health_thread.join(timeout=2.0)
        for worker in self._workers:
            worker.join(timeout=2.0)
        for entity in reversed(self._declared):
            try:
                entity.undeclare()
            except Exception as error:
                log.debug("undeclare failed: %s", error)
        self._declared.clear()
        if self._session is not None and not self._shared_session:
            self._session.close()
        self._session = None

    def announce(self) -> None:
        """Declare ``<root>/<vehicle>/alive/<service>``: the service is up (once).

        Everything built until now (modules, schemas, sessions) lives as long as the process: it is frozen out
        of the garbage collector, whose full collections would otherwise scan it and pause every callback of
        the process (every truck of a multi-vehicle one) for milliseconds.
        """
        self._announce = False
        gc.freeze()
        self._declared.append(self.session.liveliness().declare_token(self.key(ALIVE, service=self.service)))

    def install_signal_handlers(self) -> None:
        """SIGINT and SIGTERM set ``stop_event`` (call from the main thread)."""
        stop_on_signals(self.stop_event, self.service)

    @property
    def session(self) -> Any:
        if self._session is None:
            raise RuntimeError("the runtime is not open")
        return self._session

    # -- keys and messages -------------------------------------------------------------------------------------
    def key(self, spec: KeySpec, vehicle: str | None = None, service: str | None = None) -> str:
        return spec.key(vehicle or self.vehicle, service, self.root)

    def _publisher(self, key: str) -> Any:
        with self._lock:
            publisher = self._publishers.get(key)
            if publisher is None:
                publisher = self.session.declare_publisher(key)
                self._declared.append(publisher)
                self._publishers[key] = publisher
            return publisher

    def publish(self, spec: KeySpec, message: Message, vehicle: str | None = None) -> None:
        publisher = self._publisher_of.get((spec.name, vehicle))
        if publisher is None:
            publisher = self._publisher_of[(spec.name, vehicle)] = self._publisher(self.key(spec, vehicle))
        publisher.put(message.to_json())
        self.health.sent()

    def put(self, key: str, message: Message) -> None:
        """Publish on a concrete key (a ``{service}`` template's, say), with a publisher declared once per key."""
        self._publisher(key).put(message.to_json())
        self.health.sent()

    def subscribe(self, spec: KeySpec, callback: Callable[[Message, str], None], vehicle: str | None = None) -> None:
        """Subscribe to ``spec`` for one vehicle (``*`` for all); ``callback(message, key)`` gets valid messages."""
        model = spec.model
        if model is None:
            raise ValueError(f"{spec.name} carries no messages")
        expr = spec.pattern(vehicle or self.vehicle, self.root)
        fixed_key = None if "*" in expr else expr
        """A subscription to one key need not ask each sample for its key (a call into Zenoh per message)."""

        def on_sample(sample: Any) -> None:
            self.health.received()
            try:
                message = decode(model, sample.payload.to_bytes())
            except MessageRejected as error:
                self.health.reject(error.reason, f"{sample.key_expr}: {error.detail}")
                return
            try:
                callback(message, fixed_key or str(sample.key_expr))
            except Exception:
                self.health.reject("callback_error", str(sample.key_expr))
                log.exception("%s: callback for %s failed", self.service, sample.key_expr)

        self._declared.append(self.session.declare_subscriber(expr, on_sample))

    def serve_queries(self, key: str, handler: Callable[[bytes, float], bytes]) -> None:
        """A queryable whose ``handler(payload, waited) -> reply payload`` runs in a worker thread, so it may block
        (forward a query, wait for a reply) without holding up Zenoh's own threads. ``waited`` is how long the
        query sat in the queue (this process's monotonic clock), part of its age."""
        pending: queue.Queue[tuple[Any, float]] = queue.Queue(maxsize=256)

        def on_query(query: Any) -> None:
            try:
                pending.put_nowait((query, time.monotonic()))
            except queue.Full:
                self.health.reject("queries_overflow", key)

        def worker() -> None:
            while not self.stop_event.is_set():
                try:
                    query, arrived = pending.get(timeout=0.1)
                except queue.Empty:
                    continue
                payload = query.payload.to_bytes() if query.payload is not None else b""
                self.health.received()
                try:
                    reply = handler(payload, time.monotonic() - arrived)
                except Exception:
                    log.exception("%s: handler for %s failed", self.service, key)
                    self.health.reject("handler_error", key)
                    continue
                try:
                    query.reply(query.key_expr, reply)
                except Exception as error:  # the querier gone, the session closing
                    self.health.reject("reply_failed", str(error))
                    continue
                self.health.sent()
                del query

        self._declared.append(self.session.declare_queryable(key, on_query))
        thread = threading.Thread(target=worker, name=f"{self.service}-query", daemon=True)
        thread.start()
        self._workers.append(thread)

    def ask(self, key: str, payload: bytes, model: type[M], timeout: float) -> M | None:
        """The first valid reply to a query on ``key`` (an invalid one is counted by reason and skipped), or
        ``None`` when none came within ``timeout`` s."""
        for response in self.session.get(key, payload=payload, timeout=timeout):
            if response.ok is None:
                continue
            try:
                return decode(model, response.ok.payload.to_bytes())
            except MessageRejected as error:
                self.health.reject(error.reason, key)
        return None

    def run_sends(self, outbox: queue.Queue[Callable[[], object]], name: str) -> threading.Thread:
        """A thread that runs ``outbox``'s sends in order until the runtime stops (what waits for another
        service's answer, so that it holds up neither a Zenoh callback nor the service's loop); a send that
        raises is counted (``send_error``) and logged, and the next one runs."""

        def sender() -> None:
            while not self.stop_event.is_set():
                try:
                    send = outbox.get(timeout=0.2)
                except queue.Empty:
                    continue
                try:
                    send()
                except Exception:  # one failed send must not end the sender
                    self.health.reject("send_error", "see the log")
                    log.exception("%s: sending failed", self.service)

        thread = threading.Thread(target=sender, name=name, daemon=True)  # not joined on exit: a send may wait
        thread.start()
        return thread

    def declare(self, entity: Any) -> Any:
        """Keep ``entity`` (a queryable, a token…) to undeclare it on exit."""
        self._declared.append(entity)
        return entity

    # -- health ----------------------------------------------------------------------------------------------
    def publish_health(self) -> None:
        key = HEALTH.key(self.vehicle, self.service, self.root)
        self._publisher(key).put(self.health.message().to_json())

    def _health_loop(self) -> None:
        while not self.stop_event.wait(self._health_period):
            try:
                self.publish_health()
            except Exception:
                log.exception("%s: health publication failed", self.service)


def stop_on_signals(stop: threading.Event, name: str) -> None:
    """SIGINT and SIGTERM set ``stop`` (call from the main thread)."""

    def handler(signum: int, frame: FrameType | None) -> None:
        log.info("%s: signal %d, stopping", name, signum)
        stop.set()

    signal.signal(signal.SIGINT, handler)
    signal.signal(signal.SIGTERM, handler)


def check_vehicles(names: list[str]) -> list[str]:
    """The vehicle ids of a multi-vehicle process, each valid and named once (``ValueError`` otherwise)."""
    vehicles = [check_vehicle(name) for name in names]
    if len(set(vehicles)) != len(vehicles):
        raise ValueError(f"a vehicle is named twice: {vehicles}")
    return vehicles


LOG_FORMAT = "%(asctime)s %(levelname)s %(name)s: %(message)s"


def setup_logging(level: str) -> None:
    logging.basicConfig(level=level, format=LOG_FORMAT)


def settings_problem(service: str, settings: ZenohSettings) -> int | None:
    """Exit code 2 with one line saying what is wrong with the connection settings (a missing certificate, a
    plain endpoint with ``--tls``), or None when they hold."""
    try:
        settings.build()
    except (ValueError, OSError) as error:
        print(f"forkfleet {service}: {error}", file=sys.stderr)
        return 2
    return None


def run_service(
    service: str,
    vehicle: str,
    settings: ZenohSettings,
    body: Callable[[ServiceRuntime], None],
    announce: bool = True,
) -> int:
    """Open the runtime, stop on SIGINT/SIGTERM, run ``body`` until it returns; the process exit code.

    ``announce=False``: the body declares the liveliness token itself once it serves its queries (whoever waits
    for the token may query at once)."""
    problem = settings_problem(service, settings)
    if problem is not None:
        return problem
    with ServiceRuntime(service, vehicle, settings, announce=announce) as runtime:
        runtime.install_signal_handlers()
        body(runtime)
    return 0


def run_services(
    service: str,
    bodies: dict[str, Callable[[ServiceRuntime], None]],
    settings: ZenohSettings,
    announce: bool = True,
) -> int:
    """Several vehicles' instances of one service in one process, on one Zenoh session: each vehicle keeps its
    own runtime (liveliness token, health, keys) and its body runs in its own thread. SIGINT/SIGTERM stop all;
    a body that fails stops all and makes the exit code 1 (the launcher restarts the process). ``announce`` as
    for ``run_service``."""
    if len(bodies) == 1:
        ((vehicle, body),) = bodies.items()
        return run_service(service, vehicle, settings, body, announce)
    problem = settings_problem(service, settings)
    if problem is not None:
        return problem
    import zenoh

    zenoh.init_log_from_env_or("error")
    session: Any = zenoh.open(settings.build())
    stop = threading.Event()
    failed: list[str] = []
    stop_on_signals(stop, f"{service} ({len(bodies)} vehicles)")

    def run_one(vehicle: str, body: Callable[[ServiceRuntime], None]) -> None:
        try:
            with ServiceRuntime(
                service, vehicle, settings, session=session, stop_event=stop, announce=announce
            ) as runtime:
                body(runtime)
        except Exception:
            log.exception("%s: %s failed; stopping the process", service, vehicle)
            failed.append(vehicle)
        finally:
            stop.set()

    threads = [
        threading.Thread(target=run_one, args=item, name=f"{service}-{item[0]}", daemon=True) for item in bodies.items()
    ]
    for thread in threads:
        thread.start()
    try:
        while any(thread.is_alive() for thread in threads):
            for thread in threads:
                thread.join(timeout=0.2)
    finally:
        session.close()
    return 1 if failed else 0
