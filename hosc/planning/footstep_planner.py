"""The static walk of the paper's Sec. VII-A: footholds, main-body way-points and swing trajectories.

Footfall order LH, LF, RH, RF, one leg at a time, with a four-leg shift of the base between swings.

- Next foothold of the swing leg i: r_F,i+ = r_c- + r_s + r_O,i, with r_c- the centroid of the four feet before
  the step, r_s the step vector and r_O,i the leg's offset in the home stance; the heights come from the
  terrain (on the stem the foot lands on its surface). This converges to the staggered pattern, with the
  centroid advancing 0.4 r_s per step, so r_s = v T_cycle / 1.6 for a commanded speed v. A step that would take
  the foot out of the leg's reach is shortened (and counted in `shortened_steps`).
- Base way-points: for the next three steps k, w_k lies in the support triangle of swing k shrunk by a safety
  margin, and also in that of swing k+1 where the two intersect, and the way-points minimize the body motion
  sum |w_k - w_k-1|^2 (a small QP in MathematicalProgram). In the LH, LF, RH, RF order the triangles of a
  front swing and the following diagonal hind swing only share an edge, so there the base crosses the
  diagonal in the four-leg shift between them (counted in `diagonal_shifts`). On the tree stem a further cost
  keeps the way-points near the stem's ridge line (gait.ridge_weight), where a three-foot stance needs less
  friction than off to the side: that is how the planner keeps the required friction low as well as the
  stability margin. `waypoint_friction` holds the friction Eq. (29) needs quasi-statically at each way-point
  (StaticTangentialFriction); on StemWalk's stem the ridge cost lowers its median from 0.49 to 0.46 and its
  largest value, at the first step from the symmetric stance, from 0.62 to 0.60. The points of least friction
  lie near each triangle's two-foot edge (0.41 on this stem), but they are 0.2-0.3 m apart from one stance to
  the next, and a planner that went there loaded the feet so unevenly on the stem that the 19 N m joints
  saturated in the first shift and the robot fell, so the plan stays near the ridge.
- ZMP bounds (gait.zmp_margin, flat ground): the base's minimum-jerk shift decelerates hardest near its end,
  and in the cart-table model its zero-moment point is w_k-1 + (b(s) - z b''(s) / g) (w_k - w_k-1), which
  overshoots the way-point by up to 60 % of the shift towards the triangle's edge just as Eq. (33) unloads the
  next swing leg. That left the opposite foot with a few newtons at lift-off, and a lightly loaded foot slips:
  on the state estimate, the slipping foot's kinematics kicked the velocity estimate by 4-5 cm/s, and the robot
  tipped over the diagonal. So the QP also keeps the ZMP zmp_margin inside the next swing's triangle over the
  last quarter of each shift and inside the previous swing's over the first quarter (where the landed leg is
  still nearly unloaded), sampled at ZMP_PHASES; these constraints are linear in consecutive way-points. If
  they cannot be met the way-points are planned without them (counted in `zmp_relaxed_steps`).
- Friction- and torque-aware way-points (gait.stance_friction, gait.stance_torque_ratio; any terrain): the QP
  also carries, for each three-foot stance, the feet's reactions f_i (per unit weight) as variables, which must
  hold the robot up with the CoG above w (sum f_i = e_z, sum p_i x f_i = w x e_z: linear in f and w), lie in
  friction pyramids of gait.stance_friction, press with gait.stance_min_normal_force and ask each stance joint
  at most gait.stance_torque_ratio of its torque limit quasi-statically (tau_i = -J_i^T f_i). So a way-point is
  kept only where some distribution, such as the controller's torque-limited one, can stand the stance. The
  torques are linearized at the leg's foot centre, not at its contact point a foot radius below it: the
  difference is the moment of the tangential reaction about the centre, at most FOOT_RADIUS |f_t| on any joint
  (StemWalk: 0.015 m x 0.5 x the 75 N a foot of a three-foot stance carries on average, 0.6 N m, 3 % of the
  19 N m limits, inside the 10 % that its stance_torque_ratio 0.9 keeps). Where the bounds cannot all be met the
  QP sheds them in a fixed order, each step counted (attributes, and the run's replan_* metrics): the later
  stances of the horizon (`horizon_relaxed_steps`: only the step taken now is bounded), then the intersection
  rule for that step (`intersection_relaxed_steps`: its way-point may lie outside the next swing's triangle,
  the four-foot shift after the swing crossing into it); where even the first stance cannot be bounded so on
  flat ground, the ZMP bounds go and the stance bounds stay (`zmp_relaxed_steps`, the same order tried again
  from all the horizon's stances); a stance that no way-point lets stand even so is planned without the stance
  bounds (`friction_relaxed_steps`, the metric replan_friction_relaxed). The torque maps are taken where the
  base is when the QP is set up (or, a foot being out of the legs' reach from there, above the stance feet's
  centroid), then again where the solution puts it (keeping the first where a foot is out of reach from
  there); a stance out of reach from both keeps its friction and normal-force bounds without the torques
  (`torque_unmapped_steps`, counted for the step taken now).
- Continuous base (gait.base_motion: continuous, flat ground): instead of standing still during each swing and
  shifting between way-points, the base follows one trajectory through the whole walk, a quintic per phase with
  position, velocity and acceleration continuous at the phase boundaries, from one QP (ContinuousBaseKnots): the
  CoG inside each swing's support triangle shrunk by support_margin, the cart-table ZMP inside the support
  polygon shrunk by zmp_margin (in the triangle of the loaded feet while Eq. 33 leaves a foot nearly unloaded),
  the squared acceleration least. A stop-and-go shift of 0.3 s across the diagonal accelerates the base at up to
  7.6 m/s^2 at 0.1 m/s; the continuous base at 1.5 m/s^2, and that walk holds its feet.
- Swing trajectory (Sec. VII-A with errata 1): r(t) = r- + (r+ - r-)(1/2 - 1/2 cos(pi t / T)) horizontally, and
  a clearance h sin^2(pi t / T) vertically, ending `touchdown_depth` below the foothold so that the foot is
  pressed onto the ground when it becomes a support foot.
- Load progress: each shift is a support change of Eq. (33) (the leg that just landed is loaded, the next
  swing leg unloaded); the controller computes x from the base's progress between the way-points.
- Replanning at every touchdown (gait.anchor_to_feet, stop-and-go): the plan made when the system is built is
  only a forecast. At each touchdown the planner measures the four feet from the `state` input (the
  controller's state, estimated or true), computes the next footholds by the rule from them (turned to the
  commanded heading, with the terrain's heights, lowered by the stance's mean sinking into the ground) with the
  velocity command then in effect (the `velocity_command` input port, or the gait's speed, lateral_speed and
  yaw_rate), and re-solves the way-point QP over the triangles they make. The replanned positions of the shift
  under way and the next segments are state (a window of WINDOW_ROWS segments). With the state estimate, whose
  position drifts (it is unobservable), a plan fixed in the world would shrink the support margins by the drift
  accumulated since each foot landed. On the tree stem the measured feet count only along its axis, as a
  lateral or vertical offset would take the footholds off its surface. The continuous base (planned once as a
  whole) is instead re-anchored: every later reference shifts by the mean offset of the feet from their planned
  footholds.
- Commands: the step r_s = R(psi) (v_x, v_y) T_cycle / 1.6 along the heading psi, which turns by yaw_rate per
  unit of walking time; the home offsets r_O,i turn with it and the base turns through each step to it.
"""

import bisect
import dataclasses as dc
import math

import numpy as np
import scipy.spatial
from pydrake.math import RollPitchYaw
from pydrake.solvers import ClarabelSolver, MathematicalProgram, Solve

from hosc.forces.contact_forces import ContactFrames, StaticTangentialFriction
from hosc.linalg import rotation_from_wxyz
from hosc.model.leg_kinematics import (
    feet_positions_and_jacobians_in_base,
    hip_position_in_base,
    leg_inverse_kinematics,
)
from hosc.model.naming import LEGS, NUM_POSITIONS, NUM_VELOCITIES
from hosc.model.starleth import FOOT_RADIUS
from hosc.model.terrain import BOX_KINDS, Terrain
from hosc.planning import reference_kernels
from hosc.planning.balance_plan import BalancePlan, MinimumJerkBlend, Segment
from hosc.planning.references import (
    SWING_FOOT_REFERENCE_SIZE,
    base_reference,
    foot_reference_slices,
    legs_mask,
    load_transition,
)
from hosc.validation import check_choice, check_range


@dc.dataclass
class GaitConfig:
    # The static walk (plan.kind: walk; hosc/planning/footstep_planner.py). Time on four feet before the first step [s].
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
        check_range(f"{prefix}.swing_duration", self.swing_duration, 0.0, 5.0, low_open=True)
        check_range(f"{prefix}.shift_duration", self.shift_duration, 0.0, 5.0, low_open=True)
        check_range(f"{prefix}.settle_duration", self.settle_duration, 0.0, 100.0)
        check_range(f"{prefix}.speed", self.speed, 0.0, 0.5)
        check_range(f"{prefix}.lateral_speed", self.lateral_speed, -0.5, 0.5)
        cycle = len(LEGS) * (self.swing_duration + self.shift_duration)
        fastest, fastest_lateral, fastest_turn = CommandLimits(self)
        check_range(f"{prefix}.yaw_rate", self.yaw_rate, -fastest_turn, fastest_turn)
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
        check_range(f"{prefix}.anchor_delay", self.anchor_delay, 0.0, self.shift_duration)
        check_range(f"{prefix}.ridge_weight", self.ridge_weight, 0.0, 1e4)
        check_range(f"{prefix}.stance_friction", self.stance_friction, 0.0, 2.0)
        check_range(f"{prefix}.stance_min_normal_force", self.stance_min_normal_force, 0.0, 100.0)
        check_range(f"{prefix}.stance_torque_ratio", self.stance_torque_ratio, 0.0, 1.0)
        check_choice(f"{prefix}.waypoint_rule", self.waypoint_rule, ("intersection", "own_triangle"))
        check_choice(f"{prefix}.base_motion", self.base_motion, BASE_MOTIONS)
        if self.base_motion == "stop_and_go" and self.shift_duration < STOP_AND_GO_MIN_SHIFT:
            raise ValueError(
                f"{prefix}.shift_duration={self.shift_duration!r} is out of range for {prefix}.base_motion="
                f"'stop_and_go'; allowed: {prefix}.shift_duration >= {STOP_AND_GO_MIN_SHIFT} s, or "
                f"{prefix}.base_motion: continuous on flat ground (shorter stop-and-go shifts accelerate the base "
                f"across the support's diagonal hard enough that the feet slip: every such walk tried fell)"
            )


