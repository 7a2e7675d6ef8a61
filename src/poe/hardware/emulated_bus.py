"""The state machine of emulated XC330-M288-T servos on one Protocol 2.0 bus.

:class:`EmulatedServo` holds one servo's control table and motion;
:class:`BusState` turns instruction packets into status packets for all servos
on the bus and carries the injected faults.  :mod:`poe.hardware.emulator`
serves a :class:`BusState` on a pseudo-terminal.
"""

from __future__ import annotations

import time

from .control_table import POSITION_RESOLUTION, TABLE_SIZE, XC330_M288_T, OperatingMode, register
from .protocol import (
    BROADCAST_ID,
    ERRBIT_ALERT,
    ErrorNumber,
    Instruction,
    Packet,
    build_status,
)

__all__ = ["EmulatedServo", "BusState", "RPM_PER_UNIT"]

_OPERATING_MODES = frozenset(int(m) for m in OperatingMode)
#: rev/min per unit of Profile Velocity
RPM_PER_UNIT = 0.229


class EmulatedServo:
    """One XC330-M288-T: its control table and a first-order position model.

    Parameters
    ----------
    servo_id : int
    position : int
        Initial Present Position (pulses).
    max_speed : float
        Speed (pulses/s) used when Profile Velocity is 0.
    """

    def __init__(self, servo_id: int, position: int = 2048, max_speed: float = 5500.0) -> None:
        self.table = bytearray(TABLE_SIZE)
        for reg in XC330_M288_T.values():
            self.table[reg.address : reg.address + reg.size] = reg.encode(reg.initial)
        self.set("id", servo_id)
        self.set("present_position", position)
        self.set("goal_position", position)
        self.max_speed = float(max_speed)
        self.registered: tuple[int, bytes] | None = None
        self._t = time.monotonic()
        self._t0 = self._t

    @property
    def servo_id(self) -> int:
        return self.get("id")

    def get(self, name: str) -> int:
        reg = register(name)
        return reg.decode(self.table[reg.address : reg.address + reg.size])

    def set(self, name: str, value: int) -> None:
        reg = register(name)
        self.table[reg.address : reg.address + reg.size] = reg.encode(value)

    @property
    def alert(self) -> bool:
        return self.get("hardware_error_status") != 0

    def update(self) -> None:
        """Advance Present Position toward Goal Position to the current time."""
        now = time.monotonic()
        dt, self._t = now - self._t, now
        self.set("realtime_tick", int((now - self._t0) * 1000) % 32768)
        pos, goal = self.get("present_position"), self.get("goal_position")
        if not self.get("torque_enable") or pos == goal:
            self.set("moving", 0)
            self.set("present_velocity", 0)
            return
        profile = self.get("profile_velocity")
        speed = profile * RPM_PER_UNIT * POSITION_RESOLUTION / 60.0 if profile else self.max_speed
        step = speed * dt
        new = goal if abs(goal - pos) <= step else pos + int(round(step if goal > pos else -step))
        self.set("present_position", new)
        self.set("moving", int(new != goal))
        self.set("present_velocity", int(round((new - pos) / max(dt, 1e-6) * 60 / POSITION_RESOLUTION / RPM_PER_UNIT)))

    def read(self, address: int, length: int) -> tuple[int, bytes]:
        """(error number, data) of a read of ``length`` bytes at ``address``."""
        if length < 1 or address + length > TABLE_SIZE:
            return ErrorNumber.DATA_LENGTH, b""
        self.update()
        return ErrorNumber.NONE, bytes(self.table[address : address + length])

    def write(self, address: int, data: bytes) -> int:
        """Write ``data`` at ``address`` with the firmware's checks; returns the error number."""
        if not data or address + len(data) > TABLE_SIZE:
            return ErrorNumber.DATA_LENGTH
        self.update()
        new = bytearray(self.table)
        new[address : address + len(data)] = data
        end = address + len(data)
        for reg in XC330_M288_T.values():
            if reg.address >= end or reg.address + reg.size <= address:
                continue
            if not reg.writable:
                return ErrorNumber.ACCESS
            if reg.eeprom and self.get("torque_enable"):
                return ErrorNumber.ACCESS
            value = reg.decode(new[reg.address : reg.address + reg.size])
            error = self._check(reg.name, value, new)
            if error:
                return error
        self.table[:] = new
        return ErrorNumber.NONE

    def _check(self, name: str, value: int, new: bytearray) -> int:
        def new_value(n: str) -> int:
            reg = register(n)
            return reg.decode(new[reg.address : reg.address + reg.size])

        if name == "torque_enable":
            if value not in (0, 1):
                return ErrorNumber.DATA_RANGE
            if value == 1 and self.alert:
                return ErrorNumber.RESULT_FAIL
        elif name in ("max_position_limit", "min_position_limit"):
            if not 0 <= value < POSITION_RESOLUTION:
                return ErrorNumber.DATA_RANGE
        elif name == "goal_position":
            if new_value("operating_mode") == OperatingMode.POSITION:
                if not new_value("min_position_limit") <= value <= new_value("max_position_limit"):
                    return ErrorNumber.DATA_LIMIT
        elif name == "operating_mode":
            if value not in _OPERATING_MODES:
                return ErrorNumber.DATA_RANGE
        elif name == "id":
            if not 0 <= value <= 252:
                return ErrorNumber.DATA_RANGE
        return ErrorNumber.NONE

    def reboot(self) -> None:
        """Clear hardware errors and switch torque off, as a reboot does."""
        self.update()
        self.set("hardware_error_status", 0)
        self.set("torque_enable", 0)

    def inject_hardware_error(self, bits: int) -> None:
        """Set Hardware Error Status bits; shut down (torque off) if Shutdown selects them."""
        self.update()
        self.set("hardware_error_status", self.get("hardware_error_status") | bits)
        if bits & self.get("shutdown"):
            self.set("torque_enable", 0)


