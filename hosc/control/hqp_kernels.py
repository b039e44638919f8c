"""formulation hqp's arithmetic compiled (numba, cached on disk), for the compiled tick: one level's step of the
contact-constrained hierarchy (hosc.control.hqp.Hierarchy), and the stages around the hierarchy, which reuse the
cascade's compiled stages (hosc.control.kernels).

After kernels.begin, `rows` gives the hierarchy its equalities, inequalities and levels (the cascade's task rows
over x = [q_dd; F_s]); `target` gives the distribution the cascade's closed form makes for the hierarchy's q_dd
(Sec. VI, blended over Eq. 33), the last two levels' target; `finish` turns the solution into the torques and
the diagnostics. The hierarchy itself, and DAQP where a level needs a QP, run in Python between them.

Why numba: at the hierarchy's sizes (at most 30 variables and 60 limits) each of these is a few microseconds of
arithmetic, and numpy's time goes to per-call overhead (about 20 calls a level, several hundred a tick: the
reference ReferenceTick._solve_hqp's tick costs about 0.7 ms where these cost tens of microseconds).
hosc.control.hqp.LevelStep and ContactInequalities, and ReferenceTick._solve_hqp, are the same in numpy; tests
compare them.
"""

import math

import numpy as np
from numba import njit

from hosc.compiled_linalg import complete_qr, pinv_and_null_space, well_conditioned
from hosc.control.hqp import _FACET_DIRECTIONS, _FACET_DISTANCE, FRICTION_FACETS
from hosc.control.kernels import (
    D_FORCES,
    D_LOAD_PROGRESS,
    D_MU_TRUE,
    D_MU_USED,
    D_QDD,
    D_TASK_RANKS,
    MEM_PREVIOUS_QDD,
    MEM_REQUIRED_MU_MAX,
    STATUS_ALLOCATE,
    STATUS_NOT_FINITE,
    STATUS_OK,
    STATUS_RANK_DEFICIENT,
    Given,
    StepInputs,
    StepSettings,
    StepWork,
    _begin,
    _finish,
    closed_form_distribution,
    joint_references_into,
    motion_forces,
    support_inverse_dynamics,
    task_rows,
)
from hosc.forces.force_kernels import contact_frames, load_transition_blend, required_friction, tangential_selection
from hosc.model.naming import NUM_VELOCITIES

_CACHE = True
_N = NUM_VELOCITIES


@njit(cache=_CACHE)
def level_step(A, b, x, Z, G, g, tolerance, active_tolerance):
    """As hosc.control.hqp.LevelStep: Algorithm 1's step for the level A x = b in the coordinates of Z, with what
    the level's QPs need if the step leaves the inequalities G x <= g."""
    B = A @ Z
    e = b - A @ x
    z, null_basis, rank = pinv_and_null_space(B, e, tolerance)
    GZ = G @ Z
    room = g - G @ x
    step = GZ @ z
    worst = 0.0
    active = 0
    for i in range(room.shape[0]):
        worst = max(worst, step[i] - room[i])
        if step[i] - room[i] >= -active_tolerance:
            active += 1
    x_next = x + Z @ z
    r = A @ x_next - b
    return z, null_basis, rank, B, e, GZ, room, worst, x_next, Z @ null_basis, math.sqrt(r @ r), active


