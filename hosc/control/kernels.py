"""The controller tick's numerical core as compiled, allocation-light code (numba, cached on disk).

These are the same algorithms as the reference implementation (hosc.control.task_prioritization,
hosc.control.inverse_dynamics, hosc.forces.contact_forces, hosc.model.leg_kinematics), written once more for
numba's nopython mode; tests compare the two on sampled stance, swing and transition states.

Why numba: at the controller's sizes (18 generalized velocities, at most 12 constraint rows) the arithmetic is
a few microseconds and the reference's time goes to Python and to numpy's and scipy's per-call overhead
(about 1-6 us per call, several hundred calls per tick). Compiled, the loops and small matrix products cost
what they compute. numba installs from wheels wherever Drake does, needs no compiler on the user's machine,
and with cache=True compiles once per installation (about a minute on 2 cores, on first use), not once per run. A C++
extension would need a build step in the install, and pydrake's Eigen is not reachable from Python for these
small products.

Factorizations are written out (Householder QR, one-sided Jacobi SVD, Cholesky, triangular solves) where
numba's numpy.linalg has no equivalent (the complete QR) or costs more than the operation at these sizes: wide
matrices of certified full row rank go through a QR of their transpose, tall ones through Jacobi, and only the
rest (rank-deficient wide matrices) and the least-squares fallbacks through numba's numpy.linalg (LAPACK's
dgesdd and dgelsd, as numpy's). Bases of null spaces may differ from the reference's by an orthogonal change of
basis; what the closed forms output is invariant to it, and the force programs, which take N_P's coordinates as
their variables, agree with the reference to their solvers' tolerances.
"""

import collections
import math

import numpy as np
from numba import njit

from hosc.actuators.sea import MODE_POSITION
from hosc.compiled_linalg import (
    EPS,
    complete_qr,
    pinv_and_null_space,
    rotation_from_wxyz,
    solve_upper,
    solve_upper_transposed,
    well_conditioned,
)
from hosc.control import task_kernels
from hosc.forces.force_kernels import (
    METHOD_MIN_TANGENTIAL,
    closed_form_holds,
    contact_frames,
    internal_forces,
    load_transition_blend,
    no_feet,
    required_friction,
    unloaded_parametrization,
)
from hosc.layout import Layout
from hosc.model.dynamics_kernels import TreeArrays, mass_matrix_and_bias_into
from hosc.model.leg_kernels import HIP_SIGN_X, HIP_SIGN_Y, leg_in_base_into
from hosc.model.leg_kinematics import HIP_X, HIP_Y, SHANK_LENGTH, THIGH_LENGTH
from hosc.model.starleth import FOOT_RADIUS
from hosc.model.terrain_kernels import nearest_box_into

_CACHE = True

_HIP_SIGN_X, _HIP_SIGN_Y = HIP_SIGN_X, HIP_SIGN_Y


# Leg kinematics ------------------------------------------------------------------------------------------------


@njit(cache=_CACHE)
def _cross(a, b):
    out = np.empty(3)
    out[0] = a[1] * b[2] - a[2] * b[1]
    out[1] = a[2] * b[0] - a[0] * b[2]
    out[2] = a[0] * b[1] - a[1] * b[0]
    return out


@njit(cache=_CACHE)
def feet_kinematics_into(q, v, positions, jacobians, jdot_v):
    """World positions p_WF (4, 3), Jacobians J_WF with respect to v (4, 3, 18) and J_dot v (4, 3) of the feet.

    With Drake's quaternion floating base (v = [w_WB; v_WB; joint rates], the base twist in world), the foot
    point p_WF = p_WB + R_WB p_BF(q_leg) has the velocity v_WB + w x r + R_WB J_leg q_dot_leg with r = R_WB p_BF,
    so J = [-[r]x, I, R_WB J_leg], and at zero acceleration its derivative is
    w x (w x r) + 2 w x (R_WB J_leg q_dot_leg) + R_WB (dJ_leg/dt) q_dot_leg.
    p_BF and J_leg are the closed forms of hosc.model.leg_kinematics.
    """
    R = rotation_from_wxyz(q[0:4])
    w = v[0:3]
    jacobians[:] = 0.0
    l2 = SHANK_LENGTH
    for i in range(4):
        dhaa, dhfe, dkfe = v[6 + 3 * i], v[7 + 3 * i], v[8 + 3 * i]
        p_B = np.empty(3)
        J_leg = np.empty((3, 3))
        x, zp, sx, sz, s_a, c_a, s_hk, c_hk = leg_in_base_into(i, q[7 + 3 * i], q[8 + 3 * i], q[9 + 3 * i], p_B, J_leg)
        # Time derivatives of x and zp and of the knee terms, for dJ_leg/dt.
        dx = zp * dhfe + sx * dkfe
        dzp = -x * dhfe + sz * dkfe
        dsx = l2 * s_hk * (dhfe + dkfe)
        dsz = l2 * c_hk * (dhfe + dkfe)
        ds_a, dc_a = c_a * dhaa, -s_a * dhaa
        Jd = np.empty((3, 3))
        Jd[0, 0] = 0.0
        Jd[0, 1] = dzp
        Jd[0, 2] = dsx
        Jd[1, 0] = -(dc_a * zp + c_a * dzp)
        Jd[1, 1] = ds_a * x + s_a * dx
        Jd[1, 2] = -(ds_a * sz + s_a * dsz)
        Jd[2, 0] = -(ds_a * zp + s_a * dzp)
        Jd[2, 1] = -(dc_a * x + c_a * dx)
        Jd[2, 2] = dc_a * sz + c_a * dsz
        r = R @ p_B
        qd = v[6 + 3 * i : 9 + 3 * i]
        RJ = R @ J_leg
        u = RJ @ qd  # the foot's velocity relative to the base, in world
        for a in range(3):
            positions[i, a] = q[4 + a] + r[a]
            jacobians[i, a, 3 + a] = 1.0
            for b in range(3):
                jacobians[i, a, 6 + 3 * i + b] = RJ[a, b]
        # -[r]x: w x r = -r x w.
        jacobians[i, 0, 1] = r[2]
        jacobians[i, 0, 2] = -r[1]
        jacobians[i, 1, 0] = -r[2]
        jacobians[i, 1, 2] = r[0]
        jacobians[i, 2, 0] = r[1]
        jacobians[i, 2, 1] = -r[0]
        a1 = _cross(w, _cross(w, r))
        a2 = _cross(w, u)
        a3 = R @ (Jd @ qd)
        for a in range(3):
            jdot_v[i, a] = a1[a] + 2.0 * a2[a] + a3[a]


# Algorithm 1 and Eq. (8) ----------------------------------------------------------------------------------------


@njit(cache=_CACHE)
def prioritize(J, jdot_v, r_dd, offsets, n, tolerance, Q, R, use_qr):
    """Algorithm 1 over tasks stacked by rows (task t has rows offsets[t]:offsets[t + 1]); as
    hosc.control.task_prioritization.PrioritizeTasks, with (Q, R) of the first task's J^T when use_qr.

    Returns (qdd, ranks, null-space dimensions, residuals)."""
    num_tasks = offsets.shape[0] - 1
    qdd = np.zeros(n)
    ranks = np.zeros(num_tasks, dtype=np.int64)
    dims = np.zeros(num_tasks, dtype=np.int64)
    Z = np.eye(n)
    identity = True
    first = 0
    if use_qr and num_tasks > 0:
        m = R.shape[0]
        if well_conditioned(R, tolerance, 1.0):
            rhs = r_dd[offsets[0] : offsets[1]] - jdot_v[offsets[0] : offsets[1]]
            qdd += np.ascontiguousarray(Q[:, :m]) @ solve_upper_transposed(R, rhs)
            Z = np.ascontiguousarray(Q[:, m:])
            identity = False
            ranks[0] = m
            dims[0] = Z.shape[1]
            first = 1
    for t in range(first, num_tasks):
        if not identity and Z.shape[1] == 0:
            continue
        J_t = np.ascontiguousarray(J[offsets[t] : offsets[t + 1]])
        JZ = J_t if identity else J_t @ Z
        error = r_dd[offsets[t] : offsets[t + 1]] - jdot_v[offsets[t] : offsets[t + 1]] - J_t @ qdd
        step, null_basis, rank = pinv_and_null_space(JZ, error, tolerance)
        if identity:
            qdd += step
            Z = null_basis
        else:
            qdd += Z @ step
            Z = Z @ null_basis
        identity = False
        ranks[t] = rank
        dims[t] = Z.shape[1]
    residuals = np.empty(num_tasks)
    for t in range(num_tasks):
        r = (
            np.ascontiguousarray(J[offsets[t] : offsets[t + 1]]) @ qdd
            + jdot_v[offsets[t] : offsets[t + 1]]
            - r_dd[offsets[t] : offsets[t + 1]]
        )
        residuals[t] = math.sqrt(r @ r)
    return qdd, ranks, dims, residuals


