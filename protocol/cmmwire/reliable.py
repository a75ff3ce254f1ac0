# Reliable host -> controller delivery: go-back-N with cumulative acknowledgements.
#
# The host numbers each reliable command (u16, wrapping), keeps at most `window` of them
# unacknowledged, and retransmits all of them when the oldest has waited a retransmit
# timeout (RTO, adapted from measured round trips as in TCP, Karn's rule, doubled on each
# retry). The controller delivers a frame only if it carries the next expected number:
# a lower number is a duplicate (not delivered; the last acknowledgement is repeated so a
# lost ack heals), a higher one arrived out of order (dropped; the host will resend it).
# Each acknowledgement carries the result codes of the last `window` commands, so a result
# is never lost with a lost ack. Pure state machines: time is passed in (us, integers).

from .table import NO_RESULT

NONE_YET = 0xFFFF


def seq_diff(a, b):
    """a - b on the u16 circle, in -32768 .. 32767."""
    d = (a - b) & 0xFFFF
    return d - 0x10000 if d >= 0x8000 else d


class Sender:
    """Host side. ``queue(frame_fn)`` -> seq; ``poll(now_us)`` -> frames to write; ``on_ack``."""

    def __init__(self, window=8, rto_us=20000, rto_min_us=5000, rto_max_us=1000000, max_tries=8,
                 give_up_us=5000000):
        # the link is given up only after max_tries sends and give_up_us of silence both: with a
        # measured round trip of a few ms, eight tries back off through only about a second, and a
        # busy host or a starved relay stalls longer than that without the controller being gone
        # (the controller's dead-man stops the machine meanwhile)
        self.window, self.max_tries, self.give_up_us = window, max_tries, give_up_us
        self.rto_min_us, self.rto_max_us = rto_min_us, rto_max_us
        self.rto_initial_us = self.rto_us = rto_us
        self.srtt_us = None
        self.rttvar_us = 0
        self.next_seq = 0
        self.waiting = []  # [seq, frame_fn] not yet sent (window full)
        self.unacked = []  # [seq, frame, first_sent_us, last_sent_us, tries]
        self.results = []  # (seq, code) ready for the caller
        self.failed = False
        self.stats = {"tx_commands": 0, "retransmits": 0, "acked": 0, "timeouts": 0}

    def queue(self, frame_fn):
        """Queue a command; ``frame_fn(seq)`` builds its frame bytes. Returns its sequence number."""
        seq = self.next_seq
        self.next_seq = (seq + 1) & 0xFFFF
        self.waiting.append((seq, frame_fn))
        return seq

    def in_flight(self):
        """Commands sent and not yet acknowledged, plus those waiting for room."""
        return len(self.unacked) + len(self.waiting)

    def poll(self, now_us):
        """Frames to write now: new commands while the window has room, then any retransmissions."""
        out = []
        if self.unacked and now_us - self.unacked[0][3] >= self.rto_us:
            self.stats["timeouts"] += 1
            oldest = self.unacked[0]
            if oldest[4] >= self.max_tries and now_us - oldest[2] >= self.give_up_us:
                self.failed = True
            self.rto_us = min(self.rto_us * 2, self.rto_max_us)
            for entry in self.unacked:
                entry[3], entry[4] = now_us, entry[4] + 1
                self.stats["retransmits"] += 1
                out.append(entry[1])
        while self.waiting and len(self.unacked) < self.window:
            seq, frame_fn = self.waiting.pop(0)
            frame = frame_fn(seq)
            self.unacked.append([seq, frame, now_us, now_us, 1])
            self.stats["tx_commands"] += 1
            out.append(frame)
        return out

    def on_ack(self, ack_seq, codes, now_us):
        """Apply an acknowledgement: drop what it covers, collect results, measure the round trip."""
        if ack_seq == NONE_YET and not codes:
            return
        base = (ack_seq - len(codes) + 1) & 0xFFFF
        before = len(self.unacked)
        remaining = []
        for entry in self.unacked:
            seq = entry[0]
            if seq_diff(seq, ack_seq) > 0:
                remaining.append(entry)
                continue
            k = seq_diff(seq, base)
            # an ack that covers a command without its code says nothing of its fate: fail closed
            self.results.append((seq, codes[k] if 0 <= k < len(codes) else NO_RESULT))
            self.stats["acked"] += 1
            if entry[4] == 1:  # Karn: time only frames sent once
                self._sample_rtt(now_us - entry[2])
        self.unacked = remaining
        if len(remaining) < before:  # progress: drop the backoff, as TCP does
            self.rto_us = self._rto()

    def _sample_rtt(self, rtt):
        if self.srtt_us is None:
            self.srtt_us, self.rttvar_us = rtt, rtt // 2
        else:
            self.rttvar_us = (3 * self.rttvar_us + abs(self.srtt_us - rtt)) // 4
            self.srtt_us = (7 * self.srtt_us + rtt) // 8
        self.rto_us = self._rto()

    def _rto(self):
        if self.srtt_us is None:
            return self.rto_initial_us
        rto = self.srtt_us + 4 * self.rttvar_us
        return max(self.rto_min_us, min(self.rto_max_us, rto))

    def take_results(self):
        """(seq, result code) of commands acknowledged since the last call, each exactly once."""
        out, self.results = self.results, []
        return out


