"""The initial configuration of a scenario: base pose from the scenario, legs by inverse kinematics
so that every foot rests on the terrain."""

import dataclasses as dc

import numpy as np
from pydrake.math import RigidTransform, RollPitchYaw

from hosc.model.leg_kinematics import leg_inverse_kinematics
from hosc.model.naming import LEGS, NUM_POSITIONS, Positions, is_front, is_left, leg_joint_names
from hosc.model.starleth import FOOT_RADIUS
from hosc.model.terrain import Terrain
from hosc.validation import check_range


@dc.dataclass
class InitialStateConfig:
    # Base position in the horizontal plane [m].
    base_xy: list[float] = dc.field(default_factory=lambda: [0.0, 0.0])
    # Height of the base origin above the mean foot contact point [m].
    base_height: float = 0.345
    # Base roll, pitch, yaw [deg].
    base_rpy_deg: list[float] = dc.field(default_factory=lambda: [0.0, 0.0, 0.0])
    # Distance between front and hind feet [m], and between left and right feet [m].
    stance_length: float = 0.50
    stance_width: float = 0.37

    def validate(self, prefix: str = "initial_state") -> None:
        if len(self.base_xy) != 2:
            raise ValueError(f"{prefix}.base_xy={self.base_xy!r} must have 2 entries")
        if len(self.base_rpy_deg) != 3:
            raise ValueError(f"{prefix}.base_rpy_deg={self.base_rpy_deg!r} must have 3 entries")
        check_range(f"{prefix}.base_height", self.base_height, 0.15, 0.41)
        check_range(f"{prefix}.stance_length", self.stance_length, 0.2, 0.9)
        check_range(f"{prefix}.stance_width", self.stance_width, 0.2, 0.6)


def MakeInitialPositions(config: InitialStateConfig, terrain: Terrain) -> np.ndarray:
    """q (19) with the base at config's pose and all four feet touching the terrain."""
    yaw = np.deg2rad(config.base_rpy_deg[2])
    R_yaw = RollPitchYaw(0.0, 0.0, yaw).ToRotationMatrix()
    base_xy = np.array(config.base_xy, dtype=float)
    centres, contacts = {}, []
    for leg in LEGS:
        offset = np.array(
            [
                config.stance_length / 2 * (1 if is_front(leg) else -1),
                config.stance_width / 2 * (1 if is_left(leg) else -1),
                0.0,
            ]
        )
        xy = base_xy + (R_yaw @ offset)[:2]
        centre, contact, _ = terrain.sphere_resting_point(xy[0], xy[1], FOOT_RADIUS)
        centres[leg] = centre
        contacts.append(contact)
    base_z = np.mean([c[2] for c in contacts]) + config.base_height
    return StancePositions(
        np.array([*base_xy, base_z]), np.array([centres[leg] for leg in LEGS]), np.deg2rad(config.base_rpy_deg)
    )


def StancePositions(base_position: np.ndarray, foot_centres: np.ndarray, base_rpy=(0.0, 0.0, 0.0)) -> np.ndarray:
    """q (19) with the base at base_position (and roll, pitch, yaw base_rpy [rad]) and each foot centre of
    LEGS at the given world point (4 x 3), by the closed-form leg inverse kinematics."""
    X_WB = RigidTransform(RollPitchYaw(np.asarray(base_rpy, dtype=float)), np.asarray(base_position, dtype=float))
    q = Positions(np.zeros(NUM_POSITIONS))
    quaternion = X_WB.rotation().ToQuaternion()
    q.qw, q.qx, q.qy, q.qz = quaternion.w(), quaternion.x(), quaternion.y(), quaternion.z()
    q.x, q.y, q.z = X_WB.translation()
    X_BW = X_WB.inverse()
    for leg, centre in zip(LEGS, np.asarray(foot_centres, dtype=float).reshape(len(LEGS), 3), strict=True):
        for name, angle in zip(leg_joint_names(leg), leg_inverse_kinematics(leg, X_BW @ centre), strict=True):
            setattr(q, name, angle)
    return q[:]
