"""The walking figures of hosc's metrics (docs/reference.md), from a run's state log and its footstep plan."""

import numpy as np

from hosc.model.naming import FEET, NUM_POSITIONS
from hosc.model.robot_model import RobotModel
from hosc.planning.base_motion import SupportMargin
from hosc.planning.references import foot_reference_slices
from hosc.planning.walk_plan import WalkPlan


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
    model = RobotModel()
    x = states[4]
    walk_start = plan.segments[1].t0
    walk_end = min(plan.duration(), float(times[-1]))
    distance = float(x[-1] - x[0])
    duration = walk_end - walk_start
    # The base's travel over the walking time, from the samples nearest its start and end.
    start, end = np.searchsorted(times, [walk_start, walk_end])
    end = min(end, len(times) - 1)
    walked = float(x[end] - x[start]) if duration > 0 else 0.0
    # The plan as built, not as replanned: feet that land short move every later reference back with them.
    planned_travel = plan.base_reference_at(plan.duration())[0] - plan.base_reference_at(0.0)[0]
    swing_errors, margins, touchdown_errors, swing_foot_errors = [], [], [], []
    for segment in plan.segments:
        if segment.kind != "swing" or segment.t0 > times[-1]:
            continue
        inside = (times >= segment.t0) & (times <= segment.t1)
        stance_feet = [FEET[i] for i in range(len(FEET)) if i != segment.leg]
        for k in np.flatnonzero(inside):
            reference = base_references[:3, k]
            swing_errors.append(np.linalg.norm(reference - states[4:7, k]))
            model.SetState(states[:19, k], np.zeros(18))
            # The triangle of the stance feet where they are (not where they were planned).
            stance = np.array([model.CalcFootPosition(foot)[:2] for foot in stance_feet])
            margins.append(SupportMargin(model.CalcCenterOfMass()[:2], stance))
            foot_reference = foot_references[foot_reference_slices(segment.leg)[0], k]
            swing_foot_errors.append(np.linalg.norm(model.CalcFootPosition(FEET[segment.leg]) - foot_reference))
        after = np.flatnonzero(times >= segment.t1 + 0.05)
        if len(after):
            model.SetState(states[:19, after[0]], np.zeros(18))
            foot = model.CalcFootPosition(FEET[segment.leg])
            # The foothold as the controller had it at touchdown: the swing's reference at its last sample.
            last = max(np.searchsorted(times, segment.t1, side="right") - 1, 0)
            target = foot_references[foot_reference_slices(segment.leg)[0], last]
            touchdown_errors.append(float(np.linalg.norm((foot - target)[:2])))
    # The base's heading about the vertical from its quaternion (w, x, y, z), unwrapped over the run.
    w, qx, qy, qz = states[0:4]
    heading = np.unwrap(np.arctan2(2 * (w * qz + qx * qy), 1 - 2 * (qy * qy + qz * qz)))
    out = {
        "distance_m": distance,
        "lateral_distance_m": float(states[5, -1] - states[5, 0]),
        "heading_change_rad": float(heading[-1] - heading[0]),
        "mean_speed_mps": walked / duration if duration > 0 else 0.0,
        "distance_short_m": float(planned_travel - distance),
        "steps": int(sum(1 for s in plan.segments if s.kind == "swing" and s.t1 <= times[-1])),
        # The friction the plan asks of the terrain before any dynamics (Eq. 29, standing still at each way-point).
        "planned_friction_max": float(max(plan.waypoint_friction, default=0.0)),
    }
    if swing_errors:
        out["base_pos_swing_mean_abs_error_m"] = float(np.mean(swing_errors))
        out["support_margin_min_m"] = float(np.min(margins))
        out["swing_foot_rms_error_m"] = float(np.sqrt(np.mean(np.square(swing_foot_errors))))
    if touchdown_errors:
        out["touchdown_error_max_m"] = float(np.max(touchdown_errors))
    return out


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
    true_values, errors = [], []
    tick = np.searchsorted(np.asarray(log_times) - period, times - 1e-9 * period)
    for segment in plan.segments:
        if segment.kind != "swing":
            continue
        rows = [NUM_POSITIONS + 6 + 3 * segment.leg + j for j in range(3)]
        for k in np.flatnonzero((times[:-1] >= segment.t0) & (times[1:] <= segment.t1)):
            if tick[k + 1] <= tick[k]:
                continue
            actual = (states[rows, k + 1] - states[rows, k]) / (times[k + 1] - times[k])
            commanded = qdd[[r - NUM_POSITIONS for r in rows], tick[k] : tick[k + 1]].mean(axis=1)
            true_values.append(actual)
            errors.append(commanded - actual)
    if not true_values:
        return {"swing_qdd_rms_radps2": None, "swing_qdd_error_rms_radps2": None}
    return {
        "swing_qdd_rms_radps2": float(np.sqrt(np.mean(np.square(true_values)))),
        "swing_qdd_error_rms_radps2": float(np.sqrt(np.mean(np.square(errors)))),
    }