class Receiver:
    """Controller side: decides, for each reliable frame, whether to deliver it."""

    DELIVER, DUPLICATE, AHEAD = 0, 1, 2

    def __init__(self, window=8):
        self.window = window
        self.expected = 0
        self.codes = []  # result codes of the last `window` delivered commands, oldest first
        self.stats = {"delivered": 0, "duplicates": 0, "out_of_order": 0}

    def classify(self, seq):
        """DELIVER the next expected command, or say it is a DUPLICATE or AHEAD of sequence."""
        d = seq_diff(seq, self.expected)
        if d == 0:
            return self.DELIVER
        if d < 0:
            self.stats["duplicates"] += 1
            return self.DUPLICATE
        self.stats["out_of_order"] += 1
        return self.AHEAD

    def delivered(self, code):
        """Record the result code of the command just delivered."""
        self.codes.append(code)
        if len(self.codes) > self.window:
            self.codes.pop(0)
        self.expected = (self.expected + 1) & 0xFFFF
        self.stats["delivered"] += 1

    def ack(self):
        """Fields of the acknowledgement to send: highest in-order seq and the recent codes."""
        return {"last": (self.expected - 1) & 0xFFFF if self.codes else NONE_YET, "codes": list(self.codes)}


EVENT_RING = 16  # events the controller keeps for resend_events


class EventReceiver:
    """Host side of the controller's events (``probe_event``, ``move_done``, ``fault``).

    Events travel as unacknowledged frames, numbered (u16) by the controller, which keeps the
    last ``ring`` of them. A gap shows in the events' own numbers and in ``state.event_seq``
    (the newest sent); the host then asks for the events from the first missing one again, at
    most every ``resend_after_us``, until it arrives or has left the controller's ring (then it
    is counted lost). Each event is delivered once; copies are dropped and counted.
    """

    def __init__(self, ring=EVENT_RING, resend_after_us=50000):
        self.ring, self.resend_after_us = ring, resend_after_us
        self.next = None  # the first event number not yet received in order
        self.newest = None  # the newest event number known to exist
        self.ahead = []  # numbers received beyond a gap
        self.asked_us = None
        self.stats = {"events": 0, "event_copies": 0, "event_asks": 0, "events_lost": 0}

    def on_event(self, seq):
        """True if the event numbered ``seq`` is new (deliver it), False for a copy."""
        if self.next is None:
            self.next = self.newest = seq
        if seq_diff(seq, self.next) < 0 or seq in self.ahead:
            self.stats["event_copies"] += 1
            return False
        self.stats["events"] += 1
        self._saw(seq)
        if seq == self.next:
            self._past(seq)
        else:
            self.ahead.append(seq)
        return True

    def on_newest(self, seq):
        """The controller says (in ``state``) that ``seq`` is the newest event it has sent."""
        if self.next is None:  # events from before this connection are not ours
            self.next, self.newest = (seq + 1) & 0xFFFF, seq
        else:
            self._saw(seq)

    def missing(self):
        """True while an event known to exist has not arrived."""
        return self.next is not None and seq_diff(self.newest, self.next) >= 0

    def resend_from(self, now_us):
        """The event number to ask again from, now, or None (nothing missing, or asked recently)."""
        while self.missing() and seq_diff(self.newest, self.next) >= self.ring:  # gone from the ring
            self.stats["events_lost"] += 1
            self._past(self.next)
        if not self.missing():
            return None
        if self.asked_us is not None and now_us - self.asked_us < self.resend_after_us:
            return None
        self.asked_us = now_us
        self.stats["event_asks"] += 1
        return self.next

    def _saw(self, seq):
        if seq_diff(seq, self.newest) > 0:
            self.newest = seq

    def _past(self, seq):
        # the first missing number is now the one after seq and after those already received
        self.next = (seq + 1) & 0xFFFF
        while self.next in self.ahead:
            self.ahead.remove(self.next)
            self.next = (self.next + 1) & 0xFFFF
        self.asked_us = None
