"""Generated bad frames from outside, on python-can's virtual buses, into the host interface and the drive nodes.

A node of the test's own on each bus sends what Hypothesis generates between two events of the system under test
(the host's transmit and receive of one cycle; the drives' first tick), as a faulty or foreign device on the bus
would: frames of another length, with one bit flipped or another CRC byte, with a mode, status or command no frame
defines (and a valid CRC), under IDs no frame has (or, at the host, under a JointCommand's), JointStates that echo
another counter, repeated frames; and valid frames with values anywhere in their ranges. Each bad frame must be
dropped and counted under its reason (hosc.can.frames.REJECT_REASONS), the valid ones taken, nothing raise and every
output stay finite. Arbitrary frames (any ID, any bytes) must be counted once each at most, the reasons adding up to
the total. Nothing is simulated but those events.
"""

import uuid

import can
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pydrake.systems.analysis import Simulator

from hosc.actuators.sea import MODE_FREEZE, SeaParameters
from hosc.can import frames
from hosc.can.config import CanConfig
from hosc.can.drive_nodes import CanDriveNodes
from hosc.can.host_interface import BUS_STATUS_ROWS, CanInterface
from hosc.can.transport import CanTransport
from hosc.model.naming import JOINTS, LEGS

NODES_PER_BUS = len(frames.NODES)
POSITIONS = st.floats(*frames.POSITION_RANGE)
VELOCITIES = st.floats(*frames.VELOCITY_RANGE)
TORQUES = st.floats(*frames.TORQUE_RANGE)
COUNTERS = st.integers(0, 15)
STATUSES = st.integers(0, len(frames.DRIVE_STATUSES) - 1)
UNKNOWN_IDS = st.integers(0, 0x7FF).filter(lambda arbitration_id: frames.FrameKind(arbitration_id) is None)
# Any frame at all: any 11-bit ID, up to 8 data bytes (classic CAN) and sometimes more (as CAN FD carries).
ARBITRARY_FRAMES = st.tuples(st.integers(0, len(LEGS) - 1), st.integers(0, 0x7FF), st.binary(max_size=16))


class _Buses:
    """Four virtual buses (LF, RF, LH, RH): the system's transports, and the test's node on each bus."""

    def __init__(self):
        tag = uuid.uuid4().hex[:8]
        channels = [f"fuzz_{tag}_{leg}" for leg in LEGS]
        self.transports = [
            CanTransport(interface="virtual", channel=channel, bitrate=frames.BITRATE, bus=bus)
            for bus, channel in enumerate(channels)
        ]
        self.nodes = [can.Bus(interface="virtual", channel=channel, preserve_timestamps=True) for channel in channels]

    def Send(self, bus: int, arbitration_id: int, data: bytes) -> None:
        self.nodes[bus].send(can.Message(arbitration_id=arbitration_id, data=data, is_extended_id=False))

    def Read(self) -> list[tuple[int, can.Message]]:
        """What the system sent since the last call, by bus."""
        received = []
        for bus, node in enumerate(self.nodes):
            while (message := node.recv(timeout=0.0)) is not None:
                received.append((bus, message))
        return received

    def Close(self) -> None:
        for node in self.nodes:
            node.shutdown()


@pytest.fixture(scope="module")
def host():
    buses = _Buses()
    system = CanInterface(CanConfig(), buses.transports)
    yield system, buses
    system.Close()
    buses.Close()


@pytest.fixture(scope="module")
def drives():
    buses = _Buses()
    system = CanDriveNodes([SeaParameters()] * len(JOINTS), CanConfig(), buses.transports)
    yield system, buses
    system.Close()
    buses.Close()


def _joint(bus: int, node: int) -> int:
    return bus * NODES_PER_BUS + node - 1


