"""A fleet's rows (``collect``) into Rerun, with the columnar API: one ``send_columns`` per entity and component set.

Entities mirror the keys under ``/<root>/<vehicle>/``: ``pose`` is the truck's frame (its footprint, steered rear
wheel and label are children), ``path`` the driven path coloured by mode, ``truth`` the simulator's ground truth,
``goal`` the goal with its tolerances coloured by outcome; ``state/…``, ``cmd/…``, ``feedback/…`` the signals (with
the goal's tolerances and Ω_l's bounds as lines), ``mode`` and ``plc`` their states over time, ``health/<service>/…``
the counters, ``params`` the controller's settings, ``events`` what changed. Timelines: ``wall_time`` (when the
recorder received a message) and ``since_goal``: seconds since the truck's first goal in the recording started
(negative before it), so two trucks' runs line up by their goals. A message's own stamp is the publisher's claim
and stays in the MCAP (``report`` and ``what-if`` read it); a third timeline would cost a fifth of a conversion.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from tools.replay.view.collect import Rows, Truck
from tools.replay.view.events import changes, goal_pose, plc_keys, plc_state, truck_events
from tools.replay.view.scene import (
    GOAL_COLOURS,
    MODE_COLOURS,
    TRUTH_COLOUR,
    WHEEL_COLOUR,
    Z_PATH,
    Footprint,
    goal_marker,
    mode_runs,
    truck_colour,
    yaw_quaternions,
)

TERMINAL = ("succeeded", "aborted", "canceled")
SIGNALS: dict[str, tuple[str, tuple[tuple[str, str], ...]]] = {
    "state": (
        "",
        (
            ("rho", "ρ [m]"),
            ("theta_e", "θ_e [rad]"),
            ("alpha", "α [rad]"),
        ),
    ),
    "cmd": ("commanded", (("v", "v commanded [m/s]"), ("delta", "δ commanded [rad]"))),
    "feedback": (
        "measured",
        (
            ("v", "v measured [m/s]"),
            ("delta", "δ measured [rad]"),
            ("odometer", "odometer [m]"),
        ),
    ),
}
LINE_COLOURS = {
    "rho": (60, 130, 245),
    "theta_e": (150, 80, 210),
    "alpha": (20, 160, 150),
    "odometer": (60, 130, 245),
    "cmd": (60, 130, 245),
    "feedback": (240, 120, 30),
}
"""A colour per signal (commanded blue, measured orange), the same on every truck's plots."""
LIMIT_COLOUR = (120, 120, 120)


