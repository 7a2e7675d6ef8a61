"""The emulator as seen by the real dynamixel-sdk over a pty."""

from __future__ import annotations

import time

import pytest

from poe.hardware.control_table import MODEL_NUMBER_XC330_M288_T, XC330_M288_T

# a hung device must fail the test, not the CI run
pytestmark = pytest.mark.timeout(120)

sdk = pytest.importorskip("dynamixel_sdk")


@pytest.fixture
def link(emulator, monkeypatch):
    # the SDK waits 2 * LATENCY_TIMER + 2 ms for a status packet; the emulator is another process
    monkeypatch.setattr(sdk.port_handler, "LATENCY_TIMER", 50)
    port = sdk.PortHandler(emulator.port)
    assert port.openPort() and port.setBaudRate(57600)
    yield emulator, port, sdk.PacketHandler(2.0)
    port.closePort()


def test_ping_reports_xc330_and_absent_ids_time_out(link):
    emu, port, ph = link
    assert ph.ping(port, 1) == (MODEL_NUMBER_XC330_M288_T, sdk.COMM_SUCCESS, 0)
    assert ph.ping(port, 7)[1] == sdk.COMM_RX_TIMEOUT
    found, result = ph.broadcastPing(port)
    assert result == sdk.COMM_SUCCESS and sorted(found) == [1, 2]


def test_read_write_registers_at_xc330_addresses(link):
    emu, port, ph = link
    assert ph.read1ByteTxRx(port, 1, 11) == (3, sdk.COMM_SUCCESS, 0)  # operating mode: position
    assert ph.read4ByteTxRx(port, 2, 132)[0] == 2048  # present position
    assert ph.write1ByteTxRx(port, 1, 65, 1) == (sdk.COMM_SUCCESS, 0)  # LED
    assert emu.register(1, "led") == 1
    # read-only register: access error
    assert ph.write4ByteTxRx(port, 1, 132, 5) == (sdk.COMM_SUCCESS, 7)


def test_eeprom_is_locked_while_torque_is_on(link):
    emu, port, ph = link
    assert ph.write4ByteTxRx(port, 1, 48, 3000) == (sdk.COMM_SUCCESS, 0)
    ph.write1ByteTxRx(port, 1, 64, 1)
    assert ph.write4ByteTxRx(port, 1, 48, 3500) == (sdk.COMM_SUCCESS, 7)
    assert emu.register(1, "max_position_limit") == 3000


def test_goal_outside_position_limits_is_a_data_limit_error(link):
    emu, port, ph = link
    ph.write4ByteTxRx(port, 1, 48, 2500)
    assert ph.write4ByteTxRx(port, 1, 116, 2600) == (sdk.COMM_SUCCESS, 6)
    assert emu.register(1, "goal_position") == 2048


def test_sync_write_moves_and_sync_read_follows(link):
    emu, port, ph = link
    for i in (1, 2):
        ph.write1ByteTxRx(port, i, 64, 1)
    write = sdk.GroupSyncWrite(port, ph, 116, 4)
    write.addParam(1, list((2200).to_bytes(4, "little")))
    write.addParam(2, list((1900).to_bytes(4, "little")))
    assert write.txPacket() == sdk.COMM_SUCCESS
    time.sleep(0.2)  # 5500 pulses/s: 150 pulses take < 30 ms
    read = sdk.GroupSyncRead(port, ph, 132, 4)
    read.addParam(1)
    read.addParam(2)
    assert read.txRxPacket() == sdk.COMM_SUCCESS
    assert read.getData(1, 132, 4) == 2200
    assert read.getData(2, 132, 4) == 1900
    assert emu.register(2, "present_position") == 1900


def test_bulk_read_of_different_registers(link):
    emu, port, ph = link
    bulk = sdk.GroupBulkRead(port, ph)
    assert bulk.addParam(1, 0, 2) and bulk.addParam(2, 132, 4)
    assert bulk.txRxPacket() == sdk.COMM_SUCCESS
    assert bulk.getData(1, 0, 2) == MODEL_NUMBER_XC330_M288_T
    assert bulk.getData(2, 132, 4) == 2048


def test_corrupted_status_and_overload_alert(link):
    emu, port, ph = link
    emu.corrupt_next(1)
    assert ph.read1ByteTxRx(port, 1, 64)[1] == sdk.COMM_RX_CORRUPT
    assert ph.read1ByteTxRx(port, 1, 64)[1] == sdk.COMM_SUCCESS
    ph.write1ByteTxRx(port, 2, 64, 1)
    emu.inject_hardware_error(2)
    value, result, error = ph.read1ByteTxRx(port, 2, 70)
    assert result == sdk.COMM_SUCCESS and error & 0x80 and value == 0x20
    assert emu.register(2, "torque_enable") == 0  # overload is in the default Shutdown mask
    assert ph.reboot(port, 2)[0] == sdk.COMM_SUCCESS
    assert ph.read1ByteTxRx(port, 2, 70) == (0, sdk.COMM_SUCCESS, 0)


def test_control_table_sizes_do_not_overlap():
    regs = sorted(XC330_M288_T.values(), key=lambda r: r.address)
    for a, b in zip(regs, regs[1:]):
        assert a.address + a.size <= b.address, (a.name, b.name)
