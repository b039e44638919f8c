"""Series elastic actuators: one vectorized system for all joints, with the drive's low-level loops.

StarlETH drives every joint through a highly compliant spring (Hutter 2012, Sec. II): the motor and gearbox are a
velocity source behind a spring, so joint torque is controlled through the spring's deflection (about 11 Hz
bandwidth) and fast joint tracking needs a model-based position controller (LQG, about 9 Hz) rather than a PD
producing a torque reference for the torque loop (the cascade of Fig. 2).

Per joint, with gear angle phi_g, joint angle q and spring torque tau_s:

    tau_s = k (phi_g - q) + d (phi_g_dot - q_dot)                         (spring and its damping)
    phi_g_ddot = (u - phi_g_dot) / T_v                                    (the drive's velocity loop)
    |u| <= omega_max,   |J_g phi_g_ddot + b_g phi_g_dot + tau_s| <= tau_max (speed and current limits)

u is the gear-velocity command of the selected mode, updated at the drive rate from quantized encoders:

- ``torque``: deflection control, u = q_dot + K_tau (tau_des - tau_meas) with tau_meas = k (phi_g,meas - q_meas);
- ``position`` (LQG): u = q_dot_des - K (x_hat - x_ref), K from a discrete LQR and x_hat from a steady-state Kalman
  filter on x = [q, q_dot, phi_g, phi_g_dot] with y = [q_meas, phi_g,meas]; x_ref carries the load feedforward
  (phi_g,ref = q_des + tau_ff / k);
- ``cascaded``: tau_ref = K_P (q_des - q) + K_D (q_dot_des - q_dot) + tau_ff into the torque loop (Fig. 2);
- ``freeze``: u = 0, the gear holds its position;
- ``disable``: no motor torque, the gear side moves with the spring only.
"""

import dataclasses as dc
import math

import numpy as np
import scipy.linalg
from pydrake.systems.framework import LeafSystem

from hosc.actuators.sea_kernels import (  # noqa: F401 (the modes and sensors are sea's names too)
    JOINT_MODES,
    MODE_CASCADED,
    MODE_DISABLE,
    MODE_FREEZE,
    MODE_POSITION,
    MODE_TORQUE,
    PARAMETER_NAMES,
    TORQUE_SENSORS,
    DriveDesign,
    drive_step,
    drive_step_into,
)
from hosc.validation import check_range


@dc.dataclass
class SeaParameters:
    """One joint's series elastic actuator (values and sources: models/starleth/README.md)."""

    spring_stiffness: float = 80.0  # k [N m/rad]
    spring_damping: float = 0.3  # d [N m s/rad]
    gear_inertia: float = 0.0128  # J_g, reflected rotor and gearbox inertia at the gear output [kg m^2]
    gear_damping: float = 0.0  # b_g [N m s/rad]
    velocity_loop_time_constant: float = 1.0 / (2.0 * np.pi * 40.0)  # T_v of the drive's velocity loop [s]
    max_gear_speed: float = 12.0  # omega_max [rad/s]
    max_gear_torque: float = 19.0  # tau_max = N k_t I_max eta [N m]
    joint_encoder_resolution: float = 3.8e-4  # [rad] (14-bit absolute)
    gear_encoder_resolution: float = 3.1e-5  # [rad] (motor encoder through the gear)
    torque_gain: float = 0.65  # K_tau [rad/s per N m]: about 11 Hz with the output locked
    # The LQG design model: link inertia and damping seen by the joint [kg m^2], [N m s/rad] ...
    design_link_inertia: float = 0.05
    design_link_damping: float = 0.05
    # ... LQR weights on joint angle and rate (control weight 1) ...
    lqr_position_weight: float = 1e5
    lqr_velocity_weight: float = 30.0
    # ... and Kalman noise: disturbance torque on the link [N m], gear acceleration [rad/s^2].
    disturbance_torque: float = 2.0
    gear_acceleration_noise: float = 50.0
    # The cascaded baseline's PD gains [N m/rad], [N m s/rad] (Fig. 2), tuned to the LQG's 0.1 rad rise time
    # (40 ms on the bench), as the paper compares them.
    cascade_kp: float = 80.0
    cascade_kd: float = 3.0

    def validate(self, name: str = "sea") -> None:
        positive = (
            "spring_stiffness",
            "gear_inertia",
            "velocity_loop_time_constant",
            "max_gear_speed",
            "max_gear_torque",
            "joint_encoder_resolution",
            "gear_encoder_resolution",
            "torque_gain",
            "design_link_inertia",
            "lqr_position_weight",
            "lqr_velocity_weight",
            "disturbance_torque",
            "gear_acceleration_noise",
        )
        for field in positive:
            check_range(f"{name}.{field}", getattr(self, field), 0.0, math.inf, low_open=True, high_open=True)
        for field in ("spring_damping", "gear_damping", "design_link_damping", "cascade_kp", "cascade_kd"):
            check_range(f"{name}.{field}", getattr(self, field), 0.0, math.inf, high_open=True)