@njit(cache=_CACHE)
def inverse_dynamics(P, M, h, qdd, w_inv_sqrt, weighted, tolerance):
    """tau_m of Eq. (8) and the orthonormal basis N_P of null(P S^T) (Eq. 20), as
    hosc.control.inverse_dynamics.SolveInverseDynamics for a given projection P. Returns (tau_m, N_P, rank)."""
    A = np.ascontiguousarray(P[:, 6:])
    b = P @ (M @ qdd + h)
    nj = A.shape[1]
    A_w = A.copy()
    if weighted:
        for j in range(nj):
            A_w[:, j] *= w_inv_sqrt[j]
    x, null_basis, rank = pinv_and_null_space(A_w, b, tolerance)
    if not weighted:
        return x, null_basis, rank
    tau_m = w_inv_sqrt * x
    if rank < nj:
        scaled = null_basis.copy()
        for j in range(nj):
            scaled[j] *= w_inv_sqrt[j]
        null_basis = np.ascontiguousarray(np.linalg.qr(scaled)[0])
    return tau_m, null_basis, rank


@njit(cache=_CACHE)
def motion_forces(M, h, J_s, qdd, tau_m, N_P, Q, R):
    """(F_sm, A) of Eqs. (23) and (21), as hosc.forces.contact_forces.MotionForces with support_qr=(Q, R)."""
    n = M.shape[0]
    r = N_P.shape[1]
    m = J_s.shape[0]
    rhs = np.zeros((n, 1 + r))
    rhs[:, 0] = -(M @ qdd + h)
    for j in range(n - 6):
        rhs[6 + j, 0] += tau_m[j]
        for c in range(r):
            rhs[6 + j, 1 + c] = N_P[j, c]
    if well_conditioned(R, 1e-9, 1.0):
        solution = solve_upper(R, np.ascontiguousarray(Q[:, :m].T) @ rhs)
    else:
        solution = np.linalg.lstsq(np.ascontiguousarray(J_s.T), rhs, EPS * max(n, m))[0]
    return solution[:, 0].copy(), np.ascontiguousarray(solution[:, 1:])


def CompiledCodeIsCached() -> bool:
    """Whether numba's on-disk cache already holds the tick's compiled code: for a message before a slow first
    start. It reads numba's cache index, which numba does not document; where that fails it says True (no
    message rather than a wrong one)."""
    try:
        return len(tick._cache._cache_file._load_index()) > 0
    except Exception:  # noqa: BLE001
        return True


# The whole tick -------------------------------------------------------------------------------------------------

# Task kinds of tick(): the paper's tasks are evaluated in compiled code; GIVEN rows come from Task.Evaluate
# in Python (a task of the user's own, the CoG task, any task with row weights).
TASK_SUPPORT = 0
TASK_BASE_POSITION = 1
TASK_SWING_FOOT = 2
TASK_BASE_ORIENTATION = 3
TASK_JOINT_POSTURE = 4
TASK_GIVEN = 5
# Swing-leg compensation of the hybrid mode (Sec. V); ESTIMATED (V-C) is computed in Python and given.
COMPENSATION_NONE = 0
COMPENSATION_MEASURED = 1
COMPENSATION_GIVEN = 2
COMPENSATION_PREDICTED = 3
# The tick's status codes: the controller's diagnostics `status` values (hosc.control.hybrid_osc.STATUS_NAMES).
STATUS_OK = 0
STATUS_NO_SUPPORT = 1  # no foot in support: joint damping
STATUS_RANK_DEFICIENT = 2  # the support constraints or P S^T lost rank: joint damping
STATUS_NOT_FINITE = 3  # a NaN or infinity appeared in the solution: joint damping
# Not a diagnostics status: the guarded closed form (tick()'s guard_limits) missed a limit, so the caller
# allocates from F_sm, A and N_P in `motion`, as without a closed form (the closed form's values in `out` are
# not the tick's).
STATUS_ALLOCATE = 4
# tick()'s `out` vector: these blocks, then per task its rank, residual and error (3 x the number of tasks).
OUT = Layout(
    ("status", 1),
    ("tau", 12),
    ("qdd", 18),
    ("torque_rank", 1),
    ("internal_dim", 1),
    ("mu_used", 1),
    ("mu_true", 1),
    ("load_progress", 1),
    ("forces", 12),
    ("q_desired", 12),
    ("v_desired", 12),
    ("joint_mode", 12),
)
OUT_STATUS = OUT.start("status")
OUT_TAU = OUT.start("tau")
OUT_QDD = OUT.start("qdd")
OUT_TORQUE_RANK = OUT.start("torque_rank")
OUT_INTERNAL_DIM = OUT.start("internal_dim")
OUT_MU_USED = OUT.start("mu_used")
OUT_MU_TRUE = OUT.start("mu_true")
OUT_LOAD_PROGRESS = OUT.start("load_progress")
OUT_FORCES = OUT.start("forces")
OUT_Q_DESIRED = OUT.start("q_desired")
OUT_V_DESIRED = OUT.start("v_desired")
OUT_JOINT_MODE = OUT.start("joint_mode")
OUT_TASKS = OUT.size
# tick()'s `motion` vector (written when the caller allocates the forces): the number of force rows 3c, tau_m, F_sm
# (3c), N_P (12 x r, rows of 12), A (3c x r, rows of 12) and (29)'s tau_0 (r), the start of the caller's force
# program; r is out[OUT_INTERNAL_DIM].
MOTION = Layout(("rows", 1), ("tau_m", 12), ("F_sm", 12), ("N_P", 144), ("A", 144), ("tangential_tau_0", 12))
MOTION_ROWS = MOTION.start("rows")
MOTION_TAU_M = MOTION.start("tau_m")
MOTION_F_SM = MOTION.start("F_sm")
MOTION_N_P = MOTION.start("N_P")
MOTION_A = MOTION.start("A")
MOTION_TANGENTIAL_TAU_0 = MOTION.start("tangential_tau_0")
MOTION_SIZE = MOTION.size


@njit(cache=_CACHE)
def leg_inverse_kinematics(i, p_BF):
    """As hosc.model.leg_kinematics.leg_inverse_kinematics for leg index i: (True, angles). Out of the leg's reach
    (False, angles): the angles that put the foot at the reachable point nearest p_BF on the line from the hip
    through it (the knee straight, or folded, as far as it goes)."""
    l1, l2 = THIGH_LENGTH, SHANK_LENGTH
    p0 = p_BF[0] - HIP_X * _HIP_SIGN_X[i]
    p1 = p_BF[1] - HIP_Y * _HIP_SIGN_Y[i]
    p2 = p_BF[2]
    angles = np.zeros(3)
    angles[0] = math.atan2(p1, -p2)
    depth = math.hypot(p1, p2)
    reach = math.hypot(p0, depth)
    cos_knee = (reach**2 - l1**2 - l2**2) / (2 * l1 * l2)
    ok = -1.0 <= cos_knee <= 1.0
    # The foot lies on the line from the hip through p_BF whatever the knee (HFE turns the leg onto it below).
    cos_knee = min(max(cos_knee, -1.0), 1.0)
    kfe = math.acos(cos_knee) * _HIP_SIGN_X[i]  # front knees one way, hind knees the other
    angles[2] = kfe
    angles[1] = math.atan2(-p0, depth) - math.atan2(l2 * math.sin(kfe), l1 + l2 * math.cos(kfe))
    return ok, angles


