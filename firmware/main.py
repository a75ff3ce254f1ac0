# Boot: pick the board and run the controller. On the unix port that is the sim board
# (configured by sim.json beside this file); on a Raspberry Pi Pico the rp2 board.
# mpremote's interrupt (KeyboardInterrupt) holds the motors and stops the watchdog for the REPL;
# any other death of the loop is reported as FAULT_INTERNAL, then the watchdog restarts it.
import sys

from cmmfw.app import Controller

if sys.platform == "rp2":
    from cmmfw.boards import rp2 as board_module
else:
    from cmmfw.boards import sim as board_module

board = board_module.load()
controller = Controller(board)
try:
    controller.run()
except KeyboardInterrupt:
    board.hold()
    board.watchdog_stop()
    raise
except Exception as exc:  # noqa: BLE001 - whatever it was, the machine is held and the host told
    controller.crash(exc)
    raise