def _sea(link_inertia: float) -> SeaParameters:
    return SeaParameters(design_link_inertia=link_inertia)


@dc.dataclass
class SeaConfig:
    # The drive loop period [s] (1 kHz); a multiple of plant_config.time_step.
    period: float = 0.001
    # Actuator parameters per joint type. The LQG design inertia is the joint's diagonal entry of the mass
    # matrix in the nominal stance (HAA 0.0225, HFE 0.0224, KFE 0.0033 kg m^2).
    HAA: SeaParameters = dc.field(default_factory=lambda: _sea(0.0225))
    HFE: SeaParameters = dc.field(default_factory=lambda: _sea(0.0224))
    KFE: SeaParameters = dc.field(default_factory=lambda: _sea(0.0033))
    # What the drives report as their torque measurement (`controller` input `tau_measured`): `deflection`, the
    # spring's torque k (phi_g - q) from the two quantized encoders at the drive's sample (a real series elastic
    # actuator). For experiments, with `hardware: sim` only: `spring_and_damper`, the spring's and its damper's
    # torque at the sample, exact; `applied`, the torque the spring and damper apply until the next drive step (an
    # ideal sensor one drive period ahead). The drive's own torque loop always runs on the deflection.
    torque_sensor: str = "deflection"

    def validate(self, prefix: str = "sea") -> None:
        check_range(f"{prefix}.period", self.period, 0.0, 0.01, low_open=True)
        if self.torque_sensor not in TORQUE_SENSORS:
            raise ValueError(
                f"{prefix}.torque_sensor={self.torque_sensor!r} is not allowed; allowed: {', '.join(TORQUE_SENSORS)}"
            )
        for joint_type in ("HAA", "HFE", "KFE"):
            getattr(self, joint_type).validate(f"{prefix}.{joint_type}")


def DesignModel(p: SeaParameters, period: float):
    """The discrete (ZOH) bench model x+ = A x + B u, y = C x with x = [q, q_dot, phi_g, phi_g_dot]."""
    k, d, J_l, b_l, T_v = (
        p.spring_stiffness,
        p.spring_damping,
        p.design_link_inertia,
        p.design_link_damping,
        p.velocity_loop_time_constant,
    )
    A = np.array(
        [
            [0.0, 1.0, 0.0, 0.0],
            [-k / J_l, -(b_l + d) / J_l, k / J_l, d / J_l],
            [0.0, 0.0, 0.0, 1.0],
            [0.0, 0.0, 0.0, -1.0 / T_v],
        ]
    )
    B = np.array([[0.0], [0.0], [0.0], [1.0 / T_v]])
    # Exact zero-order-hold discretization through the exponential of the augmented matrix.
    augmented = np.zeros((5, 5))
    augmented[:4, :4], augmented[:4, 4:] = A * period, B * period
    E = scipy.linalg.expm(augmented)
    C = np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0]])
    return E[:4, :4], E[:4, 4:], C


