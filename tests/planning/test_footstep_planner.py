"""The static-walk planner: swing profile, foothold convergence, way-points in the support triangles."""

import math
import sys

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hosc.model.naming import LEGS
from hosc.model.terrain import Terrain
from hosc.planning.base_motion import GRAVITY, ShrunkTriangle, SupportMargin, WaypointPlanner
from hosc.planning.footholds import MAX_REACH
from hosc.planning.footstep_planner import FootstepPlanner
from hosc.planning.gait import FOOTFALL_ORDER, CommandLimits
from hosc.planning.trajectories import PlanarRotation, StanceHeading, SwingTrajectory
from hosc.scenario import GaitConfig, TerrainConfig, load_scenario


def test_swing_profile_hits_both_footholds_at_rest_and_peaks_at_the_clearance():
    start, end, h, T = np.array([0.0, 0.1, 0.015]), np.array([0.2, 0.1, 0.015]), 0.05, 0.5
    p0, v0, _ = SwingTrajectory(0.0, T, start, end, h)
    p1, v1, _ = SwingTrajectory(T, T, start, end, h)
    np.testing.assert_allclose(p0, start, atol=1e-12)
    np.testing.assert_allclose(p1, end, atol=1e-12)
    np.testing.assert_allclose(v0, 0.0, atol=1e-12)
    np.testing.assert_allclose(v1, 0.0, atol=1e-12)
    heights = [SwingTrajectory(t, T, start, end, h)[0][2] - start[2] for t in np.linspace(0, T, 501)]
    assert max(heights) == pytest.approx(h, abs=1e-9)
    assert np.argmax(heights) == 250  # at T / 2
    # The profile printed in the paper, h/2 - h cos(pi t / T), starts below the ground (errata 1).
    printed = h / 2 - h * np.cos(0.0)
    assert printed == pytest.approx(-h / 2) and min(heights) >= -1e-12


def test_swing_velocity_and_acceleration_are_the_derivatives_of_the_position():
    start, end = np.array([0.0, 0.1, 0.015]), np.array([0.15, 0.12, 0.03])
    dt = 1e-6
    for t in (0.05, 0.2, 0.37):
        p_minus, v_minus, _ = SwingTrajectory(t - dt, 0.5, start, end, 0.05, 0.01)
        p_plus, v_plus, _ = SwingTrajectory(t + dt, 0.5, start, end, 0.05, 0.01)
        _, v, a = SwingTrajectory(t, 0.5, start, end, 0.05, 0.01)
        np.testing.assert_allclose(v, (p_plus - p_minus) / (2 * dt), atol=1e-6)
        np.testing.assert_allclose(a, (v_plus - v_minus) / (2 * dt), atol=1e-4)


def _planner(feet_xy, gait=None):
    terrain = Terrain(TerrainConfig(kind="flat"))
    feet = np.array([[x, y, 0.015] for x, y in feet_xy])
    base = np.array([*feet[:, :2].mean(axis=0), 0.345])
    return FootstepPlanner(
        config=gait or GaitConfig(distance=1.5), base_position=base, foot_positions=feet, terrain=terrain
    )


NOMINAL = [(0.25, 0.185), (0.25, -0.185), (-0.25, 0.185), (-0.25, -0.185)]


def test_footholds_converge_to_the_staggered_pattern_from_a_perturbed_stance():
    rng = np.random.default_rng(4)
    perturbed = [(x + rng.uniform(-0.05, 0.05), y + rng.uniform(-0.05, 0.05)) for x, y in NOMINAL]
    planner, reference = _planner(perturbed), _planner(NOMINAL)
    assert [LEGS[leg] for leg in planner.swing_legs[:4]] == list(FOOTFALL_ORDER)
    # Compare the stance shapes relative to their centroids after 8 and more steps.
    for k in range(8, 12):
        a = planner.footholds[k][:, :2] - planner.footholds[k][:, :2].mean(axis=0)
        b = reference.footholds[k][:, :2] - reference.footholds[k][:, :2].mean(axis=0)
        assert np.abs(a - b).max() < 0.002
    # The centroid advances 0.4 r_s per step in the steady pattern.
    centroid = [f[:, 0].mean() for f in reference.footholds]
    np.testing.assert_allclose(np.diff(centroid)[8:], 0.4 * reference.foothold_rule.step_vector()[0], rtol=0.01)


def test_every_way_point_lies_in_its_shrunk_support_triangle_and_diagonal_swings_are_reported():
    planner = _planner(NOMINAL)
    margin = planner._gait.support_margin
    swings = [s for s in planner.segments if s.kind == "swing"]
    for segment in swings:
        stance = np.delete(segment.feet, segment.leg, axis=0)[:, :2]
        assert SupportMargin(segment.base_to[:2], stance) >= margin - 1e-6
    # In the LH, LF, RH, RF order the base crosses a diagonal twice per cycle.
    assert planner.diagonal_shifts == pytest.approx(len(swings) / 2, abs=2)
    A, b = ShrunkTriangle(np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]]), 0.1)
    assert np.all(A @ np.array([0.2, 0.2]) <= b) and not np.all(A @ np.array([0.05, 0.5]) <= b)


def test_a_step_beyond_reach_is_shortened_and_counted():
    # At 0.3 m/s the rule asks for steps of about 1.2 m; the legs reach 0.38 m from the hip.
    fast = GaitConfig(speed=0.3, distance=1.0)
    planner = _planner(NOMINAL, fast)
    assert planner.shortened_steps > 0
    pairs = list(zip([planner._feet0, *planner.footholds[:-1]], planner.footholds, strict=True))
    for before, after in pairs[8:]:
        # Once the pattern has converged a step spans at most the leg's horizontal reach on both sides of
        # the hip (2 x 0.19 m at this height).
        assert np.abs(after - before).max() < 0.4


@pytest.mark.parametrize(
    "text, message",
    [
        (
            "{gait: {swing_duration: 0.0}}",
            r"gait\.swing_duration=0\.0 is out of range; allowed: 0\.0 < gait\.swing_duration <= 5\.0",
        ),
        ("{gait: {swing_duration: 6.0}}", r"gait\.swing_duration=6\.0 is out of range"),
        ("{gait: {step_height: -0.01}}", r"gait\.step_height=-0\.01 is out of range"),
        (
            "{controller: {compensation: guessed}}",
            r"controller\.compensation='guessed' is not allowed; allowed: none, measured, estimated, predicted",
        ),
        ("{actuators: ideal}", r"controller\.mode='hybrid' .* needs actuators: sea"),
    ],
)
def test_bad_gait_settings_are_rejected_naming_the_field(text, message):
    with pytest.raises(ValueError, match=message):
        load_scenario(scenario_name="FlatWalk", scenario_text=text)


def _state_with_feet(feet_W: np.ndarray, base_W: np.ndarray) -> np.ndarray:
    """A level-base state whose feet are at feet_W (inverse kinematics of each leg)."""
    from hosc.model.leg_kinematics import leg_inverse_kinematics

    x = np.zeros(37)
    x[0], x[4:7] = 1.0, base_W
    x[7:19] = np.concatenate([leg_inverse_kinematics(leg, feet_W[i] - base_W) for i, leg in enumerate(LEGS)])
    return x


def _scenario_planner(name: str, text: str = "{}"):
    """The scenario and the planner that MakeSimulation would build for it."""
    from hosc.model.initial_state import MakeInitialPositions
    from hosc.model.robot_model import RobotModel

    scenario = load_scenario(scenario_name=name, scenario_text=text)
    terrain = Terrain(scenario.terrain)
    q0 = MakeInitialPositions(scenario.initial_state, terrain)
    model = RobotModel()
    model.SetState(q0, np.zeros(18))
    planner = FootstepPlanner(
        config=scenario.gait,
        base_position=q0[4:7],
        foot_positions=model.CalcFootPositions(),
        terrain=terrain,
        foot_weighting=scenario.controller.foot_weighting,
        robot_weight=GRAVITY * model.total_mass(),
        torque_limits=model.effort_limit,
    )
    return scenario, planner


