# A serial line between a driver and a device's emulator, as the hardware has it: 8N1 at a baud
# rate, so each byte takes 10 bit times and a write queues behind the bytes still going out.
# Each end reads like machine.UART (read() -> bytes or None, any(), write()), which is all the
# drivers ask of a port: on the hardware the same drivers take a machine.UART, a PIO UART or a
# pyserial port. Time comes from the caller's clock (us), so the line runs at the board's time.


class End:
    """One end of a line: what it writes arrives at the other end after its bit times."""

    def __init__(self, line, out, into):
        self.line, self.out, self.into = line, out, into

    def write(self, data):
        """Queue ``data`` (bytes); returns how many were taken (all)."""
        self.line.send(self.out, data)
        return len(data)

    def send_at(self, data, at):
        """Queue ``data`` as sent at ``at`` (us): an emulator's device sends on its own clock."""
        self.line.send(self.out, data, at)

    def read_timed(self):
        """The bytes that have arrived, each with its arrival (us): what an emulator acts on."""
        got = self.line.arrived(self.into)
        del self.line.queues[self.into][:len(got)]
        return got

    def any(self):
        return len(self.line.arrived(self.into))

    def read(self, n=-1):
        """The bytes that have arrived (up to ``n``), or None for none, as machine.UART."""
        got = self.line.take(self.into, n)
        return got or None


class Line:
    """Two directions, each a list of (arrival us, byte); ``a`` and ``b`` are its two ends."""

    def __init__(self, baud, clock):
        self.byte_us = 10000000 / baud
        self.clock = clock
        self.queues = ([], [])
        self.free_at = [0.0, 0.0]  # when each direction's last queued byte has gone out
        self.a = End(self, 0, 1)
        self.b = End(self, 1, 0)

    def send(self, d, data, at=None):
        t = max(self.free_at[d], self.clock() if at is None else at)
        q = self.queues[d]
        for byte in data:
            t += self.byte_us
            q.append((t, byte))
        self.free_at[d] = t

    def arrived(self, d):
        now = self.clock()
        q = self.queues[d]
        k = 0
        while k < len(q) and q[k][0] <= now:
            k += 1
        return q[:k]

    def take(self, d, n):
        got = self.arrived(d)
        if n >= 0:
            got = got[:n]
        q = self.queues[d]
        del q[:len(got)]
        return bytes([b for _, b in got])
