"""Closed-form leg kinematics of StarlETH: foot position from joint angles and back.

Each leg is HAA about the body x axis, then HFE and KFE about the rotated y axis, with a thigh of length
l_1 and a shank of length l_2 (Hutter 2012, Sec. II: 200 mm segments). Front knees bend backwards and
hind knees forwards (the X configuration), which selects the inverse-kinematics branch.
"""

import numpy as np

from hosc.model.naming import check_leg, is_front, is_left

THIGH_LENGTH = 0.20  # l_1 [m]
SHANK_LENGTH = 0.20  # l_2 [m]
HIP_X = 0.25  # [m] HAA joint position in the base frame, x forward
HIP_Y = 0.185  # [m] and y left


def hip_position_in_base(leg: str) -> np.ndarray:
    check_leg(leg)
    return np.array([HIP_X if is_front(leg) else -HIP_X, HIP_Y if is_left(leg) else -HIP_Y, 0.0])


def foot_position_in_base(leg: str, q_leg) -> np.ndarray:
    """Foot point in the base frame for the leg's joint angles (HAA, HFE, KFE)."""
    haa, hfe, kfe = q_leg
    x = -THIGH_LENGTH * np.sin(hfe) - SHANK_LENGTH * np.sin(hfe + kfe)
    z_plane = -THIGH_LENGTH * np.cos(hfe) - SHANK_LENGTH * np.cos(hfe + kfe)
    return hip_position_in_base(leg) + np.array([x, -np.sin(haa) * z_plane, np.cos(haa) * z_plane])


def leg_inverse_kinematics(leg: str, p_BF: np.ndarray) -> np.ndarray:
    """Joint angles (HAA, HFE, KFE) that put the foot at p_BF (base frame).

    Of the solutions, this is the one with the foot below the hip (|HAA| < pi/2) and the knee bent
    the X-configuration way. Raises ValueError when the point is out of the leg's reach.
    """
    p = np.asarray(p_BF, dtype=float) - hip_position_in_base(leg)
    # HAA turns the leg's sagittal plane onto the point: R_x(haa)^T p has no y component.
    haa = np.arctan2(p[1], -p[2])
    depth = np.hypot(p[1], p[2])
    reach = np.hypot(p[0], depth)
    cos_knee = (reach**2 - THIGH_LENGTH**2 - SHANK_LENGTH**2) / (2 * THIGH_LENGTH * SHANK_LENGTH)
    if not -1.0 <= cos_knee <= 1.0:
        raise ValueError(
            f"foot target of {leg} at distance {reach:.3f} m from the hip is out of reach; "
            f"allowed: {abs(THIGH_LENGTH - SHANK_LENGTH):.3f} to {THIGH_LENGTH + SHANK_LENGTH:.3f} m"
        )
    kfe = np.arccos(cos_knee) * (1.0 if is_front(leg) else -1.0)
    # Angles of the foot vector measured from straight down, positive towards -x: HFE adds to it.
    angle_target = np.arctan2(-p[0], depth)
    angle_leg = np.arctan2(SHANK_LENGTH * np.sin(kfe), THIGH_LENGTH + SHANK_LENGTH * np.cos(kfe))
    hfe = angle_target - angle_leg
    return np.array([haa, hfe, kfe])


_HIP_SIGNS = np.array(
    [[1.0 if is_front(leg) else -1.0, 1.0 if is_left(leg) else -1.0] for leg in ("LF", "RF", "LH", "RH")]
)


def feet_positions_and_jacobians_in_base(q_joints) -> tuple[np.ndarray, np.ndarray]:
    """All four feet at once (LEGS order): positions p_BF (4, 3) and Jacobians d p_BF / d q_leg (4, 3, 3).

    The same closed form as foot_position_in_base, vectorized over the legs for the state estimator's
    400 Hz kinematic update (Bloesch 2012: the leg kinematics measurement and its noise J R_alpha J^T).
    """
    q = np.asarray(q_joints, dtype=float).reshape(4, 3)
    haa, hfe, kfe = q[:, 0], q[:, 1], q[:, 2]
    s_h, c_h = np.sin(hfe), np.cos(hfe)
    s_hk, c_hk = np.sin(hfe + kfe), np.cos(hfe + kfe)
    s_a, c_a = np.sin(haa), np.cos(haa)
    x = -THIGH_LENGTH * s_h - SHANK_LENGTH * s_hk
    z_plane = -THIGH_LENGTH * c_h - SHANK_LENGTH * c_hk
    positions = np.empty((4, 3))
    positions[:, 0] = HIP_X * _HIP_SIGNS[:, 0] + x
    positions[:, 1] = HIP_Y * _HIP_SIGNS[:, 1] - s_a * z_plane
    positions[:, 2] = c_a * z_plane
    # d x / d hfe = z_plane, d z_plane / d hfe = -x; the knee terms are the shank's alone.
    shank_x = -SHANK_LENGTH * c_hk
    shank_z = SHANK_LENGTH * s_hk
    jacobians = np.zeros((4, 3, 3))
    jacobians[:, 0, 1] = z_plane
    jacobians[:, 0, 2] = shank_x
    jacobians[:, 1, 0] = -c_a * z_plane
    jacobians[:, 1, 1] = s_a * x
    jacobians[:, 1, 2] = -s_a * shank_z
    jacobians[:, 2, 0] = -s_a * z_plane
    jacobians[:, 2, 1] = -c_a * x
    jacobians[:, 2, 2] = c_a * shank_z
    return positions, jacobians
