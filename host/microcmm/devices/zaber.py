"""Commissioning a Zaber T-LSR chain from the host (the PC on the chain's RS-232, before the
controller drives it): number the chain, list its stages (device id, firmware version, position,
status, speed and acceleration settings in the stage's data units), home, move one stage. Packets
are the firmware's (``cmmfw.devices.zaber``); the port is any pyserial URL (``/dev/ttyUSB0``,
``socket://…`` for the emulator), 9600 baud 8N1."""

from __future__ import annotations

import time
from dataclasses import dataclass

import serial
from cmmfw.devices import zaber as z

from ..errors import MicroCMMError

STATUS = {z.IDLE: "idle", z.HOMING: "homing", z.MOVING_AT_SPEED: "moving at speed",
          z.MOVING_ABSOLUTE: "moving", z.MOVING_RELATIVE: "moving"}


class DeviceError(MicroCMMError, RuntimeError):
    """A stage answered with an error, or not at all."""


@dataclass
class Stage:
    number: int
    device_id: int
    firmware: str
    position: int  # microsteps
    status: str
    speed: int  # the target speed setting, in the stage's data units (microsteps/s on the emulator)
    acceleration: int  # likewise

    def as_dict(self) -> dict:
        return dict(vars(self))


class Chain:
    """``with Chain(url) as chain: chain.survey()``."""

    def __init__(self, url: str, baud: int = z.BAUD, timeout_s: float = 0.5):
        self.url, self.timeout = url, timeout_s
        try:
            self.port = serial.serial_for_url(url, baudrate=baud, timeout=0.02)
        except (serial.SerialException, OSError, ValueError) as exc:
            raise DeviceError(f"{url}: cannot open the Zaber chain: {exc}") from exc
        self.reader = z.Reader()

    def __enter__(self) -> Chain:
        return self

    def __exit__(self, *exc) -> None:
        self.port.close()

    def request(self, device: int, command: int, data: int = 0, replies: int | None = 1,
                timeout_s: float | None = None) -> list[tuple[int, int, int]]:
        """Send one command; the replies ``(device, command, datum)``: ``replies`` of them, or with
        None all that come before the line has been quiet for the timeout (a broadcast's)."""
        self.port.reset_input_buffer()
        self.port.write(z.packet(device, command, data))
        timeout = self.timeout if timeout_s is None else timeout_s
        got, last = [], time.monotonic()
        while (replies is None or len(got) < replies) and time.monotonic() - last < timeout:
            data_ = self.port.read(64)
            now = time.monotonic()
            got += self.reader.feed(data_, int(now * 1e6))
            if data_:
                last = now
        errors = [(d, v) for d, c, v in got if c == z.ERROR]
        if errors:
            d, v = errors[0]
            raise DeviceError(f"zaber stage {d}: {z.ERRORS.get(v, 'error')} (error {v}, command {command})")
        if replies is not None and len(got) < replies:
            raise DeviceError(f"{self.url}: stage {device} did not answer command {command} within {timeout:.1f} s")
        return got

    def renumber(self) -> list[int]:
        """Number the stages by their place on the chain; the numbers that answered."""
        return sorted(d for d, c, _ in self.request(0, z.RENUMBER, replies=None) if c == z.RENUMBER)

    def survey(self) -> list[Stage]:
        """Every stage on the chain (renumbered first): id, firmware, position, status."""
        out = []
        for k in self.renumber():
            (_, _, dev_id), = self.request(k, z.RETURN_DEVICE_ID)
            (_, _, fw), = self.request(k, z.RETURN_FIRMWARE_VERSION)
            (_, _, pos), = self.request(k, z.RETURN_CURRENT_POSITION)
            (_, _, st), = self.request(k, z.RETURN_STATUS)
            (_, _, speed), = self.request(k, z.RETURN_SETTING, z.SET_TARGET_SPEED)
            (_, _, accel), = self.request(k, z.RETURN_SETTING, z.SET_ACCELERATION)
            out.append(Stage(k, dev_id, f"{fw // 100}.{fw % 100:02d}", pos, STATUS.get(st, str(st)), speed, accel))
        if not out:
            raise DeviceError(f"{self.url}: no stage answered the renumbering (cable, power, baud rate?)")
        return out

    def home(self, device: int, timeout_s: float = 120.0) -> int:
        """Home one stage; its position after (0, at its home sensor)."""
        (_, _, pos), = self.request(device, z.HOME, timeout_s=timeout_s)
        return pos

    def move(self, device: int, microsteps: int, timeout_s: float = 120.0) -> int:
        """Move one stage to ``microsteps``; where it stopped."""
        (_, _, pos), = self.request(device, z.MOVE_ABSOLUTE, microsteps, timeout_s=timeout_s)
        return pos
