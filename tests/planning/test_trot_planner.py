"""The trot's planner: its contact schedule, the capture-point footholds, the load transitions, the base reference and
its bad input."""

import math

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator

from hosc.model.initial_state import InitialStateConfig, MakeInitialPositions
from hosc.model.leg_kinematics import hip_position_in_base
from hosc.model.naming import LEGS, NUM_POSITIONS, NUM_VELOCITIES
from hosc.model.robot_model import RobotModel
from hosc.model.terrain import Terrain, TerrainConfig
from hosc.planning.gait import GaitConfig
from hosc.planning.reference_kernels import BASE_START, FEET_START, SUPPORT_START, TRANSITION_START
from hosc.planning.references import mask_legs
from hosc.planning.trot import GRAVITY, PAIRS, STAND, SWING, TRANSITION, TrotConfig, TrotPlanner, _slice
from hosc.scenario import load_scenario

LF, RF, LH, RH = (LEGS.index(leg) for leg in ("LF", "RF", "LH", "RH"))


def _planner(terrain_config=None, **gait):
    terrain = Terrain(terrain_config or TerrainConfig(kind="flat", ground_length=16.0))
    q0 = MakeInitialPositions(InitialStateConfig(), terrain)
    model = RobotModel()
    model.SetState(q0, np.zeros(model.nv))
    config = GaitConfig(kind="trot", **gait)
    config.validate()
    planner = TrotPlanner(
        config=config, base_position=q0[4:7], foot_positions=model.CalcFootPositions(), terrain=terrain
    )
    return planner, q0


class _Run:
    """The planner alone, fed a state that moves the base at a constant velocity (its legs as they stand)."""

    def __init__(self, planner, q0, base_velocity=(0.0, 0.0, 0.0)):
        self.planner, self.q0 = planner, q0
        self.velocity = np.asarray(base_velocity, dtype=float)
        self.simulator = Simulator(planner)
        self.context = self.simulator.get_mutable_context()
        self._state(0.0)

    def _state(self, t):
        x = np.zeros(NUM_POSITIONS + NUM_VELOCITIES)
        x[:NUM_POSITIONS] = self.q0
        x[4:7] += self.velocity * t
        x[NUM_POSITIONS + 3 : NUM_POSITIONS + 6] = self.velocity
        self.planner.GetInputPort("state").FixValue(self.context, x)
        return x

    def advance(self, t):
        # The input moves with time: step in the planner's period.
        while self.context.get_time() < t - 1e-12:
            now = self.context.get_time()
            self._state(now)
            self.simulator.AdvanceTo(min(t, now + 0.0025))
        self._state(self.context.get_time())

    def state(self):
        return self.context.get_discrete_state(0).value()

    def until(self, condition):
        """Advances in the planner's period until condition(t, state) holds; returns t and the state."""
        t = self.context.get_time()
        while True:
            t += 0.0025
            self.advance(t)
            if condition(t, self.state()):
                return t, self.state()

    def references(self):
        return self.planner.references_at(self.context)


def test_the_pairs_swing_in_turn_with_the_schedules_durations_and_four_foot_transitions_between():
    planner, q0 = _planner(speed=0.0, distance=0.0)
    trot = planner._trot
    run = _Run(planner, q0)
    cycle = trot.cycle_at(0.0)
    swing, transition = (1 - trot.duty_factor) * cycle, (trot.duty_factor - 0.5) * cycle
    phases = []
    t = 0.0
    while t < 0.5 + 2.5 * cycle:
        t += 0.0025
        run.advance(t)
        s = run.state()
        support = run.references()[SUPPORT_START : SUPPORT_START + 4]
        entry = (int(s[0]), int(s[1]), round(float(s[_slice("t1")][0] - s[_slice("t0")][0]), 6))
        if not phases or phases[-1][:3] != entry:
            phases.append((*entry, tuple(support)))
    kinds = [(kind, pair) for kind, pair, _, _ in phases[1:7]]
    assert kinds == [(TRANSITION, 0), (SWING, 0), (TRANSITION, 1), (SWING, 1), (TRANSITION, 0), (SWING, 0)]
    for kind, pair, duration, support in phases[1:7]:
        assert duration == pytest.approx(swing if kind == SWING else transition, abs=1e-6)
        expected = np.ones(4)
        if kind == SWING:
            expected[list(PAIRS[pair])] = 0.0
        np.testing.assert_array_equal(support, expected)
    assert PAIRS == ((LF, RH), (RF, LH))
    # Each foot supports for duty_factor of the cycle: its pair's swing is the rest.
    assert 1 - swing / cycle == pytest.approx(trot.duty_factor)


