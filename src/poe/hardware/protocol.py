"""Dynamixel Protocol 2.0 packets: constants, CRC-16, byte stuffing, framing.

Used by the servo emulator (:mod:`poe.hardware.emulator`), which must speak the
protocol on its own: the real ``dynamixel_sdk`` is the client it is tested against.

Packet layout (all multi-byte fields little endian)::

    instruction: FF FF FD 00 | ID | LEN_L LEN_H | INST | PARAM... | CRC_L CRC_H
    status:      FF FF FD 00 | ID | LEN_L LEN_H | 0x55 | ERR | PARAM... | CRC_L CRC_H

``LEN`` counts INST (and ERR), the parameters and the two CRC bytes.  The CRC is
CRC-16 with polynomial 0x8005, initial value 0, no reflection, over every byte
from the header up to the last parameter (after stuffing).  Inside INST..PARAM
every ``FF FF FD`` is sent as ``FF FF FD FD`` (byte stuffing).
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum, IntFlag

__all__ = [
    "HEADER",
    "BROADCAST_ID",
    "MAX_ID",
    "Instruction",
    "ErrorNumber",
    "ERRBIT_ALERT",
    "HardwareErrorBit",
    "crc16",
    "stuff",
    "unstuff",
    "build_packet",
    "build_status",
    "Packet",
    "PacketParser",
]

HEADER = b"\xff\xff\xfd\x00"
BROADCAST_ID = 0xFE
MAX_ID = 0xFC


class Instruction(IntEnum):
    """Instruction codes of Protocol 2.0."""

    PING = 0x01
    READ = 0x02
    WRITE = 0x03
    REG_WRITE = 0x04
    ACTION = 0x05
    FACTORY_RESET = 0x06
    REBOOT = 0x08
    CLEAR = 0x10
    STATUS = 0x55
    SYNC_READ = 0x82
    SYNC_WRITE = 0x83
    FAST_SYNC_READ = 0x8A
    BULK_READ = 0x92
    BULK_WRITE = 0x93


class ErrorNumber(IntEnum):
    """Values of the low 7 bits of the status packet's ERR byte."""

    NONE = 0
    RESULT_FAIL = 1
    INSTRUCTION = 2
    CRC = 3
    DATA_RANGE = 4
    DATA_LENGTH = 5
    DATA_LIMIT = 6
    ACCESS = 7

    @property
    def description(self) -> str:
        """``"data limit error"``, ``"result fail"``, ... (for messages)."""
        if self is ErrorNumber.RESULT_FAIL:
            return "result fail"
        return "CRC error" if self is ErrorNumber.CRC else f"{self.name.lower().replace('_', ' ')} error"

    @classmethod
    def describe(cls, error: int) -> str:
        """The name of the error number in the low 7 bits of ``error`` (``"error 9"`` if unknown)."""
        number = int(error) & 0x7F
        try:
            return cls(number).description
        except ValueError:
            return f"error {number}"


#: set in ERR of every status packet while the servo has a hardware error
ERRBIT_ALERT = 0x80


class HardwareErrorBit(IntFlag):
    """Bits of the Hardware Error Status register (address 70)."""

    INPUT_VOLTAGE = 0x01
    OVERHEATING = 0x04
    MOTOR_ENCODER = 0x08
    ELECTRICAL_SHOCK = 0x10
    OVERLOAD = 0x20

    @classmethod
    def describe(cls, status: int) -> list[str]:
        """Names of the bits set in a Hardware Error Status value (``["overload"]``)."""
        return [bit.name.lower().replace("_", " ") for bit in cls if int(status) & bit]


def crc16(data: bytes | bytearray) -> int:
    """CRC-16 of Protocol 2.0 (poly 0x8005, init 0, MSB first, no final xor).

    Parameters
    ----------
    data : bytes
        Bytes from the first header byte to the last parameter byte.

    Returns
    -------
    int
        The 16-bit CRC.
    """
    crc = 0
    for byte in data:
        crc ^= byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x8005) if crc & 0x8000 else (crc << 1)
            crc &= 0xFFFF
    return crc


def stuff(body: bytes) -> bytes:
    """Insert a 0xFD after every ``FF FF FD`` in ``body`` (INST..PARAM bytes).

    The two bytes before ``body`` in a packet are ``LEN_L LEN_H``; a header-like
    sequence can only be formed inside ``body`` itself, as in the SDK.
    """
    out = bytearray()
    for byte in body:
        out.append(byte)
        if byte == 0xFD and len(out) >= 3 and out[-3] == 0xFF and out[-2] == 0xFF:
            out.append(0xFD)
    return bytes(out)


def unstuff(body: bytes) -> bytes:
    """Undo :func:`stuff`: drop the 0xFD that follows every ``FF FF FD``."""
    out = bytearray()
    i = 0
    while i < len(body):
        out.append(body[i])
        if body[i] == 0xFD and len(out) >= 3 and out[-3] == 0xFF and out[-2] == 0xFF:
            if i + 1 < len(body) and body[i + 1] == 0xFD:
                i += 1
        i += 1
    return bytes(out)


def _frame(servo_id: int, body: bytes) -> bytes:
    body = stuff(body)
    length = len(body) + 2
    head = HEADER + bytes([servo_id & 0xFF, length & 0xFF, (length >> 8) & 0xFF])
    raw = head + body
    crc = crc16(raw)
    return raw + bytes([crc & 0xFF, crc >> 8])


def build_packet(servo_id: int, instruction: int, params: bytes = b"") -> bytes:
    """A complete instruction packet (header, stuffing, CRC) as bytes."""
    return _frame(servo_id, bytes([instruction]) + bytes(params))


def build_status(servo_id: int, error: int = 0, params: bytes = b"") -> bytes:
    """A complete status packet (instruction 0x55) as bytes."""
    return _frame(servo_id, bytes([Instruction.STATUS, error & 0xFF]) + bytes(params))


@dataclass(frozen=True)
class Packet:
    """A received instruction packet, unstuffed.

    Attributes
    ----------
    servo_id : int
    instruction : int
    params : bytes
    crc_ok : bool
        False if the CRC did not match (the content is then not trustworthy).
    """

    servo_id: int
    instruction: int
    params: bytes
    crc_ok: bool = True


class PacketParser:
    """Incremental parser: feed bytes, get complete packets.

    Bytes before a header are skipped, as a servo on a shared bus does.
    """

    #: longer declared lengths are treated as noise
    MAX_LENGTH = 1024

    def __init__(self) -> None:
        self._buf = bytearray()

    def feed(self, data: bytes) -> list[Packet]:
        """Append ``data`` and return every packet completed by it."""
        self._buf.extend(data)
        packets = []
        while True:
            start = self._buf.find(HEADER[:3])
            if start < 0:
                # keep a possible partial header at the end
                del self._buf[: max(0, len(self._buf) - 2)]
                return packets
            if start:
                del self._buf[:start]
            if len(self._buf) < 7:
                return packets
            if self._buf[3] != 0x00:
                del self._buf[:1]
                continue
            length = self._buf[5] | (self._buf[6] << 8)
            if length < 3 or length > self.MAX_LENGTH:
                del self._buf[:1]
                continue
            total = 7 + length
            if len(self._buf) < total:
                return packets
            raw = bytes(self._buf[:total])
            del self._buf[:total]
            crc = raw[-2] | (raw[-1] << 8)
            body = unstuff(raw[7:-2])
            packets.append(
                Packet(servo_id=raw[4], instruction=body[0], params=body[1:], crc_ok=crc16(raw[:-2]) == crc)
            )
