"""A start for the SQP of Eq. (30) near its optimum, compiled (numba): Lawson's iteratively reweighted least
squares for a minimax problem (C. L. Lawson, 1961; see e.g. Rice and Usow, Math. Comp. 22, 1968).

(30) minimizes the largest friction ratio mu_i = |t_i^T f_i| / (n_i^T f_i) over the internal forces tau_0. With
the reactions in each foot's contact frame affine in tau_0, g_i = C_i tau_0 + d_i (tangential rows x, y, normal
row z), a weighted sum of the squared tangential forces over the squared normal forces of the last iterate,

    tau_0 <- argmin sum_i u_i |T_i tau_0 + d_t,i|^2 / g_z,i^2,

is a small least-squares problem (its least-norm solution: in a four-foot support the tangential rows leave one
direction free), and Lawson's update u_i <- u_i mu_i (normalized) moves the weight onto the feet whose ratio is
largest, toward the minimax solution. Measured on the 817 full-support stances of one hosc-bench run (--samples 200):
(29)'s closed form, the start before, needs 0.045 more friction than (30)'s optimum at the median (0.30 at the 90th
percentile); twenty Lawson steps from it, 1e-6 (0.002), in about 15 us. SNOPT then takes fewer iterations. The torque
limits are not part of it: SNOPT imposes them (an infeasible start is allowed), and where they bind, the start can
need less friction than the optimum. SciPy has no minimax least squares, and a loop of NumPy calls would cost more
than the iterations it saves, hence this kernel.
"""

import math

import numpy as np
from numba import njit

from hosc.compiled_linalg import cholesky_lower, cholesky_solve_in_place

# Lawson steps per start: 20 bring the median gap to (30)'s optimum from 0.045 to 1e-6 on hosc-bench's stances, 40
# to 1e-9 at twice the cost (measured on 817 of them).
LAWSON_ITERATIONS = 20
# The least-squares steps' ridge, relative to the mean diagonal of their normal matrix.
RIDGE = 1e-9


@njit(cache=True)
def lawson_start(C, d, tau_start, min_normal, floor_fraction, iterations):
    """(tau_0, largest ratio) of the best pressing iterate (every g_z >= min_normal) among tau_start and the Lawson
    steps from it; C (3c x r), d (3c): the reactions g = C tau_0 + d in the contact frames, rows x, y, z per foot.
    A normal force below floor_fraction of the feet's mean is taken at that floor in the weights."""
    c, r = C.shape[0] // 3, C.shape[1]
    best = tau_start.copy()
    best_ratio = np.inf
    tau = tau_start.copy()
    u = np.ones(c)
    ratios = np.zeros(c)
    normals = np.zeros(c)
    H = np.zeros((r, r))
    rhs = np.zeros((r, 1))
    # Each pass evaluates the iterate (the start first), keeps it if it is the best pressing one, and takes the
    # next Lawson step; the last step's iterate is evaluated by one more pass that stops there.
    for step in range(iterations + 1):
        mean, largest, pressing = 0.0, 0.0, True
        for i in range(c):
            gx, gy, gz = d[3 * i], d[3 * i + 1], d[3 * i + 2]
            for j in range(r):
                gx += C[3 * i, j] * tau[j]
                gy += C[3 * i + 1, j] * tau[j]
                gz += C[3 * i + 2, j] * tau[j]
            normals[i] = gz
            mean += gz / c
            ratios[i] = math.sqrt(gx * gx + gy * gy) / max(gz, 1e-12)
            if gz < min_normal or gz <= 0.0:
                pressing = False
            elif ratios[i] > largest:
                largest = ratios[i]
        if pressing and largest < best_ratio:
            best_ratio = largest
            best[:] = tau
        if step == iterations or not mean > 0.0:
            break
        floor = floor_fraction * mean
        total = 0.0
        for i in range(c):
            u[i] *= max(ratios[i], 1e-12)
            total += u[i]
        H[:, :] = 0.0
        rhs[:, 0] = 0.0
        for i in range(c):
            u[i] /= total
            n = max(normals[i], floor)
            w = u[i] / (n * n)
            for a in range(2):
                row = 3 * i + a
                for j in range(r):
                    rhs[j, 0] -= w * C[row, j] * d[row]
                    for k in range(r):
                        H[j, k] += w * C[row, j] * C[row, k]
        # In a four-foot support the tangential rows leave one direction free (squeezing along the normals): the
        # least-norm solution, by a ridge far below H's scale, as numpy.linalg.lstsq would give.
        ridge = 0.0
        for j in range(r):
            ridge += H[j, j]
        for j in range(r):
            H[j, j] += RIDGE * ridge / r
        L, ok = cholesky_lower(H)
        if not ok:
            break
        cholesky_solve_in_place(L, rhs)
        for j in range(r):
            tau[j] = rhs[j, 0]
    return best, best_ratio