@pytest.mark.parametrize("kind, axes", [("flat", [1.0, 1.0, 1.0]), ("stem", [1.0, 0.0, 0.0])])
def test_a_touchdown_replans_the_next_steps_from_the_measured_feet(kind, axes):
    scenario, planner = _scenario_planner("FlatWalk" if kind == "flat" else "StemWalk")
    context = planner.CreateDefaultContext()
    swings = [segment for segment in planner.segments if segment.kind == "swing"]
    swing, following = swings[0], swings[1]
    planned = swing.feet.copy()
    planned[swing.leg] = swing.foot_to
    drift = np.array([0.012, -0.007, 0.004])
    t = swing.t1 + scenario.gait.anchor_delay + 0.001
    base = planner.base_reference_at(t)[:3]
    planner.GetInputPort("state").FixValue(context, _state_with_feet(planned + drift, base + drift))
    context.SetTime(t)
    context.SetDiscreteState(planner.EvalUniquePeriodicDiscreteUpdate(context))
    measured = planned + drift * np.array(axes)  # on the stem only along its axis
    # The feet at rest where they were measured ...
    context.SetTime(following.t0 + 0.01)
    feet = planner.GetOutputPort("swing_foot_references").Eval(context).reshape(4, 9)[:, :3]
    others = [i for i in range(4) if i != following.leg]
    np.testing.assert_allclose(feet[others], measured[others], atol=1e-9)
    # ... the next foothold by the rule from them (on flat ground the rule moves with the stance; its height
    # is the terrain's) ...
    context.SetTime(following.t1)
    landing = planner.GetOutputPort("swing_foot_references").Eval(context)[9 * following.leg : 9 * following.leg + 3]
    expected = following.foot_to + drift * np.array([1.0, 1.0, 0.0]) * np.array(axes)
    np.testing.assert_allclose(landing[:2], expected[:2], atol=1e-9)
    # ... and the base's next way-point inside the triangle of the feet that carry that swing, shrunk by the
    # margin.
    waypoint = planner.GetOutputPort("base_references").Eval(context)[:2]
    assert SupportMargin(waypoint, measured[others, :2]) >= scenario.gait.support_margin - 1e-6
    # Only once per touchdown: the next update changes nothing.
    window = context.get_discrete_state(planner._window).value().copy()
    context.SetTime(t + 0.0025)
    context.SetDiscreteState(planner.EvalUniquePeriodicDiscreteUpdate(context))
    np.testing.assert_array_equal(context.get_discrete_state(planner._window).value(), window)


def _stem_planner(ridge_weight: float, rule: str, foot_weighting: str = "fixed") -> FootstepPlanner:
    terrain = Terrain(TerrainConfig(kind="stem", stem_radius=0.27, friction=0.7))
    feet = np.array([terrain.sphere_resting_point(x, y, 0.015)[0] for x, y in NOMINAL])
    gait = GaitConfig(distance=1.2, waypoint_rule=rule, ridge_weight=ridge_weight)
    return FootstepPlanner(
        config=gait,
        base_position=np.array([0.0, 0.0, 0.27]),
        foot_positions=feet,
        terrain=terrain,
        foot_weighting=foot_weighting,
    )


def test_the_ridge_cost_lowers_the_friction_the_stem_walk_plans_for():
    # StemWalk's way-point rule (own triangle, near the ridge) against the default one without the ridge cost.
    ridge, plain = _stem_planner(20.0, "own_triangle"), _stem_planner(0.0, "intersection")
    assert len(ridge.waypoint_friction) == len(ridge.waypoints) > 10
    # Measured: median 0.46 against 0.49, largest 0.60 against 0.62 on this stem.
    assert np.median(ridge.waypoint_friction) < np.median(plain.waypoint_friction)
    assert max(ridge.waypoint_friction) < max(plain.waypoint_friction)
    # Every stance asks for less than the flat-ground assumption's tan(flank angle) would.
    flank = np.arcsin(0.185 / 0.27)
    assert max(ridge.waypoint_friction) < np.tan(flank)
    # On flat ground the least-squares forces need no friction at all.
    assert max(_planner(NOMINAL).waypoint_friction) < 1e-6


def _shift_zmp_margins(planner: FootstepPlanner, height: float) -> tuple[list[float], list[float]]:
    """Margins of the cart-table ZMP of each shift's planned base motion: late in the next swing's support
    triangle, early in the previous swing's (where Eq. 33 has a leg nearly unloaded)."""
    from hosc.planning.balance_plan import MinimumJerkBlend

    late, early = [], []
    segments = planner.segments
    for i, shift in enumerate(segments):
        if shift.kind != "shift" or not shift.next_legs:
            continue
        following = segments[i + 1]
        delta = shift.base_to[:2] - shift.base_from[:2]
        for phase in np.linspace(0.0, 1.0, 81):
            b, _, ddb = MinimumJerkBlend(phase, shift.t1 - shift.t0)
            zmp = shift.base_from[:2] + (b - height / 9.81 * ddb) * delta
            if phase >= 0.75:
                late.append(SupportMargin(zmp, np.delete(following.feet[:, :2], following.leg, axis=0)))
            elif phase <= 0.25 and i >= 3:
                before = segments[i - 1]
                early.append(SupportMargin(zmp, np.delete(before.feet[:, :2], before.leg, axis=0)))
    return late, early


def test_the_zmp_stays_inside_the_support_triangle_while_a_leg_is_nearly_unloaded():
    planner = _planner(NOMINAL)
    margin = planner._gait.zmp_margin
    late, early = _shift_zmp_margins(planner, height=0.345)
    assert planner.zmp_relaxed_steps == 0 and margin == 0.02
    # Bounded at 12 phases; between them it may dip by a fraction of a millimetre.
    assert min(late) > margin - 1e-3 and min(early) > margin - 1e-3
    # Without the bound the decelerating base takes the ZMP much closer to the edge (measured: 12 mm).
    free_late, _ = _shift_zmp_margins(_planner(NOMINAL, GaitConfig(distance=1.5, zmp_margin=0.0)), height=0.345)
    assert min(free_late) < 0.02


def test_a_swing_starts_where_its_foot_is_and_ends_on_the_planned_foothold():
    from hosc.planning.references import foot_reference_slices

    _, planner = _scenario_planner("FlatWalk")
    context = planner.CreateDefaultContext()
    swing = next(segment for segment in planner.segments if segment.kind == "swing")
    feet = swing.feet.copy()
    error = np.array([0.003, -0.002, -0.004])  # the swing foot sits 4 mm lower than the plan starts it
    feet[swing.leg] += error
    planner.GetInputPort("state").FixValue(context, _state_with_feet(feet, planner.base_reference_at(swing.t0)[:3]))
    p, v, _ = foot_reference_slices(swing.leg)
    context.SetTime(swing.t0 - 0.0025)
    context.SetDiscreteState(planner.EvalUniquePeriodicDiscreteUpdate(context))
    for t, position, velocity in ((swing.t0, swing.foot_from + error, 0.0), (swing.t1 - 1e-9, swing.foot_to, 0.0)):
        context.SetTime(t)
        references = planner.GetOutputPort("swing_foot_references").Eval(context)
        np.testing.assert_allclose(references[p], position, atol=1e-6)
        np.testing.assert_allclose(references[v], velocity, atol=1e-6)
    # Without it the swing starts at the planned foothold, 5 mm from the foot.
    _, planner = _scenario_planner("FlatWalk", "{gait: {swing_from_measured: false}}")
    np.testing.assert_allclose(planner.foot_references_at(swing.t0)[p], swing.foot_from, atol=1e-9)


FAST = "{gait: {speed: 0.1, swing_duration: 0.3, shift_duration: 0.3, base_motion: continuous}}"


def test_the_continuous_base_keeps_the_cog_in_each_support_triangle_and_the_zmp_in_the_support_polygon():
    import scipy.spatial

    scenario, planner = _scenario_planner("FlatWalk", FAST)
    gait = scenario.gait
    height = planner._base0[2]  # the cart-table model's height: the base above the contacts (flat ground, z = 0)
    worst_cog, worst_zmp = np.inf, np.inf
    for i, segment in enumerate(planner.segments):
        if segment.kind not in ("swing", "shift"):
            continue
        feet = planner._planned_feet(i)[:, :2]
        for t in np.linspace(segment.t0, segment.t1, 61):
            reference = planner.base_reference_at(t)
            zmp = reference[0:2] - height / GRAVITY * reference[6:8]
            if segment.kind == "swing":
                triangle = np.delete(feet, segment.leg, axis=0)
                worst_cog = min(worst_cog, SupportMargin(reference[0:2], triangle) - gait.support_margin)
                worst_zmp = min(worst_zmp, SupportMargin(zmp, triangle) - gait.zmp_margin)
            else:
                hull = scipy.spatial.ConvexHull(feet)
                inside = float(np.min(-(hull.equations[:, :2] @ zmp + hull.equations[:, 2])))
                worst_zmp = min(worst_zmp, inside - gait.zmp_margin)
                # While Eq. (33), blended by the elapsed time here, leaves the landed or the next swing leg with
                # less than half its share: the ZMP in the other three feet's triangle.
                phase = (t - segment.t0) / (segment.t1 - segment.t0)
                for legs, window in ((segment.landed_legs, phase <= 0.25), (segment.next_legs, phase >= 0.75)):
                    if legs and window:
                        triangle = np.delete(feet, list(legs), axis=0)
                        worst_zmp = min(worst_zmp, SupportMargin(zmp, triangle) - gait.zmp_margin)
        if segment.kind == "shift" and (segment.landed_legs or segment.next_legs):
            # The controller is told to blend by time: r_0 = r_1.
            transition = planner.load_transition_at(0.5 * (segment.t0 + segment.t1))
            np.testing.assert_array_equal(transition[0:3], transition[3:6])
    # Bounded at 9 samples per phase; between them a quintic may cross its bound by a fraction of a millimetre.
    assert worst_cog > -1e-3 and worst_zmp > -1e-3, (worst_cog, worst_zmp)


