"""The static walk's gait (Sec. VII-A): its settings, the limits of its commands, and its contact schedule.

Footfall order LH, LF, RH, RF, one leg at a time, with a four-leg shift of the base between swings: each step is
a shift on four feet (Eq. 33 loading the leg that just landed and unloading the next), then the swing of one leg.

- Commands: the step r_s = R(psi) (v_x, v_y) T_cycle / 1.6 along the heading psi, which turns by yaw_rate per
  unit of walking time; the home offsets r_O,i turn with it and the base turns through each step to it.
"""

import dataclasses as dc
import math

import numpy as np

from hosc.model.naming import LEGS
from hosc.planning.trot import TROT_COMMAND_LIMITS, TrotConfig
from hosc.validation import check_choice, check_range


@dc.dataclass
class GaitConfig:
    # `walk`: the static walk of Sec. VII-A (hosc/planning/walk_plan.py), `trot`: the diagonal pairs in turn
    # (hosc/planning/trot.py, with the settings of `trot`; of the fields below it reads settle_duration, speed,
    # lateral_speed, yaw_rate and distance).
    kind: str = "walk"
    trot: TrotConfig = dc.field(default_factory=TrotConfig)
    # The static walk (plan.kind: walk; hosc/planning/walk_plan.py). Time on four feet before the first step [s].
    settle_duration: float = 0.5
    # Duration of one leg's swing [s] (t_step of Sec. VII-A) and of the four-leg shift before it [s].
    swing_duration: float = 0.5
    shift_duration: float = 0.5
    # Commanded mean speed forward [m/s], along the stance's heading (the world x axis at the start). Forward and
    # lateral speed together at most 1.6 x MAX_STEP_LENGTH per cycle of 4 x (swing_duration + shift_duration)
    # when the step is derived from them (0.06 m/s at the default durations).
    speed: float = 0.05
    # Commanded mean speed to the left of the heading [m/s] (negative: to the right), and turning rate about the
    # vertical [rad/s] (positive: to the left; at most MAX_TURN_PER_CYCLE per cycle, 0.1 rad/s at the default
    # durations). The base turns in the shifts, the footholds' home offsets turn with it.
    lateral_speed: float = 0.0
    yaw_rate: float = 0.0
    # The contact schedule the walk is laid out by (hosc.planning.gait.GAIT_SCHEDULES): `static_walk` is the paper's,
    # one leg at a time in the order LH, LF, RH, RF; docs/extending.md adds one of one's own.
    schedule: str = "static_walk"
    # Number of steps to walk; 0: as many as `distance` needs at the commanded speed.
    steps: int = 0
    # The step vector r_s along x [m]; 0 derives it from the speed (r_s = v T_cycle / 1.6). Fixing it keeps
    # the footholds when the swing duration changes (the paper's Fig. 4 experiment).
    step_length: float = 0.0
    # Distance to walk [m].
    distance: float = 2.0
    # Swing clearance h [m], and how far below the new foothold the swing ends [m].
    step_height: float = 0.05
    touchdown_depth: float = 0.01
    # How far [m] a foothold keeps from the terrain's edges (steps, the rough field's boxes, the slope's kinks):
    # the rule's foothold moves to the nearest one whose surface within this margin is one face, within
    # EDGE_SEARCH_RADIUS (8 cm) and the leg's reach. Twice the foot's radius plus a centimetre for where
    # it lands. No effect on flat ground and the stem.
    edge_margin: float = 0.04
    # Safety margin by which the support triangles are shrunk for the base way-points [m].
    support_margin: float = 0.04
    # ... and the margin [m] by which the zero-moment point (cart-table model) stays inside them while a leg is
    # nearly unloaded, at the start and end of each shift (0 to leave it free). A shift that decelerates onto
    # its way-point moves the ZMP past it by z_CoG / g times the deceleration, towards the triangle's edge,
    # just as Eq. (33) unloads the next swing leg. Flat ground only. Measured on FlatWalk on the estimate, 10
    # perturbed trials of the robustness campaign: 8 walk without the bound, 10 with 0.02 and with 0.04; with
    # 0.04 (and 0.03) the open-loop plan over virtual CAN fell (at 25 s), with 0.02 it walks.
    zmp_margin: float = 0.02
    # Replan at each touchdown from the measured (estimated) feet: the stop-and-go walk computes its next footholds
    # by the rule from where the feet are and its base way-points from the triangles they make, with the command
    # then in effect (the planner's velocity_command port, or speed, lateral_speed and yaw_rate); the continuous
    # base, planned once, shifts every later reference by the mean offset of the feet from their footholds. So
    # the plan's geometry holds around the feet where they are, also when the state estimate drifts (position is
    # unobservable) or a foot lands off target. false: the plan as built, open loop.
    anchor_to_feet: bool = True
    # How long after a touchdown the feet are measured for the continuous base's re-anchoring [s] (the stop-and-go
    # walk replans at the touchdown itself, when the shift after it starts).
    anchor_delay: float = 0.05
    # Start each swing trajectory at the swing foot's measured position just before lift-off rather than at its
    # planned foothold. A foot can sit a few millimetres off its reference at lift-off (it was measured at the
    # last touchdown, or shifted with the other feet by their mean offset); pressed into the ground by its
    # position loop, the swing leg then does not move while its predicted acceleration (Eq. 19) tilts the stance
    # forces.
    swing_from_measured: bool = True
    # Way-point of each swing: `intersection` (in the shrunk support triangles of this swing and, where they
    # intersect, the next one) or `own_triangle` (this swing's only, so the base can stay near the ridge).
    waypoint_rule: str = "intersection"
    # How the base moves: `stop_and_go` (Sec. VII-A: still during each swing, a minimum-jerk shift on four feet
    # between swings) or `continuous` (flat ground: one smooth trajectory through the whole walk that also moves
    # during the swings, its CoG inside each swing's support triangle and its ZMP inside the support polygon at
    # 9 samples of every phase, planned as one QP). Fast walks need `continuous`: a 0.3 s stop-and-go shift across the
    # diagonal accelerates the base so hard that its ZMP leaves the support triangle.
    base_motion: str = "stop_and_go"
    # Weight of the base's lateral distance from the terrain's ridge line (y = 0) against the body motion in
    # the way-point QP. On the tree stem the friction a three-foot stance needs grows quickly as the CoG moves
    # off the stem's axis (models/starleth/README.md); 0 on flat ground.
    ridge_weight: float = 0.0
    # Friction coefficient a three-foot stance may need at its way-point (0: not planned for): the way-point QP
    # keeps only way-points where some distribution of the stance's quasi-static reactions lies inside friction
    # pyramids of this coefficient (8 faces, inscribed in the cone), each foot pressing with at least
    # stance_min_normal_force, and (with stance_torque_ratio > 0) within the joints' torque limits. Where the QP
    # cannot meet them all it bounds only the step taken now, then drops the intersection rule for it, then (flat
    # ground) the ZMP bounds, each counted (metrics replan_horizon_relaxed, replan_intersection_relaxed,
    # replan_zmp_relaxed); a stance that still cannot is planned without these bounds and counted
    # (replan_friction_relaxed): it asks more friction or torque than the plan allows.
    stance_friction: float = 0.0
    # The least normal force [N] of each foot of a three-foot stance, with stance_friction or stance_torque_ratio
    # > 0.
    stance_min_normal_force: float = 0.0
    # Share of each joint's torque limit that the stance's quasi-static joint torques -J_i^T f_i may use (0: not
    # planned for), each stance leg's Jacobian taken where the base is as the QP is set up, then again where its
    # solution puts the base, in the stance's attitude (the leg's own weight left out).
    stance_torque_ratio: float = 0.0

    def validate(self, prefix: str = "gait") -> None:
        check_choice(f"{prefix}.kind", self.kind, GAIT_KINDS)
        if self.kind == "trot":
            self.trot.validate(f"{prefix}.trot")
            check_range(f"{prefix}.settle_duration", self.settle_duration, 0.0, 100.0)
            for i, (field, value) in enumerate((("speed", self.speed), ("lateral_speed", self.lateral_speed))):
                limit = float(TROT_COMMAND_LIMITS[i])
                check_range(f"{prefix}.{field}", value, -limit, limit)
            limit = float(TROT_COMMAND_LIMITS[2])
            check_range(f"{prefix}.yaw_rate", self.yaw_rate, -limit, limit)
            check_range(f"{prefix}.distance", self.distance, 0.0, 100.0)
            return
        check_range(f"{prefix}.swing_duration", self.swing_duration, 0.0, 5.0, low_open=True)
        check_range(f"{prefix}.shift_duration", self.shift_duration, 0.0, 5.0, low_open=True)
        check_range(f"{prefix}.settle_duration", self.settle_duration, 0.0, 100.0)
        check_range(f"{prefix}.speed", self.speed, 0.0, 0.5)
        check_range(f"{prefix}.lateral_speed", self.lateral_speed, -0.5, 0.5)
        cycle = len(LEGS) * (self.swing_duration + self.shift_duration)
        fastest, fastest_lateral, fastest_turn = CommandLimits(self)
        check_range(
            f"{prefix}.yaw_rate",
            self.yaw_rate,
            -fastest_turn,
            fastest_turn,
            bounds_from=f"{prefix}.swing_duration and {prefix}.shift_duration",
        )
        if not (isinstance(self.steps, int) and 0 <= self.steps <= 10000):
            raise ValueError(
                f"{prefix}.steps={self.steps!r} is out of range; allowed: an integer, 0 <= {prefix}.steps <= 10000"
            )
        if self.steps == 0 and self.step_length == 0 and self.speed == 0 and self.lateral_speed == 0:
            raise ValueError(
                f"{prefix}.steps=0 walks until {prefix}.distance is covered, which {prefix}.speed=0 and "
                f"{prefix}.lateral_speed=0 never do; allowed: {prefix}.steps >= 1 (e.g. for turning in place)"
            )
        if self.step_length == 0:
            if self.lateral_speed == 0 and self.speed > fastest * (1 + 1e-9):  # the bound allowed despite rounding
                raise ValueError(
                    f"{prefix}.speed={self.speed!r} is out of range for {prefix}.swing_duration="
                    f"{self.swing_duration!r} and {prefix}.shift_duration={self.shift_duration!r}; allowed: "
                    f"0 <= {prefix}.speed <= {fastest:.3f} m/s (a cycle of {cycle:g} s advances 1.6 step lengths, "
                    f"and steps longer than {MAX_STEP_LENGTH} m saturate the joints); shorter swings and shifts "
                    f"allow more, e.g. 0.1 m/s with {prefix}.swing_duration: 0.3, {prefix}.shift_duration: 0.3 and "
                    f"{prefix}.base_motion: continuous"
                )
            if math.hypot(self.speed / fastest, self.lateral_speed / fastest_lateral) > 1 + 1e-9:
                raise ValueError(
                    f"{prefix}.speed={self.speed!r} with {prefix}.lateral_speed={self.lateral_speed!r} is out of "
                    f"range for {prefix}.swing_duration={self.swing_duration!r} and {prefix}.shift_duration="
                    f"{self.shift_duration!r}; allowed: (speed / {fastest:.3f})^2 + (lateral_speed / "
                    f"{fastest_lateral:.3f})^2 <= 1 [m/s] (steps of at most {MAX_STEP_LENGTH} m forward and "
                    f"{MAX_LATERAL_STEP} m sideways)"
                )
        check_range(f"{prefix}.distance", self.distance, 0.0, 100.0)
        check_range(f"{prefix}.step_length", self.step_length, 0.0, 0.3)
        check_range(f"{prefix}.step_height", self.step_height, 0.0, 0.2)
        check_range(f"{prefix}.touchdown_depth", self.touchdown_depth, 0.0, 0.05)
        check_range(f"{prefix}.edge_margin", self.edge_margin, 0.0, 0.1)
        check_range(f"{prefix}.support_margin", self.support_margin, 0.0, 0.15)
        check_range(f"{prefix}.zmp_margin", self.zmp_margin, 0.0, 0.15)
        check_range(
            f"{prefix}.anchor_delay",
            self.anchor_delay,
            0.0,
            self.shift_duration,
            bounds_from=f"{prefix}.shift_duration",
        )
        check_range(f"{prefix}.ridge_weight", self.ridge_weight, 0.0, 1e4)
        check_range(f"{prefix}.stance_friction", self.stance_friction, 0.0, 2.0)
        check_range(f"{prefix}.stance_min_normal_force", self.stance_min_normal_force, 0.0, 100.0)
        check_range(f"{prefix}.stance_torque_ratio", self.stance_torque_ratio, 0.0, 1.0)
        check_choice(f"{prefix}.waypoint_rule", self.waypoint_rule, ("intersection", "own_triangle"))
        check_choice(f"{prefix}.base_motion", self.base_motion, BASE_MOTIONS)
        check_choice(f"{prefix}.schedule", self.schedule, tuple(GAIT_SCHEDULES))
        if self.base_motion == "stop_and_go" and self.shift_duration < STOP_AND_GO_MIN_SHIFT:
            raise ValueError(
                f"{prefix}.shift_duration={self.shift_duration!r} is out of range for {prefix}.base_motion="
                f"'stop_and_go'; allowed: {prefix}.shift_duration >= {STOP_AND_GO_MIN_SHIFT} s, or "
                f"{prefix}.base_motion: continuous on flat ground (shorter stop-and-go shifts accelerate the base "
                f"across the support's diagonal hard enough that the feet slip: every such walk tried fell)"
            )


