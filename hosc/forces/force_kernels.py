"""Sec. VI's closed forms as compiled code (numba): the contact frames, the required friction, the internal forces
of (26) and (29) (with unloaded feet for Eq. 33's distributions F^{i} and F^{j}, and the load-adapted weights), the
checks that tell whether a closed-form distribution keeps the torque limits and every foot's least normal force
(the guard of limit_torques and unilateral), Eq. (33)'s weights and the base's progress between way-points.

The compiled tick (hosc.control.kernels) computes with them; the allocator (hosc.forces.contact_forces) calls the
guard, Eq. (33)'s weights and the progress from here too, so that each exists once. Its own numpy forms of (26)
and (29) stay as the independent references the tests hold these to.
"""

import math

import numpy as np
from numba import njit

from hosc.compiled_linalg import (
    EPS,
    complete_qr,
    least_squares,
    pinv_and_null_space,
    solve_upper_transposed,
    svd,
    well_conditioned,
)
from hosc.model.naming import LEGS

_CACHE = True
NUM_LEGS = len(LEGS)

# Force methods with a closed form, as codes for the kernels.
METHOD_NONE = 0
METHOD_MIN_FORCE = 1
METHOD_MIN_TANGENTIAL = 2
WEIGHTING_FIXED = 0
WEIGHTING_LOAD = 1
# Smallest normal force the load-adapted weights divide by, relative to the support's mean normal force.
LOAD_WEIGHT_FLOOR = 0.1
# How far below min_normal_force (29)'s closed form may leave a foot before unilateral calls its QP [N]: OSQP's
# own tolerance (eps_abs 1e-5, on forces of tens of newtons) is well below it.
NORMAL_FORCE_TOLERANCE = 1e-3
# Below this way-point distance [m] the load progress x of Eq. (33) is the shift's elapsed time fraction.
MIN_SHIFT_FOR_PROGRESS = 0.02


@njit(cache=_CACHE)
def contact_frames(normals):
    """As hosc.forces.contact_forces.ContactFrames (normals already checked to be directions)."""
    c = normals.shape[0]
    frames = np.empty((c, 3, 3))
    for i in range(c):
        nx, ny, nz = normals[i, 0], normals[i, 1], normals[i, 2]
        norm = math.sqrt(nx * nx + ny * ny + nz * nz)
        nx, ny, nz = nx / norm, ny / norm, nz / norm
        if abs(nx) < 0.9:
            ax, ay, az = 0.0, -nz, ny
        else:
            ax, ay, az = nz, 0.0, -nx
        a_norm = math.sqrt(ax * ax + ay * ay + az * az)
        ax, ay, az = ax / a_norm, ay / a_norm, az / a_norm
        frames[i, 0, 0], frames[i, 0, 1], frames[i, 0, 2] = ax, ny * az - nz * ay, nx
        frames[i, 1, 0], frames[i, 1, 1], frames[i, 1, 2] = ay, nz * ax - nx * az, ny
        frames[i, 2, 0], frames[i, 2, 1], frames[i, 2, 2] = az, nx * ay - ny * ax, nz
    return frames


@njit(cache=_CACHE)
def required_friction(F_s, frames, unloaded_below):
    """As hosc.forces.contact_forces.RequiredFriction."""
    c = frames.shape[0]
    ratio = np.empty(c)
    for i in range(c):
        g = np.zeros(3)
        for a in range(3):
            for b in range(3):
                g[a] -= frames[i, b, a] * F_s[3 * i + b]
        magnitude = math.sqrt(g[0] * g[0] + g[1] * g[1] + g[2] * g[2])
        if unloaded_below > 0 and magnitude < unloaded_below:
            ratio[i] = 0.0
        elif g[2] > 1e-9:
            ratio[i] = math.sqrt(g[0] * g[0] + g[1] * g[1]) / g[2]
        else:
            ratio[i] = math.inf
    return ratio


@njit(cache=_CACHE)
def tangential_selection(frames, alphas):
    """As hosc.forces.closed_forms.TangentialSelection: D^T = blockdiag(alpha_i t_i^T) (2c x 3c), Eq. (28)."""
    c = frames.shape[0]
    D_T = np.zeros((2 * c, 3 * c))
    for i in range(c):
        for a in range(2):
            for b in range(3):
                D_T[2 * i + a, 3 * i + b] = alphas[i] * frames[i, b, a]
    return D_T


@njit(cache=_CACHE)
def _tangential_then_total(B, b, A, F):
    x, Z, rank = pinv_and_null_space(B, b, 1e-9)
    x = -x
    if rank < B.shape[1]:
        x = x - Z @ least_squares(A @ Z, F + A @ x, 1e-9)
    return x