def test_the_continuous_base_is_smooth_and_starts_and_ends_at_rest():
    _, planner = _scenario_planner("FlatWalk", FAST)
    segments = planner.segments
    start, end = segments[1].t0, segments[-1].t0
    np.testing.assert_allclose(planner.base_reference_at(start)[3:9], 0.0, atol=1e-9)
    np.testing.assert_allclose(planner.base_reference_at(end)[3:9], 0.0, atol=1e-9)
    np.testing.assert_allclose(planner.base_reference_at(end)[0:2], planner._final_feet[:, :2].mean(axis=0), atol=1e-9)
    dt = 1e-6
    for segment in segments[1:-1]:
        # Position, velocity and acceleration continuous at each boundary...
        before, after = planner.base_reference_at(segment.t0 - dt), planner.base_reference_at(segment.t0 + dt)
        np.testing.assert_allclose(after[0:9], before[0:9], atol=1e-4)
        # ... and the velocity and acceleration the derivatives of the position inside each phase.
        t = 0.5 * (segment.t0 + segment.t1)
        minus, here, plus = (planner.base_reference_at(t + k * dt) for k in (-1, 0, 1))
        np.testing.assert_allclose(here[3:6], (plus[0:3] - minus[0:3]) / (2 * dt), atol=1e-6)
        np.testing.assert_allclose(here[6:9], (plus[3:6] - minus[3:6]) / (2 * dt), atol=1e-4)
    # Unlike the stop-and-go base, it moves during the swings.
    swing = next(s for s in segments if s.kind == "swing")
    assert np.linalg.norm(swing.base_to - swing.base_from) > 0.005


def test_a_continuous_base_that_cannot_keep_its_bounds_is_refused_naming_them():
    # Triangles shrunk by 0.14 m are empty: FlatWalk's stance triangles have an inradius of about 0.12 m.
    with pytest.raises(ValueError) as error:
        _scenario_planner("FlatWalk", "{gait: {base_motion: continuous, support_margin: 0.14}}")
    assert str(error.value) == (
        "gait.base_motion=continuous: no base trajectory keeps the CoG inside the support triangles "
        "(gait.support_margin=0.14) and the ZMP inside the support polygons (gait.zmp_margin=0.02) at "
        "gait.speed=0.05 with gait.swing_duration=0.5 and gait.shift_duration=0.5; lower the speed or the margins"
    )


STEPS = "{terrain: {kind: steps}}"
SLOPE = "{terrain: {kind: slope, start: 0.5, ramp_length: 0.45, top_length: 0.4}, gait: {distance: 2.1}}"


@pytest.mark.parametrize(
    "scenario_name, text",
    [
        ("FlatWalk", "{}"),
        ("FlatWalk", FAST),
        ("StemWalk", "{}"),
        ("TurnInPlace", "{}"),
        ("FlatWalk", STEPS),
        ("FlatWalk", SLOPE),
    ],
)
def test_the_compiled_references_equal_the_python_ones_over_a_walk(scenario_name, text):
    """The output ports (reference_kernels) against references_at (Python), at random times and segment ends,
    with random anchor offsets and lift-off errors, the swing's own or another segment's."""
    _, planner = _scenario_planner(scenario_name, text)
    context = planner.CreateDefaultContext()
    rng = np.random.default_rng(7)
    ends = [segment.t0 for segment in planner.segments] + [segment.t1 for segment in planner.segments[:-1]]
    times = np.concatenate([rng.uniform(0.0, planner.segments[-1].t0 + 1.0, 400), ends])
    ports = ["support_state", "base_references", "swing_foot_references", "load_transition"]
    swings = 0
    for t in times:
        context.SetTime(t)
        index = planner.segments.index(planner.segment_at(t))
        swings += planner.segments[index].kind == "swing"
        context.SetDiscreteState(planner._anchor, [*rng.normal(0.0, 0.01, 3), 0.0])
        lift_off = index if rng.random() < 0.7 else index - 1
        context.SetDiscreteState(planner._lift_off, [*rng.normal(0.0, 0.005, 3), lift_off])
        compiled = np.concatenate([planner.GetOutputPort(name).Eval(context) for name in ports])
        np.testing.assert_allclose(compiled, planner.references_at(context), rtol=0, atol=1e-12)
        # `references`, which the diagram splits, is the four end to end.
        np.testing.assert_array_equal(planner.GetOutputPort("references").Eval(context), compiled)
    assert swings > 100
    if planner._replanning:
        # And on replanned positions: after each touchdown, through the segments it replanned.
        context = planner.CreateDefaultContext()
        compared = 0
        for swing in _replan_on_planned_feet(planner, context):
            context.SetDiscreteState(planner._lift_off, [*rng.normal(0.0, 0.005, 3), planner._index_of[id(swing)] + 2])
            for t in np.linspace(swing.t1, swing.t1 + 2 * (swing.t1 - swing.t0), 9):
                context.SetTime(t)
                compiled = np.concatenate([planner.GetOutputPort(name).Eval(context) for name in ports])
                np.testing.assert_allclose(compiled, planner.references_at(context), rtol=0, atol=1e-12)
                compared += 1
        assert compared > 100


def test_a_turn_places_each_foot_on_the_home_stance_turned_to_the_commanded_heading():
    _, planner = _scenario_planner("TurnInPlace")
    offsets = np.array(planner.foothold_rule.offsets)
    before = planner._feet0
    for k, (after, leg) in enumerate(zip(planner.footholds, planner.swing_legs, strict=True)):
        heading = planner.foothold_rule.commanded_heading(k)
        expected = before[:, :2].mean(axis=0) + PlanarRotation(heading) @ offsets[leg]
        np.testing.assert_allclose(after[leg, :2], expected, atol=1e-12)
        before = after
    assert planner.foothold_rule.commanded_heading(len(planner.footholds) - 1) == pytest.approx(np.pi / 2, abs=1e-3)
    # The four feet turn with it, behind by what their footholds' last four steps give (each placed about the
    # centre of the stance before it): between one and two and a half steps' turn.
    turn = planner._gait.yaw_rate * (planner._gait.swing_duration + planner._gait.shift_duration)
    lag = np.pi / 2 - StanceHeading(planner.footholds[-1][:, :2], offsets)
    assert turn < lag < 2.5 * turn


def test_the_base_turns_through_each_step_with_its_rate_the_derivative_of_its_heading():
    _, planner = _scenario_planner("TurnInPlace")

    def heading(t):
        w, _, _, z = planner.base_reference_at(t)[9:13]
        return 2 * np.arctan2(z, w)

    dt = 1e-6
    for segment in planner.segments[1:-1]:
        assert heading(segment.t1 - 1e-9) == pytest.approx(segment.yaw_to, abs=1e-6)
        for t in np.linspace(segment.t0, segment.t1, 7)[1:-1]:
            reference = planner.base_reference_at(t)
            assert reference[15] == pytest.approx((heading(t + dt) - heading(t - dt)) / (2 * dt), abs=1e-6)
            assert reference[13] == reference[14] == 0.0
    assert planner.segments[-1].yaw_to == pytest.approx(np.pi / 2, abs=1e-3)


def test_a_sideways_walk_steps_along_the_headings_left():
    _, planner = _scenario_planner("SideStep")
    centres = np.array([feet[:, :2].mean(axis=0) for feet in [planner._feet0, *planner.footholds]])
    assert centres[-1, 1] - centres[0, 1] >= 0.3
    assert np.abs(centres[:, 0] - centres[0, 0]).max() < 1e-9


@pytest.mark.parametrize(
    "text, message",
    [
        (
            "{gait: {yaw_rate: 0.2}}",
            "gait.yaw_rate=0.2 is out of range; allowed: -0.1 <= gait.yaw_rate <= 0.1 (from gait.swing_duration and "
            "gait.shift_duration)",
        ),
        (
            "{gait: {speed: 0.0, steps: 0}}",
            "gait.steps=0 walks until gait.distance is covered, which gait.speed=0 and gait.lateral_speed=0 never "
            "do; allowed: gait.steps >= 1 (e.g. for turning in place)",
        ),
        (
            "{gait: {steps: -1}}",
            "gait.steps=-1 is out of range; allowed: an integer, 0 <= gait.steps <= 10000",
        ),
        (
            "{gait: {speed: 0.04, lateral_speed: 0.02}}",
            "gait.speed=0.04 with gait.lateral_speed=0.02 is out of range for gait.swing_duration=0.5 and "
            "gait.shift_duration=0.5; allowed: (speed / 0.060)^2 + (lateral_speed / 0.020)^2 <= 1 [m/s] (steps of "
            "at most 0.15 m forward and 0.05 m sideways)",
        ),
    ],
)
def test_bad_commands_are_rejected_naming_the_field(text, message):
    with pytest.raises(ValueError) as error:
        load_scenario(scenario_name="FlatWalk", scenario_text=text)
    assert str(error.value) == message


def _replan_on_planned_feet(planner, context):
    """Each touchdown's replan, with the feet measured where the plan (as built) put them."""

    def planned_feet(context):
        t = context.get_time()
        swing = max((seg for seg in planner.segments if seg.kind == "swing" and seg.t1 <= t), key=lambda s: s.t1)
        feet = swing.feet.copy()
        feet[swing.leg] = swing.foot_to
        return feet

    planner._measured_feet = planned_feet
    planner.GetInputPort("state").FixValue(context, np.zeros(37))
    for swing in [segment for segment in planner.segments if segment.kind == "swing"]:
        context.SetTime(swing.t1)
        context.SetDiscreteState(planner.EvalUniquePeriodicDiscreteUpdate(context))
        yield swing


