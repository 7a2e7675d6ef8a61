"""The two tendon servos: a Protocol 2.0 bus through the real ``dynamixel_sdk``.

:class:`ServoBus` opens the port, pings and configures every servo (position
mode, the safe tendon range written to the servo's own position limits) and
enables torque only while it is used as a context manager::

    with ServoBus(ServoBusConfig(port="/dev/ttyUSB0")) as bus:
        bus.move_to([2100, 1900])
        bus.read_positions()          # -> array([2100, 1900])

Leaving the block, by return, exception or Ctrl-C, switches torque off on
every servo that still answers.  Every failure is a :class:`ServoError`
subclass that names the port, the servo and what happened; a goal outside the
configured limits is a :class:`ServoLimitError` (a ``ValueError``) raised
before anything is sent.  The exceptions live in :mod:`poe.hardware.servo_errors`.

(Over 400 lines for a reason: it is one class, the bus, whose register access, retries, torque
handling and motion share the SDK handles and the port; splitting it would spread that state.)
"""

from __future__ import annotations

import logging
import os
import time

import numpy as np

from .._optional import require_package
from .config import ServoBusConfig
from .control_table import OperatingMode, register
from .protocol import ERRBIT_ALERT, ErrorNumber, HardwareErrorBit
from . import servo_errors
from .servo_errors import (
    ServoCommandError,
    ServoCommunicationError,
    ServoError,
    ServoHardwareError,
    ServoLimitError,
    ServoNotFoundError,
    ServoPortError,
    ServoTimeoutError,
    TorqueOff,
)

__all__ = [*servo_errors.__all__, "ServoBus"]

logger = logging.getLogger(__name__)


def _port_handler(sdk, port_name: str, latency_timer_ms: float):
    """An SDK PortHandler whose status timeout uses ``latency_timer_ms`` (the SDK fixes 16 ms)."""

    class PortHandler(sdk.PortHandler):
        def setPacketTimeout(self, packet_length):
            self.packet_start_time = self.getCurrentTime()
            self.packet_timeout = self.tx_time_per_byte * packet_length + 2.0 * latency_timer_ms + 2.0

    return PortHandler(port_name)


