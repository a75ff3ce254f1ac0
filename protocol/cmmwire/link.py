# The two ends of the link, composed of framing, codec and reliability. Sans-IO: bytes in
# through receive_data(), bytes out from data_to_send(), time passed in as integers (us).

from .codec import BY_NAME
from .framing import Decoder, encode
from .reliable import EVENT_RING, NONE_YET, EventReceiver, Receiver, Sender, seq_diff
from .table import C2H, DATAGRAM, E_PAYLOAD, E_UNKNOWN, H2C, PROTOCOL_VERSION, TABLE_HASH, URGENT

RESYNC_BACKSTEP = 64  # a controller sequence this far behind means it restarted
# bytes the controller queues for the host: about half a second of its stream (7 kB/s), 16 frames of the
# largest; more means the host is not reading, and then newer frames are dropped (counted) until it does
TX_BYTES = 4096
EVENTS = ("probe_event", "move_done", "fault")  # numbered, kept by the controller, asked for again


class HostLink:
    """The host's end: reliable commands out, controller messages in, every loss counted."""

    def __init__(self, session, window=8, rto_us=20000):
        self.session = session & 0xFFFF
        self.decoder = Decoder(accept=C2H)
        self.sender = Sender(window=window, rto_us=rto_us)
        self.events = EventReceiver()
        self._own = []  # seqs of the link's own commands (resend_events): their results are not the caller's
        self.identity = None
        self.error = None
        self._out = []
        self._rx_seq = None
        self.stats = {"lost": 0, "duplicates": 0, "late": 0, "resyncs": 0, "before_handshake": 0,
                      "tx_frames": 0, "tx_bytes": 0}

    def connect(self):
        """Queue an identify; the link is up once ``identity`` is set (resend it until then)."""
        self._out.append(encode("identify", 0, {"session": self.session, "version": PROTOCOL_VERSION,
                                                "table_hash": TABLE_HASH}))

    def command(self, name, **fields):
        """Queue a reliable command; returns its sequence number (results come from ``results()``)."""
        spec = BY_NAME[name]
        if spec.direction != H2C or spec.delivery == DATAGRAM:
            raise ValueError("%s is not a host command" % name)
        spec.encode(fields)  # refuse bad fields now, not at send time
        return self.sender.queue(lambda seq: encode(name, seq, fields))

    def datagram(self, name, **fields):
        """Queue an unacknowledged host message (heartbeat, clock_query)."""
        spec = BY_NAME[name]
        if spec.direction != H2C or spec.delivery != DATAGRAM:
            raise ValueError("%s is not a host datagram" % name)
        self._out.append(encode(name, 0, fields))

    def receive_data(self, data, now_us):
        """Feed bytes from the controller; returns the messages for the application, in order."""
        out = []
        for msg in self.decoder.feed(data):
            if msg.name == "heartbeat_reply" and self.identity is not None and msg.boot != self.identity.boot:
                # started again since the handshake; checked before the frame counter, under which a
                # restart within 64 frames looks like late frames
                self.stats["resyncs"] += 1
            if not self._in_sequence(msg.seq):
                continue
            if msg.name == "ack":
                self.sender.on_ack(msg.last, msg.codes, now_us)
            elif msg.name == "identity":
                self._on_identity(msg)
                out.append(msg)
            elif self.identity is None:
                self.stats["before_handshake"] += 1
            elif msg.name in EVENTS:
                if self.events.on_event(msg.event_seq):
                    out.append(msg)
            else:
                if msg.name == "state":
                    self.events.on_newest(msg.event_seq)
                out.append(msg)
        return out

    @property
    def rx_seq(self):
        """The newest controller frame number taken in order (any message, acks included), or None."""
        return self._rx_seq

    def _in_sequence(self, seq):
        last = self._rx_seq
        self._rx_seq = seq
        if last is None:
            return True
        d = seq_diff(seq, last)
        if d >= 1:
            self.stats["lost"] += d - 1
            return True
        if d < -RESYNC_BACKSTEP:
            self.stats["resyncs"] += 1
            return True
        self._rx_seq = last
        self.stats["duplicates" if d == 0 else "late"] += 1
        return False

    def _on_identity(self, msg):
        if msg.session != self.session:
            return
        if msg.version != PROTOCOL_VERSION or msg.table_hash != TABLE_HASH:
            self.error = ("controller speaks protocol v%d with table 0x%08x, host v%d with table 0x%08x"
                          % (msg.version, msg.table_hash, PROTOCOL_VERSION, TABLE_HASH))
            return
        if self.identity is None:
            self.events.on_newest(msg.event_seq)
        self.identity = msg

    def handshake_error(self):
        """Why the handshake failed (names both versions), or None."""
        if self.error:
            return self.error
        peer = self.decoder.peer_version
        if self.identity is None and peer is not None:
            return "controller speaks protocol v%d, host v%d" % (peer, PROTOCOL_VERSION)
        return None

    def results(self):
        """(seq, result code) of acknowledged commands, each exactly once."""
        out = []
        for seq, code in self.sender.take_results():
            if seq in self._own:
                self._own.remove(seq)
            else:
                out.append((seq, code))
        return out

    def data_to_send(self, now_us):
        """Bytes to write now: datagrams, new commands, retransmissions, asks for lost events."""
        first = self.events.resend_from(now_us) if self.identity is not None else None
        if first is not None:
            self._own.append(self.command("resend_events", from_event=first))
        frames = self._out + self.sender.poll(now_us)
        self._out = []
        data = b"".join(frames)
        self.stats["tx_frames"] += len(frames)
        self.stats["tx_bytes"] += len(data)
        return data

    def all_stats(self):
        """Every counter of this end in one dict."""
        out = dict(self.decoder.stats)
        out.update(self.sender.stats)
        out.update(self.events.stats)
        out.update(self.stats)
        return out


