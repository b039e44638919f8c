"""The host side of StarlETH's four CAN buses: joint commands out, joint states in, health and safe mode.

StarlETH's controller reaches its joint drives over four parallel CAN buses (Hutter 2012, Sec. VIII-A) at the
control rate of 400 Hz; "a change in the communication layer allows switching to the actual robotic system or
even running both simultaneously". hosc puts one leg per bus and the frames of hosc/can/frames.py on it.
"""

import can
import numpy as np
from pydrake.systems.framework import EventStatus, LeafSystem

from hosc.actuators.sea import MODE_FREEZE
from hosc.can import frames
from hosc.can.config import CanConfig
from hosc.model.naming import JOINT_TYPES, LEGS, NUM_JOINTS

JOINT_HEALTH = ("ok", "degraded", "stale", "fault")
HEALTH_OK, HEALTH_DEGRADED, HEALTH_STALE, HEALTH_FAULT = range(len(JOINT_HEALTH))
SAFE_MODES = ("normal", "safe_mode", "emergency_stop")
NORMAL, SAFE_MODE, EMERGENCY_STOP = range(len(SAFE_MODES))
# Rows of bus_status, each with one column per bus (LF, RF, LH, RH): then the frames rejected by reason
# (frames.REJECT_REASONS), which add up to frames_rejected.
_STATUS_ROWS = ("up", "frames_lost", "frames_rejected", "reopened", "faulty", "load_max")
BUS_STATUS_ROWS = _STATUS_ROWS + tuple(f"rejected_{reason}" for reason in frames.REJECT_REASONS)
NUM_BUSES = len(LEGS)
NODES_PER_BUS = len(JOINT_TYPES)
_UP, _LOST, _REJECTED, _REOPENED, _FAULTY, _LOAD_MAX = range(len(_STATUS_ROWS))
_REJECTED_BY = {reason: BUS_STATUS_ROWS.index(f"rejected_{reason}") for reason in frames.REJECT_REASONS}
# The bookkeeping vector: per joint (4 x 12) [missed cycles, last sent counter, JointState expected, drive
# status]; per bus (5 x 4) [down, re-open time, time of the last transmit, bits in the current window, rejected
# in the current second]; then [EmergencyStop frames left to send, their command, cycle count].
_JOINT_ROWS, _BUS_ROWS = 4, 5
_BOOK_SIZE = _JOINT_ROWS * NUM_JOINTS + _BUS_ROWS * NUM_BUSES + 3


def _views(book: np.ndarray):
    """(per joint, per bus, global) views into a bookkeeping vector."""
    a, b = _JOINT_ROWS * NUM_JOINTS, _JOINT_ROWS * NUM_JOINTS + _BUS_ROWS * NUM_BUSES
    return book[:a].reshape(_JOINT_ROWS, -1), book[a:b].reshape(_BUS_ROWS, -1), book[b:]


def _joint(bus: int, node: int) -> int:
    """Index in hosc.model.naming.JOINTS of node (1 HAA, 2 HFE, 3 KFE) on bus (leg)."""
    return bus * NODES_PER_BUS + node - 1


