"""Sensor models on top of the simulated robot: a noisy, biased IMU, joint encoders and contact flags.

Drake's Accelerometer and Gyroscope are ideal; this system adds what the state estimator has to cope with
(Bloesch 2012's sensor model, with StarlETH's noise values from the authors' code):

    f_tilde = f + b_f + w_f,        b_f_dot = w_bf        (accelerometer: specific force in the IMU frame)
    omega_tilde = omega + b_omega + w_omega,  b_omega_dot = w_bomega   (gyroscope)
    alpha_tilde = res round((alpha + n_alpha) / res)      (joint encoders: noise, then quantization)
    alpha_dot_tilde = alpha_dot + n_alpha_dot             (the drives' filtered joint velocity)

with white noise of the given densities sampled at the sensor rate (standard deviation density / sqrt(dt)) and
bias random walks. The SEA torque measurement needs no model here: the actuators already compute it from their
quantized encoders (hosc/actuators/sea.py). Contact flags are the foot switches (a force threshold on the
simulated contact), the plan's support state, or both together.

Outputs are direct feedthrough of the true signals plus the noise held in the discrete state, which is drawn
anew at each sample; so a reader at the sample instant (the estimator) sees that instant's measurement, without
a delay. `foot_switches` is the one exception: the switches as sampled at the latest sample instant and held, for
readers at other instants (the controller's tick), which so see nothing of the simulator's later contact state. The
random numbers come from Drake's RandomSource inside the system, whose stream is part of the Context:
`diagram.SetRandomContext(context, RandomGenerator(seed))` seeds it (the simulation's SetInitialState does,
with the scenario's random_seed), so a run is a function of its seed.
"""

import dataclasses as dc
import math

import numpy as np
from pydrake.common import RandomDistribution
from pydrake.systems.framework import Diagram, DiagramBuilder, LeafSystem
from pydrake.systems.primitives import RandomSource

from hosc.model.naming import NUM_JOINTS, NUM_LEGS, NUM_POSITIONS, NUM_VELOCITIES

CONTACT_SOURCES = ("force_and_plan", "force", "plan")


@dc.dataclass
class SensorParameters:
    """Noise of StarlETH's sensors (IMU densities of the authors' filter, bloesch/LSE; a 14-bit joint encoder)."""

    accelerometer_noise_density: float = 0.002  # sigma_f [m/s^2/sqrt(Hz)]
    gyro_noise_density: float = 0.000873  # sigma_omega [rad/s/sqrt(Hz)]
    accelerometer_bias_random_walk: float = 1e-4  # sigma_bf [m/s^3/sqrt(Hz)]
    gyro_bias_random_walk: float = 6.18e-4  # sigma_bomega [rad/s^2/sqrt(Hz)]
    # Turn-on biases are drawn with these standard deviations [m/s^2], [rad/s].
    accelerometer_bias_initial_std: float = 0.02
    gyro_bias_initial_std: float = 0.0175
    encoder_noise: float = 1e-4  # n_alpha standard deviation [rad]
    encoder_resolution: float = 3.8e-4  # res [rad] (0 for no quantization)
    joint_velocity_noise: float = 0.02  # n_alpha_dot standard deviation [rad/s]
    # `force`: the foot switches (1 above the contact sensor's threshold); `plan`: the planned support;
    # `force_and_plan`: a foot the switch sees down and the plan has in support (a foot that still drags at
    # lift-off is no stance foot for the estimator). Without a plan, `force`.
    contact_source: str = "force_and_plan"

    def validate(self, prefix: str = "sensors") -> None:
        for field in dc.fields(self):
            if field.name == "contact_source":
                continue
            value = getattr(self, field.name)
            if not (value >= 0.0 and math.isfinite(value)):
                raise ValueError(
                    f"{prefix}.{field.name}={value!r} is out of range; allowed: 0 <= {prefix}.{field.name} < inf"
                )
        if self.contact_source not in CONTACT_SOURCES:
            raise ValueError(
                f"{prefix}.contact_source={self.contact_source!r} is not allowed; allowed: {', '.join(CONTACT_SOURCES)}"
            )