def _host_cycle_start(system: CanInterface, buses: _Buses):
    """A fresh context simulated through the host's first transmit: (simulator, the counter sent to each joint)."""
    context = system.CreateDefaultContext()
    for name in ("tau_desired", "q_desired", "v_desired", "joint_mode"):
        system.GetInputPort(name).FixValue(context, np.zeros(len(JOINTS)))
    simulator = Simulator(system, context)
    simulator.Initialize()
    buses.Read()
    simulator.AdvanceTo(system.transmit_offset + 1e-6)
    sent = {}
    for bus, message in buses.Read():
        kind, node = frames.FrameKind(message.arbitration_id)
        assert kind == "command"
        sent[_joint(bus, node)] = frames.DecodeCommand(message.arbitration_id, message.data)[0]
    assert sorted(sent) == list(range(len(JOINTS)))
    return simulator, sent


def _host_counts(system: CanInterface, context) -> dict[str, np.ndarray]:
    status = system.GetOutputPort("bus_status").Eval(context).reshape(len(BUS_STATUS_ROWS), -1)
    return {row: status[i] for i, row in enumerate(BUS_STATUS_ROWS)}


def _assert_finite_outputs(system, context) -> None:
    for i in range(system.num_output_ports()):
        port = system.get_output_port(i)
        assert np.isfinite(port.Eval(context)).all(), port.get_name()


@st.composite
def _valid_frame(draw, kind: str, node: int, counter=COUNTERS):
    """A valid frame of `kind` (state, diagnostics, heartbeat, command, emergency_stop) for node: (id, data)."""
    if kind == "emergency_stop":
        command = draw(st.sampled_from([frames.ESTOP_STOP, frames.ESTOP_RESET]))
        return frames.EMERGENCY_STOP_ID, frames.EncodeEmergencyStop(draw(COUNTERS), command)
    if kind == "heartbeat":
        return frames.HEARTBEAT_BASE_ID + node, frames.EncodeHeartbeat(node, draw(COUNTERS), draw(STATUSES))
    encode, base, nibble = {
        "state": (frames.EncodeState, frames.STATE_BASE_ID, STATUSES),
        "diagnostics": (frames.EncodeDiagnostics, frames.DIAGNOSTICS_BASE_ID, STATUSES),
        "command": (frames.EncodeCommand, frames.COMMAND_BASE_ID, st.integers(0, frames.NUM_MODES - 1)),
    }[kind]
    values = draw(POSITIONS), draw(VELOCITIES), draw(TORQUES)
    return base + node, encode(node, draw(counter), draw(nibble), *values)


