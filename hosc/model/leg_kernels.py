"""The closed-form leg kinematics of hosc.model.leg_kinematics as compiled code (numba), shared by the compiled
controller tick (hosc.control.kernels) and the compiled estimator (hosc.estimation.ekf_kernels)."""

import math

import numpy as np
from numba import njit

from hosc.model.leg_kinematics import HIP_X, HIP_Y, SHANK_LENGTH, THIGH_LENGTH

HIP_SIGN_X = np.array([1.0, 1.0, -1.0, -1.0])  # LF, RF, LH, RH
HIP_SIGN_Y = np.array([1.0, -1.0, 1.0, -1.0])


@njit(cache=True)
def leg_in_base_into(i, haa, hfe, kfe, p_B, J_leg):
    """Leg i's foot position in the base frame into p_B (3) and its Jacobian with respect to the leg's joints into
    J_leg (3, 3); returns the terms a caller differentiates further: (x, zp, sx, sz, s_a, c_a, s_hk, c_hk), with x and
    zp the foot in the leg's plane and sx, sz their derivatives with respect to the knee."""
    l1, l2 = THIGH_LENGTH, SHANK_LENGTH
    s_h, c_h = math.sin(hfe), math.cos(hfe)
    s_hk, c_hk = math.sin(hfe + kfe), math.cos(hfe + kfe)
    s_a, c_a = math.sin(haa), math.cos(haa)
    x = -l1 * s_h - l2 * s_hk
    zp = -l1 * c_h - l2 * c_hk  # the foot's height in the leg's plane
    p_B[0] = HIP_X * HIP_SIGN_X[i] + x
    p_B[1] = HIP_Y * HIP_SIGN_Y[i] - s_a * zp
    p_B[2] = c_a * zp
    # d x / d hfe = zp, d zp / d hfe = -x; the knee's terms are the shank's alone.
    sx = -l2 * c_hk  # d x / d kfe
    sz = l2 * s_hk  # d zp / d kfe
    J_leg[0, 0] = 0.0
    J_leg[0, 1] = zp
    J_leg[0, 2] = sx
    J_leg[1, 0] = -c_a * zp
    J_leg[1, 1] = s_a * x
    J_leg[1, 2] = -s_a * sz
    J_leg[2, 0] = -s_a * zp
    J_leg[2, 1] = -c_a * x
    J_leg[2, 2] = c_a * sz
    return x, zp, sx, sz, s_a, c_a, s_hk, c_hk
