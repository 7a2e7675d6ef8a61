"""Protocol 2.0 framing against the real dynamixel-sdk as oracle."""

from __future__ import annotations

import numpy as np
import pytest

from poe.hardware.protocol import (
    Instruction,
    PacketParser,
    build_packet,
    build_status,
    crc16,
    stuff,
    unstuff,
)

sdk = pytest.importorskip("dynamixel_sdk")


def test_crc16_matches_sdk_table():
    ph = sdk.Protocol2PacketHandler()
    rng = np.random.default_rng(0)
    for n in (1, 7, 33, 200):
        data = rng.integers(0, 256, n).tolist()
        assert crc16(bytes(data)) == ph.updateCRC(0, data, n)


def test_crc16_known_example_from_manual():
    # e-manual Protocol 2.0 ping example: FF FF FD 00 01 03 00 01 -> CRC 19 4E
    assert crc16(bytes.fromhex("FFFFFD0001030001")) == 0x4E19


def test_stuffing_round_trip_and_matches_sdk():
    body = bytes([Instruction.WRITE, 0x10, 0x00, 0xFF, 0xFF, 0xFD, 0x01, 0xFF, 0xFF, 0xFD])
    stuffed = stuff(body)
    assert stuffed.count(b"\xff\xff\xfd\xfd") == 2
    assert unstuff(stuffed) == body
    # the SDK's own stuffing of the same instruction packet must produce our packet
    ph = sdk.Protocol2PacketHandler()
    length = len(body) + 2
    packet = [0xFF, 0xFF, 0xFD, 0x00, 7, length & 0xFF, length >> 8, *body, 0, 0]
    sdk_packet = ph.addStuffing(packet)
    ours = build_packet(7, body[0], body[1:])
    assert bytes(sdk_packet[:-2]) == ours[:-2]


def test_parser_handles_noise_split_and_bad_crc():
    a = build_packet(1, Instruction.READ, bytes([132, 0, 4, 0]))
    b = bytearray(build_packet(2, Instruction.PING))
    b[-1] ^= 0x55
    parser = PacketParser()
    stream = b"\x00\x12\xff" + a + bytes(b)
    packets = parser.feed(stream[:9]) + parser.feed(stream[9:])
    assert [(p.servo_id, p.instruction, p.crc_ok) for p in packets] == [(1, 2, True), (2, 1, False)]
    assert packets[0].params == bytes([132, 0, 4, 0])


def test_status_packet_is_parsed_by_sdk_rx():
    # a status packet carrying stuffed data is decoded by the SDK's removeStuffing
    ph = sdk.Protocol2PacketHandler()
    data = bytes([0xFF, 0xFF, 0xFD, 0x07])
    packet = list(build_status(3, 0, data))
    out = ph.removeStuffing(packet)
    length = out[5] | out[6] << 8
    assert out[4] == 3 and out[7] == Instruction.STATUS and bytes(out[9 : 9 + length - 4]) == data


def test_protocol_constants_are_enums_with_names():
    from enum import IntEnum

    from poe.hardware.control_table import OperatingMode
    from poe.hardware.protocol import ErrorNumber, HardwareErrorBit

    for enum in (Instruction, ErrorNumber, OperatingMode):
        assert issubclass(enum, IntEnum)
    assert Instruction(0x83) is Instruction.SYNC_WRITE and OperatingMode(3) is OperatingMode.POSITION
    # the names the e-manual gives the error numbers
    assert [ErrorNumber.describe(n) for n in range(1, 8)] == [
        "result fail", "instruction error", "CRC error", "data range error", "data length error",
        "data limit error", "access error"]
    assert ErrorNumber.describe(0x80 | 6) == "data limit error"  # the alert bit is not part of the number
    assert ErrorNumber.describe(9) == "error 9"
    assert HardwareErrorBit.describe(0x24) == ["overheating", "overload"]


def test_register_lookup_errors():
    from poe.hardware.control_table import register

    assert register("goal_position").address == 116
    with pytest.raises(ValueError, match="unknown register 'goal_postion'; known: model_number"):
        register("goal_postion")
    with pytest.raises(TypeError, match="register name: expected a str, got int"):
        register(116)
