"""The controller table, the mode and reason enums, and the one step shape every controller has."""

from __future__ import annotations

import typing

import numpy as np
import pytest

from schemas.messages import ControlMode
from services.controller.command import Goal2D
from services.controller.controllers import CONTROLLERS, controller
from services.controller.modes import ControllerKind, Mode, Reason
from services.controller.params import ControlParams, gain_set


def test_every_kind_has_a_controller_and_an_unknown_one_is_named_in_the_error() -> None:
    assert set(CONTROLLERS) == set(ControllerKind)
    assert all(CONTROLLERS[kind].kind is kind for kind in ControllerKind)
    with pytest.raises(ValueError, match="unknown controller 'pid'; known: hybrid, global, robust"):
        controller("pid")
    with pytest.raises(ValueError, match="unknown controller 'pid'"):
        ControlParams(controller="pid")  # type: ignore[arg-type]


def test_the_wire_modes_are_the_mode_labels() -> None:
    assert set(typing.get_args(ControlMode)) == {mode.label for mode in Mode}


def test_every_reason_has_a_text_and_only_none_is_empty() -> None:
    assert [reason for reason in Reason if not reason.text] == [Reason.NONE]
    assert len({reason.text for reason in Reason}) == len(Reason)


@pytest.mark.parametrize("kind", list(ControllerKind))
def test_each_controller_steps_one_truck_on_floats_and_a_batch_on_arrays_alike(kind: ControllerKind) -> None:
    law = CONTROLLERS[kind]
    params = ControlParams(controller=kind, gains=gain_set("paper-experiment"))
    goal = Goal2D(0.0, 0.0, 0.0, (0.01, 0.005))
    xs, ys, ths = np.array([-2.0, 1.5, 0.3]), np.array([0.4, -1.0, 0.05]), np.array([0.1, 2.5, -0.02])
    _, batch = law.step(law.initial_state((3,)), (xs, ys, ths), goal, params, 0.1, None)
    assert np.shape(batch.v) == (3,) and np.shape(batch.mode) == (3,)
    for i in range(3):
        _, one = law.step(law.initial_state(()), (float(xs[i]), float(ys[i]), float(ths[i])), goal, params, 0.1, None)
        assert isinstance(one.v, float) and isinstance(one.delta, float)
        assert (one.v, one.delta, int(one.mode)) == (batch.v[i], batch.delta[i], batch.mode[i])  # type: ignore[index]
        assert Mode(int(one.mode)) in Mode and Reason(int(one.reason)) in Reason