def DesignLqg(p: SeaParameters, period: float):
    """(K, L): the discrete LQR gain (1 x 4) and the steady-state Kalman gain (4 x 2) of the bench model."""
    A, B, C = DesignModel(p, period)
    Q = np.diag([p.lqr_position_weight, p.lqr_velocity_weight, 0.0, 0.0])
    R = np.array([[1.0]])
    X = scipy.linalg.solve_discrete_are(A, B, Q, R)
    K = np.linalg.solve(R + B.T @ X @ B, B.T @ X @ A)
    # Process noise: a disturbance torque on the link and noise on the gear acceleration, over one period.
    G = np.array([[0.0, 0.0], [1.0 / p.design_link_inertia, 0.0], [0.0, 0.0], [0.0, 1.0]]) * period
    W = G @ np.diag([p.disturbance_torque**2, p.gear_acceleration_noise**2]) @ G.T + 1e-12 * np.eye(4)
    # Measurement noise: the encoders' quantization (uniform: variance resolution^2 / 12), inflated by 10.
    V = np.diag([p.joint_encoder_resolution**2, p.gear_encoder_resolution**2]) / 12.0 * 10.0
    P = scipy.linalg.solve_discrete_are(A.T, C.T, W, V)
    L = P @ C.T @ np.linalg.inv(C @ P @ C.T + V)
    return K, L