FOOTFALL_ORDER = ("LH", "LF", "RH", "RF")

GAIT_KINDS = ("walk", "trot")


BASE_MOTIONS = ("stop_and_go", "continuous")


# The shortest shift [s] of the stop-and-go base. Measured on FlatWalk: 0.5 s shifts walk (at 0.05 m/s the base
# accelerates at up to 2.2 m/s^2); stop-and-go shifts of 0.4 s fell at 0.06 and 0.075 m/s (3.4 and 4.0 m/s^2, the
# feet slipping 7 and 11 cm), of 0.3 s at 0.08 and 0.1 m/s, while the continuous base walked each of these gaits.
STOP_AND_GO_MIN_SHIFT = 0.5


# The largest turn of the stance per cycle of four steps [rad] (gait.yaw_rate): each foot of the home stance
# (0.31 m from its centre) then moves 12 cm per step, half as far as at the fastest speed.
MAX_TURN_PER_CYCLE = 0.4


# The longest step r_s [m] FlatWalk's stance carries without saturating a joint: measured at the default
# durations, 0.15 m steps walk 1 m with no saturated tick, 0.175 m saturates on 143 ticks and slips 12 mm, 0.2 m
# saturates and falls.
MAX_STEP_LENGTH = 0.15


# ... and sideways [m]: measured on SideStep (0.3 m to the left) at the default durations, steps of 0.05 m
# (0.02 m/s) walk with 0.5 mm of slip, steps of 0.075 m (0.03 m/s) saturate the hip abduction and fall.
MAX_LATERAL_STEP = 0.05