@dataclass
class Sender:
    recording: Any
    root: str = "fleet"
    footprint: Footprint = field(default_factory=Footprint)
    rows: int = 0

    # -- plumbing -----------------------------------------------------------------------------------------------
    def columns(self, path: str, log_time: np.ndarray, origin: int | None, columns: Any) -> None:
        """``columns`` at ``path`` on every timeline (``origin``: when the truck's first goal started, ns; None:
        no goal, no ``since_goal``)."""
        import rerun as rr

        if len(log_time) == 0:
            return
        indexes = [
            rr.TimeColumn("wall_time", timestamp=log_time.astype("datetime64[ns]")),
        ]
        if origin is not None:
            indexes.append(rr.TimeColumn("since_goal", duration=(log_time - origin) / 1e9))
        rr.send_columns(path, indexes=indexes, columns=columns, recording=self.recording)
        self.rows += len(log_time)

    def static(self, path: str, archetype: Any) -> None:
        import rerun as rr

        rr.log(path, archetype, static=True, recording=self.recording)

    # -- a truck ----------------------------------------------------------------------------------------------------
    def truck(self, truck: Truck, origin: int | None) -> None:
        """One truck's entities (``origin``: its first goal's start, for ``since_goal``)."""
        base = f"/{self.root}/{truck.vehicle}"
        goals = truck.get("goal_status")
        if truck.vehicle != "_":
            self._pose(base, truck, origin)
            self._signals(base, truck, origin)
            self._goals(base, truck, goals, origin)
            self._events(base, truck, origin)
            self._params(base, truck)
        for service, rows in sorted(truck.health.items()):
            self._health(f"{base}/health/{service}", rows, origin)

    def _pose(self, base: str, truck: Truck, origin: int | None) -> None:
        import rerun as rr

        colour = truck_colour(truck.index)
        pose = truck.get("pose")
        if pose is not None and len(pose):
            x, y, theta = pose.numbers["x"], pose.numbers["y"], pose.numbers["theta"]
            translation = np.stack([x, y, np.zeros_like(x)], axis=1)
            self.columns(
                f"{base}/pose",
                pose.log_time,
                origin,
                rr.Transform3D.columns(translation=translation, quaternion=yaw_quaternions(theta)),
            )
            # Two series of one entity: one row a pose, where an entity each would be two.
            sensor = np.stack([pose.numbers["quality"], pose.numbers["reflectors"]], axis=1)
            self.static(f"{base}/pose/sensor", rr.SeriesLines(names=["quality [%]", "reflectors"], widths=[1.0, 1.0]))
            self.columns(f"{base}/pose/sensor", pose.log_time, origin, rr.Scalars.columns(scalars=sensor))
            self._path(base, truck, x, y, pose.log_time)
        fp = self.footprint
        centre, half = fp.body()
        self.static(
            f"{base}/pose/body",
            rr.Boxes3D(
                centers=[centre],
                half_sizes=[half],
                colors=[colour],
                labels=[truck.vehicle],
                show_labels=True,
                fill_mode="solid",
            ),
        )
        forks, fork_half = fp.forks()
        self.static(f"{base}/pose/forks", rr.Boxes3D(centers=forks, half_sizes=[fork_half] * 2, colors=[colour]))
        self.static(
            f"{base}/pose/wheel/tyre",
            rr.Boxes3D(half_sizes=[fp.wheel_half_size()], colors=[WHEEL_COLOUR], fill_mode="solid"),
        )
        feedback = truck.get("feedback")
        if feedback is not None and len(feedback):
            delta = feedback.numbers["delta"]
            n = len(delta)
            self.columns(
                f"{base}/pose/wheel",
                feedback.log_time,
                origin,
                rr.Transform3D.columns(
                    translation=np.tile([-fp.wheelbase, 0.0, fp.wheel_height], (n, 1)),
                    quaternion=yaw_quaternions(delta),
                ),
            )
        truth = truck.get("truth")
        if truth is not None and len(truth):
            xyz = np.stack([truth.numbers["x"], truth.numbers["y"], np.full(len(truth), Z_PATH)], axis=1)
            self.static(f"{base}/truth", rr.Points3D.from_fields(radii=[0.05], colors=[TRUTH_COLOUR]))
            self.columns(f"{base}/truth", truth.log_time, origin, rr.Points3D.columns(positions=xyz))
            self.static(f"{base}/truth/path", rr.LineStrips3D([xyz], colors=[TRUTH_COLOUR], radii=[0.01]))

    def _path(self, base: str, truck: Truck, x: np.ndarray, y: np.ndarray, times: np.ndarray) -> None:
        """The measured path as one strip per run of one mode (the mode in force at each pose)."""
        import rerun as rr

        state = truck.get("state")
        if state is None or not len(state):
            modes = ["stopped"] * len(x)
        else:
            state_modes = state.texts("mode", "stopped")
            at = np.clip(np.searchsorted(state.log_time, times, side="right") - 1, 0, len(state_modes) - 1)
            modes = [state_modes[i] for i in at]
        xyz = np.stack([x, y, np.full(len(x), Z_PATH)], axis=1)
        strips, colours = [], []
        for first, last, mode in mode_runs(modes):
            strips.append(xyz[max(0, first - 1) : last + 1])  # each run starts where the last ended
            colours.append(MODE_COLOURS.get(mode, MODE_COLOURS["stopped"]))
        self.static(f"{base}/path", rr.LineStrips3D(strips, colors=colours, radii=[0.03]))

    def _signals(self, base: str, truck: Truck, origin: int | None) -> None:
        import rerun as rr

        for topic, (_, fields) in SIGNALS.items():
            rows = truck.get(topic)
            if rows is None or not len(rows):
                continue
            for name, label in fields:
                path = f"{base}/{topic}/{name}"
                colour = LINE_COLOURS.get(name if topic == "state" or name in LINE_COLOURS else topic, (90, 90, 90))
                self.static(path, rr.SeriesLines(names=[label], colors=[colour], widths=[1.5]))
                self.columns(path, rows.log_time, origin, rr.Scalars.columns(scalars=rows.numbers[name]))
        state = truck.get("state")
        if state is not None and len(state):
            self._changes(f"{base}/mode", state, state.texts("mode"), origin)
            self._limits(base, truck, state, origin)
        feedback = truck.get("feedback")
        if feedback is not None and len(feedback):
            at = changes(plc_keys(feedback.rows))
            self.columns(
                f"{base}/plc",
                feedback.log_time[at],
                origin,
                rr.StateChange.columns(state=[plc_state(feedback.rows[i]) for i in at]),
            )

    def _changes(self, path: str, rows: Rows, states: list[str], origin: int | None) -> None:
        """A ``StateChange`` at every row whose state differs from the one before."""
        import rerun as rr

        keep = np.zeros(len(states), dtype=bool)
        keep[changes(states)] = True
        self.columns(
            path,
            rows.log_time[keep],
            origin,
            rr.StateChange.columns(state=[s for s, k in zip(states, keep, strict=True) if k]),
        )

    def _limits(self, base: str, truck: Truck, state: Rows, origin: int | None) -> None:
        """The goal's tolerances (while each goal lasts) and Ω_l's bounds ε_p, ±ε_θe as lines on the plots."""
        import rerun as rr

        span = np.array([state.log_time[0], state.log_time[-1]])
        settings = _latest_settings(truck)
        lines = {"eps_p": ("ε_p (Ω_l)", [1.0]), "eps_theta": ("ε_θe (Ω_l)", [1.0, -1.0])}
        for key, (label, signs) in lines.items():
            value = settings.get(f"gains.{key}")
            if not isinstance(value, (int, float)):
                continue
            for sign in signs:
                path = f"{base}/state/limits/{key}" + ("" if len(signs) == 1 else ("/upper" if sign > 0 else "/lower"))
                self.static(path, rr.SeriesLines(names=[label], colors=[LIMIT_COLOUR], widths=[1.0]))
                self.columns(path, span, origin, rr.Scalars.columns(scalars=[sign * value] * 2))
        goals = truck.get("goal_status")
        if goals is None:
            return
        times, position, heading = _tolerance_steps(goals)
        if not len(times):
            return
        for path, label, values in (
            (f"{base}/state/limits/tolerance_position", "goal tolerance [m]", position),
            (f"{base}/state/limits/tolerance_heading/upper", "goal heading tolerance [rad]", heading),
            (f"{base}/state/limits/tolerance_heading/lower", "goal heading tolerance [rad]", -heading),
        ):
            self.static(path, rr.SeriesLines(names=[label], colors=[GOAL_COLOURS["succeeded"]], widths=[1.0]))
            self.columns(path, times, origin, rr.Scalars.columns(scalars=values))

    def _goals(self, base: str, truck: Truck, goals: Rows | None, origin: int | None) -> None:
        """The goal marker at every status change: amber while driven, green when reached, red otherwise."""
        import rerun as rr

        if goals is None or not len(goals):
            return
        current: dict[str, dict[str, Any]] = {}
        times, strips, colours, labels = [], [], [], []
        for t, row in zip(goals.log_time, goals.rows, strict=True):
            gid = str(row.get("goal_id"))
            if goal_pose(row) is not None:
                current[gid] = row
            goal = current.get(gid)
            pose = goal_pose(goal) if goal is not None else None
            if goal is None or pose is None:
                continue
            marker = goal_marker(
                *pose, float(goal.get("tolerance_position") or 0.05), float(goal.get("tolerance_heading") or 0.02)
            )
            times.append(t)
            strips.append(marker)
            colours.append(GOAL_COLOURS.get(str(row.get("state")), GOAL_COLOURS["active"]))
            labels.append(f"{gid} {row.get('state')}")
        # Few rows (a handful per goal): logged one by one, each on every timeline.
        for t, marker, colour, label in zip(times, strips, colours, labels, strict=True):
            rr.set_time("wall_time", timestamp=np.datetime64(int(t), "ns"), recording=self.recording)
            if origin is not None:
                rr.set_time("since_goal", duration=(int(t) - origin) / 1e9, recording=self.recording)
            rr.log(f"{base}/goal", rr.LineStrips3D(marker, colors=[colour], radii=[0.025]), recording=self.recording)
            x, y, z = marker[0].mean(axis=0)
            below = (x, y - float(np.ptp(marker[0][:, 1])) / 2 - 0.6, z)  # clear of the truck standing on it
            rr.log(
                f"{base}/goal/label",
                rr.Points3D([below], radii=[0.03], colors=[colour], labels=[label], show_labels=True),
                recording=self.recording,
            )
        self.rows += len(times)

    def _events(self, base: str, truck: Truck, origin: int | None) -> None:
        import rerun as rr

        events = truck_events(truck)
        if not events:
            return
        events.sort(key=lambda e: e[0])
        log_time = np.array([e[0] for e in events], dtype=np.int64)
        self.columns(
            f"{base}/events",
            log_time,
            origin,
            rr.TextLog.columns(text=[e[1] for e in events], level=[e[2] for e in events]),
        )

    def _params(self, base: str, truck: Truck) -> None:
        import rerun as rr

        settings = _latest_settings(truck)
        if not settings:
            return
        rows = "\n".join(f"| `{k}` | {v} |" for k, v in sorted(settings.items()))
        params = truck.get("params")
        controller = params.rows[-1].get("controller", "") if params is not None else ""
        text = f"# {truck.vehicle}: {controller} controller\n\n| setting | value |\n|---|---|\n{rows}\n"
        self.static(f"{base}/params", rr.TextDocument(text, media_type="text/markdown"))

    def _health(self, path: str, rows: Rows, origin: int | None) -> None:
        import rerun as rr

        rejected = np.array([float(sum(r.get("rejected", {}).values())) for r in rows.rows])
        for name, values in (
            ("rx", rows.numbers["rx"]),
            ("tx", rows.numbers["tx"]),
            ("rejected", rejected),
            ("overruns", rows.numbers["overruns"]),
        ):
            service = path.rsplit("/", 1)[-1]
            self.static(f"{path}/{name}", rr.SeriesLines(names=[f"{service} {name}"], widths=[1.0]))
            self.columns(f"{path}/{name}", rows.log_time, origin, rr.Scalars.columns(scalars=values))


def first_goal(goals: Rows | None) -> int | None:
    """When the first goal of these statuses became active (ns), or None."""
    if goals is None:
        return None
    return next((int(t) for t, r in zip(goals.log_time, goals.rows, strict=True) if r.get("state") == "active"), None)


def _tolerance_steps(goals: Rows) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Times and values of the goals' tolerances: a value from each goal's start to its end, a gap (NaN) after."""
    times, position, heading = [], [], []
    for t, row in zip(goals.log_time, goals.rows, strict=True):
        state = row.get("state")
        if state == "active" and row.get("tolerance_position") is not None:
            times.append(t)
            position.append(float(row["tolerance_position"]))
            heading.append(float(row.get("tolerance_heading") or math.nan))
        elif state in TERMINAL and position:
            times += [t, t + 1]
            position += [position[-1], math.nan]
            heading += [heading[-1], math.nan]
    return np.asarray(times, dtype=np.int64), np.asarray(position), np.asarray(heading)


def _latest_settings(truck: Truck) -> dict[str, Any]:
    params = truck.get("params")
    if params is None or not len(params):
        return {}
    settings = params.rows[-1].get("settings", {})
    return settings if isinstance(settings, dict) else {}
