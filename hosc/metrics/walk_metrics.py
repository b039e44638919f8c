"""The walking figures of hosc's metrics (docs/reference.md), from a run's state log and its footstep plan."""

import numpy as np

from hosc.model.naming import FEET, NUM_POSITIONS
from hosc.model.robot_model import RobotModel
from hosc.planning.base_motion import SupportMargin
from hosc.planning.references import foot_reference_slices
from hosc.planning.walk_plan import WalkPlan


class WalkFigures:
    """WalkMetrics over a run whose logs arrive in consecutive pieces (add), each starting where the last one ended
    (its first sample may repeat the last one's): a long run keeps the figures' per-sample values, not its logs.
    One piece with the whole run gives WalkMetrics."""

    def __init__(self, plan: WalkPlan):
        self._plan = plan
        self._model = RobotModel()
        self._swings = [segment for segment in plan.segments if segment.kind == "swing"]
        self._walk_start = plan.segments[1].t0
        self._until = -np.inf  # the last sample's time so far
        self._first = None  # x, y and the heading at the first sample
        self._last = None  # x, y, the raw heading and the unwrapped one at the last sample
        self._x_walk_start = None  # x at the first sample at or after the walk's start
        self._x_plan_end = None  # ... and at or after the plan's end
        self._targets = {}  # swing -> its foot's reference at its last sample at or before its end
        self._touched = set()  # the swings whose touchdown error is in
        # Per-sample values, one array per piece (a long run's memory: 8 bytes a value).
        self._swing_errors, self._margins, self._touchdown_errors, self._swing_foot_errors = [], [], [], []

    def add(self, times: np.ndarray, states: np.ndarray, base_references: np.ndarray, foot_references) -> None:
        """The next piece of the state log (samples x [q; v] columns as logged by Drake) and of the planner's
        outputs logged at the same times (19 and 36 x samples)."""
        new = np.flatnonzero(times > self._until)
        if not len(new):
            return
        model, x = self._model, states[4]
        swing_errors, margins, touchdown_errors, swing_foot_errors = [], [], [], []
        # The base's heading about the vertical from its quaternion (w, x, y, z), unwrapped over the run.
        w, qx, qy, qz = states[0:4, new]
        raw = np.arctan2(2 * (w * qz + qx * qy), 1 - 2 * (qy * qy + qz * qz))
        if self._first is None:
            heading = np.unwrap(raw)
            self._first = (float(x[new[0]]), float(states[5, new[0]]), heading[0])
        else:
            _, _, last_raw, last_heading = self._last
            heading = np.unwrap(np.concatenate([[last_raw], raw]))[1:] - last_raw + last_heading
        self._last = (float(x[new[-1]]), float(states[5, new[-1]]), raw[-1], heading[-1])
        plan_end = self._plan.duration()
        for marker, at in (("_x_walk_start", self._walk_start), ("_x_plan_end", plan_end)):
            if getattr(self, marker) is None:
                reached = new[times[new] >= at]
                if len(reached):
                    setattr(self, marker, float(x[reached[0]]))
        for index, segment in enumerate(self._swings):
            inside = new[(times[new] >= segment.t0) & (times[new] <= segment.t1)]
            stance_feet = [FEET[i] for i in range(len(FEET)) if i != segment.leg]
            foot_rows = foot_reference_slices(segment.leg)[0]
            for k in inside:
                reference = base_references[:3, k]
                swing_errors.append(np.linalg.norm(reference - states[4:7, k]))
                model.SetState(states[:19, k], np.zeros(18))
                # The triangle of the stance feet where they are (not where they were planned).
                stance = np.array([model.CalcFootPosition(foot)[:2] for foot in stance_feet])
                margins.append(SupportMargin(model.CalcCenterOfMass()[:2], stance))
                foot_reference = foot_references[foot_rows, k]
                swing_foot_errors.append(np.linalg.norm(model.CalcFootPosition(FEET[segment.leg]) - foot_reference))
            # The foothold as the controller had it at touchdown: the swing's reference at its last sample.
            before = new[times[new] <= segment.t1]
            if len(before):
                self._targets[index] = foot_references[foot_rows, before[-1]]
            after = new[times[new] >= segment.t1 + 0.05]
            if len(after) and index not in self._touched:
                self._touched.add(index)
                model.SetState(states[:19, after[0]], np.zeros(18))
                foot = model.CalcFootPosition(FEET[segment.leg])
                target = self._targets.get(index, foot_references[foot_rows, new[0]])
                touchdown_errors.append(float(np.linalg.norm((foot - target)[:2])))
        for values, piece in (
            (self._swing_errors, swing_errors),
            (self._margins, margins),
            (self._touchdown_errors, touchdown_errors),
            (self._swing_foot_errors, swing_foot_errors),
        ):
            values.append(np.asarray(piece, dtype=float))
        self._until = float(times[new[-1]])

    def result(self) -> dict:
        """The figures of WalkMetrics over the pieces added."""
        plan = self._plan
        (x0, y0, heading0), (x1, y1, _, heading1) = self._first, self._last
        walk_end = min(plan.duration(), self._until)
        duration = walk_end - self._walk_start
        if duration > 0:
            end = self._x_plan_end if plan.duration() <= self._until and self._x_plan_end is not None else x1
            walked = end - self._x_walk_start
        else:
            walked = 0.0
        distance = x1 - x0
        # The plan as built, not as replanned: feet that land short move every later reference back with them.
        planned_travel = plan.base_reference_at(plan.duration())[0] - plan.base_reference_at(0.0)[0]
        out = {
            "distance_m": distance,
            "lateral_distance_m": y1 - y0,
            "heading_change_rad": float(heading1 - heading0),
            "mean_speed_mps": walked / duration if duration > 0 else 0.0,
            "distance_short_m": float(planned_travel - distance),
            "steps": int(sum(1 for s in self._swings if s.t1 <= self._until)),
            # The friction the plan asks of the terrain before any dynamics (Eq. 29, standing still at each
            # way-point).
            "planned_friction_max": float(max(plan.waypoint_friction, default=0.0)),
        }
        swing_errors, margins, touchdown_errors, swing_foot_errors = (
            np.concatenate(values) if values else np.zeros(0)
            for values in (self._swing_errors, self._margins, self._touchdown_errors, self._swing_foot_errors)
        )
        if len(swing_errors):
            out["base_pos_swing_mean_abs_error_m"] = float(np.mean(swing_errors))
            out["support_margin_min_m"] = float(np.min(margins))
            out["swing_foot_rms_error_m"] = float(np.sqrt(np.mean(np.square(swing_foot_errors))))
        if len(touchdown_errors):
            out["touchdown_error_max_m"] = float(np.max(touchdown_errors))
        return out


