# What the controller needs of its interpreter beyond the board: a microsecond clock for its own
# loop timing and the garbage collector's controls. MicroPython has them in time and gc; the
# linux board runs the same controller under CPython, which gets equivalents here.
import gc
import sys
import time

try:
    ticks_us, ticks_diff = time.ticks_us, time.ticks_diff
    mem_alloc, mem_free = gc.mem_alloc, gc.mem_free
    print_exception = sys.print_exception

    def gc_on_demand():
        """Collect only when the heap is full (the loop collects in its slack): MicroPython."""
        gc.threshold(-1)

except AttributeError:  # CPython: reference counting frees at once; its cyclic collector stays automatic
    import traceback

    def print_exception(exc, file):
        traceback.print_exception(exc, file=file)

    def ticks_us():
        return time.monotonic_ns() // 1000

    def ticks_diff(a, b):
        return a - b

    def mem_alloc():
        return 0  # the loop's slack collection never falls due

    def mem_free():
        return 0  # not known: the interpreter's heap is the process's

    def gc_on_demand():
        pass