@pytest.mark.parametrize(
    "scenario_name, text",
    [
        ("FlatWalk", "{}"),
        ("FlatWalk", "{gait: {swing_duration: 1.0, step_length: 0.125}}"),  # Fig. 4's fixed step
        ("TurnInPlace", "{}"),
        ("StemWalk", "{}"),
    ],
)
def test_replanning_on_the_feet_where_the_plan_put_them_gives_the_plan(scenario_name, text):
    # The replan's foothold rule and way-point QP are the plan's own: fed the planned feet, each touchdown gives
    # the next shift and swing as the plan built them (to the QP's tolerance); only its forecast beyond differs.
    _, planner = _scenario_planner(scenario_name, text)
    context = planner.CreateDefaultContext()
    replans = 0
    for _ in _replan_on_planned_feet(planner, context):
        rows, start = planner._positions(context)
        n = min(2, len(planner.segments) - start)
        np.testing.assert_allclose(rows[:n], planner._rows[start : start + n], rtol=0, atol=1e-6)
        replans += 1
    assert replans == len(planner.swing_legs)


def test_a_command_takes_effect_at_the_next_touchdown():
    scenario, planner = _scenario_planner("FlatWalk")
    context = planner.CreateDefaultContext()
    planner.GetInputPort("velocity_command").FixValue(context, [0.03, 0.01, 0.0])
    swings = [segment for segment in planner.segments if segment.kind == "swing"]
    replanned = _replan_on_planned_feet(planner, context)
    next(replanned)  # the first touchdown replans with the command
    following = swings[1]
    # The swing after it lands with the commanded step instead of the plan's (r_s = v T_cycle / 1.6: 0.075 m
    # forward and 0.025 m to the left against 0.125 m forward).
    context.SetTime(following.t1)
    landing = planner.GetOutputPort("swing_foot_references").Eval(context)[9 * following.leg : 9 * following.leg + 3]
    np.testing.assert_allclose(landing[:2] - following.foot_to[:2], [-0.05, 0.025], atol=1e-9)
    # Until a touchdown replans, the plan's references hold: the swing before it is the plan's own.
    fresh = planner.CreateDefaultContext()
    planner.GetInputPort("velocity_command").FixValue(fresh, [0.0, 0.02, 0.0])
    fresh.SetTime(swings[0].t1 - 0.01)
    np.testing.assert_array_equal(
        planner.GetOutputPort("swing_foot_references").Eval(fresh), planner.foot_references_at(swings[0].t1 - 0.01)
    )


def test_a_command_beyond_the_gaits_limits_is_scaled_onto_them():
    scenario, planner = _scenario_planner("FlatWalk")
    context = planner.CreateDefaultContext()
    fastest, fastest_lateral, fastest_turn = CommandLimits(scenario.gait)
    planner.GetInputPort("velocity_command").FixValue(context, [1.0, 1.0, -1.0])
    (forward, lateral, yaw_rate), problem = planner._command_in(context)
    assert np.hypot(forward / fastest, lateral / fastest_lateral) == pytest.approx(1.0)
    assert forward / lateral == pytest.approx(1.0) and yaw_rate == -fastest_turn
    assert problem == "limited"
    planner.GetInputPort("velocity_command").FixValue(context, [np.nan, 0.0, 0.0])
    command, problem = planner._command_in(context)
    np.testing.assert_array_equal(command, np.zeros(3))
    assert problem == "not_finite"
    # Unconnected: the gait's.
    command, problem = planner._command_in(planner.CreateDefaultContext())
    np.testing.assert_array_equal(command, [scenario.gait.speed, 0, 0])
    assert problem is None


@pytest.fixture(scope="module")
def flat_walk_planner():
    _, planner = _scenario_planner("FlatWalk")
    return planner


@st.composite
def _velocity_commands(draw, limits):
    """A velocity command from outside, why the planner must not take it as it is (None, `limited` or `not_finite`)
    and whether it is beyond the limits of the forward and lateral speeds: inside the gait's limits, beyond them by
    any amount up to the largest floats, or with a NaN or an infinity in it."""
    fastest, fastest_lateral, fastest_turn = map(float, limits)  # Python's floats overflow to inf quietly
    problem = draw(st.sampled_from([None, "limited", "not_finite"]))
    if problem == "not_finite":
        values = st.lists(st.floats(), min_size=3, max_size=3)
        return draw(values.filter(lambda command: not all(map(math.isfinite, command)))), problem, False
    # Inside: (forward / fastest, lateral / fastest_lateral) within a circle of radius 0.99, the yaw rate within
    # 0.99 of its limit; beyond: any finite numbers 1 % or more outside.
    radius, direction = draw(st.floats(0.0, 0.99)), draw(st.floats(-math.pi, math.pi))
    command = [radius * fastest * math.cos(direction), radius * fastest_lateral * math.sin(direction)]
    yaw_rate = draw(st.floats(-0.99, 0.99)) * fastest_turn
    planar = problem == "limited" and draw(st.booleans())
    # Any finite number, or one near the largest floats (either sign).
    finite = st.one_of(
        st.floats(allow_nan=False, allow_infinity=False),
        st.builds(math.copysign, st.floats(1e300, sys.float_info.max), st.sampled_from([-1.0, 1.0])),
    )
    if planar:
        command = draw(
            st.tuples(finite, finite).filter(lambda c: math.hypot(c[0] / fastest, c[1] / fastest_lateral) > 1.01)
        )
    elif problem == "limited":
        yaw_rate = draw(finite.filter(lambda rate: abs(rate) > 1.01 * fastest_turn))
    return [*command, yaw_rate], problem, planar


@pytest.fixture(scope="module")
def command_context(flat_walk_planner):
    return flat_walk_planner.CreateDefaultContext()


@settings(max_examples=100)
@given(data=st.data())
def test_a_velocity_command_beyond_the_limits_is_scaled_onto_them_in_its_direction(
    flat_walk_planner, command_context, data
):
    planner, context = flat_walk_planner, command_context
    limits = CommandLimits(planner._gait)
    command, problem, planar = data.draw(_velocity_commands(limits).filter(lambda c: c[1] != "not_finite"))
    planner.GetInputPort("velocity_command").FixValue(context, command)
    taken, taken_problem = planner._command_in(context)
    assert taken_problem == problem
    forward, lateral = taken[:2] / limits[:2]
    if planar:
        np.testing.assert_allclose(math.hypot(forward, lateral), 1.0, rtol=1e-12)
        direction = np.array(command[:2]) / max(map(abs, command[:2]))
        assert (taken[:2] * direction >= 0.0).all(), (command, taken)
        np.testing.assert_allclose(taken[0] * direction[1], taken[1] * direction[0], rtol=0, atol=1e-15)
    else:
        np.testing.assert_array_equal(taken[:2], command[:2])
    assert abs(taken[2]) <= limits[2]


def test_a_command_near_the_largest_floats_is_scaled_onto_the_limits_not_to_zero(flat_walk_planner):
    # Its scale on the ellipse overflowed to inf, and the command became zero (found by the test above).
    planner = flat_walk_planner
    fastest, fastest_lateral, _ = CommandLimits(planner._gait)
    context = planner.CreateDefaultContext()
    planner.GetInputPort("velocity_command").FixValue(context, [0.0, 3.5953862697246325e306, 0.0])
    command, problem = planner._command_in(context)
    np.testing.assert_array_equal(command, [0.0, fastest_lateral, 0.0])
    assert problem == "limited"
    # Diagonally backwards: where the diagonal meets the ellipse (f / fastest)^2 + (l / fastest_lateral)^2 = 1.
    planner.GetInputPort("velocity_command").FixValue(context, [-1e308, -1e308, 0.0])
    command, _ = planner._command_in(context)
    diagonal = fastest * fastest_lateral / math.hypot(fastest, fastest_lateral)
    np.testing.assert_allclose(command[:2], [-diagonal, -diagonal], rtol=1e-12)


@settings(max_examples=40)
@given(data=st.data())
def test_a_velocity_command_of_nan_or_huge_values_replans_finite_references_and_is_counted(flat_walk_planner, data):
    planner = flat_walk_planner
    command, problem, _ = data.draw(_velocity_commands(CommandLimits(planner._gait)), label="command")
    context = planner.CreateDefaultContext()
    planner.GetInputPort("velocity_command").FixValue(context, command)
    next(_replan_on_planned_feet(planner, context))  # the first touchdown replans with the command
    statistics = planner.ReplanStatistics(context)
    assert statistics["replan_command_not_finite"] == (problem == "not_finite")
    assert statistics["replan_command_limited"] == (problem == "limited")
    rows, _ = planner._positions(context)
    assert np.isfinite(rows).all()
    if problem == "not_finite":  # taken as zero: the walk steps in place
        stepping = planner.CreateDefaultContext()
        planner.GetInputPort("velocity_command").FixValue(stepping, [0.0, 0.0, 0.0])
        next(_replan_on_planned_feet(planner, stepping))
        np.testing.assert_array_equal(rows, planner._positions(stepping)[0])
    for t in np.linspace(context.get_time(), planner.duration(), 7):
        context.SetTime(t)
        assert np.isfinite(planner.GetOutputPort("references").Eval(context)).all(), t


