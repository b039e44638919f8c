"""The static walk's references at a time, compiled (numba, cached on disk).

FootstepPlanner evaluates its references for the controller at every tick and for the loggers and the run
monitor in between (about 600 times a simulated second). In Python that is some 50 us a time inside a walk: a
few dozen small numpy operations and scalar functions, each with its per-call overhead. Here it is one call
over the plan's segments laid out as arrays (WalkSegments), with the same arithmetic as the Python methods
(FootstepPlanner.base_reference_at, foot_references_at, load_transition_at and references_at), which stay as its
reference: a test compares the two over a walk.
"""

import collections
import math

import numpy as np
from numba import njit

from hosc.planning.references import (
    BASE_REFERENCE_SIZE,
    LOAD_TRANSITION_SIZE,
    SUPPORT_STATE_SIZE,
    SWING_FOOT_REFERENCE_SIZE,
)

KIND_HOLD = 0
KIND_SHIFT = 1
KIND_SWING = 2

# The layout of references_at's vector.
SUPPORT_START = 0
BASE_START = SUPPORT_START + SUPPORT_STATE_SIZE
FEET_START = BASE_START + BASE_REFERENCE_SIZE
TRANSITION_START = FEET_START + SWING_FOOT_REFERENCE_SIZE
REFERENCES_SIZE = TRANSITION_START + LOAD_TRANSITION_SIZE
# A segment's positions in one row: base end points, headings, pitches and rolls, a swing's clearance and its foot's end
# points, feet at rest.
ROW_BASE_FROM = 0
ROW_BASE_TO = 3
ROW_YAW_FROM = 6
ROW_YAW_TO = 7
ROW_PITCH_FROM = 8
ROW_PITCH_TO = 9
ROW_ROLL_FROM = 10
ROW_ROLL_TO = 11
ROW_SWING_HEIGHT = 12
ROW_FOOT_FROM = 13
ROW_FOOT_TO = 16
ROW_FEET = 19
ROW_SIZE = ROW_FEET + SWING_FOOT_REFERENCE_SIZE

# A plan's segments as walk_references_into takes them (n segments): their start and end times, kind (KIND_*),
# swing leg (-1 for none), the landed and next legs of a shift (bitmasks, as load_transition holds them; 0 for
# none); for a continuous base each segment's quintic (n, 6, 2: monomial coefficients in the phase s) and duration,
# and whether the base is continuous; the positions of every segment as built (n, ROW_SIZE); the gait's swing
# duration and touchdown depth.
WalkSegments = collections.namedtuple(
    "WalkSegments",
    [
        "t0",
        "t1",
        "kind",
        "leg",
        "landed_legs",
        "next_legs",
        "quintic",
        "quintic_duration",
        "continuous",
        "forecast",
        "swing_duration",
        "touchdown_depth",
    ],
)


@njit(cache=True)
def _minimum_jerk(s, duration):
    # As hosc.planning.balance_plan.MinimumJerkBlend.
    b = s * s * s * (10.0 - 15.0 * s + 6.0 * s * s)
    db = 30.0 * s * s * (1.0 - s) ** 2 / duration
    ddb = 60.0 * s * (1.0 - s) * (1.0 - 2.0 * s) / duration**2
    return b, db, ddb


@njit(cache=True)
def _swing_blend(t, T):
    # As hosc.planning.trajectories.SwingBlend.
    t = min(max(t, 0.0), T)
    w = math.pi / T
    return 0.5 - 0.5 * math.cos(w * t), 0.5 * w * math.sin(w * t), 0.5 * w * w * math.cos(w * t)


@njit(cache=True)
def swing_into(t, T, foot_from, foot_to, step_height, touchdown_depth, foot):
    """The swing foot's position, velocity and acceleration t into a swing of duration T (Sec. VII-A with
    errata 1; hosc.planning.trajectories.SwingTrajectory) into foot[0:9]."""
    s, ds, dds = _swing_blend(t, T)
    tau = min(max(t, 0.0), T)
    w = math.pi / T
    h = step_height * math.sin(w * tau) ** 2
    dh = step_height * w * math.sin(2 * w * tau)
    ddh = 2 * step_height * w * w * math.cos(2 * w * tau)
    for c in range(3):
        delta = foot_to[c] - foot_from[c] - (touchdown_depth if c == 2 else 0.0)
        foot[c] = foot_from[c] + s * delta
        foot[3 + c] = ds * delta
        foot[6 + c] = dds * delta
    foot[2] += h
    foot[5] += dh
    foot[8] += ddh


