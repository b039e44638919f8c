"""The static walk of the paper's Sec. VII-A as a Drake system: the plan as built (hosc.planning.walk_plan) followed
with its references compiled, replanned at every touchdown from the measured feet.

The walk's parts are each in their own module: the gait and its contact schedule (hosc.planning.gait), the foothold
rule (hosc.planning.footholds), the base's way-points and continuous trajectory (hosc.planning.base_motion) and the
swing and attitude references (hosc.planning.trajectories).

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
"""

import bisect
import dataclasses as dc
import math

import numpy as np

from hosc.linalg import rotation_from_wxyz
from hosc.model.leg_kinematics import (
    feet_positions_and_jacobians_in_base,
)
from hosc.model.naming import LEGS, NUM_POSITIONS, NUM_VELOCITIES
from hosc.model.starleth import FOOT_RADIUS
from hosc.planning import reference_kernels
from hosc.planning.balance_plan import Segment
from hosc.planning.gait import CommandLimits
from hosc.planning.references import (
    SWING_FOOT_REFERENCE_SIZE,
    foot_reference_slices,
)
from hosc.planning.trajectories import (
    JoinBasePoses,
    SegmentAttitude,
    SwingBlend,
)
from hosc.planning.walk_plan import WalkPlan

# s: how often the planner looks for a touchdown to replan (or re-anchor) on and for a swing about to start (the
# controller's period)
CHECK_PERIOD = 0.0025
LIFT_OFF_LEAD = 0.005  # s: how long before a swing its foot is measured (the foot is unloaded and at rest)
# The replanned positions a walk keeps in its state: the shift under way and the swing after it, and the
# forecast of the next shift and swing, which a replan that finds no way-points keeps.
WINDOW_ROWS = 4
# The run's replan counts (metrics) in the order of their discrete state, each with the planner's attribute that
# counts the same relaxation in the way-point QP (see hosc.planning.base_motion), if any; the last two count the
# velocity commands a replan took in place of the one on the input port, by why.
REPLAN_COUNTS = {
    "replan_zmp_relaxed": "zmp_relaxed_steps",
    "replan_infeasible": None,
    "replan_friction_relaxed": "friction_relaxed_steps",
    "replan_horizon_relaxed": "horizon_relaxed_steps",
    "replan_intersection_relaxed": "intersection_relaxed_steps",
    "replan_torque_unmapped": "torque_unmapped_steps",
    "replan_command_not_finite": None,
    "replan_command_limited": None,
}


