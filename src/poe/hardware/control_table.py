"""Control table of the Dynamixel XC330-M288-T (Protocol 2.0).

Addresses, sizes and access of the registers poe uses and the emulator serves,
from the ROBOTIS e-manual (XC330-M288-T).  The EEPROM area (addresses < 64) can
only be written while Torque Enable is 0.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum

__all__ = [
    "Register",
    "XC330_M288_T",
    "MODEL_NUMBER_XC330_M288_T",
    "EEPROM_END",
    "TABLE_SIZE",
    "POSITION_RESOLUTION",
    "OperatingMode",
    "register",
]

#: value of Model Number (address 0) of an XC330-M288-T
MODEL_NUMBER_XC330_M288_T = 1240
#: first RAM address; everything below is EEPROM
EEPROM_END = 64
#: size of the table the emulator keeps (through Indirect Data 20)
TABLE_SIZE = 228
#: encoder pulses per revolution (12 bit absolute encoder)
POSITION_RESOLUTION = 4096


class OperatingMode(IntEnum):
    """Values of Operating Mode (address 11)."""

    CURRENT = 0
    VELOCITY = 1
    POSITION = 3
    EXTENDED_POSITION = 4
    CURRENT_BASED_POSITION = 5
    PWM = 16


@dataclass(frozen=True)
class Register:
    """One entry of the control table.

    Attributes
    ----------
    name : str
    address : int
    size : int
        Bytes (1, 2 or 4), little endian.
    writable : bool
    initial : int
        Factory default (0 where the manual gives none).
    signed : bool
        Whether the value is two's complement.
    """

    name: str
    address: int
    size: int
    writable: bool
    initial: int = 0
    signed: bool = False

    @property
    def eeprom(self) -> bool:
        return self.address < EEPROM_END

    def encode(self, value: int) -> bytes:
        """Little-endian bytes of ``value`` (raises ValueError if it does not fit)."""
        try:
            return int(value).to_bytes(self.size, "little", signed=self.signed)
        except OverflowError as exc:
            raise ValueError(f"{self.name}: value {value} does not fit in {self.size} bytes") from exc

    def decode(self, data: bytes) -> int:
        """Integer value of the register's bytes."""
        if len(data) != self.size:
            raise ValueError(f"{self.name}: expected {self.size} bytes, got {len(data)}")
        return int.from_bytes(bytes(data), "little", signed=self.signed)


_R = Register
XC330_M288_T: dict[str, Register] = {
    r.name: r
    for r in [
        # EEPROM
        _R("model_number", 0, 2, False, MODEL_NUMBER_XC330_M288_T),
        _R("model_information", 2, 4, False, 0),
        _R("firmware_version", 6, 1, False, 52),
        _R("id", 7, 1, True, 1),
        _R("baud_rate", 8, 1, True, 1),
        _R("return_delay_time", 9, 1, True, 250),
        _R("drive_mode", 10, 1, True, 0),
        _R("operating_mode", 11, 1, True, OperatingMode.POSITION),
        _R("secondary_id", 12, 1, True, 255),
        _R("protocol_type", 13, 1, True, 2),
        _R("homing_offset", 20, 4, True, 0, signed=True),
        _R("moving_threshold", 24, 4, True, 10),
        _R("temperature_limit", 31, 1, True, 70),
        _R("max_voltage_limit", 32, 2, True, 70),
        _R("min_voltage_limit", 34, 2, True, 35),
        _R("pwm_limit", 36, 2, True, 885),
        _R("current_limit", 38, 2, True, 2352),
        _R("velocity_limit", 44, 4, True, 350),
        _R("max_position_limit", 48, 4, True, 4095),
        _R("min_position_limit", 52, 4, True, 0),
        _R("startup_configuration", 60, 1, True, 0),
        _R("pwm_slope", 62, 1, True, 140),
        _R("shutdown", 63, 1, True, 52),
        # RAM
        _R("torque_enable", 64, 1, True, 0),
        _R("led", 65, 1, True, 0),
        _R("status_return_level", 68, 1, True, 2),
        _R("registered_instruction", 69, 1, False, 0),
        _R("hardware_error_status", 70, 1, False, 0),
        _R("velocity_i_gain", 76, 2, True, 1600),
        _R("velocity_p_gain", 78, 2, True, 50),
        _R("position_d_gain", 80, 2, True, 500),
        _R("position_i_gain", 82, 2, True, 0),
        _R("position_p_gain", 84, 2, True, 1100),
        _R("feedforward_2nd_gain", 88, 2, True, 0),
        _R("feedforward_1st_gain", 90, 2, True, 0),
        _R("bus_watchdog", 98, 1, True, 0),
        _R("goal_pwm", 100, 2, True, 0, signed=True),
        _R("goal_current", 102, 2, True, 0, signed=True),
        _R("goal_velocity", 104, 4, True, 0, signed=True),
        _R("profile_acceleration", 108, 4, True, 0),
        _R("profile_velocity", 112, 4, True, 0),
        _R("goal_position", 116, 4, True, 2048, signed=True),
        _R("realtime_tick", 120, 2, False, 0),
        _R("moving", 122, 1, False, 0),
        _R("moving_status", 123, 1, False, 0),
        _R("present_pwm", 124, 2, False, 0, signed=True),
        _R("present_current", 126, 2, False, 0, signed=True),
        _R("present_velocity", 128, 4, False, 0, signed=True),
        _R("present_position", 132, 4, False, 2048, signed=True),
        _R("velocity_trajectory", 136, 4, False, 0, signed=True),
        _R("position_trajectory", 140, 4, False, 0, signed=True),
        _R("present_input_voltage", 144, 2, False, 50),
        _R("present_temperature", 146, 1, False, 30),
        _R("backup_ready", 147, 1, False, 0),
    ]
}


def register(name: str) -> Register:
    """The XC330-M288-T register called ``name`` (ValueError naming the known ones, TypeError for a non-str)."""
    if not isinstance(name, str):
        raise TypeError(f"register name: expected a str, got {type(name).__name__} {name!r}")
    try:
        return XC330_M288_T[name]
    except KeyError:
        raise ValueError(f"unknown register {name!r}; known: {', '.join(XC330_M288_T)}") from None
