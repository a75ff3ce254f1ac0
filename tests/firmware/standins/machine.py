# Stand-in for MicroPython's `machine` on the unix port: just enough of Pin, ADC, WDT and mem32 to
# import and exercise the rp2 board. Records what the board does; never touches hardware.
class Pin:
    OUT, IN, PULL_UP, IRQ_FALLING = 1, 0, 1, 2
    pins = {}

    def __init__(self, n, mode=0, pull=None):
        self.n, self.mode, self.v, self.handler = n, mode, 1, None
        Pin.pins[n] = self

    def value(self, v=None):
        if v is None:
            return self.v
        self.v = v

    def irq(self, handler, trigger, hard=False):
        self.handler = handler

    def fire(self):
        """Test hook: a falling edge on this pin."""
        self.v = 0
        if self.handler:
            self.handler(self)


class ADC:
    def __init__(self, ch):
        self.ch = ch
        self.u16 = 32768

    def read_u16(self):
        return self.u16


class UART:
    """UART 0 on the stand-in devices' Zaber chain, UART 1 on their laser a (bench.py)."""

    def __init__(self, n, baudrate=9600, tx=None, rx=None):
        import bench

        self.n, self.baudrate, self.end = n, baudrate, bench.uart(n)

    def write(self, data):
        return self.end.write(data)

    def any(self):
        return self.end.any()

    def read(self, n=-1):
        return self.end.read(n)


class WDT:
    """Records the timeout and the feeds."""

    last = None

    def __init__(self, timeout=5000):
        self.timeout, self.feeds = timeout, 0
        WDT.last = self

    def feed(self):
        self.feeds += 1


class _Mem32:
    """Registers, 0 until written (MicroPython's dict has no __missing__)."""

    def __init__(self):
        self.regs = {}

    def __getitem__(self, addr):
        return self.regs.get(addr, 0)

    def __setitem__(self, addr, value):
        self.regs[addr] = value


mem32 = _Mem32()


PWRON_RESET, WDT_RESET = 1, 3
RESET_CAUSE = [PWRON_RESET]  # a test sets what the next reset_cause() says


def reset_cause():
    return RESET_CAUSE[0]
