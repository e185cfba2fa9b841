"""``forkfleet bench idle``'s reading and arithmetic: a process's CPU time from ``/proc``, and a truck's share as
the sum of its six processes, the costliest truck against the target."""

from __future__ import annotations

import subprocess
import sys
import time

import pytest

from tools.bench.idle import ROLES, TARGET, cpu_seconds, summarise
from tools.bench.report import BenchReport


def test_cpu_time_is_read_for_a_busy_and_a_sleeping_process_and_is_zero_once_gone() -> None:
    busy = subprocess.Popen([sys.executable, "-c", "while True: pass"])
    asleep = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(30)"])
    try:
        time.sleep(1.5)
        assert cpu_seconds(busy.pid) > 0.3 > cpu_seconds(asleep.pid)
    finally:
        busy.kill()
        asleep.kill()
        busy.wait()
        asleep.wait()
    assert cpu_seconds(busy.pid) == 0.0


def test_a_truck_is_the_sum_of_its_processes_and_the_costliest_truck_is_judged() -> None:
    trucks = ("forklift-1", "forklift-2")
    shares = {f"{t}/{role}": 0.5 for t in trucks for role in ROLES} | {"forklift-1/session": 0.1,
                                                                        "forklift-2/session": 0.3}  # fmt: skip
    shares["forklift-2/sim"] = 4.0  # forklift-2: 5 × 0.5 + 4.0 = 6.5 %
    report = BenchReport("idle")
    summarise(report, shares, trucks)
    truck = report.figures["idle_truck"]
    assert truck.value == 6.5 and truck.baseline_value == pytest.approx(0.2) and truck.met is False
    assert report.figures["idle_sim"].value == 2.25 and report.figures["idle_plc"].value == 0.5
    shares["forklift-2/sim"] = 0.5
    report = BenchReport("idle")
    summarise(report, shares, trucks)
    assert report.figures["idle_truck"].value == 3.0 and report.figures["idle_truck"].met is (TARGET >= 3.0)