@njit(cache=_CACHE)
def contact_inequalities(M, h, J_s, frames, mu, min_normal_force, torque_limit, torque_joints):
    """As hosc.control.hqp.ContactInequalities, with one least normal force per support foot and the limited
    joints' indices: (G, g, soft)."""
    n, c, k = M.shape[0], frames.shape[0], torque_joints.shape[0]
    rows = 1 + FRICTION_FACETS
    G = np.zeros((c * rows + 2 * k, n + 3 * c))
    g = np.zeros(c * rows + 2 * k)
    for i in range(c):
        first, column = i * rows, n + 3 * i
        for j in range(3):
            normal = frames[i, j, 2]
            G[first, column + j] = normal
            for f in range(FRICTION_FACETS):
                tangential = _FACET_DIRECTIONS[f, 0] * frames[i, j, 0] + _FACET_DIRECTIONS[f, 1] * frames[i, j, 1]
                G[first + 1 + f, column + j] = tangential + (_FACET_DISTANCE * mu) * normal
        g[first] = -min_normal_force[i]
    # The torques of Eq. (1), tau = S (M q_dd + h + J_s^T F_s), of the limited joints, each bounded both ways.
    for a in range(k):
        row = 6 + torque_joints[a]
        upper, lower = c * rows + a, c * rows + k + a
        for j in range(n):
            G[upper, j] = M[row, j]
            G[lower, j] = -M[row, j]
        for j in range(3 * c):
            G[upper, n + j] = J_s[j, row]
            G[lower, n + j] = -J_s[j, row]
        g[upper] = torque_limit[torque_joints[a]] - h[row]
        g[lower] = torque_limit[torque_joints[a]] + h[row]
    soft = np.zeros(g.shape[0], dtype=np.bool_)
    soft[c * rows :] = True
    return G, g, soft


@njit(cache=_CACHE)
def least_normal_forces(transition, legs, q, settings):
    """As ReferenceTick._least_normal_forces: each support foot's hqp_min_normal_force, scaled down for the legs
    Eq. (33) is unloading or loading by the weight of the distribution that has them carry nothing."""
    forces = np.full(legs.shape[0], settings.hqp_min_normal_force)
    if not settings.eq33:
        return forces
    blends, _, _, w_i, w_j, landed, lifting = load_transition_blend(transition, legs, q[4:7])
    if blends:
        for k in landed:
            forces[k] *= 1.0 - w_i
        for k in lifting:
            forces[k] *= 1.0 - w_j
    return forces


@njit(cache=_CACHE)
def _support(work):
    """The support legs, their constraints' J_s (3c x 18, leg order) and the terrain's contact frames at them."""
    legs = np.flatnonzero(work.support)
    c = legs.shape[0]
    J_s = np.empty((3 * c, _N))
    for k in range(c):
        J_s[3 * k : 3 * k + 3] = work.jacobians[legs[k]]
    return legs, J_s, contact_frames(np.ascontiguousarray(work.true_normals[legs]))


@njit(cache=_CACHE)
def _torque_joints(legs, settings):
    """The joints whose torques the inequalities limit: all in torque mode, the support legs' in hybrid mode (a
    position-controlled swing joint's torque is its actuator's position loop's, its acceleration an equality)."""
    if not settings.hybrid:
        return np.arange(12)
    joints = np.empty(3 * legs.shape[0], dtype=np.int64)
    for k in range(legs.shape[0]):
        for j in range(3):
            joints[3 * k + j] = 3 * legs[k] + j
    return joints


