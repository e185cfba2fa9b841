"""The NAV200 driver against the emulator over a real pty and a real TCP port, with every injected fault."""

from __future__ import annotations

import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from services.localisation.nav200.codec import pack
from services.localisation.nav200.driver import (
    DriverConfig,
    Nav200Driver,
    Nav200ErrorReply,
    Nav200PortError,
    SerialSettings,
)
from sim.nav200.config import EmulatorConfig
from sim.nav200.emulator import Nav200Emulator
from sim.nav200.session import Nav200Session
from sim.serial_link import PtyLink, TcpLink

POSE = (3.0, -1.5, 1.0)


@pytest.fixture(params=["pty", "tcp"])
def link(request: pytest.FixtureRequest, tmp_path: Path) -> Iterator[tuple[Nav200Emulator, PtyLink | TcpLink, str]]:
    emulator = Nav200Emulator(EmulatorConfig(seed=3), pose_source=lambda: POSE)
    factory = lambda: Nav200Session(emulator)  # noqa: E731
    served: PtyLink | TcpLink = PtyLink(factory, tmp_path / "nav200") if request.param == "pty" else TcpLink(factory)
    with served:
        url = served.path if isinstance(served, PtyLink) else served.url
        yield emulator, served, url


def started(url: str, **config: object) -> Nav200Driver:
    driver = Nav200Driver(SerialSettings(url), DriverConfig(**config))  # type: ignore[arg-type]
    driver.open()
    driver.start(deadline=time.monotonic() + 2.0)
    return driver


def test_start_up_and_poll(link: tuple[Nav200Emulator, PtyLink | TcpLink, str]) -> None:
    emulator, _, url = link
    driver = started(url, sliding_mean=4, action_radii=(0.5, 25.0), layer=0)
    try:
        assert emulator.mode == "P" and emulator.sliding_mean == 4 and emulator.action_radii == (500, 25_000)
        result = driver.poll(deadline=time.monotonic() + 0.1)
        assert result.valid and result.position is not None
        assert result.position.x == pytest.approx(POSE[0], abs=0.05)
        assert result.position.theta == pytest.approx(POSE[2], abs=0.01)
        speed = driver.poll(speed=(0.5, 0.0, 0.1))
        assert speed.valid and emulator.last_speed == pytest.approx((0.5, 0.0, 0.1), abs=1e-3)
    finally:
        driver.close()


def test_silence_gives_timeout_within_the_cycle(link: tuple[Nav200Emulator, PtyLink | TcpLink, str]) -> None:
    emulator, _, url = link
    driver = started(url, reply_timeout=0.03, retries=5)
    try:
        emulator.silence(10.0)
        begin = time.monotonic()
        result = driver.poll(deadline=begin + 0.1)
        elapsed = time.monotonic() - begin
        assert result.reason == "timeout" and result.position is None
        assert elapsed < 0.1 + 0.02  # the deadline bounds the retries (plus one read slice)
    finally:
        driver.close()


def test_dropouts_and_bad_bccs_are_recovered_by_retries(link: tuple[Nav200Emulator, PtyLink | TcpLink, str]) -> None:
    emulator, _, url = link
    # A quiet time short enough to settle within the next poll (a dropped reply is not a late one).
    driver = started(url, reply_timeout=0.02, retries=4, resync_quiet=0.05)
    try:
        emulator.config.dropout = 0.3
        emulator.config.bad_bcc = 0.3
        results = [driver.poll(deadline=time.monotonic() + 0.2) for _ in range(40)]
        valid = sum(r.valid for r in results)
        assert valid >= 36, [r.reason for r in results]
        assert all(r.reason in {"ok", "timeout"} for r in results)
        assert driver.decoder.stats.bad_bcc > 0 and emulator.counters.dropped > 0
    finally:
        driver.close()