def CommandLimits(gait: GaitConfig) -> np.ndarray:
    """The largest forward and lateral speed [m/s] and yaw rate [rad/s] the gait's durations allow, each alone
    (forward and lateral together within the ellipse they span); a trot's, TROT_COMMAND_LIMITS."""
    if gait.kind == "trot":
        return TROT_COMMAND_LIMITS.copy()
    cycle = len(LEGS) * (gait.swing_duration + gait.shift_duration)
    return np.array([1.6 * MAX_STEP_LENGTH / cycle, 1.6 * MAX_LATERAL_STEP / cycle, MAX_TURN_PER_CYCLE / cycle])


@dc.dataclass(frozen=True)
class Phase:
    """A phase of a contact schedule: a `shift` with every leg in support (Eq. 33 loading the legs that landed just
    before it and unloading those that lift right after it) or a `swing` of the legs in `legs`."""

    kind: str
    duration: float  # [s]
    legs: tuple[int, ...] = ()  # the legs out of support (indices into LEGS)
    landed_legs: tuple[int, ...] = ()
    next_legs: tuple[int, ...] = ()


# The contact schedules a walk may be laid out by, by name (gait.schedule), registered with register_schedule.
GAIT_SCHEDULES: dict[str, type] = {}


def register_schedule(cls: type) -> type:
    """Class decorator: makes the schedule choosable by its name as gait.schedule."""
    if not getattr(cls, "name", None):
        raise ValueError(f"{cls.__name__} needs a name to be registered as a gait schedule")
    GAIT_SCHEDULES[cls.name] = cls
    return cls


