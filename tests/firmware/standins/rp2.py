# Stand-in for MicroPython's `rp2` on the unix port: the PIO assembler decorator records the
# program (as MicroPython does, by running the function with the instruction names in its
# globals) and StateMachine records the words put into its FIFO.
class PIO:
    OUT_LOW, OUT_HIGH, IN_LOW, SHIFT_LEFT, SHIFT_RIGHT = 0, 1, 0, 0, 1


NAMES = ("label", "pull", "out", "set", "mov", "jmp", "wrap_target", "wrap", "nop", "irq", "wait", "push", "in_")
REGS = ("x", "y", "isr", "osr", "pins", "pindirs", "x_dec", "y_dec", "not_x", "not_y", "block", "noblock")


def asm_pio(**kw):
    def decorate(f):
        prog = []
        g = f.__globals__
        saved = {k: g[k] for k in NAMES + REGS if k in g}
        for name in NAMES:
            g[name] = (lambda n: (lambda *a: prog.append((n,) + a)))(name)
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
    machines = {}

    def __init__(self, n, prog, freq=0, set_base=None):
        self.n, self.prog, self.freq, self.words, self.on = n, prog, freq, [], 0
        StateMachine.machines[n] = self

    def active(self, v):
        self.on = v

    def put(self, w):
        self.words.append(w)

    def restart(self):
        self.words.append("restart")
