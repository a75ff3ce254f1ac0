# Boards: what the controller needs from hardware, written down once in base.Board; each board is
# a subclass in its own module (sim: the virtual board under the unix port; rp2: a Raspberry Pi
# Pico with stepper drivers and the lasers' analogue outputs; rp2-zaber-ild: a Pico with the Zaber
# chain and the lasers' digital outputs on UARTs and PIO receivers; sim-zaber-ild: the virtual board
# through the thesis's devices' emulators; linux: CPython on a PC, the devices on USB-serial
# adapters). Which one runs is named on the flash: board.json {"board": NAME, ...its settings};
# without one, the sim board on the unix port (its settings in sim.json, written by the launcher)
# and the rp2 board on a Pico.
import json
import os
import sys

CONFIG = "board.json"


def _sim(cfg):
    from .sim import SimBoard
    return SimBoard(cfg)


def _sim_devices(cfg):
    from .sim_devices import DeviceSimBoard
    return DeviceSimBoard(cfg)


def _rp2_devices(cfg):
    from .rp2_devices import Rp2DevicesBoard
    return Rp2DevicesBoard(cfg)


def _linux(cfg):
    from .linux import LinuxBoard
    return LinuxBoard(cfg)


def _rp2(cfg):
    from .rp2 import Rp2Board
    return Rp2Board(cfg)


# imported only when chosen: a board's module needs its hardware's modules (machine, rp2)
BOARDS = {"sim": _sim, "sim-zaber-ild": _sim_devices, "rp2": _rp2, "rp2-zaber-ild": _rp2_devices,
          "linux": _linux}


class BoardError(Exception):
    pass


def config(files, platform):
    """(board name, its settings) from the flash's files (names) and sys.platform."""
    if CONFIG in files:
        with open(CONFIG) as f:
            cfg = json.load(f)
        name = cfg.get("board") if isinstance(cfg, dict) else None
        if name not in BOARDS:
            raise BoardError("%s: field 'board': one of %s, got %r" % (CONFIG, ", ".join(sorted(BOARDS)), name))
        return name, cfg
    if platform == "rp2":
        raise BoardError("%s missing: it names the board and its pins" % CONFIG)
    with open("sim.json") as f:
        cfg = json.load(f)
    # the launcher's sim board, on the plant's own motors and lasers or through the devices' emulators
    return ("sim-zaber-ild" if cfg.get("devices") else "sim"), cfg


def load():
    """The board this flash names, built from its settings."""
    name, cfg = config(os.listdir(), sys.platform)
    return BOARDS[name](cfg)
