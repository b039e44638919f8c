"""The arithmetic of one level of the contact-constrained hierarchy (hosc.control.hqp.Hierarchy) compiled
(numba, cached on disk), for the compiled tick: at the hierarchy's sizes (at most 30 variables and 60 limits) a
level is a few microseconds of arithmetic and the numpy step's time goes to per-call overhead (about 20 calls a
level). hosc.control.hqp.LevelStep is the same step in numpy; tests compare the two."""

import math

from numba import njit

from hosc.compiled_linalg import pinv_and_null_space


@njit(cache=True)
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
