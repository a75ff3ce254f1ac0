# Boot: pick the board and run the controller. On the unix port that is the sim board
# (configured by sim.json beside this file); on a Raspberry Pi Pico the rp2 board.
import sys

from cmmfw.app import Controller

if sys.platform == "rp2":
    from cmmfw.boards import rp2 as board_module
else:
    from cmmfw.boards import sim as board_module

Controller(board_module.load()).run()
