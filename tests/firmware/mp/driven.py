# A controller on a sim board with no host and a clock its script moves: for the scripts that drive
# the loop tick by tick (search_end_contact.py, loop_ticks.py). Their firmware and protocol folders
# are on sys.path before this is imported.
import json

from cmmfw.app import Controller
from cmmfw.boards.sim import SimBoard


class Msg:
    """A host command as the controller's handler reads it (its name, its fields as attributes)."""

    def __init__(self, name, **fields):
        self.name = name
        for k in fields:
            setattr(self, k, fields[k])


def driven(sim_json):
    """``(controller, board, now)``: ``now[0]`` is the board's clock (us); nothing on its serial line,
    configured, with no dead-man (no host to be silent)."""
    with open(sim_json) as f:
        cfg = json.load(f)
    cfg["truth_port"] = None
    board = SimBoard(cfg)
    now = [1000]
    board.ticks_us = lambda: now[0]
    board.serial_read = lambda: b""
    board.serial_write = lambda data: None
    c = Controller(board)
    c.configured = True
    c.deadman_us = 1 << 40
    return c, board, now