class FootstepPlanner(WalkPlan):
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
    the next replan; unconnected, the gait's speed, lateral_speed and yaw_rate; a command beyond the gait's limits
    is scaled onto them, one with a NaN or an infinity taken as zero, each counted. `anchor_offset()` is the
    continuous base's current shift (zero for the replanned walk), `ReplanStatistics(context)` the run's replan
    counts.
    """

    is_walk = True

    def __init__(self, **walk_plan_arguments):
        """WalkPlan's arguments: the gait (`config`), the initial base and feet, the terrain and the robot's figures."""
        super().__init__(**walk_plan_arguments)
        config, terrain = self._gait, self._terrain
        self._state = self.DeclareVectorInputPort("state", NUM_POSITIONS + NUM_VELOCITIES)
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
        reference_kernels.walk_references_into(
            context.get_time(),
            self._segment_arrays,
            rows,
            start,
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

    def _command_in(self, context) -> tuple[np.ndarray, str | None]:
        """The velocity command (forward, lateral, yaw rate) of the input port, or the gait's, within its limits, and
        why the port's was not taken as it is (None: it was): `not_finite` (a NaN or an infinity: the walk steps in
        place) or `limited` (beyond the gait's limits: scaled onto them)."""
        g = self._gait
        if not self._command.HasValue(context):
            return np.array([g.speed, g.lateral_speed, g.yaw_rate]), None
        forward, lateral, yaw_rate = (float(value) for value in self._command.Eval(context))
        if not all(math.isfinite(value) for value in (forward, lateral, yaw_rate)):
            return np.zeros(3), "not_finite"
        fastest, fastest_lateral, fastest_turn = CommandLimits(g)
        limited = abs(yaw_rate) > fastest_turn
        # Scaled onto the ellipse of GaitConfig.validate's limits where outside it (backwards too), in its direction,
        # which is taken first: the ellipse's scale of a command near the largest floats overflows to inf.
        largest = max(abs(forward), abs(lateral))
        if largest > 0.0:
            unit = math.hypot(forward / largest / fastest, lateral / largest / fastest_lateral)
            if largest * unit > 1.0:
                forward, lateral = forward / largest / unit, lateral / largest / unit
                limited = True
        command = np.array([forward, lateral, min(max(yaw_rate, -fastest_turn), fastest_turn)])
        return command, "limited" if limited else None

    def _Replan(self, context, discrete_state):
        """At each touchdown: the next footholds from the measured feet and the
        command, by the foothold rule with the terrain's heights, and the base way-points from the receding QP
        over the triangles they make."""
        window = context.get_discrete_state(self._window).value()
        start = int(window[0])
        schedule = self.schedule
        k = schedule.step_of_segment(start)  # the step whose swing's touchdown is awaited
        swings = len(self.swing_legs)
        swing_index = schedule.swing_segment(k)
        # At the touchdown itself: the shift after it starts there, and a way-point changed later would move the
        # base's reference under way (the landing foot is where its trajectory ends, within its tracking error).
        if k >= swings or context.get_time() < self.segments[swing_index].t1:
            return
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
        (forward, lateral, yaw_rate), problem = self._command_in(context)
        counts = context.get_discrete_state(self._replan_counts).value().copy()
        if problem is not None:
            counts[list(REPLAN_COUNTS).index(f"replan_command_{problem}")] += 1
            discrete_state.set_value(self._replan_counts, counts)
        # The gait's own command keeps its step_length where it fixes one.
        command = (forward, lateral) if self._command.HasValue(context) else None
        step_time = schedule.step_duration()
        heading = float(now[reference_kernels.ROW_YAW_TO])
        base = now[reference_kernels.ROW_BASE_TO : reference_kernels.ROW_BASE_TO + 3].copy()
        # The next steps by the rule: the QP's horizon of three and the triangle after it (gait.waypoint_rule
        # intersection), the first two of which are written.
        stances, legs, headings = [feet], [], []
        for j in range(1, min(4, swings - 1 - k) + 1):
            (leg,) = schedule.swing_legs(k + j)
            heading += yaw_rate * step_time
            new = stances[-1].copy()
            new[leg] = self.foothold_rule.next_foothold(stances[-1], leg, base[2], heading, command, count=False)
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
            waypoint_planner = self.waypoint_planner
            before = {
                name: getattr(waypoint_planner, attribute) for name, attribute in REPLAN_COUNTS.items() if attribute
            }
            horizon = min(3, len(legs))
            stance_steps = [(stances[j], legs[j], stances[j + 1][legs[j]], headings[j]) for j in range(horizon)]
            w, _ = waypoint_planner.waypoints(
                base[:2], triangles, horizon, previous_triangle, self._base_height, all_steps=True, stances=stance_steps
            )
            # The plan as built's counts stay as they were; the run's are in its context.
            for i, (name, attribute) in enumerate(REPLAN_COUNTS.items()):
                if attribute:
                    counts[i] += getattr(waypoint_planner, attribute) - before[name]
                    setattr(waypoint_planner, attribute, before[name])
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
                JoinBasePoses(forecast, now, kinds)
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
                    attitudes[j] = self.foothold_rule.stance_attitude(
                        stances[j], legs[j], stances[j + 1][legs[j]], half, w[j]
                    )
                pitch_to, roll_to, base_z = attitudes[j]
                target = np.array([*w[j], base_z + sinking])
                if nominal.kind == "shift":
                    turn = SegmentAttitude((yaw, pitch, roll), (half, pitch_to, roll_to))
                    segment = dc.replace(nominal, base_from=base, base_to=target, **turn)
                else:
                    foot_from, foot_to = stances[j][legs[j]], stances[j + 1][legs[j]]
                    turn = SegmentAttitude((half, pitch_to, roll_to), (headings[j], pitch_to, roll_to))
                    height = self.foothold_rule.swing_height(foot_from, foot_to, count=False)
                    segment = dc.replace(nominal, base_from=target, base_to=target, swing_height=height, **turn)
                    segment.foot_from, segment.foot_to = foot_from, foot_to
                    base, yaw, pitch, roll = target, headings[j], pitch_to, roll_to
                at_rest = stances[j]
            else:
                # The last shift and the final hold: standing where the last step left the base.
                segment = dc.replace(nominal, base_from=base, base_to=base, **SegmentAttitude((yaw, pitch, roll)))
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
