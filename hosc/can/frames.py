"""The CAN frames between the host and StarlETH's joint drives, and the struct codec of the 400 Hz path.

StarlETH's host talks to its drives over four parallel CAN buses (Hutter 2012, Sec. VIII-A); hosc puts one leg
on each bus (LF, RF, LH, RH), so every bus carries three drive nodes: 1 HAA, 2 HFE, 3 KFE. The frames use
CANopen-compatible 11-bit COB-IDs with payloads of hosc's own, described in `models/can/starleth.dbc`
(the reference for cantools and the tests; `tests/can/test_can_frames.py` proves this module bit-identical to it):

| frame | COB-ID | DLC | from, rate | payload (little-endian) |
|---|---|---|---|---|
| EmergencyStop | 0x000 | 2 | host, on demand | crc, counter:4, command:4 (1 stop, 2 reset) |
| JointState | 0x180 + n | 8 | drive, one per command | crc, counter:4, status:4, q i16, q_dot i16, tau i16 |
| JointCommand | 0x200 + n | 8 | host, 400 Hz | crc, counter:4, mode:4, q i16, q_dot i16, tau i16 |
| DriveDiagnostics | 0x280 + n | 8 | drive, 50 Hz | crc, counter:4, status:4, phi_g i16, phi_g_dot i16, tau_m i16 |
| Heartbeat | 0x700 + n | 2 | drive, 20 Hz | crc, counter:4, status:4 |

Scales: positions 1e-4 rad (+-3.2767 rad, the joints range over at most -2 to 2.6 rad), velocities 1e-3 rad/s
(+-32.8 rad/s against the drives' 12 rad/s), torques 1e-3 N m (+-32.8 N m against their 19 N m). The three
16-bit quantities, a 4-bit counter and a 4-bit mode or status leave one byte of the 8 for the check sum, so it is
a CRC-8 (CRC-8/AUTOSAR: polynomial 0x2F, initial value and final XOR 0xFF) over the COB-ID (two bytes,
little-endian) and the payload after it: it catches every single-bit and every odd number of flipped bits and
all bursts up to 8 bits, a frame sent under another node's ID, and it comes on top of CAN's own CRC-15 on the
wire. A JointState echoes the counter of the command it answers, which lets the host measure the latency.

Encoding raises ValueError naming the field, its value and its range; callers saturate physical values to the
field ranges first (`Saturate`). Decoding raises FrameError with the reason: `length`, `crc` or `range` (a mode,
status or command that no frame defines); the receivers add `id` (a frame they take nothing under) and `counter` (a
repeated command, a late or second JointState), and count every frame they drop by its reason (REJECT_REASONS).
"""

import struct
from importlib import resources

import numpy as np

from hosc.model.naming import JOINT_TYPES

EMERGENCY_STOP_ID = 0x000
STATE_BASE_ID = 0x180
COMMAND_BASE_ID = 0x200
DIAGNOSTICS_BASE_ID = 0x280
HEARTBEAT_BASE_ID = 0x700
NODES = tuple(range(1, len(JOINT_TYPES) + 1))  # node n drives joint type JOINT_TYPES[n - 1] of its bus's leg

# Drive states, reported in the status field of JointState, DriveDiagnostics and Heartbeat.
DRIVE_STATUSES = ("operational", "watchdog_freeze", "watchdog_disable", "emergency_stop")
DRIVE_OPERATIONAL, DRIVE_WATCHDOG_FREEZE, DRIVE_WATCHDOG_DISABLE, DRIVE_EMERGENCY_STOP = range(len(DRIVE_STATUSES))
ESTOP_STOP, ESTOP_RESET = 1, 2
NUM_MODES = 5  # hosc.actuators.sea.JOINT_MODES

POSITION_SCALE = 1e-4  # rad per bit
VELOCITY_SCALE = 1e-3  # rad/s per bit
TORQUE_SCALE = 1e-3  # N m per bit
# The int16 ranges times the scales, written as in the DBC file.
POSITION_RANGE = (-3.2768, 3.2767)  # rad
VELOCITY_RANGE = (-32.768, 32.767)  # rad/s
TORQUE_RANGE = (-32.768, 32.767)  # N m

