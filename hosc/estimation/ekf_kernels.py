"""The OC-EKF's prediction and kinematic update (hosc.estimation.state_estimator.LeggedEkf) as compiled code.

The filter's arithmetic is a few 27 x 27 products per step; in numpy most of a step's time went to the per-call
overhead of some hundred small operations (3 x 3 blocks, Gamma series, rotation logs). These functions are the
same algorithm, written once more for numba and called once per step; LeggedEkf's Predict and Update stay as the
specification, and a test runs both side by side on sequences with touchdowns, lift-offs, slips and rejected
samples (to 1e-10).
"""

import collections
import math

import numpy as np
from numba import njit

from hosc.compiled_linalg import cholesky_lower, cholesky_solve_in_place
from hosc.model.leg_kernels import leg_in_base_into

# Per-leg status values on the estimator's `leg_status` port.
LEG_SWING, LEG_USED, LEG_TOUCHDOWN, LEG_GATED, LEG_REJECTED = 0.0, 1.0, 2.0, 3.0, 4.0
# A leg gated on this many consecutive samples has slid: its foothold is re-initialized (one gated sample is
# an outlier; the 99.95 % gate also rejects about one good sample in 2000).
GATED_SAMPLES_BEFORE_REINITIALIZATION = 3
GRAVITY = np.array([0.0, 0.0, -9.81])  # [m/s^2], the world's z up
_FACTORIALS = np.array([1.0, 1.0, 2.0, 6.0])


@njit(cache=True)
def _skew(w):
    K = np.zeros((3, 3))
    K[0, 1], K[0, 2] = -w[2], w[1]
    K[1, 0], K[1, 2] = w[2], -w[0]
    K[2, 0], K[2, 1] = -w[1], w[0]
    return K


@njit(cache=True)
def _horner(coefficients, x):
    value = 0.0
    for c in coefficients:
        value = value * x + c
    return value


@njit(cache=True)
def _gamma_coefficients(n, t, series_1, series_2):
    if t < 1.0:
        t2 = t * t
        if t >= 0.05:
            return _horner(series_1[n], t2), _horner(series_2[n], t2)
        return _horner(series_1[n, -4:], t2), _horner(series_2[n, -4:], t2)
    s, c = math.sin(t), math.cos(t)
    if n == 0:
        return s / t, (1 - c) / t**2
    if n == 1:
        return (1 - c) / t**2, (t - s) / t**3
    if n == 2:
        return (t - s) / t**3, (t**2 / 2 - 1 + c) / t**4
    return (t**2 / 2 - 1 + c) / t**4, (t**3 / 6 - t + s) / t**5


@njit(cache=True)
def gammas(omega, dt, series_1, series_2):
    """Gamma_0 ... Gamma_3 of (omega, dt), as state_estimator.Gammas: (4, 3, 3)."""
    theta = omega * dt
    K = _skew(theta)
    K2 = K @ K
    t = math.sqrt(theta @ theta)
    out = np.empty((4, 3, 3))
    for n in range(4):
        c1, c2 = _gamma_coefficients(n, t, series_1, series_2)
        out[n] = dt**n * (np.eye(3) / _FACTORIALS[n] + c1 * K + c2 * K2)
    return out


@njit(cache=True)
def so3_log(R):
    """As state_estimator.So3Log."""
    cos_angle = min(1.0, max(-1.0, (R[0, 0] + R[1, 1] + R[2, 2] - 1.0) / 2.0))
    angle = math.acos(cos_angle)
    w = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    if angle < 1e-6:
        return 0.5 * w
    if angle > math.pi - 1e-6:
        k = 0
        for j in range(1, 3):
            if R[j, j] > R[k, k]:
                k = j
        axis = (R[:, k] + R[k, :]) / 2.0
        axis[k] = math.sqrt(max(0.0, (R[k, k] + 1.0) / 2.0))
        axis /= math.sqrt(axis @ axis)
        return angle * axis
    return angle / (2.0 * math.sin(angle)) * w