@njit(cache=_CACHE)
def swing_joint_references_into(q, v, support, foot_ref, jacobians, velocity_limit, q_desired, v_desired, joint_mode):
    """The position-controlled swing legs' joint references (hybrid mode, Sec. V): for each leg not in support
    (support: 0/1 per leg), the joint angles that put its foot at its reference (inverse kinematics in the base
    frame) and the joint rates that move it at the reference velocity relative to the moving base, through the
    foot's Jacobian (4, 3, 18) given; written into q_desired, v_desired and joint_mode (MODE_POSITION) at its joints.
    A leg whose reference is out of its reach reaches towards it (leg_inverse_kinematics' nearest point): left
    torque controlled, it would hang limp under the torques the tick gives a swing leg (on RoughWalk a hind foot,
    searching for the ground below a foothold at the edge of its reach, swung 30 cm up that way). Rates beyond the
    joints' velocity limits (12) are scaled down together to them, along the same joint-space direction: near a
    straight knee the leg's Jacobian is nearly singular, and a few tenths of a metre per second of the base's
    motion asked 140 rad/s of the knee."""
    R_WB = rotation_from_wxyz(q[0:4])
    p_WB, w_W, v_WB = q[4:7], v[0:3], v[3:6]
    for i in range(4):
        if support[i] > 0.5:
            continue
        p_W = foot_ref[9 * i : 9 * i + 3]
        _, q_leg = leg_inverse_kinematics(i, R_WB.T @ (p_W - p_WB))
        J_leg = np.ascontiguousarray(jacobians[i, :, 6 + 3 * i : 9 + 3 * i])
        relative = foot_ref[9 * i + 3 : 9 * i + 6] - v_WB - _cross(w_W, p_W - p_WB)
        try:
            rates = np.linalg.solve(J_leg, relative)
        except Exception:  # a straight knee: the least-squares rates
            rates = np.linalg.lstsq(J_leg, relative, EPS * 3)[0]
        excess = 1.0
        for j in range(3):
            excess = max(excess, abs(rates[j]) / velocity_limit[3 * i + j])
        for j in range(3):
            q_desired[3 * i + j] = q_leg[j]
            v_desired[3 * i + j] = rates[j] / excess
            joint_mode[3 * i + j] = MODE_POSITION


@njit(cache=_CACHE)
def joint_references_into(inputs, settings, work):
    """The joints' references into `out` (OUT_Q_DESIRED, OUT_V_DESIRED, OUT_JOINT_MODE): in hybrid mode the swing
    legs' by inverse kinematics of their foot references (swing_joint_references_into), every other joint at its
    angle, at rest, torque controlled."""
    w, out = work, work.out
    q_desired = out[OUT_Q_DESIRED : OUT_Q_DESIRED + 12]
    v_desired = out[OUT_V_DESIRED : OUT_V_DESIRED + 12]
    joint_mode = out[OUT_JOINT_MODE : OUT_JOINT_MODE + 12]
    q_desired[:] = w.q[7:]
    v_desired[:] = 0.0
    joint_mode[:] = 0.0
    if settings.hybrid:
        swing_joint_references_into(
            w.q, inputs.v, w.support, w.foot_ref, w.jacobians, settings.velocity_limit, q_desired, v_desired, joint_mode
        )


@njit(cache=_CACHE)
def _stack_tasks(inputs, given, settings, work, extra):
    """The hierarchy's rows in the order Algorithm 1 solves them (tasks without rows this tick left out, room for
    the swing joints' task right after the support constraints where `extra`): (J, J_dot v, r_dd, each task's
    position in that order or -1, the offsets of the positions' rows, their number, the tasks' errors)."""
    s, w = settings, work
    q, v, support, base_ref, foot_ref = w.q, inputs.v, w.support, inputs.base_ref, w.foot_ref
    positions, jacobians, jdot_v = w.positions, w.jacobians, w.jdot_v
    task_kinds, task_kp, task_kd, q_nominal, hybrid = s.task_kinds, s.task_kp, s.task_kd, s.q_nominal, s.hybrid
    given_J, given_jdot_v, given_r_dd, given_offsets, given_errors = (
        given.J,
        given.jdot_v,
        given.r_dd,
        given.offsets,
        given.errors,
    )
    n = 18
    num_tasks = task_kinds.shape[0]
    c = int(support.sum())
    ns = 4 - c
    task_errors = np.zeros(num_tasks)
    # Rows of each task this tick, in the order Algorithm 1 solves them.
    rows = np.zeros(num_tasks, dtype=np.int64)
    for t in range(num_tasks):
        kind = task_kinds[t]
        if kind == TASK_SUPPORT:
            rows[t] = 3 * c
        elif kind == TASK_BASE_POSITION or kind == TASK_BASE_ORIENTATION:
            rows[t] = 3
        elif kind == TASK_SWING_FOOT:
            rows[t] = 0 if hybrid else 3 * ns
        elif kind == TASK_JOINT_POSTURE:
            rows[t] = 12
        else:
            rows[t] = given_offsets[t + 1] - given_offsets[t]
    total = rows.sum() + (3 * ns if extra else 0)
    J = np.zeros((total, n))
    jdv = np.zeros(total)
    rdd = np.zeros(total)
    # Algorithm 1's order: task t at built position (skipping empty tasks), the extra one at 1.
    built_of_task = np.full(num_tasks, -1, dtype=np.int64)
    offsets = np.zeros(num_tasks + 2, dtype=np.int64)
    num_built = 0
    row = 0
    for t in range(num_tasks):
        kind = task_kinds[t]
        kp, kd = task_kp[t], task_kd[t]
        if kind == TASK_SWING_FOOT:
            task_errors[t] = task_kernels.swing_foot_error(positions, support, foot_ref)
        if kind == TASK_GIVEN:
            task_errors[t] = given_errors[t]
        if rows[t] == 0:
            continue
        offsets[num_built] = row
        built_of_task[t] = num_built
        num_built += 1
        J_t, jdv_t, rdd_t = J[row : row + rows[t]], jdv[row : row + rows[t]], rdd[row : row + rows[t]]
        if kind == TASK_SUPPORT:
            task_kernels.support_rows_into(jacobians, jdot_v, v, support, kd, J_t, jdv_t, rdd_t)
        elif kind == TASK_BASE_POSITION:
            task_errors[t] = task_kernels.base_position_rows_into(q, v, base_ref, kp, kd, J_t, rdd_t)
        elif kind == TASK_BASE_ORIENTATION:
            task_errors[t] = task_kernels.base_orientation_rows_into(q, v, base_ref, kp, kd, J_t, rdd_t)
        elif kind == TASK_SWING_FOOT:
            task_kernels.swing_foot_rows_into(
                positions, jacobians, jdot_v, v, support, foot_ref, kp, kd, J_t, jdv_t, rdd_t
            )
        elif kind == TASK_JOINT_POSTURE:
            task_errors[t] = task_kernels.joint_posture_rows_into(q, v, q_nominal[t], kp, kd, J_t, rdd_t)
        else:
            g0 = given_offsets[t]
            J_t[:] = given_J[g0 : g0 + rows[t]]
            jdv_t[:] = given_jdot_v[g0 : g0 + rows[t]]
            rdd_t[:] = given_r_dd[g0 : g0 + rows[t]]
        row += rows[t]
    return J, jdv, rdd, built_of_task, offsets, num_built, task_errors, total