def test_a_transition_moves_the_load_from_the_pair_that_landed_to_the_next_over_its_time():
    planner, q0 = _planner(speed=0.0, distance=0.0)
    run = _Run(planner, q0)
    seen = {}
    t = 0.0
    while t < 3.0:
        t += 0.0025
        run.advance(t)
        s = run.state()
        if int(s[0]) != TRANSITION:
            continue
        transition = run.references()[TRANSITION_START : TRANSITION_START + 9]
        landed, following = mask_legs(transition[6]), mask_legs(transition[7])
        seen.setdefault((landed, following, s[_slice("t0")][0]), []).append(transition[8])
        # r_0 = r_1: Eq. (33) is blended by the elapsed time.
        np.testing.assert_array_equal(transition[0:3], transition[3:6])
    pairs = {key[:2] for key in seen}
    # The first transition unloads the first pair, none having landed; then each loads one and unloads the other.
    assert pairs == {((), PAIRS[0]), (PAIRS[0], PAIRS[1]), (PAIRS[1], PAIRS[0])}
    for fractions in seen.values():
        assert min(fractions) < 0.1 and max(fractions) > 0.9
        assert np.all(np.diff(fractions) > 0)


def test_footholds_follow_the_capture_point_rule():
    # The base moves at 0.2 m/s while the command is 0.3 m/s: the foothold of each swing leg is its hip where the
    # base will be at touchdown, plus v_des T_stance / 2, plus k (v - v_des) sqrt(h / g).
    planner, q0 = _planner(speed=0.3, distance=20.0)
    trot = planner._trot
    run = _Run(planner, q0, base_velocity=(0.2, 0.0, 0.0))
    t, s = run.until(lambda t, s: int(s[0]) == SWING and s[_slice("velocity")][0] >= 0.3 - 1e-9 and t > 3.0)
    t0, t1 = s[_slice("t0")][0], s[_slice("t1")][0]
    assert t - t0 < trot.retarget_until * (t1 - t0)
    targets = s[_slice("targets")].reshape(4, 3)
    base = q0[4:7] + np.array([0.2, 0.0, 0.0]) * (t - 0.0025)  # the state the last update read
    remaining = t1 - (t - 0.0025)
    stance = trot.duty_factor * trot.cycle_at(0.3)
    height = q0[6] - 0.015
    for leg in PAIRS[int(s[1])]:
        hip = base[:2] + hip_position_in_base(LEGS[leg])[:2] + np.array([0.3, 0.0]) * remaining
        expected = (
            hip
            + np.array([0.3 * stance / 2, 0.0])
            + trot.capture_gain * np.array([-0.1, 0.0]) * math.sqrt(height / GRAVITY)
        )
        np.testing.assert_allclose(targets[leg, :2], expected, atol=1e-9)
        assert targets[leg, 2] == pytest.approx(0.015, abs=1e-9)  # the foot's centre on the ground


def test_footholds_and_the_base_height_follow_the_feet_where_the_estimate_has_them():
    # The estimate's height drifts (the state estimator cannot observe absolute position): here it is 2 cm low
    # throughout. Once both pairs have lifted off where the estimate has them, the footholds and the base's height
    # reference are 2 cm low with it: the swings end on the ground and the base keeps its height above the feet.
    planner, q0 = _planner(speed=0.0, distance=0.0)
    low = q0.copy()
    low[6] -= 0.02
    run = _Run(planner, low)
    t, s = run.until(lambda t, s: int(s[0]) == SWING and t > 2.0)
    assert s[_slice("ground_offset")][0] == pytest.approx(-0.02, abs=1e-9)
    for leg in PAIRS[int(s[1])]:
        assert s[_slice("targets")].reshape(4, 3)[leg, 2] == pytest.approx(0.015 - 0.02, abs=1e-9)
    assert run.references()[BASE_START + 2] == pytest.approx(q0[6] - 0.02, abs=1e-9)


def test_a_step_beyond_the_workspace_is_shortened_to_it_and_counted():
    # A push: the base moves at 1.5 m/s while the command is zero, which asks a step of k 1.5 sqrt(h / g) = 0.31 m.
    planner, q0 = _planner(speed=0.0, distance=0.0)
    trot = planner._trot
    run = _Run(planner, q0, base_velocity=(1.5, 0.0, 0.0))
    t, s = run.until(lambda t, s: int(s[0]) == SWING)
    targets = s[_slice("targets")].reshape(4, 3)
    base = q0[4:7] + np.array([1.5, 0.0, 0.0]) * (t - 0.0025)
    for leg in PAIRS[0]:
        hip = base[:2] + hip_position_in_base(LEGS[leg])[:2]  # the command is zero: the hip where it is now
        np.testing.assert_allclose(targets[leg, :2] - hip, [trot.max_step, 0.0], atol=1e-9)
    assert int(s[_slice("shortened")][0]) == 2
    assert planner.TrotStatistics(run.context)["trot_shortened_steps"] == 2


