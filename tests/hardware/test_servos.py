"""ServoBus (real dynamixel-sdk) against the pty emulator: motion, limits, errors, torque-off."""

from __future__ import annotations

import time

import numpy as np
import pytest

from poe.hardware.config import ServoBusConfig
from poe.hardware.protocol import HardwareErrorBit, Instruction
from poe.hardware.servos import (
    ServoBus,
    ServoCommunicationError,
    ServoHardwareError,
    ServoLimitError,
    ServoNotFoundError,
    ServoPortError,
)

# a hung device must fail the test, not the CI run
pytestmark = pytest.mark.timeout(120)


def config(emu, **kw) -> ServoBusConfig:
    # a generous status timeout: the emulator is another process on a possibly busy machine
    kw.setdefault("latency_timer_ms", 50.0)
    return ServoBusConfig(port=emu.port, **kw)


def test_connect_configures_limits_and_torque_only_while_in_use(emulator):
    with ServoBus(config(emulator, min_positions=(1600, 1500), max_positions=(2500, 2600))) as bus:
        assert bus.torque_enabled
        assert [emulator.register(i, "torque_enable") for i in (1, 2)] == [1, 1]
        assert emulator.register(1, "min_position_limit") == 1600
        assert emulator.register(2, "max_position_limit") == 2600
        assert emulator.register(1, "operating_mode") == 3
    assert [emulator.register(i, "torque_enable") for i in (1, 2)] == [0, 0]


def test_move_to_reaches_goal_and_reads_back(emulator):
    with ServoBus(config(emulator)) as bus:
        present = bus.move_to([2300, 1800])
        assert np.all(np.abs(present - [2300, 1800]) <= bus.config.position_tolerance)
        # the emulator's own state is the oracle
        assert emulator.register(1, "goal_position") == 2300
        assert emulator.register(2, "goal_position") == 1800
        # move_to returns once within tolerance, possibly still moving: compare the read-back with
        # the emulator's state only after both servos have stopped (otherwise the two reads race)
        deadline = time.monotonic() + 10.0
        while any(emulator.register(i, "moving") for i in (1, 2)):
            assert time.monotonic() < deadline, "the emulated servos did not stop within 10 s"
            time.sleep(0.01)
        truth = [emulator.register(1, "present_position"), emulator.register(2, "present_position")]
        assert truth == [2300, 1800]
        assert bus.read_positions().tolist() == truth


def test_goal_outside_limits_is_rejected_before_sending(emulator):
    with ServoBus(config(emulator)) as bus:
        before = len(emulator.received())
        with pytest.raises(ServoLimitError, match=r"goal 2600 for servo 2 outside its safe range \[1548, 2548\]"):
            bus.set_goal_positions([2048, 2600])
        with pytest.raises(ServoLimitError, match=r"positions: expected shape \(2,\), got \(3,\)"):
            bus.set_goal_positions([2048, 2048, 2048])
        with pytest.raises(ServoLimitError, match="expected integer pulses"):
            bus.set_goal_positions([2048.5, 2048])
        with pytest.raises(TypeError, match="positions: expected integer pulses, got dtype <U4"):
            bus.set_goal_positions(["2048", "2048"])
        assert len(emulator.received()) == before
        assert emulator.register(2, "goal_position") == 2048


def test_missing_port_is_a_clear_error(tmp_path):
    with pytest.raises(ServoPortError, match="does not exist"):
        ServoBus(ServoBusConfig(port=str(tmp_path / "ttyUSB9"))).connect()


def test_missing_id_names_the_servo(emulator):
    with pytest.raises(ServoNotFoundError, match="servo 3 did not answer a ping") as info:
        ServoBus(config(emulator, ids=(1, 3))).connect()
    assert info.value.servo_id == 3


def test_wrong_model_number(emulator):
    with pytest.raises(ServoNotFoundError, match="model number 1240, expected 1200"):
        ServoBus(config(emulator, model_number=1200)).connect()


def test_overload_flag_raises_and_torque_is_off(emulator):
    with pytest.raises(ServoHardwareError, match=r"servo 2 reports a hardware error \(overload") as info:
        with ServoBus(config(emulator)) as bus:
            bus.move_to([2100, 2100])
            emulator.inject_hardware_error(2, HardwareErrorBit.OVERLOAD)
            bus.move_to([2200, 2200])
    assert info.value.names == ["overload"]
    assert [emulator.register(i, "torque_enable") for i in (1, 2)] == [0, 0]


def test_overload_present_at_connect_and_reboot_clears_it(emulator):
    emulator.inject_hardware_error(1, HardwareErrorBit.OVERHEATING)
    with pytest.raises(ServoHardwareError, match="overheating"):
        ServoBus(config(emulator)).connect()
    assert emulator.register(1, "torque_enable") == 0
    bus = ServoBus(config(emulator, reboot_on_error=True)).connect()
    bus.check_hardware_errors()  # no error left
    bus.close()
    assert (1, Instruction.REBOOT) in emulator.received()
    assert emulator.register(1, "hardware_error_status") == 0


def test_exception_and_ctrl_c_leave_torque_off(emulator):
    for exc in (RuntimeError("crash"), KeyboardInterrupt()):
        with pytest.raises(type(exc)):
            with ServoBus(config(emulator)) as bus:
                bus.move_to([2100, 2000])
                assert emulator.register(1, "torque_enable") == 1
                raise exc
        assert [emulator.register(i, "torque_enable") for i in (1, 2)] == [0, 0]
        assert [str(r) for r in bus.torque_report] == ["servo 1: torque off (read back 0)",
                                                      "servo 2: torque off (read back 0)"]


def test_corrupted_packet_is_retried(emulator):
    with ServoBus(config(emulator, retries=2)) as bus:
        emulator.corrupt_next(2)
        assert bus.read_positions().tolist() == [2048, 2048]
        emulator.corrupt_next(10)
        with pytest.raises(ServoCommunicationError, match="sync read of present_position failed"):
            bus.read_positions()
        emulator.corrupt_next(0)


def test_communication_failure_mid_run_still_switches_torque_off(emulator):
    # the status line breaks: instructions still arrive, no answers come back
    with pytest.raises(ServoCommunicationError, match="no answer from servo"):
        with ServoBus(config(emulator, retries=0)) as bus:
            bus.move_to([2100, 2100])
            emulator.set_mute(True)
            bus.read_positions()
    emulator.set_mute(False)
    assert [emulator.register(i, "torque_enable") for i in (1, 2)] == [0, 0]
    # the writes arrived, but no servo could confirm them: the report says so instead of claiming torque-off
    assert [(r.servo_id, r.verified) for r in bus.torque_report] == [(1, False), (2, False)]
    assert all("NOT confirmed" in str(r) for r in bus.torque_report)


def test_adapter_vanishing_is_a_communication_error(emulator):
    bus = ServoBus(config(emulator, retries=0)).connect()
    bus.enable_torque()
    emulator.kill()
    with pytest.raises(ServoCommunicationError):
        bus.read_positions()
    bus.close()  # must not hang or raise
    assert not bus.is_connected


def test_servo_errors_share_one_base_class():
    from poe.hardware.servos import ServoError

    err = ServoLimitError("goal 1 for servo 2 outside its safe range", 2)
    assert isinstance(err, ServoError) and isinstance(err, ValueError) and err.servo_id == 2