@njit(cache=_CACHE)
def _swing_joint_accelerations(inputs, memory, given, settings, work):
    """Sec. V: the swing legs' joint accelerations q_dd_k by the configured compensation (V-A none, V-B measured,
    V-C Eq. 18 given by Python, V-D Eq. 19), a swing foot on the ground taken as at rest: (their rows in v, q_dd_k)."""
    s, w = settings, work
    M, h, compensation, measured_qdd = w.M, w.h, s.compensation, w.measured_qdd
    tau_measured, foot_contact, given_qdd_k = inputs.tau_measured, inputs.contact, given.qdd_k
    previous_qdd = memory[MEM_PREVIOUS_QDD : MEM_PREVIOUS_QDD + 18].copy()
    swing = np.flatnonzero(w.support == 0)
    ns = swing.shape[0]
    n = 18
    swing_rows = np.empty(3 * ns, dtype=np.int64)
    for k in range(ns):
        for j in range(3):
            swing_rows[3 * k + j] = 6 + 3 * swing[k] + j
    if compensation == COMPENSATION_NONE:
        qdd_k = np.zeros(3 * ns)  # V-A: neglected
    elif compensation == COMPENSATION_MEASURED:
        qdd_k = np.empty(3 * ns)  # V-B
        for a in range(3 * ns):
            qdd_k[a] = measured_qdd[swing_rows[a] - 6]
    elif compensation == COMPENSATION_GIVEN:
        qdd_k = given_qdd_k.copy()  # V-C, Eq. (18), from Python
    else:
        # V-D, Eq. (19): q_dd_k = (S_k M S_k^T)^-1 (tau~_k - S_k M S_d^T q_dd_d - S_k (b + g)).
        is_swing = np.zeros(n, dtype=np.bool_)
        for a in range(3 * ns):
            is_swing[swing_rows[a]] = True
        M_kk = np.empty((3 * ns, 3 * ns))
        rhs = np.empty(3 * ns)
        for a in range(3 * ns):
            ra = swing_rows[a]
            known = 0.0
            for b in range(n):
                if not is_swing[b]:
                    known += M[ra, b] * previous_qdd[b]
            rhs[a] = tau_measured[ra - 6] - known - h[ra]
            for b in range(3 * ns):
                M_kk[a, b] = M[ra, swing_rows[b]]
        qdd_k = np.linalg.solve(M_kk, rhs)
    if compensation != COMPENSATION_NONE:
        # A swing foot on the ground is taken as at rest (see the reference's _swing_joint_task).
        for k in range(ns):
            if foot_contact[swing[k]] > 0.5:
                qdd_k[3 * k : 3 * k + 3] = 0.0
    return swing_rows, qdd_k


@njit(cache=_CACHE)
def task_rows(inputs, memory, given, settings, work):
    """The hierarchy's rows in the order Algorithm 1 solves them: the tasks' (_stack_tasks) and, in hybrid mode with
    a swing leg, Sec. V's swing-joint task J = S_k, r_dd = q_dd_k right after the support constraints. Returns (J,
    J_dot v, r_dd, each task's position in that order or -1, the offsets of the positions' rows (num_built + 1 of
    them), the number of positions, the tasks' errors)."""
    support = work.support
    num_tasks = settings.task_kinds.shape[0]
    c = int(support.sum())
    ns = 4 - c
    extra = settings.hybrid and ns > 0  # the swing joints' accelerations, right after the support constraints
    J, jdv, rdd, built_of_task, offsets, num_built, task_errors, total = _stack_tasks(
        inputs, given, settings, work, extra
    )
    if extra:
        swing_rows, qdd_k = _swing_joint_accelerations(inputs, memory, given, settings, work)
        # Insert its rows after the support task's (built position 0): shift the rest down.
        support_rows = 3 * c
        extra_rows = 3 * ns
        J[support_rows + extra_rows :] = J[support_rows : total - extra_rows].copy()
        jdv[support_rows + extra_rows :] = jdv[support_rows : total - extra_rows].copy()
        rdd[support_rows + extra_rows :] = rdd[support_rows : total - extra_rows].copy()
        J[support_rows : support_rows + extra_rows] = 0.0
        jdv[support_rows : support_rows + extra_rows] = 0.0
        for a in range(extra_rows):
            J[support_rows + a, swing_rows[a]] = 1.0
        rdd[support_rows : support_rows + extra_rows] = qdd_k
        for b in range(num_built, 1, -1):
            offsets[b] = offsets[b - 1] + extra_rows
        offsets[1] = support_rows
        for t in range(num_tasks):
            if built_of_task[t] >= 1:
                built_of_task[t] += 1
        num_built += 1
    offsets[num_built] = total
    return J, jdv, rdd, built_of_task, offsets[: num_built + 1], num_built, task_errors


@njit(cache=_CACHE)
def closed_form_distribution(F_sm, A, tau_m, N_P, legs, inputs, settings, work):
    """Sec. VI's closed form of the configured method for the support feet `legs`, blended over Eq. (33)'s load
    transition, each distribution checked by the guard where the configuration has one: (tau, whether the guard
    holds, the required friction about the normals used and the true ones, the load progress, the forces per leg)."""
    s, w = settings, work
    q, transition, normals, true_normals, alphas = w.q, inputs.transition, w.normals, w.true_normals, s.alphas
    method, weighting, eq33, unloaded_force, flat = s.method, s.weighting, s.eq33, s.unloaded_force, s.flat
    guard_limits, guard_min_normal = s.guard_limits, s.guard_min_normal
    c = legs.shape[0]
    load_progress = 0.0
    F_legs = np.zeros(12)
    used = np.ascontiguousarray(normals[legs])
    frames = contact_frames(used)
    foot_alphas = alphas[legs].copy()
    tau_0 = internal_forces(F_sm, A, frames, foot_alphas, method, weighting, no_feet())
    guarded = guard_limits.shape[0] > 0
    holds = not guarded or closed_form_holds(
        F_sm, A, frames, tau_m, N_P, tau_0, no_feet(), guard_limits, guard_min_normal
    )
    if eq33 and A.shape[1] > 0:
        blends, x, w_4, w_i, w_j, landed, lifting = load_transition_blend(transition, legs, q[4:7])
        if blends:
            load_progress = x
            blend = np.zeros(tau_0.shape[0])
            for weight, feet in ((w_i, landed), (w_j, lifting)):
                if weight > 0.0:
                    if feet.shape[0] == 0:
                        blend += weight * tau_0
                    else:
                        unloaded = internal_forces(F_sm, A, frames, foot_alphas, method, weighting, feet)
                        if guarded and holds:
                            holds = closed_form_holds(
                                F_sm, A, frames, tau_m, N_P, unloaded, feet, guard_limits, guard_min_normal
                            )
                            if not holds and unloaded_parametrization(F_sm, A, feet)[1].shape[1] == 0:
                                # The unloaded feet fix every internal force: the allocator keeps the
                                # closed form, unflagged, and so does the tick.
                                holds = True
                        blend += weight * unloaded
            tau_0 = w_4 * tau_0 + blend
    F_s = F_sm + A @ tau_0
    mu_used = required_friction(F_s, frames, unloaded_force).max()
    if flat:
        true_frames = contact_frames(np.ascontiguousarray(true_normals[legs]))
        mu_true = required_friction(F_s, true_frames, unloaded_force).max()
    else:
        mu_true = mu_used
    for k in range(c):
        F_legs[3 * legs[k] : 3 * legs[k] + 3] = F_s[3 * k : 3 * k + 3]
    tau = tau_m + N_P @ tau_0  # the caller applies the effort limits, as a stage it reports
    return tau, holds, mu_used, mu_true, load_progress, F_legs


@njit(cache=_CACHE)
def support_inverse_dynamics(qdd, Q, given, settings, work):
    """Eq. (8) for q_dd with the configured projection: the QR one (Eq. 6, P = Q_u^T of the support constraints'
    J_s^T = Q [R; 0]) or the P Python gave (Eqs. 5, 7). Returns (tau_m, N_P, rank) as inverse_dynamics."""
    s, w = settings, work
    if given.P.shape[0] == 0:
        P = np.ascontiguousarray(Q[:, 3 * int(w.support.sum()) :].T)
    else:
        P = given.P
    return inverse_dynamics(P, w.M, w.h, qdd, s.w_inv_sqrt, s.weighted, s.tolerance)


