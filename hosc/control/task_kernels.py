"""The paper's tasks' rows as compiled code (numba): one function per task kind, which both the compiled tick
(hosc.control.kernels) and the task's class (hosc.control.tasks, its Evaluate) call, so that a change to a task
changes every path.

Each writes the task's rows J (rows x 18), J_dot v and the desired r_dd = kp (r_des - r) + kd (r_dot_des - r_dot)
+ r_dd_des (Sec. VII-B) into arrays the caller zeroed, and returns the tracking error's norm where the task has
one. The references are laid out as hosc.planning.references gives them: the base's (position, velocity,
acceleration, quaternion w x y z, angular velocity, angular acceleration) and per leg the swing foot's (position,
velocity, acceleration), all in world.
"""

import math

import numpy as np
from numba import njit

_CACHE = True


@njit(cache=_CACHE)
def pd(kp, kd, error, error_rate, feedforward):
    """r_dd = kp error + kd error_rate + feedforward (Sec. VII-B)."""
    return kp * error + kd * error_rate + feedforward


@njit(cache=_CACHE)
def quaternion_error(desired, actual):
    """The rotation vector of q_des q^-1 for quaternions (w, x, y, z), `desired` normalized first, `actual` unit;
    the sign of either does not matter (the log map on SO(3))."""
    n = math.sqrt(desired @ desired)
    w1, x1, y1, z1 = desired[0] / n, desired[1] / n, desired[2] / n, desired[3] / n
    w2, x2, y2, z2 = actual[0], actual[1], actual[2], actual[3]
    w = w1 * w2 + x1 * x2 + y1 * y2 + z1 * z2
    x = -w1 * x2 + x1 * w2 - y1 * z2 + z1 * y2
    y = -w1 * y2 + x1 * z2 + y1 * w2 - z1 * x2
    z = -w1 * z2 - x1 * y2 + y1 * x2 + z1 * w2
    if w < 0:
        w, x, y, z = -w, -x, -y, -z
    s = math.sqrt(x * x + y * y + z * z)
    out = np.empty(3)
    if s < 1e-12:
        out[0], out[1], out[2] = 2 * x, 2 * y, 2 * z
        return out
    angle = 2.0 * math.atan2(s, w)
    out[0], out[1], out[2] = x * (angle / s), y * (angle / s), z * (angle / s)
    return out


@njit(cache=_CACHE)
def support_rows_into(jacobians, jdot_v, v, support, kd, J, jdv, rdd):
    """The support constraints J_s q_dd + J_s_dot v = -kd J_s v (Eq. 2, the feet's velocity damped): 3 rows per
    support foot (support > 0.5), in leg order."""
    k = 0
    for i in range(4):
        if support[i] > 0.5:
            J[3 * k : 3 * k + 3] = jacobians[i]
            jdv[3 * k : 3 * k + 3] = jdot_v[i]
            k += 1
    rdd[:] = -kd * (J @ v)


@njit(cache=_CACHE)
def base_position_rows_into(q, v, base_ref, kp, kd, J, rdd):
    """The base origin's position along the base reference (3 rows); returns |error|."""
    error = base_ref[0:3] - q[4:7]
    for a in range(3):
        J[a, 3 + a] = 1.0
    rdd[:] = pd(kp, kd, error, base_ref[3:6] - v[3:6], base_ref[6:9])
    return math.sqrt(error @ error)


@njit(cache=_CACHE)
def base_orientation_rows_into(q, v, base_ref, kp, kd, J, rdd):
    """The base orientation along the reference quaternion (3 rows, the rotation vector of q_des q^-1); returns
    |error|."""
    error = quaternion_error(base_ref[9:13], q[0:4])
    for a in range(3):
        J[a, a] = 1.0
    rdd[:] = pd(kp, kd, error, base_ref[13:16] - v[0:3], base_ref[16:19])
    return math.sqrt(error @ error)


@njit(cache=_CACHE)
def swing_foot_error(positions, support, foot_ref):
    """The largest distance of a swing foot (support <= 0.5) from its reference [m]; 0 with none."""
    worst = 0.0
    for i in range(4):
        if support[i] <= 0.5:
            error = foot_ref[9 * i : 9 * i + 3] - positions[i]
            worst = max(worst, math.sqrt(error @ error))
    return worst


@njit(cache=_CACHE)
def swing_foot_rows_into(positions, jacobians, jdot_v, v, support, foot_ref, kp, kd, J, jdv, rdd):
    """The swing feet along their references: 3 rows per swing foot (support <= 0.5), in leg order."""
    k = 0
    for i in range(4):
        if support[i] > 0.5:
            continue
        J[3 * k : 3 * k + 3] = jacobians[i]
        jdv[3 * k : 3 * k + 3] = jdot_v[i]
        error = foot_ref[9 * i : 9 * i + 3] - positions[i]
        rate = foot_ref[9 * i + 3 : 9 * i + 6] - jacobians[i] @ v
        rdd[3 * k : 3 * k + 3] = pd(kp, kd, error, rate, foot_ref[9 * i + 6 : 9 * i + 9])
        k += 1


@njit(cache=_CACHE)
def joint_posture_rows_into(q, v, q_nominal, kp, kd, J, rdd):
    """The joints at their nominal angles (12 rows); returns |error|."""
    error = q_nominal - q[7:]
    for a in range(12):
        J[a, 6 + a] = 1.0
    rdd[:] = pd(kp, kd, error, -v[6:], np.zeros(12))
    return math.sqrt(error @ error)
