"""docs/extending.md's gait of one's own, registered and walked: a contact schedule with another footfall order."""

import pathlib
import re

import numpy as np
import pytest

from hosc.model.naming import LEGS
from hosc.planning.base_motion import SupportMargin
from hosc.planning.gait import GAIT_SCHEDULES

DOCS = pathlib.Path(__file__).resolve().parents[2] / "docs" / "extending.md"


@pytest.fixture
def example():
    """The example's namespace (its scenario and simulation built), with its schedule registered for the test only."""
    blocks = re.findall(r"```python\n(.*?)```", DOCS.read_text(), flags=re.S)
    block = next(b for b in blocks if "register_schedule" in b)
    namespace = {}
    exec(compile(block, str(DOCS), "exec"), namespace)
    yield namespace
    del GAIT_SCHEDULES["diagonal_sequence"]


def test_a_registered_schedule_lays_out_the_walk_in_its_order(example):
    plan = example["simulation"].plan
    assert plan.schedule.name == "diagonal_sequence"
    swings = [segment for segment in plan.segments if segment.kind == "swing"]
    assert len(swings) >= 8
    order = [LEGS.index(leg) for leg in ("LF", "RH", "RF", "LH")]
    assert [swing.leg for swing in swings] == [order[k % 4] for k in range(len(swings))]
    # Each shift unloads the leg that swings next and loads the one that landed before it.
    shifts = [segment for segment in plan.segments if segment.kind == "shift"]
    assert [shift.next_legs for shift in shifts[:-1]] == [swing.legs for swing in swings]
    assert [shift.landed_legs for shift in shifts[1:]] == [swing.legs for swing in swings]
    # Every way-point lies in its swing's support triangle, shrunk by the gait's margin (to the QP's tolerance).
    margin = example["scenario"].gait.support_margin
    for swing in swings:
        triangle = np.delete(np.asarray(swing.feet)[:, :2], swing.leg, axis=0)
        assert SupportMargin(swing.base_from[:2], triangle) >= margin - 1e-6


def test_a_schedule_that_is_not_registered_is_named_with_those_that_are():
    import hosc

    with pytest.raises(ValueError, match=r"gait\.schedule='trot' is not allowed; allowed: static_walk"):
        hosc.load_scenario(scenario_name="FlatWalk", scenario_text="{gait: {schedule: trot}}")


def test_a_schedule_that_swings_two_legs_at_once_is_refused_naming_the_step():
    import hosc
    from hosc.planning.gait import StaticWalkSchedule, register_schedule

    @register_schedule
    class Pairs(StaticWalkSchedule):
        name = "pairs"

        def swing_legs(self, step):
            return (0, 3) if step % 2 == 0 else (1, 2)

    try:
        scenario = hosc.load_scenario(scenario_name="FlatWalk", scenario_text="{gait: {schedule: pairs}}")
        with pytest.raises(
            ValueError,
            match=r"gait\.schedule='pairs' swings legs \['LF', 'RH'\] in step 0; allowed: one leg per step \(the "
            r"walk's foothold rule and swing references move one leg at a time\)",
        ):
            hosc.MakeSimulation(scenario)
    finally:
        del GAIT_SCHEDULES["pairs"]


@pytest.mark.slow
def test_the_registered_schedule_walks(example):
    # Two cycles of the diagonal sequence in closed loop (0.5 s settling, eight 1 s steps): the robot walks forward,
    # at least half as far as the commanded speed would take it, without falling, its feet slipping less than a
    # foot's radius.
    from hosc.model.starleth import FOOT_RADIUS

    simulation, gait = example["simulation"], example["scenario"].gait
    result = simulation.Run(8.5)
    assert result.error is None
    assert result.metrics["fell"] is False
    assert result.metrics["distance_m"] > 0.5 * gait.speed * 8.0
    assert result.metrics["foot_slip_max_m"] < FOOT_RADIUS
