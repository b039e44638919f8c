"""The series elastic actuators behind the four CAN buses: host interface, buses and simulated drive nodes.

.. pydrake_system::

    name: CanActuators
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
    - joint_state_measured
    - joint_health
    - bus_status
    - latency
    - safe_mode

The same ports as SeaActuatorBank (and a few more), so the station swaps one for the other. The commands go into
CanInterface (hosc/can/host_interface.py), over python-can to CanDriveNodes (hosc/can/drive_nodes.py), which run the
actuators on the plant's joint_state and output tau_spring for the plant; tau_measured and joint_state_measured
[q; q_dot] are what the host decoded from the drives' JointState frames, gear_state is the simulated drives' own.
With `shadow` the direct SeaActuatorBank drives the plant (its tau_spring, tau_measured and gear_state are the
outputs) and the commands are mirrored over CAN to drive nodes whose spring torques go nowhere but to the
comparison (`ShadowDifferences`): "running both simultaneously" (Sec. VIII-A).
"""

import itertools

import numpy as np
from pydrake.systems.framework import Diagram, DiagramBuilder, EventStatus, LeafSystem

from hosc.actuators.sea import SeaActuatorBank
from hosc.can import frames
from hosc.can.drive_nodes import CanDriveNodes
from hosc.can.host_interface import SAFE_MODES, CanInterface
from hosc.can.transport import CanLog, CanTransport, FaultInjectingTransport
from hosc.model.naming import LEGS, NUM_JOINTS
from hosc.scenario import Scenario

_virtual_buses = itertools.count()


class ShadowComparison(LeafSystem):
    """Largest differences between the direct actuators and their CAN shadow, sampled after every host cycle.

    .. pydrake_system::

        name: ShadowComparison
        input_ports:
        - tau_spring_direct
        - tau_spring_shadow
        - joint_state
        - joint_state_measured
    """

    def __init__(self, *, period: float, offset: float):
        super().__init__()
        n = NUM_JOINTS
        self._direct = self.DeclareVectorInputPort("tau_spring_direct", n)
        self._shadow = self.DeclareVectorInputPort("tau_spring_shadow", n)
        self._truth = self.DeclareVectorInputPort("joint_state", 2 * n)
        self._measured = self.DeclareVectorInputPort("joint_state_measured", 2 * n)
        # [largest spring torque difference [N m]; largest joint position difference [rad], ground truth now
        # against the last decoded JointState]
        self._largest = self.DeclareDiscreteState(2)
        self.DeclarePeriodicDiscreteUpdateEvent(period, offset, self._Sample)

    def _Sample(self, context, discrete_state):
        torque = np.abs(self._direct.Eval(context) - self._shadow.Eval(context)).max()
        position = np.abs(self._truth.Eval(context)[:NUM_JOINTS] - self._measured.Eval(context)[:NUM_JOINTS]).max()
        largest = context.get_discrete_state(self._largest).value()
        discrete_state.set_value(self._largest, np.maximum(largest, [torque, position]))
        return EventStatus.Succeeded()

    def LargestDifferences(self, context) -> tuple[float, float]:
        """(spring torque [N m], joint position [rad]) from this system's context."""
        torque, position = context.get_discrete_state(self._largest).value()
        return float(torque), float(position)


def _transports(scenario: Scenario):
    """(host transports, drive transports, log) of the scenario's hardware."""
    config = scenario.can
    if scenario.hardware == "can":
        interface, channels = config.interface, list(config.channels)
    else:
        # Channels of this build alone: python-can's virtual buses are shared by name within a process.
        build = next(_virtual_buses)
        interface, channels = "virtual", [f"hosc-{build}-{leg}" for leg in LEGS]
    log = CanLog(config.log_file) if config.log_file else None
    host, drives = [], []
    for bus, channel in enumerate(channels):
        host_end = CanTransport(interface=interface, channel=channel, bitrate=config.bitrate, bus=bus, log=log)
        drive_end = CanTransport(interface=interface, channel=channel, bitrate=config.bitrate, bus=bus)
        if config.faults:
            host_end = FaultInjectingTransport(host_end, config.faults, side="host", seed=scenario.random_seed)
            drive_end = FaultInjectingTransport(drive_end, config.faults, side="drive", seed=scenario.random_seed)
        host.append(host_end)
        drives.append(drive_end)
    return host, drives, log