class ServoBus:
    """Servos on one Protocol 2.0 bus, as configured by ``config``.

    Parameters
    ----------
    config : ServoBusConfig
    """

    def __init__(self, config: ServoBusConfig) -> None:
        self.config = config
        self.ids = tuple(config.ids)
        self._lo = np.asarray(config.min_positions, dtype=np.int64)
        self._hi = np.asarray(config.max_positions, dtype=np.int64)
        self._sdk = None
        self._port = None
        self._ph = None
        self._torque = False
        #: per servo, what the last :meth:`disable_torque` did (read back), e.g. after leaving the ``with`` block
        self.torque_report: list[TorqueOff] = []

    # -- connection -------------------------------------------------------------------------
    @property
    def is_connected(self) -> bool:
        return self._port is not None

    @property
    def torque_enabled(self) -> bool:
        """Whether this bus last switched torque on (and has not switched it off since)."""
        return self._torque

    def connect(self, *, reboot_on_error: bool | None = None) -> "ServoBus":
        """Open the port, ping every servo, check errors and configure position mode.

        Torque stays off.  A servo that reports a hardware error is rebooted if
        ``reboot_on_error`` (default: ``config.reboot_on_error``), else it is an error.  Raises :class:`ServoPortError`, :class:`ServoNotFoundError`,
        :class:`ServoHardwareError` or :class:`ServoCommunicationError`.
        """
        if self.is_connected:
            return self
        sdk = require_package("dynamixel_sdk", extra="hardware", purpose="driving the Dynamixel servos")
        cfg = self.config
        if not os.path.exists(cfg.port):
            raise ServoPortError(f"servo port {cfg.port!r} does not exist (is the USB2TTL adapter plugged in?)")
        port = _port_handler(sdk, cfg.port, cfg.latency_timer_ms)
        try:
            opened = port.openPort() and port.setBaudRate(cfg.baudrate)
        except Exception as exc:  # pyserial raises SerialException / OSError
            raise ServoPortError(f"cannot open servo port {cfg.port!r}: {exc}") from exc
        if not opened:
            raise ServoPortError(f"cannot open servo port {cfg.port!r} at {cfg.baudrate} baud")
        self._sdk, self._port, self._ph = sdk, port, sdk.PacketHandler(2.0)
        try:
            for servo_id in self.ids:
                self._ping(servo_id)
            reboot = self.config.reboot_on_error if reboot_on_error is None else reboot_on_error
            status = self._sync_read("hardware_error_status")
            for servo_id, value in zip(self.ids, status):
                if value and reboot:
                    logger.warning("servo %d reports hardware error %s; rebooting it", servo_id,
                                   HardwareErrorBit.describe(int(value)))
                    self.reboot(servo_id)
                    self._wait_for(servo_id)
                elif value:
                    self._raise_hardware(servo_id)
            self._configure()
        except BaseException:
            self.close()
            raise
        logger.info("servos %s connected on %s at %d baud", self.ids, cfg.port, cfg.baudrate)
        return self

    def _ping(self, servo_id: int) -> None:
        cfg = self.config
        model, result, error = self._ph.ping(self._port, servo_id)
        if result != self._sdk.COMM_SUCCESS:
            raise ServoNotFoundError(
                f"servo {servo_id} did not answer a ping on {cfg.port} at {cfg.baudrate} baud "
                f"({self._ph.getTxRxResult(result)}); check its ID, baud rate, cable and power",
                servo_id,
            )
        if cfg.model_number is not None and model != cfg.model_number:
            raise ServoNotFoundError(
                f"servo {servo_id} on {cfg.port} has model number {model}, expected {cfg.model_number}", servo_id
            )

    def _wait_for(self, servo_id: int, timeout_s: float = 2.0) -> None:
        deadline = time.monotonic() + timeout_s
        while True:
            try:
                self._ping(servo_id)
                return
            except ServoNotFoundError:
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.05)

    def _configure(self) -> None:
        cfg = self.config
        self.disable_torque(strict=True)
        for k, servo_id in enumerate(self.ids):
            self._write(servo_id, "operating_mode", OperatingMode.POSITION, only_if_different=True)
            if cfg.write_limits_to_eeprom:
                self._write(servo_id, "max_position_limit", int(self._hi[k]), only_if_different=True)
                self._write(servo_id, "min_position_limit", int(self._lo[k]), only_if_different=True)
            self._write(servo_id, "profile_acceleration", cfg.profile_acceleration)
            self._write(servo_id, "profile_velocity", cfg.profile_velocity)

    def close(self) -> None:
        """Switch torque off on every servo that answers and close the port (idempotent)."""
        if self._port is None:
            return
        try:
            self.disable_torque(strict=False)
        finally:
            try:
                self._port.closePort()
            except Exception as exc:  # the device may have vanished
                logger.warning("closing servo port %s failed: %s", self.config.port, exc)
            self._port = None
            logger.info("servo port %s closed", self.config.port)

    def __enter__(self) -> "ServoBus":
        self.connect()
        try:
            self.enable_torque()
        except BaseException:
            self.close()
            raise
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # -- register access ---------------------------------------------------------------------
    def _require_connected(self) -> None:
        if self._port is None:
            raise ServoError("servo bus is not connected; call connect() or use it as a context manager")

    def _retrying(self, what: str, func):
        attempts = self.config.retries + 1
        for attempt in range(attempts):
            try:
                return func()
            except ServoCommunicationError as exc:
                if attempt + 1 == attempts:
                    raise
                logger.warning("%s failed (%s); retrying (%d/%d)", what, exc, attempt + 1, attempts - 1)

    def _txrx(self, what: str, servo_id: int, call):
        """Run one SDK request, mapping its result and error byte to exceptions."""
        self._port.is_using = False  # an exception inside the SDK can leave it set
        try:
            out = call()
        except Exception as exc:  # pyserial errors when the adapter vanishes
            raise ServoCommunicationError(f"servo {servo_id}: {what} failed on {self.config.port}: {exc}", servo_id) from exc
        result, error = out[-2], out[-1]
        if result != self._sdk.COMM_SUCCESS:
            raise ServoCommunicationError(
                f"servo {servo_id}: {what} failed on {self.config.port}: {self._ph.getTxRxResult(result)}", servo_id
            )
        if error & ERRBIT_ALERT:
            self._raise_hardware(servo_id)
        if error & 0x7F:
            name = ErrorNumber.describe(error)
            raise ServoCommandError(f"servo {servo_id}: {what} refused: {name}", servo_id)
        return out[0] if len(out) == 3 else None

    def _raise_hardware(self, servo_id: int) -> None:
        status = self.read(servo_id, "hardware_error_status", check_alert=False)
        names = ", ".join(HardwareErrorBit.describe(status)) or "unknown"
        raise ServoHardwareError(
            f"servo {servo_id} reports a hardware error ({names}; status {status:#04x}) and has shut down its torque; "
            "remove the cause, then reboot it (ServoBus.reboot) or power-cycle",
            servo_id,
            status,
        )

    def read(self, servo_id: int, name: str, *, check_alert: bool = True) -> int:
        """Read register ``name`` (see :mod:`poe.hardware.control_table`) of one servo."""
        self._require_connected()
        reg = register(name)
        readers = {1: self._ph.read1ByteTxRx, 2: self._ph.read2ByteTxRx, 4: self._ph.read4ByteTxRx}

        def once():
            if check_alert:
                value = self._txrx(f"reading {name}", servo_id, lambda: readers[reg.size](self._port, servo_id, reg.address))
            else:
                value, result, _ = readers[reg.size](self._port, servo_id, reg.address)
                if result != self._sdk.COMM_SUCCESS:
                    raise ServoCommunicationError(f"servo {servo_id}: reading {name} failed", servo_id)
            return reg.decode(int(value).to_bytes(reg.size, "little"))

        return self._retrying(f"reading {name} of servo {servo_id}", once)

    def _write(self, servo_id: int, name: str, value: int, *, only_if_different: bool = False) -> None:
        reg = register(name)
        if only_if_different and self.read(servo_id, name) == value:
            return
        writers = {1: self._ph.write1ByteTxRx, 2: self._ph.write2ByteTxRx, 4: self._ph.write4ByteTxRx}
        raw = int.from_bytes(reg.encode(value), "little")
        self._retrying(
            f"writing {name} of servo {servo_id}",
            lambda: self._txrx(f"writing {name}={value}", servo_id, lambda: writers[reg.size](self._port, servo_id, reg.address, raw)),
        )

    def _sync_read(self, name: str) -> np.ndarray:
        reg = register(name)

        def once():
            group = self._sdk.GroupSyncRead(self._port, self._ph, reg.address, reg.size)
            for servo_id in self.ids:
                group.addParam(servo_id)
            self._port.is_using = False
            try:
                result = group.txRxPacket()
            except Exception as exc:
                raise ServoCommunicationError(f"sync read of {name} failed on {self.config.port}: {exc}") from exc
            missing = [i for i in self.ids if not group.isAvailable(i, reg.address, reg.size)]
            if result != self._sdk.COMM_SUCCESS or missing:
                raise ServoCommunicationError(
                    f"sync read of {name} failed on {self.config.port}: {self._ph.getTxRxResult(result)}; "
                    f"no answer from servo(s) {missing}",
                    missing[0] if missing else None,
                )
            raw = [group.getData(i, reg.address, reg.size) for i in self.ids]
            return np.array([reg.decode(int(v).to_bytes(reg.size, "little")) for v in raw], dtype=np.int64)

        return self._retrying(f"sync read of {name}", once)

    # -- torque, motion ------------------------------------------------------------------------
    def enable_torque(self) -> None:
        """Switch torque on for every servo (position mode holds the present position)."""
        self._require_connected()
        present = self.read_positions()
        self._send_goal(np.clip(present, self._lo, self._hi))
        for servo_id in self.ids:
            self._write(servo_id, "torque_enable", 1)
        self._torque = True

    def disable_torque(self, *, strict: bool = False, verify: bool = True) -> bool:
        """Switch torque off on every servo and (``verify``) read Torque Enable back.

        Parameters
        ----------
        strict : bool
            Raise the first failure (after trying every servo) instead of logging it.
        verify : bool
            Read Torque Enable back after the write; only a 0 read back counts as confirmed.

        Returns
        -------
        bool
            True if every servo confirmed. :attr:`torque_report` holds one :class:`TorqueOff` per servo.
        """
        self._require_connected()
        failures, report = [], []
        for servo_id in self.ids:
            try:
                try:
                    self._write(servo_id, "torque_enable", 0)
                except ServoHardwareError:
                    pass  # a shut-down servo has torque off already and still accepts the write
                value = self.read(servo_id, "torque_enable", check_alert=False) if verify else 0
                if value != 0:
                    raise ServoCommandError(f"servo {servo_id}: Torque Enable reads {value} after writing 0", servo_id)
                report.append(TorqueOff(servo_id, True, "read back 0" if verify else "written, not read back"))
            except ServoError as exc:
                failures.append(exc)
                report.append(TorqueOff(servo_id, False, str(exc)))
                logger.error("could not switch torque off on servo %d: %s", servo_id, exc)
        self._torque = False
        self.torque_report = report
        if failures and strict:
            raise failures[0]
        return not failures

    def check_limits(self, positions) -> np.ndarray:
        """Validate goal ``positions`` (n_servos,) int against the safe range; returns them as int64."""
        goal = np.asarray(positions)
        if goal.dtype.kind not in "iuf":
            raise TypeError(f"positions: expected integer pulses, got dtype {goal.dtype} ({goal.tolist()!r})")
        if goal.shape != (len(self.ids),):
            raise ServoLimitError(f"positions: expected shape ({len(self.ids)},), got {goal.shape}")
        if not np.all(np.isfinite(goal)) or np.any(goal != np.round(goal)):
            raise ServoLimitError(f"positions: expected integer pulses, got {goal.tolist()}")
        goal = goal.astype(np.int64)
        bad = (goal < self._lo) | (goal > self._hi)
        if bad.any():
            k = int(np.flatnonzero(bad)[0])
            raise ServoLimitError(
                f"goal {goal[k]} for servo {self.ids[k]} outside its safe range [{self._lo[k]}, {self._hi[k]}]"
            )
        return goal

    def _send_goal(self, goal: np.ndarray) -> None:
        reg = register("goal_position")

        def once():
            group = self._sdk.GroupSyncWrite(self._port, self._ph, reg.address, reg.size)
            for servo_id, value in zip(self.ids, goal):
                group.addParam(servo_id, list(reg.encode(int(value))))
            self._port.is_using = False
            try:
                result = group.txPacket()
            except Exception as exc:
                raise ServoCommunicationError(f"sync write of goal positions failed on {self.config.port}: {exc}") from exc
            if result != self._sdk.COMM_SUCCESS:
                raise ServoCommunicationError(
                    f"sync write of goal positions failed on {self.config.port}: {self._ph.getTxRxResult(result)}"
                )

        self._retrying("sync write of goal positions", once)

    def set_goal_positions(self, positions) -> np.ndarray:
        """Send goal ``positions`` (n_servos,) int pulses to all servos at once (sync write)."""
        self._require_connected()
        goal = self.check_limits(positions)
        if not self._torque:
            raise ServoError("torque is off; use the bus as a context manager or call enable_torque()")
        self._send_goal(goal)
        return goal

    def read_positions(self) -> np.ndarray:
        """Present positions, (n_servos,) int64 pulses (sync read)."""
        self._require_connected()
        return self._sync_read("present_position")

    def check_hardware_errors(self) -> None:
        """Raise :class:`ServoHardwareError` if any servo reports a hardware error."""
        self._require_connected()
        status = self._sync_read("hardware_error_status")
        for servo_id, value in zip(self.ids, status):
            if value:
                self._raise_hardware(servo_id)

    def move_to(self, positions, *, timeout_s: float | None = None, tolerance: int | None = None) -> np.ndarray:
        """Send a goal and wait until every servo is within ``tolerance`` pulses of it.

        Returns
        -------
        (n_servos,) int64
            Present positions on arrival.
        """
        goal = self.set_goal_positions(positions)
        timeout_s = self.config.move_timeout_s if timeout_s is None else timeout_s
        tolerance = self.config.position_tolerance if tolerance is None else tolerance
        deadline = time.monotonic() + timeout_s
        while True:
            self.check_hardware_errors()
            present = self.read_positions()
            if np.all(np.abs(present - goal) <= tolerance):
                return present
            if time.monotonic() > deadline:
                raise ServoTimeoutError(
                    f"servos {list(self.ids)} did not reach goal {goal.tolist()} within {timeout_s} s "
                    f"(present {present.tolist()}); is a tendon blocked?"
                )
            time.sleep(0.01)

    def reboot(self, servo_id: int) -> None:
        """Reboot one servo (clears its hardware error; torque comes back off)."""
        self._require_connected()
        self._retrying(f"reboot of servo {servo_id}", lambda: self._txrx("reboot", servo_id, lambda: self._ph.reboot(self._port, servo_id)))
        self._torque = False
