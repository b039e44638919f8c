"""Layouts of the reference and support signals between the planners and the controller.

support_state (4): 1.0 for each leg of LEGS whose foot is in support, 0.0 for a swing leg.
base_references (19): position p_WB, velocity, acceleration of the base origin (world), the desired
    orientation as a unit quaternion (w, x, y, z), angular velocity and angular acceleration (world).
swing_foot_references (36): per leg in LEGS order, foot position, velocity and acceleration (world).
load_transition (9): the base way-points r_0, r_1 (world) of the current shift between supports, the legs that
    landed just before it and those that lift right after it, each set as a bitmask (bit i for leg i of LEGS, 0 for
    none; legs_mask), and the shift's elapsed fraction of time. All zero outside shifts. The controller blends the
    contact forces over it (Eq. 33), by the base's projected progress from r_0 to r_1, or by the elapsed time where
    r_0 and r_1 are (nearly) the same point (a shift of a few millimetres, or gait.base_motion: continuous, whose
    base does not shift along that line).
"""

import numpy as np
from pydrake.common.containers import namedview

from hosc.model.naming import LEGS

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
    # Written into one array rather than concatenated: the planners call this every controller tick.
    reference = np.zeros(BASE_REFERENCE_SIZE)
    reference[0:3] = position
    if velocity is not None:
        reference[3:6] = velocity
    if acceleration is not None:
        reference[6:9] = acceleration
    reference[9:13] = quaternion_wxyz
    if angular_velocity is not None:
        reference[13:16] = angular_velocity
    if angular_acceleration is not None:
        reference[16:19] = angular_acceleration
    return reference


def split_base_reference(reference: np.ndarray):
    """(position, velocity, acceleration, quaternion wxyz, angular velocity, angular acceleration)."""
    r = np.asarray(reference)
    return r[0:3], r[3:6], r[6:9], r[9:13], r[13:16], r[16:19]


def foot_reference_slices(leg_index: int) -> tuple[slice, slice, slice]:
    base = 9 * leg_index
    return slice(base, base + 3), slice(base + 3, base + 6), slice(base + 6, base + 9)


LOAD_TRANSITION_SIZE = 9


def legs_mask(legs) -> float:
    """The bitmask (as load_transition holds it) of a set of leg indices into LEGS."""
    mask = 0
    for leg in legs:
        mask |= 1 << int(leg)
    return float(mask)


def mask_legs(mask: float) -> tuple[int, ...]:
    """The leg indices into LEGS of a bitmask of legs_mask, in order."""
    bits = int(mask)
    return tuple(i for i in range(len(LEGS)) if (bits >> i) & 1)


def load_transition(r_0=None, r_1=None, landed_legs=(), next_legs=(), time_fraction: float = 0.0) -> np.ndarray:
    """The load_transition vector of a shift: its way-points, the legs (indices into LEGS) that landed before it
    and those that lift after it, and its elapsed fraction of time."""
    transition = np.zeros(LOAD_TRANSITION_SIZE)
    if r_0 is not None:
        transition[0:3] = r_0
    if r_1 is not None:
        transition[3:6] = r_1
    transition[6] = legs_mask(landed_legs)
    transition[7] = legs_mask(next_legs)
    transition[8] = float(time_fraction)
    return transition
