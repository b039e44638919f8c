"""Transports of the CAN path: one end of one bus through python-can, a log writer, and a seeded fault injector.

The bus is a side channel outside Drake's context: the host (hosc/can/host_interface.py) and the drive nodes
(hosc/can/drive_nodes.py) send and receive in their update events, which run at distinct instants of simulated
time (explicit offsets), so the order of every send and receive is fixed. Every call carries the simulated time
`now`, which stamps the frames (and the log) and drives the fault injector, so nothing depends on the wall clock.

python-can's `virtual` interface delivers a frame to the other ends of its channel inside `send`, so a frame sent
at one instant is received at the next event of the other side: lock-step, as the tests need. On a real interface
(socketcan, pcan, kvaser, ...) frames arrive when the hardware delivers them.
"""

import can
import numpy as np

from hosc.can import frames
from hosc.can.config import CAN_DRIVE_FAULTS as DRIVE_FAULTS
from hosc.can.config import CAN_HOST_FAULTS as HOST_FAULTS
from hosc.can.config import CanFaultConfig
from hosc.model.naming import JOINT_TYPES, LEGS


class CanLog:
    """Every frame of a run in one python-can log file (.asc or .blf, by its suffix), stamped with simulated time.

    The channel of a logged frame is its bus (0 to 3: LF, RF, LH, RH); python-can's LogReader and player read it
    back and cantools decodes it with models/can/starleth.dbc.
    """

    def __init__(self, filename: str):
        self.filename = filename
        self._writer = can.Logger(filename)

    def Write(self, bus: int, arbitration_id: int, data: bytes, now: float, *, is_rx: bool) -> None:
        self._writer.on_message_received(
            can.Message(
                timestamp=now,
                arbitration_id=arbitration_id,
                is_extended_id=False,
                data=data,
                channel=bus,
                is_rx=is_rx,
            )
        )

    def Close(self) -> None:
        self._writer.stop()


class CanTransport:
    """One end of one CAN bus through python-can (`interface`, `channel`), for the host or the drives."""

    def __init__(self, *, interface: str, channel: str, bitrate: int, bus: int, log: CanLog | None = None):
        self.interface, self.channel, self.bitrate, self.bus = interface, channel, bitrate, bus
        self._log = log
        self._handle = None
        self._Open()

    def _Open(self) -> None:
        options = {"preserve_timestamps": True} if self.interface == "virtual" else {"bitrate": self.bitrate}
        self._handle = can.Bus(interface=self.interface, channel=self.channel, **options)

    def Send(self, arbitration_id: int, data: bytes, now: float) -> None:
        """Sends one classic frame; raises can.CanOperationError when the bus is off or closed."""
        if self._handle is None:
            raise can.CanOperationError(f"bus {self.channel} is closed")
        self._handle.send(can.Message(timestamp=now, arbitration_id=arbitration_id, is_extended_id=False, data=data))
        if self._log is not None:
            self._log.Write(self.bus, arbitration_id, data, now, is_rx=False)

    def Receive(self, now: float) -> list[can.Message]:
        """Every frame that has arrived, oldest first; raises can.CanOperationError when the bus is off or closed."""
        if self._handle is None:
            raise can.CanOperationError(f"bus {self.channel} is closed")
        received = []
        while (message := self._handle.recv(timeout=0.0)) is not None:
            if not message.is_error_frame:
                received.append(message)
        if self._log is not None:
            for message in received:
                self._log.Write(self.bus, message.arbitration_id, bytes(message.data), now, is_rx=True)
        return received

    def Reopen(self, now: float) -> None:
        """Shuts the bus down and opens it again (after a bus-off); raises can.CanOperationError on failure."""
        self.Close()
        self._Open()

    def Drain(self) -> None:
        """Discards whatever has arrived (frames of an earlier run of the same system)."""
        if self._handle is not None:
            while self._handle.recv(timeout=0.0) is not None:
                pass

    def Close(self) -> None:
        if self._handle is not None:
            self._handle.shutdown()
            self._handle = None


def _target(fault: CanFaultConfig) -> tuple[int, int]:
    """(bus, node) of a fault's joint."""
    leg, joint_type = fault.joint.split("_")
    return LEGS.index(leg), JOINT_TYPES.index(joint_type) + 1