class ControllerLink:
    """The controller's end: host commands delivered exactly once, in order, to ``handler``."""

    def __init__(self, identity, window=8, tx_bytes=TX_BYTES):
        self.identity = identity  # fields of the identity message but session
        self.decoder = Decoder(accept=H2C, malformed=True)
        self.receiver = Receiver(window=window)
        self.session = None
        self.tx_seq = 0
        self.event_seq = 0  # the newest event's number (state.event_seq)
        self.events = []  # the last EVENT_RING events (name, fields), for resend_events
        # the transmit queue: one buffer, allocated once; a frame that does not fit is dropped and
        # counted (a UART's full FIFO), never queued without bound while the host does not read
        self._tx = bytearray(tx_bytes)
        self._tx_view = memoryview(self._tx)
        self._tx_n = 0
        self._early = []  # urgent commands acted on ahead of sequence
        self.stats = {"tx_frames": 0, "tx_bytes": 0, "tx_dropped": 0}

    def receive_data(self, data, handler):
        """Feed bytes from the host. ``handler(msg)`` runs each delivered message and returns its
        result code (0 = ok) for reliable ones; returns the number of good frames seen."""
        msgs = self.decoder.feed(data)
        acked = False
        for msg in msgs:
            delivery = msg.spec.delivery
            if msg.fields is None:  # whole but malformed or unknown: refused by its number
                if delivery != DATAGRAM:
                    acked = True
                    if self.receiver.classify(msg.seq) == Receiver.DELIVER:
                        self.receiver.delivered(E_UNKNOWN if msg.name == "unknown" else E_PAYLOAD)
            elif msg.name == "identify":
                self._on_identify(msg)
            elif delivery == DATAGRAM:
                handler(msg)
            else:
                acked = True
                self._on_command(msg, delivery, handler)
        if acked:
            self.send("ack", self.receiver.ack())
        return len(msgs)

    def _on_command(self, msg, delivery, handler):
        verdict = self.receiver.classify(msg.seq)
        if verdict == Receiver.DELIVER:
            if msg.seq in self._early:
                self._early.remove(msg.seq)
                self.receiver.delivered(0)
            elif msg.name == "resend_events":
                self._resend(msg.from_event)
                self.receiver.delivered(0)
            else:
                self.receiver.delivered(handler(msg) or 0)
        elif verdict == Receiver.AHEAD and delivery == URGENT and msg.seq not in self._early:
            self._early.append(msg.seq)  # stop and e-stop act at once, and only once
            handler(msg)

    def _on_identify(self, msg):
        if msg.session != self.session:
            self.session = msg.session
            self.receiver = Receiver(window=self.receiver.window)
            self._early = []
        fields = dict(self.identity)
        fields["session"] = msg.session
        fields["version"] = PROTOCOL_VERSION
        fields["table_hash"] = TABLE_HASH
        fields["event_seq"] = self.event_seq
        self.send("identity", fields)

    def _resend(self, first):
        for ev in self.events:
            if seq_diff(ev[1]["event_seq"], first) >= 0:
                self.send(ev[0], ev[1])

    def event(self, name, fields):
        """Queue an event that must not be lost (one of EVENTS): numbered, and kept for the host to
        ask for again (``resend_events``) if its frame does not arrive."""
        self.event_seq = (self.event_seq + 1) & 0xFFFF
        fields["event_seq"] = self.event_seq
        self.events.append((name, fields))
        if len(self.events) > EVENT_RING:
            self.events.pop(0)
        self.send(name, fields)

    def reply_heartbeat(self, msg, tick):
        """Answer a heartbeat at controller tick ``tick`` (us), naming this boot."""
        self.send("heartbeat_reply", {"nonce": msg.nonce, "tick": tick & 0xFFFFFFFF, "boot": self.identity["boot"]})

    def send(self, name, fields):
        """Queue a controller message; every frame gets the next sequence number, a dropped one too
        (the host counts the gap as lost). Returns False if the queue had no room for it."""
        frame = encode(name, self.tx_seq, fields)
        self.tx_seq = (self.tx_seq + 1) & 0xFFFF
        end = self._tx_n + len(frame)
        if end > len(self._tx):
            self.stats["tx_dropped"] += 1
            return False
        self._tx_view[self._tx_n:end] = frame
        self._tx_n = end
        self.stats["tx_frames"] += 1
        return True

    def pending(self):
        """Bytes waiting in the transmit queue."""
        return self._tx_n

    def output(self):
        """The queued bytes, oldest first, as a view into the queue (valid until the next send or
        ``sent``): write what the line takes, then call ``sent`` with how much that was."""
        return self._tx_view[:self._tx_n]

    def sent(self, n):
        """``n`` bytes from the front of the queue went out."""
        left = self._tx_n - n
        if left > 0:
            self._tx_view[:left] = self._tx_view[n:self._tx_n]  # overlapping forward: a memmove
        self._tx_n = max(left, 0)
        self.stats["tx_bytes"] += n

    def data_to_send(self):
        """All bytes queued for the host, as bytes (a copy; the controller's loop writes ``output()``)."""
        data = bytes(self.output())
        self.sent(len(data))
        return data

    def all_stats(self):
        out = dict(self.decoder.stats)
        out.update(self.receiver.stats)
        out.update(self.stats)
        return out


__all__ = ["HostLink", "ControllerLink", "NONE_YET"]
