"""Vehicle profiles: one validated file per truck model, read alike by the controller, plc, localisation,
simulator, replay and analysis; ``forkfleet profile show|check``; a NAV200 mounted off the reference point."""

from __future__ import annotations

import json
import math
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

from schemas import Pose2D, decode
from schemas.vehicle import PAPER_TRUCK, SensorMount, VehicleProfile
from services.common.limits import PAPER_TRUCK as PAPER_LIMITS
from services.common.profile import ProfileError, drive_limits, load_profile
from services.controller.config import ControllerConfig
from services.plc.registers import DEFAULT_MAP, RegisterMapError, map_for
from sim.motors import MotorLimits
from sim.nav200.config import EmulatorConfig
from sim.nav200.emulator import Nav200Emulator
from sim.nav200.session import Nav200Session
from sim.serial_link import TcpLink
from tests.conftest import Process, wait_for
from tools import cli
from tools.replay.view.scene import Footprint

ROOT = Path(__file__).resolve().parent.parent
REACH_TRUCK = {
    "name": "reach-1400",
    "geometry": {"wheelbase": 1.45, "width": 1.2},
    "nav200": {"x": -0.6, "y": 0.1, "heading": 0.05},
    "drive": {"v_max": 0.8, "top_speed": 1.2},
    "steering": {"delta_max": 1.3},
    "workspace": {"x_min": -30, "x_max": 30, "y_min": -10, "y_max": 10},
}


def write(tmp_path: Path, data: Any, name: str = "profile.json") -> Path:
    path = tmp_path / name
    path.write_text(json.dumps(data))
    return path


def test_the_default_profile_is_the_papers_truck_and_the_shipped_file_says_the_same() -> None:
    assert load_profile(None) is PAPER_TRUCK and load_profile("paper-truck") is PAPER_TRUCK
    assert load_profile(ROOT / "deploy/profiles/paper-truck.json") == PAPER_TRUCK
    assert (PAPER_TRUCK.geometry.wheelbase, drive_limits(PAPER_TRUCK)) == (1.2, PAPER_LIMITS)
    assert (PAPER_LIMITS.v_max, PAPER_LIMITS.delta_max) == (1.0, 1.48)


@pytest.mark.parametrize(
    ("data", "message"),
    [
        ({"geometry": {"wheelbase": -1.0}}, "geometry.wheelbase: Input should be greater than 0"),
        ({"drive": {"v_max": 2.0}}, "drive.v_max 2 m/s is above drive.top_speed 1.5 m/s"),
        ({"workspace": {"x_min": 5, "x_max": 1}}, "x_min < x_max"),
        ({"steering": {"delta_max": 1.6}}, "steering.delta_max: Input should be less than 1.5707"),
        ({"wheelbase": 1.3}, "wheelbase: Extra inputs are not permitted"),
        ([1, 2], "(top level): Input should be a valid dictionary"),
    ],
)
def test_a_bad_profile_names_the_file_and_the_field(tmp_path: Path, data: Any, message: str) -> None:
    path = write(tmp_path, data)
    with pytest.raises(ProfileError, match=r"^" + str(path).replace(".", r"\.") + ": ") as raised:
        load_profile(path)
    assert message in str(raised.value)


def test_files_that_are_missing_or_not_json_are_clear_errors(tmp_path: Path) -> None:
    with pytest.raises(ProfileError, match=r"no such profile file .*built-in profiles: paper-truck"):
        load_profile(tmp_path / "nope.json")
    (tmp_path / "junk.json").write_bytes(b"\xff{")
    with pytest.raises(ProfileError, match="not JSON"):
        load_profile(tmp_path / "junk.json")


@pytest.mark.parametrize("pose", [(0.0, 0.0, 0.0), (3.0, -2.0, 2.9), (-1.0, 4.0, -3.1)])
def test_the_sensor_mount_transform_and_its_inverse(pose: tuple[float, float, float]) -> None:
    mount = SensorMount(x=-0.6, y=0.1, heading=0.05)
    sensor = mount.to_sensor(*pose)
    assert math.hypot(sensor[0] - pose[0], sensor[1] - pose[1]) == pytest.approx(math.hypot(0.6, 0.1))
    back = mount.to_reference(*sensor)
    assert back[:2] == pytest.approx(pose[:2], abs=1e-12)
    assert math.remainder(back[2] - pose[2], math.tau) == pytest.approx(0.0, abs=1e-12)
    # Facing +x, a sensor 0.6 m behind the reference point is at x − 0.6.
    assert mount.to_sensor(0.0, 0.0, 0.0)[:2] == pytest.approx((-0.6, 0.1))