class BusState:
    """All servos of a bus plus the injected bus faults; turns packets into replies."""

    def __init__(self, ids=(1, 2), positions=None, max_speed: float = 5500.0) -> None:
        positions = positions or [2048] * len(ids)
        self.servos = {int(i): EmulatedServo(int(i), int(p), max_speed) for i, p in zip(ids, positions)}
        self.mute = False
        self.unplugged = False
        self.corrupt = 0
        self.received: list[tuple[int, int]] = []

    def _status(self, servo: EmulatedServo, error: int = 0, params: bytes = b"") -> bytes:
        if servo.alert:
            error |= ERRBIT_ALERT
        packet = bytearray(build_status(servo.servo_id, error, params))
        if self.corrupt > 0:
            self.corrupt -= 1
            packet[-1] ^= 0xFF
        return bytes(packet)

    def _replies(self, servo: EmulatedServo, packet_kind: str) -> bool:
        level = servo.get("status_return_level")
        return packet_kind == "ping" or level == 2 or (level == 1 and packet_kind == "read")

    def handle(self, packet: Packet) -> bytes:
        """Execute one instruction packet; return the bytes the bus sends back."""
        if self.unplugged:
            return b""
        self.received.append((packet.servo_id, packet.instruction))
        out = self._handle(packet)
        return b"" if self.mute else out

    def _targets(self, servo_id: int) -> list[EmulatedServo]:
        if servo_id == BROADCAST_ID:
            return list(self.servos.values())
        return [s for s in self.servos.values() if s.servo_id == servo_id][:1]

    def _by_id(self, servo_id: int) -> EmulatedServo | None:
        found = self._targets(servo_id) if servo_id != BROADCAST_ID else []
        return found[0] if found else None

    def _handle(self, packet: Packet) -> bytes:
        inst, p, broadcast = packet.instruction, packet.params, packet.servo_id == BROADCAST_ID
        targets = self._targets(packet.servo_id)
        if not packet.crc_ok:
            return b"" if broadcast or not targets else self._status(targets[0], ErrorNumber.CRC)
        if inst == Instruction.PING:
            out = b""
            for servo in targets:
                info = register("model_number").encode(servo.get("model_number")) + bytes([servo.get("firmware_version")])
                out += self._status(servo, 0, info)
            return out
        if inst in (Instruction.SYNC_READ, Instruction.SYNC_WRITE, Instruction.BULK_READ, Instruction.BULK_WRITE):
            return self._group(inst, p) if broadcast else b""
        if not targets:
            return b""
        if inst == Instruction.ACTION:
            for servo in targets:
                if servo.registered:
                    servo.write(*servo.registered)
                    servo.registered = None
            return b""
        results = []
        for servo in targets:
            results.append(self._single(servo, inst, p))
        return b"" if broadcast else results[0]

    def _single(self, servo: EmulatedServo, inst: int, p: bytes) -> bytes:
        if inst == Instruction.READ:
            if len(p) != 4:
                return self._status(servo, ErrorNumber.DATA_LENGTH)
            error, data = servo.read(p[0] | p[1] << 8, p[2] | p[3] << 8)
            return self._status(servo, error, data) if self._replies(servo, "read") else b""
        if inst in (Instruction.WRITE, Instruction.REG_WRITE):
            if len(p) < 3:
                return self._status(servo, ErrorNumber.DATA_LENGTH)
            address = p[0] | p[1] << 8
            if inst == Instruction.WRITE:
                error = servo.write(address, p[2:])
            else:
                servo.registered, error = (address, bytes(p[2:])), 0
            return self._status(servo, error) if self._replies(servo, "write") else b""
        if inst == Instruction.REBOOT:
            servo.reboot()
            return self._status(servo) if self._replies(servo, "write") else b""
        if inst == Instruction.FACTORY_RESET:
            if servo.get("torque_enable"):
                return self._status(servo, ErrorNumber.ACCESS)
            keep_id = servo.servo_id
            fresh = EmulatedServo(keep_id, servo.get("present_position"), servo.max_speed)
            servo.table[:] = fresh.table
            return self._status(servo)
        return self._status(servo, ErrorNumber.INSTRUCTION)

    def _group(self, inst: int, p: bytes) -> bytes:
        out = b""
        if inst in (Instruction.SYNC_READ, Instruction.SYNC_WRITE):
            if len(p) < 4:
                return b""
            address, length = p[0] | p[1] << 8, p[2] | p[3] << 8
            rest = p[4:]
            if inst == Instruction.SYNC_READ:
                for servo_id in rest:
                    servo = self._by_id(servo_id)
                    if servo is not None:
                        error, data = servo.read(address, length)
                        out += self._status(servo, error, data)
            else:
                for k in range(0, len(rest) - length, length + 1):
                    servo = self._by_id(rest[k])
                    if servo is not None:
                        servo.write(address, rest[k + 1 : k + 1 + length])
            return out
        if inst == Instruction.BULK_READ:
            for k in range(0, len(p) - 4, 5):
                servo = self._by_id(p[k])
                if servo is not None:
                    error, data = servo.read(p[k + 1] | p[k + 2] << 8, p[k + 3] | p[k + 4] << 8)
                    out += self._status(servo, error, data)
            return out
        k = 0
        while k + 5 <= len(p):  # BULK_WRITE: id, addr(2), len(2), data
            length = p[k + 3] | p[k + 4] << 8
            servo = self._by_id(p[k])
            if servo is not None:
                servo.write(p[k + 1] | p[k + 2] << 8, p[k + 5 : k + 5 + length])
            k += 5 + length
        return b""

    def control(self, command: str, *args):
        """Apply a control command from :class:`ServoEmulator`; returns its answer."""
        if command == "register":
            servo_id, name = args
            servo = self.servos[servo_id]
            servo.update()
            return servo.get(name)
        if command == "set_register":
            servo_id, name, value = args
            self.servos[servo_id].set(name, value)
            return None
        if command == "inject":
            servo_id, bits = args
            self.servos[servo_id].inject_hardware_error(bits)
            return None
        if command == "remove":
            return self.servos.pop(args[0], None) is not None
        if command in ("mute", "unplugged"):
            setattr(self, command, bool(args[0]))
            return None
        if command == "corrupt":
            self.corrupt = int(args[0])
            return None
        if command == "received":
            return list(self.received)
        raise ValueError(f"unknown emulator command {command!r}")