class FaultInjectingTransport:
    """A transport with faults injected at known simulated times, seeded (hosc.scenario.CanFaultConfig).

    Frame faults act on the frames this end receives: `state_*` on the host's end (the joint's JointState),
    `command_*` on the drives' end (its JointCommand). `bus_off` takes the host's end off the bus over the window:
    sends raise can.CanOperationError (as python-can does for a bus in error state), nothing is received, and
    re-opening fails until the window ends. `emergency_stop` delivers one EmergencyStop frame at its start, as an
    E-stop node on the bus would, to both ends. A window of duration 0 affects only the first matching frame.
    """

    def __init__(self, inner: CanTransport, faults: list[CanFaultConfig], *, side: str, seed: int):
        self.inner = inner
        self.bus = inner.bus
        kinds = HOST_FAULTS if side == "host" else DRIVE_FAULTS
        self._faults = [
            (fault, _target(fault)[1]) for fault in faults if fault.kind in kinds and _target(fault)[0] == inner.bus
        ]
        self._seed = [seed, inner.bus, 0 if side == "host" else 1]
        self._Restart()

    def _Restart(self) -> None:
        # The faults are a side channel outside Drake's Context, like the bus itself; each run of the system
        # (Drain, at its initialization) replays them from the start, so a run is a function of its seed.
        self._done = [False] * len(self._faults)
        self._rng = np.random.default_rng(self._seed)

    def _Active(self, i: int, now: float) -> bool:
        fault = self._faults[i][0]
        if now < fault.start - 1e-12 or self._done[i]:
            return False
        if fault.duration == 0.0:
            return True
        return now < fault.start + fault.duration - 1e-12

    def _BusOff(self, now: float) -> bool:
        return any(f.kind == "bus_off" and self._Active(i, now) for i, (f, _) in enumerate(self._faults))

    def Send(self, arbitration_id: int, data: bytes, now: float) -> None:
        if self._BusOff(now):
            raise can.CanOperationError(f"bus {self.inner.channel} is bus-off (injected)")
        self.inner.Send(arbitration_id, data, now)

    def Receive(self, now: float) -> list[can.Message]:
        received = self.inner.Receive(now)
        if self._BusOff(now):
            return []
        for i, (fault, _) in enumerate(self._faults):
            if fault.kind == "emergency_stop" and self._Active(i, now):
                stop = frames.EncodeEmergencyStop(0, frames.ESTOP_STOP)
                received.append(
                    can.Message(timestamp=now, arbitration_id=frames.EMERGENCY_STOP_ID, is_extended_id=False, data=stop)
                )
                self._done[i] = True
        out = []
        for message in received:
            keep = True
            for i, (fault, node) in enumerate(self._faults):
                if fault.kind in ("bus_off", "emergency_stop") or not self._Active(i, now):
                    continue
                base = frames.STATE_BASE_ID if fault.kind.startswith("state") else frames.COMMAND_BASE_ID
                if message.arbitration_id != base + node or self._rng.random() >= fault.probability:
                    continue
                if fault.duration == 0.0:
                    self._done[i] = True
                keep = self._Corrupt(message, fault.kind)
            if keep:
                out.append(message)
        return out

    def _Corrupt(self, message: can.Message, kind: str) -> bool:
        """Applies a frame fault in place; False when the frame is lost."""
        if kind.endswith("_lost"):
            return False
        data = bytearray(message.data)
        if kind.endswith("_bit_flip"):
            bit = int(self._rng.integers(8 * len(data)))
            data[bit // 8] ^= 1 << (bit % 8)
        elif kind.endswith("_truncated"):
            data = data[:-1]
        elif kind.endswith("_out_of_range"):
            # An undefined status with a valid CRC: only the receiver's range check can catch it.
            data[1] = (data[1] & 0x0F) | 0xF0
            data[0] = frames.FrameCrc(message.arbitration_id, bytes(data[1:]))
        message.data = data
        message.dlc = len(data)
        return True

    def Reopen(self, now: float) -> None:
        if self._BusOff(now):
            raise can.CanOperationError(f"bus {self.inner.channel} is still bus-off (injected)")
        self.inner.Reopen(now)

    def Drain(self) -> None:
        self.inner.Drain()
        self._Restart()

    def Close(self) -> None:
        self.inner.Close()