@njit(cache=_CACHE)
def tick(inputs, memory, given, settings, work):
    """One tick's numerical core (Algorithm 1, Eqs. 8, 19-23, 26, 29, 33 and the swing legs' inverse kinematics),
    as hosc.control.hybrid_osc.ControllerTick's reference path computes it.

    Reads the tick's inputs, the memory, the rows Python gave, the settings and begin()'s results in the work (see
    StepInputs, Given, StepSettings, StepWork): the support (0/1 per leg, the feet that support this tick), the
    hierarchy in order (given tasks' rows in given, task t's rows at given.offsets[t]:given.offsets[t + 1]), the
    normals at every foot; closed_form: whether `method` (METHOD_*) is computed here; else the outputs stop at
    F_sm and A and the caller allocates; program_start: whether to compute (29) for the caller as the start of
    its force program. guard_limits (12; empty: no guard): with a closed form, the torque limits of
    limit_torques (inf for none) and guard_min_normal the least normal force of unilateral (-inf for none), less
    its tolerance: each distribution the tick uses (Eq. 33's three-leg ones too) must keep them, as the
    allocator checks (29) before its QP; where one does not, the status is STATUS_ALLOCATE and the outputs stop at
    F_sm and A.

    Writes its results into `out` (layout: the OUT_* offsets), tau_m into `motion` and, when the caller allocates
    the forces, F_sm, N_P, A and (29)'s tau_0 too (layout: the MOTION_* offsets), so that no array is returned;
    returns the status.
    """
    s, w = settings, work
    M, h, out, motion, tolerance, closed_form = w.M, w.h, w.out, w.motion, s.tolerance, s.closed_form
    n = 18
    num_tasks = s.task_kinds.shape[0]
    legs = np.flatnonzero(w.support)
    c = legs.shape[0]
    task_ranks = np.zeros(num_tasks)
    task_residuals = np.zeros(num_tasks)
    joint_references_into(inputs, s, w)
    J, jdv, rdd, built_of_task, offsets, num_built, task_errors = task_rows(inputs, memory, given, s, w)
    # Algorithm 1, with the support constraints' QR shared by Eqs. (6), (21) and (23).
    J_s = np.ascontiguousarray(J[0 : 3 * c])
    Q, R = complete_qr(np.ascontiguousarray(J_s.T))
    qdd, ranks, _, residuals = prioritize(J, jdv, rdd, offsets, n, tolerance, Q, R, True)
    for t in range(num_tasks):
        if built_of_task[t] >= 0:
            task_ranks[t] = ranks[built_of_task[t]]
            task_residuals[t] = residuals[built_of_task[t]]
    status = STATUS_OK
    tau = np.zeros(12)
    tau_m = np.zeros(12)
    N_P = np.zeros((12, 0))
    torque_rank = 0
    F_sm = np.zeros(3 * c)
    A = np.zeros((3 * c, 0))
    F_legs = np.zeros(12)
    mu_used, mu_true, load_progress = 0.0, 0.0, 0.0
    if ranks[0] < 3 * c:
        status = STATUS_RANK_DEFICIENT
    else:
        tau_m, N_P, torque_rank = support_inverse_dynamics(qdd, Q, given, s, w)
        if not math.isfinite(tau_m @ tau_m):
            status = STATUS_NOT_FINITE
        else:
            F_sm, A = motion_forces(M, h, J_s, qdd, tau_m, N_P, Q, R)
            if closed_form:
                tau, holds, mu_used, mu_true, load_progress, F_legs = closed_form_distribution(
                    F_sm, A, tau_m, N_P, legs, inputs, s, w
                )
                if not math.isfinite(tau @ tau):
                    status = STATUS_NOT_FINITE
                if not holds:
                    status = STATUS_ALLOCATE  # the caller allocates, non-finite forces or not, as the reference
            elif s.program_start and A.shape[1] > 0:
                # (29) in this tick's basis of the internal forces: the start of the caller's force program, as
                # the allocator would compute it.
                frames = contact_frames(np.ascontiguousarray(w.normals[legs]))
                start = internal_forces(
                    F_sm, A, frames, s.alphas[legs].copy(), METHOD_MIN_TANGENTIAL, s.weighting, no_feet()
                )
                motion[MOTION_TANGENTIAL_TAU_0 : MOTION_TANGENTIAL_TAU_0 + start.shape[0]] = start
    out[OUT_STATUS] = status
    out[OUT_TAU : OUT_TAU + 12] = tau
    out[OUT_QDD : OUT_QDD + 18] = qdd
    out[OUT_TORQUE_RANK] = torque_rank
    out[OUT_INTERNAL_DIM] = N_P.shape[1]
    out[OUT_MU_USED] = mu_used
    out[OUT_MU_TRUE] = mu_true
    out[OUT_LOAD_PROGRESS] = load_progress
    out[OUT_FORCES : OUT_FORCES + 12] = F_legs
    out[OUT_TASKS : OUT_TASKS + num_tasks] = task_ranks
    out[OUT_TASKS + num_tasks : OUT_TASKS + 2 * num_tasks] = task_residuals
    out[OUT_TASKS + 2 * num_tasks : OUT_TASKS + 3 * num_tasks] = task_errors
    motion[MOTION_TAU_M : MOTION_TAU_M + 12] = tau_m
    if not closed_form or status == STATUS_ALLOCATE:
        rows, r = F_sm.shape[0], N_P.shape[1]
        motion[MOTION_ROWS] = rows
        motion[MOTION_F_SM : MOTION_F_SM + rows] = F_sm
        for i in range(12):
            for j in range(r):
                motion[MOTION_N_P + 12 * i + j] = N_P[i, j]
        for i in range(rows):
            for j in range(r):
                motion[MOTION_A + 12 * i + j] = A[i, j]
    return status


@njit(cache=_CACHE)
def measured_acceleration(q_joints, resolution, history, count, measured, period, cutoff):
    """Sec. V-B's measured joint accelerations, as ControllerTick._update_measured_acceleration: the encoder
    angles quantized to their resolution, double differenced over the last three ticks, low-pass filtered.
    Returns (history (3, n), filtered accelerations (n), number of samples in the history)."""
    n = q_joints.shape[0]
    new_history = np.empty((3, n))
    new_history[0:2] = history[1:3]
    for j in range(n):
        new_history[2, j] = np.rint(q_joints[j] / resolution) * resolution if resolution > 0 else q_joints[j]
    count = min(count + 1, 3)
    new_measured = measured.copy()
    if count == 3:
        alpha = 1.0 - math.exp(-2.0 * math.pi * cutoff * period)
        for j in range(n):
            raw = (new_history[2, j] - 2 * new_history[1, j] + new_history[0, j]) / (period * period)
            new_measured[j] = measured[j] + alpha * (raw - measured[j])
    return new_history, new_measured, count


# The staged tick: begin, solve, finish --------------------------------------------------------------------------

