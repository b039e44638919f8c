"""Joint-space PD with support-consistent gravity compensation: the baseline stand controller."""

import time

import numpy as np
from pydrake.common.containers import namedview
from pydrake.systems.framework import LeafSystem

from hosc.model.naming import FEET, NUM_JOINTS, NUM_POSITIONS, NUM_VELOCITIES
from hosc.model.robot_model import RobotModel


def CalcStaticSupportTorques(model: RobotModel, feet=FEET) -> tuple[np.ndarray, np.ndarray]:
    """Joint torques that hold the robot still on the given feet, with minimum-norm foot forces.

    With v_dot = 0 and v = 0, Eq. (1) reads g + J_s^T F_s = S^T tau. Its six base rows fix F_s up to
    the internal forces; the minimum-norm F_s (the flat-ground choice of Eq. 26) then gives
    tau = S (g + J_s^T F_s). Returns (tau, F_s), F_s being the forces the feet exert on the ground.
    """
    g = model.CalcGravityTerm()
    J_s = model.CalcSupportJacobian(feet)
    F_s = np.linalg.lstsq(J_s[:, :6].T, -g[:6], rcond=None)[0]
    tau = model.S @ (g + J_s.T @ F_s)
    return tau, F_s


class JointPdController(LeafSystem):
    """Holds a joint configuration with a PD law plus gravity compensation on all four feet.

    .. pydrake_system::

        name: JointPdController
        input_ports:
        - state
        output_ports:
        - tau_desired
        - diagnostics

    tau = k_p (q_des - q) - k_d q_dot + tau_g, where tau_g carries the robot's weight through the four
    feet (CalcStaticSupportTorques). The output is held from the last update (a one-sample delay, as on
    the robot). It is the baseline against which the hybrid operational space controller is compared.
    `diagnostics` holds the last update's wall time [us] (`tick_us`, as in the other controller's).
    """

    Diagnostics = namedview("JointPdDiagnostics", ["tick_us"])

    def __init__(self, *, model: RobotModel, q_desired: np.ndarray, kp: float, kd: float, period: float):
        super().__init__()
        if kp < 0:
            raise ValueError(f"kp={kp!r} is out of range; allowed: kp >= 0")
        if kd < 0:
            raise ValueError(f"kd={kd!r} is out of range; allowed: kd >= 0")
        if period <= 0:
            raise ValueError(f"period={period!r} is out of range; allowed: period > 0")
        q_desired = np.asarray(q_desired, dtype=float)
        if q_desired.shape != (NUM_JOINTS,):
            raise ValueError(f"q_desired has shape {q_desired.shape}; expected ({NUM_JOINTS},)")
        self._model = model
        self._q_desired = q_desired
        self._kp = kp
        self._kd = kd
        self._state = self.DeclareVectorInputPort("state", NUM_POSITIONS + NUM_VELOCITIES)
        self._tau_index = self.DeclareDiscreteState(NUM_JOINTS)
        self._diagnostics_index = self.DeclareDiscreteState(len(self.Diagnostics._fields))
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._Update)
        self.DeclareStateOutputPort("tau_desired", self._tau_index)
        self.DeclareStateOutputPort("diagnostics", self._diagnostics_index)

    def CalcTorques(self, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        """One controller tick without the framework."""
        self._model.SetState(q, v)
        tau_g, _ = CalcStaticSupportTorques(self._model)
        tau = self._kp * (self._q_desired - q[7:]) - self._kd * v[6:] + tau_g
        limit = self._model.effort_limit
        return np.clip(tau, -limit, limit)

    def _Update(self, context, discrete_state):
        start = time.perf_counter()
        x = self._state.Eval(context)
        discrete_state.get_mutable_vector(self._tau_index).set_value(
            self.CalcTorques(x[:NUM_POSITIONS], x[NUM_POSITIONS:])
        )
        discrete_state.get_mutable_vector(self._diagnostics_index).set_value([(time.perf_counter() - start) * 1e6])
