"""The CAN frames: the struct codec against cantools and the DBC file, quantization, the CRC, bad frames."""

import numpy as np
import pytest
from crccheck.crc import Crc8Autosar

from hosc.actuators.sea import JOINT_MODES
from hosc.can import frames


@pytest.fixture(scope="module")
def database():
    return frames.LoadDatabase()


def _random_values(rng, message):
    """Random physical values on the signals' grids, extremes included now and then."""
    values = {}
    for signal in message.signals:
        if signal.name == "crc":
            continue
        low = round(signal.minimum / signal.scale)
        high = round(signal.maximum / signal.scale)
        raw = int(rng.choice([low, high, rng.integers(low, high + 1)], p=[0.1, 0.1, 0.8]))
        values[signal.name] = raw * signal.scale if signal.scale != 1 else raw
    return values


def _encode_ours(message, values):
    kind, node = frames.FrameKind(message.frame_id)
    if kind == "command":
        keys = ("counter", "mode", "position", "velocity", "torque")
        return frames.EncodeCommand(node, *(values[k] for k in keys))
    if kind == "state":
        return frames.EncodeState(node, *(values[k] for k in ("counter", "status", "position", "velocity", "torque")))
    if kind == "diagnostics":
        keys = ("counter", "status", "gear_position", "gear_velocity", "motor_torque")
        return frames.EncodeDiagnostics(node, *(values[k] for k in keys))
    if kind == "heartbeat":
        return frames.EncodeHeartbeat(node, values["counter"], values["status"])
    return frames.EncodeEmergencyStop(values["counter"], values["command"])


def _decode_ours(message, data) -> dict:
    kind, _ = frames.FrameKind(message.frame_id)
    names = [s.name for s in message.signals if s.name != "crc"]
    decoder = {
        "command": frames.DecodeCommand,
        "state": frames.DecodeState,
        "diagnostics": frames.DecodeDiagnostics,
        "heartbeat": frames.DecodeHeartbeat,
        "emergency_stop": lambda _, d: frames.DecodeEmergencyStop(d),
    }[kind]
    return {"crc": data[0], **dict(zip(names, decoder(message.frame_id, data), strict=True))}


def test_the_dbc_describes_every_frame_of_the_codec(database):
    ids = {message.frame_id for message in database.messages}
    expected = {frames.EMERGENCY_STOP_ID}
    for base in (frames.STATE_BASE_ID, frames.COMMAND_BASE_ID, frames.DIAGNOSTICS_BASE_ID, frames.HEARTBEAT_BASE_ID):
        expected |= {base + node for node in frames.NODES}
    assert ids == expected
    for message in database.messages:
        kind, _ = frames.FrameKind(message.frame_id)
        assert message.length == (2 if kind in ("heartbeat", "emergency_stop") else 8)
        names = [s.name for s in message.signals]
        assert names[:2] == ["crc", "counter"], message.name


def test_the_codec_ranges_and_scales_are_those_of_the_dbc(database):
    ranges = {"position": frames.POSITION_RANGE, "velocity": frames.VELOCITY_RANGE, "torque": frames.TORQUE_RANGE}
    ranges |= {"gear_position": frames.POSITION_RANGE, "gear_velocity": frames.VELOCITY_RANGE}
    ranges["motor_torque"] = frames.TORQUE_RANGE
    scales = {"position": frames.POSITION_SCALE, "velocity": frames.VELOCITY_SCALE, "torque": frames.TORQUE_SCALE}
    scales |= {"gear_position": frames.POSITION_SCALE, "gear_velocity": frames.VELOCITY_SCALE}
    scales["motor_torque"] = frames.TORQUE_SCALE
    for message in database.messages:
        for signal in message.signals:
            if signal.name in ranges:
                assert (signal.minimum, signal.maximum) == ranges[signal.name]
                assert signal.scale == scales[signal.name]
                assert signal.is_signed and signal.length == 16
            if signal.name == "mode":
                assert (signal.minimum, signal.maximum) == (0, len(JOINT_MODES) - 1)
                assert [str(signal.choices[i]) for i in range(len(JOINT_MODES))] == list(JOINT_MODES)
            if signal.name == "status":
                assert (signal.minimum, signal.maximum) == (0, len(frames.DRIVE_STATUSES) - 1)
                assert [str(signal.choices[i]) for i in range(4)] == list(frames.DRIVE_STATUSES)


def test_the_struct_codec_is_bit_identical_to_cantools_encoding_of_the_dbc(database):
    rng = np.random.default_rng(8)
    for message in database.messages:
        for _ in range(300):
            values = _random_values(rng, message)
            ours = _encode_ours(message, values)
            theirs = database.encode_message(message.frame_id, {**values, "crc": ours[0]}, strict=True)
            assert ours == theirs, (message.name, values)
            decoded = database.decode_message(message.frame_id, ours, decode_choices=False)
            assert _decode_ours(message, ours) == decoded


def test_the_crc_is_crc8_autosar_over_the_id_and_the_payload():
    assert frames.Crc8(b"123456789") == 0xDF == Crc8Autosar.calc(b"123456789")
    data = frames.EncodeState(2, 7, 0, 0.5, -1.25, 3.0)
    assert data[0] == Crc8Autosar.calc((frames.STATE_BASE_ID + 2).to_bytes(2, "little") + data[1:])


