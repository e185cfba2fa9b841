"""Pass-through stand-ins for the controller and the plc: the floor under ``forkfleet bench latency``.

They do what any pose → setpoint pipeline of validated messages must do, and none of forkfleet's logic:

- ``controller`` decodes each ``Pose2D`` (pydantic), answers with a ``DriveCommand`` of speed k_v ρ carrying the pose's
  stamp (the bench ties each setpoint to its pose by it) and publishes it;
- ``plc`` decodes each ``DriveCommand`` and, from the thread that received it, writes enable, speed, steering and
  a heartbeat to the PLC's holding registers with pymodbus (RTU framing over TCP, as the real link); a 20 Hz
  thread keeps the PLC's watchdog fed.

No goal tracking, law, command gate, enable sequencer, feedback or health. One process serves one truck or,
like the services' ``--vehicle A --vehicle B``, several on one session (a PLC link per truck, ``--port`` in the
same order). Run by the bench, never by a user:
``python -m tools.bench.passthrough controller|plc --vehicle ID [--vehicle ID…] --connect ENDPOINT [--port URL…]``.
"""

from __future__ import annotations

import argparse
import math
import signal
import threading
from typing import Any

from schemas import DriveCommand, MessageRejected, Pose2D, decode, now_ns
from schemas.keys import ALIVE, CMD, POSE
from services.common.zenoh_config import client_config
from services.controller.params import gain_set
from services.plc.registers import DEFAULT_MAP

WATCHDOG_PERIOD = 0.05


def run_controller(session: Any, vehicle: str) -> None:
    gains = gain_set("paper-experiment")
    publisher = session.declare_publisher(CMD.key(vehicle))
    seq = 0

    def on_pose(sample: Any) -> None:
        nonlocal seq
        try:
            pose = decode(Pose2D, sample.payload.to_bytes())
        except MessageRejected:
            return
        seq += 1
        v = min(gains.v_max, gains.k_v * math.hypot(pose.x, pose.y))
        command = DriveCommand(
            stamp=now_ns(), vehicle=vehicle, epoch=1, seq=seq, v=v, delta=0.0, mode="global", pose_stamp=pose.stamp
        )
        publisher.put(command.to_json())

    session.declare_subscriber(POSE.key(vehicle), on_pose)


def run_plc(session: Any, vehicle: str, url: str, stop: threading.Event) -> None:
    from pymodbus import FramerType
    from pymodbus.client import ModbusTcpClient

    host, _, port = url.removeprefix("socket://").rpartition(":")
    client = ModbusTcpClient(host, port=int(port), framer=FramerType.RTU, timeout=0.5)
    if not client.connect():
        raise SystemExit(f"passthrough plc: cannot connect to {url}")
    first, _ = DEFAULT_MAP.span("holding")
    enable = 1 << DEFAULT_MAP.bit("control", "enable")
    speed_scale, steer_scale = DEFAULT_MAP["speed_setpoint"].scale, DEFAULT_MAP["steer_setpoint"].scale
    link = threading.Lock()
    setpoint = [0, 0]
    heartbeat = 0

    def write() -> None:
        nonlocal heartbeat
        heartbeat = (heartbeat + 1) % 65536
        client.write_registers(first, [enable, setpoint[0], setpoint[1], heartbeat], device_id=DEFAULT_MAP.device_id)

    def on_command(sample: Any) -> None:
        try:
            command = decode(DriveCommand, sample.payload.to_bytes())
        except MessageRejected:
            return
        with link:
            setpoint[:] = [round(command.v * speed_scale) & 0xFFFF, round(command.delta * steer_scale) & 0xFFFF]
            write()

    session.declare_subscriber(CMD.key(vehicle), on_command)
    while not stop.wait(WATCHDOG_PERIOD):
        with link:
            write()
    client.close()


def main(argv: list[str] | None = None) -> int:
    import zenoh

    parser = argparse.ArgumentParser(prog="python -m tools.bench.passthrough", description=__doc__)
    parser.add_argument("role", choices=("controller", "plc"))
    parser.add_argument("--vehicle", action="append", required=True, help="a truck served (repeatable)")
    parser.add_argument("--connect", required=True, metavar="ENDPOINT")
    parser.add_argument("--port", action="append", default=[], help="each truck's PLC as socket://HOST:PORT (plc)")
    args = parser.parse_args(argv)
    if args.role == "plc" and (
        len(args.port) != len(args.vehicle) or not all(url.startswith("socket://") for url in args.port)
    ):
        parser.error("plc needs one --port socket://HOST:PORT per --vehicle, in the same order")
    stop = threading.Event()
    for signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signum, lambda *_: stop.set())
    session = zenoh.open(client_config(args.connect))
    try:
        tokens = [session.liveliness().declare_token(ALIVE.key(vehicle, args.role)) for vehicle in args.vehicle]
        if args.role == "controller":
            for vehicle in args.vehicle:
                run_controller(session, vehicle)
            stop.wait()
        else:
            links = [
                threading.Thread(target=run_plc, args=(session, vehicle, url, stop), daemon=True)
                for vehicle, url in zip(args.vehicle, args.port, strict=True)
            ]
            for link in links:
                link.start()
            for link in links:
                link.join()
        for token in tokens:
            token.undeclare()
    finally:
        session.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