@njit(cache=_CACHE)
def no_feet():
    """The empty set of support feet (`unloaded` of a distribution in which every foot may carry force)."""
    return np.empty(0, np.int64)


@njit(cache=_CACHE)
def _is_one_of(k, feet):
    for f in feet:
        if f == k:
            return True
    return False


@njit(cache=_CACHE)
def unloaded_parametrization(F_sm, A, unloaded):
    """(particular, Z): every tau_0 with which the support feet `unloaded` (their positions in the support, an
    int64 array) carry no force is particular + Z w."""
    m, r = 3 * unloaded.shape[0], A.shape[1]
    C = np.empty((m, r))
    d = np.empty(m)
    for n in range(unloaded.shape[0]):
        k = unloaded[n]
        C[3 * n : 3 * n + 3] = A[3 * k : 3 * k + 3]
        d[3 * n : 3 * n + 3] = -F_sm[3 * k : 3 * k + 3]
    if r <= m:
        # As many conditions as internal forces or more, but not independent where the feet left carrying the
        # robot can squeeze each other (two feet of three, a diagonal pair of four): that squeeze is free.
        particular, Z, _ = pinv_and_null_space(C, d, 1e-9)
        return particular, Z
    Q, R = complete_qr(np.ascontiguousarray(C.T))
    if not well_conditioned(R, 1e-9, 1.0):
        _, sigma, Vt = svd(C)
        top = max(sigma[0], 1.0)
        rank = 0
        for s in sigma:
            if s > 1e-9 * top:
                rank += 1
        return np.linalg.lstsq(C, d, EPS * max(m, r))[0], np.ascontiguousarray(Vt[rank:].T)
    return np.ascontiguousarray(Q[:, :m]) @ solve_upper_transposed(R, d), np.ascontiguousarray(Q[:, m:])


@njit(cache=_CACHE)
def _min_tangential(F_sm, A, frames, alphas, unloaded):
    D_T = tangential_selection(frames, alphas)
    if unloaded.shape[0] == 0:
        return _tangential_then_total(D_T @ A, D_T @ F_sm, A, F_sm)
    particular, Z = unloaded_parametrization(F_sm, A, unloaded)
    if Z.shape[1] == 0:
        return particular
    F_particular = F_sm + A @ particular
    AZ = A @ Z
    w = _tangential_then_total(D_T @ AZ, D_T @ F_particular, AZ, F_particular)
    return particular + Z @ w


@njit(cache=_CACHE)
def _load_weights(normal_forces, alphas, unloaded):
    c = normal_forces.shape[0]
    total, count = 0.0, 0
    for i in range(c):
        if not _is_one_of(i, unloaded):
            total += normal_forces[i]
            count += 1
    weights = alphas.copy()
    mean = total / count if count else 0.0
    if not mean > 0.0:
        return weights
    for i in range(c):
        if not _is_one_of(i, unloaded):
            weights[i] *= mean / max(normal_forces[i], LOAD_WEIGHT_FLOOR * mean)
    return weights


@njit(cache=_CACHE)
def internal_forces(F_sm, A, frames, alphas, method, weighting, unloaded):
    """tau_0 of a closed-form force method: none, (26) or (29) (with `weighting` fixed or load); with feet in
    `unloaded` (their positions in the support; no_feet() for none), (29) with those support feet carrying nothing
    (Eq. 33's distributions F^{i} and F^{j}), as ContactForceAllocator.AllocateInternalForces without
    limit_torques."""
    r = A.shape[1]
    if r == 0:
        return np.zeros(0)
    if unloaded.shape[0] == 0 and method == METHOD_NONE:
        return np.zeros(r)
    if unloaded.shape[0] == 0 and method == METHOD_MIN_FORCE:
        return -least_squares(A, F_sm, 1e-9)
    tau_0 = _min_tangential(F_sm, A, frames, alphas, unloaded)
    if weighting == WEIGHTING_FIXED:
        return tau_0
    F_s = F_sm + A @ tau_0
    c = frames.shape[0]
    normal_forces = np.empty(c)
    for i in range(c):
        s = 0.0
        for a in range(3):
            s += frames[i, a, 2] * F_s[3 * i + a]
        normal_forces[i] = -s
    return _min_tangential(F_sm, A, frames, _load_weights(normal_forces, alphas, unloaded), unloaded)


@njit(cache=_CACHE)
def projected_progress(r_b, r_0, r_1):
    """x = (r_b - r_0) . n_01 / ((r_1 - r_0) . n_01), clipped to [0, 1]: the base's progress between way-points
    (Sec. VII-D2); 1 where they coincide."""
    delta = r_1 - r_0
    length = math.sqrt(delta @ delta)
    if length < 1e-9:
        return 1.0
    n_01 = delta / length
    return min(max(((r_b - r_0) @ n_01) / (delta @ n_01), 0.0), 1.0)


