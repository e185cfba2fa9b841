"""How the fault table judges a stop (``tools.bench.fault_cases.judge_stop``), on made-up PLC cycles."""

from __future__ import annotations

from tools.bench.fault_cases import ZERO_WITHIN, Outcome, judge_stop
from tools.bench.faultlab import Sample


def cycles(setpoints: list[float], speed: float = 1.0) -> list[Sample]:
    """One PLC cycle every 10 ms from t = 0, the truck moving at ``speed`` until its setpoint is zero for 0.5 s."""
    samples, x, zero_since = [], 0.0, None
    for i, setpoint in enumerate(setpoints):
        t = i * 0.01
        zero_since = (zero_since if zero_since is not None else t) if setpoint == 0.0 else None
        moving = speed if zero_since is None or t - zero_since < 0.5 else 0.0
        x += moving * 0.01
        samples.append(Sample(t, setpoint, moving, x, 0.0))
    return samples


def test_a_stop_within_the_reaction_time_that_lasts_is_ok() -> None:
    out = Outcome("probe", expect_stop=True)
    judge_stop(out, cycles([1.0] * 20 + [0.0] * 280), injected=0.0, lifted=2.99, v0=1.0)
    assert out.ok and out.zero_after is not None and abs(out.zero_after - 0.2) < 1e-9 and out.nonzero_in_outage == 0


def test_driving_after_the_reaction_time_is_a_problem_even_after_an_early_zero() -> None:
    out = Outcome("probe", expect_stop=True)
    setpoints = [1.0] * 10 + [0.0] * 5 + [1.0] * 40 + [0.0] * 245  # zero at 0.1 s, driving 0.15-0.55 s
    judge_stop(out, cycles(setpoints), injected=0.0, lifted=2.99, v0=1.0)
    assert not out.ok
    assert out.zero_after is not None and abs(out.zero_after - 0.55) < 1e-9
    assert out.nonzero_in_outage == 24  # the cycles from 0.31 s to 0.54 s
    assert any("zero after 550 ms" in p for p in out.problems)


def test_a_zero_inside_the_grace_then_driving_until_the_grace_is_over_is_safe_and_noted() -> None:
    # The fleet heartbeat falls silent: the truck may drive for the comms-loss timeout (1 s), then must stop.
    out = Outcome("probe", expect_stop=True, grace=1.0)
    setpoints = [1.0] * 26 + [0.0] * 2 + [1.0] * 90 + [0.0] * 232  # a refused late command at 0.26 s
    judge_stop(out, cycles(setpoints), injected=0.0, lifted=3.49, v0=1.0)
    assert out.ok, out.problems
    assert out.zero_after is not None and out.zero_after - out.grace <= ZERO_WITHIN
    assert any("0.26 s in" in note for note in out.notes)


def test_a_setpoint_not_zero_at_the_lift_is_a_problem() -> None:
    out = Outcome("probe", expect_stop=True)
    judge_stop(out, cycles([1.0] * 300), injected=0.0, lifted=2.99, v0=1.0)
    assert out.problems == ["the setpoint was not zero when the fault was lifted"]
