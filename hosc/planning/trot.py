"""A trot under the hybrid operational space controller: the diagonal pairs LF+RH and RF+LH swing in turn, their
footholds set by an inverted-pendulum (capture-point) rule from the estimate, the base driven by the velocity
command.

- Contact schedule: a cycle is a swing of LF+RH, a four-foot transition, a swing of RF+LH and a transition. Each
  foot supports for `duty_factor` of the cycle; the transitions, (duty_factor - 1/2) of a cycle each, are the load
  transitions of Eq. (33): the pair that just landed is loaded while the next one is unloaded, both legs of a pair
  together. The cycle time shrinks linearly with the commanded speed, from `cycle_time` standing to
  `fast_cycle_time` at `fast_speed` (StarlETH's trot: 0.8 s and 0.47 s at 0.8 m/s).
- Footholds: r_F = r_hip + v_des T_stance / 2 + k (v - v_des) sqrt(h / g), with r_hip the hip's position where
  the base will be at touchdown, v_des the commanded and v the estimated horizontal velocity of the base, h its
  height and k `capture_gain`: the foot lands where the base's linear inverted pendulum comes to the commanded
  velocity. The rule is evaluated on every update of the first `retarget_until` of the swing, then held; a step
  longer than `max_step` from the hip is shortened to it (the legs' workspace) and counted.
- Base: its horizontal reference moves with the commanded velocity (ramped at `acceleration`), kept within
  `max_position_error` of the estimated base so that a push does not wind up its position error; its height is
  the stance's above the feet, its attitude level and turning with the commanded yaw rate. No static-stability
  constraint.
- Heights: the state estimator cannot observe absolute position, so the estimate's height drifts (by 1.5 cm over
  7 s of trotting on a perturbed draw). The footholds' and the base's heights are therefore taken from where the
  feet rest as estimated, not from the terrain model's absolute heights: a foothold lies at the terrain's height
  plus the feet's mean offset from the terrain in the estimate, the base `h` above the feet's mean height.
- Start and stop: after `gait.settle_duration` on four feet the pairs start stepping in place and the speed ramps
  up; once the commanded distance is covered (less what the ramp down covers; gait.distance 0: never) the speed
  ramps down to zero, and the trot ends with a transition that loads the last pair and a stand on four feet.

The swing trajectory is the static walk's (hosc.planning.reference_kernels.swing_into), retargeted as the
foothold moves.
"""

import dataclasses as dc
import math

import numpy as np
from pydrake.systems.framework import LeafSystem

from hosc.linalg import rotation_from_wxyz
from hosc.model.leg_kinematics import feet_positions_and_jacobians_in_base, hip_position_in_base
from hosc.model.naming import LEGS, NUM_POSITIONS, NUM_VELOCITIES
from hosc.model.starleth import FOOT_RADIUS
from hosc.model.terrain import BOX_KINDS, Terrain
from hosc.planning.balance_plan import DeclareReferenceOutputs
from hosc.planning.base_motion import GRAVITY
from hosc.planning.reference_kernels import REFERENCES_SIZE
from hosc.planning.trajectories import PlanarRotation
from hosc.planning.trot_kernels import (
    BASE,
    COMMAND_LIMITED,
    COMMAND_NOT_FINITE,
    FEET,
    GROUND_OFFSET,
    LANDED,
    PAIR,
    PAIR_LEGS,
    PHASE,
    SETTLE,
    SHORTENED,
    STAND,
    STATE_SIZE,
    STOPPING,
    SWING,
    T0,
    T1,
    TARGETS,
    TRANSITION,
    TRAVELLED,
    VELOCITY,
    trot_references_into,
)
from hosc.validation import check_range

# The diagonal pairs, as indices into LEGS, in the order they swing: LF+RH, then RF+LH.
PAIRS = PAIR_LEGS

# The largest forward and lateral speed [m/s] and yaw rate [rad/s] a trot is commanded (StarlETH trotted at up to
# 0.7 m/s).
TROT_COMMAND_LIMITS = np.array([0.8, 0.3, 1.0])