@njit(cache=_CACHE)
def _rows(inputs, memory, given, settings, work):
    s, w = settings, work
    M, h, n = w.M, w.h, _N
    joint_references_into(inputs, s, w)
    J, jdv, rdd, built_of_task, offsets, num_built, task_errors = task_rows(inputs, memory, given, s, w)
    num_tasks = task_errors.shape[0]
    errors = s.layout[D_TASK_RANKS] + 2 * num_tasks
    w.d[errors : errors + num_tasks] = task_errors
    legs, J_s, frames = _support(w)
    c = legs.shape[0]
    N = n + 3 * c
    # Where the support constraints lose rank the tick falls back, as the cascade's Algorithm 1 does.
    ok = well_conditioned(complete_qr(np.ascontiguousarray(J_s.T))[1], s.tolerance, 1.0)
    # Equalities: the support constraints (Eq. 2), the floating base's rows of Eq. (1), in hybrid mode the swing
    # joints' accelerations (built position 1).
    first = 2 if s.hybrid and c < 4 else 1  # the built position of the first task that is a level
    extra = offsets[first] - 3 * c
    A_eq = np.zeros((3 * c + 6 + extra, N))
    b_eq = np.empty(3 * c + 6 + extra)
    A_eq[: 3 * c, :n] = J_s
    b_eq[: 3 * c] = rdd[: 3 * c] - jdv[: 3 * c]
    A_eq[3 * c : 3 * c + 6, :n] = M[:6]
    A_eq[3 * c : 3 * c + 6, n:] = np.ascontiguousarray(J_s[:, :6].T)
    b_eq[3 * c : 3 * c + 6] = -h[:6]
    A_eq[3 * c + 6 :, :n] = J[3 * c : 3 * c + extra]
    b_eq[3 * c + 6 :] = rdd[3 * c : 3 * c + extra] - jdv[3 * c : 3 * c + extra]
    G, g, soft = contact_inequalities(
        M,
        h,
        J_s,
        frames,
        s.mu_safety,
        least_normal_forces(inputs.transition, legs, w.q, s),
        s.effort_limit,
        _torque_joints(legs, s),
    )
    # Levels: the tasks after the equalities, in priority order, then q_dd's least norm (as Algorithm 1 leaves it).
    task_rows_count = offsets[num_built] - offsets[first]
    A_levels = np.zeros((task_rows_count + n, N))
    A_levels[:task_rows_count, :n] = J[offsets[first] :]
    b_levels = np.zeros(task_rows_count + n)
    b_levels[:task_rows_count] = rdd[offsets[first] :] - jdv[offsets[first] :]
    for j in range(n):
        A_levels[task_rows_count + j, j] = 1.0
    num_levels = num_built - first + 1
    level_offsets = np.empty(num_levels + 1, dtype=np.int64)
    level_offsets[: num_levels - 1] = offsets[first:num_built] - offsets[first]
    level_offsets[num_levels - 1] = task_rows_count
    level_offsets[num_levels] = task_rows_count + n
    level_tasks = np.full(num_levels, -1, dtype=np.int64)
    for t in range(num_tasks):
        if built_of_task[t] >= first:
            level_tasks[built_of_task[t] - first] = t
    status = STATUS_OK if ok else STATUS_RANK_DEFICIENT
    return status, A_eq, b_eq, G, g, soft, A_levels, b_levels, level_offsets, level_tasks


@njit(cache=_CACHE)
def begin_rows(inputs, memory, given, settings, tree, work):
    """kernels.begin and, where it passes its checks, rows, in one call (where no Python stage comes between them):
    as rows, with begin's status and no rows where begin does not pass."""
    named_inputs, named_settings, named_work = StepInputs(*inputs), StepSettings(*settings), StepWork(*work)
    status = _begin(named_inputs, memory, named_settings, tree, named_work)
    if status != STATUS_OK:
        no_rows, no_values, no_indices = np.zeros((0, 0)), np.zeros(0), np.zeros(0, dtype=np.int64)
        soft = np.zeros(0, dtype=np.bool_)
        return status, no_rows, no_values, no_rows, no_values, soft, no_rows, no_values, no_indices, no_indices
    return _rows(named_inputs, memory, Given(*given), named_settings, named_work)


@njit(cache=_CACHE)
def rows(inputs, memory, given, settings, work):
    """The hierarchy's rows after kernels.begin, from Python (the tuples as kernels.begin takes them): the swing
    legs' joint references into `out` (hybrid mode) and the tasks' errors into the diagnostics, then (status:
    STATUS_OK, or STATUS_RANK_DEFICIENT where the support constraints lost rank, the equalities A_eq x = b_eq,
    the inequalities G x <= g with their soft rows, the levels' rows A_levels x = b_levels, level l's at
    level_offsets[l]:level_offsets[l + 1], and each level's task, -1 for q_dd's least norm, the last level)."""
    return _rows(StepInputs(*inputs), memory, Given(*given), StepSettings(*settings), StepWork(*work))