class SeaDriveLoops:
    """The drives' model and low-level loops for n joints, vectorized: one drive-rate step as a pure function.

    SeaActuatorBank runs it as a Drake system wired to the plant; the simulated CAN drive nodes
    (hosc/can/drive_nodes.py) run the same step behind the bus, so both are one model. The gear state is
    [phi_g; phi_g_dot; u; motor torque] (4 n), the estimate x_hat joint by joint [q, q_dot, phi_g, phi_g_dot].
    """

    def __init__(self, parameters: list[SeaParameters], *, period: float = 0.001, torque_sensor: str = "deflection"):
        if not period > 0:
            raise ValueError(f"period={period!r} is out of range; allowed: period > 0")
        if torque_sensor not in TORQUE_SENSORS:
            raise ValueError(f"torque_sensor={torque_sensor!r} is not allowed; allowed: {', '.join(TORQUE_SENSORS)}")
        self.torque_sensor = torque_sensor
        for i, p in enumerate(parameters):
            p.validate(f"parameters[{i}]")
        n = len(parameters)
        self.n = n
        self.period = period
        self.parameters = list(parameters)

        def column(field):
            return np.array([getattr(p, field) for p in parameters], dtype=float)

        self.spring_stiffness = column("spring_stiffness")
        self._k, self._d = self.spring_stiffness, column("spring_damping")
        self._J_g, self._b_g = column("gear_inertia"), column("gear_damping")
        self._T_v, self._omega_max = column("velocity_loop_time_constant"), column("max_gear_speed")
        self._tau_max, self._K_tau = column("max_gear_torque"), column("torque_gain")
        self._res_q, self._res_g = column("joint_encoder_resolution"), column("gear_encoder_resolution")
        self._kp_cascade, self._kd_cascade = column("cascade_kp"), column("cascade_kd")
        # One LQG design per distinct parameter set (HAA, HFE and KFE usually differ).
        self._designs, self._A, self._B, self._K, self._L = {}, [], [], [], []
        for p in parameters:
            key = repr(p)
            if key not in self._designs:
                A, B, C = DesignModel(p, period)
                K, L = DesignLqg(p, period)
                self._designs[key] = (A, B, K, L)
            A, B, K, L = self._designs[key]
            self._A.append(A)
            self._B.append(B[:, 0])
            self._K.append(K[0])
            self._L.append(L)
        # Block-diagonal forms over the joints (state ordered joint by joint), so one update is a few
        # matrix products instead of per-joint loops.
        self._A_blk = scipy.linalg.block_diag(*self._A)
        self._B_blk = scipy.linalg.block_diag(*[b[:, None] for b in self._B])
        self._L_blk = scipy.linalg.block_diag(*self._L)
        self._K_blk = scipy.linalg.block_diag(*[k[None, :] for k in self._K])
        self._measured_rows = np.ravel(np.column_stack([4 * np.arange(n), 4 * np.arange(n) + 2]))
        # The same designs joint by joint, for the compiled step.
        # The same designs and parameters joint by joint, packed for the compiled step.
        designs = np.zeros((n, 4, 8))
        for i in range(n):
            designs[i, :, 0:4] = self._A[i]
            designs[i, :, 4] = self._B[i]
            designs[i, :, 5] = self._K[i]
            designs[i, :, 6:8] = np.asarray(self._L[i]).reshape(4, 2)
        parameters = np.array([getattr(self, f"_{name}") for name in PARAMETER_NAMES])
        self.design = DriveDesign(self.period, TORQUE_SENSORS.index(torque_sensor), parameters, designs)
        self._design_arguments = tuple(self.design)

    def InitialState(self, phi_g: np.ndarray, q: np.ndarray | None = None, tau_preload: np.ndarray | None = None):
        """(gear, x_hat, tau_spring, tau_measured) at rest; with q and a preload, phi_g = q + tau / k."""
        phi_g = np.asarray(phi_g, dtype=float)
        if tau_preload is not None:
            phi_g = phi_g + np.asarray(tau_preload) / self._k
        gear = np.concatenate([phi_g, np.zeros(3 * self.n)])
        q = phi_g if q is None else np.asarray(q, dtype=float)
        estimate = np.column_stack([q, np.zeros(self.n), phi_g, np.zeros(self.n)]).ravel()  # joint by joint
        tau = self._k * (phi_g - q)
        return gear, estimate, tau, tau.copy()

    def DefaultState(self, joints: np.ndarray | None, torques: np.ndarray | None):
        """InitialState(joints, joints, torques), or all zeros without joints: a system's default state."""
        if joints is None:
            return np.zeros(4 * self.n), np.zeros(4 * self.n), np.zeros(self.n), np.zeros(self.n)
        return self.InitialState(joints, joints, torques)

    def MeasureJoints(self, q: np.ndarray) -> np.ndarray:
        """The joint encoders' reading of q (quantized to their resolution)."""
        return np.round(q / self._res_q) * self._res_q

    def Step(self, q, qd, tau_des, q_des, v_des, mode, gear, x_hat):
        """One drive period from the joints' state [q, q_dot] and the commands; mode holds JOINT_MODES indices.

        Returns (gear, x_hat, tau_spring, tau_measured) after the step: the new gear and estimator states, the
        spring torque to hold on the joints until the next step, and the torque sensor's reading: with the default
        torque_sensor (deflection) the spring deflection at the step's start (TORQUE_SENSORS for the others).
        Compiled (hosc.actuators.sea_kernels); StepReference is the same step in numpy.
        """
        as_float = np.asarray
        # Plain tuples in DriveCommand's and DriveDesign's order, as in SeaActuatorBank._Update.
        return drive_step(
            np.concatenate([as_float(q, dtype=float), as_float(qd, dtype=float)]),
            (
                as_float(tau_des, dtype=float),
                as_float(q_des, dtype=float),
                as_float(v_des, dtype=float),
                as_float(mode, dtype=float),
            ),
            as_float(gear, dtype=float),
            as_float(x_hat, dtype=float),
            self._design_arguments,
        )

    def StepReference(self, q, qd, tau_des, q_des, v_des, mode, gear, x_hat):
        """Step in numpy, block-diagonal over the joints: the specification the compiled step is tested against."""
        n, h = self.n, self.period
        phi, phid, u_prev = gear[:n], gear[n : 2 * n], gear[2 * n : 3 * n]

        # Encoders and the spring-deflection torque sensor.
        q_meas = self.MeasureJoints(q)
        phi_meas = np.round(phi / self._res_g) * self._res_g
        tau_meas = self._k * (phi_meas - q_meas)

        # Steady-state Kalman filter on the bench model: predict with the last command, correct.
        x_pred = self._A_blk @ x_hat + self._B_blk @ u_prev
        y = np.empty(2 * n)
        y[0::2], y[1::2] = q_meas, phi_meas
        x_hat = x_pred + self._L_blk @ (y - x_pred[self._measured_rows])

        # The modes' gear-velocity commands.
        u = np.zeros(n)
        torque = mode == MODE_TORQUE
        u[torque] = (qd + self._K_tau * (tau_des - tau_meas))[torque]
        position = mode == MODE_POSITION
        if position.any():
            x_ref = np.empty(4 * n)
            x_ref[0::4], x_ref[1::4], x_ref[2::4], x_ref[3::4] = q_des, v_des, q_des + tau_des / self._k, v_des
            u[position] = (v_des - self._K_blk @ (x_hat - x_ref))[position]
        cascaded = mode == MODE_CASCADED
        if cascaded.any():
            tau_ref = self._kp_cascade * (q_des - q_meas) + self._kd_cascade * (v_des - qd) + tau_des
            u[cascaded] = (qd + self._K_tau * (tau_ref - tau_meas))[cascaded]
        u = np.clip(u, -self._omega_max, self._omega_max)

        # Gear side: the velocity loop, limited by the motor's torque; a disabled drive leaves it to the spring.
        tau_s = self._k * (phi - q) + self._d * (phid - qd)
        acceleration = (u - phid) / self._T_v
        motor_torque = np.clip(self._J_g * acceleration + self._b_g * phid + tau_s, -self._tau_max, self._tau_max)
        disabled = mode == MODE_DISABLE
        motor_torque[disabled] = 0.0
        acceleration = (motor_torque - self._b_g * phid - tau_s) / self._J_g
        phid = phid + h * acceleration
        phi = phi + h * phid
        u[disabled] = phid[disabled]
        tau_spring = self._k * (phi - q) + self._d * (phid - qd)
        if self.torque_sensor == "spring_and_damper":
            tau_meas = self._k * (gear[:n] - q) + self._d * (gear[n : 2 * n] - qd)
        elif self.torque_sensor == "applied":
            tau_meas = tau_spring.copy()
        return np.concatenate([phi, phid, u, motor_torque]), x_hat, tau_spring, tau_meas


