"""The NAV200 emulator's modes, commands, reflector memory and faults, through its request path."""

from __future__ import annotations

import pytest

from services.localisation.nav200.codec import Telegram, decode, pack
from services.localisation.nav200.tables import REPLY_FORMATS
from services.localisation.nav200.telegrams import describe
from sim.nav200.config import EmulatorConfig
from sim.nav200.emulator import Nav200Emulator


class FakeClock:
    def __init__(self) -> None:
        self.now = 100.0

    def __call__(self) -> float:
        return self.now


def ask(emulator: Nav200Emulator, request: Telegram) -> dict[str, object]:
    wire = emulator.respond(request)
    assert wire is not None
    telegram = decode(wire, REPLY_FORMATS).telegram
    assert telegram is not None, wire.hex()
    return describe(telegram)


@pytest.fixture
def clock() -> FakeClock:
    return FakeClock()


@pytest.fixture
def emulator(clock: FakeClock) -> Nav200Emulator:
    return Nav200Emulator(
        EmulatorConfig(noise_position=0.0, noise_heading=0.0), pose_source=lambda: (1.0, -2.0, 0.5), clock=clock
    )


def positioning(emulator: Nav200Emulator) -> None:
    assert ask(emulator, pack("S", "A"))["kind"] == "ack"
    assert ask(emulator, pack("P", "A"))["kind"] == "ack"


def test_position_in_positioning_mode(emulator: Nav200Emulator) -> None:
    positioning(emulator)
    pos = ask(emulator, pack("P", "P"))
    assert pos["kind"] == "position" and (pos["x"], pos["y"]) == (1.0, -2.0)
    assert pos["theta"] == pytest.approx(0.5, abs=1e-4)
    assert pos["reflectors"] == 20 and pos["quality"] == 100


def test_wrong_mode_gets_wrong_command_with_the_current_group(emulator: Nav200Emulator) -> None:
    err = ask(emulator, pack("P", "P"))  # power-up is standby
    assert (err["kind"], err["failed_function"], err["error_class"], err["error_group"], err["error_code"]) == (
        "error",
        "P",
        1,
        2,
        3,
    )
    positioning(emulator)
    err = ask(emulator, pack("S", "V"))
    assert err["error_group"] == 7 and err["error_code"] == 3 and err["mode"] == "S"


def test_unknown_command_and_the_error_mode_byte_setting(clock: FakeClock) -> None:
    emu = Nav200Emulator(EmulatorConfig(error_mode_byte="current"), clock=clock)
    err = ask(emu, Telegram("X", "Q"))
    assert err["error_code"] == 1 and err["mode"] == "S"
    emu2 = Nav200Emulator(clock=clock)
    assert ask(emu2, Telegram("X", "Q"))["mode"] == "X"


def test_wrong_data_block(emulator: Nav200Emulator) -> None:
    assert ask(emulator, Telegram("S", "R", b"\x00"))["error_code"] == 6


def test_sliding_mean_and_nearest_and_radii(emulator: Nav200Emulator, clock: FakeClock) -> None:
    ask(emulator, pack("S", "A"))
    assert ask(emulator, pack("P", "N", 4))["kind"] == "ack"
    assert ask(emulator, pack("P", "C", 3)) == {"mode": "P", "function": "C", "kind": "nearest", "count": 3}
    assert ask(emulator, pack("P", "P"))["reflectors"] == 3
    assert ask(emulator, pack("P", "O", 5000, 2000))["error_code"] == 13
    assert ask(emulator, pack("P", "O", 100, 1000))["kind"] == "radii"
    assert ask(emulator, pack("P", "C", 0))["count"] == 0
    stalled = ask(emulator, pack("P", "P"))
    assert stalled["quality"] == 0xFF and stalled["has_fix"] is False


def test_layers_and_seed_pose(emulator: Nav200Emulator) -> None:
    positioning(emulator)
    assert ask(emulator, pack("P", "L", 3)) == {"mode": "P", "function": "L", "kind": "layer", "layer": 3}
    assert ask(emulator, pack("P", "P"))["has_fix"] is False  # layer 3 is empty
    assert ask(emulator, pack("P", "L", 9))["error_code"] == 8
    seeded = ask(emulator, pack("P", "M", 0, 1000, -2000, 8192))
    assert seeded["kind"] == "seed" and seeded["layer"] == 0 and seeded["x"] == 1.0
    assert ask(emulator, pack("P", "P"))["has_fix"] is True