def test_every_single_flipped_bit_of_a_state_frame_is_caught_by_the_crc():
    data = frames.EncodeState(1, 3, 0, 1.2345, -2.5, 7.5)
    frames.DecodeState(frames.STATE_BASE_ID + 1, data)
    for bit in range(64):
        flipped = bytearray(data)
        flipped[bit // 8] ^= 1 << (bit % 8)
        with pytest.raises(frames.FrameError) as error:
            frames.DecodeState(frames.STATE_BASE_ID + 1, flipped)
        assert error.value.reason == "crc"


def test_a_command_under_another_nodes_id_fails_its_crc():
    data = frames.EncodeCommand(1, 0, 1, 0.1, 0.0, 0.0)
    with pytest.raises(frames.FrameError, match=r"frame 0x202 fails its CRC"):
        frames.DecodeCommand(frames.COMMAND_BASE_ID + 2, data)


def test_quantization_error_is_at_most_half_a_step():
    rng = np.random.default_rng(0)
    for _ in range(2000):
        q, v, tau = rng.uniform(-3.2, 3.2), rng.uniform(-32.0, 32.0), rng.uniform(-32.0, 32.0)
        _, _, q_out, v_out, tau_out = frames.DecodeState(0x181, frames.EncodeState(1, 0, 0, q, v, tau))
        assert abs(q_out - q) <= 0.5 * frames.POSITION_SCALE * (1 + 1e-9)
        assert abs(v_out - v) <= 0.5 * frames.VELOCITY_SCALE * (1 + 1e-9)
        assert abs(tau_out - tau) <= 0.5 * frames.TORQUE_SCALE * (1 + 1e-9)


@pytest.mark.parametrize(
    "arguments, message",
    [
        ((1, 0, 1, 3.5, 0.0, 0.0), r"^position=3\.5 is out of range; allowed: -3\.2768 <= position <= 3\.2767$"),
        ((1, 0, 1, 0.0, -40.0, 0.0), r"^velocity=-40\.0 is out of range; allowed: -32\.768 <= velocity <= 32\.767$"),
        ((1, 0, 1, 0.0, 0.0, float("nan")), r"^torque=nan is out of range; allowed: -32\.768 <= torque <= 32\.767$"),
        ((1, 16, 1, 0.0, 0.0, 0.0), r"^counter=16 is out of range; allowed: 0 <= counter <= 15$"),
        ((1, 0, 5, 0.0, 0.0, 0.0), r"^mode=5 is out of range; allowed: 0 <= mode <= 4$"),
        ((4, 0, 1, 0.0, 0.0, 0.0), r"^node=4 is out of range; allowed: 1 <= node <= 3$"),
    ],
)
def test_out_of_range_command_values_are_rejected_naming_the_field_and_its_range(arguments, message):
    with pytest.raises(ValueError, match=message):
        frames.EncodeCommand(*arguments)


def test_truncated_frames_and_undefined_modes_are_dropped_with_their_reason():
    data = frames.EncodeCommand(3, 9, 1, 0.2, 0.1, -0.4)
    with pytest.raises(frames.FrameError, match=r"^frame 0x203 has 7 data bytes; allowed: 8$") as error:
        frames.DecodeCommand(0x203, data[:7])
    assert error.value.reason == "length"
    # A mode no drive knows, with a valid CRC: dropped for its range.
    body = bytes([9 | 12 << 4]) + data[2:]
    forged = bytes([frames.FrameCrc(0x203, body)]) + body
    with pytest.raises(frames.FrameError, match=r"^frame 0x203 has mode=12; allowed: 0 <= mode <= 4$") as error:
        frames.DecodeCommand(0x203, forged)
    assert error.value.reason == "range"
    with pytest.raises(frames.FrameError, match=r"command=0; allowed: 1 <= command <= 2"):
        body = bytes([3])
        frames.DecodeEmergencyStop(bytes([frames.FrameCrc(0, body)]) + body)


def test_frame_bits_are_the_worst_case_stuffed_lengths():
    # Classic CAN, 11-bit ID: 111 bits for 8 data bytes unstuffed, 135 with worst-case stuffing; 47 and 55 empty.
    assert frames.FrameBits(8) == 135
    assert frames.FrameBits(0) == 55
    assert frames.FrameBits(2) == 47 + 16 + (34 + 16 - 1) // 4


def test_the_vectorized_400_hz_path_packs_the_same_frames_as_the_checked_encoders():
    rng = np.random.default_rng(3)
    q, v, tau = rng.uniform(-3.2, 3.2, 12), rng.uniform(-30, 30, 12), rng.uniform(-30, 30, 12)
    raw = frames.QuantizeJoints(q, v, tau)
    for j in range(12):
        node, counter, mode = j % 3 + 1, j, j % 5
        assert frames.PackFrame(frames.COMMAND_BASE_ID + node, counter, mode, *raw[j]) == frames.EncodeCommand(
            node, counter, mode, q[j], v[j], tau[j]
        )
    # Beyond the fields' ranges the path saturates (and a NaN becomes 0) instead of raising.
    assert frames.QuantizeJoints(np.array([4.0]), np.array([np.nan]), np.array([-40.0])) == [[32767, 0, -32768]]
