# Boot: the board the flash names (board.json; cmmfw.boards), then the controller on it.
# mpremote's interrupt (KeyboardInterrupt) holds the motors and stops the watchdog for the REPL;
# any other death of the loop is reported as FAULT_INTERNAL, then the watchdog restarts it.
from cmmfw import boards
from cmmfw.app import Controller

board = boards.load()  # a BoardError names the file and the field: nothing runs on a board it cannot name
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