@pytest.mark.parametrize("name", ["FlatWalk", "RoughWalk"])
def test_a_replan_that_finds_no_way_points_keeps_the_forecast_with_the_base_reference_continuous(name):
    # The first touchdown replans from feet measured 3 cm off their footholds, so that the window's positions are
    # no longer the plan's as built. At the second the feet are measured in a stance too narrow for the support
    # margin (a 2 cm square): no way-point fits the shrunk triangles, so the footholds the first replan forecast
    # are kept, the plan as built after them, and the run's count says so. The base reference goes on from where
    # the base is at the touchdown, without a jump (the forecast and the plan as built after it were laid out
    # from other way-points: taken as they were, the reference jumped where they met), moving only in the shifts.
    # On flat ground the way-points are tried without the ZMP bounds too (counted); elsewhere there are none.
    from hosc.planning import reference_kernels as rk

    scenario, planner = _scenario_planner(name)
    context = planner.CreateDefaultContext()
    first, second = [segment for segment in planner.segments if segment.kind == "swing"][:2]
    planner.GetInputPort("state").FixValue(context, np.zeros(37))
    displaced = first.feet.copy()
    displaced[first.leg] = first.foot_to
    displaced[:, :2] += [0.03, 0.0]
    planner._measured_feet = lambda context: displaced
    context.SetTime(first.t1)
    context.SetDiscreteState(planner.EvalUniquePeriodicDiscreteUpdate(context))
    rows_before, start_before = planner._positions(context)
    rows_before = rows_before.copy()
    assert not np.allclose(rows_before, planner._rows[start_before : start_before + len(rows_before)])

    context.SetTime(second.t1)
    reference_before = planner.GetOutputPort("base_references").Eval(context).copy()
    huddled = np.array([[0.01, 0.01, 0.015], [0.01, -0.01, 0.015], [-0.01, 0.01, 0.015], [-0.01, -0.01, 0.015]])
    planner._measured_feet = lambda context: huddled
    context.SetDiscreteState(planner.EvalUniquePeriodicDiscreteUpdate(context))
    rows, start = planner._positions(context)
    index = planner._index_of[id(second)] + 1
    assert start == index
    assert planner.ReplanStatistics(context) == {
        "replan_zmp_relaxed": 1 if name == "FlatWalk" else 0,
        "replan_infeasible": 1,
        "replan_friction_relaxed": 0,
        "replan_horizon_relaxed": 0,
        "replan_intersection_relaxed": 0,
        "replan_torque_unmapped": 0,
        "replan_command_not_finite": 0,
        "replan_command_limited": 0,
    }
    # The footholds and swings: the first replan's forecast, then the plan's as built.
    feet = slice(rk.ROW_SWING_HEIGHT, None)
    kept = len(rows_before) - (index - start_before)
    np.testing.assert_array_equal(rows[:kept, feet], rows_before[index - start_before :, feet])
    np.testing.assert_array_equal(rows[kept:, feet], planner._rows[start + kept : start + len(rows), feet])
    # The base: continuous at the touchdown and at every segment boundary of the window; still in the swings.
    np.testing.assert_allclose(planner.GetOutputPort("base_references").Eval(context), reference_before, atol=1e-12)
    for r in range(1, len(rows)):
        boundary = planner.segments[index + r].t0
        context.SetTime(boundary - 1e-9)
        before = planner.GetOutputPort("base_references").Eval(context)[:3].copy()
        context.SetTime(boundary)
        np.testing.assert_allclose(planner.GetOutputPort("base_references").Eval(context)[:3], before, atol=1e-6)
        if planner.segments[index + r].kind == "swing":
            base_from = rows[r, rk.ROW_BASE_FROM : rk.ROW_BASE_FROM + 3]
            np.testing.assert_array_equal(base_from, rows[r, rk.ROW_BASE_TO : rk.ROW_BASE_TO + 3])


@pytest.mark.parametrize("kind", ["steps", "rough"])
def test_footholds_keep_clear_of_the_terrains_edges_and_rest_on_it(kind):
    terrain = Terrain(TerrainConfig(kind=kind))
    feet = np.array([terrain.sphere_resting_point(x, y, 0.015)[0] for x, y in NOMINAL])

    def planner(margin):
        gait = GaitConfig(distance=2.0, edge_margin=margin, step_height=0.08)
        return FootstepPlanner(
            config=gait, base_position=np.array([0.0, 0.0, 0.345]), foot_positions=feet, terrain=terrain
        )

    clear, free = planner(0.04), planner(0.0)
    footholds = np.array([f[leg] for f, leg in zip(clear.footholds, clear.swing_legs, strict=True)])
    ok = terrain.clear_of_edges(footholds[:, :2], 0.04)
    assert ok.sum() == len(footholds) - clear.edge_footholds
    assert clear.edge_footholds <= 0.1 * len(footholds)
    assert clear.edge_moved_footholds > 0
    for foothold in footholds:
        # Each foot rests on the terrain: its sphere touches it and does not sink into it.
        assert terrain.signed_distance(foothold) == pytest.approx(0.015, abs=1e-9)
    # Without the margin the rule's footholds land on edges.
    loose = np.array([f[leg] for f, leg in zip(free.footholds, free.swing_legs, strict=True)])
    assert not terrain.clear_of_edges(loose[:, :2], 0.04).all()
    assert free.edge_moved_footholds == 0


def _attitude(quaternion):
    from pydrake.common.eigen_geometry import Quaternion
    from pydrake.math import RollPitchYaw

    rpy = RollPitchYaw(Quaternion(quaternion / np.linalg.norm(quaternion)))
    return rpy.roll_angle(), rpy.pitch_angle(), rpy.yaw_angle()


def test_on_a_ramp_the_base_lies_parallel_to_it_with_its_hips_at_the_level_height_over_the_feet(monkeypatch):
    # 10 degrees up a ramp 2 m long: once all four feet are on it, the base pitches by the ramp's inclination
    # (nose up), does not roll, and its hips stand as high over the feet, on average, as standing level (with
    # the reach limit out of the way: test_the_base_keeps_every_foot_within_reach_of_its_hip checks it).
    import hosc.planning.footholds as footholds
    from hosc.model.leg_kinematics import hip_position_in_base
    from hosc.model.starleth import FOOT_RADIUS

    monkeypatch.setattr(footholds, "BASE_REACH", 1.0)
    _, planner = _scenario_planner(
        "FlatWalk", "{terrain: {kind: slope, slope_deg: 10, start: 0.4, ramp_length: 2.0}, gait: {distance: 1.2}}"
    )
    level = planner.foothold_rule.base_height
    on_ramp = 0
    for segment in planner.segments:
        if segment.kind != "swing" or segment.feet[:, 0].min() < 0.4 + 0.05:
            continue
        on_ramp += 1
        assert segment.pitch_to == pytest.approx(-np.radians(10.0), abs=1e-9)
        assert segment.roll_to == pytest.approx(0.0, abs=1e-9)
        roll, pitch, yaw = _attitude(planner.base_reference_at(0.5 * (segment.t0 + segment.t1))[9:13])
        assert (roll, pitch, yaw) == pytest.approx((0.0, -np.radians(10.0), 0.0), abs=1e-9)
        hips_z = [segment.base_from[2] + np.sin(np.radians(10.0)) * hip_position_in_base(leg)[0] for leg in LEGS]
        contacts_z = [planner._terrain.sphere_resting_point(f[0], f[1], FOOT_RADIUS)[1][2] for f in segment.feet]
        assert np.mean(np.subtract(hips_z, contacts_z)) == pytest.approx(level, abs=1e-9)
    assert on_ramp >= 4


def test_the_bases_angular_velocity_and_acceleration_are_the_derivatives_of_its_attitude():
    # On the steps the base yaws not, but pitches and rolls through the shifts: w from the quaternion's
    # derivative (w = 2 q' q*, in the world) and the derivative of w, by central differences.
    _, planner = _scenario_planner("FlatWalk", STEPS)
    dt = 1e-6
    tilted = 0
    for segment in planner.segments[1:-1]:
        if segment.kind != "shift" or abs(segment.pitch_to - segment.pitch_from) + abs(segment.roll_to) < 1e-3:
            continue
        tilted += 1
        for t in np.linspace(segment.t0, segment.t1, 5)[1:-1]:
            q = planner.base_reference_at(t)[9:13]
            q_dot = (planner.base_reference_at(t + dt)[9:13] - planner.base_reference_at(t - dt)[9:13]) / (2 * dt)
            w, x, y, z = q
            conjugate = np.array([w, -x, -y, -z])
            a, b = q_dot, conjugate  # 2 q' q*: its vector part
            product = np.array(
                [
                    a[0] * b[1] + a[1] * b[0] + a[2] * b[3] - a[3] * b[2],
                    a[0] * b[2] - a[1] * b[3] + a[2] * b[0] + a[3] * b[1],
                    a[0] * b[3] + a[1] * b[2] - a[2] * b[1] + a[3] * b[0],
                ]
            )
            reference = planner.base_reference_at(t)
            np.testing.assert_allclose(reference[13:16], 2 * product, atol=1e-6)
            w_dot = (planner.base_reference_at(t + dt)[13:16] - planner.base_reference_at(t - dt)[13:16]) / (2 * dt)
            np.testing.assert_allclose(reference[16:19], w_dot, atol=1e-5)
    assert tilted >= 4


