# Boot: the board the flash names (board.json; cmmfw.boards), then the controller on it.
# mpremote's interrupt (KeyboardInterrupt) holds the motors and stops the watchdog for the REPL;
# any other death of the loop is reported as FAULT_INTERNAL and left on the flash for the next boot's
# identity (with the heap figures), then the watchdog restarts it.
import gc

from cmmfw import boards
from cmmfw.app import Controller
from cmmfw.runtime import mem_free

board = boards.load()  # a BoardError names the file and the field: nothing runs on a board it cannot name
controller = Controller(board)
try:
    controller.run()
except KeyboardInterrupt:
    board.hold()
    board.watchdog_stop()
    raise
except Exception as exc:  # noqa: BLE001 - whatever it was, the machine is held, the host told, the cause kept
    gc.collect()  # room for the record: a MemoryError leaves the heap full of the dead tick's garbage
    board.record_reset("exception: %s; heap %d B free after it, %d B least" % (
        ("%r" % (exc,))[:80], mem_free(), controller.stats["heap_low"]), exc)
    controller.crash(exc)
    raise
