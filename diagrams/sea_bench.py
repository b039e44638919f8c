"""A single-joint test bench: one series elastic actuator driving a link, like the ScarlETH leg bench.

The link is a rigid body on a revolute joint with the inertia the actuator sees about the hip, without gravity;
`locked` makes the link so heavy that the output does not move (the torque-loop test). Used by the SEA tests
and by `hosc-experiment fig6`.
"""

import dataclasses as dc

import numpy as np
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import RevoluteJoint, SpatialInertia, UnitInertia
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder, LeafSystem
from pydrake.systems.primitives import ConstantVectorSource, LogVectorOutput

from hosc.actuators.sea import JOINT_MODES, SeaActuatorBank, SeaParameters

LOCKED_INERTIA = 1e5  # kg m^2: the link does not move under the actuator's torques


class BenchReference(LeafSystem):
    """q_des(t), v_des(t) and tau_des(t) from Python functions of time (step, sine or chirp)."""

    def __init__(self, q_des, v_des, tau_des):
        super().__init__()
        self._functions = (q_des, v_des, tau_des)
        for name, function in zip(("q_desired", "v_desired", "tau_desired"), self._functions, strict=True):
            self.DeclareVectorOutputPort(
                name,
                1,
                lambda context, output, f=function: output.SetAtIndex(0, f(context.get_time())),
                prerequisites_of_calc={self.time_ticket()},
            )


@dc.dataclass
class BenchRun:
    t: np.ndarray  # s
    q: np.ndarray  # link angle [rad]
    tau_spring: np.ndarray  # N m
    gear_angle: np.ndarray  # rad
    gear_speed: np.ndarray  # rad/s
    gear_command: np.ndarray  # rad/s, the velocity command after saturation
    motor_torque: np.ndarray  # N m at the gear output (the current limit bounds it)


def RunSeaBench(
    *,
    mode: str,
    parameters: SeaParameters,
    link_inertia: float,
    duration: float,
    q_des=lambda t: 0.0,
    v_des=lambda t: 0.0,
    tau_des=lambda t: 0.0,
    link_damping: float = 0.05,
    locked: bool = False,
    period: float = 0.001,
) -> BenchRun:
    """Simulates the bench for `duration` seconds in the given joint mode and returns the logged signals."""
    if mode not in JOINT_MODES:
        raise ValueError(f"mode={mode!r} is not allowed; allowed: {', '.join(JOINT_MODES)}")
    builder = DiagramBuilder()
    plant = builder.AddSystem(MultibodyPlant(time_step=period))
    plant.mutable_gravity_field().set_gravity_vector(np.zeros(3))
    inertia = LOCKED_INERTIA if locked else link_inertia
    link = plant.AddRigidBody(
        "link", SpatialInertia(mass=1.0, p_PScm_E=np.zeros(3), G_SP_E=UnitInertia(inertia, inertia, inertia))
    )
    joint = plant.AddJoint(
        RevoluteJoint("joint", plant.world_frame(), link.body_frame(), [0.0, 1.0, 0.0], link_damping)
    )
    plant.AddJointActuator("joint", joint)
    plant.Finalize()
    bank = builder.AddSystem(SeaActuatorBank([parameters], period=period))
    reference = builder.AddSystem(BenchReference(q_des, v_des, tau_des))
    mode_source = builder.AddSystem(ConstantVectorSource([float(JOINT_MODES.index(mode))]))
    builder.Connect(plant.get_state_output_port(), bank.GetInputPort("joint_state"))
    builder.Connect(bank.GetOutputPort("tau_spring"), plant.get_actuation_input_port())
    for name in ("q_desired", "v_desired", "tau_desired"):
        builder.Connect(reference.GetOutputPort(name), bank.GetInputPort(name))
    builder.Connect(mode_source.get_output_port(), bank.GetInputPort("joint_mode"))
    state_log = LogVectorOutput(plant.get_state_output_port(), builder, period)
    tau_log = LogVectorOutput(bank.GetOutputPort("tau_spring"), builder, period)
    gear_log = LogVectorOutput(bank.GetOutputPort("gear_state"), builder, period)
    diagram = builder.Build()
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    plant.SetPositions(plant.GetMyMutableContextFromRoot(context), [q_des(0.0)])
    bank.SetGearState(bank.GetMyMutableContextFromRoot(context), np.array([q_des(0.0)]))
    simulator.AdvanceTo(duration)
    state = state_log.FindLog(context)
    gear = gear_log.FindLog(context).data()
    return BenchRun(
        t=state.sample_times(),
        q=state.data()[0],
        tau_spring=tau_log.FindLog(context).data()[0],
        gear_angle=gear[0],
        gear_speed=gear[1],
        gear_command=gear[2],
        motor_torque=gear[3],
    )


def SineGainOnBench(
    *,
    mode: str,
    parameters: SeaParameters,
    link_inertia: float,
    frequency: float,
    amplitude: float,
    periods: float = 6.0,
) -> float:
    """Gain of the bench at one frequency: a sine of joint angle (position modes) or of torque with the output
    locked (torque mode), fitted over all but the first two periods (hosc.actuators.response_analysis.SineGain)."""
    from hosc.actuators.response_analysis import SineGain

    def sine(t):
        return amplitude * np.sin(2 * np.pi * frequency * t)

    torque = mode == "torque"
    run = RunSeaBench(
        mode=mode,
        parameters=parameters,
        link_inertia=link_inertia,
        locked=torque,
        duration=periods / frequency + 0.2,
        **({"tau_des": sine} if torque else {"q_des": sine}),
    )
    return SineGain(run.t, run.tau_spring if torque else run.q, frequency, amplitude)
