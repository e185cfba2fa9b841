"""The table of controllers: each ``ControllerKind`` names one, built on the paper's law (``law.py``)."""

from __future__ import annotations

from types import MappingProxyType
from typing import Any

from services.controller.command import Controller
from services.controller.modes import ControllerKind
from services.controller.paper_laws import global_step, hybrid_step, paper_initial_state
from services.controller.robust import robust_initial_state, robust_step

CONTROLLERS: MappingProxyType[ControllerKind, Controller[Any]] = MappingProxyType(
    {
        ControllerKind.HYBRID: Controller(
            ControllerKind.HYBRID, paper_initial_state, hybrid_step, "the paper's hybrid law (28)"
        ),
        ControllerKind.GLOBAL: Controller(
            ControllerKind.GLOBAL, paper_initial_state, global_step, "the paper's global law (13) alone"
        ),
        ControllerKind.ROBUST: Controller(
            ControllerKind.ROBUST,
            robust_initial_state,
            robust_step,
            "the hybrid law with a pose filter, reversing, staging and a settled state: arrives from anywhere",
            gives_reasons=True,
        ),
    }
)


def controller(kind: ControllerKind | str) -> Controller[Any]:
    """The controller of that kind; ``ValueError`` naming the known kinds otherwise."""
    try:
        return CONTROLLERS[ControllerKind(kind)]
    except ValueError:
        raise ValueError(f"unknown controller {kind!r}; known: {', '.join(k.value for k in ControllerKind)}") from None
