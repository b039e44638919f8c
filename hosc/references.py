"""Layouts of the reference and support signals between the planners and the controller.

support_state (4): 1.0 for each leg of LEGS whose foot is in support, 0.0 for a swing leg.
base_references (19): position p_WB, velocity, acceleration of the base origin (world), the desired
    orientation as a unit quaternion (w, x, y, z), angular velocity and angular acceleration (world).
swing_foot_references (36): per leg in LEGS order, foot position, velocity and acceleration (world).
"""

import numpy as np
from pydrake.common.containers import namedview

from hosc.naming import LEGS

BaseReference = namedview(
    "BaseReference",
    [
        "x",
        "y",
        "z",
        "vx",
        "vy",
        "vz",
        "ax",
        "ay",
        "az",
        "qw",
        "qx",
        "qy",
        "qz",
        "wx",
        "wy",
        "wz",
        "alphax",
        "alphay",
        "alphaz",
    ],
)
BASE_REFERENCE_SIZE = 19
SUPPORT_STATE_SIZE = len(LEGS)
SWING_FOOT_REFERENCE_SIZE = 9 * len(LEGS)


def base_reference(
    position,
    velocity=None,
    acceleration=None,
    quaternion_wxyz=(1.0, 0.0, 0.0, 0.0),
    angular_velocity=None,
    angular_acceleration=None,
) -> np.ndarray:
    zero = np.zeros(3)
    return np.concatenate(
        [
            position,
            zero if velocity is None else velocity,
            zero if acceleration is None else acceleration,
            quaternion_wxyz,
            zero if angular_velocity is None else angular_velocity,
            zero if angular_acceleration is None else angular_acceleration,
        ]
    )


def split_base_reference(reference: np.ndarray):
    """(position, velocity, acceleration, quaternion wxyz, angular velocity, angular acceleration)."""
    r = np.asarray(reference)
    return r[0:3], r[3:6], r[6:9], r[9:13], r[13:16], r[16:19]


def foot_reference_slices(leg_index: int) -> tuple[slice, slice, slice]:
    base = 9 * leg_index
    return slice(base, base + 3), slice(base + 3, base + 6), slice(base + 6, base + 9)