BITRATE = 1_000_000  # bit/s, classic CAN's (and CANopen's) maximum

# Why a received frame is dropped, in the order the receivers check: its data length, its CRC, a mode, status or
# command no frame defines, an ID the receiver takes no frame under, a counter other than the one expected.
REJECT_REASONS = ("length", "crc", "range", "id", "counter")


class FrameError(ValueError):
    """A received frame that is dropped; reason is one of REJECT_REASONS."""

    def __init__(self, reason: str, message: str):
        super().__init__(message)
        self.reason = reason


def DbcFile() -> str:
    """Path of the DBC file that describes the frames (shipped with hosc)."""
    return str(resources.files("hosc.models").joinpath("can", "starleth.dbc"))


def LoadDatabase():
    """The frames as a cantools database (for logs, tools and the codec's tests; not used on the 400 Hz path)."""
    import cantools

    return cantools.database.load_file(DbcFile(), strict=True)


def FrameBits(dlc: int) -> int:
    """Worst-case bits on the wire of a classic CAN frame with an 11-bit ID and dlc data bytes.

    47 + 8 dlc bits of frame (SOF to the end of the interframe space), plus one stuff bit after every four
    bits of the 34 + 8 dlc that are stuffed, in the worst case: 135 bits for 8 bytes, 55 for none.
    """
    return 47 + 8 * dlc + (34 + 8 * dlc - 1) // 4


def _crc_table() -> list[int]:
    table = []
    for byte in range(256):
        crc = byte
        for _ in range(8):
            crc = ((crc << 1) ^ 0x2F) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
        table.append(crc)
    return table


_CRC_TABLE = _crc_table()


def Crc8(data: bytes, crc: int = 0xFF) -> int:
    """CRC-8/AUTOSAR of data (check value of b"123456789": 0xDF); crc continues a running CRC's register."""
    table = _CRC_TABLE
    for byte in data:
        crc = table[crc ^ byte]
    return crc ^ 0xFF


def _crc_register(arbitration_id: int) -> int:
    """The CRC register after the two ID bytes (so that a frame's CRC is one short loop over its payload)."""
    table, crc = _CRC_TABLE, 0xFF
    for byte in arbitration_id.to_bytes(2, "little"):
        crc = table[crc ^ byte]
    return crc


_REGISTER = {
    base + n: _crc_register(base + n)
    for base in (STATE_BASE_ID, COMMAND_BASE_ID, DIAGNOSTICS_BASE_ID, HEARTBEAT_BASE_ID)
    for n in NODES
}
_REGISTER[EMERGENCY_STOP_ID] = _crc_register(EMERGENCY_STOP_ID)


def FrameCrc(arbitration_id: int, payload: bytes) -> int:
    """The crc byte of a frame: CRC-8/AUTOSAR over the ID (2 bytes, little-endian) and the payload after crc."""
    register = _REGISTER.get(arbitration_id)
    if register is None:
        return Crc8(arbitration_id.to_bytes(2, "little") + payload)
    table = _CRC_TABLE
    for byte in payload:
        register = table[register ^ byte]
    return register ^ 0xFF


def _check(name: str, value, low, high) -> None:
    if not low <= value <= high:  # also rejects NaN
        raise ValueError(f"{name}={value!r} is out of range; allowed: {low} <= {name} <= {high}")


def Saturate(value: float, limits: tuple[float, float]) -> float:
    """value clipped to a field's range (NaN becomes 0)."""
    if value != value:
        return 0.0
    return min(max(value, limits[0]), limits[1])


_VALUES = struct.Struct("<Bhhh")  # counter and mode/status nibbles, then three int16
_SHORT = struct.Struct("<B")


def _check_node(node: int) -> None:
    if node not in NODES:
        raise ValueError(f"node={node!r} is out of range; allowed: {NODES[0]} <= node <= {NODES[-1]}")