class CanInterface(LeafSystem):
    """The host's end of the four CAN buses (Sec. VIII-A), one leg per bus, at the controller rate.

    .. pydrake_system::

        name: CanInterface
        input_ports:
        - tau_desired
        - q_desired
        - v_desired
        - joint_mode
        output_ports:
        - joint_state
        - tau_measured
        - joint_health
        - bus_status
        - latency
        - safe_mode

    Each cycle (`period`, 400 Hz) has two events at explicit offsets, so that they never coincide with the drives'
    1 kHz ticks or the controller's tick and the order of every frame on the buses is fixed:

    - transmit, `transmit_offset` after the controller's tick: one JointCommand per joint (mode, q_des, q_dot_des,
      tau_des saturated to the frame's ranges), and EmergencyStop frames while a stop or reset is being sent;
    - receive, `receive_offset` into the cycle, just before the controller's next tick: drain every bus, validate
      each frame (length, CRC, range, an ID the host takes, the echoed counter; rejected frames are dropped and
      counted by reason) and hold the last valid JointState of each joint.

    The controller therefore sees joint states 1.5-2 ms old (one JointState per command, sampled at the drive tick
    that applied it), as on hardware. Outputs (all held in state, no direct feedthrough): joint_state [q; q_dot]
    (24) and tau_measured (12, the drives' spring-deflection sensors) as decoded; joint_health per joint (ok,
    degraded, stale, fault: JOINT_HEALTH); bus_status, rows BUS_STATUS_ROWS by bus (11 x 4, row-major); latency per
    bus [s], from a command's transmission to the JointState that echoes its counter; safe_mode (SAFE_MODES).

    Fault handling (the notes' table, thresholds from CanConfig): a missing JointState holds the last value and
    counts the joint's missed cycles, `degraded` from degraded_after_missed, `stale` from stale_after_missed; a
    stale or faulty joint (its drive reports a watchdog or E-stop state, or its bus is faulty) latches the safe
    mode, in which every joint is commanded FREEZE. A send that fails (bus-off, can.CanOperationError) takes the
    bus down: nothing is sent on it, and it is re-opened after bus_off_backoff (again after each failure). An
    EmergencyStop, requested with RequestEmergencyStop or seen on a bus, is sent on every bus and latches until
    Reset, which also leaves the safe mode.

    The transports (hosc/can/transport.py) live outside the context: a CanInterface belongs to one simulation.
    """

    def __init__(
        self,
        config: CanConfig,
        transports: list,
        *,
        period: float = 0.0025,
        transmit_offset: float = 2.5e-4,
        initial_joint_state: np.ndarray | None = None,
        initial_torques: np.ndarray | None = None,
    ):
        """initial_joint_state ([q; v], 2 n) and initial_torques (n): what the host holds before the first
        JointState arrives, by default (SetJointState sets it in a context)."""
        super().__init__()
        if len(transports) != NUM_BUSES:
            raise ValueError(f"transports has {len(transports)} entries; it must have {NUM_BUSES} (LF, RF, LH, RH)")
        if not 0.0 < transmit_offset < 0.5 * period:
            raise ValueError(
                f"transmit_offset={transmit_offset!r} is out of range; allowed: 0 < transmit_offset < {0.5 * period}"
            )
        self.config = config
        self.transports = list(transports)
        self.period = period
        self.transmit_offset = transmit_offset
        self.receive_offset = period - transmit_offset
        self._window_bits_capacity = config.bitrate * period
        self._cycles_per_second = max(1, round(1.0 / period))
        self.closed = False

        n = NUM_JOINTS
        self._tau_desired = self.DeclareVectorInputPort("tau_desired", n)
        self._q_desired = self.DeclareVectorInputPort("q_desired", n)
        self._v_desired = self.DeclareVectorInputPort("v_desired", n)
        self._joint_mode = self.DeclareVectorInputPort("joint_mode", n)

        self._joint_state_index = self.DeclareDiscreteState(
            np.zeros(2 * n) if initial_joint_state is None else np.asarray(initial_joint_state, dtype=float)
        )
        self._tau_index = self.DeclareDiscreteState(
            np.zeros(n) if initial_torques is None else np.asarray(initial_torques, dtype=float)
        )
        self._health_index = self.DeclareDiscreteState(n)
        bus_status = np.zeros((len(BUS_STATUS_ROWS), NUM_BUSES))
        bus_status[BUS_STATUS_ROWS.index("up")] = 1.0
        self._bus_status_index = self.DeclareDiscreteState(bus_status.ravel())
        self._latency_index = self.DeclareDiscreteState(NUM_BUSES)
        self._safe_mode_index = self.DeclareDiscreteState(1)
        book = np.zeros(_BOOK_SIZE)
        _views(book)[0][1] = 15.0  # so that the first command carries counter 0
        self._book_index = self.DeclareDiscreteState(book)
        self.DeclareInitializationUnrestrictedUpdateEvent(self._Initialize)
        self.DeclarePeriodicUnrestrictedUpdateEvent(period, transmit_offset, self._Transmit)
        self.DeclarePeriodicUnrestrictedUpdateEvent(period, self.receive_offset, self._Receive)
        self.DeclareStateOutputPort("joint_state", self._joint_state_index)
        self.DeclareStateOutputPort("tau_measured", self._tau_index)
        self.DeclareStateOutputPort("joint_health", self._health_index)
        self.DeclareStateOutputPort("bus_status", self._bus_status_index)
        self.DeclareStateOutputPort("latency", self._latency_index)
        self.DeclareStateOutputPort("safe_mode", self._safe_mode_index)

    # Public controls, used between AdvanceTo calls (an operator's E-stop button or reset).
    def SetJointState(self, context, q: np.ndarray, v: np.ndarray, tau: np.ndarray) -> None:
        """The joint state held before the first JointState arrives (the drives' state at start-up)."""
        context.get_mutable_discrete_state(self._joint_state_index).SetFromVector(np.concatenate([q, v]))
        context.get_mutable_discrete_state(self._tau_index).SetFromVector(tau)

    def RequestEmergencyStop(self, context) -> None:
        """Latches the E-stop: EmergencyStop frames on every bus for emergency_stop_repeats cycles, all FREEZE."""
        context.get_mutable_discrete_state(self._safe_mode_index).SetFromVector([EMERGENCY_STOP])
        book = context.get_discrete_state(self._book_index).get_value().copy()
        _views(book)[2][:2] = self.config.emergency_stop_repeats, frames.ESTOP_STOP
        context.get_mutable_discrete_state(self._book_index).SetFromVector(book)

    def Reset(self, context) -> None:
        """Releases the E-stop latch (sending EmergencyStop reset frames) and the safe mode.

        The controller's commands go out again as they are: a plan that moved on while the robot stood frozen is
        not rewound, so reset only where the controller's references still fit the robot's pose.
        """
        if context.get_discrete_state(self._safe_mode_index).get_value()[0] == EMERGENCY_STOP:
            book = context.get_discrete_state(self._book_index).get_value().copy()
            _views(book)[2][:2] = self.config.emergency_stop_repeats, frames.ESTOP_RESET
            context.get_mutable_discrete_state(self._book_index).SetFromVector(book)
        context.get_mutable_discrete_state(self._safe_mode_index).SetFromVector([NORMAL])
        status = context.get_discrete_state(self._bus_status_index).get_value().reshape(len(BUS_STATUS_ROWS), -1)
        status = status.copy()
        status[BUS_STATUS_ROWS.index("faulty")] = 0.0
        context.get_mutable_discrete_state(self._bus_status_index).SetFromVector(status.ravel())

    def Close(self) -> None:
        """Closes the buses (and the log file, if any)."""
        if not self.closed:
            for transport in self.transports:
                transport.Close()
            self.closed = True

    # The events.
    def _Initialize(self, context, state):
        # Frames left on the buses by an earlier simulation of this system are not this run's.
        for transport in self.transports:
            transport.Drain()
        return EventStatus.Succeeded()

    def _Transmit(self, context, state):
        now = context.get_time()
        config = self.config
        tau = self._tau_desired.Eval(context)
        q = self._q_desired.Eval(context)
        v = self._v_desired.Eval(context)
        modes = np.rint(self._joint_mode.Eval(context)).astype(int)
        safe_mode = context.get_discrete_state(self._safe_mode_index).get_value()[0]
        if safe_mode != NORMAL:
            modes[:] = MODE_FREEZE
        everything = context.get_discrete_state(self._book_index).get_value().copy()
        joints, buses, book = _views(everything)
        status = context.get_discrete_state(self._bus_status_index).get_value().reshape(len(BUS_STATUS_ROWS), -1)
        status = status.copy()
        up, reopened, load_max = _UP, _REOPENED, _LOAD_MAX

        # The previous cycle's traffic (its commands and the frames received for it) closes its load window.
        status[load_max] = np.maximum(status[load_max], buses[3] / self._window_bits_capacity)
        buses[3] = 0.0
        estop_frames = int(book[0])
        raw = frames.QuantizeJoints(q, v, tau)
        modes = np.clip(modes, 0, frames.NUM_MODES - 1).tolist()
        counters = ((joints[1].astype(int) + 1) % 16).tolist()
        command_bits = frames.FrameBits(8)
        sent = [False] * NUM_JOINTS
        down = buses[0].tolist()
        for bus, transport in enumerate(self.transports):
            if down[bus]:
                if now < buses[1, bus] - 1e-12:
                    continue
                try:
                    transport.Reopen(now)
                except (can.CanError, OSError):
                    buses[1, bus] = now + config.bus_off_backoff
                    continue
                buses[0, bus] = 0.0
                status[up, bus] = 1.0
                status[reopened, bus] += 1.0
            try:
                if estop_frames > 0:
                    data = frames.EncodeEmergencyStop(int(book[2]) % 16, int(book[1]))
                    transport.Send(frames.EMERGENCY_STOP_ID, data, now)
                    buses[3, bus] += frames.FrameBits(len(data))
                for node in frames.NODES:
                    j = _joint(bus, node)
                    arbitration_id = frames.COMMAND_BASE_ID + node
                    data = frames.PackFrame(arbitration_id, counters[j], modes[j], *raw[j])
                    transport.Send(arbitration_id, data, now)
                    sent[j] = True
                    buses[3, bus] += command_bits
                buses[2, bus] = now
            except (can.CanError, OSError):
                buses[0, bus] = 1.0
                buses[1, bus] = now + config.bus_off_backoff
                status[up, bus] = 0.0
        sent = np.array(sent)
        joints[1, sent] = np.array(counters)[sent]
        joints[2, sent] = 1.0
        if estop_frames > 0:
            book[0] -= 1
        book[2] += 1
        state.get_mutable_discrete_state(self._book_index).SetFromVector(everything)
        state.get_mutable_discrete_state(self._bus_status_index).SetFromVector(status.ravel())
        return EventStatus.Succeeded()

    def _Receive(self, context, state):
        now = context.get_time()
        config = self.config
        x = context.get_discrete_state(self._joint_state_index).get_value()
        tau = context.get_discrete_state(self._tau_index).get_value()
        latency = context.get_discrete_state(self._latency_index).get_value().copy()
        safe_mode = context.get_discrete_state(self._safe_mode_index).get_value()[0]
        everything = context.get_discrete_state(self._book_index).get_value().copy()
        joints, buses, book = _views(everything)
        status = context.get_discrete_state(self._bus_status_index).get_value().reshape(len(BUS_STATUS_ROWS), -1)
        status = status.copy()
        lost, rejected, faulty = _LOST, _REJECTED, _FAULTY
        n = NUM_JOINTS
        # The per-frame work runs on Python lists (numpy's per-element access costs more than the decoding).
        received, answered = [False] * n, [False] * n  # answered: a frame came for the JointState, valid or not
        sent, drive_statuses = joints[1].astype(int).tolist(), joints[3].tolist()
        positions, velocities, torques = x[:n].tolist(), x[n:].tolist(), tau.tolist()
        estop_seen = False
        if int(book[2]) % self._cycles_per_second == 0:
            buses[4] = 0.0
        for bus, transport in enumerate(self.transports):
            if buses[0, bus]:
                continue
            try:
                messages = transport.Receive(now)
            except (can.CanError, OSError):
                buses[0, bus] = 1.0
                buses[1, bus] = now + config.bus_off_backoff
                status[_UP, bus] = 0.0
                continue
            bits, rejected_here, answered_here = 0, 0, False
            for message in messages:
                data = message.data
                bits += frames.FrameBits(len(data))
                kind = frames.FrameKind(message.arbitration_id)
                try:
                    if kind is None or kind[0] == "command":
                        raise frames.FrameError("id", f"frame 0x{message.arbitration_id:03X} is not for the host")
                    name, node = kind
                    if name == "emergency_stop":
                        _, command = frames.DecodeEmergencyStop(data)
                        estop_seen |= command == frames.ESTOP_STOP
                        continue
                    j = _joint(bus, node)
                    if name == "state":
                        answered[j] = True
                        counter, drive_status, position, velocity, torque = frames.DecodeState(
                            message.arbitration_id, data
                        )
                        if received[j] or counter != sent[j]:
                            raise frames.FrameError("counter", "a duplicate or late JointState")
                        received[j] = answered_here = True
                        positions[j], velocities[j], torques[j] = position, velocity, torque
                        drive_statuses[j] = drive_status
                    elif name == "diagnostics":
                        drive_statuses[j] = frames.DecodeDiagnostics(message.arbitration_id, data)[1]
                    else:
                        drive_statuses[j] = frames.DecodeHeartbeat(message.arbitration_id, data)[1]
                except frames.FrameError as error:
                    rejected_here += 1
                    status[_REJECTED_BY[error.reason], bus] += 1.0
            buses[3, bus] += bits
            if answered_here:
                latency[bus] = now - buses[2, bus]
            if rejected_here:
                status[rejected, bus] += rejected_here
                buses[4, bus] += rejected_here
                if buses[4, bus] > config.rejected_frames_per_second_fault:
                    status[faulty, bus] = 1.0
        x = np.array(positions + velocities)
        tau = np.array(torques)
        joints[3] = drive_statuses
        received, answered = np.array(received), np.array(answered)
        status[lost] += ((joints[2] > 0) & ~answered).reshape(NUM_BUSES, NODES_PER_BUS).sum(axis=1)
        joints[0] = np.where(received, 0.0, joints[0] + 1.0)
        joints[2] = 0.0
        health = np.full(n, HEALTH_OK, dtype=float)
        health[joints[0] >= config.degraded_after_missed] = HEALTH_DEGRADED
        health[joints[0] >= config.stale_after_missed] = HEALTH_STALE
        # Until the reset frames have gone out, the drives still report the E-stop they are being released from.
        resetting = book[0] > 0 and book[1] == frames.ESTOP_RESET
        drive_fault = joints[3] != frames.DRIVE_OPERATIONAL
        if resetting:
            drive_fault &= joints[3] != frames.DRIVE_EMERGENCY_STOP
        health[drive_fault] = HEALTH_FAULT
        health.reshape(NUM_BUSES, NODES_PER_BUS)[status[faulty] > 0] = HEALTH_FAULT
        drive_stopped = (joints[3] == frames.DRIVE_EMERGENCY_STOP).any() and not resetting
        if estop_seen or drive_stopped:
            if safe_mode != EMERGENCY_STOP:
                book[0], book[1] = config.emergency_stop_repeats, frames.ESTOP_STOP
            safe_mode = EMERGENCY_STOP
        elif safe_mode == NORMAL and (health >= HEALTH_STALE).any():
            safe_mode = SAFE_MODE
        state.get_mutable_discrete_state(self._joint_state_index).SetFromVector(x)
        state.get_mutable_discrete_state(self._tau_index).SetFromVector(tau)
        state.get_mutable_discrete_state(self._latency_index).SetFromVector(latency)
        state.get_mutable_discrete_state(self._health_index).SetFromVector(health)
        state.get_mutable_discrete_state(self._safe_mode_index).SetFromVector([safe_mode])
        state.get_mutable_discrete_state(self._book_index).SetFromVector(everything)
        state.get_mutable_discrete_state(self._bus_status_index).SetFromVector(status.ravel())
        return EventStatus.Succeeded()

    # Figures for the run's metrics.
    def Counters(self, context) -> dict:
        """The host's counts per bus (BUS_STATUS_ROWS): frames lost, rejected (and by reason), and the largest bus
        load of a cycle."""
        status = context.get_discrete_state(self._bus_status_index).get_value().reshape(len(BUS_STATUS_ROWS), -1)
        return {row: status[i].copy() for i, row in enumerate(BUS_STATUS_ROWS)}
