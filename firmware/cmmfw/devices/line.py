# A serial line between a driver and a device's emulator, as the hardware has it: 8N1 at a baud
# rate, so each byte takes 10 bit times and a write queues behind the bytes still going out.
# Each end reads like machine.UART (read() -> bytes or None, any(), write()), which is all the
# drivers ask of a port: on the hardware the same drivers take a machine.UART, a PIO UART or a
# pyserial port. Time comes from the caller's clock (us), so the line runs at the board's time.
#
# Each direction is a FIFO of fixed size, allocated once (a UART's buffer): bytes beyond it are
# lost and counted (``overruns``), as a UART overruns. A growing list of (us, byte) here once
# fragmented the twin's heap until a 4 kB list could not grow: the emulator failed, not the firmware.

from array import array

FIFO = 1024  # bytes in flight or unread per direction: 0.27 s at 38400 baud, a second at 9600


class Fifo:
    """Bytes, each with its arrival (us), in arrival order, in preallocated rings."""

    def __init__(self, size=FIFO):
        self.size = size
        self.at = array("d", [0.0] * size)
        self.data = bytearray(size)
        self.head = self.n = 0
        self.overruns = 0

    def put(self, t, byte):
        if self.n == self.size:
            self.overruns += 1
            return
        k = (self.head + self.n) % self.size
        self.at[k], self.data[k] = t, byte
        self.n += 1

    def arrived(self, now):
        """How many bytes, from the oldest, have arrived by ``now`` (us)."""
        k = 0
        while k < self.n and self.at[(self.head + k) % self.size] <= now:
            k += 1
        return k

    def take(self, k, times=None):
        """The oldest ``k`` bytes, removed; their arrivals (us) appended to ``times`` where given."""
        out = bytearray(k)
        for j in range(k):
            i = (self.head + j) % self.size
            out[j] = self.data[i]
            if times is not None:
                times.append(self.at[i])
        self.head = (self.head + k) % self.size
        self.n -= k
        return bytes(out)


class End:
    """One end of a line: what it writes arrives at the other end after its bit times."""

    def __init__(self, line, out, into):
        self.line, self.out, self.into = line, out, into

    def write(self, data):
        """Queue ``data`` (bytes); returns how many were taken (all: a full FIFO loses the rest)."""
        self.line.send(self.out, data)
        return len(data)

    def send_at(self, data, at):
        """Queue ``data`` as sent at ``at`` (us): an emulator's device sends on its own clock."""
        self.line.send(self.out, data, at)

    def read_timed(self):
        """The bytes that have arrived, each with its arrival (us): what an emulator acts on."""
        q, times = self.line.fifos[self.into], []
        data = q.take(q.arrived(self.line.clock()), times)
        return [(times[k], data[k]) for k in range(len(data))]

    def any(self):
        return self.line.fifos[self.into].arrived(self.line.clock())

    def read(self, n=-1):
        """The bytes that have arrived (up to ``n``), or None for none, as machine.UART."""
        q = self.line.fifos[self.into]
        k = q.arrived(self.line.clock())
        if n >= 0:
            k = min(k, n)
        return q.take(k) if k else None


class Line:
    """Two directions, each a FIFO of (arrival us, byte); ``a`` and ``b`` are its two ends."""

    def __init__(self, baud, clock, fifo=FIFO):
        self.byte_us = 10000000 / baud
        self.clock = clock
        self.fifos = (Fifo(fifo), Fifo(fifo))
        self.free_at = [0.0, 0.0]  # when each direction's last queued byte has gone out
        self.a = End(self, 0, 1)
        self.b = End(self, 1, 0)

    def send(self, d, data, at=None):
        t = max(self.free_at[d], self.clock() if at is None else at)
        q = self.fifos[d]
        for byte in data:
            t += self.byte_us
            q.put(t, byte)
        self.free_at[d] = t