# Discrete state layout: b_f, b_omega, w_f, w_omega, n_alpha (12), n_alpha_dot (12).
_BF, _BW, _WF, _WW = slice(0, 3), slice(3, 6), slice(6, 9), slice(9, 12)
_NQ = slice(12, 12 + NUM_JOINTS)
_NV = slice(12 + NUM_JOINTS, 12 + 2 * NUM_JOINTS)
_STATE_SIZE = 12 + 2 * NUM_JOINTS
# The standard normal draws of one sample: the turn-on biases (used at initialization only), the bias walks'
# increments, and the white noise of every channel.
_DRAW_BIAS0, _DRAW_WALK, _DRAW_WHITE = slice(0, 6), slice(6, 12), slice(12, 12 + _STATE_SIZE - 6)
_DRAW_SIZE = 12 + _STATE_SIZE - 6


class SensorModel(Diagram):
    """The robot's sensors as the estimator sees them, sampled every `period` at `offset`.

    .. pydrake_system::

        name: SensorModel
        input_ports:
        - state
        - imu_linear_acceleration
        - imu_angular_velocity
        - foot_contact
        - planned_support
        output_ports:
        - imu_specific_force
        - imu_angular_rate
        - q_joint_measured
        - v_joint_measured
        - foot_contact_measured
        - foot_switches

    `state` is the plant's true [q; v]; `imu_linear_acceleration` and `imu_angular_velocity` the ideal IMU
    (proper acceleration and angular velocity in the base frame); `foot_contact` the foot switches and
    `planned_support` the plan's support state (all ones without a plan), combined by `contact_source` into
    `foot_contact_measured`, which the estimator reads at the sample instant; `foot_switches` are the switches alone
    (1 for a foot pressing), sampled at each sample instant and held, which the controller reads at its tick.
    """

    def __init__(self, parameters: SensorParameters | None = None, *, period: float, offset: float = 0.0):
        super().__init__()
        parameters = parameters or SensorParameters()
        parameters.validate()
        if not period > 0:
            raise ValueError(f"period={period!r} is out of range; allowed: period > 0")
        self.parameters, self.period = parameters, period
        builder = DiagramBuilder()
        # Drawn at the sensor rate; each sample at `offset` reads the draw made at the period's start.
        draws = builder.AddNamedSystem("noise_source", RandomSource(RandomDistribution.kGaussian, _DRAW_SIZE, period))
        self._noise = builder.AddNamedSystem("noise", _SensorNoise(parameters, period=period, offset=offset))
        builder.Connect(draws.get_output_port(), self._noise.GetInputPort("standard_normal"))
        for name in ("state", "imu_linear_acceleration", "imu_angular_velocity", "foot_contact", "planned_support"):
            builder.ExportInput(self._noise.GetInputPort(name), name)
        for name in (
            "imu_specific_force",
            "imu_angular_rate",
            "q_joint_measured",
            "v_joint_measured",
            "foot_contact_measured",
            "foot_switches",
        ):
            builder.ExportOutput(self._noise.GetOutputPort(name), name)
        builder.BuildInto(self)

    def biases(self, context) -> tuple[np.ndarray, np.ndarray]:
        """The current true accelerometer and gyro biases (for tests and metrics), from this system's context."""
        return self._noise.biases(self.GetSubsystemContext(self._noise, context))