FOOTFALL_ORDER = ("LH", "LF", "RH", "RF")
BASE_MOTIONS = ("stop_and_go", "continuous")
# The shortest shift [s] of the stop-and-go base. Measured on FlatWalk: 0.5 s shifts walk (at 0.05 m/s the base
# accelerates at up to 2.2 m/s^2); stop-and-go shifts of 0.4 s fell at 0.06 and 0.075 m/s (3.4 and 4.0 m/s^2, the
# feet slipping 7 and 11 cm), of 0.3 s at 0.08 and 0.1 m/s, while the continuous base walked each of these gaits.
STOP_AND_GO_MIN_SHIFT = 0.5
# The largest turn of the stance per cycle of four steps [rad] (gait.yaw_rate): each foot of the home stance
# (0.31 m from its centre) then moves 12 cm per step, half as far as at the fastest speed.
MAX_TURN_PER_CYCLE = 0.4
# gait.base_motion continuous: samples per phase at which the CoG and the ZMP are bounded, and the fractions of a
# shift's time at its start and end during which the leg that just landed, or lifts next, carries at most half
# its four-foot share (Eq. 33 blended by the elapsed time, x < 1/4 or x > 3/4), so that the ZMP is held in the
# three loaded feet's triangle.
CONTINUOUS_SAMPLES = 9
CONTINUOUS_UNLOADED_FRACTION = 0.25
GRAVITY = 9.81
# Phases of a shift at which its ZMP is bounded: early, while the leg that just landed still carries little
# (x < 1/8 of Eq. 33), in the previous swing's triangle; late, while the next swing leg does, in its own.
ZMP_PHASES = (0.0, 0.05, 0.1, 0.15, 0.2, 0.25, 0.75, 0.8, 0.85, 0.9, 0.95, 1.0)
# s: how often the planner looks for a touchdown to replan (or re-anchor) on and for a swing about to start (the
# controller's period)
CHECK_PERIOD = 0.0025
LIFT_OFF_LEAD = 0.005  # s: how long before a swing its foot is measured (the foot is unloaded and at rest)
MAX_REACH = 0.38  # m, hip to foot centre; the segments are 2 x 0.2 m
# How far from its hip the base's height keeps a foot on the box terrains [m]: short of MAX_REACH, so that a leg
# keeps a bent knee (a straight one is singular for the swing's inverse kinematics) within its tracking errors.
BASE_REACH = 0.36
# A swing's clearance over a box terrain: checked at 63 instants of its path (every 1/64 of the swing; the foot
# moves at most 0.15 m / 64 * pi / 2 = 3.7 mm between them, a quarter of its radius), at most GaitConfig's largest
# step_height, to 0.2 m / 2^12 = 0.05 mm.
SWING_CLEARANCE_SAMPLES = np.linspace(0.0, 1.0, 65)[1:-1]
MAX_SWING_HEIGHT = 0.2
SWING_HEIGHT_BISECTIONS = 12
EDGE_SEARCH_RADIUS = 0.08  # m, how far a foothold may move off an edge (gait.edge_margin): about half a step
# The longest step r_s [m] FlatWalk's stance carries without saturating a joint: measured at the default
# durations, 0.15 m steps walk 1 m with no saturated tick, 0.175 m saturates on 143 ticks and slips 12 mm, 0.2 m
# saturates and falls.
MAX_STEP_LENGTH = 0.15
# ... and sideways [m]: measured on SideStep (0.3 m to the left) at the default durations, steps of 0.05 m
# (0.02 m/s) walk with 0.5 mm of slip, steps of 0.075 m (0.03 m/s) saturate the hip abduction and fall.
MAX_LATERAL_STEP = 0.05
# The replanned positions a walk keeps in its state: the shift under way and the swing after it, and the
# forecast of the next shift and swing, which a replan that finds no way-points keeps.
WINDOW_ROWS = 4
# The run's replan counts (metrics) in the order of their discrete state, each with the planner's attribute that
# counts the same relaxation in the way-point QP (see the module's docstring), if any.
REPLAN_COUNTS = {
    "replan_zmp_relaxed": "zmp_relaxed_steps",
    "replan_infeasible": None,
    "replan_friction_relaxed": "friction_relaxed_steps",
    "replan_horizon_relaxed": "horizon_relaxed_steps",
    "replan_intersection_relaxed": "intersection_relaxed_steps",
    "replan_torque_unmapped": "torque_unmapped_steps",
}


def ShrunkTriangle(vertices: np.ndarray, margin: float) -> tuple[np.ndarray, np.ndarray]:
    """Half-planes A p <= b of the triangle (3 x 2 vertices) moved inwards by `margin`."""
    centroid = vertices.mean(axis=0)
    A, b = [], []
    for i in range(3):
        p, q = vertices[i], vertices[(i + 1) % 3]
        edge = q - p
        normal = np.array([edge[1], -edge[0]]) / np.linalg.norm(edge)
        if normal @ (centroid - p) > 0:
            normal = -normal  # outward
        A.append(normal)
        b.append(normal @ p - margin)
    return np.array(A), np.array(b)


def _Intersection(first, second):
    """The stacked half-planes of two shrunk triangles, or None if they do not intersect."""
    A, b = np.vstack([first[0], second[0]]), np.concatenate([first[1], second[1]])
    prog = MathematicalProgram()
    p = prog.NewContinuousVariables(2, "p")
    prog.AddLinearConstraint(A, -np.inf * np.ones(6), b, p)
    return (A, b) if Solve(prog).is_success() else None


# The quintic Hermite basis: row j is the j-th basis function (for p0, T v0, T^2 a0, p1, T v1, T^2 a1) in the
# monomials 1, s, ..., s^5.
_QUINTIC_BASIS = np.array(
    [
        [1, 0, 0, -10, 15, -6],
        [0, 1, 0, -6, 8, -3],
        [0, 0, 0.5, -1.5, 1.5, -0.5],
        [0, 0, 0, 10, -15, 6],
        [0, 0, 0, -4, 7, -3],
        [0, 0, 0, 0.5, -1, 0.5],
    ]
)


def QuinticHermite(s: float, T: float) -> np.ndarray:
    """(3, 6): position, velocity and acceleration at phase s in [0, 1] of a quintic over a duration T, as linear
    maps of its end conditions (p0, v0, a0, p1, v1, a1): the rows apply to each coordinate alike."""
    powers = np.array([s**k for k in range(6)])
    d_powers = np.array([k * s ** (k - 1) if k >= 1 else 0.0 for k in range(6)])
    dd_powers = np.array([k * (k - 1) * s ** (k - 2) if k >= 2 else 0.0 for k in range(6)])
    basis = _QUINTIC_BASIS
    scale = np.array([1.0, T, T * T, 1.0, T, T * T])
    return np.vstack([basis @ powers, basis @ d_powers / T, basis @ dd_powers / T**2]) * scale


def _HalfPlanes(points: np.ndarray, margin: float) -> tuple[np.ndarray, np.ndarray]:
    """A p <= b of the convex hull of 2-D points moved inwards by `margin`."""
    hull = scipy.spatial.ConvexHull(points)
    return hull.equations[:, :2], -hull.equations[:, 2] - margin


def _PlanarMap(row: np.ndarray) -> np.ndarray:
    """(2, 12): a QuinticHermite row applied to x and y of [knot k; knot k + 1], each knot laid out as
    (p_x, p_y, v_x, v_y, a_x, a_y)."""
    P = np.zeros((2, 12))
    for axis in range(2):
        P[axis, axis::2] = row
    return P


def ContinuousBaseKnots(
    phases, start: np.ndarray, end: np.ndarray, height: float, *, support_margin: float, zmp_margin: float
):
    """The base's horizontal position, velocity and acceleration (each 2) at every phase boundary of the walk, one
    quintic per phase between them, from one QP (gait.base_motion: continuous).

    phases: (duration, kind, polygons) per phase in order, kind "swing" with polygons (triangle,) of the three
    support feet, or "shift" with (feet, early, late): the four feet (4 x 2), and the triangles (3 x 2 or None)
    of the loaded feet at its start and end. The walk starts at `start` at rest and ends at `end` at rest; at every
    sample the CoG (the base) lies in each swing's triangle shrunk by support_margin, the ZMP of the cart-table
    model p - (height / g) p_dd inside the support polygon shrunk by zmp_margin (in a shift's first and last
    CONTINUOUS_UNLOADED_FRACTION inside the loaded feet's triangle), and the squared acceleration integrated over
    the walk is least. Returns (K + 1, 3, 2) knots, or None if no such trajectory exists.
    """
    prog = MathematicalProgram()
    knots = prog.NewContinuousVariables(len(phases) + 1, 6, "knot")  # per knot (p, v, a), each (x, y)
    prog.AddBoundingBoxConstraint(np.concatenate([start, np.zeros(4)]), np.concatenate([start, np.zeros(4)]), knots[0])
    prog.AddBoundingBoxConstraint(np.concatenate([end, np.zeros(4)]), np.concatenate([end, np.zeros(4)]), knots[-1])
    zmp_scale = height / GRAVITY
    for k, (T, kind, polygons) in enumerate(phases):
        variables = np.concatenate([knots[k], knots[k + 1]])
        if kind == "swing":
            (triangle,) = polygons
            bounds = [("cog", ShrunkTriangle(triangle, support_margin), 0.0, 1.0)]
            bounds.append(("zmp", ShrunkTriangle(triangle, zmp_margin), 0.0, 1.0))
        else:
            feet, early, late = polygons
            bounds = [("zmp", _HalfPlanes(feet, zmp_margin), 0.0, 1.0)]
            if early is not None:
                bounds.append(("zmp", ShrunkTriangle(early, zmp_margin), 0.0, CONTINUOUS_UNLOADED_FRACTION))
            if late is not None:
                bounds.append(("zmp", ShrunkTriangle(late, zmp_margin), 1.0 - CONTINUOUS_UNLOADED_FRACTION, 1.0))
        hessian = np.zeros((12, 12))
        for phase in np.linspace(0.0, 1.0, CONTINUOUS_SAMPLES):
            H = QuinticHermite(phase, T)
            # Maps from [knot k; knot k + 1] to the 2-D CoG, ZMP and acceleration at this phase.
            cog, zmp, acceleration = (_PlanarMap(row) for row in (H[0], H[0] - zmp_scale * H[2], H[2]))
            for what, (A, b), lo, hi in bounds:
                if lo - 1e-9 <= phase <= hi + 1e-9:
                    P = cog if what == "cog" else zmp
                    prog.AddLinearConstraint(A @ P, np.full(len(b), -np.inf), b, variables)
            # The integral of |p_dd|^2 by the samples (trapezoid weights), one cost per phase.
            weight = T / (CONTINUOUS_SAMPLES - 1) * (0.5 if phase in (0.0, 1.0) else 1.0)
            hessian += 2.0 * weight * acceleration.T @ acceleration
        prog.AddQuadraticCost(hessian, np.zeros(12), variables, is_convex=True)
    result = ClarabelSolver().Solve(prog)
    if not result.is_success():
        return None
    return result.GetSolution(knots).reshape(-1, 3, 2)


