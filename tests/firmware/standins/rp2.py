# Stand-in for MicroPython's `rp2` on the unix port: the PIO assembler decorator records the
# program (as MicroPython does, by running the function with the instruction names in its
# globals) and StateMachine records the words put into its FIFO.
class PIO:
    OUT_LOW, OUT_HIGH, IN_LOW, SHIFT_LEFT, SHIFT_RIGHT, JOIN_RX = 0, 1, 0, 0, 1, 2


NAMES = ("label", "pull", "out", "set", "mov", "jmp", "wrap_target", "wrap", "nop", "irq", "wait", "push", "in_")
REGS = ("x", "y", "isr", "osr", "pin", "pins", "pindirs", "x_dec", "y_dec", "not_x", "not_y", "block", "noblock")


class Instruction:
    """What an instruction call gives the assembler: ``[n]`` adds a delay, as in MicroPython."""

    def __init__(self, prog, entry):
        self.prog, self.entry = prog, entry
        prog.append(entry)

    def __getitem__(self, delay):
        self.prog[self.prog.index(self.entry)] = self.entry + (("delay", delay),)
        return self


def asm_pio(**kw):
    def decorate(f):
        prog = []
        g = f.__globals__
        saved = {k: g[k] for k in NAMES + REGS if k in g}
        for name in NAMES:
            g[name] = (lambda n: (lambda *a: Instruction(prog, (n,) + a)))(name)
        for reg in REGS:
            g[reg] = reg
        try:
            f()
        finally:
            for k in NAMES + REGS:
                if k in saved:
                    g[k] = saved[k]
                elif k in g:
                    del g[k]
        return prog
    return decorate


class StateMachine:
    """Records a stepper's words; a receiver's (in_base given) FIFO holds what the stand-in devices
    (bench.py) sent on its line, each byte in a word's top 8 bits as the PIO program pushes it."""

    machines = {}

    def __init__(self, n, prog, freq=0, set_base=None, in_base=None, jmp_pin=None):
        self.n, self.prog, self.freq, self.words, self.on = n, prog, freq, [], 0
        self.line = None
        if in_base is not None:
            import bench

            self.line = bench.receiver(n)
        StateMachine.machines[n] = self

    def rx_fifo(self):
        return self.line.any()

    def get(self):
        # what rx_fifo counted, without running the devices again: a byte a time, each running the
        # world on, cost more than the world itself and, on a starved PC, fell further behind per byte
        return self.line.end.read(1)[0] << 24

    def active(self, v):
        self.on = v

    def put(self, w):
        self.words.append(w)

    def restart(self):
        self.words.append("restart")