@njit(cache=_CACHE)
def torques_within_limits(tau, N_P, limits):
    """Whether the torques tau keep |tau_i| <= limits_i on every joint the internal forces act on (a row of N_P that
    is not zero): a swing leg's torque is the same for every distribution, so its limit is the output clamp's
    business, not the allocation's. A NaN fails the comparison. The caller computes tau = tau_m + N_P tau_0 in its
    own arithmetic."""
    r = N_P.shape[1]
    for i in range(tau.shape[0]):
        acted = 0.0
        for j in range(r):
            acted = max(acted, abs(N_P[i, j]))
        limit = limits[i] if acted > 1e-9 else np.inf
        if not abs(tau[i]) <= limit:
            return False
    return True


@njit(cache=_CACHE)
def feet_press(normal_forces, unloaded, min_normal):
    """Whether every support foot but those in `unloaded` presses on the ground with at least min_normal [N]:
    normal_forces are the ground's reactions along the feet's normals, n_i . (-F_s,i). A NaN fails the comparison."""
    for k in range(normal_forces.shape[0]):
        if not _is_one_of(k, unloaded) and not normal_forces[k] >= min_normal:
            return False
    return True


@njit(cache=_CACHE)
def closed_form_holds(F_sm, A, frames, tau_m, N_P, tau_0, unloaded, limits, min_normal):
    """The guard: whether a closed-form distribution keeps the torque limits and (min_normal > -inf) every pressing
    foot's least normal force, as the allocator checks (29) before it calls its QP."""
    if N_P.shape[1] == 0:
        return True  # no internal force: nothing to choose, as the allocator takes it
    if not torques_within_limits(tau_m + N_P @ tau_0, N_P, limits):
        return False
    if min_normal == -np.inf:
        return True
    F_s = F_sm + A @ tau_0
    normal_forces = np.empty(frames.shape[0])
    for k in range(frames.shape[0]):
        normal = 0.0
        for a in range(3):
            normal -= frames[k, a, 2] * F_s[3 * k + a]
        normal_forces[k] = normal
    return feet_press(normal_forces, unloaded, min_normal)


@njit(cache=_CACHE)
def transition_feet(mask, legs):
    """The legs of a load transition's bitmask (bit i for leg i of LEGS, as a float: load_transition's landed and
    lifting legs) as their positions in `legs`, the support's legs in order (an int64 array), and whether every
    one of them is in the support."""
    bits = int(mask)
    count = 0
    for i in range(NUM_LEGS):
        if (bits >> i) & 1:
            count += 1
    feet = np.empty(count, np.int64)
    n = 0
    for i in range(NUM_LEGS):
        if (bits >> i) & 1:
            k = -1
            for j in range(legs.shape[0]):
                if legs[j] == i:
                    k = j
            if k < 0:
                return feet[:0], False
            feet[n] = k
            n += 1
    return feet, True


@njit(cache=_CACHE)
def load_transition_blend(transition, legs, r_b):
    """Eq. (33) at a tick: whether the support change of `transition` (a load_transition vector) blends on the
    support `legs` (their indices into LEGS, an int64 array: every leg that lands or lifts must be in it), the load
    progress x (the base r_b's projected progress between the way-points, or the shift's elapsed time fraction
    where they lie within MIN_SHIFT_FOR_PROGRESS of each other), the weights (w_4, w_i, w_j) and the legs that
    landed and that lift next as positions in `legs`."""
    landed, landed_supported = transition_feet(transition[6], legs)
    lifting, lifting_supported = transition_feet(transition[7], legs)
    if landed.shape[0] + lifting.shape[0] == 0 or not (landed_supported and lifting_supported):
        return False, 0.0, 1.0, 0.0, 0.0, landed, lifting
    shift = transition[3:6] - transition[0:3]
    if math.sqrt(shift @ shift) >= MIN_SHIFT_FOR_PROGRESS:
        x = projected_progress(r_b, transition[0:3], transition[3:6])
    else:
        # A shift of a few millimetres: the base's projected progress would be mostly tracking noise.
        x = transition[8]
    w_4, w_i, w_j = support_transition_weights(x)
    return True, x, w_4, w_i, w_j, landed, lifting


@njit(cache=_CACHE)
def support_transition_weights(x):
    """Weights (w_4, w_i, w_j) of Eq. (33) at the load progress x (clipped to [0, 1]): the desired forces are
    w_4 F^{4} + w_i F^{i} + w_j F^{j}, with F^{4} the distribution on the whole support, F^{i} the one without the
    legs that landed and F^{j} without those that lift next; they sum to one."""
    x = min(max(x, 0.0), 1.0)
    if x <= 0.5:
        return 2 * x, 1 - 2 * x, 0.0
    return 2 * (1 - x), 0.0, 2 * x - 1
