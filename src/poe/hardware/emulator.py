"""A Dynamixel Protocol 2.0 servo bus emulated on a pseudo-terminal.

The emulator opens a pty and serves XC330-M288-T servos on it: real packets
with CRC and byte stuffing, the XC330 control table, ping / read / write /
reg-write / action / reboot / factory reset / sync read / sync write / bulk
read / bulk write.  Any serial client, in particular the real
``dynamixel_sdk``, talks to its slave device (``/dev/pts/N``) as to a USB2TTL
adapter.  It lets a user dry-run ``poe-collect`` and lets the tests exercise
the servo stack without hardware.

Faults can be injected while it runs: a hardware error (e.g. overload, which
switches torque off as the firmware does), a mute bus (instructions are still
executed but no status packet comes back), an unplugged bus (nothing is
received), a servo that has vanished, or corrupted status packets.

The bus runs in its own process (so that the client's busy-waiting cannot
delay answers past the SDK's timeout); :class:`ServoEmulator` controls it::

    with ServoEmulator(ids=(1, 2)) as emu:
        port = emu.port                     # give this to ServoBusConfig.port
        emu.inject_hardware_error(2)        # overload on servo 2
        emu.register(1, "torque_enable")    # -> 0

Run ``python -m poe.hardware.emulator --ids 1 2`` to serve a bus in the
foreground for a dry run; it prints the port.
"""

from __future__ import annotations

import json
import logging
import os
import select
import subprocess
import sys
import tty

from .emulated_bus import BusState, EmulatedServo
from .protocol import HardwareErrorBit, PacketParser

__all__ = ["EmulatedServo", "BusState", "ServoEmulator", "serve_forever", "main"]

logger = logging.getLogger(__name__)

def _open_pty() -> tuple[int, int, str]:
    master, slave = os.openpty()
    tty.setraw(slave)
    return master, slave, os.ttyname(slave)


def serve_forever(state: BusState, master: int, control_in=None, control_out=None) -> None:
    """Serve ``state`` on pty ``master``; stop when the control stream ends or says stop.

    Parameters
    ----------
    state : BusState
    master : int
        File descriptor of the pty master.
    control_in, control_out : text streams, optional
        JSON lines ``["command", arg, ...]`` in; ``["ok", value]`` or
        ``["error", message]`` out, one answer per command.
    """
    parser = PacketParser()
    fds = [master] + ([control_in] if control_in is not None else [])
    while True:
        readable, _, _ = select.select(fds, [], [], 0.5)
        if master in readable:
            try:
                data = os.read(master, 4096)
            except OSError:
                data = b""
            for packet in parser.feed(data):
                reply = state.handle(packet)
                if reply:
                    os.write(master, reply)
        if control_in is not None and control_in in readable:
            line = control_in.readline()
            if not line:
                return
            message = json.loads(line)
            if message[0] == "stop":
                return
            try:
                answer = ["ok", state.control(*message)]
            except Exception as exc:  # report the error to the controlling process
                answer = ["error", repr(exc)]
            control_out.write(json.dumps(answer) + "\n")
            control_out.flush()