@njit(cache=_CACHE)
def _target(qdd, inputs, given, settings, work):
    s, w, n = settings, work, _N
    legs, J_s, frames = _support(w)
    c = legs.shape[0]
    Q, R = complete_qr(np.ascontiguousarray(J_s.T))
    tau_m, N_P, _ = support_inverse_dynamics(qdd, Q, given, s, w)
    F_sm, A = motion_forces(w.M, w.h, J_s, qdd, tau_m, N_P, Q, R)
    status = STATUS_ALLOCATE
    target = np.zeros(3 * c)
    if s.closed_form:
        _, holds, _, _, load_progress, F_legs = closed_form_distribution(F_sm, A, tau_m, N_P, legs, inputs, s, w)
        if holds:
            status = STATUS_OK
            w.d[s.layout[D_LOAD_PROGRESS]] = load_progress
            for k in range(c):
                target[3 * k : 3 * k + 3] = F_legs[3 * legs[k] : 3 * legs[k] + 3]
    # The last two levels: the least weighted tangential difference from the target (Eq. 28's D), then the target.
    D_T = tangential_selection(frames, s.alphas[legs].copy())
    A_tangential = np.zeros((2 * c, n + 3 * c))
    A_tangential[:, n:] = D_T
    A_forces = np.zeros((3 * c, n + 3 * c))
    for k in range(3 * c):
        A_forces[k, n + k] = 1.0
    return status, target, A_tangential, D_T @ target, A_forces


@njit(cache=_CACHE)
def target(qdd, inputs, given, settings, work):
    """The target distribution F* for the hierarchy's q_dd, from Python: Eq. (8) with the configured projection,
    Eqs. (21, 23), the configured closed form blended over Eq. (33) (the cascade's stages), the load progress into
    the diagnostics; then (status, F*, the last two levels' rows and values: D^T's over x and D^T F*, the forces'
    over x). STATUS_ALLOCATE where no closed form is configured or its guard misses a limit: the caller allocates
    F* (the rows are the same)."""
    return _target(qdd, StepInputs(*inputs), Given(*given), StepSettings(*settings), StepWork(*work))


@njit(cache=_CACHE)
def _solution(x, memory, settings, work):
    s, w, n = settings, work, _N
    layout, d = s.layout, w.d
    legs, J_s, frames = _support(w)
    c = legs.shape[0]
    qdd, F_s = x[:n], x[n:]
    # tau = S (M q_dd + h + J_s^T F_s), Eq. (1) (hosc.control.hqp.Torques).
    tau = np.empty(12)
    for i in range(12):
        value = w.h[6 + i]
        for j in range(n):
            value += w.M[6 + i, j] * qdd[j]
        for k in range(3 * c):
            value += J_s[k, 6 + i] * F_s[k]
        tau[i] = value
    mu = required_friction(F_s, frames, s.unloaded_force).max()
    d[layout[D_MU_USED]] = mu
    d[layout[D_MU_TRUE]] = mu
    for k in range(c):
        start = layout[D_FORCES] + 3 * legs[k]
        d[start : start + 3] = F_s[3 * k : 3 * k + 3]
    if c >= 2:
        w.memory_out[MEM_REQUIRED_MU_MAX] = max(memory[MEM_REQUIRED_MU_MAX], mu)
    d[layout[D_QDD] : layout[D_QDD] + n] = qdd
    w.memory_out[MEM_PREVIOUS_QDD : MEM_PREVIOUS_QDD + n] = qdd
    if not math.isfinite(tau @ tau):
        return STATUS_NOT_FINITE
    w.tau[:] = tau
    return STATUS_OK


@njit(cache=_CACHE)
def finish(x, inputs, memory, settings, work):
    """The hierarchy's solution x = [q_dd; F_s] into the tick, from Python: the torques of Eq. (1) into work.tau,
    the forces, the friction they need (about the terrain's normals) and q_dd into the diagnostics and the memory,
    then kernels.finish (joint damping where the torques are not finite, the effort limits). Returns the status:
    STATUS_OK or STATUS_NOT_FINITE."""
    named_inputs, named_settings, named_work = StepInputs(*inputs), StepSettings(*settings), StepWork(*work)
    status = _solution(x, memory, named_settings, named_work)
    _finish(status, named_inputs, memory, named_settings, named_work)
    return status
