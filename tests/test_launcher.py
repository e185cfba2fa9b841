"""The launcher's restart policy, on a fake clock: backoff that starts again after a stable run, and giving up on
a process that keeps failing as soon as it starts."""

from __future__ import annotations

from pathlib import Path

from tools.launcher import FAST_FAILURE, GIVE_UP_AFTER, STABLE_AFTER, ProcessSpec, Supervised


def test_backoff_starts_again_after_a_stable_run(tmp_path: Path) -> None:
    child = Supervised(ProcessSpec("recorder", ["record"]), tmp_path)
    child.backoff = 16.0
    child.fast_failures = 3
    child.started_at = 100.0
    child.exited(100.0 + STABLE_AFTER + 1)
    assert child.backoff == 1.0 and child.fast_failures == 0 and not child.given_up


def test_a_process_failing_fast_again_and_again_is_given_up(tmp_path: Path) -> None:
    child = Supervised(ProcessSpec("recorder", ["record"]), tmp_path)
    for i in range(GIVE_UP_AFTER):
        child.started_at = 10.0 * i
        child.exited(10.0 * i + FAST_FAILURE / 2)
        assert child.given_up == (i == GIVE_UP_AFTER - 1)
    slow = Supervised(ProcessSpec("dispatcher", ["dispatcher"]), tmp_path)
    for i in range(2 * GIVE_UP_AFTER):  # runs of 20 s: neither fast nor stable, never given up
        slow.started_at = 100.0 * i
        slow.exited(100.0 * i + (FAST_FAILURE + STABLE_AFTER) / 2)
    assert not slow.given_up


def test_the_last_line_a_process_logged_is_its_reason(tmp_path: Path) -> None:
    child = Supervised(ProcessSpec("recorder", ["record"]), tmp_path)
    child.log_path.write_text("starting\nforkfleet record: cannot write recordings to /x: Read-only file system\n")
    assert child.last_line() == "forkfleet record: cannot write recordings to /x: Read-only file system"
