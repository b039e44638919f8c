"""The static walk's plan as built (Sec. VII-A): its segments, laid out by the gait's contact schedule, the
foothold rule and the base motion, and their references in Python (the executable reference of
reference_kernels, which FootstepPlanner follows and replans).
"""

import numpy as np

from hosc.forces.contact_forces import StaticTangentialFriction
from hosc.model.naming import LEGS
from hosc.model.starleth import FOOT_RADIUS
from hosc.model.terrain import Terrain
from hosc.planning import reference_kernels
from hosc.planning.balance_plan import BalancePlan, MinimumJerkBlend, Segment
from hosc.planning.base_motion import QUINTIC_BASIS, ContinuousBaseKnots, WaypointPlanner
from hosc.planning.footholds import FootholdRule
from hosc.planning.gait import GAIT_SCHEDULES, GaitConfig
from hosc.planning.references import (
    SWING_FOOT_REFERENCE_SIZE,
    base_reference,
    foot_reference_slices,
    legs_mask,
    load_transition,
)
from hosc.planning.trajectories import AttitudeReference, SegmentAttitude, SwingTrajectory


class WalkPlan(BalancePlan):
    """The static walk's segments and references as planned when the system is built, on the known terrain, with the
    receding three-step way-point QP (or the continuous base's one QP); the references of BalancePlan's output
    ports, evaluated in Python (FootstepPlanner compiles them and replans)."""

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
        # The contact schedule the segments are laid out by (gait.schedule).
        self.schedule = GAIT_SCHEDULES[config.schedule](config)
        self._home_stance = home_stance
        self._terrain = terrain
        self._foot_weighting = foot_weighting
        self.diagonal_shifts = 0
        self.footholds: list[np.ndarray] = []  # foot centres (4 x 3) after each step
        self.swing_legs: list[int] = []
        self.waypoints: list[np.ndarray] = []
        # The friction Eq. (29) needs, quasi-statically, with the CoG above each way-point (the base stands for
        # the CoG; StaticTangentialFriction): what the plan asks of the terrain before any dynamics.
        self.waypoint_friction: list[float] = []
        super().__init__(config=config, base_position=base_position, foot_positions=foot_positions)
        # A segment's index by identity: list.index would compare the dataclasses field by field (about 2 us a
        # segment, and the references are evaluated every controller tick).
        self._index_of = {id(segment): i for i, segment in enumerate(self.segments)}
        self._references_of = []
        for feet in (self._planned_feet(i) for i in range(len(self.segments))):
            references = np.zeros(SWING_FOOT_REFERENCE_SIZE)
            references.reshape(len(LEGS), 9)[:, 0:3] = feet
            self._references_of.append(references)
        self._segment_arrays, self._rows = self._lay_out_segments()

    def _lay_out_segments(self) -> tuple:
        """The segments as reference_kernels.walk_references_into takes them, and their positions as rows."""
        n = len(self.segments)
        kinds = {"hold": reference_kernels.KIND_HOLD, "shift": reference_kernels.KIND_SHIFT}
        kinds["swing"] = reference_kernels.KIND_SWING
        quintic, quintic_duration = np.zeros((n, 6, 2)), np.ones(n)
        for i, segment in enumerate(self.segments):
            if self._knots is not None and segment.kind != "hold":
                quintic_duration[i], quintic[i] = self._quintics[i - 1]  # segment i is phase i - 1 (after the hold)
        rows = np.array([self._row(segment, self._references_of[i]) for i, segment in enumerate(self.segments)])
        arrays = reference_kernels.WalkSegments(
            t0=np.array([seg.t0 for seg in self.segments]),
            t1=np.array([seg.t1 for seg in self.segments]),
            kind=np.array([kinds[seg.kind] for seg in self.segments], dtype=np.int64),
            leg=np.array([-1 if seg.leg is None else seg.leg for seg in self.segments]),
            landed_legs=np.array([legs_mask(seg.landed_legs) for seg in self.segments]),
            next_legs=np.array([legs_mask(seg.next_legs) for seg in self.segments]),
            quintic=quintic,
            quintic_duration=quintic_duration,
            continuous=self._knots is not None,
            forecast=rows,
            swing_duration=float(self._gait.swing_duration),
            touchdown_depth=float(self._gait.touchdown_depth),
        )
        return arrays, rows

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

    # The foothold rule's counts for the plan as built (FootholdRule).
    shortened_steps = property(lambda self: self.foothold_rule.shortened_steps)
    edge_moved_footholds = property(lambda self: self.foothold_rule.edge_moved_footholds)
    capped_swing_heights = property(lambda self: self.foothold_rule.capped_swing_heights)
    edge_footholds = property(lambda self: self.foothold_rule.edge_footholds)

    # The way-point QP's relaxations for the plan as built (WaypointPlanner), counted by step.
    zmp_relaxed_steps = property(lambda self: self.waypoint_planner.zmp_relaxed_steps)
    friction_relaxed_steps = property(lambda self: self.waypoint_planner.friction_relaxed_steps)
    horizon_relaxed_steps = property(lambda self: self.waypoint_planner.horizon_relaxed_steps)
    intersection_relaxed_steps = property(lambda self: self.waypoint_planner.intersection_relaxed_steps)
    torque_unmapped_steps = property(lambda self: self.waypoint_planner.torque_unmapped_steps)

    def _make_segments(self) -> list[Segment]:
        g = self._gait
        feet = self._feet0.copy()
        base = self._base0.copy()
        base_height = base[2] - np.mean(
            [self._terrain.sphere_resting_point(f[0], f[1], FOOT_RADIUS)[1][2] for f in feet]
        )
        self._base_height = base_height
        self.foothold_rule = FootholdRule(self._gait, self._terrain, self._home_stance, base_height)
        self.waypoint_planner = WaypointPlanner(
            self._gait, self._terrain, self.foothold_rule, self._robot_weight, self._torque_limits
        )
        # Footholds of every step of the walk, by the rule: gait.steps of them, or until the centroid has covered
        # the distance.
        schedule = self.schedule
        plans, legs = [], []
        start = feet[:, :2].mean(axis=0)
        k = 0
        while (
            (k < g.steps)
            if g.steps > 0
            else (np.linalg.norm(feet[:, :2].mean(axis=0) - start) < g.distance and k < 400)
        ):
            swinging = schedule.swing_legs(k)
            if len(swinging) != 1:
                raise ValueError(
                    f"gait.schedule={g.schedule!r} swings legs {[LEGS[i] for i in swinging]} in step {k}; allowed: "
                    "one leg per step (the walk's foothold rule and swing references move one leg at a time)"
                )
            (leg,) = swinging
            new = feet.copy()
            new[leg] = self.foothold_rule.next_foothold(feet, leg, base[2], self.foothold_rule.commanded_heading(k))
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
                    (
                        plans[k + j][0],
                        legs[k + j],
                        plans[k + j][1][legs[k + j]],
                        self.foothold_rule.commanded_heading(k + j),
                    )
                    for j in range(horizon)
                ]
                w, pure_shift = self.waypoint_planner.waypoints(
                    previous,
                    triangles[k : k + horizon + 1],
                    horizon,
                    triangles[k - 1] if k > 0 else None,
                    base_height,
                    stances=stance_steps,
                )
                if w is None:
                    raise RuntimeError(
                        f"no base way-point for step {k} inside its support triangle shrunk by "
                        f"gait.support_margin={g.support_margin}; reduce the margin or the step length"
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
        # Segments: the schedule's shift (four feet) to w_k, then the swing of leg k.
        segments = [Segment("hold", 0.0, g.settle_duration, base, base)]
        t = g.settle_duration
        for k, ((before, after), leg) in enumerate(zip(plans, legs, strict=True)):
            shift_phase, swing_phase = schedule.step_phases(k)
            yaw = self.foothold_rule.commanded_heading(k)
            half = (segments[-1].yaw_to + yaw) / 2
            # On sloped ground the base pitches to the plane of the feet that carry the swing, in the shift, and
            # holds that through the swing.
            pitch, roll, base_z = self.foothold_rule.stance_attitude(before, leg, after[leg], half, waypoints[k])
            target = np.array([*waypoints[k], base_z])
            start = segments[-1].base_to
            shift = shift_phase.duration
            # The base turns through each step, half in its shift and half in its swing, to the heading commanded
            # by the step's touchdown (gait.yaw_rate on average); turning about its own vertical, it keeps the CoG
            # where the way-points put it.
            before_shift = (segments[-1].yaw_to, segments[-1].pitch_to, segments[-1].roll_to)
            turn = SegmentAttitude(before_shift, (half, pitch, roll))
            segments.append(
                Segment(
                    "shift",
                    t,
                    t + shift,
                    start,
                    target,
                    landed_legs=shift_phase.landed_legs,
                    next_legs=shift_phase.next_legs,
                    **turn,
                )
            )
            t += shift
            swing_end = target
            if self._knots is not None:
                swing_end = np.array([*self._knots[2 * k + 2, 0], target[2]])
            swing = Segment(
                "swing",
                t,
                t + swing_phase.duration,
                target,
                swing_end,
                swing_phase.legs,
                swing_height=self.foothold_rule.swing_height(before[leg], after[leg], count=True),
                **SegmentAttitude((half, pitch, roll), (yaw, pitch, roll)),
            )
            swing.foot_from, swing.foot_to, swing.feet = before[leg], after[leg], before
            segments.append(swing)
            t += swing_phase.duration
            self.footholds.append(after)
            self.swing_legs.append(leg)
            self.waypoints.append(target)
        last = segments[-1].base_to
        final = last if self._knots is None else np.array([*self._knots[-1, 0], last[2]])
        level = SegmentAttitude((segments[-1].yaw_to, segments[-1].pitch_to, segments[-1].roll_to))
        final_phase = schedule.final_phase(len(plans))
        segments.append(
            Segment("shift", t, t + final_phase.duration, last, final, landed_legs=final_phase.landed_legs, **level)
        )
        t += final_phase.duration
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
            self._quintics.append((T, QUINTIC_BASIS.T @ ends))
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