def test_a_foothold_down_a_step_lies_ahead_of_the_foot_within_reach_of_the_lowered_base():
    """A front foot at the edge of a tread, the base still at the height of the stance on the landing behind: its
    next foothold is a step ahead on the lower ground, within reach of its hip where the base will be as it lands
    (the base's present height would put the lower ground out of reach, and shortening the step towards the
    stance's centroid pulled the foothold under the belly: (1.40, 0.00) in the case below)."""
    _, planner = _scenario_planner(
        "FlatWalk", "{terrain: {kind: steps, start: 0.5, step_rise: 0.06, step_tread: 0.3, step_count: 2}}"
    )
    # LF and RF on the lower tread (top 0.06 m, 4 cm short of its edge at 1.6 m), LH and RH on the landing (0.12 m).
    feet = np.array([[1.558, 0.152, 0.075], [1.564, -0.160, 0.075], [1.200, 0.200, 0.135], [1.238, -0.185, 0.135]])
    rf = LEGS.index("RF")
    step = planner.foothold_rule.step_vector(0.0)
    foothold = planner.foothold_rule.next_foothold(feet, rf, 0.435, 0.0, count=False)
    assert foothold[0] >= feet[rf, 0] + step[0]
    assert abs(foothold[1] - feet[rf, 1]) <= 0.05
    assert planner._terrain.signed_distance(foothold) == pytest.approx(0.015, abs=1e-9)
    assert foothold[2] == pytest.approx(0.015, abs=1e-9)  # on the ground past the last step
    hip = planner.foothold_rule.swing_pose(feet, rf, foothold, 0.0, feet[:, :2].mean(axis=0) + 0.4 * step)[3][rf]
    assert np.linalg.norm(foothold - hip) <= MAX_REACH


def test_swings_over_the_steps_clear_them_and_the_plain_profile_would_not():
    # Every swing of the plan, sampled finely: the foot's sphere stays off the terrain (its centre at least a
    # radius from it), though the gait's own clearance alone (the same profile with step_height) would put it
    # into a riser; on flat ground each swing keeps the gait's step_height.
    from hosc.model.starleth import FOOT_RADIUS

    _, planner = _scenario_planner("FlatWalk", STEPS)
    terrain, gait = planner._terrain, planner._gait
    raised, plain_hits = 0, 0
    for segment in planner.segments:
        if segment.kind != "swing":
            continue
        raised += segment.swing_height > gait.step_height
        for t in np.linspace(0.0, gait.swing_duration, 201):
            args = (t, gait.swing_duration, segment.foot_from, segment.foot_to)
            p, _, _ = SwingTrajectory(*args, segment.swing_height, gait.touchdown_depth)
            distance = terrain.signed_distance(p)
            # At touchdown the foot ends touchdown_depth into the ground, by design.
            assert distance >= FOOT_RADIUS - gait.touchdown_depth - 1e-9
            if 0.05 < t / gait.swing_duration < 0.95:
                assert distance >= FOOT_RADIUS
            plain, _, _ = SwingTrajectory(*args, gait.step_height, gait.touchdown_depth)
            plain_hits += terrain.signed_distance(plain) < FOOT_RADIUS - gait.touchdown_depth - 1e-9
    assert raised >= 4 and plain_hits > 0
    assert planner.capped_swing_heights == 0
    # A replan's feet have sunk a little into the ground under load: that alone raises no swing.
    sunk = np.array([0.0, 0.0, 0.0005])
    for segment in planner.segments:
        if segment.kind == "swing" and segment.swing_height == gait.step_height:
            height = planner.foothold_rule.swing_height(segment.foot_from - sunk, segment.foot_to - sunk, count=False)
            assert height == gait.step_height
    _, flat = _scenario_planner("FlatWalk")
    assert {segment.swing_height for segment in flat.segments if segment.kind == "swing"} == {gait.step_height}


@pytest.mark.parametrize("text", [STEPS, SLOPE, "{terrain: {kind: rough}}"])
def test_the_base_keeps_every_foot_within_reach_of_its_hip(text):
    # Through every swing: the four feet at rest and the swing's landing within BASE_REACH of their hips, with
    # the base where the plan puts it, turned by its heading, pitch and roll.
    from pydrake.math import RollPitchYaw

    from hosc.model.leg_kinematics import hip_position_in_base
    from hosc.planning.footholds import BASE_REACH

    _, planner = _scenario_planner("FlatWalk", text)
    tilted = 0
    for segment in planner.segments:
        if segment.kind != "swing":
            continue
        R = RollPitchYaw(segment.roll_to, segment.pitch_to, segment.yaw_to).ToRotationMatrix().matrix()
        tilted += abs(segment.pitch_to) + abs(segment.roll_to) > 0.02
        for leg, foot in [*enumerate(segment.feet), (segment.leg, segment.foot_to)]:
            hip = segment.base_from + R @ hip_position_in_base(LEGS[leg])
            assert np.linalg.norm(foot - hip) <= BASE_REACH + 1e-9
    assert tilted >= 4


def test_a_foothold_moved_off_an_edge_widens_the_support():
    # Of the spots clear of the edges at the least distance from the rule's foothold, the one furthest from the
    # other feet: a foothold moved inward would narrow the next support triangles.
    from hosc.planning.footholds import MAX_REACH

    terrain = Terrain(TerrainConfig(kind="rough"))
    feet = np.array([terrain.sphere_resting_point(x, y, 0.015)[0] for x, y in NOMINAL])
    planner = FootstepPlanner(
        config=GaitConfig(distance=0.3), base_position=np.array([0.0, 0.0, 0.345]), foot_positions=feet, terrain=terrain
    )
    others = np.array([0.9, 0.0])
    checked = 0
    for x in np.arange(0.7, 1.9, 0.037):
        centre = terrain.sphere_resting_point(x, -0.19, 0.015)[0]
        if terrain.clear_of_edges(centre[:2], 0.04)[0]:
            continue
        hip = np.array([x, -0.12, 0.345])
        moved = planner.foothold_rule.clear_of_edges(centre, hip, False, away_from=others)
        if np.allclose(moved, centre):
            continue  # no spot within reach
        assert terrain.clear_of_edges(moved[:2], 0.04)[0]
        radius = np.linalg.norm(moved[:2] - centre[:2])
        angles = np.linspace(0.0, 2 * np.pi, 180, endpoint=False)
        ring = centre[:2] + radius * np.column_stack([np.cos(angles), np.sin(angles)])
        spots = [terrain.sphere_resting_point(*p, 0.015)[0] for p in ring[terrain.clear_of_edges(ring, 0.04)]]
        spots = [s for s in spots if np.linalg.norm(s - hip) <= MAX_REACH]
        furthest = max(np.linalg.norm(s[:2] - others) for s in spots)
        # Within the search circle's spacing (1 cm between its points).
        assert np.linalg.norm(moved[:2] - others) >= furthest - 0.01
        checked += 1
    assert checked >= 5


def _stance_friction_needed(planner, torque_share: float) -> np.ndarray:
    """For each swing of the plan, the least friction coefficient at which some quasi-static distribution of
    its three feet's reactions holds the robot with the CoG above the way-point, every stance joint within
    torque_share of its limit (tau_i = -J_i^T f_i, the legs' Jacobians in the planned pose): by bisection over
    linear programs (scipy's HiGHS), each foot's cone as a 32-face inscribed pyramid."""
    import scipy.optimize
    from pydrake.math import RollPitchYaw

    from hosc.forces.contact_forces import ContactFrames
    from hosc.model.leg_kinematics import feet_positions_and_jacobians_in_base, leg_inverse_kinematics
    from hosc.model.robot_model import RobotModel

    model = RobotModel()
    weight, limits = GRAVITY * model.total_mass(), model.effort_limit.reshape(4, 3)
    faces = 32
    angles = 2 * np.pi * np.arange(faces) / faces
    figures = []
    for swing in (segment for segment in planner.segments if segment.kind == "swing"):
        feet = np.asarray(swing.feet).reshape(4, 3)
        legs = [i for i in range(4) if i != swing.leg]
        contacts, normals = (
            np.array(v) for v in zip(*(planner._terrain.closest_point(c) for c in feet[legs]), strict=True)
        )
        base = np.asarray(swing.base_from)
        R = RollPitchYaw(swing.roll_from, swing.pitch_from, swing.yaw_from).ToRotationMatrix().matrix()
        q = np.array([leg_inverse_kinematics(LEGS[i], R.T @ (feet[i] - base)) for i in range(4)])
        _, jacobians = feet_positions_and_jacobians_in_base(q.ravel())
        E = np.zeros((6, 9))
        for k, p in enumerate(contacts):
            E[0:3, 3 * k : 3 * k + 3] = np.eye(3)
            E[3:6, 3 * k : 3 * k + 3] = [[0.0, -p[2], p[1]], [p[2], 0.0, -p[0]], [-p[1], p[0], 0.0]]
        e = np.array([0.0, 0.0, 1.0, base[1], -base[0], 0.0])

        def holds(mu, contacts=contacts, normals=normals, legs=legs, jacobians=jacobians, R=R, E=E, e=e):
            rows, bounds = [], []
            for k, frame in enumerate(ContactFrames(normals)):
                t1, t2, n = frame.T
                torque = -weight * (R @ jacobians[legs[k]]).T
                pairs = [(np.cos(a) * t1 + np.sin(a) * t2 - mu * np.cos(np.pi / faces) * n, 0.0) for a in angles]
                pairs.append((-n, 0.0))
                pairs += [(s * torque[j], torque_share * limits[legs[k], j]) for j in range(3) for s in (1, -1)]
                for row, bound in pairs:
                    full = np.zeros(9)
                    full[3 * k : 3 * k + 3] = row
                    rows.append(full)
                    bounds.append(bound)
            result = scipy.optimize.linprog(
                np.zeros(9), A_ub=rows, b_ub=bounds, A_eq=E, b_eq=e, bounds=[(None, None)] * 9, method="highs"
            )
            return result.status == 0

        low, high = 0.0, 3.0
        if not holds(high):
            figures.append(np.inf)
            continue
        for _ in range(20):
            middle = (low + high) / 2
            low, high = (low, middle) if holds(middle) else (middle, high)
        figures.append(high)
    return np.array(figures)


