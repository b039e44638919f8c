"""The one robot vocabulary of hosc: legs, joints, feet and the generalized coordinates.

Legs are LF, RF, LH, RH (left/right, front/hind); each has the joints HAA (hip abduction/adduction),
HFE (hip flexion/extension) and KFE (knee flexion/extension), and one point foot `{leg}_FOOT`.
Drake's quaternion floating base orders q = [qw qx qy qz x y z, joints] (19) and
v = [wx wy wz vx vy vz, joints] (18), with the base twist in the world frame.
"""

from pydrake.common.containers import namedview

LEGS = ("LF", "RF", "LH", "RH")
JOINT_TYPES = ("HAA", "HFE", "KFE")
JOINTS = tuple(f"{leg}_{joint}" for leg in LEGS for joint in JOINT_TYPES)
FEET = tuple(f"{leg}_FOOT" for leg in LEGS)

NUM_LEGS = len(LEGS)
NUM_JOINTS = len(JOINTS)
NUM_BASE_POSITIONS = 7
NUM_BASE_VELOCITIES = 6
NUM_POSITIONS = NUM_BASE_POSITIONS + NUM_JOINTS
NUM_VELOCITIES = NUM_BASE_VELOCITIES + NUM_JOINTS

BASE_BODY = "base"

Positions = namedview("Positions", ["qw", "qx", "qy", "qz", "x", "y", "z", *JOINTS])
Velocities = namedview("Velocities", ["wx", "wy", "wz", "vx", "vy", "vz", *JOINTS])
Joints = namedview("Joints", list(JOINTS))


def leg_joint_names(leg: str) -> tuple[str, str, str]:
    """The three joint names of one leg, hip first."""
    check_leg(leg)
    return tuple(f"{leg}_{joint}" for joint in JOINT_TYPES)


def leg_joint_indices(leg: str) -> list[int]:
    """Indices of a leg's joints within the 12 joints (the order of tau and of JOINTS)."""
    return [JOINTS.index(name) for name in leg_joint_names(leg)]


def check_leg(leg: str, field: str = "leg") -> str:
    """Returns leg if it names a leg, else raises ValueError naming the field."""
    if leg not in LEGS:
        raise ValueError(f"{field}={leg!r} is not a leg; allowed: {', '.join(LEGS)}")
    return leg


def is_front(leg: str) -> bool:
    return check_leg(leg)[1] == "F"


def is_left(leg: str) -> bool:
    return check_leg(leg)[0] == "L"