def PackFrame(arbitration_id: int, counter: int, nibble: int, a: int, b: int, c: int) -> bytes:
    """An 8-byte frame (JointCommand, JointState, DriveDiagnostics) from raw field values, unchecked.

    The 400 Hz path: the callers quantize all joints at once with QuantizeJoints, which saturates them to the fields.
    """
    body = _VALUES.pack(counter | nibble << 4, a, b, c)
    register, table = _REGISTER[arbitration_id], _CRC_TABLE
    for byte in body:
        register = table[register ^ byte]
    return bytes((register ^ 0xFF,)) + body


_JOINT_SCALES = np.array([POSITION_SCALE, VELOCITY_SCALE, TORQUE_SCALE])
_JOINT_LOW = np.array([POSITION_RANGE[0], VELOCITY_RANGE[0], TORQUE_RANGE[0]])
_JOINT_HIGH = np.array([POSITION_RANGE[1], VELOCITY_RANGE[1], TORQUE_RANGE[1]])


def QuantizeJoints(position: np.ndarray, velocity: np.ndarray, torque: np.ndarray) -> list[list[int]]:
    """Raw [position, velocity, torque] per joint, saturated to the fields' ranges (NaN as 0) and rounded half to
    even, as cantools and Python's round do."""
    values = np.column_stack([position, velocity, torque])
    saturated = np.nan_to_num(np.minimum(np.maximum(values, _JOINT_LOW), _JOINT_HIGH), nan=0.0)
    return np.rint(saturated / _JOINT_SCALES).astype(int).tolist()


def _encode_values(arbitration_id, counter, nibble, nibble_name, nibble_high, a, b, c, names, ranges) -> bytes:
    _check("counter", counter, 0, 15)
    _check(nibble_name, nibble, 0, nibble_high)
    for name, value, (low, high) in zip(names, (a, b, c), ranges, strict=True):
        _check(name, value, low, high)
    return PackFrame(
        arbitration_id,
        counter,
        nibble,
        round(a / POSITION_SCALE),
        round(b / VELOCITY_SCALE),
        round(c / TORQUE_SCALE),
    )


def _decode_values(arbitration_id: int, data, nibble_name: str, nibble_high: int):
    if len(data) != 8:
        raise FrameError("length", f"frame 0x{arbitration_id:03X} has {len(data)} data bytes; allowed: 8")
    if FrameCrc(arbitration_id, bytes(data[1:])) != data[0]:
        raise FrameError("crc", f"frame 0x{arbitration_id:03X} fails its CRC")
    nibbles, a, b, c = _VALUES.unpack_from(data, 1)
    nibble = nibbles >> 4
    if nibble > nibble_high:
        allowed = f"0 <= {nibble_name} <= {nibble_high}"
        raise FrameError("range", f"frame 0x{arbitration_id:03X} has {nibble_name}={nibble}; allowed: {allowed}")
    return nibbles & 0x0F, nibble, a * POSITION_SCALE, b * VELOCITY_SCALE, c * TORQUE_SCALE


_JOINT_FIELDS = ("position", "velocity", "torque")
_GEAR_FIELDS = ("gear_position", "gear_velocity", "motor_torque")
_RANGES = (POSITION_RANGE, VELOCITY_RANGE, TORQUE_RANGE)


def EncodeCommand(node: int, counter: int, mode: int, position: float, velocity: float, torque: float) -> bytes:
    """JointCommand to drive node: joint mode (JOINT_MODES index) and references [rad], [rad/s], [N m]."""
    _check_node(node)
    return _encode_values(
        COMMAND_BASE_ID + node, counter, mode, "mode", NUM_MODES - 1, position, velocity, torque, _JOINT_FIELDS, _RANGES
    )


def DecodeCommand(arbitration_id: int, data) -> tuple[int, int, float, float, float]:
    """(counter, mode, position, velocity, torque) of a JointCommand; raises FrameError."""
    return _decode_values(arbitration_id, data, "mode", NUM_MODES - 1)


def EncodeState(node: int, counter: int, status: int, position: float, velocity: float, torque: float) -> bytes:
    """JointState of drive node: the echoed command counter, drive status and q [rad], q_dot [rad/s], tau [N m]."""
    _check_node(node)
    return _encode_values(
        STATE_BASE_ID + node,
        counter,
        status,
        "status",
        len(DRIVE_STATUSES) - 1,
        position,
        velocity,
        torque,
        _JOINT_FIELDS,
        _RANGES,
    )


