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
