"""A plan and its grant as the message the truck's controller drives by (``schemas.traffic.Grant``)."""

from __future__ import annotations

import math

from schemas.traffic import Grant, GrantStep
from services.common.site.routes import Motion
from services.dispatcher.traffic.plan import Plan


def _angle(value: float) -> float:
    """``value`` in (−π, π] (a message's angle)."""
    wrapped = math.remainder(value, math.tau)
    return math.pi if wrapped <= -math.pi else wrapped


def grant_message(vehicle: str, plan: Plan, granted: int, reason: str, motion: Motion, stamp: int) -> Grant:
    steps = [
        GrantStep(
            edge=leg.edge.id,
            node=leg.node,
            x=leg.x,
            y=leg.y,
            heading=_angle(leg.edge.heading),
            reverse=leg.edge.reverse,
            max_speed=motion.speed(leg.edge),
            turn=leg.turn,
        )
        for leg in plan.legs
    ]
    return Grant(
        stamp=stamp,
        vehicle=vehicle,
        goal_id=plan.goal,
        revision=plan.revision,
        start=plan.route.start,
        start_x=plan.start_point[0],
        start_y=plan.start_point[1],
        steps=steps,
        final_turn=plan.route.final_turn,
        granted=granted,
        reason=reason,
    )