class CanActuators(Diagram):
    """The actuators over CAN for the scenario's `hardware` (can_virtual, shadow or can); see the module."""

    def __init__(self, scenario: Scenario, parameters, *, initial_joints=None, initial_torques=None):
        """initial_joints (12) [rad] and initial_torques (12) [N m]: the drives' springs hold those torques at
        those joint angles by default, and the host holds that joint state until the first JointState."""
        super().__init__()
        builder = DiagramBuilder()
        host_transports, drive_transports, self.log = _transports(scenario)
        self.drives = builder.AddNamedSystem(
            "can_drive_nodes",
            CanDriveNodes(
                parameters,
                scenario.can,
                drive_transports,
                period=scenario.sea.period,
                command_period=scenario.controller.period,
                initial_joints=initial_joints,
                initial_torques=initial_torques,
            ),
        )
        held_state, held_torques = None, None
        if initial_joints is not None:
            _, _, held_torques, _ = self.drives.loops.DefaultState(initial_joints, initial_torques)
            held_state = np.concatenate([initial_joints, np.zeros(NUM_JOINTS)])
        self.host = builder.AddNamedSystem(
            "can_interface",
            CanInterface(
                scenario.can,
                host_transports,
                period=scenario.controller.period,
                initial_joint_state=held_state,
                initial_torques=held_torques,
            ),
        )
        self.bank = None
        self.comparison = None
        joint_state = builder.ExportInput(self.drives.GetInputPort("joint_state"), "joint_state")
        for name in ("tau_desired", "q_desired", "v_desired", "joint_mode"):
            builder.ExportInput(self.host.GetInputPort(name), name)
        if scenario.hardware == "shadow":
            self.bank = builder.AddNamedSystem(
                "sea_direct",
                SeaActuatorBank(
                    parameters,
                    period=scenario.sea.period,
                    initial_joints=initial_joints,
                    initial_torques=initial_torques,
                ),
            )
            builder.ConnectInput(joint_state, self.bank.GetInputPort("joint_state"))
            for name in ("tau_desired", "q_desired", "v_desired", "joint_mode"):
                builder.ConnectInput(name, self.bank.GetInputPort(name))
            actuators = self.bank
            self.comparison = builder.AddNamedSystem(
                "shadow_comparison",
                ShadowComparison(period=self.host.period, offset=self.host.receive_offset + 1e-4),
            )
            builder.Connect(self.bank.GetOutputPort("tau_spring"), self.comparison.GetInputPort("tau_spring_direct"))
            builder.Connect(self.drives.GetOutputPort("tau_spring"), self.comparison.GetInputPort("tau_spring_shadow"))
            builder.ConnectInput(joint_state, self.comparison.GetInputPort("joint_state"))
            builder.Connect(
                self.host.GetOutputPort("joint_state"), self.comparison.GetInputPort("joint_state_measured")
            )
            builder.ExportOutput(actuators.GetOutputPort("tau_measured"), "tau_measured")
        else:
            actuators = self.drives
            builder.ExportOutput(self.host.GetOutputPort("tau_measured"), "tau_measured")
        builder.ExportOutput(actuators.GetOutputPort("tau_spring"), "tau_spring")
        builder.ExportOutput(actuators.GetOutputPort("gear_state"), "gear_state")
        builder.ExportOutput(self.host.GetOutputPort("joint_state"), "joint_state_measured")
        for name in ("joint_health", "bus_status", "latency", "safe_mode"):
            builder.ExportOutput(self.host.GetOutputPort(name), name)
        builder.BuildInto(self)
        self.set_name("sea")

    def SetGearState(
        self, context, phi_g: np.ndarray, q: np.ndarray | None = None, tau_preload: np.ndarray | None = None
    ) -> None:
        """Initial gear angles of the drives (as SeaActuatorBank.SetGearState), and what the host holds of them.

        Before the first JointState arrives, the host holds the drives' initial state (q, zero velocity and the
        spring torque), as a host does after reading the drives at start-up.
        """
        drives_context = self.GetMutableSubsystemContext(self.drives, context)
        self.drives.SetGearState(drives_context, phi_g, q, tau_preload)
        if self.bank is not None:
            self.bank.SetGearState(self.GetMutableSubsystemContext(self.bank, context), phi_g, q, tau_preload)
        _, _, tau, _ = self.drives.loops.InitialState(phi_g, q, tau_preload)
        q_held = np.asarray(phi_g if q is None else q, dtype=float)
        self.host.SetJointState(self.GetMutableSubsystemContext(self.host, context), q_held, np.zeros(NUM_JOINTS), tau)

    def Metrics(self, context) -> dict:
        """The run's CAN figures (hosc-run's metrics): bus load, frames lost and rejected on both ends, and more.

        can_bus_load_max is the largest share of a bus's bit rate that one host cycle's frames (the commands and
        every frame received for them) take, at worst-case bit stuffing (hosc.can.frames.FrameBits).
        """
        host = self.host.Counters(self.GetSubsystemContext(self.host, context))
        drives = self.drives.Counters(self.GetSubsystemContext(self.drives, context))
        host_context = self.GetSubsystemContext(self.host, context)
        safe_mode = int(self.host.GetOutputPort("safe_mode").Eval(host_context)[0])
        metrics = {
            "can_bus_load_max": float(host["load_max"].max()),
            "can_frames_lost": int(host["frames_lost"].sum() + drives["frames_lost"].sum()),
            "can_frames_rejected": int(host["frames_rejected"].sum() + drives["frames_rejected"].sum()),
            **{
                f"can_frames_rejected_{reason}": int(
                    host[f"rejected_{reason}"].sum() + drives[f"rejected_{reason}"].sum()
                )
                for reason in frames.REJECT_REASONS
            },
            "can_bus_reopened": int(host["reopened"].sum()),
            "can_latency_s": float(self.host.GetOutputPort("latency").Eval(host_context).max()),
            "can_safe_mode": SAFE_MODES[safe_mode],
        }
        if self.comparison is not None:
            torque, position = self.comparison.LargestDifferences(self.GetSubsystemContext(self.comparison, context))
            metrics["can_shadow_tau_spring_max_difference_Nm"] = torque
            metrics["can_shadow_q_max_difference_rad"] = position
        return metrics

    def Close(self) -> None:
        """Closes the buses and writes the log file out."""
        self.host.Close()
        self.drives.Close()
        if self.log is not None:
            self.log.Close()
            self.log = None
