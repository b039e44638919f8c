"""The scripted Balance plan: leg lifts one at a time and in diagonal pairs, with Eq. (33)'s load transitions."""

import numpy as np
import pytest

from hosc.model.naming import LEGS
from hosc.planning.balance_plan import BalancePlan, PlanConfig
from hosc.planning.references import foot_reference_slices, mask_legs

BASE = np.array([0.0, 0.0, 0.345])
FEET = np.array([[0.25, 0.185, 0.015], [0.25, -0.185, 0.015], [-0.25, 0.185, 0.015], [-0.25, -0.185, 0.015]])


def _plan(**settings) -> BalancePlan:
    config = PlanConfig(kind="balance", circle_radius=0.0, **settings)
    config.validate()
    return BalancePlan(config=config, base_position=BASE, foot_positions=FEET)


def test_a_diagonal_pair_is_unloaded_lifted_and_loaded_together():
    plan = _plan(lift_legs=["LF+RH"], lift_height=0.01, lift_duration=0.1, hold_duration=0.05, shift_duration=0.5)
    pair = (LEGS.index("LF"), LEGS.index("RH"))
    kinds = [segment.kind for segment in plan.segments]
    assert kinds == ["hold", "shift", "lift", "hold_lifted", "lower", "shift", "hold"]
    before, lift, held, lower, after = plan.segments[1:6]
    assert before.next_legs == pair and before.landed_legs == ()
    assert after.landed_legs == pair and after.next_legs == ()
    assert lift.legs == held.legs == lower.legs == pair
    # The base shifts over the line between the two feet that stay.
    np.testing.assert_allclose(before.base_to[:2], FEET[[1, 2], :2].mean(axis=0))
    # Both legs are out of support together, and both feet rise by the lift height.
    t = 0.5 * (held.t0 + held.t1)
    np.testing.assert_array_equal(plan.support_at(t), [0.0, 1.0, 1.0, 0.0])
    feet = plan.foot_references_at(t)
    for leg in range(4):
        position = feet[foot_reference_slices(leg)[0]]
        np.testing.assert_allclose(position, FEET[leg] + (0.01 if leg in pair else 0.0) * np.array([0, 0, 1.0]))
    # The load transitions name the pair, as one bitmask, before the lift and after the touchdown.
    for segment, field in ((before, 7), (after, 6)):
        transition = plan.load_transition_at(0.5 * (segment.t0 + segment.t1))
        assert mask_legs(transition[field]) == pair
        assert transition[13 - field] == 0.0  # the other set is empty
        assert transition[8] == pytest.approx(0.5)
    assert not np.any(plan.load_transition_at(t)[6:8])
    # A segment of several legs has no single leg to name.
    with pytest.raises(ValueError, match=r"this lift segment has legs \(0, 3\) out of support; read Segment\.legs"):
        _ = lift.leg


def test_single_legs_keep_their_one_leg_plans():
    plan = _plan(lift_legs=["RF"])
    lift = next(segment for segment in plan.segments if segment.kind == "lift")
    assert lift.legs == (1,) and lift.leg == 1
    assert plan.three_leg_intervals() == [(lift.t0, plan.segments[4].t1, "RF")]