def test_the_base_reference_follows_the_command_within_its_lead_of_the_estimate():
    planner, q0 = _planner(speed=0.4, distance=20.0)
    trot = planner._trot
    run = _Run(planner, q0)  # the base does not move
    run.advance(4.0)
    reference = run.references()[BASE_START : BASE_START + 19]
    assert np.linalg.norm(reference[0:2] - q0[4:6]) == pytest.approx(trot.max_position_error, rel=1e-9)
    np.testing.assert_allclose(reference[3:6], [0.4, 0.0, 0.0], atol=1e-12)  # the ramp is over after 0.8 s
    assert reference[2] == pytest.approx(q0[6])


def test_a_bad_velocity_command_is_taken_as_zero_or_clipped_and_counted():
    planner, q0 = _planner(speed=0.0, distance=0.0)
    run = _Run(planner, q0)
    command = planner.GetInputPort("velocity_command")
    # Past the settle (1 s of the default gait), a NaN for 0.5 s: the commanded velocity stays at zero.
    command.FixValue(run.context, [math.nan, 0.0, 0.0])
    run.advance(1.5)
    np.testing.assert_array_equal(run.state()[_slice("velocity")], 0.0)
    statistics = planner.TrotStatistics(run.context)
    assert statistics["trot_command_not_finite"] == pytest.approx(1.5 / 0.0025, abs=1)
    assert statistics["trot_command_limited"] == 0
    # Then 5 m/s forward and -2 rad/s for 2 s: ramped towards the limits (0.8 m/s, -1 rad/s), never past them.
    command.FixValue(run.context, [5.0, 0.0, -2.0])
    run.advance(3.5)
    velocity = run.state()[_slice("velocity")]
    np.testing.assert_allclose(velocity, [0.8, 0.0, -1.0], atol=1e-9)
    statistics = planner.TrotStatistics(run.context)
    assert statistics["trot_command_limited"] == pytest.approx(2.0 / 0.0025, abs=1)
    # A command within the limits counts nothing more.
    command.FixValue(run.context, [0.3, 0.1, 0.2])
    run.advance(4.0)
    assert planner.TrotStatistics(run.context) == statistics


def test_the_trot_stops_on_four_feet_once_its_distance_is_covered():
    planner, q0 = _planner(speed=0.3, distance=0.5)
    run = _Run(planner, q0, base_velocity=(0.0, 0.0, 0.0))
    run.advance(8.0)
    s = run.state()
    assert int(s[0]) == STAND
    # The commanded distance is covered (the ramp down included) and the command is zero.
    assert s[_slice("travelled")][0] == pytest.approx(0.5, abs=0.01)
    np.testing.assert_array_equal(s[_slice("velocity")], 0.0)
    np.testing.assert_array_equal(run.references()[SUPPORT_START : SUPPORT_START + 4], 1.0)
    np.testing.assert_array_equal(run.references()[FEET_START + 3 : FEET_START + 9], 0.0)


@pytest.mark.parametrize(
    ("text", "message"),
    [
        (
            "{gait: {kind: trot, trot: {duty_factor: 0.5}}}",
            "gait.trot.duty_factor=0.5 is out of range; allowed: 0.5 < gait.trot.duty_factor <= 0.9",
        ),
        ("{gait: {kind: trot, speed: 0.9}}", "gait.speed=0.9 is out of range; allowed: -0.8 <= gait.speed <= 0.8"),
        ("{gait: {kind: gallop}}", "gait.kind='gallop' is not allowed; allowed: walk, trot"),
    ],
)
def test_bad_trot_settings_name_the_field_and_the_allowed_range(text, message):
    with pytest.raises(ValueError) as error:
        load_scenario(scenario_name="FlatWalk", scenario_text=text)
    assert str(error.value) == message


def test_the_cycle_shrinks_linearly_with_the_speed():
    trot = TrotConfig()
    assert trot.cycle_at(0.0) == 0.8
    assert trot.cycle_at(0.8) == pytest.approx(0.47)
    assert trot.cycle_at(0.4) == pytest.approx(0.635)
    assert trot.cycle_at(2.0) == pytest.approx(0.47)