def test_reflector_memory_in_standby(emulator: Nav200Emulator) -> None:
    ref = ask(emulator, pack("S", "R", 0, 0))
    assert ref["kind"] == "reflector" and (ref["x"], ref["y"]) == (-15.0, -10.0)
    assert ask(emulator, pack("S", "R", 0, 200))["error_code"] == 4
    assert ask(emulator, pack("S", "I", 1, 5, 1000, 2000))["number"] == 5
    assert ask(emulator, pack("S", "I", 1, 5, 1000, 2000))["error_code"] == 5
    assert ask(emulator, pack("S", "C", 1, 5, 3000, 4000))["x"] == 3.0
    assert ask(emulator, pack("S", "C", 1, 6, 0, 0))["error_code"] == 4
    assert ask(emulator, pack("S", "D", 1, 5))["x"] == 3.0
    assert ask(emulator, pack("S", "R", 1, 5))["error_code"] == 4
    assert ask(emulator, pack("R", "S", 0, 55)) == {
        "mode": "R",
        "function": "G",
        "kind": "radius",
        "layer": 0,
        "radius": 55,
    }
    assert ask(emulator, pack("R", "G", 0))["radius"] == 55
    assert ask(emulator, pack("R", "S", 0, 0))["error_code"] == 15
    assert ask(emulator, pack("S", "V"))["version"] == "010500"
    assert ask(emulator, pack("S", "T"))["text"] == "NAV200 emulator (forkfleet)"
    assert ask(emulator, pack("S", "S"))["serial_number"] == 4242


def test_upload_lists_the_layer_and_ends_with_255(emulator: Nav200Emulator) -> None:
    assert ask(emulator, pack("U", "A"))["kind"] == "ack"
    numbers = []
    while True:
        ref = ask(emulator, pack("U", "R", 0))
        if ref["end_of_list"]:
            break
        numbers.append(ref["number"])
    assert numbers == list(range(len(emulator.world)))


def test_download_replaces_a_layer(emulator: Nav200Emulator) -> None:
    ask(emulator, pack("D", "A"))
    for number, (x, y) in enumerate([(0, 5000), (5000, 0), (-5000, 0)]):
        assert ask(emulator, pack("D", "R", 2, number, x, y)) == {
            "mode": "D",
            "function": "R",
            "kind": "download",
            "layer": 2,
            "number": number,
        }
    ask(emulator, pack("D", "R", 2, 255, 0, 0))
    assert sorted(emulator.layers[2]) == [0, 1, 2]
    assert ask(emulator, pack("P", "P"))["error_code"] == 3  # download mode refuses positioning


def test_mapping_finds_the_world_reflectors_in_range(emulator: Nav200Emulator) -> None:
    ask(emulator, pack("M", "A"))
    found = ask(emulator, pack("M", "S", 4, 0, 0, 0, 40))
    assert found == {"mode": "M", "function": "S", "kind": "mapping", "layer": 4, "count": len(emulator.world)}
    ref = ask(emulator, pack("M", "R", 4, 0))
    assert ref["kind"] == "reflector" and ref["layer"] == 4
    assert ask(emulator, pack("M", "R", 4, 250))["error_code"] == 4
    emulator.action_radii = (0, 12_000)
    # From the corner (15, 10): (15, 10), (10, 10), (5, 10), (15, 5) and (15, 0) lie within 12 m.
    assert ask(emulator, pack("M", "M", 5, 1, 15_000, 10_000, 0, 40))["count"] == 5


def test_faults_silence_dropout_bad_bcc_errors_low_quality(clock: FakeClock) -> None:
    emu = Nav200Emulator(EmulatorConfig(), clock=clock)
    positioning(emu)
    emu.silence(1.0)
    assert emu.respond(pack("P", "P")) is None
    clock.now += 1.5
    assert emu.respond(pack("P", "P")) is not None
    emu.low_quality(2.0)
    assert ask(emu, pack("P", "P"))["quality"] == 20
    clock.now += 3
    assert ask(emu, pack("P", "P"))["quality"] == 100
    faulty = Nav200Emulator(EmulatorConfig(dropout=1.0), clock=clock)
    assert faulty.respond(pack("S", "A")) is None and faulty.counters.dropped == 1
    corrupt = Nav200Emulator(EmulatorConfig(bad_bcc=1.0), clock=clock)
    result = decode(corrupt.respond(pack("S", "A")) or b"", REPLY_FORMATS)
    assert result.telegram is None and result.bad_bcc == 1
    erring = Nav200Emulator(EmulatorConfig(error_rate=1.0), clock=clock)
    positioning(erring)
    err = ask(erring, pack("P", "P"))
    assert err["kind"] == "error" and err["error_class"] == 4 and erring.counters.injected_errors == 1


def test_scans_age_and_speed_input_extrapolates(clock: FakeClock) -> None:
    pose = [0.0, 0.0, 0.0]
    emu = Nav200Emulator(
        EmulatorConfig(noise_position=0.0, noise_heading=0.0),
        pose_source=lambda: tuple(pose),  # type: ignore[arg-type,return-value]
        clock=clock,
    )
    positioning(emu)
    assert ask(emu, pack("P", "P"))["x"] == 0.0
    pose[0] = 0.05
    clock.now += 0.05  # within the 125 ms scan: the old scan is returned
    assert ask(emu, pack("P", "P"))["x"] == 0.0
    fed = ask(emu, pack("P", "V", 1000, 0, 0))  # 1 m/s fed in: extrapolated over the scan's age
    assert fed["x"] == pytest.approx(0.05, abs=1e-3)
    clock.now += 0.1
    assert ask(emu, pack("P", "P"))["x"] == 0.05
