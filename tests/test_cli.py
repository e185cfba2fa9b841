"""The ``forkfleet`` commands, called through their ``main(argv)``."""

from __future__ import annotations

import csv
import json
import subprocess
import sys
from pathlib import Path

import pytest

from tools import cli


def run_cli(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str]:
    code = cli.main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def test_sim_json_has_the_documented_fields(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _ = run_cli(capsys, "sim", "--scenario", "paper-sim-none", "--json")
    assert code == 0
    data = json.loads(out)
    for key in (
        "final",
        "error",
        "steering_variation_tail",
        "local_fraction",
        "switches",
        "duration",
        "converged",
        "tolerance",
    ):
        assert key in data
    assert set(data["final"]) == {"x", "y", "theta"}
    assert set(data["error"]) == {"position", "orientation"}
    assert data["converged"] is True and data["duration"] == 30.0


def test_sim_flags_override_the_scenario(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    out_csv, plot = tmp_path / "run.csv", tmp_path / "run.png"
    code, out, _ = run_cli(
        capsys,
        "sim",
        "--scenario",
        "paper-sim-none",
        "--controller",
        "global",
        "--start=-2,1,90deg",
        "--goal=1,1,0",
        "--duration",
        "12",
        "--seed",
        "3",
        "--noise",
        "random",
        "--gains",
        "paper-experiment",
        "--json",
        "--out",
        str(out_csv),
        "--plot",
        str(plot),
    )
    assert code == 0
    data = json.loads(out)
    assert data["controller"] == "global" and data["seed"] == 3 and data["duration"] == 12.0
    assert data["start"]["theta"] == pytest.approx(1.5707963, abs=1e-6)
    assert data["goal"] == {"x": 1.0, "y": 1.0, "theta": 0.0}
    with out_csv.open() as handle:
        rows = list(csv.DictReader(handle))
    assert len(rows) == 120 and float(rows[0]["x"]) == -2.0
    assert plot.stat().st_size > 10_000


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["sim", "--scenario", "nope"], "invalid choice"),
        (["sim", "--scenario", "ring", "--start=1,2"], "must be X,Y,THETA"),
        (["sim", "--scenario", "ring", "--duration", "-3"], "must be > 0"),
        (["sim", "--scenario", "ring", "--start=1,2,north"], "is not an angle"),
        (["montecarlo", "--scenario", "ring", "--runs", "0"], "must be >= 1"),
        (["tune", "--noise-position", "x"], "is not a number"),
    ],
)
def test_bad_arguments_say_what_is_wrong_and_exit_non_zero(
    capsys: pytest.CaptureFixture[str], argv: list[str], message: str
) -> None:
    with pytest.raises(SystemExit) as info:
        cli.main(argv)
    assert info.value.code == 2
    assert message in capsys.readouterr().err


def test_unknown_gain_set_is_a_clear_error(capsys: pytest.CaptureFixture[str]) -> None:
    code, _, err = run_cli(capsys, "sim", "--scenario", "ring", "--gains", "fast")
    assert code == 2 and "unknown gain set 'fast'" in err


def test_unknown_command(capsys: pytest.CaptureFixture[str]) -> None:
    code, _, err = run_cli(capsys, "drive")
    assert code == 2 and "unknown command 'drive'" in err