class ServoEmulator:
    """Runs a :class:`BusState` on a pty in a child process.

    Parameters
    ----------
    ids : sequence of int
        Servo IDs on the bus.
    positions : sequence of int, optional
        Initial present positions (pulses), default 2048 each.
    max_speed : float
        Speed in pulses/s when Profile Velocity is 0 (about 81 rev/min).

    Attributes
    ----------
    port : str
        The pty slave device to open as a serial port.
    """

    def __init__(self, ids=(1, 2), positions=None, max_speed: float = 5500.0) -> None:
        self.ids = tuple(int(i) for i in ids)
        if positions is not None and len(positions) != len(self.ids):
            raise ValueError(f"positions: expected {len(self.ids)} values, got {len(positions)}")
        self.positions = None if positions is None else [int(p) for p in positions]
        self.max_speed = float(max_speed)
        self.port: str | None = None
        self._proc: subprocess.Popen | None = None

    def start(self) -> str:
        """Start the bus process; returns the port path."""
        cmd = [sys.executable, "-m", "poe.hardware.emulator", "--control", "--ids", *map(str, self.ids)]
        cmd += ["--max-speed", str(self.max_speed)]
        if self.positions is not None:
            cmd += ["--positions", *map(str, self.positions)]
        # its own session: a Ctrl-C in the terminal (SIGINT to the foreground process group) reaches only the
        # controlling process, which then still needs the bus to switch the torque off
        self._proc = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True, bufsize=1,
                                      start_new_session=True)
        ready, _, _ = select.select([self._proc.stdout], [], [], 30)
        line = self._proc.stdout.readline() if ready else ""
        if not line:
            self.stop()
            raise RuntimeError("servo emulator did not start within 30 s")
        self.port = json.loads(line)["port"]
        logger.info("servo emulator serving ids %s on %s", self.ids, self.port)
        return self.port

    def _call(self, *message):
        if self._proc is None or self._proc.poll() is not None:
            raise RuntimeError("servo emulator is not running")
        self._proc.stdin.write(json.dumps(message) + "\n")
        self._proc.stdin.flush()
        status, value = json.loads(self._proc.stdout.readline())
        if status == "error":
            raise RuntimeError(f"servo emulator: {value}")
        return value

    def register(self, servo_id: int, name: str) -> int:
        """Current value of register ``name`` of servo ``servo_id``."""
        return self._call("register", servo_id, name)

    def set_register(self, servo_id: int, name: str, value: int) -> None:
        """Set a register directly (bypassing the firmware checks)."""
        self._call("set_register", servo_id, name, value)

    def inject_hardware_error(self, servo_id: int, bits: int = HardwareErrorBit.OVERLOAD) -> None:
        """Raise a hardware error (default overload) on one servo."""
        self._call("inject", servo_id, bits)

    def remove_servo(self, servo_id: int) -> None:
        """Take one servo off the bus (it stops answering)."""
        self._call("remove", servo_id)

    def set_mute(self, mute: bool = True) -> None:
        """Servos still execute instructions but send no status packets."""
        self._call("mute", mute)

    def set_unplugged(self, unplugged: bool = True) -> None:
        """Nothing on the bus receives or answers (a pulled cable)."""
        self._call("unplugged", unplugged)

    def corrupt_next(self, count: int = 1) -> None:
        """Flip the CRC of the next ``count`` status packets."""
        self._call("corrupt", count)

    def received(self) -> list[tuple[int, int]]:
        """(id, instruction) of every packet received so far."""
        return [tuple(x) for x in self._call("received")]

    def kill(self) -> None:
        """End the bus process abruptly (the USB adapter vanishes)."""
        if self._proc is not None and self._proc.poll() is None:
            self._proc.kill()
            self._proc.wait(5)

    def stop(self) -> None:
        """Stop the bus process."""
        if self._proc is None:
            return
        try:
            if self._proc.poll() is None:
                self._proc.stdin.write(json.dumps(["stop"]) + "\n")
                self._proc.stdin.flush()
            self._proc.wait(5)
        except (BrokenPipeError, OSError, subprocess.TimeoutExpired):
            self._proc.kill()
            self._proc.wait(5)
        for stream in (self._proc.stdin, self._proc.stdout):
            try:
                stream.close()
            except OSError:
                pass
        self._proc = None

    def __enter__(self) -> "ServoEmulator":
        self.start()
        return self

    def __exit__(self, *exc) -> None:
        self.stop()


def main(argv=None) -> int:
    """Serve an emulated bus in the foreground: ``python -m poe.hardware.emulator --ids 1 2``."""
    import argparse

    parser = argparse.ArgumentParser(description="Emulate XC330-M288-T servos (Protocol 2.0) on a pty.")
    parser.add_argument("--ids", type=int, nargs="+", default=[1, 2])
    parser.add_argument("--max-speed", type=float, default=5500.0, help="pulses/s at Profile Velocity 0")
    parser.add_argument("--positions", type=int, nargs="+", default=None, help="initial positions (pulses)")
    parser.add_argument("--control", action="store_true", help="JSON-lines control on stdin/stdout (for ServoEmulator)")
    args = parser.parse_args(argv)
    master, slave, path = _open_pty()
    state = BusState(args.ids, args.positions, args.max_speed)
    try:
        if args.control:
            print(json.dumps({"port": path}), flush=True)
            serve_forever(state, master, sys.stdin, sys.stdout)
        else:
            print(f"emulated Dynamixel bus with ids {args.ids} on {path} (Ctrl-C to stop)", flush=True)
            serve_forever(state, master)
    except KeyboardInterrupt:
        pass
    finally:
        os.close(master)
        os.close(slave)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
