"""Plots of closed-loop runs (matplotlib, imported only here)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

from sim.closed_loop import RunResult


def _pyplot() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_path(results: Sequence[RunResult], path: Path, title: str) -> None:
    """Paths in the X–Y plane, one panel per run (the paper's Figs. 2, 5, 9)."""
    plt = _pyplot()
    fig, axes = plt.subplots(1, len(results), figsize=(5.5 * len(results), 4.5), squeeze=False)
    for ax, result in zip(axes[0], results, strict=True):
        tr = result.trajectory
        ax.plot(tr["x"], tr["y"], lw=1.5, label="path (truth)")
        ax.plot(*result.scenario.start[:2], "go", label="start")
        ax.plot(*result.scenario.goal[:2], "r*", ms=12, label="goal")
        ax.set_title(f"{result.scenario.params.controller}")
        ax.set_xlabel("X [m]")
        ax.set_ylabel("Y [m]")
        ax.axis("equal")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_states(results: Sequence[RunResult], path: Path, title: str) -> None:
    """X, Y, θ over time (the paper's Figs. 3, 6)."""
    plt = _pyplot()
    fig, axes = plt.subplots(3, len(results), figsize=(5.5 * len(results), 6.5), squeeze=False, sharex=True)
    for col, result in enumerate(results):
        tr = result.trajectory
        for row, (name, unit) in enumerate((("x", "m"), ("y", "m"), ("theta", "rad"))):
            ax = axes[row][col]
            ax.plot(tr["t"], tr[name], lw=1.2)
            ax.set_ylabel(f"{name} [{unit}]")
            ax.grid(True, alpha=0.3)
        axes[0][col].set_title(result.scenario.params.controller)
        axes[2][col].set_xlabel("t [s]")
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_inputs(results: Sequence[RunResult], path: Path, title: str) -> None:
    """v and δ over time, commanded and (with motors) applied (the paper's Figs. 4, 7)."""
    plt = _pyplot()
    fig, axes = plt.subplots(2, len(results), figsize=(5.5 * len(results), 5), squeeze=False, sharex=True)
    for col, result in enumerate(results):
        tr = result.trajectory
        for row, (cmd, wheel, label) in enumerate(
            (("v_cmd", "v_wheel", "v [m/s]"), ("delta_cmd", "delta_wheel", "δ [rad]"))
        ):
            ax = axes[row][col]
            ax.plot(tr["t"], tr[cmd], lw=1.0, label="commanded")
            if result.scenario.motors is not None:
                ax.plot(tr["t"], tr[wheel], lw=1.0, label="motor")
                ax.legend(fontsize=8)
            ax.set_ylabel(label)
            ax.grid(True, alpha=0.3)
        axes[0][col].set_title(result.scenario.params.controller)
        axes[1][col].set_xlabel("t [s]")
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_run(results: Sequence[RunResult], path: Path, title: str) -> None:
    """One figure with path, pose and inputs for each run (``forkfleet sim --plot``)."""
    plt = _pyplot()
    fig, axes = plt.subplots(len(results), 3, figsize=(15, 4 * len(results)), squeeze=False)
    for row, result in enumerate(results):
        tr = result.trajectory
        ax = axes[row][0]
        ax.plot(tr["x"], tr["y"])
        ax.plot(*result.scenario.goal[:2], "r*", ms=12)
        ax.axis("equal")
        ax.set_xlabel("X [m]")
        ax.set_ylabel("Y [m]")
        ax.grid(True, alpha=0.3)
        for name in ("x", "y", "theta"):
            axes[row][1].plot(tr["t"], tr[name], label=name)
        axes[row][1].legend(fontsize=8)
        axes[row][1].set_xlabel("t [s]")
        axes[row][2].plot(tr["t"], tr["v_cmd"], label="v [m/s]")
        axes[row][2].plot(tr["t"], tr["delta_cmd"], label="δ [rad]")
        axes[row][2].legend(fontsize=8)
        axes[row][2].set_xlabel("t [s]")
        for ax in axes[row][1:]:
            ax.grid(True, alpha=0.3)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_limit_ratios(ratios: dict[str, Any], path: Path, title: str, targets: Sequence[float] = ()) -> None:
    """The share of runs within each ratio of time to goal over T*, one curve per ``label -> ratios`` (runs that
    never arrived count as never within), with ``targets`` marked."""
    import numpy as np

    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(7.5, 4.5))
    for label, given in ratios.items():
        values = np.asarray(given, dtype=float)
        done = np.sort(values[np.isfinite(values)])
        if done.size:
            ax.step(done, np.arange(1, done.size + 1) / values.size, where="post", label=label)
    for target in targets:
        ax.axvline(target, color="grey", ls=":", lw=1)
    ax.set_xscale("log")
    ticks = [t for t in (1, 1.5, 2, 3, 5, 10, 20, 50, 100) if t <= ax.get_xlim()[1]]
    ax.set_xticks(ticks, [f"{t:g}×" for t in ticks])
    ax.xaxis.set_minor_formatter(plt.NullFormatter())
    ax.set_xlabel("time to goal / T* (the physical limit)")
    ax.set_ylabel("share of runs within")
    ax.set_ylim(0.0, 1.0)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