@njit(cache=True)
def predict(f_tilde, omega_tilde, dt, state, P, W_constant, noise, limits, series_1, series_2):
    """LeggedEkf.Predict: `state` is [r, v, R (row-major), b_f, b_w, r_prior, v_prior, R_prior, last_imu] (42),
    updated in place with P; noise = [Q_bf, Q_w, Q_bw]; limits = [max specific force, max angular rate].
    Returns (accepted, F)."""
    accepted = f_tilde @ f_tilde <= limits[0] ** 2 and omega_tilde @ omega_tilde <= limits[1] ** 2
    if accepted:
        state[36:39] = f_tilde
        state[39:42] = omega_tilde
    r, v = state[0:3].copy(), state[3:6].copy()
    R_k = state[6:15].copy().reshape(3, 3)
    b_f, b_w = state[15:18], state[18:21]
    r_lin, v_lin = state[21:24].copy(), state[24:27].copy()
    R_lin = state[27:36].copy().reshape(3, 3)
    f_hat = state[36:39] - b_f
    omega = state[39:42] - b_w
    G = gammas(omega, dt, series_1, series_2)
    R_next = R_k @ G[0]
    a = GRAVITY + 0.5 * (R_k + R_next) @ f_hat
    r_next = r + dt * v + 0.5 * dt * dt * a
    v_next = v + dt * a
    # Observability-constrained linearization points from the priors at k and k + 1.
    omega_lin = so3_log(R_lin.T @ R_next) / dt
    f1_lin = 2.0 / dt**2 * R_lin.T @ (r_next - r_lin - dt * v_lin - 0.5 * dt**2 * GRAVITY)
    f2_lin = 1.0 / dt * R_lin.T @ (v_next - v_lin - dt * GRAVITY)
    L = gammas(omega_lin, dt, series_1, series_2)
    # TransitionMatrix(R_lin, R_next, dt, f1_lin, f2_lin, omega_lin, f_hat) with Gammas(omega_lin).
    F = np.eye(27)
    F[3:6, 6:9] = -dt * R_lin @ _skew(f2_lin)
    F[3:6, 9:12] = -0.5 * dt * (R_lin + R_next)
    F[3:6, 12:15] = 0.5 * dt * R_next @ _skew(f_hat) @ L[1].T
    F[0:3, 3:6] = dt * np.eye(3)
    F[0:3, 6:9] = -0.5 * dt * dt * R_lin @ _skew(f1_lin)
    F[0:3, 9:12] = 0.5 * dt * F[3:6, 9:12]
    F[0:3, 12:15] = 0.5 * dt * F[3:6, 12:15]
    F[6:9, 6:9] = L[0].T
    F[6:9, 12:15] = -L[1].T
    # The process noise W (LeggedEkf._ProcessNoise), with this step's R_k and Gammas.
    Q_bf, Q_w, Q_bw = noise[0], noise[1], noise[2]
    W = W_constant.copy()
    W[0:3, 9:12] = -(dt**3) / 6 * Q_bf * R_k
    W[9:12, 0:3] = W[0:3, 9:12].T
    W[3:6, 9:12] = -(dt**2) / 2 * Q_bf * R_k
    W[9:12, 3:6] = W[3:6, 9:12].T
    W[6:9, 6:9] = dt * Q_w * np.eye(3) + (G[3] + G[3].T) * Q_bw
    W[6:9, 12:15] = -G[2].T * Q_bw
    W[12:15, 6:9] = W[6:9, 12:15].T
    P[:] = F @ P @ F.T + W
    state[0:3], state[3:6] = r_next, v_next
    state[6:15] = R_next.ravel()
    state[21:24], state[24:27] = r_next, v_next
    state[27:36] = R_next.ravel()
    return accepted, F


@njit(cache=True)
def _feet_in_base(q_legs):
    """As leg_kinematics.feet_positions_and_jacobians_in_base."""
    positions = np.empty((4, 3))
    jacobians = np.empty((4, 3, 3))
    for i in range(4):
        leg_in_base_into(i, q_legs[i, 0], q_legs[i, 1], q_legs[i, 2], positions[i], jacobians[i])
    return positions, jacobians


@njit(cache=True)
def _shank_attitude(q_leg):
    haa, pitch = q_leg[0], q_leg[1] + q_leg[2]
    ca, sa, cp, sp = math.cos(haa), math.sin(haa), math.cos(pitch), math.sin(pitch)
    R_x = np.array([[1.0, 0.0, 0.0], [0.0, ca, -sa], [0.0, sa, ca]])
    R_y = np.array([[cp, 0.0, sp], [0.0, 1.0, 0.0], [-sp, 0.0, cp]])
    return R_x @ R_y


# The filter's memory the update reads and writes in place: `state` as in predict(); P (27, 27); feet, feet_lin
# (4, 3); attitude_at_touchdown (4, 3, 3); contact_count, gated_in_a_row (4, int); counters = [rejected_imu,
# rejected_encoders, gated, relinearized].
EkfMemory = collections.namedtuple(
    "EkfMemory",
    ["state", "P", "feet", "feet_lin", "attitude_at_touchdown", "contact_count", "gated_in_a_row", "counters"],
)


