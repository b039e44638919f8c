"""The terrain walks: SlopeWalk, StepsWalk and RoughWalk across their courses."""

import pytest
from conftest import walk

# Closed-loop simulations: deselect with -m 'not slow'.
pytestmark = pytest.mark.slow


@pytest.mark.parametrize("name", ["SlopeWalk", "StepsWalk", "RoughWalk"])
def test_the_terrain_walks_cross_their_course_without_a_fall_and_slip_under_a_centimetre(name):
    # Up 15 degrees and down again, up two 6 cm steps and down two, or across the rough field: the whole course
    # (90 % of the planned distance, as the experiments count a walk), each foot sliding less than 1 cm within a
    # stance.
    from hosc.experiments.common import WALK_MIN_DISTANCE_FRACTION

    scenario, _, metrics = walk(name, "{}")
    assert scenario.terrain.kind in ("slope", "steps", "rough")
    assert metrics["fell"] is False
    assert metrics["distance_m"] >= WALK_MIN_DISTANCE_FRACTION * metrics["distance_planned_m"]
    assert metrics["foot_slip_max_m"] < 0.01