class SeaActuatorBank(LeafSystem):
    """All joints' series elastic actuators in one discrete system at the drive rate.

    .. pydrake_system::

        name: SeaActuatorBank
        input_ports:
        - joint_state
        - tau_desired
        - q_desired
        - v_desired
        - joint_mode
        output_ports:
        - tau_spring
        - tau_measured
        - gear_state

    joint_state is [q; q_dot] of the n joints, or with state_layout = (size, q_start, v_start) a vector of that
    size with the joints' angles from q_start on and their rates from v_start on (the plant's state, read without
    a selection system in between). tau_desired is the torque reference (torque mode) or the load
    feedforward (position and cascaded modes), joint_mode one of JOINT_MODES' indices per joint (a float input,
    rounded). tau_spring, the spring torque to apply to the joints, is held between updates; gear_state is
    [phi_g; phi_g_dot; u; motor torque J_g phi_g_ddot + b_g phi_g_dot + tau_s] (4 n). The step is SeaDriveLoops'.

    The default state is at rest: with initial_joints (n) [rad] and initial_torques (n) [N m], the springs hold
    those torques at those joint angles (as SetGearState(context, q, q, tau) would set them).
    """

    def __init__(
        self,
        parameters: list[SeaParameters],
        *,
        period: float = 0.001,
        initial_joints: np.ndarray | None = None,
        initial_torques: np.ndarray | None = None,
        torque_sensor: str = "deflection",
        state_layout: tuple[int, int, int] | None = None,
    ):
        super().__init__()
        self.loops = SeaDriveLoops(parameters, period=period, torque_sensor=torque_sensor)
        n = self.loops.n
        self.n = n
        self.period = period
        self.parameters = list(parameters)
        size, q_start, v_start = (2 * n, 0, n) if state_layout is None else state_layout
        if not (0 <= q_start <= size - n and 0 <= v_start <= size - n and abs(q_start - v_start) >= n):
            raise ValueError(
                f"state_layout={state_layout!r} is out of range; allowed: (size, q_start, v_start) with the {n} "
                "angles and the rates inside size, apart"
            )
        # Where drive_step_into reads each joint's angle and rate.
        self._layout = np.array([q_start + np.arange(n), v_start + np.arange(n)], dtype=np.int64)

        self._joint_state = self.DeclareVectorInputPort("joint_state", size)
        self._tau_desired = self.DeclareVectorInputPort("tau_desired", n)
        self._q_desired = self.DeclareVectorInputPort("q_desired", n)
        self._v_desired = self.DeclareVectorInputPort("v_desired", n)
        self._mode = self.DeclareVectorInputPort("joint_mode", n)
        # Gear state [phi_g; phi_g_dot; last command u; motor torque], estimator state x_hat (4 per joint),
        # and the held outputs.
        gear, estimate, tau_spring, tau_measured = self.loops.DefaultState(initial_joints, initial_torques)
        # The gear and the estimate in one group: each group costs the update two more calls.
        self._drive_index = self.DeclareDiscreteState(np.concatenate([gear, estimate]))
        self._tau_spring_index = self.DeclareDiscreteState(tau_spring)
        self._tau_measured_index = self.DeclareDiscreteState(tau_measured)
        self._group_ints = tuple(
            int(index) for index in (self._drive_index, self._tau_spring_index, self._tau_measured_index)
        )
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._Update)
        self.DeclareStateOutputPort("tau_spring", self._tau_spring_index)
        self.DeclareStateOutputPort("tau_measured", self._tau_measured_index)
        self.DeclareVectorOutputPort(
            "gear_state",
            4 * n,
            self._CalcGearState,
            prerequisites_of_calc={self.discrete_state_ticket(self._drive_index)},
        )

    def _CalcGearState(self, context, output):
        output.SetFromVector(context.get_discrete_state(self._drive_index).value()[: 4 * self.n])

    def GearAndEstimate(self, context) -> tuple[np.ndarray, np.ndarray]:
        """(gear state (4 n), the LQG estimate x_hat joint by joint (4 n)) in `context`."""
        drive = context.get_discrete_state(self._drive_index).value()
        return drive[: 4 * self.n].copy(), drive[4 * self.n :].copy()

    def SetEstimate(self, context, x_hat: np.ndarray) -> None:
        """Sets the LQG estimate x_hat (4 n, joint by joint [q, q_dot, phi_g, phi_g_dot]) in `context`."""
        x_hat = np.asarray(x_hat, dtype=float)
        if x_hat.shape != (4 * self.n,):
            raise ValueError(f"x_hat has shape {x_hat.shape}; allowed: ({4 * self.n},)")
        drive = context.get_discrete_state(self._drive_index).value().copy()
        drive[4 * self.n :] = x_hat
        context.get_mutable_discrete_state(self._drive_index).SetFromVector(drive)

    def SetGearState(
        self, context, phi_g: np.ndarray, q: np.ndarray | None = None, tau_preload: np.ndarray | None = None
    ) -> None:
        """Initial gear angles; with q and a preload torque, phi_g = q + tau / k so the springs start loaded."""
        gear, estimate, tau_spring, tau_measured = self.loops.InitialState(phi_g, q, tau_preload)
        context.get_mutable_discrete_state(self._drive_index).SetFromVector(np.concatenate([gear, estimate]))
        context.get_mutable_discrete_state(self._tau_spring_index).SetFromVector(tau_spring)
        context.get_mutable_discrete_state(self._tau_measured_index).SetFromVector(tau_measured)

    def _Update(self, context, discrete_state):
        # The compiled step straight on the ports' values, written into the new state: this runs at 1 kHz, where
        # each Python-level call of the update (port evaluations, conversions, state writes) is a visible share of
        # a simulated second. The command and the design go as plain tuples in DriveCommand's and DriveDesign's
        # order, which the kernel names: numba checks a named tuple's type at each call, about 1.6 us more for
        # these two (measured). The groups are addressed by plain ints: with Drake's typed indices each state access
        # costs about 1.5 us more, in pybind11's overload resolution.
        drive_index, tau_spring_index, tau_measured_index = self._group_ints
        drive_step_into(
            self._joint_state.Eval(context),
            self._layout,
            (  # a DriveCommand
                self._tau_desired.Eval(context),
                self._q_desired.Eval(context),
                self._v_desired.Eval(context),
                self._mode.Eval(context),
            ),
            context.get_discrete_state().get_value(drive_index),
            self.loops._design_arguments,
            discrete_state.get_mutable_value(drive_index),
            discrete_state.get_mutable_value(tau_spring_index),
            discrete_state.get_mutable_value(tau_measured_index),
        )
