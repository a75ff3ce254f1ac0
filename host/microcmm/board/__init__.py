"""Boards the host can start: the virtual board (the firmware under the MicroPython unix port)."""

from .virtual import VirtualBoard, sim_config

__all__ = ["VirtualBoard", "sim_config"]
