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


def test_a_rough_draw_that_rolled_over_with_hqp_walks_with_its_early_touchdowns_held():
    # RoughWalk_017 of the robustness campaign (the estimate on noisy sensors, a drawn mass, friction and lateral
    # push): the whole course with the hierarchy, its limits kept (never moved), and the feet that touch down early
    # held where they touched. Before the hold, the swing legs' position loops pressed such feet on towards their
    # references, the base rocked at each front touchdown, and the robot rolled over at 36.6 s.
    from hosc.experiments.common import WalkedTheCourse
    from hosc.experiments.robustness import RobustnessDraw
    from hosc.scenario import load_scenario as load

    controller = {"formulation": "hqp", "early_touchdown": True}
    text, _ = RobustnessDraw("RoughWalk", 17, load(scenario_name="RoughWalk"), controller)
    _, _, metrics = walk("RoughWalk", text)
    assert WalkedTheCourse(metrics), metrics
    assert metrics["hqp_relaxed_ticks"] == 0 and metrics["early_touchdowns"] > 0
    assert metrics["foot_slip_max_m"] < 0.01


def test_the_rough_draw_that_fell_with_both_formulations_walks_with_hqp_and_its_lost_feet_found_again():
    # RoughWalk_044 of the robustness campaign (mass x 1.081, friction 0.838, a 7.8 N push at 4.9 s): at the end
    # of the field a hind foot touches down at the edge of its leg's reach, bounces off with its knee snapped
    # straight, and is taken out of the support (controller.lost_feet) to search for the ground below its
    # foothold, position controlled. It fell at 36.0 s with hqp, and still at 48.3-49.4 s with the early
    # touchdowns held, while that leg, its reference out of reach, was left limp, and then asked 140 rad/s of its
    # knee; the cascade fell at 25.2 s.
    from hosc.experiments.common import WalkedTheCourse
    from hosc.experiments.robustness import RobustnessDraw
    from hosc.scenario import load_scenario as load

    controller = {"formulation": "hqp", "early_touchdown": True, "lost_feet": True}
    text, _ = RobustnessDraw("RoughWalk", 44, load(scenario_name="RoughWalk"), controller)
    _, _, metrics = walk("RoughWalk", text)
    assert WalkedTheCourse(metrics), metrics
    assert metrics["hqp_relaxed_ticks"] == 0