def test_every_reader_takes_the_truck_from_the_profile(tmp_path: Path) -> None:
    truck = load_profile(write(tmp_path, REACH_TRUCK))
    config = ControllerConfig("f1", profile=truck)
    assert config.gains.l == 1.45 and config.drive_limits == drive_limits(truck)
    assert config.bounds == (-30.0, 30.0, -10.0, 10.0)
    narrowed = ControllerConfig.from_dict({"limits": {"v_max": 0.5}, "workspace": [0, 10, 0, 5]}, "f1", truck)
    assert (narrowed.drive_limits.v_max, narrowed.drive_limits.delta_max) == (0.5, 1.3)
    assert narrowed.bounds == (0.0, 10.0, 0.0, 5.0)
    with pytest.raises(ValueError, match="exceed the profile 'reach-1400'"):
        ControllerConfig.from_dict({"limits": {"v_max": 1.0}}, "f1", truck)
    rmap = map_for(truck)
    assert (rmap["speed_setpoint"].limit, rmap["steer_setpoint"].limit) == (0.8, 1.3)
    assert map_for(PAPER_TRUCK) == DEFAULT_MAP
    motors = MotorLimits.for_profile(truck)
    assert (motors.drive_speed_max, motors.steer_max, motors.drive_accel) == (1.2, 1.3, 0.5)
    assert MotorLimits.for_profile(PAPER_TRUCK) == MotorLimits()
    assert Footprint.of(truck).wheelbase == 1.45 and Footprint.of(PAPER_TRUCK) == Footprint()


def test_a_profile_with_its_own_register_map_is_checked(tmp_path: Path) -> None:
    own = DEFAULT_MAP.to_dict()
    own["device_id"] = 7
    assert map_for(VehicleProfile(register_map=own)).device_id == 7
    broken = dict(own, registers=[r for r in own["registers"] if r["name"] != "heartbeat"])
    with pytest.raises(RegisterMapError, match="no 'heartbeat' register"):
        map_for(VehicleProfile(register_map=broken))
    path = write(tmp_path, {"register_map": broken})
    assert cli.main(["profile", "check", str(path)]) == 1


def test_profile_show_and_check(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    assert cli.main(["profile", "show"]) == 0
    assert VehicleProfile.model_validate_json(capsys.readouterr().out) == PAPER_TRUCK
    good, bad = write(tmp_path, REACH_TRUCK, "reach.json"), write(tmp_path, {"drive": {"accel": 0}}, "bad.json")
    assert cli.main(["profile", "check", str(good), str(bad)]) == 1
    out = capsys.readouterr().out
    assert f"ok   {good}: reach-1400: wheelbase 1.45 m" in out
    assert f"FAIL {bad}: drive.accel: Input should be greater than 0" in out
    assert cli.main(["profile", "show", str(bad)]) == 2
    assert "drive.accel" in capsys.readouterr().err


def test_up_checks_every_trucks_profile_before_starting_anything(
    capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    write(tmp_path, {"geometry": {"wheelbase": 0}}, "bad.json")
    site = write(tmp_path, {"vehicles": ["forklift-1"], "profiles": {"forklift-1": "bad.json"}}, "site.json")
    assert cli.main(["up", "--site", str(site), "--logs", str(tmp_path / "logs")]) == 2
    assert "bad.json: geometry.wheelbase" in capsys.readouterr().err
    site = write(tmp_path, {"vehicles": ["forklift-1"], "profiles": {"forklift-9": "paper-truck"}}, "site.json")
    assert cli.main(["up", "--site", str(site), "--logs", str(tmp_path / "logs")]) == 2
    assert "profiles must map vehicles of this fleet" in capsys.readouterr().err


@pytest.mark.timeout(60)
def test_localisation_reports_the_reference_point_of_a_truck_whose_nav200_sits_elsewhere(
    tmp_path: Path, router: str, zsession: Any, spawn: Callable[..., Process]
) -> None:
    truck = VehicleProfile.model_validate(REACH_TRUCK)
    truth = (2.0, 1.0, 0.3)
    emulator = Nav200Emulator(EmulatorConfig(seed=5), pose_source=lambda: truck.nav200.to_sensor(*truth))
    link = TcpLink(lambda: Nav200Session(emulator, line_rate=19200)).start()
    poses: list[Pose2D] = []
    lock = threading.Lock()

    def on_pose(sample: Any) -> None:
        with lock:
            poses.append(decode(Pose2D, sample.payload.to_bytes()))

    sub = zsession.declare_subscriber("fleet/forklift-1/pose", on_pose)
    profile = write(tmp_path, REACH_TRUCK)
    proc = spawn("localisation", "--vehicle", "forklift-1", "--port", link.url, "--profile", str(profile),
                 "--connect", router)  # fmt: skip
    try:
        wait_for(lambda: len(poses) >= 20, 20, "20 poses")
        with lock:
            got = poses[5:]
        mean = [sum(getattr(p, axis) for p in got) / len(got) for axis in ("x", "y", "theta")]
        assert mean[0] == pytest.approx(truth[0], abs=0.01) and mean[1] == pytest.approx(truth[1], abs=0.01)
        assert mean[2] == pytest.approx(truth[2], abs=0.005)
        sensed = truck.nav200.to_sensor(*truth)
        assert math.hypot(sensed[0] - truth[0], sensed[1] - truth[1]) > 0.5  # what it would report without it
    finally:
        sub.undeclare()
        proc.stop()
        link.stop()
        time.sleep(0.1)
