"""The safety play on bit sets alone: a witness found where one exists, none where none does, and a truck with a
hold waiting there while its destination is occupied."""

from __future__ import annotations

from services.dispatcher.traffic.safety import Mover, check

# Resources as bits: a line of places 0…5, each conflicting with itself only.
A, LANE1, LANE2, B, PARK = 1 << 0, 1 << 1, 1 << 2, 1 << 3, 1 << 4


def mover(name: str, places: list[int], hold: int = -1) -> Mover:
    remaining = 0
    for place in places:
        remaining |= place
    return Mover(name, f"{name}.1", 0, tuple(places), tuple(places), remaining, hold)


def test_two_trucks_swapping_ends_of_a_lane_have_no_witness() -> None:
    one = mover("one", [A, LANE1, LANE2, B])
    two = mover("two", [B, LANE2, LANE1, A])
    verdict = check([one, two], 0, {"one": A, "two": B})
    assert not verdict.safe and verdict.stuck == {"one", "two"}


def test_with_a_place_off_the_lane_one_waits_there_and_both_arrive() -> None:
    # one goes A → lane → the parking place (its hold) → lane → B; two goes B → lane → A.
    one = mover("one", [A, LANE1, PARK, LANE2, B], hold=2)
    two = mover("two", [B, LANE2, LANE1, A])
    verdict = check([one, two], 0, {"one": A, "two": B})
    assert verdict.safe, verdict
    moves = [(truck, step) for truck, _, step in verdict.witness]
    # one stops at its hold (step 2) while two still stands on B, then finishes after two has gone.
    assert moves.index(("one", 2)) < moves.index(("two", 3)) < moves.index(("one", 4))


def test_without_the_hold_the_same_routes_have_no_witness() -> None:
    one = mover("one", [A, LANE1, PARK, LANE2, B])  # drives on past the parking place, onto two's way out
    two = mover("two", [B, LANE2, LANE1, A])
    assert not check([one, two], 0, {"one": A, "two": B}).safe