@njit(cache=True)
def attitude_into(yaw, pitch, roll, rates, accelerations, base):
    # As hosc.planning.trajectories.AttitudeReference: the quaternion (wxyz) of Rz(yaw) Ry(pitch) Rx(roll)
    # and the angular velocity and acceleration in the world, for the rates and accelerations (yaw, pitch, roll)
    # as tuples. Scalars only: this runs at every evaluation of the references.
    yaw_rate, pitch_rate, roll_rate = rates
    yaw_acceleration, pitch_acceleration, roll_acceleration = accelerations
    cz, sz = math.cos(yaw / 2), math.sin(yaw / 2)
    cy, sy = math.cos(pitch / 2), math.sin(pitch / 2)
    cx, sx = math.cos(roll / 2), math.sin(roll / 2)
    w, x, y, z = cz * cy, -sz * sy, cz * sy, sz * cy  # Rz Ry
    base[9], base[10], base[11], base[12] = w * cx - x * sx, w * sx + x * cx, y * cx + z * sx, z * cx - y * sx
    c, s, ct, st = math.cos(yaw), math.sin(yaw), math.cos(pitch), math.sin(pitch)
    # w = yaw' z + pitch' a + roll' b with a = Rz y = (-s, c, 0), b = Rz Ry x; w' adds yaw' pitch' (z x a) with
    # z x a = (-c, -s, 0), and roll' (w_zy x b) with w_zy = yaw' z + pitch' a.
    b0, b1, b2 = c * ct, s * ct, -st
    w0, w1, w2 = -s * pitch_rate, c * pitch_rate, yaw_rate
    base[13] = w0 + roll_rate * b0
    base[14] = w1 + roll_rate * b1
    base[15] = w2 + roll_rate * b2
    turn = yaw_rate * pitch_rate
    base[16] = -s * pitch_acceleration + roll_acceleration * b0 - turn * c + roll_rate * (w1 * b2 - w2 * b1)
    base[17] = c * pitch_acceleration + roll_acceleration * b1 - turn * s + roll_rate * (w2 * b0 - w0 * b2)
    base[18] = yaw_acceleration + roll_acceleration * b2 + roll_rate * (w0 * b1 - w1 * b0)