@register_schedule
class StaticWalkSchedule:
    """The paper's static walk (Sec. VII-A) as a contact schedule: step k is a shift on four feet, then the swing of
    one leg, in FOOTFALL_ORDER; the walk ends with a shift that loads the last leg.

    A plan laid out by it has the settling hold as segment 0, step k's shift and swing as segments 1 + 2k and
    2 + 2k, then the last shift and the final hold.
    """

    name = "static_walk"

    def __init__(self, gait: GaitConfig):
        self.gait = gait
        self._order = tuple(LEGS.index(leg) for leg in FOOTFALL_ORDER)

    def swing_legs(self, step: int) -> tuple[int, ...]:
        """The legs (indices into LEGS) that swing in step `step` (0 first)."""
        return (self._order[step % len(self._order)],)

    def step_phases(self, step: int) -> tuple[Phase, Phase]:
        """Step `step`'s shift and swing."""
        legs = self.swing_legs(step)
        landed = self.swing_legs(step - 1) if step > 0 else ()
        shift = Phase("shift", self.gait.shift_duration, landed_legs=landed, next_legs=legs)
        return shift, Phase("swing", self.gait.swing_duration, legs=legs)

    def final_phase(self, steps: int) -> Phase:
        """The shift after the last of `steps` steps."""
        return Phase("shift", self.gait.shift_duration, landed_legs=self.swing_legs(steps - 1) if steps else ())

    @staticmethod
    def swing_segment(step: int) -> int:
        """The index of step `step`'s swing among a plan's segments."""
        return 2 + 2 * step

    @staticmethod
    def step_of_segment(index: int) -> int:
        """The step whose shift or swing segment `index` is (0 for the settling hold)."""
        return max(index - 1, 0) // 2

    def step_duration(self) -> float:
        """The time of one step, its shift and its swing [s]."""
        return self.gait.shift_duration + self.gait.swing_duration
