"""Failures of the servo bus, and the per-servo result of switching torque off.

Every failure is a :class:`ServoError` (a ``RuntimeError``) that names the port, the servo and what
happened; :class:`ServoLimitError` (a goal outside the safe range, nothing sent) is also a
``ValueError``.  Re-exported by :mod:`poe.hardware.servos`.
"""

from __future__ import annotations

from dataclasses import dataclass

from .protocol import HardwareErrorBit

__all__ = [
    "ServoError",
    "ServoPortError",
    "ServoNotFoundError",
    "ServoCommunicationError",
    "ServoCommandError",
    "ServoHardwareError",
    "ServoTimeoutError",
    "ServoLimitError",
    "TorqueOff",
]


class ServoError(RuntimeError):
    """Base class of servo failures; ``servo_id`` is None for bus-wide ones."""

    def __init__(self, message: str, servo_id: int | None = None) -> None:
        super().__init__(message)
        self.servo_id = servo_id


class ServoPortError(ServoError):
    """The serial port does not exist or cannot be opened / set to the baud rate."""


class ServoNotFoundError(ServoError):
    """A configured servo does not answer a ping (or has another model number)."""


class ServoCommunicationError(ServoError):
    """A packet was lost, timed out or corrupted (after the configured retries)."""


class ServoCommandError(ServoError):
    """The servo answered with an error number (e.g. data limit or access error)."""


class ServoHardwareError(ServoError):
    """The servo reports a hardware error (overload, overheating, ...); it has shut down.

    Attributes
    ----------
    status : int
        Hardware Error Status register value.
    names : list of str
    """

    def __init__(self, message: str, servo_id: int | None, status: int) -> None:
        super().__init__(message, servo_id)
        self.status = status
        self.names = HardwareErrorBit.describe(status)


class ServoTimeoutError(ServoError):
    """The servos did not reach their goal within ``move_timeout_s``."""


class ServoLimitError(ServoError, ValueError):
    """A goal position outside the configured safe range (nothing was sent); also a ``ValueError``."""


@dataclass(frozen=True)
class TorqueOff:
    """What switching torque off did on one servo.

    Attributes
    ----------
    servo_id : int
    verified : bool
        Torque Enable was read back as 0 after the write.
    detail : str
        ``"read back 0"`` or the failure (for the user's final message).
    """

    servo_id: int
    verified: bool
    detail: str

    def __str__(self) -> str:
        state = "torque off" if self.verified else "torque NOT confirmed off"
        return f"servo {self.servo_id}: {state} ({self.detail})"