UPDATE_PERIOD = 0.0025  # s: the controller's period; the planner reads the estimate and moves its phases this often

# How fast the base's height reference follows the feet's mean height [m/s]: on uneven ground the mean moves by up
# to half a box's height difference when a pair lands (1 cm on TrotRough's +-2 cm field), spread over the next
# transition and swing (0.3 s at 0.5 m/s) rather than a jump of the position reference.
HEIGHT_RATE = 0.05


@dc.dataclass
class TrotConfig:
    # Cycle time [s] standing and at fast_speed [m/s], linear in the commanded speed in between (StarlETH's trot:
    # 0.8 s standing, 0.47 s at 0.8 m/s).
    cycle_time: float = 0.8
    fast_cycle_time: float = 0.47
    fast_speed: float = 0.8
    # Share of the cycle each foot supports: above 1/2, the four-foot transitions between the swings (in which
    # Eq. (33) moves the load from one pair to the other) last (duty_factor - 1/2) of a cycle each.
    duty_factor: float = 0.6
    # Swing clearance [m] and how far below the foothold the swing ends [m]. At the foothold: a swing that ends
    # below it drives the position-controlled foot into the ground, and it bounces off; on 20 of hosc-experiment
    # trot's campaign draws, 0.01 m bounced feet back off the ground in their stances (up to 15 a run) and 14
    # walked, 0 bounced them (at most 4 a run) and 16 walked.
    step_height: float = 0.05
    touchdown_depth: float = 0.0
    # k of the capture-point foothold rule, and the share of the swing over which the foothold follows it.
    capture_gain: float = 1.1
    retarget_until: float = 0.7
    # The longest horizontal step [m] from the hip where the base will be at touchdown (the legs' workspace).
    max_step: float = 0.15
    # How fast the base's commanded velocity follows the command [m/s^2].
    acceleration: float = 0.5
    # How far [m] the base's horizontal reference may lead or lag the estimated base, and its heading [rad].
    max_position_error: float = 0.05
    max_heading_error: float = 0.1

    def validate(self, prefix: str = "gait.trot") -> None:
        check_range(f"{prefix}.cycle_time", self.cycle_time, 0.2, 2.0)
        check_range(f"{prefix}.fast_cycle_time", self.fast_cycle_time, 0.2, 2.0)
        check_range(f"{prefix}.fast_speed", self.fast_speed, 0.0, 2.0, low_open=True)
        check_range(f"{prefix}.duty_factor", self.duty_factor, 0.5, 0.9, low_open=True)
        check_range(f"{prefix}.step_height", self.step_height, 0.0, 0.2)
        check_range(f"{prefix}.touchdown_depth", self.touchdown_depth, 0.0, 0.05)
        check_range(f"{prefix}.capture_gain", self.capture_gain, 0.0, 3.0)
        check_range(f"{prefix}.retarget_until", self.retarget_until, 0.0, 1.0)
        check_range(f"{prefix}.max_step", self.max_step, 0.0, 0.3)
        check_range(f"{prefix}.acceleration", self.acceleration, 0.0, 10.0, low_open=True)
        check_range(f"{prefix}.max_position_error", self.max_position_error, 0.0, 0.5)
        check_range(f"{prefix}.max_heading_error", self.max_heading_error, 0.0, 1.0)

    def cycle_at(self, speed: float) -> float:
        """The cycle time [s] at a commanded speed [m/s]."""
        share = min(abs(speed) / self.fast_speed, 1.0)
        return self.cycle_time + share * (self.fast_cycle_time - self.cycle_time)


# The trot's discrete state (hosc.planning.trot_kernels), by field: (offset, size).
_FIELDS = {
    "phase": (PHASE, 1),
    "pair": (PAIR, 1),
    "landed": (LANDED, 1),
    "t0": (T0, 1),
    "t1": (T1, 1),
    "base": (BASE, 4),
    "velocity": (VELOCITY, 3),
    "travelled": (TRAVELLED, 1),
    "stopping": (STOPPING, 1),
    "feet": (FEET, 12),
    "targets": (TARGETS, 12),
    "shortened": (SHORTENED, 1),
    "command_not_finite": (COMMAND_NOT_FINITE, 1),
    "command_limited": (COMMAND_LIMITED, 1),
    "ground_offset": (GROUND_OFFSET, 1),
}