def CommandLimits(gait: GaitConfig) -> np.ndarray:
    """The largest forward and lateral speed [m/s] and yaw rate [rad/s] the gait's durations allow, each alone
    (forward and lateral together within the ellipse they span)."""
    cycle = len(LEGS) * (gait.swing_duration + gait.shift_duration)
    return np.array([1.6 * MAX_STEP_LENGTH / cycle, 1.6 * MAX_LATERAL_STEP / cycle, MAX_TURN_PER_CYCLE / cycle])


def PlanarRotation(angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s], [s, c]])


def StanceHeading(feet_xy: np.ndarray, offsets) -> float:
    """The heading [rad] of a four-foot stance: the rotation that best maps the home stance's offsets r_O,i onto
    the feet about their centre (least squares, as in Kabsch's method in the plane)."""
    d = feet_xy - feet_xy.mean(axis=0)
    o = np.asarray(offsets)
    return math.atan2(float(np.sum(o[:, 0] * d[:, 1] - o[:, 1] * d[:, 0])), float(np.sum(o * d)))


def SupportMargin(point: np.ndarray, vertices: np.ndarray) -> float:
    """Signed distance of a 2-D point inside the triangle (negative outside)."""
    A, b = ShrunkTriangle(vertices, 0.0)
    return float(np.min(b - A @ point))