@st.composite
def _broken(draw, reason: str, arbitration_id: int, data: bytes):
    """The valid frame (arbitration_id, data) broken in one way, for `reason`: (id, data)."""
    data = bytearray(data)
    if reason == "length":
        if draw(st.booleans()):
            return arbitration_id, bytes(data[: draw(st.integers(0, len(data) - 1))])
        return arbitration_id, bytes(data + draw(st.binary(min_size=1, max_size=8)))
    if reason == "crc":
        # The CRC catches every single flipped bit (hosc/can/frames.py), and any other CRC byte.
        if draw(st.booleans()):
            bit = draw(st.integers(0, 8 * len(data) - 1))
            data[bit // 8] ^= 1 << (bit % 8)
        else:
            data[0] = draw(st.integers(0, 255).filter(lambda crc: crc != data[0]))
        return arbitration_id, bytes(data)
    assert reason == "range"
    kind, _ = frames.FrameKind(arbitration_id)
    defined = {
        "emergency_stop": (frames.ESTOP_STOP, frames.ESTOP_RESET),
        "command": range(frames.NUM_MODES),
    }.get(kind, range(len(frames.DRIVE_STATUSES)))
    nibble = draw(st.integers(0, 15).filter(lambda value: value not in defined))
    data[1] = (data[1] & 0x0F) | nibble << 4
    data[0] = frames.FrameCrc(arbitration_id, bytes(data[1:]))
    return arbitration_id, bytes(data)


@settings(max_examples=60)
@given(data=st.data())
def test_every_bad_frame_at_the_host_is_dropped_and_counted_by_its_reason(host, data):
    system, buses = host
    simulator, sent = _host_cycle_start(system, buses)
    context = simulator.get_context()
    outgoing, expected = [], np.zeros((len(frames.REJECT_REASONS), len(LEGS)))
    answers = {}  # joint: (q, q_dot, tau) of its valid JointState
    for j in data.draw(st.sets(st.integers(0, len(JOINTS) - 1)), label="answered"):
        bus, node = divmod(j, NODES_PER_BUS)
        arbitration_id, payload = data.draw(_valid_frame("state", node + 1, counter=st.just(sent[j])))
        answers[j] = frames.DecodeState(arbitration_id, payload)[2:]
        outgoing.append((bus, arbitration_id, payload))
        for _ in range(data.draw(st.integers(0, 2), label="repeats")):
            outgoing.append((bus, arbitration_id, payload))  # a second JointState for the joint
            expected[frames.REJECT_REASONS.index("counter"), bus] += 1
    host_kinds = ["state", "diagnostics", "heartbeat", "emergency_stop"]
    for _ in range(data.draw(st.integers(0, 12), label="others")):
        bus = data.draw(st.integers(0, len(LEGS) - 1))
        node = data.draw(st.sampled_from(frames.NODES))
        reason = data.draw(st.sampled_from([None, *frames.REJECT_REASONS]), label="reason")
        if reason is None:  # a valid status frame (a drive's diagnostics, heartbeat, an E-stop)
            outgoing.append((bus, *data.draw(_valid_frame(data.draw(st.sampled_from(host_kinds[1:])), node))))
            continue
        if reason == "id":  # a frame the host takes nothing under: an unknown ID, or a JointCommand
            known = data.draw(st.booleans())
            arbitration_id = frames.COMMAND_BASE_ID + node if known else data.draw(UNKNOWN_IDS)
            outgoing.append((bus, arbitration_id, data.draw(st.binary(max_size=8))))
        elif reason == "counter":  # a JointState that echoes a counter the host did not send
            j = _joint(bus, node)
            counter = st.integers(0, 15).filter(lambda value, j=j: value != sent[j])
            outgoing.append((bus, *data.draw(_valid_frame("state", node, counter=counter))))
        else:
            frame = data.draw(_valid_frame(data.draw(st.sampled_from(host_kinds)), node))
            outgoing.append((bus, *data.draw(_broken(reason, *frame))))
        expected[frames.REJECT_REASONS.index(reason), bus] += 1
    for bus, arbitration_id, payload in data.draw(st.permutations(outgoing), label="order"):
        buses.Send(bus, arbitration_id, payload)
    simulator.AdvanceTo(system.receive_offset + 1e-6)

    counts = _host_counts(system, context)
    for i, reason in enumerate(frames.REJECT_REASONS):
        np.testing.assert_array_equal(counts[f"rejected_{reason}"], expected[i], err_msg=reason)
    np.testing.assert_array_equal(counts["frames_rejected"], expected.sum(axis=0))
    x = system.GetOutputPort("joint_state").Eval(context)
    tau = system.GetOutputPort("tau_measured").Eval(context)
    for j in range(len(JOINTS)):
        q, q_dot, tau_j = answers.get(j, (0.0, 0.0, 0.0))  # unanswered: the state held from the start
        np.testing.assert_array_equal([x[j], x[len(JOINTS) + j], tau[j]], [q, q_dot, tau_j])
    _assert_finite_outputs(system, context)


@settings(max_examples=60)
@given(incoming=st.lists(ARBITRARY_FRAMES, max_size=30))
def test_arbitrary_frames_at_the_host_are_each_counted_once_at_most_under_one_reason(host, incoming):
    system, buses = host
    simulator, _ = _host_cycle_start(system, buses)
    for bus, arbitration_id, payload in incoming:
        buses.Send(bus, arbitration_id, payload)
    simulator.AdvanceTo(system.receive_offset + 1e-6)
    context = simulator.get_context()
    counts = _host_counts(system, context)
    by_reason = sum(counts[f"rejected_{reason}"] for reason in frames.REJECT_REASONS)
    np.testing.assert_array_equal(counts["frames_rejected"], by_reason)
    sent_per_bus = np.bincount([bus for bus, _, _ in incoming], minlength=len(LEGS))
    assert (counts["frames_rejected"] <= sent_per_bus).all()
    x = system.GetOutputPort("joint_state").Eval(context)
    assert (np.abs(x[: len(JOINTS)]) <= max(map(abs, frames.POSITION_RANGE))).all()
    _assert_finite_outputs(system, context)


def _drives_tick(system: CanDriveNodes, buses: _Buses, outgoing) -> object:
    """A fresh context with the frames on the buses, simulated through the drives' first tick."""
    context = system.CreateDefaultContext()
    system.GetInputPort("joint_state").FixValue(context, np.zeros(2 * len(JOINTS)))
    simulator = Simulator(system, context)
    simulator.Initialize()
    for bus, arbitration_id, payload in outgoing:
        buses.Send(bus, arbitration_id, payload)
    simulator.AdvanceTo(0.5 * system.period)
    buses.Read()  # the drives' answers
    return simulator.get_context()


@settings(max_examples=60)
@given(data=st.data())
def test_every_bad_frame_at_the_drives_is_dropped_and_counted_by_its_reason(drives, data):
    system, buses = drives
    outgoing, expected = [], np.zeros((len(frames.REJECT_REASONS), len(JOINTS)))
    modes = np.full(len(JOINTS), float(MODE_FREEZE))  # until its first command a drive holds FREEZE
    for j in data.draw(st.sets(st.integers(0, len(JOINTS) - 1)), label="commanded"):
        bus, node = divmod(j, NODES_PER_BUS)
        arbitration_id, payload = data.draw(_valid_frame("command", node + 1))
        modes[j] = frames.DecodeCommand(arbitration_id, payload)[1]
        outgoing.append((bus, arbitration_id, payload))
        for _ in range(data.draw(st.integers(0, 2), label="repeats")):
            outgoing.append((bus, arbitration_id, payload))  # the same command again: a duplicate
            expected[frames.REJECT_REASONS.index("counter"), j] += 1
    for _ in range(data.draw(st.integers(0, 12), label="others")):
        bus = data.draw(st.integers(0, len(LEGS) - 1))
        node = data.draw(st.sampled_from(frames.NODES))
        reason = data.draw(st.sampled_from([None, "length", "crc", "range", "id"]), label="reason")
        if reason is None:  # the other drives' traffic (passed over), or an E-stop
            kind = data.draw(st.sampled_from(["state", "diagnostics", "heartbeat", "emergency_stop"]))
            outgoing.append((bus, *data.draw(_valid_frame(kind, node))))
            continue
        kind = data.draw(st.sampled_from(["command", "emergency_stop"]))
        if reason == "id":
            outgoing.append((bus, data.draw(UNKNOWN_IDS), data.draw(st.binary(max_size=8))))
            kind = "unknown"
        else:
            outgoing.append((bus, *data.draw(_broken(reason, *data.draw(_valid_frame(kind, node))))))
        # A frame for no one node counts on the first node of its bus.
        expected[frames.REJECT_REASONS.index(reason), _joint(bus, node if kind == "command" else 1)] += 1
    context = _drives_tick(system, buses, data.draw(st.permutations(outgoing), label="order"))

    counts = system.Counters(context)
    for i, reason in enumerate(frames.REJECT_REASONS):
        np.testing.assert_array_equal(counts[f"rejected_{reason}"], expected[i], err_msg=reason)
    np.testing.assert_array_equal(counts["frames_rejected"], expected.sum(axis=0))
    np.testing.assert_array_equal(system.HeldModes(context), modes)
    _assert_finite_outputs(system, context)


@settings(max_examples=60)
@given(incoming=st.lists(ARBITRARY_FRAMES, max_size=30))
def test_arbitrary_frames_at_the_drives_are_each_counted_once_at_most_under_one_reason(drives, incoming):
    system, buses = drives
    context = _drives_tick(system, buses, incoming)
    counts = system.Counters(context)
    by_reason = sum(counts[f"rejected_{reason}"] for reason in frames.REJECT_REASONS)
    np.testing.assert_array_equal(counts["frames_rejected"], by_reason)
    per_bus = counts["frames_rejected"].reshape(len(LEGS), NODES_PER_BUS).sum(axis=1)
    assert (per_bus <= np.bincount([bus for bus, _, _ in incoming], minlength=len(LEGS))).all()
    _assert_finite_outputs(system, context)