@njit(cache=True)
def walk_references_into(t, segments, rows, start, offset, lift_off, out):
    """Writes [support_state; base_references; swing_foot_references; load_transition] at time t into out.

    segments: the plan's WalkSegments. rows (m, ROW_SIZE): the positions of segments start to start + m - 1
    (ROW_* layout: base end points, headings, pitches and rolls, the swing's clearance and its foot's end points,
    the feet at rest laid out as the foot references), as replanned; the segments outside rows take theirs from
    the forecast. offset: the anchor offset (3); lift_off: [measured - planned start of the swing foot (3); index
    of its segment].
    """
    t0, t1, kind, leg = segments.t0, segments.t1, segments.kind, segments.leg
    landed_legs, next_legs, forecast = segments.landed_legs, segments.next_legs, segments.forecast
    quintic, quintic_duration, continuous = segments.quintic, segments.quintic_duration, segments.continuous
    swing_duration, touchdown_depth = segments.swing_duration, segments.touchdown_depth
    n = t1.shape[0]
    i = min(np.searchsorted(t1, t, side="right"), n - 1)
    r = i - start
    row = rows[r] if 0 <= r < rows.shape[0] else forecast[i]
    base_from = row[ROW_BASE_FROM : ROW_BASE_FROM + 3]
    base_to = row[ROW_BASE_TO : ROW_BASE_TO + 3]
    foot_from = row[ROW_FOOT_FROM : ROW_FOOT_FROM + 3]
    foot_to = row[ROW_FOOT_TO : ROW_FOOT_TO + 3]
    yaw_from, yaw_to = row[ROW_YAW_FROM], row[ROW_YAW_TO]
    pitch_from, pitch_to = row[ROW_PITCH_FROM], row[ROW_PITCH_TO]
    roll_from, roll_to = row[ROW_ROLL_FROM], row[ROW_ROLL_TO]
    step_height = row[ROW_SWING_HEIGHT]
    out[:] = 0.0
    k = kind[i]
    # support_state
    for f in range(SUPPORT_STATE_SIZE):
        out[SUPPORT_START + f] = 1.0
    if k == KIND_SWING:
        out[SUPPORT_START + leg[i]] = 0.0
    # base_references: position, velocity, acceleration, heading about the vertical, its rate and acceleration.
    base = out[BASE_START : BASE_START + BASE_REFERENCE_SIZE]
    if continuous and k != KIND_HOLD:
        T = quintic_duration[i]
        s = min(max((t - t0[i]) / T, 0.0), 1.0)
        for c in range(2):
            p = v = a = 0.0
            power = 1.0  # s^j
            for j in range(6):
                m = quintic[i, j, c]
                p += power * m
                if j + 1 < 6:
                    v += (j + 1) * power * quintic[i, j + 1, c]
                if j + 2 < 6:
                    a += (j + 2) * (j + 1) * power * quintic[i, j + 2, c]
                power *= s
            base[c] = p
            base[3 + c] = v / T
            base[6 + c] = a / (T * T)
        base[2] = base_from[2]
    elif k == KIND_SHIFT:
        duration = t1[i] - t0[i]
        b, db, ddb = _minimum_jerk((t - t0[i]) / duration, duration)
        for c in range(3):
            delta = base_to[c] - base_from[c]
            base[c] = base_from[c] + b * delta
            base[3 + c] = db * delta
            base[6 + c] = ddb * delta
    else:
        for c in range(3):
            base[c] = base_from[c]
    # The heading, pitch and roll: minimum-jerk turns over each segment from their values at its start to those
    # at its end; R = Rz(yaw) Ry(pitch) Rx(roll).
    if k == KIND_HOLD:
        attitude_into(yaw_to, pitch_to, roll_to, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), base)
    else:
        duration = t1[i] - t0[i]
        b, db, ddb = _minimum_jerk((t - t0[i]) / duration, duration)
        turn, tilt, lean = yaw_to - yaw_from, pitch_to - pitch_from, roll_to - roll_from
        attitude_into(
            yaw_from + b * turn,
            pitch_from + b * tilt,
            roll_from + b * lean,
            (db * turn, db * tilt, db * lean),
            (ddb * turn, ddb * tilt, ddb * lean),
            base,
        )
    for c in range(3):
        base[c] += offset[c]
    # swing_foot_references: the feet at rest, the swing foot on its trajectory (Sec. VII-A with errata 1).
    feet = out[FEET_START : FEET_START + SWING_FOOT_REFERENCE_SIZE]
    feet[:] = row[ROW_FEET : ROW_FEET + SWING_FOOT_REFERENCE_SIZE]
    if k == KIND_SWING:
        swing_into(t - t0[i], swing_duration, foot_from, foot_to, step_height, touchdown_depth, feet[9 * leg[i] :])
    for f in range(SUPPORT_STATE_SIZE):
        for c in range(3):
            feet[9 * f + c] += offset[c]
    if k == KIND_SWING and int(lift_off[3]) == i:
        s, ds, dds = _swing_blend(t - t0[i], swing_duration)
        j = 9 * leg[i]
        for c in range(3):
            feet[j + c] += (1.0 - s) * lift_off[c]
            feet[j + 3 + c] -= ds * lift_off[c]
            feet[j + 6 + c] -= dds * lift_off[c]
    # load_transition: the shift's way-points, landed and next legs, elapsed fraction (Eq. 33).
    transition = out[TRANSITION_START : TRANSITION_START + LOAD_TRANSITION_SIZE]
    if k == KIND_SHIFT:
        for c in range(3):
            transition[c] = base_from[c]
            transition[3 + c] = base_to[c]
        transition[6] = landed_legs[i]
        transition[7] = next_legs[i]
        transition[8] = (t - t0[i]) / (t1[i] - t0[i])
        if landed_legs[i] > 0 or next_legs[i] > 0:
            for c in range(3):
                if continuous:
                    transition[3 + c] = transition[c]
                transition[c] += offset[c]
                transition[3 + c] += offset[c]