def test_a_stance_bound_keeps_each_way_point_where_its_stance_can_stand_within_friction_and_torque():
    thin = "{terrain: {stem_radius: 0.244, friction: 0.65}"
    _, free = _scenario_planner("StemWalk", thin + ", gait: {stance_friction: 0.0, stance_torque_ratio: 0.0}}")
    bound = 0.45
    # Planned without the bound, some stances on this thin stem need more friction than that, whatever the
    # distribution of their reactions within the joints' torque limits.
    assert np.max(_stance_friction_needed(free, 1.0)) > bound + 0.05
    _, planner = _scenario_planner(
        "StemWalk", thin + f", gait: {{stance_friction: {bound}, stance_torque_ratio: 0.9}}}}"
    )
    assert planner.friction_relaxed_steps == 0
    assert len(planner.waypoints) == len(free.waypoints)
    # With it, every stance can stand within the bound at the joints' full limits: the planner keeps 10 % of
    # the torque for the linearization of the legs' Jacobians, and its 8-face pyramid lies inside the cone.
    assert np.all(_stance_friction_needed(planner, 1.0) <= bound)


def test_the_stance_bounds_friction_pyramids_lie_inside_the_cone():
    from hosc.forces.contact_forces import ContactFrames
    from hosc.planning.base_motion import PYRAMID_FACES, StanceSupport

    terrain = Terrain(TerrainConfig(kind="stem", friction=0.7, stem_radius=0.27))
    centres = [terrain.sphere_resting_point(x, y, 0.03)[0] for x, y in ((0.25, 0.1), (-0.25, 0.12), (0.25, -0.11))]
    contacts, normals = (np.array(v) for v in zip(*(terrain.closest_point(c) for c in centres), strict=True))
    mu, least = 0.6, 0.05
    _, _, A, a = StanceSupport(contacts, normals, mu, least, None).Rows()
    frames = ContactFrames(normals)
    rng = np.random.default_rng(5)
    kept = 0
    for _ in range(5000):
        # Each foot's force: a normal part and a tangential one up to 1.2 mu times it, in a random direction.
        normal = rng.uniform(0.0, 1.0, 3)
        ratio = rng.uniform(0.0, 1.2 * mu, 3)
        angle = rng.uniform(0.0, 2 * np.pi, 3)
        g = np.column_stack([ratio * normal * np.cos(angle), ratio * normal * np.sin(angle), normal])
        f = np.einsum("cij,cj->ci", frames, g).ravel()
        inside = bool(np.all(A @ f <= a + 1e-12))
        kept += inside
        if inside:  # inside the cone and pressing enough
            assert np.all(normal >= least - 1e-12) and np.all(ratio <= mu + 1e-12)
        else:  # not cut off within cos(pi / 8) of the cone
            assert np.any(normal < least) or np.any(ratio > mu * np.cos(np.pi / PYRAMID_FACES))
    assert 500 < kept < 4500  # both sides of the boundary were sampled


def test_a_stance_no_way_point_can_hold_is_planned_without_the_bound_and_counted():
    # Three feet cannot each press with 100 N under a robot of 23 kg: no stance holds it, every step is planned
    # without it and counted, and the walk is the one planned without the bound.
    _, free = _scenario_planner("FlatWalk")
    _, planner = _scenario_planner("FlatWalk", "{gait: {stance_friction: 0.8, stance_min_normal_force: 100.0}}")
    assert planner._robot_weight < 300.0
    assert planner.friction_relaxed_steps == len(planner.waypoints) > 0
    np.testing.assert_allclose(np.array(planner.waypoints), np.array(free.waypoints), atol=1e-9)


# A ZMP margin [m] no shift of FlatWalk's plan keeps (measured: at 0.08 every step keeps its ZMP bounds, at 0.1
# none does; its triangles' incircles have radii of 0.12 m, the ZMP overshooting the way-points).
ZMP_MARGIN_NO_SHIFT_KEEPS = 0.1


def _least_normal_force_share(planner) -> np.ndarray:
    """For each swing of a flat-ground plan, the least share of the weight one of its three stance feet carries
    with the CoG above the way-point: on flat ground the three normal forces are fixed by the force and moment
    balance alone, the CoG's barycentric coordinates in the triangle of the feet."""
    shares = []
    for swing in (segment for segment in planner.segments if segment.kind == "swing"):
        triangle = np.delete(np.asarray(swing.feet)[:, :2], swing.leg, axis=0)
        A = np.vstack([triangle.T, np.ones(3)])
        shares.append(np.min(np.linalg.solve(A, [*np.asarray(swing.base_from)[:2], 1.0])))
    return np.array(shares)


def test_a_zmp_bound_no_way_point_meets_is_shed_before_the_stance_bounds():
    # A ZMP margin no shift can keep on flat ground, with a stance bound that binds: the ZMP bounds are what
    # fails, so the steps are counted as ZMP-relaxed and the stance bounds stay.
    margin = f"{{gait: {{zmp_margin: {ZMP_MARGIN_NO_SHIFT_KEEPS}"
    _, kept = _scenario_planner("FlatWalk", "{gait: {zmp_margin: 0.08}}")
    assert kept.zmp_relaxed_steps == 0
    _, free = _scenario_planner("FlatWalk", margin + "}}")
    assert free.zmp_relaxed_steps == len(free.waypoints) > 0
    newtons = 45.0  # on each of the three stance feet, a fifth of the weight
    least = newtons / free._robot_weight
    assert np.min(_least_normal_force_share(free)) < least - 0.02  # the bound binds
    _, planner = _scenario_planner(
        "FlatWalk", margin + f", stance_friction: 0.8, stance_min_normal_force: {newtons}}}}}"
    )
    assert planner.friction_relaxed_steps == 0
    assert planner.zmp_relaxed_steps == len(planner.waypoints) == len(free.waypoints)
    assert np.all(_least_normal_force_share(planner) >= least - 1e-6)


def _refusing(original, refuse, flags):
    """WaypointPlanner._program that finds no way-points where refuse(supports, the intersection rule
    binds the first way-point); appends that flag of every bounded program to `flags`."""

    def program(self, previous, triangles, *args, supports=None, intersection=True, **kwargs):
        if supports is not None:
            binds = intersection and len(triangles) > 1 and self.gait.waypoint_rule == "intersection"
            flags.append(binds)
            if refuse(supports, binds):
                return None, False
        return original(self, previous, triangles, *args, supports=supports, intersection=intersection, **kwargs)

    return program


@pytest.mark.parametrize("sheds", ["horizon", "intersection", "own_triangle"])
def test_each_stance_bound_the_way_point_qp_sheds_is_counted(monkeypatch, sheds):
    original = WaypointPlanner._program
    rule = "own_triangle" if sheds == "own_triangle" else "intersection"
    gait = GaitConfig(distance=1.5, stance_friction=0.8, waypoint_rule=rule)
    bounded = _planner(NOMINAL, gait)
    assert bounded.horizon_relaxed_steps == bounded.intersection_relaxed_steps == 0
    if sheds == "horizon":
        # No way-points with a later stance of the horizon bounded: only the step taken now is.
        refuse = lambda supports, binds: any(s is not None for s in supports[1:])  # noqa: E731
    elif sheds == "intersection":
        # ... nor with the first stance bounded inside the next swing's triangle.
        refuse = lambda supports, binds: binds  # noqa: E731
    else:
        # No bounded way-point at all.
        refuse = lambda supports, binds: True  # noqa: E731
    flags = []
    monkeypatch.setattr(WaypointPlanner, "_program", _refusing(original, refuse, flags))
    planner = _planner(NOMINAL, gait)
    steps = len(planner.waypoints)
    if sheds == "own_triangle":
        # Without the intersection rule there is none to drop: every step counted as unbounded, after the
        # horizon's bounds and the first stance's, with the ZMP bounds and without (four programs a step, two for
        # the last).
        assert planner.friction_relaxed_steps == steps > 0
        assert planner.horizon_relaxed_steps == planner.intersection_relaxed_steps == 0
        assert len(flags) == 4 * steps - 2 and not any(flags)
        return
    # The last step's horizon is that step alone, with no next triangle: it sheds nothing.
    assert planner.horizon_relaxed_steps == steps - 1
    assert planner.intersection_relaxed_steps == (steps - 1 if sheds == "intersection" else 0)
    assert planner.friction_relaxed_steps == planner.zmp_relaxed_steps == 0


