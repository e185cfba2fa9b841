"""The compose stack in a real Docker engine, where one is running: tools/compose-smoke.sh builds the image,
brings the secure stack up until every service is healthy, checks that plain TCP is refused, drives a goal from
the CLI, reads the recording back from its volume and tears everything down. Skipped, with the reason, where no
engine answers (the compose file's commands are run as local processes in test_compose.py either way)."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import pytest

from tests.conftest import REPO


def _no_engine() -> str | None:
    if shutil.which("docker") is None:
        return "no docker CLI on this machine"
    for probe in (["docker", "info"], ["docker", "compose", "version"]):
        try:
            if subprocess.run(probe, capture_output=True, timeout=20, check=False).returncode != 0:
                return f"`{' '.join(probe)}` fails: no Docker engine (or no Compose v2) running here"
        except (OSError, subprocess.TimeoutExpired) as error:
            return f"`{' '.join(probe)}`: {error}"
    return None


NO_ENGINE = _no_engine()
"""Why the engine test cannot run here (probed once, at collection), or None."""


@pytest.mark.timeout(900)
@pytest.mark.skipif(NO_ENGINE is not None, reason=str(NO_ENGINE))
def test_the_secure_compose_stack_runs_in_docker(tmp_path: Path) -> None:
    out = subprocess.run(
        ["bash", str(REPO / "tools" / "compose-smoke.sh"), str(REPO), str(tmp_path / "compose")],
        capture_output=True, text=True, timeout=850, check=False,
    )  # fmt: skip
    assert out.returncode == 0 and "1 passed, 0 failed" in out.stdout, (out.stdout + out.stderr)[-3000:]
    assert "plain TCP refused" in out.stdout and "succeeded" in out.stdout