@njit(cache=True)
def update(q_joints, contact, normals, memory, leg_status, innovation, parameters, series_1, series_2):
    """LeggedEkf.Update, in place on `memory` (EkfMemory), `leg_status` and `innovation` (4 x 3, each leg's,
    zero for legs not used); normals (4, 3) the terrain's normal under each foothold, for the rolling correction;
    parameters = [R_s, R_alpha, foot_radius, slip_gate, max_joint_angle, the squared distance past which a foothold
    is re-linearized]. Returns False when the innovation's
    covariance was not positive definite; the contact bookkeeping, gating and touchdowns before that point are
    kept then, as the reference keeps them when it raises."""
    R_s, R_alpha, max_angle = parameters[0], parameters[1], parameters[4]
    leg_status[:] = LEG_SWING
    innovation[:] = 0.0
    q_legs = q_joints.copy().reshape(4, 3)
    valid = np.ones(4, dtype=np.bool_)
    for i in range(4):
        for j in range(3):
            if not (math.isfinite(q_legs[i, j]) and abs(q_legs[i, j]) <= max_angle):
                valid[i] = False
    if not valid.all():
        memory.counters[1] += 1
    kinematic_q = q_legs.copy()
    for i in range(4):
        if not valid[i]:
            kinematic_q[i] = 0.0
    s, J = _feet_in_base(kinematic_q)
    stance = _touchdowns(q_legs, valid, contact, s, J, memory, leg_status, R_s, R_alpha)
    if stance.shape[0] == 0:
        return True
    H, Rm, y = _measurements(q_legs, s, J, stance, normals, memory, parameters)
    PHt = memory.P @ H.T
    S = H @ PHt + Rm
    if parameters[3] > 0.0:
        stance, H, Rm, y, PHt, S = _gate(stance, H, Rm, y, PHt, S, memory, leg_status, innovation, parameters[3])
    if not _correct(stance, H, Rm, y, PHt, S, memory, leg_status, innovation, series_1, series_2):
        return False
    # LeggedEkf.Update's re-linearization of the footholds that moved from their linearization point.
    for k in range(stance.shape[0]):
        i = stance[k]
        d = memory.feet[i] - memory.feet_lin[i]
        if d @ d > parameters[5]:
            memory.feet_lin[i] = memory.feet[i]
            memory.counters[3] += 1
    return True


@njit(cache=True)
def _touchdowns(q_legs, valid, contact, s, J, memory, leg_status, R_s, R_alpha):
    """The contact bookkeeping: a foot that touched down gets its foothold and covariance (state augmentation);
    returns the legs in stance since before this sample."""
    P, contact_count = memory.P, memory.contact_count
    r = memory.state[0:3]
    R = memory.state[6:15].copy().reshape(3, 3)
    stance = np.empty(4, dtype=np.int64)
    m = 0
    for i in range(4):
        if contact[i] <= 0.5:
            contact_count[i] = 0
            continue
        if not valid[i]:
            leg_status[i] = LEG_REJECTED
            continue
        if contact_count[i] == 0:
            # p_i = r + R s_i with the covariance of that expression (state augmentation).
            memory.attitude_at_touchdown[i] = R @ _shank_attitude(q_legs[i])
            memory.feet[i] = r + R @ s[i]
            memory.feet_lin[i] = memory.feet[i]
            A = np.zeros((3, 27))
            A[:, 0:3] = np.eye(3)
            A[:, 6:9] = -R @ _skew(s[i])
            row = A @ P
            block = row @ A.T + R @ (R_s * np.eye(3) + R_alpha * (J[i] @ J[i].T)) @ R.T
            P[15 + 3 * i : 18 + 3 * i, :] = row
            P[:, 15 + 3 * i : 18 + 3 * i] = row.T
            P[15 + 3 * i : 18 + 3 * i, 15 + 3 * i : 18 + 3 * i] = block
            contact_count[i] = 1
            leg_status[i] = LEG_TOUCHDOWN
            continue
        contact_count[i] += 1
        stance[m] = i
        m += 1
    return stance[:m]