def DecodeState(arbitration_id: int, data) -> tuple[int, int, float, float, float]:
    """(counter, status, position, velocity, torque) of a JointState; raises FrameError."""
    return _decode_values(arbitration_id, data, "status", len(DRIVE_STATUSES) - 1)


def EncodeDiagnostics(
    node: int, counter: int, status: int, gear_position: float, gear_velocity: float, motor_torque: float
) -> bytes:
    """DriveDiagnostics of drive node: gear angle [rad], gear velocity [rad/s], motor torque at the gear [N m]."""
    _check_node(node)
    return _encode_values(
        DIAGNOSTICS_BASE_ID + node,
        counter,
        status,
        "status",
        len(DRIVE_STATUSES) - 1,
        gear_position,
        gear_velocity,
        motor_torque,
        _GEAR_FIELDS,
        _RANGES,
    )


def DecodeDiagnostics(arbitration_id: int, data) -> tuple[int, int, float, float, float]:
    """(counter, status, gear_position, gear_velocity, motor_torque) of a DriveDiagnostics; raises FrameError."""
    return _decode_values(arbitration_id, data, "status", len(DRIVE_STATUSES) - 1)


def _encode_short(arbitration_id: int, counter: int, nibble: int, nibble_name: str, low: int, high: int) -> bytes:
    _check("counter", counter, 0, 15)
    _check(nibble_name, nibble, low, high)
    body = _SHORT.pack(counter | nibble << 4)
    return bytes((FrameCrc(arbitration_id, body),)) + body


def _decode_short(arbitration_id: int, data, nibble_name: str, low: int, high: int) -> tuple[int, int]:
    if len(data) != 2:
        raise FrameError("length", f"frame 0x{arbitration_id:03X} has {len(data)} data bytes; allowed: 2")
    if FrameCrc(arbitration_id, bytes(data[1:])) != data[0]:
        raise FrameError("crc", f"frame 0x{arbitration_id:03X} fails its CRC")
    nibble = data[1] >> 4
    if not low <= nibble <= high:
        allowed = f"{low} <= {nibble_name} <= {high}"
        raise FrameError("range", f"frame 0x{arbitration_id:03X} has {nibble_name}={nibble}; allowed: {allowed}")
    return data[1] & 0x0F, nibble


def EncodeHeartbeat(node: int, counter: int, status: int) -> bytes:
    _check_node(node)
    return _encode_short(HEARTBEAT_BASE_ID + node, counter, status, "status", 0, len(DRIVE_STATUSES) - 1)


def DecodeHeartbeat(arbitration_id: int, data) -> tuple[int, int]:
    """(counter, status) of a Heartbeat; raises FrameError."""
    return _decode_short(arbitration_id, data, "status", 0, len(DRIVE_STATUSES) - 1)


def EncodeEmergencyStop(counter: int, command: int) -> bytes:
    """EmergencyStop to every drive of a bus: command ESTOP_STOP latches FREEZE, ESTOP_RESET releases it."""
    return _encode_short(EMERGENCY_STOP_ID, counter, command, "command", ESTOP_STOP, ESTOP_RESET)


def DecodeEmergencyStop(data) -> tuple[int, int]:
    """(counter, command) of an EmergencyStop; raises FrameError."""
    return _decode_short(EMERGENCY_STOP_ID, data, "command", ESTOP_STOP, ESTOP_RESET)


_KINDS = {EMERGENCY_STOP_ID: ("emergency_stop", 0)}
for _kind, _base in (
    ("state", STATE_BASE_ID),
    ("command", COMMAND_BASE_ID),
    ("diagnostics", DIAGNOSTICS_BASE_ID),
    ("heartbeat", HEARTBEAT_BASE_ID),
):
    _KINDS.update({_base + node: (_kind, node) for node in NODES})


def FrameKind(arbitration_id: int) -> tuple[str, int] | None:
    """(kind, node) of a known COB-ID, kind one of emergency_stop, state, command, diagnostics, heartbeat."""
    return _KINDS.get(arbitration_id)
