"""Simulated joint drives on the far side of the four CAN buses, running the series elastic actuators' loops."""

import can
import numpy as np
from pydrake.systems.framework import EventStatus, LeafSystem

from hosc.actuators.sea import MODE_DISABLE, MODE_FREEZE, SeaDriveLoops, SeaParameters
from hosc.can import frames
from hosc.can.config import CanConfig
from hosc.model.naming import JOINT_TYPES, LEGS, NUM_JOINTS

NUM_BUSES = len(LEGS)
NODES_PER_BUS = len(JOINT_TYPES)
DIAGNOSTICS_PERIOD = 0.020  # s, 50 Hz per drive
HEARTBEAT_PERIOD = 0.050  # s, 20 Hz per drive
# The bookkeeping rows, per joint: [tick of the last valid command, its counter (-1: none yet), status, rejected,
# lost, E-stop latched], then the rejected frames by reason (frames.REJECT_REASONS), which add up to `rejected`.
BOOK_ROWS = 6 + len(frames.REJECT_REASONS)
_REJECTED_BY = {reason: 6 + i for i, reason in enumerate(frames.REJECT_REASONS)}


class CanDriveNodes(LeafSystem):
    """The twelve joint drives as CAN nodes (three per bus, one bus per leg, Sec. VIII-A), in one system.

    .. pydrake_system::

        name: CanDriveNodes
        input_ports:
        - joint_state
        output_ports:
        - tau_spring
        - tau_measured
        - gear_state
        - drive_status

    Every drive period (1 kHz, offset 0: the ticks of SeaActuatorBank) each node reads the frames that reached it,
    then runs one step of the series elastic actuator's model and loops (SeaDriveLoops, the same step as
    SeaActuatorBank's) on the plant's joint_state [q; q_dot] with its held command, and replies:

    - JointCommand (validated: length, CRC, range; a repeated counter is dropped as a duplicate): held as the
      joint's command; the node answers with one JointState (its encoder, q_dot, its spring-deflection torque
      sensor, the echoed counter, its status) sampled at this tick; the other drives' frames are passed over, and
      a frame under an ID no frame has is dropped;
    - EmergencyStop stop latches FREEZE on every node of the bus until an EmergencyStop reset;
    - watchdog: no valid command for watchdog_freeze (10 ms) freezes the drive (gear velocity 0), for
      watchdog_disable (100 ms) disables it (no motor torque); valid commands return it to operation;
    - DriveDiagnostics every 20 ms and Heartbeat every 50 ms, staggered over the nodes so that no host cycle
      carries two of a kind on one bus (the bus load of hosc/can/frames.py's table stays below half the bus).

    Until its first command a drive holds FREEZE. tau_spring (to the plant), tau_measured and gear_state are
    SeaActuatorBank's; drive_status (12) is the status each drive reports (hosc.can.frames.DRIVE_STATUSES).
    Frames the nodes reject (bad frames, duplicates, unknown IDs) are counted by reason, and those they miss
    (commands that did not come within a command_period) too (Counters); a frame that is for no one node (an
    EmergencyStop, an unknown ID) counts on the first node of its bus.
    """

    def __init__(
        self,
        parameters: list[SeaParameters],
        config: CanConfig,
        transports: list,
        *,
        period: float = 0.001,
        command_period: float = 0.0025,
        initial_joints: np.ndarray | None = None,
        initial_torques: np.ndarray | None = None,
    ):
        super().__init__()
        if len(parameters) != NUM_JOINTS:
            raise ValueError(f"parameters has {len(parameters)} entries; it must have {NUM_JOINTS}")
        if len(transports) != NUM_BUSES:
            raise ValueError(f"transports has {len(transports)} entries; it must have {NUM_BUSES} (LF, RF, LH, RH)")
        self.loops = SeaDriveLoops(parameters, period=period)
        self.config = config
        self.transports = list(transports)
        self.period = period
        self.command_period = command_period
        self._freeze_ticks = round(config.watchdog_freeze / period)
        self._disable_ticks = round(config.watchdog_disable / period)
        self._diagnostics_ticks = max(1, round(DIAGNOSTICS_PERIOD / period))
        self._heartbeat_ticks = max(1, round(HEARTBEAT_PERIOD / period))
        nodes = np.arange(NODES_PER_BUS)
        self._diagnostics_phase = (nodes * self._diagnostics_ticks) // NODES_PER_BUS
        self._heartbeat_phase = (nodes * self._heartbeat_ticks) // NODES_PER_BUS
        self.closed = False

        n = NUM_JOINTS
        self._joint_state = self.DeclareVectorInputPort("joint_state", 2 * n)
        # At rest by default, as SeaActuatorBank (initial_joints, initial_torques).
        gear, estimate, tau_spring, tau_measured = self.loops.DefaultState(initial_joints, initial_torques)
        self._gear_index = self.DeclareDiscreteState(gear)
        self._estimate_index = self.DeclareDiscreteState(estimate)
        self._tau_spring_index = self.DeclareDiscreteState(tau_spring)
        self._tau_measured_index = self.DeclareDiscreteState(tau_measured)
        # The held command [mode; q_des; q_dot_des; tau_des], FREEZE until the first command.
        command = np.zeros((4, n))
        command[0] = MODE_FREEZE
        self._command_index = self.DeclareDiscreteState(command.ravel())
        self._book_index = self.DeclareDiscreteState(self.InitialBook().ravel())
        self._status_index = self.DeclareDiscreteState(n)
        self.DeclareInitializationUnrestrictedUpdateEvent(self._Initialize)
        self.DeclarePeriodicUnrestrictedUpdateEvent(period, 0.0, self._Tick)
        self.DeclareStateOutputPort("tau_spring", self._tau_spring_index)
        self.DeclareStateOutputPort("tau_measured", self._tau_measured_index)
        self.DeclareStateOutputPort("gear_state", self._gear_index)
        self.DeclareStateOutputPort("drive_status", self._status_index)

    def SetGearState(
        self, context, phi_g: np.ndarray, q: np.ndarray | None = None, tau_preload: np.ndarray | None = None
    ) -> None:
        """Initial gear angles, as SeaActuatorBank.SetGearState."""
        gear, estimate, tau_spring, tau_measured = self.loops.InitialState(phi_g, q, tau_preload)
        context.get_mutable_discrete_state(self._gear_index).SetFromVector(gear)
        context.get_mutable_discrete_state(self._estimate_index).SetFromVector(estimate)
        context.get_mutable_discrete_state(self._tau_spring_index).SetFromVector(tau_spring)
        context.get_mutable_discrete_state(self._tau_measured_index).SetFromVector(tau_measured)

    @staticmethod
    def InitialBook() -> np.ndarray:
        """The bookkeeping (BOOK_ROWS x 12) before the first frame: no command yet."""
        book = np.zeros((BOOK_ROWS, NUM_JOINTS))
        book[1] = -1.0
        return book

    def Counters(self, context) -> dict:
        """The drives' counts per joint: frames rejected (and by reason, `rejected_<reason>`), and commands
        missed."""
        book = context.get_discrete_state(self._book_index).get_value().reshape(BOOK_ROWS, -1)
        counts = {"frames_rejected": book[3].copy(), "frames_lost": book[4].copy()}
        counts.update({f"rejected_{reason}": book[row].copy() for reason, row in _REJECTED_BY.items()})
        return counts

    def HeldModes(self, context) -> np.ndarray:
        """The joint mode of each drive's last valid command (JOINT_MODES indices)."""
        return context.get_discrete_state(self._command_index).get_value()[:NUM_JOINTS].copy()

    def Close(self) -> None:
        if not self.closed:
            for transport in self.transports:
                transport.Close()
            self.closed = True

    def _Initialize(self, context, state):
        for transport in self.transports:
            transport.Drain()
        return EventStatus.Succeeded()

    def _Tick(self, context, state):
        now = context.get_time()
        tick = round(now / self.period)
        command = context.get_discrete_state(self._command_index).get_value().reshape(4, -1).copy()
        book = context.get_discrete_state(self._book_index).get_value().reshape(BOOK_ROWS, -1).copy()
        reply = self.ReceiveCommands(now, tick, command, book)
        status, modes = self.Watchdog(tick, command, book)
        n = NUM_JOINTS
        x = self._joint_state.Eval(context)
        q, qd = x[:n], x[n:]
        gear, x_hat, tau_spring, tau_measured = self.loops.Step(
            q,
            qd,
            command[3],
            command[1],
            command[2],
            modes,
            context.get_discrete_state(self._gear_index).get_value(),
            context.get_discrete_state(self._estimate_index).get_value(),
        )
        self.SendReplies(now, tick, reply, status, q, qd, tau_measured, gear)
        state.get_mutable_discrete_state(self._gear_index).SetFromVector(gear)
        state.get_mutable_discrete_state(self._estimate_index).SetFromVector(x_hat)
        state.get_mutable_discrete_state(self._tau_spring_index).SetFromVector(tau_spring)
        state.get_mutable_discrete_state(self._tau_measured_index).SetFromVector(tau_measured)
        state.get_mutable_discrete_state(self._command_index).SetFromVector(command.ravel())
        state.get_mutable_discrete_state(self._book_index).SetFromVector(book.ravel())
        state.get_mutable_discrete_state(self._status_index).SetFromVector(status)
        return EventStatus.Succeeded()

    # The parts of a tick (separate so that hosc-bench can time the CAN work without the SEA step).
    def ReceiveCommands(self, now: float, tick: int, command: np.ndarray, book: np.ndarray) -> np.ndarray:
        """Reads every bus; updates the held command (4 x 12) and the book (BOOK_ROWS x 12) in place.

        Returns, per joint, the counter of the command to answer this tick (-1: none).
        """
        reply = [-1] * NUM_JOINTS
        last_counter = book[1].astype(int).tolist()
        updates = []  # (joint, mode, position, velocity, torque), applied at once below
        for bus, transport in enumerate(self.transports):
            try:
                messages = transport.Receive(now)
            except (can.CanError, OSError):
                continue
            for message in messages:
                kind = frames.FrameKind(message.arbitration_id)
                if kind is not None and kind[0] not in ("command", "emergency_stop"):
                    continue  # the other drives' traffic
                # A frame for no one node (an EmergencyStop, an unknown ID) counts on the first node of its bus.
                j = bus * NODES_PER_BUS + (kind[1] - 1 if kind is not None and kind[0] == "command" else 0)
                try:
                    if kind is None:
                        raise frames.FrameError("id", f"no frame has the ID 0x{message.arbitration_id:03X}")
                    if kind[0] == "emergency_stop":
                        _, stop_or_reset = frames.DecodeEmergencyStop(message.data)
                        book[5, bus * NODES_PER_BUS : (bus + 1) * NODES_PER_BUS] = stop_or_reset == frames.ESTOP_STOP
                        continue
                    counter, mode, position, velocity, torque = frames.DecodeCommand(
                        message.arbitration_id, message.data
                    )
                    if counter == last_counter[j]:
                        raise frames.FrameError("counter", "a repeated command")
                except frames.FrameError as error:
                    book[3, j] += 1.0
                    book[_REJECTED_BY[error.reason], j] += 1.0
                    continue
                if last_counter[j] >= 0:
                    # Commands missed since the last valid one, from the time between them (the 4-bit counter
                    # alone cannot tell a gap of 16 from none).
                    book[4, j] += max(0, round((tick - book[0, j]) * self.period / self.command_period) - 1)
                last_counter[j] = reply[j] = counter
                updates.append((j, mode, position, velocity, torque))
        if updates:
            joints, *values = zip(*updates, strict=True)
            command[:, joints] = values
            book[0, joints] = tick
            book[1] = last_counter
        return np.array(reply)

    def Watchdog(self, tick: int, command: np.ndarray, book: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(status, effective mode) per joint after the watchdog and the E-stop latch; stores status in book."""
        silent = tick - book[0]
        status = np.full(NUM_JOINTS, frames.DRIVE_OPERATIONAL, dtype=float)
        modes = np.rint(command[0]).astype(int)
        frozen = silent >= self._freeze_ticks
        disabled = silent >= self._disable_ticks
        status[frozen], modes[frozen] = frames.DRIVE_WATCHDOG_FREEZE, MODE_FREEZE
        status[disabled], modes[disabled] = frames.DRIVE_WATCHDOG_DISABLE, MODE_DISABLE
        stopped = book[5] > 0
        status[stopped], modes[stopped] = frames.DRIVE_EMERGENCY_STOP, MODE_FREEZE
        book[2] = status
        return status, modes

    def SendReplies(self, now, tick, reply, status, q, qd, tau_measured, gear) -> None:
        """JointState answers (sampled at this tick), and the diagnostics and heartbeats that are due."""
        n = NUM_JOINTS
        diagnostics = ((tick - self._diagnostics_phase) % self._diagnostics_ticks == 0).tolist()
        heartbeat = ((tick - self._heartbeat_phase) % self._heartbeat_ticks == 0).tolist()
        if (reply >= 0).any():
            raw = frames.QuantizeJoints(self.loops.MeasureJoints(q), qd, tau_measured)
        statuses, replies = status.astype(int).tolist(), reply.tolist()
        for bus, transport in enumerate(self.transports):
            try:
                for index in range(NODES_PER_BUS):
                    j, node = bus * NODES_PER_BUS + index, index + 1
                    drive_status = statuses[j]
                    if replies[j] >= 0:
                        arbitration_id = frames.STATE_BASE_ID + node
                        data = frames.PackFrame(arbitration_id, replies[j], drive_status, *raw[j])
                        transport.Send(arbitration_id, data, now)
                    if diagnostics[index]:
                        data = frames.EncodeDiagnostics(
                            node,
                            (tick // self._diagnostics_ticks) % 16,
                            drive_status,
                            frames.Saturate(float(gear[j]), frames.POSITION_RANGE),
                            frames.Saturate(float(gear[n + j]), frames.VELOCITY_RANGE),
                            frames.Saturate(float(gear[3 * n + j]), frames.TORQUE_RANGE),
                        )
                        transport.Send(frames.DIAGNOSTICS_BASE_ID + node, data, now)
                    if heartbeat[index]:
                        data = frames.EncodeHeartbeat(node, (tick // self._heartbeat_ticks) % 16, drive_status)
                        transport.Send(frames.HEARTBEAT_BASE_ID + node, data, now)
            except (can.CanError, OSError):
                continue  # a drive on a bus that is off cannot answer