def test_a_stance_whose_feet_the_torque_map_cannot_reach_keeps_its_friction_bound_and_is_counted(monkeypatch):
    thin = "{terrain: {stem_radius: 0.244, friction: 0.65}, gait: {stance_friction: 0.45, stance_torque_ratio: "
    _, friction_only = _scenario_planner("StemWalk", thin + "0.0}}")
    monkeypatch.setattr(WaypointPlanner, "stance_torque_maps", lambda self, *args: None)
    _, planner = _scenario_planner("StemWalk", thin + "0.9}}")
    assert planner.torque_unmapped_steps == len(planner.waypoints) > 0
    assert planner.friction_relaxed_steps == 0
    np.testing.assert_allclose(np.array(planner.waypoints), np.array(friction_only.waypoints), atol=1e-9)


def _recorded_waypoint_calls(monkeypatch, text):
    """The StemWalk planner of `text` and the arguments of its way-point QPs as it was built."""
    calls = []
    original = WaypointPlanner.waypoints

    def recorded(self, *args, **kwargs):
        calls.append((args, kwargs))
        return original(self, *args, **kwargs)

    monkeypatch.setattr(WaypointPlanner, "waypoints", recorded)
    _, planner = _scenario_planner("StemWalk", text)
    monkeypatch.undo()
    return planner, calls


THIN_BOUNDED_STEM = (
    "{terrain: {stem_radius: 0.244, friction: 0.65}, gait: {stance_friction: 0.45, stance_torque_ratio: 0.9}}"
)


def _reachable_only(real, *places):
    """A torque map that finds the feet out of reach except where the base stands at one of `places` or above
    the stance feet's centroid (with "centroid" among them)."""

    def torque_maps(feet, leg, landing, heading, stance_legs, base_xy):
        spots = [feet[stance_legs, :2].mean(axis=0) if isinstance(p, str) else p for p in places]
        if any(np.array_equal(base_xy, spot) for spot in spots):
            return real(feet, leg, landing, heading, stance_legs, base_xy)
        return None

    return torque_maps


def test_the_relinearized_torque_bounds_keep_the_first_map_where_the_second_has_none(monkeypatch):
    planner, calls = _recorded_waypoint_calls(monkeypatch, THIN_BOUNDED_STEM)
    real = planner.waypoint_planner.stance_torque_maps
    solutions = {}
    for where in ("first", "second"):
        found = []
        for args, kwargs in calls[:4]:
            previous = np.asarray(args[0])
            if where == "first":
                # Both linearizations where the base is when the QP is set up: the first one's solution.
                planner.waypoint_planner.stance_torque_maps = lambda *a, previous=previous: real(*a[:-1], previous)
            else:
                # The second linearization finds every foot out of reach (also from above the centroid, which
                # only the first linearization falls back to): it keeps the first's bounds.
                planner.waypoint_planner.stance_torque_maps = _reachable_only(real, previous)
            found.append(planner.waypoint_planner.waypoints(*args, **kwargs)[0])
        solutions[where] = np.array(found)
    assert planner.torque_unmapped_steps == 0
    np.testing.assert_allclose(solutions["second"], solutions["first"], atol=1e-9)
    # The torque bounds bind: with the torque maps dropped instead, the way-points differ.
    planner.waypoint_planner.stance_torque_maps = lambda *a: None
    dropped = np.array([planner.waypoint_planner.waypoints(*args, **kwargs)[0] for args, kwargs in calls[:4]])
    assert np.max(np.abs(dropped - solutions["first"])) > 1e-3
    # Only the first linearization falls back to the stance feet's centroid: the second, where the solution
    # puts the base, keeps the first's instead.
    planner.waypoint_planner.stance_torque_maps = real
    seen = []
    original = planner.waypoint_planner.stance_support
    planner.waypoint_planner.stance_support = lambda *a, centroid=True: (
        seen.append((np.array(a[-1]), centroid)) or original(*a, centroid=centroid)
    )
    for args, kwargs in calls[:4]:
        seen.clear()
        planner.waypoint_planner.waypoints(*args, **kwargs)
        previous = np.asarray(args[0])
        assert seen and all(centroid == np.array_equal(at, previous) for at, centroid in seen)
    feet, leg, landing, heading = calls[0][1]["stances"][0]
    planner.waypoint_planner.stance_torque_maps = _reachable_only(real, "centroid")
    assert original(feet, leg, landing, heading, calls[0][0][0]).torques is not None
    assert original(feet, leg, landing, heading, calls[0][0][0], centroid=False).torques is None


def test_a_stance_out_of_reach_from_the_base_is_linearized_above_its_feet_centroid(monkeypatch):
    planner, calls = _recorded_waypoint_calls(monkeypatch, THIN_BOUNDED_STEM)
    real = planner.waypoint_planner.stance_torque_maps
    planner.waypoint_planner.stance_torque_maps = lambda *a: None
    dropped = np.array([planner.waypoint_planner.waypoints(*args, **kwargs)[0] for args, kwargs in calls[:4]])
    assert planner.torque_unmapped_steps == 4
    planner.waypoint_planner.torque_unmapped_steps = 0
    found = []
    for args, kwargs in calls[:4]:
        # Out of reach where the base is (args[0]), reachable above the centroid and wherever else.
        previous = np.asarray(args[0])
        planner.waypoint_planner.stance_torque_maps = lambda *a, previous=previous: (
            None if np.array_equal(a[-1], previous) else real(*a)
        )
        found.append(planner.waypoint_planner.waypoints(*args, **kwargs)[0])
    assert planner.torque_unmapped_steps == 0
    # Bounded by the torques: not the way-points planned without them.
    assert np.max(np.abs(np.array(found) - dropped)) > 1e-3


@pytest.mark.parametrize("name", ["StemWalk", "SlopeWalk", "TurnInPlace"])
def test_the_stance_torque_map_is_drakes_static_joint_torque_for_the_reactions(name):
    # tau = -J^T f for a reaction f on a foot standing still, from Drake's inverse dynamics (which leaves out
    # gravity and the other force elements): the sign, the base's attitude and the joints' order.
    from pydrake.math import RollPitchYaw
    from pydrake.multibody.math import SpatialForce
    from pydrake.multibody.tree import MultibodyForces

    from hosc.model.leg_kinematics import leg_inverse_kinematics
    from hosc.model.naming import FEET
    from hosc.model.robot_model import RobotModel

    _, planner = _scenario_planner(name)
    model = RobotModel()
    plant, context = model.plant, model.context
    rng = np.random.default_rng(3)
    checked, attitudes = 0, []
    swings = [segment for segment in planner.segments if segment.kind == "swing"]
    for swing in swings[:: max(1, len(swings) // 6)][:6]:
        feet, leg = np.asarray(swing.feet), swing.leg
        base_xy = np.asarray(swing.base_from)[:2]
        T, _ = planner.waypoint_planner.stance_torque_maps(
            feet, leg, swing.foot_to, swing.yaw_from, [i for i in range(4) if i != leg], base_xy
        )
        pitch, roll, height = planner.foothold_rule.stance_attitude(feet, leg, swing.foot_to, swing.yaw_from, base_xy)
        R = RollPitchYaw(roll, pitch, swing.yaw_from).ToRotationMatrix()
        attitudes.append(np.abs([roll, pitch, swing.yaw_from]))
        base = np.array([*base_xy, height])
        q = np.zeros(19)
        q[0:4] = R.ToQuaternion().wxyz()
        q[4:7] = base
        for i in range(4):
            if i != leg:
                q[7 + 3 * i : 10 + 3 * i] = leg_inverse_kinematics(LEGS[i], R.matrix().T @ (feet[i] - base))
        model.SetState(q, np.zeros(18))
        for k, i in enumerate(i for i in range(4) if i != leg):
            f = rng.normal(size=3)
            frame = model.foot_frames[FEET[i]]
            forces = MultibodyForces(plant)
            # The foot centre's offset in its body, expressed in the world (the frame the force is given in).
            p_BF_W = frame.body().EvalPoseInWorld(context).rotation() @ frame.GetFixedPoseInBodyFrame().translation()
            frame.body().AddInForce(
                context, p_BF_W, SpatialForce(np.zeros(3), planner._robot_weight * f), plant.world_frame(), forces
            )
            tau = model.S @ plant.CalcInverseDynamics(context, np.zeros(18), forces)
            np.testing.assert_allclose(T[k] @ f, tau[3 * i : 3 * i + 3], atol=1e-9)
            np.testing.assert_allclose(np.delete(tau, np.s_[3 * i : 3 * i + 3]), 0.0, atol=1e-9)
            checked += 1
    assert checked == 18
    # SlopeWalk pitches the base on the slope, TurnInPlace turns it (> 0.1 rad somewhere).
    turned = {"StemWalk": None, "SlopeWalk": 1, "TurnInPlace": 2}[name]
    if turned is not None:
        assert np.max(np.array(attitudes)[:, turned]) > 0.1