# TickMemory's vector, as hosc.control.hybrid_osc.TickMemory's fields (its to_vector and from_vector use this too).
MEMORY = Layout(
    ("q_history", 36),  # (3, 12), oldest first
    ("q_history_count", 1),
    ("measured_qdd", 12),
    ("previous_qdd", 18),
    ("awaiting_contact", 4),
    ("late_time", 4),
    ("planned_before", 4),
    ("landed_early", 4),
    ("landed_at", 12),
    ("anchored", 4),
    ("anchored_at", 12),
    ("required_mu_max", 1),
    ("allocator_fallbacks", 1),
    ("allocator_torque_limited", 1),
    ("allocator_torque_infeasible", 1),
    ("torque_saturated_ticks", 1),
    ("torque_saturation_max", 1),
    ("allocator_normal_limited", 1),
    ("hqp_bounded_ticks", 1),
    ("hqp_relaxed_ticks", 1),
    ("hqp_qp_failures", 1),
    ("early_touchdowns", 1),
    ("lost_feet", 1),
)
MEM_Q_HISTORY = MEMORY.start("q_history")
MEM_Q_HISTORY_COUNT = MEMORY.start("q_history_count")
MEM_MEASURED_QDD = MEMORY.start("measured_qdd")
MEM_PREVIOUS_QDD = MEMORY.start("previous_qdd")
MEM_AWAITING = MEMORY.start("awaiting_contact")
MEM_LATE_TIME = MEMORY.start("late_time")
MEM_PLANNED_BEFORE = MEMORY.start("planned_before")
MEM_LANDED_EARLY = MEMORY.start("landed_early")
MEM_LANDED_AT = MEMORY.start("landed_at")
MEM_ANCHORED = MEMORY.start("anchored")
MEM_ANCHORED_AT = MEMORY.start("anchored_at")
MEM_REQUIRED_MU_MAX = MEMORY.start("required_mu_max")
MEM_FALLBACKS = MEMORY.start("allocator_fallbacks")
MEM_TORQUE_LIMITED = MEMORY.start("allocator_torque_limited")
MEM_TORQUE_INFEASIBLE = MEMORY.start("allocator_torque_infeasible")
MEM_SATURATED_TICKS = MEMORY.start("torque_saturated_ticks")
MEM_SATURATION_MAX = MEMORY.start("torque_saturation_max")
MEM_NORMAL_LIMITED = MEMORY.start("allocator_normal_limited")
MEM_HQP_BOUNDED = MEMORY.start("hqp_bounded_ticks")
MEM_HQP_RELAXED = MEMORY.start("hqp_relaxed_ticks")
MEM_HQP_FAILURES = MEMORY.start("hqp_qp_failures")
MEM_EARLY_TOUCHDOWNS = MEMORY.start("early_touchdowns")
MEM_LOST_FEET = MEMORY.start("lost_feet")
MEMORY_SIZE = MEMORY.size
# StepSettings.layout: where the diagnostics' entries are (MakeDiagnosticsView's order).
D_STATUS = 0
D_NUM_SUPPORT = 1
D_TORQUE_RANK = 2
D_INTERNAL_DIM = 3
D_ALLOCATOR_FALLBACKS = 4
D_MU_USED = 5
D_MU_TRUE = 6
D_LOAD_PROGRESS = 7
D_SATURATION = 8  # the first of 12
D_FORCES = 9  # the first of 12
D_TASK_RANKS = 10  # the first of one per task; residuals and errors follow in blocks of as many
D_QDD = 11  # the first of 18
LAYOUT_SIZE = 12
# Terrains whose normals the kernels compute (hosc.model.terrain.Terrain.kernel_parameters).
TERRAIN_FLAT = 0
TERRAIN_STEM = 1
TERRAIN_BOXES = 2
_LARGEST = 1.7976931348623157e308
# A planned support foot that has not touched the ground is moved this far [m] along the surface normal below its
# foothold, and further at the search speed up to the maximum reach, until it does (support_into).
LATE_FOOT_REACH = 0.005
LATE_FOOT_SEARCH_SPEED = 0.1  # m/s
LATE_FOOT_MAX_REACH = 0.03  # m
# A swing foot whose centre is at most this far [m] from the terrain when it touches down, as its reference
# descends, has landed early (early_feet_into): the foot sphere's radius and one more, for the terrain's tilt under
# the sphere and the estimate's error. Farther up, a touch is not the ground's (the switch also closes on a foot
# brushing the robot's other leg).
EARLY_FOOT_REACH = 2 * FOOT_RADIUS
# A support foot whose centre has moved farther than this [m] from where it was when it began to support, with its
# switch open, has lost the ground (lost_feet_into): the foot sphere's radius. A foot that rolls on its contact
# point moves its centre by the radius times the angle it turns through, and a leg turns through less than a
# radian in a stance; the estimate's drift over a stance is millimetres.
LOST_FOOT_DRIFT = FOOT_RADIUS

# What the staged tick reads, its constants, the rows and terms Python hands it, and its buffers.
StepInputs = collections.namedtuple(
    "StepInputs", ["q", "v", "planned", "contact", "base_ref", "foot_ref", "transition", "tau_measured"]
)
StepSettings = collections.namedtuple(
    "StepSettings",
    [
        "task_kinds",  # TASK_* per task, in priority order
        "task_kp",
        "task_kd",
        "q_nominal",  # (T, 12): each joint posture task's nominal joint angles
        "hybrid",  # the hybrid mode of Sec. V
        "compensation",  # COMPENSATION_*
        "tolerance",  # the singular value tolerance of the pseudo-inverses
        "w_inv_sqrt",  # W^-1/2 of Eq. (8)'s weighted pseudo-inverse (12)
        "weighted",  # whether W is not the identity
        "flat",  # the flat-ground normals (Fig. 9)
        "alphas",  # Eq. (28)'s geometric weights per leg (4)
        "closed_form",  # whether the tick computes the force method in closed form
        "method",  # METHOD_* of that closed form
        "weighting",  # WEIGHTING_*
        "eq33",  # Eq. (33)'s load transitions
        "unloaded_force",  # below this [N] a foot counts as unloaded in the required friction
        "program_start",  # compute (29) as the start of Python's force program
        "guard_limits",  # the torque limits the closed form must keep (12; empty: no guard)
        "guard_min_normal",  # the least normal force it must keep [N] (-inf: none)
        "mu_safety",  # formulation hqp: the friction cones' mu at every level
        "hqp_min_normal_force",  # formulation hqp: the least normal force of a support foot [N]
        "resolution",  # the encoders' resolution for V-B [rad]
        "period",  # [s]
        "cutoff",  # V-B's low-pass cut-off [Hz]
        "effort_limit",  # (12) [N m]
        "velocity_limit",  # (12) [rad/s]: the swing legs' joint rate references keep within it
        "fallback_damping",  # [N m s/rad]
        "excess_tolerance",  # a clipped torque above this counts the tick as saturated [N m]
        "terrain_kind",  # TERRAIN_*
        "terrain_parameters",
        "early_touchdown",  # a swing foot that touches the ground as it descends is held there (early_feet_into)
        "lost_feet",  # a support foot that leaves where it stood, its switch open, is late again (lost_feet_into)
        "layout",  # D_* -> index into the diagnostics
    ],
)
Given = collections.namedtuple("Given", ["J", "jdot_v", "r_dd", "offsets", "errors", "qdd_k", "P"])
StepWork = collections.namedtuple(
    "StepWork",
    [
        "q",  # (19) the positions with the quaternion normalized
        "support",  # (4) int: the feet that support this tick (late feet are not)
        "foot_ref",  # (36) the swing foot references, the late feet's moved down, the early feet's held
        "M",
        "h",
        "positions",
        "jacobians",
        "jdot_v",
        "true_normals",  # (4, 3) the terrain's normals at the feet
        "normals",  # (4, 3) the normals the forces are shaped along
        "measured_qdd",  # (12) V-B's filtered joint accelerations
        "tau",  # (12) the torques applied
        "d",  # the diagnostics
        "memory_out",  # the next memory
        "out",  # tick()'s outputs (OUT_*)
        "motion",  # tick()'s motion (MOTION_*)
        "began",  # (1) int: 1 where begin() passed its checks (the swing legs' references are this tick's)
    ],
)


@njit(cache=_CACHE)
def terrain_normal_into(kind, parameters, p, out):
    """The outward normal at the terrain point closest to p (as hosc.model.terrain.Terrain.normals_at) into out;
    returns p's signed distance from the terrain (as Terrain.signed_distance). parameters as
    Terrain.kernel_parameters gives them."""
    if kind == TERRAIN_FLAT:
        out[0], out[1], out[2] = 0.0, 0.0, 1.0
        return p[2]
    if kind == TERRAIN_STEM:
        dz = p[2] + parameters[0]
        norm = math.hypot(p[1], dz)
        out[0], out[1], out[2] = 0.0, p[1] / norm, dz / norm
        return norm - parameters[0]
    # The nearest box: its closest point's direction outside it, its nearest face's normal inside.
    return nearest_box_into(parameters, p, np.empty(3), out)


@njit(cache=_CACHE)
def needs_foot_contact(planned, memory, lost_feet):
    """Whether a tick with this plan and memory reads the feet's contact: for a swing foot (its compensation) or
    a foot the plan puts back in support (whether it has touched down); with `lost_feet` (settings.lost_feet)
    always (whether a support foot still touches the ground)."""
    if lost_feet:
        return True
    for i in range(4):
        if planned[i] <= 0.5:
            return True
        if memory[MEM_AWAITING + i] > 0.5 or memory[MEM_PLANNED_BEFORE + i] <= 0.5:
            return True
    return False