class _SensorNoise(LeafSystem):
    """SensorModel's noise, integrated from the standard normal draws on `standard_normal`."""

    def __init__(self, parameters: SensorParameters, *, period: float, offset: float):
        super().__init__()
        self.parameters = parameters
        p = self.parameters
        root_rate = 1.0 / math.sqrt(period)
        self._white_std = np.concatenate(
            [
                np.full(3, p.accelerometer_noise_density * root_rate),
                np.full(3, p.gyro_noise_density * root_rate),
                np.full(NUM_JOINTS, p.encoder_noise),
                np.full(NUM_JOINTS, p.joint_velocity_noise),
            ]
        )
        self._walk_std = np.concatenate(
            [
                np.full(3, p.accelerometer_bias_random_walk * math.sqrt(period)),
                np.full(3, p.gyro_bias_random_walk * math.sqrt(period)),
            ]
        )
        self._state = self.DeclareVectorInputPort("state", NUM_POSITIONS + NUM_VELOCITIES)
        self._f = self.DeclareVectorInputPort("imu_linear_acceleration", 3)
        self._omega = self.DeclareVectorInputPort("imu_angular_velocity", 3)
        self._contact = self.DeclareVectorInputPort("foot_contact", NUM_LEGS)
        self._planned = self.DeclareVectorInputPort("planned_support", NUM_LEGS)
        self._draws = self.DeclareVectorInputPort("standard_normal", _DRAW_SIZE)
        self._noise = self.DeclareDiscreteState(_STATE_SIZE)
        self._switches = self.DeclareDiscreteState(NUM_LEGS)
        self.DeclareInitializationDiscreteUpdateEvent(self._Initialize)
        self.DeclarePeriodicDiscreteUpdateEvent(period, offset, self._Sample)
        noise_ticket = {self.discrete_state_ticket(self._noise)}
        self.DeclareVectorOutputPort(
            "imu_specific_force",
            3,
            self._CalcSpecificForce,
            prerequisites_of_calc={self.input_port_ticket(self._f.get_index())} | noise_ticket,
        )
        self.DeclareVectorOutputPort(
            "imu_angular_rate",
            3,
            self._CalcAngularRate,
            prerequisites_of_calc={self.input_port_ticket(self._omega.get_index())} | noise_ticket,
        )
        state_ticket = {self.input_port_ticket(self._state.get_index())} | noise_ticket
        self.DeclareVectorOutputPort(
            "q_joint_measured", NUM_JOINTS, self._CalcJointPositions, prerequisites_of_calc=state_ticket
        )
        self.DeclareVectorOutputPort(
            "v_joint_measured", NUM_JOINTS, self._CalcJointVelocities, prerequisites_of_calc=state_ticket
        )
        self.DeclareVectorOutputPort(
            "foot_contact_measured",
            NUM_LEGS,
            self._CalcContact,
            prerequisites_of_calc={
                self.input_port_ticket(self._contact.get_index()),
                self.input_port_ticket(self._planned.get_index()),
            },
        )
        self.DeclareStateOutputPort("foot_switches", self._switches)

    def _Initialize(self, context, discrete_state):
        p = self.parameters
        draws = self._draws.Eval(context)
        x = np.zeros(_STATE_SIZE)
        x[_BF] = draws[_DRAW_BIAS0][:3] * p.accelerometer_bias_initial_std
        x[_BW] = draws[_DRAW_BIAS0][3:] * p.gyro_bias_initial_std
        x[6:] = draws[_DRAW_WHITE] * self._white_std
        discrete_state.set_value(self._noise, x)
        discrete_state.set_value(self._switches, self._Switches(context))

    def _Sample(self, context, discrete_state):
        draws = self._draws.Eval(context)
        x = context.get_discrete_state(self._noise).value().copy()
        x[:6] += draws[_DRAW_WALK] * self._walk_std
        x[6:] = draws[_DRAW_WHITE] * self._white_std
        discrete_state.set_value(self._noise, x)
        discrete_state.set_value(self._switches, self._Switches(context))

    def _Switches(self, context) -> np.ndarray:
        return (self._contact.Eval(context) > 0.5).astype(float)

    def biases(self, context) -> tuple[np.ndarray, np.ndarray]:
        """The current true accelerometer and gyro biases (for tests and metrics)."""
        x = context.get_discrete_state(self._noise).value()
        return x[_BF].copy(), x[_BW].copy()

    def _CalcSpecificForce(self, context, output):
        x = context.get_discrete_state(self._noise).value()
        output.SetFromVector(self._f.Eval(context) + x[_BF] + x[_WF])

    def _CalcAngularRate(self, context, output):
        x = context.get_discrete_state(self._noise).value()
        output.SetFromVector(self._omega.Eval(context) + x[_BW] + x[_WW])

    def _CalcJointPositions(self, context, output):
        x = context.get_discrete_state(self._noise).value()
        q = self._state.Eval(context)[7:NUM_POSITIONS] + x[_NQ]
        resolution = self.parameters.encoder_resolution
        if resolution > 0:
            q = resolution * np.round(q / resolution)
        output.SetFromVector(q)

    def _ContactFlags(self, context) -> np.ndarray:
        source = self.parameters.contact_source
        switches = self._Switches(context) > 0.5
        planned = self._planned.Eval(context) > 0.5
        if source == "force":
            return switches.astype(float)
        if source == "plan":
            return planned.astype(float)
        return (planned & switches).astype(float)

    def _CalcContact(self, context, output):
        output.SetFromVector(self._ContactFlags(context))

    def _CalcJointVelocities(self, context, output):
        x = context.get_discrete_state(self._noise).value()
        output.SetFromVector(self._state.Eval(context)[NUM_POSITIONS + 6 :] + x[_NV])