class FootstepPlanner(BalancePlan):
    """Support state, base and swing-foot references and load transitions of the static walk.

    .. pydrake_system::

        name: FootstepPlanner
        input_ports:
        - state
        - velocity_command
        output_ports:
        - support_state
        - base_references
        - swing_foot_references
        - load_transition
        - references
        - anchor_offset

    A plan for the whole walk is made when the system is built, on the known terrain, with the receding
    three-step way-point QP above; the stop-and-go walk replans its next steps from the measured feet at each
    touchdown, the continuous base is re-anchored to them (see above; the `state` input is the controller's
    [q; v], read only for that). `velocity_command` (forward, lateral [m/s], yaw rate [rad/s]) takes effect at
    the next replan; unconnected, the gait's speed, lateral_speed and yaw_rate. `anchor_offset()` is the
    continuous base's current shift (zero for the replanned walk), `ReplanStatistics(context)` the run's replan
    counts.
    """

    def __init__(
        self,
        *,
        config: GaitConfig,
        base_position: np.ndarray,
        foot_positions: np.ndarray,
        terrain: Terrain,
        home_stance: tuple[float, float] = (0.50, 0.37),
        foot_weighting: str = "fixed",
        robot_weight: float | None = None,
        torque_limits: np.ndarray | None = None,
    ):
        """home_stance: (length, width) [m] of the home position that defines the offsets r_O,i.
        foot_weighting: the controller's controller.foot_weighting, for the planned friction figures.
        robot_weight: the robot's weight [N], which gait.stance_min_normal_force is a share of (needed then).
        torque_limits: the joints' torque limits [N m] (12, JOINTS order), for gait.stance_torque_ratio."""
        if config.stance_friction > 0 and config.stance_min_normal_force > 0 and not robot_weight:
            raise ValueError("gait.stance_min_normal_force needs the robot's weight: pass robot_weight")
        if config.stance_torque_ratio > 0 and (not robot_weight or torque_limits is None):
            raise ValueError("gait.stance_torque_ratio needs the robot's weight and torque limits")
        self._robot_weight = robot_weight
        self._torque_limits = None if torque_limits is None else np.asarray(torque_limits, dtype=float).reshape(4, 3)
        if config.base_motion == "continuous" and terrain.kind != "flat":
            raise ValueError(
                f"gait.base_motion='continuous' is for flat ground (its ZMP model); terrain.kind={terrain.kind!r} "
                "needs gait.base_motion='stop_and_go'"
            )
        self._gait = config
        self._home_stance = home_stance
        self._terrain = terrain
        self._foot_weighting = foot_weighting
        self.shortened_steps = 0
        self.edge_moved_footholds = 0  # footholds moved off the terrain's edges (gait.edge_margin)
        self.capped_swing_heights = 0  # swings whose clearance over the terrain needs more than MAX_SWING_HEIGHT
        self.edge_footholds = 0  # footholds left near an edge, no clear one being within reach and the search
        self.diagonal_shifts = 0
        # The plan as built's relaxations of the way-point QP (see above), counted by step.
        self.zmp_relaxed_steps = 0  # steps whose way-points could not keep the ZMP bounds (gait.zmp_margin)
        # steps whose way-points could not keep their stances within gait.stance_friction
        self.friction_relaxed_steps = 0
        self.horizon_relaxed_steps = 0  # the stance bounds kept for the step taken now only
        self.intersection_relaxed_steps = 0  # ... and only outside the next swing's triangle
        self.torque_unmapped_steps = 0  # the step's stance without its torque bounds (a foot out of reach)
        self.footholds: list[np.ndarray] = []  # foot centres (4 x 3) after each step
        self.swing_legs: list[int] = []
        self.waypoints: list[np.ndarray] = []
        # The friction Eq. (29) needs, quasi-statically, with the CoG above each way-point (the base stands for
        # the CoG; StaticTangentialFriction): what the plan asks of the terrain before any dynamics.
        self.waypoint_friction: list[float] = []
        super().__init__(config=config, base_position=base_position, foot_positions=foot_positions)
        self._state = self.DeclareVectorInputPort("state", NUM_POSITIONS + NUM_VELOCITIES)
        # A segment's index by identity: list.index would compare the dataclasses field by field (about 2 us a
        # segment, and the references are evaluated every controller tick).
        self._index_of = {id(segment): i for i, segment in enumerate(self.segments)}
        self._references_of = []
        for feet in (self._planned_feet(i) for i in range(len(self.segments))):
            references = np.zeros(SWING_FOOT_REFERENCE_SIZE)
            references.reshape(len(LEGS), 9)[:, 0:3] = feet
            self._references_of.append(references)
        # [offset (3); index of the next swing segment to anchor on]
        self._anchor = self.DeclareDiscreteState(4)
        self._anchor_axes = np.array([1.0, 0.0, 0.0]) if terrain.kind == "stem" else np.ones(3)
        self._swing_ends = [(i, seg.t1) for i, seg in enumerate(self.segments) if seg.kind == "swing"]
        # The offset in effect, for the run's logs and metrics (the references are the plan's shifted by it).
        self.DeclareVectorOutputPort(
            "anchor_offset", 3, self._CalcAnchorOffset, prerequisites_of_calc={self.discrete_state_ticket(self._anchor)}
        )
        # [measured - planned start of the swing foot (3); index of the swing segment it belongs to]
        self._lift_off = self.DeclareDiscreteState(np.array([0.0, 0.0, 0.0, -1.0]))
        self._swing_starts = [(i, seg.t0) for i, seg in enumerate(self.segments) if seg.kind == "swing"]
        self._swing_start_times = [t0 for _, t0 in self._swing_starts]
        if config.anchor_to_feet or config.swing_from_measured:
            self.DeclarePeriodicDiscreteUpdateEvent(CHECK_PERIOD, 0.0, self._Update)
        self._timing, self._continuous, self._rows = self._lay_out_segments()
        # The stop-and-go walk replans at every touchdown (anchor_to_feet): its positions for the segments from
        # `start` on are state, [start; rows (WINDOW_ROWS x ROW_SIZE)], and the rest of the plan made when the
        # system was built is only its forecast. Otherwise the plan as built is followed (shifted by the anchor
        # offset for the continuous base).
        self._replanning = config.anchor_to_feet and config.base_motion == "stop_and_go"
        self._window = None
        if self._replanning:
            initial = np.concatenate([[0.0], self._rows[:WINDOW_ROWS].ravel()])
            self._window = self.DeclareDiscreteState(initial)
        # The run's replan counts (REPLAN_COUNTS: the relaxations of the way-point QP, the replans that found no
        # way-points).
        self._replan_counts = self.DeclareDiscreteState(len(REPLAN_COUNTS))
        # [forward speed along the heading [m/s], lateral speed to its left [m/s], yaw rate [rad/s]] taking effect
        # at the next touchdown; unconnected: the gait's speed, lateral_speed and yaw_rate.
        self._command = self.DeclareVectorInputPort("velocity_command", 3)

    def _lay_out_segments(self) -> tuple:
        """The segments' timing as arrays for reference_kernels.walk_references_into, and their positions as rows."""
        n = len(self.segments)
        kinds = {"hold": reference_kernels.KIND_HOLD, "shift": reference_kernels.KIND_SHIFT}
        kinds["swing"] = reference_kernels.KIND_SWING
        quintic, quintic_duration = np.zeros((n, 6, 2)), np.ones(n)
        for i, segment in enumerate(self.segments):
            if self._knots is not None and segment.kind != "hold":
                quintic_duration[i], quintic[i] = self._quintics[i - 1]  # segment i is phase i - 1 (after the hold)

        timing = (
            np.array([seg.t0 for seg in self.segments]),
            np.array([seg.t1 for seg in self.segments]),
            np.array([kinds[seg.kind] for seg in self.segments], dtype=np.int64),
            np.array([-1 if seg.leg is None else seg.leg for seg in self.segments]),
            np.array([legs_mask(seg.landed_legs) for seg in self.segments]),
            np.array([legs_mask(seg.next_legs) for seg in self.segments]),
        )
        rows = np.array([self._row(segment, self._references_of[i]) for i, segment in enumerate(self.segments)])
        return timing, (quintic, quintic_duration, self._knots is not None), rows

    def _row(self, segment: Segment, feet_at_rest: np.ndarray) -> np.ndarray:
        row = np.zeros(reference_kernels.ROW_SIZE)
        row[reference_kernels.ROW_BASE_FROM : reference_kernels.ROW_BASE_FROM + 3] = segment.base_from
        row[reference_kernels.ROW_BASE_TO : reference_kernels.ROW_BASE_TO + 3] = segment.base_to
        row[reference_kernels.ROW_YAW_FROM], row[reference_kernels.ROW_YAW_TO] = segment.yaw_from, segment.yaw_to
        row[reference_kernels.ROW_PITCH_FROM] = segment.pitch_from
        row[reference_kernels.ROW_PITCH_TO] = segment.pitch_to
        row[reference_kernels.ROW_ROLL_FROM], row[reference_kernels.ROW_ROLL_TO] = segment.roll_from, segment.roll_to
        height = self._gait.step_height if segment.swing_height is None else segment.swing_height
        row[reference_kernels.ROW_SWING_HEIGHT] = height
        if segment.kind == "swing":
            row[reference_kernels.ROW_FOOT_FROM : reference_kernels.ROW_FOOT_FROM + 3] = segment.foot_from
            row[reference_kernels.ROW_FOOT_TO : reference_kernels.ROW_FOOT_TO + 3] = segment.foot_to
        row[reference_kernels.ROW_FEET :] = feet_at_rest
        return row

    def _positions(self, context) -> tuple[np.ndarray, int]:
        """(rows, start): the positions of segments start, start + 1, ... in this context."""
        if self._window is None:
            return self._rows, 0
        window = context.get_discrete_state(self._window).value()
        return window[1:].reshape(WINDOW_ROWS, reference_kernels.ROW_SIZE), int(window[0])

    def _segment_in(self, context, index: int) -> Segment:
        """Segment `index` with its positions as this context has them (replanned or as built)."""
        rows, start = self._positions(context)
        row = rows[index - start] if 0 <= index - start < len(rows) else self._rows[index]  # else the forecast
        segment = dc.replace(
            self.segments[index],
            base_from=row[reference_kernels.ROW_BASE_FROM : reference_kernels.ROW_BASE_FROM + 3].copy(),
            base_to=row[reference_kernels.ROW_BASE_TO : reference_kernels.ROW_BASE_TO + 3].copy(),
            yaw_from=float(row[reference_kernels.ROW_YAW_FROM]),
            yaw_to=float(row[reference_kernels.ROW_YAW_TO]),
            pitch_from=float(row[reference_kernels.ROW_PITCH_FROM]),
            pitch_to=float(row[reference_kernels.ROW_PITCH_TO]),
            roll_from=float(row[reference_kernels.ROW_ROLL_FROM]),
            roll_to=float(row[reference_kernels.ROW_ROLL_TO]),
            swing_height=float(row[reference_kernels.ROW_SWING_HEIGHT]),
        )
        segment.feet_at_rest = row[reference_kernels.ROW_FEET :].copy()
        if segment.kind == "swing":
            segment.foot_from = row[reference_kernels.ROW_FOOT_FROM : reference_kernels.ROW_FOOT_FROM + 3].copy()
            segment.foot_to = row[reference_kernels.ROW_FOOT_TO : reference_kernels.ROW_FOOT_TO + 3].copy()
        return segment

    def _CalcReferences(self, context, value):
        # Compiled (reference_kernels); references_at is the same in Python.
        discrete = context.get_discrete_state()
        rows, start = self._positions(context)
        quintic, quintic_duration, continuous = self._continuous
        reference_kernels.walk_references_into(
            context.get_time(),
            *self._timing,
            rows,
            start,
            self._rows,
            quintic,
            quintic_duration,
            continuous,
            self._gait.swing_duration,
            self._gait.touchdown_depth,
            discrete.get_vector(self._anchor).value()[:3],
            discrete.get_vector(self._lift_off).value(),
            value.get_mutable_value(),
        )

    def _Update(self, context, discrete_state):
        if self._replanning:
            self._Replan(context, discrete_state)
        elif self._gait.anchor_to_feet:
            self._Anchor(context, discrete_state)
        if self._gait.swing_from_measured:
            self._CaptureLiftOff(context, discrete_state)

    def _measured_feet(self, context) -> np.ndarray:
        x = self._state.Eval(context)
        R = rotation_from_wxyz(x[0:4])
        feet_B, _ = feet_positions_and_jacobians_in_base(x[7:NUM_POSITIONS])
        return x[4:7] + feet_B @ R.T

    def _CaptureLiftOff(self, context, discrete_state):
        """Just before each swing: where the swing foot is against where the plan starts its trajectory."""
        t = context.get_time()
        captured = int(context.get_discrete_state(self._lift_off).value()[3])
        # The swings that start within LIFT_OFF_LEAD after t, found by bisection (this runs at 400 Hz and a walk
        # has hundreds of swings).
        for k in range(bisect.bisect_right(self._swing_start_times, t), len(self._swing_starts)):
            index, t0 = self._swing_starts[k]
            if t0 - LIFT_OFF_LEAD > t:
                break
            if index > captured:
                segment = self._segment_in(context, index)
                planned = segment.foot_from + self.anchor_offset(context)
                delta = self._measured_feet(context)[segment.leg] - planned
                discrete_state.set_value(self._lift_off, np.concatenate([delta, [index]]))
                return

    def _command_in(self, context) -> np.ndarray:
        """The velocity command (forward, lateral, yaw rate) of the input port, or the gait's, within its limits."""
        g = self._gait
        if not self._command.HasValue(context):
            return np.array([g.speed, g.lateral_speed, g.yaw_rate])
        forward, lateral, yaw_rate = (float(value) for value in self._command.Eval(context))
        if not all(math.isfinite(value) for value in (forward, lateral, yaw_rate)):
            return np.zeros(3)
        fastest, fastest_lateral, fastest_turn = CommandLimits(g)
        # Scaled onto the ellipse of GaitConfig.validate's limits where outside it (backwards too).
        scale = math.hypot(forward / fastest, lateral / fastest_lateral)
        if scale > 1.0:
            forward, lateral = forward / scale, lateral / scale
        return np.array([forward, lateral, min(max(yaw_rate, -fastest_turn), fastest_turn)])

    def _Replan(self, context, discrete_state):
        """At each touchdown: the next footholds from the measured feet and the
        command, by the foothold rule with the terrain's heights, and the base way-points from the receding QP
        over the triangles they make."""
        window = context.get_discrete_state(self._window).value()
        start = int(window[0])
        k = 0 if start == 0 else (start - 1) // 2  # the swing whose touchdown is awaited
        swings = len(self.swing_legs)
        swing_index = 2 + 2 * k
        # At the touchdown itself: the shift after it starts there, and a way-point changed later would move the
        # base's reference under way (the landing foot is where its trajectory ends, within its tracking error).
        if k >= swings or context.get_time() < self.segments[swing_index].t1:
            return
        g = self._gait
        rows = window[1:].reshape(WINDOW_ROWS, reference_kernels.ROW_SIZE)
        now = rows[swing_index - start]
        feet = self._measured_feet(context)
        if self._terrain.kind == "stem":
            # On the stem only along its axis: across it the measured feet would leave its surface.
            planned = now[reference_kernels.ROW_FEET :].reshape(len(LEGS), 9)[:, 0:3].copy()
            planned[self.swing_legs[k]] = now[reference_kernels.ROW_FOOT_TO : reference_kernels.ROW_FOOT_TO + 3]
            feet = planned + np.mean(feet - planned, axis=0) * self._anchor_axes
        # The feet sink into the ground a little under load: the planned heights are lowered by the stance's mean
        # sinking, as the re-anchoring did (a foot that lands at the unloaded surface height is barely pressed
        # on at first, and slips: 2.5 mm on FlatWalk without this, 0.4 mm with it).
        resting = [self._terrain.sphere_resting_point(f[0], f[1], FOOT_RADIUS)[0][2] for f in feet]
        sinking = float(np.mean(feet[:, 2] - np.array(resting)))
        forward, lateral, yaw_rate = self._command_in(context)
        # The gait's own command keeps its step_length where it fixes one.
        command = (forward, lateral) if self._command.HasValue(context) else None
        step_time = g.swing_duration + g.shift_duration
        heading = float(now[reference_kernels.ROW_YAW_TO])
        base = now[reference_kernels.ROW_BASE_TO : reference_kernels.ROW_BASE_TO + 3].copy()
        # The next steps by the rule: the QP's horizon of three and the triangle after it (gait.waypoint_rule
        # intersection), the first two of which are written.
        order = [LEGS.index(leg) for leg in FOOTFALL_ORDER]
        stances, legs, headings = [feet], [], []
        for j in range(1, min(4, swings - 1 - k) + 1):
            leg = order[(k + j) % 4]
            heading += yaw_rate * step_time
            new = stances[-1].copy()
            new[leg] = self._next_foothold(stances[-1], leg, base[2], heading, command, count=False)
            new[leg, 2] += sinking
            stances.append(new)
            legs.append(leg)
            headings.append(heading)
        new_rows = np.zeros((WINDOW_ROWS, reference_kernels.ROW_SIZE))
        index = swing_index + 1  # the shift after the touchdown, under way since it
        yaw = float(now[reference_kernels.ROW_YAW_TO])
        pitch = float(now[reference_kernels.ROW_PITCH_TO])
        roll = float(now[reference_kernels.ROW_ROLL_TO])
        if legs:
            triangles = [np.delete(stances[j][:, :2], legs[j], axis=0) for j in range(len(legs))]
            previous_triangle = np.delete(feet[:, :2], self.swing_legs[k], axis=0)
            before = {name: getattr(self, attribute) for name, attribute in REPLAN_COUNTS.items() if attribute}
            horizon = min(3, len(legs))
            stance_steps = [(stances[j], legs[j], stances[j + 1][legs[j]], headings[j]) for j in range(horizon)]
            w, _ = self._waypoints(
                base[:2], triangles, horizon, previous_triangle, self._base_height, all_steps=True, stances=stance_steps
            )
            counts = context.get_discrete_state(self._replan_counts).value().copy()
            # The plan as built's counts stay as they were; the run's are in its context.
            for i, (name, attribute) in enumerate(REPLAN_COUNTS.items()):
                if attribute:
                    counts[i] += getattr(self, attribute) - before[name]
                    setattr(self, attribute, before[name])
            if w is None:
                # No way-points inside the measured triangles (the feet far off their footholds): the previous
                # replan's forecast of the next shift and swing is kept, the plan as built after them, counted.
                counts[list(REPLAN_COUNTS).index("replan_infeasible")] += 1
                kept = rows[index - start :]
                forecast = np.vstack([kept, self._rows[index + len(kept) : index + WINDOW_ROWS]])
                kinds = [
                    self.segments[i].kind if i < len(self.segments) else "hold"
                    for i in range(index, index + len(forecast))
                ]
                _JoinBasePoses(forecast, now, kinds)
                padded = np.zeros((WINDOW_ROWS, reference_kernels.ROW_SIZE))
                padded[: len(forecast)] = forecast
                discrete_state.set_value(self._window, np.concatenate([[index], padded.ravel()]))
                discrete_state.set_value(self._replan_counts, counts)
                return
            discrete_state.set_value(self._replan_counts, counts)
        attitudes = {}
        for r in range(WINDOW_ROWS):
            i = index + r
            if i >= len(self.segments):
                break
            nominal = self.segments[i]
            j = (i - index) // 2  # the step of this shift or swing among the replanned ones
            if j < len(legs):
                half = (yaw + headings[j]) / 2
                if j not in attitudes:  # a step's shift and swing share it
                    attitudes[j] = self._stance_attitude(stances[j], legs[j], stances[j + 1][legs[j]], half, w[j])
                pitch_to, roll_to, base_z = attitudes[j]
                target = np.array([*w[j], base_z + sinking])
                if nominal.kind == "shift":
                    turn = _Attitude((yaw, pitch, roll), (half, pitch_to, roll_to))
                    segment = dc.replace(nominal, base_from=base, base_to=target, **turn)
                else:
                    foot_from, foot_to = stances[j][legs[j]], stances[j + 1][legs[j]]
                    turn = _Attitude((half, pitch_to, roll_to), (headings[j], pitch_to, roll_to))
                    height = self._swing_height(foot_from, foot_to, count=False)
                    segment = dc.replace(nominal, base_from=target, base_to=target, swing_height=height, **turn)
                    segment.foot_from, segment.foot_to = foot_from, foot_to
                    base, yaw, pitch, roll = target, headings[j], pitch_to, roll_to
                at_rest = stances[j]
            else:
                # The last shift and the final hold: standing where the last step left the base.
                segment = dc.replace(nominal, base_from=base, base_to=base, **_Attitude((yaw, pitch, roll)))
                at_rest = stances[-1]
            references = np.zeros(SWING_FOOT_REFERENCE_SIZE)
            references.reshape(len(LEGS), 9)[:, 0:3] = at_rest
            new_rows[r] = self._row(segment, references)
        discrete_state.set_value(self._window, np.concatenate([[index], new_rows.ravel()]))

    def _Anchor(self, context, discrete_state):
        anchor = context.get_discrete_state(self._anchor).value()
        k = int(anchor[3])
        if k >= len(self._swing_ends) or context.get_time() < self._swing_ends[k][1] + self._gait.anchor_delay:
            return
        index = self._swing_ends[k][0]
        measured = self._measured_feet(context)
        planned = self.segments[index].feet.copy()
        planned[self.segments[index].leg] = self.segments[index].foot_to
        # On the stem only along its axis: a lateral or vertical shift would take the footholds off its surface.
        offset = np.mean(measured - planned, axis=0) * self._anchor_axes
        discrete_state.set_value(self._anchor, np.concatenate([offset, [k + 1]]))

    def ReplanStatistics(self, context) -> dict:
        """The run's replan counts, by the metrics' names (REPLAN_COUNTS)."""
        counts = context.get_discrete_state(self._replan_counts).value()
        return {name: int(count) for name, count in zip(REPLAN_COUNTS, counts, strict=True)}

    def _CalcAnchorOffset(self, context, output):
        output.SetFromVector(self.anchor_offset(context))

    def anchor_offset(self, context) -> np.ndarray:
        return context.get_discrete_state(self._anchor).value()[:3].copy()

    def references_at(self, context) -> np.ndarray:
        """The plan's references at the context's time with its positions as the context has them (replanned or
        shifted by the anchor offset), the swing foot's starting from where it lifted off (swing_from_measured)."""
        t = context.get_time()
        index = self._index_of[id(self.segment_at(t))]
        segment = self._segment_in(context, index)
        offset = self.anchor_offset(context)
        base = self._base_reference(segment, index, t)
        base[0:3] += offset
        transition = self._load_transition(segment, t)
        if segment.kind == "shift" and (segment.landed_legs or segment.next_legs):
            transition[0:3] += offset
            transition[3:6] += offset
        feet = self._foot_references(segment, t)
        feet.reshape(len(LEGS), 9)[:, 0:3] += offset  # every foot's position (foot_reference_slices)
        lift_off = context.get_discrete_state(self._lift_off).value()
        if segment.kind == "swing" and int(lift_off[3]) == index:
            # Start from where the foot is: the plan's start error fades out with the horizontal blend s, whose
            # rate is zero at lift-off, so the reference stays continuous and starts at rest.
            s, ds, dds = SwingBlend(t - segment.t0, self._gait.swing_duration)
            p_slice, v_slice, a_slice = foot_reference_slices(segment.leg)
            feet[p_slice] += (1.0 - s) * lift_off[:3]
            feet[v_slice] -= ds * lift_off[:3]
            feet[a_slice] -= dds * lift_off[:3]
        return np.concatenate([self.support_at(t), base, feet, transition])

    def step_vector(self, heading: float = 0.0, command: tuple[float, float] | None = None) -> np.ndarray:
        """The step r_s in the world for a base heading `heading` [rad] and a command (forward, lateral) [m/s]
        (None: the gait's speed and lateral_speed, or its step_length)."""
        g = self._gait
        if command is None and g.step_length > 0:
            body = np.array([g.step_length, 0.0])
        else:
            cycle = len(LEGS) * (g.swing_duration + g.shift_duration)
            body = np.array([g.speed, g.lateral_speed] if command is None else command) * cycle / 1.6
        return PlanarRotation(heading) @ body

    def commanded_heading(self, step: int) -> float:
        """The heading [rad] the command has turned to by the touchdown of step `step` (0 first): yaw_rate times
        the time walked since the first step started."""
        g = self._gait
        return g.yaw_rate * (step + 1) * (g.swing_duration + g.shift_duration)

    def _next_foothold(
        self,
        feet: np.ndarray,
        leg: int,
        base_z: float,
        heading: float = 0.0,
        command: tuple | None = None,
        *,
        count: bool = True,
    ) -> np.ndarray:
        """The foothold of `leg` after the stance `feet`, by the rule, for a base heading `heading` [rad] after
        the step: the step and the home offset turned to it. (The stance's own heading, StanceHeading, then lags
        the base's by about two steps' turn, its four footholds being one to four steps old; turning the offsets
        1.5 steps' turn ahead of the base instead tripled the slip of the feet as they landed, measured on
        TurnInPlace.)"""
        centroid = feet[:, :2].mean(axis=0)
        offset = PlanarRotation(heading) @ self._offsets[leg]
        # A stance foot travels 1.6 r_s backwards relative to its hip over a cycle: within the leg's
        # horizontal reach at this height on either side of the hip, |r_s| <= 2 reach / 1.6.
        height = base_z - np.mean(feet[:, 2])
        reach = np.sqrt(max(MAX_REACH**2 - height**2, 0.0))
        step = self.step_vector(heading, command)
        if np.linalg.norm(step) > 2.0 * reach / 1.6:
            step = step * (2.0 * reach / 1.6) / np.linalg.norm(step)
            self.shortened_steps += count
        target = centroid + step + offset
        # Reach: the base advances with the centroid, 0.4 r_s per step, turned to the heading; shorten the step
        # until the foot is within MAX_REACH of where its hip will be after this step.
        hip_xy = centroid + 0.4 * step + PlanarRotation(heading) @ self._hips[leg]
        hip = np.array([*hip_xy, base_z])
        for _ in range(20):
            centre, _, _ = self._terrain.sphere_resting_point(target[0], target[1], FOOT_RADIUS)
            if self._terrain.kind in BOX_KINDS:
                # Where the base will be as the foot lands: lowered for a landing below the stance (a step down),
                # which the base's present height would put out of reach and the rule then pull under the base.
                hip = self._swing_pose(feet, leg, centre, heading, centroid + 0.4 * step)[3][leg]
            if np.linalg.norm(centre - hip) <= MAX_REACH:
                break
            target = centroid + 0.8 * (target - centroid)
            self.shortened_steps += count
        others = np.delete(feet[:, :2], leg, axis=0).mean(axis=0)
        return self._clear_of_edges(centre, hip, count, away_from=others)

    def _clear_of_edges(self, centre: np.ndarray, hip: np.ndarray, count: bool, away_from: np.ndarray) -> np.ndarray:
        """The foothold nearest to `centre` whose surface is clear of the terrain's edges by gait.edge_margin and
        within reach of the hip: searched on circles 1 cm apart out to EDGE_SEARCH_RADIUS (moves counted in
        edge_moved_footholds); `centre` itself where none is (counted in edge_footholds). Of the good spots on
        the nearest circle, the one furthest from `away_from` (the other feet's centroid), so that a moved
        foothold widens the support triangles it makes rather than narrows them."""
        margin = self._gait.edge_margin
        if self._terrain.clear_of_edges(centre[:2], margin)[0]:
            return centre
        for radius in np.arange(1, round(EDGE_SEARCH_RADIUS / 0.01) + 1) * 0.01:
            angles = np.linspace(0.0, 2 * np.pi, max(8, math.ceil(2 * np.pi * radius / 0.01)), endpoint=False)
            ring = centre[:2] + radius * np.column_stack([np.cos(angles), np.sin(angles)])
            good = []
            for candidate in ring[self._terrain.clear_of_edges(ring, margin)]:
                moved, _, _ = self._terrain.sphere_resting_point(candidate[0], candidate[1], FOOT_RADIUS)
                if np.linalg.norm(moved - hip) <= MAX_REACH:
                    good.append(moved)
            if good:
                self.edge_moved_footholds += count
                return max(good, key=lambda moved: float(np.sum((moved[:2] - away_from) ** 2)))
        self.edge_footholds += count
        return centre

    def _stance_attitude(
        self, feet: np.ndarray, swing_leg: int, landing: np.ndarray, heading: float, base_xy: np.ndarray
    ) -> tuple[float, float, float]:
        """The base's pitch and roll [rad] and height [m] for the swing of `swing_leg` from the stance `feet` (foot
        centres, 4 x 3) to `landing`, for a base heading and way-point (see _swing_pose)."""
        return self._swing_pose(feet, swing_leg, landing, heading, base_xy)[:3]

    def _swing_pose(
        self, feet: np.ndarray, swing_leg: int, landing: np.ndarray, heading: float, base_xy: np.ndarray
    ) -> tuple[float, float, float, np.ndarray]:
        """The base's pitch and roll [rad], its height [m] and where its four hips are (4 x 3, world) for the swing
        of `swing_leg` from the stance `feet` (foot centres, 4 x 3) to `landing`, for a base heading and way-point.

        On flat ground and on the stem (level along its axis): level, at the walk's base height over the mean
        height of the ground under the three feet that carry the swing (their contact points). On the box
        terrains: parallel to the least-squares plane through the four feet's contact points (its slope along
        the heading gives the pitch, across it the roll), and at the height that gives the four hips on average
        the height over their feet they have standing level, lowered where that would put a foot, or the
        landing, further than BASE_REACH from its hip.
        """
        z = np.array([self._terrain.sphere_resting_point(f[0], f[1], FOOT_RADIUS)[1][2] for f in feet])
        if self._terrain.kind not in BOX_KINDS:
            height = float(np.mean(np.delete(z, swing_leg))) + self._base_height
            hips_xy = base_xy + np.array(self._hips) @ PlanarRotation(heading).T
            return 0.0, 0.0, height, np.column_stack([hips_xy, np.full(len(feet), height)])
        forward = np.array([math.cos(heading), math.sin(heading)])
        along = feet[:, :2] @ forward
        across = feet[:, :2] @ np.array([-forward[1], forward[0]])
        plane = np.column_stack([np.ones(len(feet)), along - along.mean(), across - across.mean()])
        _, slope, side_slope = np.linalg.lstsq(plane, z, rcond=None)[0]
        # Nose up on a rise (Ry(pitch) turns the base's x axis to -z for pitch > 0); the roll that then lays the
        # base's y axis in the plane (left side up for roll > 0).
        pitch = -math.atan(slope)
        roll = math.atan(side_slope * math.cos(pitch))
        # The hips (in the base's x-y plane) in the world relative to the base's origin: Ry(pitch) Rx(roll) p_B,
        # turned to the heading.
        hips_B = np.array(self._hips)
        ct, st, cr, sr = math.cos(pitch), math.sin(pitch), math.cos(roll), math.sin(roll)
        rise = -st * hips_B[:, 0] + ct * sr * hips_B[:, 1]
        hips_xy = base_xy + np.column_stack([ct * hips_B[:, 0] + st * sr * hips_B[:, 1], cr * hips_B[:, 1]]) @ (
            PlanarRotation(heading).T
        )
        height = float(np.mean(z - rise)) + self._base_height
        for leg, target in [*enumerate(feet), (swing_leg, landing)]:
            horizontal = float(np.sum((target[:2] - hips_xy[leg]) ** 2))
            if horizontal < BASE_REACH**2:
                height = min(height, target[2] + math.sqrt(BASE_REACH**2 - horizontal) - rise[leg])
        return pitch, roll, height, np.column_stack([hips_xy, height + rise])

    def _swing_height(self, start: np.ndarray, end: np.ndarray, count: bool) -> float:
        """The clearance h of a swing from `start` to `end` (foot centres): gait.step_height where that keeps the
        foot's sphere at least half of it, step_height sin^2(pi t / T) / 2, off the terrain along the whole path
        (always on flat ground and on the stem, where the line between footholds never dips into the ground), or
        the least h that does, found by bisection, where the ground rises above that line (a step's riser, a
        box's edge); at most MAX_SWING_HEIGHT (counted in capped_swing_heights). The swing's planned end below
        its foothold (gait.touchdown_depth) is allowed for as it is reached, and so is a foot that has sunk into the
        ground under its load, at the start and at the end."""
        h, depth = self._gait.step_height, self._gait.touchdown_depth
        if self._terrain.kind not in BOX_KINDS:
            return h
        s = 0.5 - 0.5 * np.cos(np.pi * SWING_CLEARANCE_SAMPLES)
        bump = np.sin(np.pi * SWING_CLEARANCE_SAMPLES) ** 2
        line = start + s[:, None] * (end - np.array([0.0, 0.0, depth]) - start)
        # A measured foot sinks a little into the ground under load (the replan's), and a planned one is lowered by
        # that: each end's own distance, if less than the radius, is the line's floor there.
        ends = np.minimum(self._terrain.signed_distances(np.vstack([start, end])), FOOT_RADIUS)
        allowed = (1 - s) * ends[0] + s * ends[1] - s * depth + 0.5 * h * bump - 1e-9

        def clears(height):
            points = line.copy()
            points[:, 2] += height * bump
            return bool(np.all(self._terrain.signed_distances(points) >= allowed))

        if clears(h):
            return h
        if not clears(MAX_SWING_HEIGHT):
            self.capped_swing_heights += count
            return MAX_SWING_HEIGHT
        low, high = h, MAX_SWING_HEIGHT
        for _ in range(SWING_HEIGHT_BISECTIONS):
            middle = 0.5 * (low + high)
            low, high = (low, middle) if clears(middle) else (middle, high)
        return high

    def _make_segments(self) -> list[Segment]:
        g = self._gait
        feet = self._feet0.copy()
        base = self._base0.copy()
        base_height = base[2] - np.mean(
            [self._terrain.sphere_resting_point(f[0], f[1], FOOT_RADIUS)[1][2] for f in feet]
        )
        self._base_height = base_height
        length, width = self._home_stance
        self._offsets = [
            np.array([length / 2 * (1 if leg[1] == "F" else -1), width / 2 * (1 if leg[0] == "L" else -1)])
            for leg in LEGS
        ]
        self._hips = [hip_position_in_base(leg)[:2] for leg in LEGS]
        # Footholds of every step of the walk, by the rule: gait.steps of them, or until the centroid has covered
        # the distance.
        order = [LEGS.index(leg) for leg in FOOTFALL_ORDER]
        plans, legs = [], []
        start = feet[:, :2].mean(axis=0)
        k = 0
        while (
            (k < g.steps)
            if g.steps > 0
            else (np.linalg.norm(feet[:, :2].mean(axis=0) - start) < g.distance and k < 400)
        ):
            leg = order[k % 4]
            new = feet.copy()
            new[leg] = self._next_foothold(feet, leg, base[2], self.commanded_heading(k))
            plans.append((feet.copy(), new.copy()))
            legs.append(leg)
            feet = new
            k += 1
        triangles = [np.delete(before[:, :2], leg, axis=0) for (before, _), leg in zip(plans, legs, strict=True)]
        self._knots = None
        if g.base_motion == "continuous":
            self._knots = self._continuous_knots(plans, triangles, base, base_height)
        # Way-points: receding three-step QP over the shrunk support triangles (stop_and_go), or where the
        # continuous trajectory is as each swing starts.
        previous = base[:2].copy()
        waypoints = []
        for k in range(len(plans)):
            if self._knots is not None:
                w = self._knots[2 * k + 1, 0]
            else:
                horizon = min(3, len(plans) - k)
                stance_steps = [
                    (plans[k + j][0], legs[k + j], plans[k + j][1][legs[k + j]], self.commanded_heading(k + j))
                    for j in range(horizon)
                ]
                w, pure_shift = self._waypoints(
                    previous,
                    triangles[k : k + horizon + 1],
                    horizon,
                    triangles[k - 1] if k > 0 else None,
                    base_height,
                    stances=stance_steps,
                )
                if pure_shift:
                    # The next two swing legs are diagonal: the base crosses the diagonal in this step's shift.
                    self.diagonal_shifts += 1
            stance = np.delete(plans[k][0], legs[k], axis=0)
            contacts, normals = zip(*(self._terrain.closest_point(centre) for centre in stance), strict=True)
            self.waypoint_friction.append(
                float(
                    StaticTangentialFriction(
                        np.array(contacts), np.array(normals), w[None, :], weighting=self._foot_weighting
                    )[0]
                )
            )
            waypoints.append(w)
            previous = w
        # Segments: shift (four feet) to w_k, then swing of leg k.
        segments = [Segment("hold", 0.0, g.settle_duration, base, base)]
        t = g.settle_duration
        landed = ()
        for k, ((before, after), leg) in enumerate(zip(plans, legs, strict=True)):
            yaw = self.commanded_heading(k)
            half = (segments[-1].yaw_to + yaw) / 2
            # On sloped ground the base pitches to the plane of the feet that carry the swing, in the shift, and
            # holds that through the swing.
            pitch, roll, base_z = self._stance_attitude(before, leg, after[leg], half, waypoints[k])
            target = np.array([*waypoints[k], base_z])
            start = segments[-1].base_to
            shift = g.shift_duration
            # The base turns through each step, half in its shift and half in its swing, to the heading commanded
            # by the step's touchdown (gait.yaw_rate on average); turning about its own vertical, it keeps the CoG
            # where the way-points put it.
            before_shift = (segments[-1].yaw_to, segments[-1].pitch_to, segments[-1].roll_to)
            turn = _Attitude(before_shift, (half, pitch, roll))
            segments.append(Segment("shift", t, t + shift, start, target, landed_legs=landed, next_legs=(leg,), **turn))
            t += shift
            swing_end = target
            if self._knots is not None:
                swing_end = np.array([*self._knots[2 * k + 2, 0], target[2]])
            swing = Segment(
                "swing",
                t,
                t + g.swing_duration,
                target,
                swing_end,
                (leg,),
                swing_height=self._swing_height(before[leg], after[leg], count=True),
                **_Attitude((half, pitch, roll), (yaw, pitch, roll)),
            )
            swing.foot_from, swing.foot_to, swing.feet = before[leg], after[leg], before
            segments.append(swing)
            t += g.swing_duration
            landed = (leg,)
            self.footholds.append(after)
            self.swing_legs.append(leg)
            self.waypoints.append(target)
        last = segments[-1].base_to
        final = last if self._knots is None else np.array([*self._knots[-1, 0], last[2]])
        level = _Attitude((segments[-1].yaw_to, segments[-1].pitch_to, segments[-1].roll_to))
        segments.append(Segment("shift", t, t + g.shift_duration, last, final, landed_legs=landed, **level))
        t += g.shift_duration
        segments.append(Segment("hold", t, np.inf, final, final, **level))
        self._final_feet = feet
        return segments

    def _continuous_knots(self, plans, triangles, base, height) -> np.ndarray:
        """ContinuousBaseKnots over the walk's phases: a shift on four feet before each swing, and one after the
        last; each quintic's monomial coefficients are kept for base_reference_at."""
        g = self._gait
        phases = []
        for k, (before, _) in enumerate(plans):
            phases.append(
                (g.shift_duration, "shift", (before[:, :2], triangles[k - 1] if k > 0 else None, triangles[k]))
            )
            phases.append((g.swing_duration, "swing", (triangles[k],)))
        phases.append((g.shift_duration, "shift", (plans[-1][1][:, :2], triangles[-1], None)))
        # The walk ends standing over the centre of its last four footholds, where every foot carries its share
        # (ended anywhere in the support polygon, the last foot to land could be left with almost nothing).
        knots = ContinuousBaseKnots(
            phases,
            base[:2],
            plans[-1][1][:, :2].mean(axis=0),
            height,
            support_margin=g.support_margin,
            zmp_margin=g.zmp_margin,
        )
        if knots is None:
            raise ValueError(
                f"gait.base_motion=continuous: no base trajectory keeps the CoG inside the support triangles "
                f"(gait.support_margin={g.support_margin}) and the ZMP inside the support polygons "
                f"(gait.zmp_margin={g.zmp_margin}) at gait.speed={g.speed} with gait.swing_duration="
                f"{g.swing_duration} and gait.shift_duration={g.shift_duration}; lower the speed or the margins"
            )
        # p(s) = sum_k m_k s^k per phase, from the Hermite form (QuinticHermite at s = 0 and 1 fixes it).
        self._quintics = []
        for k, (T, _, _) in enumerate(phases):
            ends = np.vstack([knots[k], knots[k + 1]]) * np.array([1.0, T, T * T, 1.0, T, T * T])[:, None]
            self._quintics.append((T, _QUINTIC_BASIS.T @ ends))
        return knots

    def base_reference_at(self, t: float) -> np.ndarray:
        """The base references of the plan as built (see references_at for those a run follows)."""
        segment = self.segment_at(t)
        return self._base_reference(segment, self._index_of[id(segment)], t)

    def _base_reference(self, segment: Segment, index: int, t: float) -> np.ndarray:
        if segment.kind == "hold":
            reference = base_reference(segment.base_from)
        elif self._knots is None:
            if segment.kind == "shift":
                duration = segment.t1 - segment.t0
                b, db, ddb = MinimumJerkBlend((t - segment.t0) / duration, duration)
                delta = segment.base_to - segment.base_from
                reference = base_reference(segment.base_from + b * delta, db * delta, ddb * delta)
            else:
                reference = base_reference(segment.base_from)
        else:
            T, m = self._quintics[index - 1]  # segment i is phase i - 1 (after the hold)
            s = min(max((t - segment.t0) / T, 0.0), 1.0)
            powers = s ** np.arange(6)
            p = powers @ m
            v = (np.arange(1, 6) * powers[:5]) @ m[1:] / T
            a = (np.arange(2, 6) * np.arange(1, 5) * powers[:4]) @ m[2:] / (T * T)
            reference = base_reference(
                np.array([p[0], p[1], segment.base_from[2]]), np.append(v, 0.0), np.append(a, 0.0)
            )
        # The heading, pitch and roll: minimum-jerk turns over each segment from their values at its start to
        # those at its end.
        ends = [(segment.yaw_from, segment.yaw_to), (segment.pitch_from, segment.pitch_to)]
        ends.append((segment.roll_from, segment.roll_to))
        if segment.kind == "hold":
            attitude = [(end, 0.0, 0.0) for _, end in ends]
        else:
            duration = segment.t1 - segment.t0
            b, db, ddb = MinimumJerkBlend((t - segment.t0) / duration, duration)
            attitude = [(start + b * (end - start), db * (end - start), ddb * (end - start)) for start, end in ends]
        reference[9:13], reference[13:16], reference[16:19] = AttitudeReference(*attitude)
        return reference

    def load_transition_at(self, t: float) -> np.ndarray:
        return self._load_transition(self.segment_at(t), t)

    def _load_transition(self, segment: Segment, t: float) -> np.ndarray:
        if segment.kind != "shift":
            return load_transition()
        fraction = (t - segment.t0) / (segment.t1 - segment.t0)
        transition = load_transition(
            segment.base_from, segment.base_to, segment.landed_legs, segment.next_legs, fraction
        )
        if self._knots is not None and (segment.landed_legs or segment.next_legs):
            # The continuous base does not shift along the line between its end points, so its projected progress
            # is no measure of the shift's phase: r_0 = r_1 tells the controller to blend Eq. (33) by the elapsed
            # time, the phase in which ContinuousBaseKnots holds the ZMP in the loaded feet's triangles.
            transition[3:6] = transition[0:3]
        return transition

    def _zmp_constraints(self, prog, w, j, previous, triangles, previous_triangle, height):
        """The ZMP of shift j inside the shrunk support triangles while a leg carries little load (see above)."""
        g = self._gait
        T = g.shift_duration
        end = ShrunkTriangle(triangles[j], g.zmp_margin)
        start = (
            ShrunkTriangle(triangles[j - 1] if j > 0 else previous_triangle, g.zmp_margin)
            if (j > 0 or previous_triangle is not None)
            else None
        )
        for phase in ZMP_PHASES:
            b, _, ddb = MinimumJerkBlend(phase, T)
            # ZMP = w_j-1 + c (w_j - w_j-1) with c = b - z ddb / g (the flat-ground cart-table model).
            c = b - height / GRAVITY * ddb
            triangle = end if phase > 0.5 else start
            if triangle is None:
                continue
            A, bound = triangle
            if j == 0:
                prog.AddLinearConstraint(c * A, -np.inf * np.ones(3), bound - (1 - c) * A @ previous, w[0])
            else:
                prog.AddLinearConstraint(
                    np.hstack([(1 - c) * A, c * A]), -np.inf * np.ones(3), bound, np.concatenate([w[j - 1], w[j]])
                )

    def _stance_support(
        self, feet: np.ndarray, leg: int, landing: np.ndarray, heading: float, base_xy, *, centroid: bool = True
    ):
        """The bounds on the reactions of the three-foot stance of `feet` (4 x 3 centres) without `leg` (which
        swings to `landing` at `heading`) for the way-point QP, or None without gait.stance_friction and
        gait.stance_torque_ratio; the legs' Jacobians where the base stands above base_xy, or (centroid) above
        the stance feet's centroid where a foot is out of reach from there."""
        g = self._gait
        if g.stance_friction <= 0 and g.stance_torque_ratio <= 0:
            return None
        feet = np.asarray(feet, dtype=float)
        stance_legs = [i for i in range(len(LEGS)) if i != leg]
        contacts, normals = (
            np.array(v) for v in zip(*(self._terrain.closest_point(c) for c in feet[stance_legs]), strict=True)
        )
        least = g.stance_min_normal_force / self._robot_weight if self._robot_weight else 0.0
        torques = None
        if g.stance_torque_ratio > 0:
            torques = self._stance_torque_maps(feet, leg, landing, heading, stance_legs, np.asarray(base_xy))
            if torques is None and centroid:
                # A foot out of reach from base_xy: linearized where the base would stand above the stance's
                # feet' centroid (inside its support triangle, where the way-point lies).
                middle = feet[stance_legs, :2].mean(axis=0)
                torques = self._stance_torque_maps(feet, leg, landing, heading, stance_legs, middle)
        return _StanceSupport(contacts, normals, g.stance_friction, least, torques)

    def _stance_torque_maps(self, feet, leg, landing, heading, stance_legs, base_xy):
        """(T, limit): the stance legs' joint torques T_i f_i = -W J_i^T f_i for reactions f_i per unit weight
        (3 x 3 x 3), and their bounds stance_torque_ratio tau_max (3 x 3); the Jacobians where the base stands
        above base_xy. None where a foot is out of reach from there."""
        pitch, roll, height = self._stance_attitude(feet, leg, landing, heading, base_xy)
        R = RollPitchYaw(roll, pitch, heading).ToRotationMatrix().matrix()
        base = np.array([*base_xy, height])
        q = np.zeros((len(LEGS), 3))
        for i in stance_legs:
            try:
                q[i] = leg_inverse_kinematics(LEGS[i], R.T @ (feet[i] - base))
            except ValueError:
                return None  # left to the reach checks
        _, jacobians = feet_positions_and_jacobians_in_base(q.ravel())
        T = np.array([-self._robot_weight * (R @ jacobians[i]).T for i in stance_legs])
        return T, self._gait.stance_torque_ratio * self._torque_limits[stance_legs]

    @property
    def _zmp_bounded(self) -> bool:
        """Whether the way-point QP bounds the shifts' ZMP (gait.zmp_margin, flat ground only)."""
        return self._gait.zmp_margin > 0 and self._terrain.kind == "flat"

    def _waypoints(
        self, previous, triangles, horizon, previous_triangle=None, height=0.0, *, all_steps=False, stances=None
    ):
        """w_k (2) from the QP over the next `horizon` steps (all_steps: w_k ... w_k+horizon-1, horizon x 2), and
        whether T_k and T_k+1 were disjoint. stances: per step, (feet, swing leg, landing, heading) for the bounds
        on its stance's reactions (gait.stance_friction, gait.stance_torque_ratio)."""
        bounded = stances is not None and (self._gait.stance_friction > 0 or self._gait.stance_torque_ratio > 0)

        def program(supports, zmp=True, intersection=True):
            w, disjoint = self._waypoint_program(
                previous,
                triangles,
                horizon,
                previous_triangle,
                height,
                zmp=zmp,
                all_steps=True,
                supports=supports,
                intersection=intersection,
            )
            return w, disjoint

        def supports(steps, at, centroid=True):
            """The stance bounds of the first `steps` steps, the torques' Jacobians where the base stands at `at`
            (per step; see _stance_support for centroid)."""
            return [
                self._stance_support(*stances[j], at[j], centroid=centroid) if j < steps else None
                for j in range(horizon)
            ]

        def bounded_ladder(zmp):
            """The way-points with the stance bounds, shed in the docstring's order: (w, disjoint, the supports
            used, how many stances are bounded, whether with the intersection rule), or None."""
            ladder = [(horizon, True), (1, True)] if horizon > 1 else [(1, True)]
            if self._gait.waypoint_rule == "intersection" and len(triangles) > 1:
                # (With own_triangle, or no next triangle, the same program as the one before.)
                ladder.append((1, False))
            for steps, intersection in ladder:
                # The legs' Jacobians first where the base is now.
                first = supports(steps, at=[previous] * horizon)
                w, disjoint = program(first, zmp=zmp, intersection=intersection)
                if w is None:
                    continue
                used = first
                if self._gait.stance_torque_ratio > 0:
                    # Once more with the legs' Jacobians where the way-points put the base; a stance whose feet
                    # the inverse kinematics cannot reach from there keeps the first linearization.
                    second = [
                        one if again is not None and again.torques is None and one.torques is not None else again
                        for one, again in zip(first, supports(steps, at=w, centroid=False), strict=True)
                    ]
                    again, _ = program(second, zmp=zmp, intersection=intersection)
                    if again is not None:
                        w, used = again, second
                return w, disjoint, used, steps, intersection
            return None

        w = None
        if bounded:
            found = bounded_ladder(zmp=True)
            if found is None and self._zmp_bounded:
                # The ZMP bounds may be what no way-point meets (a long shift): the stance bounds kept without them,
                # the ladder from its top again (all the horizon's stances bounded where they can be).
                found = bounded_ladder(zmp=False)
                if found is not None:
                    self.zmp_relaxed_steps += 1
            if found is None:
                # The step's stance asks more friction than gait.stance_friction or more torque than
                # gait.stance_torque_ratio allows wherever its way-point may be: planned without those bounds,
                # counted.
                self.friction_relaxed_steps += 1
            else:
                w, disjoint, used, steps, intersection = found
                self.horizon_relaxed_steps += int(steps < horizon)
                self.intersection_relaxed_steps += int(not intersection)
                self.torque_unmapped_steps += int(self._gait.stance_torque_ratio > 0 and used[0].torques is None)
        if w is None:
            w, disjoint = program(None)
        if w is None and self._zmp_bounded:
            # The ZMP bounds cannot all be met (a long shift): the way-points alone, counted.
            self.zmp_relaxed_steps += 1
            w, disjoint = program(None, zmp=False)
        if w is not None and not all_steps:
            w = w[0]
        if w is None and all_steps:
            return None, disjoint  # a replan: its caller falls back
        if w is None:
            margin = self._gait.support_margin
            raise RuntimeError(
                f"no base way-point for step {len(self.waypoints)} inside its support triangle shrunk by "
                f"gait.support_margin={margin}; reduce the margin or the step length"
            )
        return w, disjoint

    def _waypoint_program(
        self,
        previous,
        triangles,
        horizon,
        previous_triangle,
        height,
        *,
        zmp,
        all_steps=False,
        supports=None,
        intersection=True,
    ):
        margin = self._gait.support_margin
        prog = MathematicalProgram()
        w = prog.NewContinuousVariables(horizon, 2, "w")
        disjoint_first = False
        for j in range(horizon):
            own = ShrunkTriangle(triangles[j], margin)
            prog.AddLinearConstraint(own[0], -np.inf * np.ones(3), own[1], w[j])
            if supports is not None and supports[j] is not None:
                supports[j].AddTo(prog, w[j])
            if zmp and self._zmp_bounded:
                self._zmp_constraints(prog, w, j, previous, triangles, previous_triangle, height)
            if j + 1 < len(triangles) and self._gait.waypoint_rule == "intersection" and (intersection or j > 0):
                both = _Intersection(own, ShrunkTriangle(triangles[j + 1], margin))
                if both is not None:
                    prog.AddLinearConstraint(both[0], -np.inf * np.ones(6), both[1], w[j])
                elif j == 0:
                    disjoint_first = True
            if self._gait.ridge_weight > 0:
                prog.AddQuadraticErrorCost(np.array([[self._gait.ridge_weight]]), [0.0], w[j, 1:2])
            if j == 0:
                prog.AddQuadraticErrorCost(np.eye(2), previous, w[0])
            else:
                # |w_j - w_j-1|^2 = 1/2 x^T Q x with x = [w_j-1; w_j].
                Q = 2.0 * np.block([[np.eye(2), -np.eye(2)], [-np.eye(2), np.eye(2)]])
                prog.AddQuadraticCost(Q, np.zeros(4), np.concatenate([w[j - 1], w[j]]))
        result = Solve(prog)
        if not result.is_success():
            return None, disjoint_first
        return result.GetSolution(w if all_steps else w[0]), disjoint_first

    def foot_references_at(self, t: float) -> np.ndarray:
        segment = self.segment_at(t)
        return self._foot_references(segment, t, self._references_of[self._index_of[id(segment)]])

    def _foot_references(self, segment: Segment, t: float, at_rest: np.ndarray | None = None) -> np.ndarray:
        """The feet at rest (laid out as the references; the segment's own where None), the swing foot on its
        trajectory."""
        references = (segment.feet_at_rest if at_rest is None else at_rest).copy()
        if segment.kind != "swing":
            return references
        p_slice, v_slice, a_slice = foot_reference_slices(segment.leg)
        p, v, a = SwingTrajectory(
            t - segment.t0,
            self._gait.swing_duration,
            segment.foot_from,
            segment.foot_to,
            self._gait.step_height if segment.swing_height is None else segment.swing_height,
            self._gait.touchdown_depth,
        )
        references[p_slice], references[v_slice], references[a_slice] = p, v, a
        return references

    def _planned_feet(self, index: int) -> np.ndarray:
        """The planned feet during segment `index` (the swing foot where it lifted off)."""
        segment = self.segments[index]
        for previous in reversed(self.segments[: index + 1]):
            if previous.kind == "swing":
                feet = previous.feet.copy()
                if previous is not segment:
                    feet[previous.leg] = previous.foot_to
                return feet
        return self._feet0

    def distance_planned(self) -> float:
        """How far the footholds' centroid moves from the first stance to the last, in the plane [m]."""
        return float(np.linalg.norm(self._final_feet[:, :2].mean(axis=0) - self._feet0[:, :2].mean(axis=0)))