@njit(cache=_CACHE)
def _late_reference_into(settings, i, late, foot_ref):
    """A late foot's search for the ground: leg i's reference in foot_ref (36) moved down along the terrain's normal
    by LATE_FOOT_REACH and further at LATE_FOOT_SEARCH_SPEED for each second `late`, up to LATE_FOOT_MAX_REACH, at
    rest."""
    normal = np.empty(3)
    k = 9 * i
    terrain_normal_into(settings.terrain_kind, settings.terrain_parameters, foot_ref[k : k + 3], normal)
    reach = min(LATE_FOOT_REACH + LATE_FOOT_SEARCH_SPEED * late, LATE_FOOT_MAX_REACH)
    for c in range(3):
        foot_ref[k + c] -= reach * normal[c]
        foot_ref[k + 3 + c] = 0.0
        foot_ref[k + 6 + c] = 0.0


@njit(cache=_CACHE)
def support_into(planned, contact, memory, settings, support, foot_ref, memory_out):
    """Which feet support this tick (support, 0/1 per leg), and the late feet's search for the ground.

    A foot the plan puts back in support (planned > 0.5) only counts once it has touched the ground (contact >= 0.5):
    a late foot stays a swing foot, its reference moved down along the terrain's normal by LATE_FOOT_REACH and
    further at LATE_FOOT_SEARCH_SPEED the longer it is late, up to LATE_FOOT_MAX_REACH, at rest. Once down it stays a
    support foot even when Eq. (33) unloads it below the contact threshold before its next lift-off, and so is a
    foot that touched down early (early_feet_into). Reads the memory's awaiting, late-time, planned-before and
    landed-early entries and writes the first three into memory_out; foot_ref (36) is modified in place."""
    s = settings
    for i in range(4):
        planned_support = planned[i] > 0.5
        awaiting = memory[MEM_AWAITING + i] > 0.5 or (planned_support and memory[MEM_PLANNED_BEFORE + i] <= 0.5)
        # A foot that touched down early (early_feet_into) is down, though held so lightly that its switch opened.
        awaiting = awaiting and planned_support and contact[i] < 0.5 and memory[MEM_LANDED_EARLY + i] <= 0.5
        late = memory[MEM_LATE_TIME + i] + s.period if awaiting else 0.0
        memory_out[MEM_AWAITING + i] = 1.0 if awaiting else 0.0
        memory_out[MEM_LATE_TIME + i] = late
        memory_out[MEM_PLANNED_BEFORE + i] = 1.0 if planned_support else 0.0
        support[i] = 1 if planned_support and not awaiting else 0
        if awaiting:
            _late_reference_into(s, i, late, foot_ref)


@njit(cache=_CACHE)
def early_feet_into(planned, contact, positions, memory, settings, foot_ref, memory_out):
    """The early feet's hold (settings.early_touchdown), once the feet's positions (4, 3) are known.

    A swing foot that touches the ground (contact >= 0.5) while its reference descends towards the terrain, its
    centre within EARLY_FOOT_REACH of it, has landed: its reference is held where the foot is at that tick, at rest,
    until the plan's touchdown. The swing leg's position loop (Sec. V) would otherwise press the rest of the
    descent (down to gait.touchdown_depth below the foothold) into the ground, unseen by the controller, which
    treats the foot as swinging (on RoughWalk the front feet touch down 25-50 ms before the plan's touchdown, and
    each time the base rocked at 0.4-1.7 rad/s), or drag the foot towards a reference it lags. The foot stays
    position controlled, and supports from the plan's touchdown, with Eq. (33)'s load transition as planned. Not at
    a lift-off: on the plan's first swing tick, or while the reference rises, the foot is leaving the ground.

    Reads the memory's planned-before, landed-early and landed-at entries and writes the last two (and the early
    touchdowns' count) into memory_out; foot_ref (36) is modified in place."""
    s = settings
    normal = np.empty(3)
    for i in range(4):
        k = 9 * i
        early = memory[MEM_LANDED_EARLY + i] > 0.5 and planned[i] <= 0.5
        if s.early_touchdown and not early and planned[i] <= 0.5 and contact[i] >= 0.5:
            if memory[MEM_PLANNED_BEFORE + i] <= 0.5:
                distance = terrain_normal_into(s.terrain_kind, s.terrain_parameters, positions[i], normal)
                descending = foot_ref[k + 3] * normal[0] + foot_ref[k + 4] * normal[1] + foot_ref[k + 5] * normal[2]
                if descending < 0.0 and distance <= EARLY_FOOT_REACH:
                    early = True
                    memory_out[MEM_EARLY_TOUCHDOWNS] += 1.0
                    memory_out[MEM_LANDED_AT + 3 * i : MEM_LANDED_AT + 3 * i + 3] = positions[i]
        memory_out[MEM_LANDED_EARLY + i] = 1.0 if early else 0.0
        if early:
            for c in range(3):
                foot_ref[k + c] = memory_out[MEM_LANDED_AT + 3 * i + c]
                foot_ref[k + 3 + c] = 0.0
                foot_ref[k + 6 + c] = 0.0


@njit(cache=_CACHE)
def lost_feet_into(contact, positions, memory, settings, support, foot_ref, memory_out):
    """The support feet that have lost the ground (settings.lost_feet), once the feet's positions (4, 3) are known.

    With the rule on, each support foot is anchored where it is on the first tick it supports. One whose switch is open
    (contact < 0.5) and whose centre has moved farther than LOST_FOOT_DRIFT from its anchor is no longer on the
    ground: it bounced off as it touched down (on RoughWalk a hind foot left the ground 16 ms after its touchdown,
    swung 17 cm forward under the torques meant to load it, and came down with 900 N), or slid off. It is
    dropped from the support and counted (lost_feet), and is a late foot again (support_into): position
    controlled, searching for the ground below its foothold, a support foot once its switch closes. Never the last
    support foot. Writes support and foot_ref (36) in place, and the memory's anchors, the late feet's entries and
    the count into memory_out."""
    if not settings.lost_feet:
        return
    for i in range(4):
        if support[i] == 0:
            memory_out[MEM_ANCHORED + i] = 0.0
            continue
        if memory[MEM_ANCHORED + i] <= 0.5:
            memory_out[MEM_ANCHORED + i] = 1.0
            memory_out[MEM_ANCHORED_AT + 3 * i : MEM_ANCHORED_AT + 3 * i + 3] = positions[i]
            continue
        if contact[i] >= 0.5 or support.sum() < 2:
            continue
        drift = 0.0
        for c in range(3):
            drift += (positions[i, c] - memory[MEM_ANCHORED_AT + 3 * i + c]) ** 2
        if math.sqrt(drift) <= LOST_FOOT_DRIFT:
            continue
        support[i] = 0
        memory_out[MEM_ANCHORED + i] = 0.0
        memory_out[MEM_AWAITING + i] = 1.0
        memory_out[MEM_LATE_TIME + i] = 0.0
        memory_out[MEM_LOST_FEET] += 1.0
        _late_reference_into(settings, i, 0.0, foot_ref)


@njit(cache=_CACHE)
def joint_damping_into(v, damping, tau):
    """The fallback torques: joint damping -damping * v_joints, never NaN (numpy.nan_to_num's rates: NaN as 0,
    infinities as the largest floats)."""
    for j in range(12):
        rate = v[6 + j]
        if math.isnan(rate):
            rate = 0.0
        elif math.isinf(rate):
            rate = _LARGEST if rate > 0 else -_LARGEST
        tau[j] = -damping * rate


@njit(cache=_CACHE)
def effort_limits_into(tau, effort_limit, clipped):
    """The effort limits as a stage of their own: tau clipped to +-effort_limit in place, what each limit removed
    (tau_allocated - tau_applied) into clipped; returns the largest |clipped|. Wherever a limit binds, Eq. (1) no
    longer holds for the forces the allocator chose, so the clipped torque is reported."""
    saturation = 0.0
    for j in range(12):
        applied = min(max(tau[j], -effort_limit[j]), effort_limit[j])
        clipped[j] = tau[j] - applied
        saturation = max(saturation, abs(clipped[j]))
        tau[j] = applied
    return saturation


