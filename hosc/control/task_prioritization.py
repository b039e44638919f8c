"""Recursive task prioritization for accelerations (Hutter 2012, Sec. III-A, Algorithm 1).

Each task i asks for a task-space acceleration r_dd_i = J_i q_dd + J_dot_i v (Eq. 10). Tasks are solved in
priority order; task i only uses the acceleration freedom left in the null space of all higher tasks,
N_{i-1} = null([J_1; ...; J_{i-1}]) (Eq. 14), so it cannot disturb them (Eq. 13):

    q_dd_i = (J_i N_{i-1})^+ (r_dd_i - J_dot_i v - J_i q_dd_t),    q_dd_t <- q_dd_t + N_{i-1} q_dd_i

(Algorithm 1 with errata 4). The null spaces are kept as orthonormal bases Z_i (n x k_i) instead of n x n
projectors: with N = Z Z^T, N (J N)^+ = Z (J Z)^+, and null([J_1..J_i]) = Z_{i-1} null(J_i Z_{i-1}). So one
SVD of the small matrix J_i Z_{i-1} per task gives both the pseudo-inverse and the next basis, and the
work shrinks as the freedom is used up. Singular values at or below the tolerance count as zero (errata
4), which also regularizes near-singular tasks.
"""

import dataclasses as dc
import math

import numpy as np
from pydrake.math import RotationMatrix

from hosc.linalg import solve_upper_triangular, svd


@dc.dataclass
class TaskTerms:
    """One acceleration task's rows at a tick: J q_dd + J_dot v = r_dd_desired; `error` is the norm of its tracking
    error, for the diagnostics (hosc.control.tasks makes these from Task objects)."""

    J: np.ndarray  # m x n
    Jdot_v: np.ndarray  # m
    r_dd_desired: np.ndarray  # m
    error: float = 0.0


@dc.dataclass
class PrioritizationResult:
    qdd: np.ndarray  # the total acceleration q_dd_t (n)
    ranks: list[int]  # rank of J_i N_{i-1} per task: the freedom each task could use
    null_space_dims: list[int]  # dimension of N_i after each task
    residuals: list[float]  # |J_i q_dd + J_dot_i v - r_dd_i| per task for the final q_dd


def PrioritizeTasks(
    tasks: list[TaskTerms], n: int, singular_value_tolerance: float = 1e-6, first_task_qr=None
) -> PrioritizationResult:
    """Algorithm 1: the generalized acceleration that meets the tasks in priority order.

    Args:
        first_task_qr: optionally (Q, R) with tasks[0].J^T = Q [R; 0] (hosc.linalg.complete_qr). When the
            first task has full row rank its pseudo-inverse is Q_1 R^-T and its null space Q_2, which saves
            its SVD (the controller has this QR of the support Jacobian anyway, for Eqs. 6 and 23).
    """
    qdd = np.zeros(n)
    Z = None  # None stands for the identity (N_0 = I), which saves the first product
    ranks, dims = [], []
    remaining = tasks
    if first_task_qr is not None and tasks:
        Q, R = first_task_qr
        m = R.shape[0]
        diagonal = np.abs(np.diag(R))
        if m and diagonal.min() > singular_value_tolerance * max(diagonal.max(), 1.0):
            first = tasks[0]
            qdd += Q[:, :m] @ solve_upper_triangular(R, first.r_dd_desired - first.Jdot_v, transpose=True)
            Z = Q[:, m:]
            ranks.append(m)
            dims.append(Z.shape[1])
            remaining = tasks[1:]
    for task in remaining:
        if Z is not None and Z.shape[1] == 0:
            ranks.append(0)
            dims.append(0)
            continue
        JZ = task.J if Z is None else task.J @ Z
        error = task.r_dd_desired - task.Jdot_v - task.J @ qdd
        step, null_basis, rank = LeastNormStep(JZ, error, singular_value_tolerance)
        qdd += step if Z is None else Z @ step
        Z = null_basis if Z is None else Z @ null_basis
        ranks.append(rank)
        dims.append(Z.shape[1])
    residuals = []
    for task in tasks:
        r = task.J @ qdd + task.Jdot_v - task.r_dd_desired
        residuals.append(math.sqrt(r @ r))
    return PrioritizationResult(qdd=qdd, ranks=ranks, null_space_dims=dims, residuals=residuals)


def LeastNormStep(B: np.ndarray, e: np.ndarray, tolerance: float) -> tuple[np.ndarray, np.ndarray, int]:
    """(the least-norm least-squares z of B z = e, an orthonormal basis of B's null space, B's rank), with singular
    values at or below tolerance * max(1, largest) counted as zero (errata 4): Algorithm 1's step in a null space's
    coordinates."""
    U, sigma, Vt = svd(B)
    bound = tolerance * max(sigma[0] if len(sigma) else 0.0, 1.0)
    rank = int(np.count_nonzero(sigma > bound))
    z = Vt[:rank].T @ ((U[:, :rank].T @ e) / sigma[:rank])
    return z, Vt[rank:].T, rank


def PdAcceleration(
    *, kp: float, kd: float, error: np.ndarray, error_rate: np.ndarray, feedforward: np.ndarray
) -> np.ndarray:
    """r_dd = k (r_des - r) + d (r_dot_des - r_dot) + r_dd_des (Sec. VII-B)."""
    return kp * error + kd * error_rate + feedforward


def OrientationError(R_WB_desired: RotationMatrix, R_WB: RotationMatrix) -> np.ndarray:
    """The rotation vector (world frame) that takes R_WB to R_WB_desired: log(R_des R^T), on SO(3)."""
    angle_axis = (R_WB_desired @ R_WB.inverse()).ToAngleAxis()
    return angle_axis.axis() * angle_axis.angle()