def test_validity_rules(link: tuple[Nav200Emulator, PtyLink | TcpLink, str]) -> None:
    emulator, _, url = link
    driver = started(url, min_reflectors=4)
    try:
        emulator.low_quality(5.0)
        low = driver.poll()
        assert low.reason == "low_quality" and "20 < 40" in low.detail
        emulator.low_quality_until = 0.0
        driver.exchange(pack("P", "C", 3), {("P", "C")})  # a fix from 3 reflectors, fewer than the 4 asked for
        assert driver.poll().reason == "few_reflectors"
        driver.exchange(pack("P", "L", 6), {("P", "L")})  # an empty layer: no fix at all
        assert driver.poll().reason == "no_fix"
        driver.exchange(pack("P", "L", 0), {("P", "L")})
        driver.exchange(pack("P", "C", 0), {("P", "C")})
        emulator.config.error_rate = 1.0
        err = driver.poll()
        assert err.reason == "error_reply" and "spurious distance" in err.detail
        emulator.config.error_rate = 0.0
        assert driver.poll().valid
        with pytest.raises(Nav200ErrorReply, match="wrong command"):
            driver.exchange(pack("S", "V"), {("S", "V")})
    finally:
        driver.close()


def test_port_closed_and_reopened(link: tuple[Nav200Emulator, PtyLink | TcpLink, str]) -> None:
    _, served, url = link
    driver = started(url, reply_timeout=0.03)
    try:
        assert driver.poll().valid
        served.stop()
        with pytest.raises(Nav200PortError):
            for _ in range(5):  # a pty reports the loss at once, a socket on the next read or write
                driver.poll()
        driver.close()
        with pytest.raises(Nav200PortError):
            driver.open()
        served.start()
        driver.open()
        driver.start(deadline=time.monotonic() + 2.0)
        assert driver.poll().valid
    finally:
        driver.close()


def poll_for(driver: Nav200Driver, seconds: float, until_valid: bool = False, period: float = 0.1) -> list[str]:
    """Poll at the service's rate, each poll bounded by its period, as the localisation loop does."""
    reasons: list[str] = []
    end = time.monotonic() + seconds
    while time.monotonic() < end and not (until_valid and "ok" in reasons):
        deadline = time.monotonic() + period
        reasons.append(driver.poll(deadline=deadline).reason)
        time.sleep(max(0.0, deadline - time.monotonic()))
    return reasons


@pytest.mark.parametrize("quiet", [0.0, 1.0])
def test_replies_delayed_past_the_timeout_are_never_taken_for_fresh(
    link: tuple[Nav200Emulator, PtyLink | TcpLink, str], quiet: float
) -> None:
    """The protocol has no transaction id. Without a quiet line after a timeout (``quiet`` 0) a reply 0.3 s late
    lands in a later request's window and passes for its answer; with one, every late reply is thrown away."""
    emulator, _, url = link
    driver = started(url, reply_timeout=0.03, resync_quiet=quiet)
    try:
        assert driver.poll().valid
        emulator.config.latency = 0.3
        delayed = poll_for(driver, 5.0 if quiet == 0.0 else 3.0, until_valid=quiet == 0.0)
        emulator.config.latency = 0.0
        if quiet == 0.0:
            assert "ok" in delayed, delayed  # the hazard is real: a stale pose passes as a fresh one
            return
        assert "ok" not in delayed, delayed
        assert {"timeout", "resync"} <= set(delayed) and driver.discarded_bytes > 0
        # Back once the emulator's backlog (each queued request answered 0.3 s late) is out and the line quiet.
        recovered = poll_for(driver, 6.0, until_valid=True)
        assert recovered[-1] == "ok", recovered
        assert set(poll_for(driver, 0.5)) == {"ok"}
    finally:
        driver.close()


def test_a_reply_taken_after_its_timeout_is_late_not_fresh(link: tuple[Nav200Emulator, PtyLink | TcpLink, str]) -> None:
    """The reply came in time, but this process was held up (descheduled on a loaded machine) and reads it only
    after the timeout: its pose is as old as the request, so it is refused as late, never passed on as fresh."""
    _, _, url = link
    driver = started(url, reply_timeout=0.05)
    try:
        assert driver.poll().valid
        port, read = driver.port, driver.port.read
        stalled: list[bool] = []

        def held_up_read(n: int) -> bytes:
            if not stalled:
                stalled.append(True)
                time.sleep(0.15)  # the whole reply lands in the kernel's buffer meanwhile
                n = max(n, port.in_waiting, 256)  # all of it in one read (a socket says only "1 or more")
            return read(n)  # type: ignore[no-any-return]

        driver.port.read = held_up_read
        late = driver.poll(deadline=time.monotonic() + 0.5)
        assert late.reason == "late" and late.position is None, late
        assert driver.poll(deadline=time.monotonic() + 0.5).valid  # the next one, in time, is taken
    finally:
        driver.close()