@njit(cache=_CACHE)
def _begin(inputs, memory, settings, tree, work):
    """The tick's first stage: the support (late feet, support_into), the checks for a state that cannot be
    controlled (non-finite: STATUS_NOT_FINITE; no support foot: STATUS_NO_SUPPORT), then the controller model's
    M and h, the feet's kinematics, V-B's measured accelerations, the terrain's normals and the early and lost feet
    (early_feet_into, lost_feet_into) into `work`. Starts the next memory and the diagnostics. Returns the
    status."""
    s, w, layout = settings, work, settings.layout
    w.began[0] = 0
    w.memory_out[:] = memory
    w.d[:] = 0.0
    w.foot_ref[:] = inputs.foot_ref
    support_into(inputs.planned, inputs.contact, memory, s, w.support, w.foot_ref, w.memory_out)
    num_support = w.support.sum()
    w.d[layout[D_NUM_SUPPORT]] = num_support
    w.d[layout[D_ALLOCATOR_FALLBACKS]] = memory[MEM_FALLBACKS]
    q_in, v = inputs.q, inputs.v
    if not (math.isfinite(q_in @ q_in) and math.isfinite(v @ v)):
        return STATUS_NOT_FINITE
    if num_support == 0:
        return STATUS_NO_SUPPORT
    q = w.q
    q[:] = q_in
    norm = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    for c in range(4):
        q[c] /= norm  # as RobotModel.SetState normalizes it
    mass_matrix_and_bias_into(q, v, TreeArrays(*tree), w.M, w.h)
    feet_kinematics_into(q, v, w.positions, w.jacobians, w.jdot_v)
    w.measured_qdd[:] = memory[MEM_MEASURED_QDD : MEM_MEASURED_QDD + 12]
    if s.hybrid:
        history, measured_qdd, count = measured_acceleration(
            q[7:],
            s.resolution,
            memory[MEM_Q_HISTORY : MEM_Q_HISTORY + 36].copy().reshape(3, 12),
            int(memory[MEM_Q_HISTORY_COUNT]),
            w.measured_qdd.copy(),
            s.period,
            s.cutoff,
        )
        w.measured_qdd[:] = measured_qdd
        w.memory_out[MEM_Q_HISTORY : MEM_Q_HISTORY + 36] = history.ravel()
        w.memory_out[MEM_Q_HISTORY_COUNT] = count
        w.memory_out[MEM_MEASURED_QDD : MEM_MEASURED_QDD + 12] = measured_qdd
    for i in range(4):
        terrain_normal_into(s.terrain_kind, s.terrain_parameters, w.positions[i], w.true_normals[i])
    early_feet_into(inputs.planned, inputs.contact, w.positions, memory, s, w.foot_ref, w.memory_out)
    lost_feet_into(inputs.contact, w.positions, memory, s, w.support, w.foot_ref, w.memory_out)
    w.d[layout[D_NUM_SUPPORT]] = w.support.sum()
    if s.flat:
        w.normals[:] = 0.0
        w.normals[:, 2] = 1.0
    else:
        w.normals[:] = w.true_normals
    w.began[0] = 1
    return STATUS_OK


@njit(cache=_CACHE)
def _solve(inputs, memory, given, settings, work):
    """The tick's second stage, after begin: tick() (Algorithm 1, Eq. 8, the swing legs' references and the closed
    forms of Sec. VI) with the rows Python gave, its diagnostics and memory. Returns STATUS_OK with the torques in
    work.tau, a fallback's status, or STATUS_ALLOCATE: the caller distributes the forces from `motion` (no closed
    form, or the guard missed a limit) and writes work.tau."""
    s, w, layout = settings, work, settings.layout
    out, motion, d = w.out, w.motion, w.d
    num_tasks = s.task_kinds.shape[0]
    status = tick(inputs, memory, given, s, w)
    tasks = layout[D_TASK_RANKS]
    d[tasks : tasks + 3 * num_tasks] = out[OUT_TASKS : OUT_TASKS + 3 * num_tasks]
    d[layout[D_QDD] : layout[D_QDD] + 18] = out[OUT_QDD : OUT_QDD + 18]
    w.memory_out[MEM_PREVIOUS_QDD : MEM_PREVIOUS_QDD + 18] = out[OUT_QDD : OUT_QDD + 18]
    if status == STATUS_RANK_DEFICIENT:
        return status
    d[layout[D_TORQUE_RANK]] = out[OUT_TORQUE_RANK]
    d[layout[D_INTERNAL_DIM]] = out[OUT_INTERNAL_DIM]
    tau_m = motion[MOTION_TAU_M : MOTION_TAU_M + 12]
    if not math.isfinite(tau_m @ tau_m):
        return STATUS_NOT_FINITE
    if not s.closed_form or status == STATUS_ALLOCATE:
        return STATUS_ALLOCATE
    d[layout[D_LOAD_PROGRESS]] = out[OUT_LOAD_PROGRESS]
    d[layout[D_MU_USED]] = out[OUT_MU_USED]
    d[layout[D_MU_TRUE]] = out[OUT_MU_TRUE]
    if w.support.sum() >= 2:
        w.memory_out[MEM_REQUIRED_MU_MAX] = max(memory[MEM_REQUIRED_MU_MAX], out[OUT_MU_TRUE])
    d[layout[D_FORCES] : layout[D_FORCES] + 12] = out[OUT_FORCES : OUT_FORCES + 12]
    if status == STATUS_NOT_FINITE:
        return status
    w.tau[:] = out[OUT_TAU : OUT_TAU + 12]
    return STATUS_OK


@njit(cache=_CACHE)
def _finish(status, inputs, memory, settings, work):
    """The tick's last stage: joint damping where the status is a fallback's, then the effort limits (what they
    clip in the diagnostics, the saturated ticks and the largest clip in the memory)."""
    s, w, layout = settings, work, settings.layout
    w.d[layout[D_STATUS]] = status
    w.d[layout[D_ALLOCATOR_FALLBACKS]] = w.memory_out[MEM_FALLBACKS]
    if status != STATUS_OK:
        joint_damping_into(inputs.v, s.fallback_damping, w.tau)
    saturation = effort_limits_into(w.tau, s.effort_limit, w.d[layout[D_SATURATION] : layout[D_SATURATION] + 12])
    if saturation > s.excess_tolerance:
        w.memory_out[MEM_SATURATED_TICKS] += 1.0
    w.memory_out[MEM_SATURATION_MAX] = max(memory[MEM_SATURATION_MAX], saturation)


# The entry points from Python take the named tuples above as plain tuples (tuple(named)) and name them here:
# numba types a plain tuple of arrays in its compiled dispatcher, a named tuple through Python (several microseconds
# a call for these).


@njit(cache=_CACHE)
def begin(inputs, memory, settings, tree, work):
    """_begin, from Python."""
    return _begin(StepInputs(*inputs), memory, StepSettings(*settings), tree, StepWork(*work))


@njit(cache=_CACHE)
def solve(inputs, memory, given, settings, work):
    """_solve and, unless it returns STATUS_ALLOCATE (then the caller distributes the forces and calls finish()),
    _finish, from Python."""
    named_inputs, named_settings, named_work = StepInputs(*inputs), StepSettings(*settings), StepWork(*work)
    status = _solve(named_inputs, memory, Given(*given), named_settings, named_work)
    if status != STATUS_ALLOCATE:
        _finish(status, named_inputs, memory, named_settings, named_work)
    return status


@njit(cache=_CACHE)
def finish(status, inputs, memory, settings, work):
    """_finish, from Python."""
    _finish(status, StepInputs(*inputs), memory, StepSettings(*settings), StepWork(*work))


@njit(cache=_CACHE)
def step(inputs, memory, given, settings, tree, work):
    """A whole tick where no stage needs Python (the three stages in one call), from Python as begin() etc.: returns
    the status, which is STATUS_ALLOCATE where the caller must distribute the forces before it calls finish()."""
    named_inputs, named_settings, named_work = StepInputs(*inputs), StepSettings(*settings), StepWork(*work)
    status = _begin(named_inputs, memory, named_settings, tree, named_work)
    if status == STATUS_OK:
        status = _solve(named_inputs, memory, Given(*given), named_settings, named_work)
    if status != STATUS_ALLOCATE:
        _finish(status, named_inputs, memory, named_settings, named_work)
    return status