def _slice(name: str) -> slice:
    offset, size = _FIELDS[name]
    return slice(offset, offset + size)


class TrotPlanner(LeafSystem):
    """Support state, base and swing-foot references and load transitions of a trot.

    .. pydrake_system::

        name: TrotPlanner
        input_ports:
        - state
        - velocity_command
        output_ports:
        - support_state
        - base_references
        - swing_foot_references
        - load_transition
        - references

    `state` is the controller's [q; v] (estimated or true), read on every update for the footholds;
    `velocity_command` (forward, lateral [m/s], yaw rate [rad/s], along the base's heading) is followed at
    `trot.acceleration`; unconnected, the gait's speed, lateral_speed and yaw_rate.
    """

    is_walk = False

    def __init__(self, *, config, base_position: np.ndarray, foot_positions: np.ndarray, terrain: Terrain):
        """config: the gait (GaitConfig; its trot, speed, lateral_speed, yaw_rate, distance, settle_duration)."""
        super().__init__()
        self._gait, self._trot, self._terrain = config, config.trot, terrain
        feet = np.asarray(foot_positions, dtype=float).reshape(len(LEGS), 3)
        self._hips = np.array([hip_position_in_base(leg) for leg in LEGS])
        ground = np.mean([terrain.sphere_resting_point(f[0], f[1], FOOT_RADIUS)[0][2] for f in feet])
        self._height = float(base_position[2] - ground)
        # On the box terrains a foothold keeps gait.edge_margin from the edges, as the walk's do (FootholdRule;
        # imported here: hosc.planning.footholds imports the gait's config, which imports this module's).
        self._edges = None
        if terrain.kind in BOX_KINDS:
            from hosc.planning.footholds import FootholdRule

            self._edges = FootholdRule(config, terrain, (0.0, 0.0), self._height)
        initial = np.zeros(STATE_SIZE)
        initial[_slice("phase")] = SETTLE
        initial[_slice("landed")] = -1
        initial[_slice("t1")] = config.settle_duration
        initial[_slice("base")] = [*base_position, 0.0]
        initial[_slice("feet")] = feet.ravel()
        initial[_slice("targets")] = feet.ravel()
        self._trot_state = self.DeclareDiscreteState(initial)
        self._state = self.DeclareVectorInputPort("state", NUM_POSITIONS + NUM_VELOCITIES)
        self._command = self.DeclareVectorInputPort("velocity_command", 3)
        self.DeclarePeriodicDiscreteUpdateEvent(UPDATE_PERIOD, 0.0, self._Update)
        DeclareReferenceOutputs(self, self._CalcReferences)

    # --- what the run asks of a plan -------------------------------------------------------------------------------

    @property
    def trot_config(self) -> TrotConfig:
        return self._trot

    def duration(self) -> float:
        """The trot ends when its distance is covered: no fixed duration."""
        return math.inf

    def TrotStatistics(self, context) -> dict:
        s = context.get_discrete_state(self._trot_state).value()
        return {
            "trot_shortened_steps": int(s[_slice("shortened")][0]),
            "trot_command_not_finite": int(s[_slice("command_not_finite")][0]),
            "trot_command_limited": int(s[_slice("command_limited")][0]),
            "trot_distance_planned_m": float(self._gait.distance),
        }

    # --- the command --------------------------------------------------------------------------------------------------

    def _commanded(self, context, s) -> np.ndarray:
        """The command: the velocity_command input's (a NaN or an infinity taken as zero, a value beyond
        TROT_COMMAND_LIMITS clipped onto them, either counted in the state s) or, unconnected, the gait's."""
        g = self._gait
        if not self._command.HasValue(context):
            return np.array([g.speed, g.lateral_speed, g.yaw_rate])
        command = np.array(self._command.Eval(context), dtype=float)
        if not np.all(np.isfinite(command)):
            s[_slice("command_not_finite")] += 1
            return np.zeros(3)
        if np.any(np.abs(command) > TROT_COMMAND_LIMITS):
            s[_slice("command_limited")] += 1
        return np.clip(command, -TROT_COMMAND_LIMITS, TROT_COMMAND_LIMITS)

    # --- the update ---------------------------------------------------------------------------------------------------

    def _measured(self, context):
        x = self._state.Eval(context)
        R = rotation_from_wxyz(x[0:4])
        feet_B, _ = feet_positions_and_jacobians_in_base(x[7:NUM_POSITIONS])
        return x[4:7], R, x[4:7] + feet_B @ R.T, x[NUM_POSITIONS + 3 : NUM_POSITIONS + 6]

    def _Update(self, context, discrete_state):
        t = context.get_time()
        s = context.get_discrete_state(self._trot_state).value().copy()
        trot, dt = self._trot, UPDATE_PERIOD
        base, R, feet, base_velocity = self._measured(context)
        yaw = s[_slice("base")][3]
        velocity = s[_slice("velocity")]
        # The commanded velocity in effect ramps towards the command (towards zero once the distance is covered).
        target = np.zeros(3) if s[_slice("stopping")][0] else self._commanded(context, s)
        if s[_slice("phase")][0] in (SETTLE, STAND):
            target = np.zeros(3)
        step = trot.acceleration * dt
        velocity[:2] += np.clip(target[:2] - velocity[:2], -step, step)
        velocity[2] += np.clip(target[2] - velocity[2], -4 * step, 4 * step)
        speed = math.hypot(velocity[0], velocity[1])
        # The base reference moves with it, within max_position_error of the estimate.
        planar = PlanarRotation(yaw) @ velocity[:2]
        position = s[_slice("base")][:2] + planar * dt
        lead = position - base[:2]
        if np.linalg.norm(lead) > trot.max_position_error:
            position = base[:2] + lead * (trot.max_position_error / np.linalg.norm(lead))
        s[_slice("base")][:2] = position
        measured_yaw = math.atan2(R[1, 0], R[0, 0])
        lead = math.remainder(yaw + velocity[2] * dt - measured_yaw, math.tau)
        s[_slice("base")][3] = measured_yaw + min(max(lead, -trot.max_heading_error), trot.max_heading_error)
        height = float(np.mean(s[_slice("feet")][2::3])) + self._height - s[_slice("base")][2]
        s[_slice("base")][2] += min(max(height, -HEIGHT_RATE * dt), HEIGHT_RATE * dt)
        s[_slice("travelled")] += speed * dt
        stopping_distance = speed * speed / (2 * trot.acceleration)
        if self._gait.distance > 0 and s[_slice("travelled")][0] + stopping_distance >= self._gait.distance:
            s[_slice("stopping")] = 1.0
        # The phases.
        phase, pair = int(s[_slice("phase")][0]), int(s[_slice("pair")][0])
        if t >= s[_slice("t1")][0] - 1e-9 and phase != STAND:
            cycle = trot.cycle_at(speed)
            transition = (trot.duty_factor - 0.5) * cycle
            if phase == SWING:
                # Touchdown: the pair's feet are at rest where they landed.
                s[_slice("feet")].reshape(4, 3)[list(PAIRS[pair])] = feet[list(PAIRS[pair])]
                s[_slice("ground_offset")] = self._ground_offset(s)
                s[_slice("landed")] = pair
                pair = 1 - pair
                s[_slice("pair")] = pair
                ended = s[_slice("stopping")][0] and speed < 1e-6 and abs(velocity[2]) < 1e-6
                self._begin(s, TRANSITION, t, transition)
                if ended:
                    s[_slice("pair")] = -1
            elif phase == TRANSITION and s[_slice("pair")][0] < 0:
                self._begin(s, STAND, t, math.inf)
            elif phase in (SETTLE, TRANSITION):
                if phase == SETTLE:
                    self._begin(s, TRANSITION, t, transition)
                    s[_slice("landed")] = -1
                else:
                    # Lift-off: the pair's swings start where its feet are.
                    s[_slice("feet")].reshape(4, 3)[list(PAIRS[pair])] = feet[list(PAIRS[pair])]
                    s[_slice("ground_offset")] = self._ground_offset(s)
                    self._begin(s, SWING, t, (1.0 - trot.duty_factor) * cycle)
        # The footholds of the swinging pair, by the capture-point rule, for the first retarget_until of the swing.
        if int(s[_slice("phase")][0]) == SWING:
            t0, t1 = s[_slice("t0")][0], s[_slice("t1")][0]
            if (t - t0) <= trot.retarget_until * (t1 - t0) + 1e-9:
                self._retarget(s, base, measured_yaw, base_velocity, planar, t1 - t)
        discrete_state.set_value(self._trot_state, s)

    @staticmethod
    def _begin(s, phase, t, duration):
        s[_slice("phase")] = phase
        s[_slice("t0")] = t
        s[_slice("t1")] = t + duration

    def _ground_offset(self, s) -> float:
        """The feet's mean height above the terrain model under them [m], as estimated: where they rest (s's feet)
        less where a foot resting there has its centre."""
        feet = s[_slice("feet")].reshape(4, 3)
        return float(np.mean([f[2] - self._terrain.sphere_resting_point(f[0], f[1], FOOT_RADIUS)[0][2] for f in feet]))

    def _retarget(self, s, base, measured_yaw, base_velocity, planar_command, remaining):
        """The swinging pair's footholds: each hip where it will be at touchdown, the base moving and turning as
        commanded, plus the hip's commanded velocity times half the stance, plus the capture point's feedback."""
        trot = self._trot
        pair = PAIRS[int(s[_slice("pair")][0])]
        yaw_rate = s[_slice("velocity")][2]
        # The measured heading, turned on by the commanded yaw rate to the touchdown.
        heading = PlanarRotation(measured_yaw + yaw_rate * remaining)
        stance = trot.duty_factor * trot.cycle_at(float(np.linalg.norm(planar_command)))
        feedback = trot.capture_gain * (base_velocity[:2] - planar_command) * math.sqrt(self._height / GRAVITY)
        targets = s[_slice("targets")].reshape(4, 3)
        for leg in pair:
            arm = heading @ self._hips[leg][:2]
            # The hip's commanded velocity: the base's and its turn about the base's vertical (omega x r).
            hip_velocity = planar_command + yaw_rate * np.array([-arm[1], arm[0]])
            hip = base[:2] + planar_command * remaining + arm
            offset = hip_velocity * stance / 2 + feedback
            if np.linalg.norm(offset) > trot.max_step:
                offset *= trot.max_step / np.linalg.norm(offset)
                s[_slice("shortened")] += 1
            x, y = hip + offset
            centre, _, _ = self._terrain.sphere_resting_point(x, y, FOOT_RADIUS)
            if self._edges is not None:
                hip_3d = np.array([*hip, centre[2] + self._height])
                others = targets[list(PAIRS[1 - int(s[_slice("pair")][0])])][:, :2].mean(axis=0)
                centre = self._edges.clear_of_edges(centre, hip_3d, False, away_from=others)
            targets[leg] = centre + np.array([0.0, 0.0, s[_slice("ground_offset")][0]])

    # --- the references -----------------------------------------------------------------------------------------------

    def _CalcReferences(self, context, value):
        trot = self._trot
        state = context.get_discrete_state(self._trot_state).value()
        trot_references_into(
            context.get_time(), state, trot.step_height, trot.touchdown_depth, value.get_mutable_value()
        )

    def references_at(self, context) -> np.ndarray:
        """[support_state; base_references; swing_foot_references; load_transition] in this context."""
        out = np.zeros(REFERENCES_SIZE)
        trot = self._trot
        state = context.get_discrete_state(self._trot_state).value()
        trot_references_into(context.get_time(), state, trot.step_height, trot.touchdown_depth, out)
        return out