@njit(cache=True)
def _measurements(q_legs, s, J, stance, normals, memory, parameters):
    """(H, R, y) of the stance legs' kinematic measurements, rolled feet corrected along the terrain's normal."""
    R_s, R_alpha, radius = parameters[0], parameters[1], parameters[2]
    state = memory.state
    r = state[0:3]
    R = state[6:15].copy().reshape(3, 3)
    C = R.T
    C_lin = state[27:36].copy().reshape(3, 3).T
    r_prior = state[21:24]
    m = stance.shape[0]
    H = np.zeros((3 * m, 27))
    Rm = np.zeros((3 * m, 3 * m))
    y = np.empty(3 * m)
    for k in range(m):
        i = stance[k]
        H[3 * k : 3 * k + 3, 0:3] = -C_lin
        H[3 * k : 3 * k + 3, 6:9] = _skew(C_lin @ (memory.feet_lin[i] - r_prior))
        H[3 * k : 3 * k + 3, 15 + 3 * i : 18 + 3 * i] = C_lin
        Rm[3 * k : 3 * k + 3, 3 * k : 3 * k + 3] = R_s * np.eye(3) + R_alpha * (J[i] @ J[i].T)
        rolled = np.zeros(3)
        if radius != 0.0:
            phi = so3_log(R @ _shank_attitude(q_legs[i]) @ memory.attitude_at_touchdown[i].T)
            n = normals[i]
            rolled[0] = radius * (phi[1] * n[2] - phi[2] * n[1])  # rho phi x n
            rolled[1] = radius * (phi[2] * n[0] - phi[0] * n[2])
            rolled[2] = radius * (phi[0] * n[1] - phi[1] * n[0])
        y[3 * k : 3 * k + 3] = s[i] - C @ (memory.feet[i] + rolled - r)
    return H, Rm, y


@njit(cache=True)
def _gate(stance, H, Rm, y, PHt, S, memory, leg_status, innovation, gate):
    """The slip gate: drops the stance legs whose innovation's Mahalanobis distance passes `gate` (keeping the
    closest ones if every leg does); a leg gated some samples in a row gets its foothold anew at the next."""
    m = stance.shape[0]
    d2 = np.empty(m)
    for k in range(m):
        block = np.ascontiguousarray(S[3 * k : 3 * k + 3, 3 * k : 3 * k + 3])
        y_k = y[3 * k : 3 * k + 3].copy()
        d2[k] = y_k @ np.linalg.solve(block, y_k)
    keep = np.empty(m, dtype=np.bool_)
    for k in range(m):
        keep[k] = d2[k] <= gate
    if not keep.any():
        smallest = d2.min()
        for k in range(m):
            keep[k] = d2[k] <= 1.5 * smallest
    if keep.all():
        return stance, H, Rm, y, PHt, S
    for k in range(m):
        if not keep[k]:
            i = stance[k]
            leg_status[i] = LEG_GATED
            innovation[i] = y[3 * k : 3 * k + 3]
            memory.counters[2] += 1
            memory.gated_in_a_row[i] += 1
            if memory.gated_in_a_row[i] >= GATED_SAMPLES_BEFORE_REINITIALIZATION:
                # The foot has moved: the next sample re-initializes its foothold where it now is.
                memory.contact_count[i] = 0
                memory.gated_in_a_row[i] = 0
    kept = int(keep.sum())
    rows = np.empty(3 * kept, dtype=np.int64)
    legs = np.empty(kept, dtype=np.int64)
    n = 0
    for k in range(m):
        if keep[k]:
            for a in range(3):
                rows[3 * n + a] = 3 * k + a
            legs[n] = stance[k]
            n += 1
    return legs, H[rows], Rm[rows][:, rows], y[rows], np.ascontiguousarray(PHt[:, rows]), S[rows][:, rows]


@njit(cache=True)
def _correct(stance, H, Rm, y, PHt, S, memory, leg_status, innovation, series_1, series_2):
    """The Kalman correction with the stance legs' measurements (Joseph form); False when S is not positive
    definite."""
    state, P = memory.state, memory.P
    # K = P H^T S^-1 by a Cholesky factor of S (symmetric positive definite).
    L, ok = cholesky_lower(np.ascontiguousarray(S))
    if not ok:
        return False
    X = np.ascontiguousarray(PHt.T)  # solve S X = PHt^T, then K = X^T
    cholesky_solve_in_place(L, X)
    K = np.ascontiguousarray(X.T)
    dx = K @ y
    IKH = np.eye(27) - K @ H
    P_new = IKH @ P @ IKH.T + K @ Rm @ K.T
    P[:] = 0.5 * (P_new + P_new.T)
    R = state[6:15].copy().reshape(3, 3)
    state[0:3] += dx[0:3]
    state[3:6] += dx[3:6]
    state[6:15] = (R @ gammas(dx[6:9], 1.0, series_1, series_2)[0]).ravel()
    state[15:18] += dx[9:12]
    state[18:21] += dx[12:15]
    for i in range(4):
        memory.feet[i] += dx[15 + 3 * i : 18 + 3 * i]
    for k in range(stance.shape[0]):
        i = stance[k]
        memory.gated_in_a_row[i] = 0
        leg_status[i] = LEG_USED
        innovation[i] = y[3 * k : 3 * k + 3]
    return True
