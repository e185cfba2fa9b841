"""The plc's account of failing exchanges: said at once, reminded, and its end said, never once per cycle."""

from __future__ import annotations

from services.plc.failures import ExchangeFailures


def test_a_run_of_failures_is_said_once_reminded_and_its_end_said() -> None:
    watch = ExchangeFailures(remind_every=5.0)
    said = [watch.failed(10.0 + 0.05 * k, "timeout") for k in range(200)]  # 10 s of failing at 20 Hz
    told = [s for s in said if s is not None]
    assert told[0] is not None and told[0].startswith("PLC exchange failed (timeout)")
    assert len(told) == 2 and "failing for 5.0 s (101 in a row" in told[1]
    back = watch.succeeded(20.0)
    assert back == "PLC exchanging again after 200 failed exchanges over 10.0 s"
    assert watch.succeeded(20.05) is None


def test_isolated_late_replies_are_said_at_most_every_remind_period() -> None:
    watch = ExchangeFailures(remind_every=5.0)
    said = []
    for k in range(20):  # one late reply a second
        said.append(watch.failed(float(k), "late"))
        assert watch.succeeded(k + 0.05) is None  # a single failure's end adds nothing
    assert [k for k, s in enumerate(said) if s is not None] == [0, 5, 10, 15]