def test_montecarlo_json(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _ = run_cli(
        capsys, "montecarlo", "--scenario", "paper-sim-constant", "--runs", "20", "--seed", "4", "--json"
    )
    assert code == 0
    data = json.loads(out)
    assert data["runs"] == 20 and data["success_rate"] == 1.0
    assert data["error_position"]["p50"] <= data["error_position"]["p100"]
    assert data["vehicle_steps"] == 20 * 300 and data["vehicle_steps_per_second"] > 0


def test_tune_prints_thresholds_from_the_inequalities(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _ = run_cli(
        capsys,
        "tune",
        "--noise-position",
        "0.01",
        "--noise-heading",
        "0.01",
        "--noise-speed",
        "0.01",
        "--noise-steer",
        "0.01",
        "--gains",
        "paper-sim",
        "--json",
    )
    assert code == 0
    derived = json.loads(out)["derived"]
    assert derived["eps_p"] == pytest.approx(2**0.5 * 0.01 + 0.01)
    code, out, _ = run_cli(
        capsys,
        "tune",
        "--noise-position",
        "0.008",
        "--noise-heading",
        "0.1deg",
        "--noise-speed",
        "0.01",
        "--noise-steer",
        "0.01",
        "--gains",
        "paper-experiment",
    )
    assert code == 0 and "eps_p" in out and "0.031314" in out


def test_paper_writes_figures_metrics_and_claims(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    code, out, _ = run_cli(capsys, "paper", "--out", str(tmp_path), "--runs", "20", "--ring-seeds", "1")
    assert str(tmp_path / "paper.md") in out
    assert code == 0
    for name in (
        "fig2_random_paths.png",
        "fig5_constant_paths.png",
        "fig7_constant_inputs.png",
        "fig9_experiment_paths.png",
        "fig10_experiment_inputs.png",
    ):
        assert (tmp_path / name).stat().st_size > 10_000
    data = json.loads((tmp_path / "paper.json").read_text())
    assert data["constant_tail_ratio"] <= 0.01
    assert set(data["montecarlo"]) == {
        "paper-sim-random/global",
        "paper-sim-random/hybrid",
        "paper-experiment/global",
        "paper-experiment/hybrid",
        "paper-experiment/robust",
        "ring/global",
        "ring/hybrid",
        "ring/robust",
        "close-range/hybrid",
        "close-range/robust",
    }
    assert (tmp_path / "time_to_limit.png").stat().st_size > 10_000
    claims = (tmp_path / "paper.md").read_text()
    assert "### How close to the physical limit" in claims and "| close-range, robust | 443 |" in claims
    limit = data["montecarlo"]["ring/robust"]["time_to_limit"]
    assert 1.0 < limit["ratio"]["median"] <= limit["ratio"]["p90"] <= limit["ratio"]["worst"]
    assert data["montecarlo"]["ring/hybrid"]["runs"] == 864
    ring = data["montecarlo"]
    assert (
        ring["ring/robust"]["success_rate"] > ring["ring/hybrid"]["success_rate"] > ring["ring/global"]["success_rate"]
    )
    assert ring["ring/robust"]["success_rate"] == 1.0 and ring["ring/robust"]["at_rest"]["share"] == 1.0
    for name, pair in data["steadiness"].items():
        assert pair["robust"]["steering_variation_tail"] <= pair["hybrid"]["steering_variation_tail"] + 1e-9, name
    assert all(pair["robust"]["converged"] for pair in data["hard_cases"].values())
    for name in ("robust_goal_behind_paths.png", "robust_goal_abeam_inputs.png"):
        assert (tmp_path / name).stat().st_size > 10_000
    text = (tmp_path / "paper.md").read_text()
    assert "| paper's claim" in text and "ring" in text and "### Hard cases" in text


def test_console_script_entry_point_runs() -> None:
    result = subprocess.run([sys.executable, "-m", "tools.cli", "--help"], capture_output=True, text=True, check=False)
    assert result.returncode == 0 and "montecarlo" in result.stdout


def test_the_goal_wait_line_says_when_the_truck_is_not_moving() -> None:
    from schemas import ControllerState
    from tools.ops.goal import live_line

    state = ControllerState(
        stamp=1, vehicle="forklift-2", rho=1.0, phi=0.0, alpha=1.5708, theta_e=0.0, V_g=0.5, V_l=0.5, v=0.0,
        delta=0.0, mode="global", goal_id="g1",
    )  # fmt: skip
    moving = live_line("forklift-2", "g1", state, 0.5)
    assert moving == "forklift-2 g1: distance 1.000 m, heading error +0.00°, mode global"
    assert live_line("forklift-2", "g1", state, 12.3) == moving + ", not moving for 12 s"