def WalkMetrics(
    plan: WalkPlan, times: np.ndarray, states: np.ndarray, base_references: np.ndarray, foot_references
) -> dict:
    """distance_m (along the world x axis), lateral_distance_m (along y), heading_change_rad (the base's turn about
    the vertical, positive to the left), mean_speed_mps (over the walking time: from the first step to the plan's
    end, or to the run's end if it ends first), distance_short_m (how much less the base travelled than the plan's
    base references do from start to end, before any replanning or re-anchoring; negative: further),
    base_pos_swing_mean_abs_error_m, support_margin_min_m, touchdown_error_max_m, swing_foot_rms_error_m (RMS
    distance of each swing foot from its reference during its swing, Fig. 7b), planned_friction_max (the largest of
    the plan's quasi-static friction figures, WalkPlan.waypoint_friction).

    Args:
        times, states: the ground-truth state log (samples x [q; v] columns as logged by Drake).
        base_references, foot_references: the planner's outputs logged at the same times (19 and 36 x samples),
            the references the controller followed (replanned at each touchdown, or re-anchored).
    """
    figures = WalkFigures(plan)
    figures.add(times, states, base_references, foot_references)
    return figures.result()


class SwingAccelerationFigures:
    """SwingAccelerationMetrics over a run whose logs arrive in consecutive pieces (add; see WalkFigures): each
    piece's state log may start with the last sample of the piece before, and its desired accelerations must then
    hold every tick after that sample's time."""

    def __init__(self, plan: WalkPlan, period: float):
        self._swings = [segment for segment in plan.segments if segment.kind == "swing"]
        self._period = period
        self._until = -np.inf  # the end of the last interval so far
        # Per interval, one (intervals x 3) array per piece.
        self._true_values, self._errors = [], []

    def add(self, times: np.ndarray, states: np.ndarray, log_times: np.ndarray, qdd: np.ndarray) -> None:
        period = self._period
        tick = np.searchsorted(np.asarray(log_times) - period, times - 1e-9 * period)
        true_values, errors = [], []
        for segment in self._swings:
            rows = [NUM_POSITIONS + 6 + 3 * segment.leg + j for j in range(3)]
            inside = (times[:-1] >= segment.t0) & (times[1:] <= segment.t1) & (times[1:] > self._until)
            for k in np.flatnonzero(inside):
                if tick[k + 1] <= tick[k]:
                    continue
                actual = (states[rows, k + 1] - states[rows, k]) / (times[k + 1] - times[k])
                commanded = qdd[[r - NUM_POSITIONS for r in rows], tick[k] : tick[k + 1]].mean(axis=1)
                true_values.append(actual)
                errors.append(commanded - actual)
        if true_values:
            self._true_values.append(np.array(true_values))
            self._errors.append(np.array(errors))
        if len(times):
            self._until = max(self._until, float(times[-1]))

    def result(self) -> dict:
        if not self._true_values:
            return {"swing_qdd_rms_radps2": None, "swing_qdd_error_rms_radps2": None}
        true_values, errors = np.concatenate(self._true_values), np.concatenate(self._errors)
        return {
            "swing_qdd_rms_radps2": float(np.sqrt(np.mean(np.square(true_values)))),
            "swing_qdd_error_rms_radps2": float(np.sqrt(np.mean(np.square(errors)))),
        }


def SwingAccelerationMetrics(
    plan: WalkPlan,
    times: np.ndarray,
    states: np.ndarray,
    log_times: np.ndarray,
    qdd: np.ndarray,
    period: float,
) -> dict:
    """swing_qdd_rms_radps2 and swing_qdd_error_rms_radps2: how fast the swing legs' joints accelerate, and how far
    the controller's joint accelerations for them (q_dd_k of Sec. V in hybrid mode: zero without compensation)
    are from that, RMS over every swing leg joint and every log interval inside a swing.

    Both are means over each log interval: the true one the change of the logged joint velocity over it, the
    controller's the mean of its ticks in it.

    Args:
        times, states: the ground-truth state log (samples x [q; v] columns).
        log_times, qdd: the controller's desired accelerations (18 x samples) as logged at its period: the sample
            at t holds what the tick at t - period computed (a periodic log publishes before that time's update).
        period: the controller's period [s].
    """
    figures = SwingAccelerationFigures(plan, period)
    figures.add(times, states, log_times, qdd)
    return figures.result()
