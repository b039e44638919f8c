"""The controller's own model of StarlETH: kinematics and the terms of the equation of motion.

A separate MultibodyPlant (no SceneGraph) of the same robot file, so the controller never touches the
simulator's context and can carry a deliberate model mismatch. All quantities are with respect to the
generalized velocities v (Drake's quaternion floating base, world-frame base twist), not q-dot.

Sign convention, as in the paper's equation of motion (Hutter 2012, Eq. 1):

    M(q) v_dot + b(q, v) + g(q) + J_s^T F_s = S^T tau

with b the Coriolis and centrifugal term (Drake's CalcBiasTerm), g = -tau_g the gravity term (Drake's
CalcGravityGeneralizedForces returns tau_g on the right-hand side), and F_s the force the stance feet
exert on the ground (the negative of the ground reaction force on the robot).
"""

import math

import numpy as np
from pydrake.math import RigidTransform
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import JacobianWrtVariable, SpatialInertia

from hosc.model.naming import BASE_BODY, FEET, JOINTS, NUM_JOINTS, NUM_VELOCITIES
from hosc.model.starleth import AddStarleth

_V = JacobianWrtVariable.kV


class RobotModel:
    """Kinematics and dynamics of StarlETH for the controller.

    Args:
        mass_scale: the main body's mass (and rotational inertia) relative to the robot file's value;
            1.0 reproduces the simulated robot exactly.
    """

    def __init__(self, *, mass_scale: float = 1.0):
        if not 0.5 <= mass_scale <= 2.0:
            raise ValueError(f"mass_scale={mass_scale!r} is out of range; allowed: 0.5 <= mass_scale <= 2.0")
        self.plant = MultibodyPlant(time_step=0.0)
        self.model_instance = AddStarleth(self.plant)
        self.plant.Finalize()
        self.context = self.plant.CreateDefaultContext()
        self.base = self.plant.GetBodyByName(BASE_BODY)
        self.world_frame = self.plant.world_frame()
        self.base_frame = self.base.body_frame()
        self.foot_frames = {foot: self.plant.GetFrameByName(foot) for foot in FEET}
        if mass_scale != 1.0:
            inertia = self.base.default_spatial_inertia()
            scaled = SpatialInertia(
                mass=inertia.get_mass() * mass_scale,
                p_PScm_E=inertia.get_com(),
                G_SP_E=inertia.get_unit_inertia(),
            )
            self.base.SetSpatialInertiaInBodyFrame(self.context, scaled)
        self.nq = self.plant.num_positions()
        self.nv = self.plant.num_velocities()
        # S = [0 I] selects the actuated joints from v (Eq. 1); Drake's actuation matrix is S^T.
        self.S = self.plant.MakeActuationMatrix().T.copy()
        joints = [self.plant.GetJointByName(name) for name in JOINTS]
        self.joint_position_lower = np.array([j.position_lower_limits()[0] for j in joints])
        self.joint_position_upper = np.array([j.position_upper_limits()[0] for j in joints])
        self.joint_velocity_limit = np.array([j.velocity_upper_limits()[0] for j in joints])
        self.effort_limit = np.array(
            [self.plant.get_joint_actuator(index).effort_limit() for index in self.plant.GetJointActuatorIndices()]
        )
        assert self.S.shape == (NUM_JOINTS, NUM_VELOCITIES)
        self._J_base_orientation = np.eye(3, self.nv)
        self._J_base_position = np.eye(3, self.nv, 3)
        self._J_base_orientation.flags.writeable = False
        self._J_base_position.flags.writeable = False
        self._q = self.plant.GetPositions(self.context)
        self._v = self.plant.GetVelocities(self.context)

    def total_mass(self) -> float:
        return self.plant.CalcTotalMass(self.context)

    def SetState(self, q: np.ndarray, v: np.ndarray) -> None:
        """Sets the configuration; the quaternion is normalized (SetPositions does not)."""
        q = np.array(q, dtype=float)
        w, x, y, z = q[:4].tolist()
        q[:4] /= math.sqrt(w * w + x * x + y * y + z * z)
        v = np.array(v, dtype=float)
        self.plant.SetPositionsAndVelocities(self.context, np.concatenate([q, v]))
        self._q, self._v = q, v

    def q(self) -> np.ndarray:
        return self._q.copy()

    def v(self) -> np.ndarray:
        return self._v.copy()

    # Terms of Eq. (1).
    def CalcMassMatrix(self) -> np.ndarray:
        """M (nv x nv)."""
        return self.plant.CalcMassMatrix(self.context)

    def CalcCoriolisTerm(self) -> np.ndarray:
        """b: Coriolis and centrifugal generalized forces (nv)."""
        return self.plant.CalcBiasTerm(self.context)

    def CalcGravityTerm(self) -> np.ndarray:
        """g = -tau_g: the gravity term on the left-hand side of Eq. (1) (nv)."""
        return -self.plant.CalcGravityGeneralizedForces(self.context)

    # Feet and support.
    def CalcFootPosition(self, foot: str) -> np.ndarray:
        return self.plant.CalcPointsPositions(
            self.context, self.foot_frames[foot], np.zeros(3), self.world_frame
        ).ravel()

    def CalcFootPositions(self, feet=FEET) -> np.ndarray:
        """Foot points in world, one row per foot (len(feet) x 3)."""
        return np.array([self.CalcFootPosition(foot) for foot in feet]).reshape(-1, 3)

    def CalcFootJacobian(self, foot: str) -> np.ndarray:
        """J of the foot point's world velocity with respect to v (3 x nv)."""
        return self.plant.CalcJacobianTranslationalVelocity(
            self.context,
            _V,
            self.foot_frames[foot],
            np.zeros(3),
            self.world_frame,
            self.world_frame,
        )

    def CalcFootJdotV(self, foot: str) -> np.ndarray:
        """J_dot v of the foot point (3)."""
        return self.plant.CalcBiasTranslationalAcceleration(
            self.context,
            _V,
            self.foot_frames[foot],
            np.zeros(3),
            self.world_frame,
            self.world_frame,
        ).ravel()

    def CalcSupportJacobian(self, feet) -> np.ndarray:
        """J_s: the stacked foot Jacobians of the support feet (3c x nv), Eq. (2)."""
        if len(feet) == 0:
            return np.zeros((0, self.nv))
        return np.vstack([self.CalcFootJacobian(foot) for foot in feet])

    def CalcSupportJdotV(self, feet) -> np.ndarray:
        """J_s_dot v of the support feet (3c), Eq. (2)."""
        if len(feet) == 0:
            return np.zeros(0)
        return np.concatenate([self.CalcFootJdotV(foot) for foot in feet])

    # Base. Drake's quaternion floating joint has v = [w_WB; v_WB; joint rates] with the base twist in world,
    # so the base origin's Jacobians are constant selections and their J_dot v vanish (checked against
    # finite differences in the tests); no kinematics call is needed.
    def CalcBasePose(self) -> RigidTransform:
        """X_WB."""
        return self.plant.EvalBodyPoseInWorld(self.context, self.base)

    def BasePosition(self) -> np.ndarray:
        """p_WB from the state (no kinematics)."""
        return self._q[4:7].copy()

    def BaseQuaternion(self) -> np.ndarray:
        """The base orientation as a unit quaternion (w, x, y, z), from the state."""
        return self._q[0:4].copy()

    def CalcBasePositionJacobian(self) -> np.ndarray:
        """J of the base origin's world velocity (3 x nv): [0 I 0]."""
        return self._J_base_position

    def CalcBasePositionJdotV(self) -> np.ndarray:
        return np.zeros(3)

    def CalcBaseOrientationJacobian(self) -> np.ndarray:
        """J of the base's world angular velocity (3 x nv): [I 0 0]."""
        return self._J_base_orientation

    def CalcBaseOrientationJdotV(self) -> np.ndarray:
        return np.zeros(3)

    # Centre of mass.
    def CalcCenterOfMass(self) -> np.ndarray:
        return self.plant.CalcCenterOfMassPositionInWorld(self.context)

    def CalcCenterOfMassJacobian(self) -> np.ndarray:
        return self.plant.CalcJacobianCenterOfMassTranslationalVelocity(
            self.context, _V, self.world_frame, self.world_frame
        )

    def CalcCenterOfMassJdotV(self) -> np.ndarray:
        return self.plant.CalcBiasCenterOfMassTranslationalAcceleration(
            self.context, _V, self.world_frame, self.world_frame
        )