# A row's base pose: position, then yaw, pitch and roll (ROW_* layout), where a segment starts and where it ends.
_POSE_FROM = np.r_[
    reference_kernels.ROW_BASE_FROM : reference_kernels.ROW_BASE_FROM + 3,
    [reference_kernels.ROW_YAW_FROM, reference_kernels.ROW_PITCH_FROM, reference_kernels.ROW_ROLL_FROM],
]
_POSE_TO = np.r_[
    reference_kernels.ROW_BASE_TO : reference_kernels.ROW_BASE_TO + 3,
    [reference_kernels.ROW_YAW_TO, reference_kernels.ROW_PITCH_TO, reference_kernels.ROW_ROLL_TO],
]


# Faces of the friction pyramids of the way-point QP: inscribed in the cone, so a reaction inside one is inside
# the cone, and within cos(pi / 8) (8 %) of it.
PYRAMID_FACES = 8


@dc.dataclass
class _StanceSupport:
    """A three-foot stance's bounds on its quasi-static reactions, for the way-point QP (see the module's
    docstring): the feet's contact points and normals (3 x 3), the friction coefficient mu (0: unbounded), the
    least normal force per unit weight, and (T, limit) for the joint torques or None."""

    contacts: np.ndarray
    normals: np.ndarray
    mu: float
    least: float
    torques: tuple | None

    def Rows(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(E, e, A, a): E [f; w] = e (force and moment balance about the origin, per unit weight), A f <= a."""
        c = len(self.contacts)
        E = np.zeros((6, 3 * c + 2))
        for i, p in enumerate(self.contacts):
            E[0:3, 3 * i : 3 * i + 3] = np.eye(3)
            E[3:6, 3 * i : 3 * i + 3] = np.array([[0.0, -p[2], p[1]], [p[2], 0.0, -p[0]], [-p[1], p[0], 0.0]])
        # sum p_i x f_i = c x e_z = (w_y, -w_x, 0).
        E[3, 3 * c + 1], E[4, 3 * c] = -1.0, 1.0
        e = np.array([0.0, 0.0, 1.0, 0.0, 0.0, 0.0])
        rows, bounds = [], []
        frames = ContactFrames(self.normals)
        angles = 2 * np.pi * np.arange(PYRAMID_FACES) / PYRAMID_FACES
        for i, R in enumerate(frames):
            t1, t2, n = R[:, 0], R[:, 1], R[:, 2]
            block = np.zeros((0, 3))
            if self.mu > 0:
                mu = self.mu * np.cos(np.pi / PYRAMID_FACES)
                block = np.array([np.cos(a) * t1 + np.sin(a) * t2 - mu * n for a in angles])
            block = np.vstack([block, -n])  # n . f_i >= least
            rows.append(np.hstack([np.zeros((len(block), 3 * i)), block, np.zeros((len(block), 3 * (c - i - 1)))]))
            bounds.append(np.concatenate([np.zeros(len(block) - 1), [-self.least]]))
        if self.torques is not None:
            T, limit = self.torques
            for i in range(c):
                block = np.zeros((3, 3 * c))
                block[:, 3 * i : 3 * i + 3] = T[i]
                rows.extend([block, -block])
                bounds.extend([limit[i], limit[i]])
        return E, e, np.vstack(rows), np.concatenate(bounds)

    def AddTo(self, prog: MathematicalProgram, w) -> None:
        """The reactions as new variables of `prog`, bound to the way-point w (2 variables)."""
        f = prog.NewContinuousVariables(3 * len(self.contacts), "f")
        E, e, A, a = self.Rows()
        prog.AddLinearEqualityConstraint(E, e, np.concatenate([f, w]))
        prog.AddLinearConstraint(A, np.full(len(a), -np.inf), a, f)


def _JoinBasePoses(rows: np.ndarray, before: np.ndarray, kinds: list[str]) -> None:
    """Makes the base's reference continuous through `rows` (in place), the segment of `before` ending where they
    start: each starts where the one before it ended; a shift then moves on to its own end pose, a swing or hold
    stays there. (A forecast from an older replan, or the plan as built, was laid out from other way-points:
    taken as they are, the base reference jumped, by 6.5 cm on the steps.)"""
    pose = before[_POSE_TO]
    for row, kind in zip(rows, kinds, strict=True):
        row[_POSE_FROM] = pose
        if kind != "shift":
            row[_POSE_TO] = pose
        pose = row[_POSE_TO]


def _Attitude(start: tuple, end: tuple | None = None) -> dict:
    """A segment's heading, pitch and roll from `start` to `end` (yaw, pitch, roll) [rad], as Segment's fields."""
    end = start if end is None else end
    return dict(
        yaw_from=start[0], yaw_to=end[0], pitch_from=start[1], pitch_to=end[1], roll_from=start[2], roll_to=end[2]
    )


def AttitudeReference(yaw: tuple, pitch: tuple, roll: tuple = (0.0, 0.0, 0.0)):
    """The quaternion (wxyz) of R = Rz(yaw) Ry(pitch) Rx(roll), and the angular velocity and acceleration in the
    world, for yaw, pitch and roll given as (angle, rate, acceleration) [rad, rad/s, rad/s^2]."""
    (psi, psi_dot, psi_ddot), (theta, theta_dot, theta_ddot), (phi, phi_dot, phi_ddot) = yaw, pitch, roll
    # The product of the three turns' quaternions, written out (Drake's RotationMatrix.ToQuaternion may return the
    # other sign): (cos psi/2, 0, 0, sin psi/2) (cos theta/2, 0, sin theta/2, 0) (cos phi/2, sin phi/2, 0, 0).
    cz, sz = math.cos(psi / 2), math.sin(psi / 2)
    cy, sy = math.cos(theta / 2), math.sin(theta / 2)
    cx, sx = math.cos(phi / 2), math.sin(phi / 2)
    w0, x0, y0, z0 = cz * cy, -sz * sy, cz * sy, sz * cy
    quaternion = np.array([w0 * cx - x0 * sx, w0 * sx + x0 * cx, y0 * cx + z0 * sx, z0 * cx - y0 * sx])
    # w = psi' z + theta' a + phi' b with a = Rz(psi) y and b = Rz(psi) Ry(theta) x, and its derivative.
    z = np.array([0.0, 0.0, 1.0])
    a = np.array([-math.sin(psi), math.cos(psi), 0.0])
    b = np.array([math.cos(psi) * math.cos(theta), math.sin(psi) * math.cos(theta), -math.sin(theta)])
    w_zy = psi_dot * z + theta_dot * a
    w = w_zy + phi_dot * b
    w_dot = psi_ddot * z + theta_ddot * a + phi_ddot * b + psi_dot * theta_dot * np.cross(z, a)
    w_dot += phi_dot * np.cross(w_zy, b)
    return quaternion, w, w_dot


def SwingBlend(t: float, T: float) -> tuple[float, float, float]:
    """s = 1/2 - 1/2 cos(pi t / T) of the swing's horizontal motion and its first two time derivatives."""
    # Scalar math: numpy's functions cost about a microsecond each on a float, and this runs every tick.
    t = min(max(t, 0.0), T)
    w = math.pi / T
    sin, cos = math.sin(w * t), math.cos(w * t)
    return 0.5 - 0.5 * cos, 0.5 * w * sin, 0.5 * w * w * cos


def SwingTrajectory(t: float, T: float, start: np.ndarray, end: np.ndarray, height: float, depth: float = 0.0):
    """Position, velocity, acceleration of the swing foot (Sec. VII-A with errata 1).

    Horizontal and height change: s = 1/2 - 1/2 cos(pi t / T); clearance h sin^2(pi t / T) = h/2 - h/2 cos(2 pi t / T);
    the foot ends `depth` below `end`.
    """
    s, ds, dds = SwingBlend(t, T)
    t = min(max(t, 0.0), T)
    w = math.pi / T
    h = height * math.sin(w * t) ** 2
    dh, ddh = height * w * math.sin(2 * w * t), 2 * height * w * w * math.cos(2 * w * t)
    delta = np.subtract(end, start)
    delta[2] -= depth
    p, v, a = start + s * delta, ds * delta, dds * delta
    p[2] += h
    v[2] += dh
    a[2] += ddh
    return p, v, a
