"""The report's figure of one goal, laid out as the paper's Figs. 5–7 and 9–10: the path in X–Y (m) with the start,
the goal and their headings and the position tolerance; ρ, θ_e and α over the seconds since the goal started,
with the goal's tolerances and Ω_l's bounds ε_p, ε_θe; the inputs v and δ, commanded against measured; the
control mode shaded behind every time axis (matplotlib, imported only here)."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from tools.analysis import GoalRun, Recording, Series

MODE_SHADES = {"local": "#f5a623", "staging": "#a066e6", "settled": "#3cb45a"}
"""Modes shaded behind the time plots (``global`` is the unshaded background)."""


def _arrow(ax: Any, x: float, y: float, theta: float, colour: str, label: str, length: float) -> None:
    tip = (x + length * math.cos(theta), y + length * math.sin(theta))
    ax.plot([x, tip[0]], [y, tip[1]], color=colour, lw=1.5)  # (a line, so that the axes take the arrow in)
    ax.annotate("", xy=tip, xytext=(x, y), arrowprops={"arrowstyle": "->", "color": colour, "lw": 1.5})
    ax.plot([x], [y], "o" if label == "start" else "*", color=colour, ms=7 if label == "start" else 12, label=label)


def _shade(ax: Any, state: Series | None, start: float, end: float) -> None:
    if state is None:
        return
    mask = state.window(start, end)
    t = state.t[mask] - start
    modes = [m for m, keep in zip(state.text["mode"], mask, strict=True) if keep]
    i = 0
    while i < len(modes):
        j = i
        while j + 1 < len(modes) and modes[j + 1] == modes[i]:
            j += 1
        colour = MODE_SHADES.get(modes[i])
        if colour is not None:
            ax.axvspan(t[i], t[j] if j + 1 >= len(modes) else t[j + 1], color=colour, alpha=0.15, lw=0)
        i = j + 1


def _setting(rec: Recording, vehicle: str, name: str) -> float | None:
    value = rec.report.metadata.get(f"forkfleet.controller.{vehicle}", {}).get(name)
    try:
        return float(value) if value is not None else None
    except ValueError:
        return None


def plot_goal(rec: Recording, run: GoalRun, path: Path) -> None:
    """The goal's figure, written to ``path`` (PNG)."""
    import matplotlib.pyplot as plt

    fig = goal_figure(rec, run)
    fig.savefig(path, dpi=100)
    plt.close(fig)


def goal_figure(rec: Recording, run: GoalRun) -> Any:
    """The goal's figure (a matplotlib ``Figure``; the caller closes it)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Circle, Patch

    end = run.end if run.end is not None else math.inf
    fig, axes = plt.subplots(2, 2, figsize=(12, 8.5))
    ax_map, ax_states, ax_v, ax_delta = axes[0][0], axes[0][1], axes[1][0], axes[1][1]
    truth = rec.vehicle(run.vehicle, "truth")
    pose = rec.vehicle(run.vehicle, "pose")
    start_pose = None
    for name, series, style in (("truth", truth, "-"), ("pose (NAV200)", pose, ":")):
        if series is None:
            continue
        mask = series.window(run.start, end)
        if mask.any():
            ax_map.plot(series.values["x"][mask], series.values["y"][mask], style, lw=1.4, label=name)
            if start_pose is None:
                i = int(np.argmax(mask))
                start_pose = (series.values["x"][i], series.values["y"][i], series.values["theta"][i])
    gx, gy, gt = run.goal
    extent = max(1.0, math.hypot(gx - start_pose[0], gy - start_pose[1])) if start_pose else 1.0
    if start_pose is not None:
        _arrow(ax_map, *start_pose, "tab:green", "start", 0.12 * extent)
    _arrow(ax_map, gx, gy, gt, "tab:red", "goal", 0.12 * extent)
    ax_map.add_patch(Circle((gx, gy), run.tolerance[0], color="tab:red", fill=False, lw=1, ls="--"))
    ax_map.set(xlabel="X [m]", ylabel="Y [m]", title=f"{run.vehicle} {run.goal_id}: {run.state}")
    ax_map.axis("equal")
    ax_map.grid(True, alpha=0.3)
    ax_map.legend(fontsize=8)

    state = rec.vehicle(run.vehicle, "state")
    if state is not None:
        mask = state.window(run.start, end)
        t = state.t[mask] - run.start
        ax_states.plot(t, state.values["rho"][mask], label="ρ [m]")
        ax_states.plot(t, state.values["theta_e"][mask], label="θ_e [rad]")
        ax_states.plot(t, state.values["alpha"][mask], label="α [rad]", alpha=0.7)
    tol_p, tol_h = run.tolerance
    ax_states.axhline(tol_p, color="tab:red", ls="--", lw=0.8, label=f"tolerance {tol_p:g} m")
    for sign in (1, -1):
        ax_states.axhline(
            sign * tol_h, color="tab:purple", ls="--", lw=0.8, label=f"±{tol_h:g} rad" if sign > 0 else None
        )
    eps_p, eps_theta = _setting(rec, run.vehicle, "gains.eps_p"), _setting(rec, run.vehicle, "gains.eps_theta")
    if eps_p is not None:
        ax_states.axhline(eps_p, color="grey", ls=":", lw=0.8, label=f"ε_p {eps_p:g} m")
    if eps_theta is not None:
        ax_states.axhline(eps_theta, color="grey", ls="-.", lw=0.8, label=f"ε_θe {eps_theta:g} rad")
    ax_states.set(xlabel="t since the goal started [s]", ylabel="m, rad", title="navigation variables")

    cmd, feedback = rec.vehicle(run.vehicle, "cmd"), rec.vehicle(run.vehicle, "feedback")
    for ax, name, unit in ((ax_v, "v", "m/s"), (ax_delta, "delta", "rad")):
        for series, label in ((cmd, "commanded"), (feedback, "measured")):
            if series is not None:
                mask = series.window(run.start, end)
                ax.plot(series.t[mask] - run.start, series.values[name][mask], label=label)
        symbol = "v" if name == "v" else "δ"
        ax.set(xlabel="t since the goal started [s]", ylabel=f"{symbol} [{unit}]", title=f"input {symbol}")
    for ax in (ax_states, ax_v, ax_delta):
        _shade(ax, state, run.start, end)
        ax.grid(True, alpha=0.3)
        if ax.get_legend_handles_labels()[0]:  # a recording without commands or states leaves a panel empty
            ax.legend(fontsize=7, loc="upper right")
    patches = [Patch(color=c, alpha=0.3, label=f"mode {m}") for m, c in MODE_SHADES.items()]
    fig.legend(
        handles=patches,
        loc="lower center",
        ncol=len(patches),
        fontsize=8,
        frameon=False,
        title="shaded: the control mode (unshaded: global)",
        title_fontsize=8,
    )
    fig.tight_layout(rect=(0, 0.04, 1, 1))
    return fig
