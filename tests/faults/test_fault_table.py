"""The fault table of ``forkfleet bench faults``, as tests: every fault on one simulated truck driving at about
1 m/s (``tools.bench.faultlab``), each judged by ``tools.bench.fault_cases``:

- a fault that breaks the onboard loop: zero drive setpoint at the PLC within 300 ms, none non-zero until the fault
  is lifted, standstill within the stopping distance, then the goal resumed or failed with a reason;
- the dispatcher's outage silences the fleet heartbeat: the same, once the comms-loss timeout has passed;
- a fault that must not stop the truck (recorder, a flood): the goal goes on;
- forged commands act for at most the command timeout and never lock the controller out; a forged release moves
  nothing;
- after all of them, the recording lacks only what the recorder itself could not receive (its own outage, the
  moments around a router restart, what a flood made the router drop).
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest

from tools.bench.fault_cases import (
    FORGERIES,
    Outcome,
    outage_faults,
    run_forged_command,
    run_forged_release,
    run_outage,
)
from tools.bench.faultlab import FaultLab
from tools.bench.faults import count_lost, row

OUTCOMES: list[Outcome] = []
"""Every outcome so far, for the last test (the recording's losses)."""


@pytest.fixture(scope="module")
def lab(tmp_path_factory: pytest.TempPathFactory) -> Iterator[FaultLab]:
    with FaultLab(Path(tmp_path_factory.mktemp("faultlab"))) as lab:
        yield lab


def check(outcome: Outcome) -> None:
    OUTCOMES.append(outcome)
    assert outcome.ok, row(outcome)


@pytest.mark.timeout(90)
@pytest.mark.parametrize("fault", outage_faults(), ids=lambda f: f.name)
def test_outage(lab: FaultLab, fault: object) -> None:
    outcome = run_outage(lab, fault)  # type: ignore[arg-type]
    check(outcome)
    if outcome.expect_stop:
        assert outcome.zero_after is not None and outcome.zero_after - outcome.grace <= 0.3
        assert outcome.goal in ("resumed", "succeeded") or outcome.goal.startswith(("aborted: ", "ended")), row(outcome)


@pytest.mark.timeout(90)
@pytest.mark.parametrize("how", FORGERIES)
def test_forged_command(lab: FaultLab, how: str) -> None:
    check(run_forged_command(lab, how))


@pytest.mark.timeout(90)
def test_forged_release(lab: FaultLab) -> None:
    check(run_forged_release(lab))


@pytest.mark.timeout(90)
def test_the_recording_lost_only_what_the_recorder_could_not_receive(lab: FaultLab) -> None:
    assert len(OUTCOMES) == len(outage_faults()) + len(FORGERIES) + 1, "run the whole module"
    count_lost(lab, OUTCOMES)
    for outcome in OUTCOMES:
        assert outcome.lost is not None
        if outcome.fault == "SIGKILL recorder":
            # Its own outage is lost; of what it had received, at most about a second (it flushes every second).
            assert outcome.lost_seconds is not None and outcome.lost_seconds <= 1.2, row(outcome)
        elif "router" not in outcome.fault and outcome.fault != "bus flood":
            # (Across a router restart the lab's session and the recorder's reconnect at different moments: what
            # one saw and the other missed is the fleet recording's gap, which only an onboard recorder closes.
            # A flood fills the router's queues, which drop by design.)
            assert outcome.lost == 0, row(outcome)