def test_trot_figures_measure_the_mean_velocity_over_whole_cycles_and_the_heading_drift():
    # A base that sways laterally within each cycle at the commanded 0.5 m/s forward, after a ramp, turning by
    # 0.01 rad over the steady part: no velocity error, a drift of 0.01 rad over its distance.
    from hosc.metrics.trot_metrics import TrotFigures

    trot = TrotConfig()
    cycle = trot.cycle_at(0.5)
    t = np.arange(0.0, 12.0, 0.01)
    speed = np.minimum(t, 1.0) * 0.5
    x = np.where(t < 1.0, 0.25 * t * t, 0.25 + 0.5 * (t - 1.0))
    y = 0.02 * np.sin(2 * np.pi * t / cycle)
    heading = np.where(t < 1.0, 0.0, 0.01 * (t - 1.0) / 11.0)
    states = np.zeros((NUM_POSITIONS + NUM_VELOCITIES, len(t)))
    states[0], states[3] = np.cos(heading / 2), np.sin(heading / 2)
    states[4], states[5] = x, y
    references = np.zeros((19, len(t)))
    references[3] = speed
    # One joint turning at 1 rad/s against 2 N m (2 W), another at -1 rad/s under 1 N m (braking: no positive
    # power), the torques commanded at 400 Hz.
    states[NUM_POSITIONS + 6] = 1.0
    states[NUM_POSITIONS + 7] = -1.0
    tau_times = np.arange(0.0, 12.0, 0.0025)
    taus = np.zeros((12, len(tau_times)))
    taus[0], taus[1] = 2.0, 1.0
    figures = TrotFigures(trot, weight=200.0)
    half = len(t) // 2
    figures.add(t[: half + 1], states[:, : half + 1], references[:, : half + 1], tau_times, taus)
    figures.add(t[half:], states[:, half:], references[:, half:], tau_times, taus)  # the pieces overlap by a sample
    result = figures.result()
    assert result["trot_steady_s"] == pytest.approx(11.0 - 0.01, abs=0.011)
    assert result["trot_velocity_rms_error_mps"] == pytest.approx(0.0, abs=1e-9)
    walked = np.hypot(x[-1] - x[100], y[-1] - y[100])
    assert result["trot_yaw_drift_rad_per_10m"] == pytest.approx(0.01 * (t[-1] - t[100]) / 11.0 / walked * 10, rel=1e-6)
    assert result["trot_distance_m"] == pytest.approx(np.hypot(x[-1] - x[0], y[-1] - y[0]))
    assert result["trot_cost_of_transport"] == pytest.approx(2.0 * (t[-1] - t[100]) / (200.0 * walked), rel=1e-9)


def test_a_turning_trots_footholds_lead_each_hip_by_its_commanded_velocity_with_the_turn():
    # Turning in place at 0.3 rad/s: each hip moves at omega x r; its foothold is where the turn takes it by the
    # touchdown, plus omega x r times half the stance (no feedback: the base stands still, as commanded).
    planner, q0 = _planner(speed=0.0, yaw_rate=0.3, distance=0.0)
    trot = planner._trot
    run = _Run(planner, q0)
    t, s = run.until(lambda t, s: int(s[0]) == SWING and s[_slice("velocity")][2] >= 0.3 - 1e-12)
    remaining = s[_slice("t1")][0] - (t - 0.0025)
    stance = trot.duty_factor * trot.cycle_at(0.0)
    angle = 0.3 * remaining
    rotation = np.array([[math.cos(angle), -math.sin(angle)], [math.sin(angle), math.cos(angle)]])
    targets = s[_slice("targets")].reshape(4, 3)
    for leg in PAIRS[int(s[1])]:
        arm = rotation @ hip_position_in_base(LEGS[leg])[:2]
        expected = q0[4:6] + arm + 0.3 * np.array([-arm[1], arm[0]]) * stance / 2
        np.testing.assert_allclose(targets[leg, :2], expected, atol=1e-9)


def test_on_box_terrain_the_footholds_keep_the_edge_margin():
    # Across a rough field of boxes (tops within 2 cm, 15 degree tilts) at 0.5 m/s: every foothold a swing ends on
    # lies on one box's face with gait.edge_margin to its edges, as the static walk's do.
    terrain_config = TerrainConfig(kind="rough", rough_height=0.02, start=0.4)
    planner, q0 = _planner(terrain_config, speed=0.5, distance=0.0)
    terrain, margin = planner._terrain, planner._gait.edge_margin
    run = _Run(planner, q0, base_velocity=(0.5, 0.0, 0.0))
    landed, phase = [], None
    for k in range(1, 2000):
        run.advance(k * 0.0025)
        s = run.state()
        if phase == SWING and int(s[0]) != SWING:  # a touchdown: where the pair's swings ended
            landed += [s[_slice("targets")].reshape(4, 3)[leg].copy() for leg in PAIRS[1 - int(s[1])]]
        phase = int(s[0])
    on_field = [f for f in landed if terrain.boxes and 0.4 <= f[0] <= 0.4 + terrain_config.rough_length]
    assert len(on_field) >= 8
    assert terrain.clear_of_edges(np.array(on_field)[:, :2], margin).all()
