# Frames: 0x00, stuffed(whitened(header + payload + CRC-32)), 0x00.
#
# header = version u8, message id u8, sequence u16 (little-endian); CRC-32 (binascii,
# little-endian) over header and payload. A delimiter on both sides means garbage between
# frames only ever spoils itself. Whitening XORs the body with a fixed pseudo-random
# sequence: binary payloads are full of zero bytes, each of which costs the stuffing a
# block and the interpreter a loop turn; whitened, a frame is one or two blocks, so its
# cost no longer depends on its content (2-3x faster on both interpreters). The decoder is a
# pure function of the bytes fed to it: it never raises, and counts every frame it rejects
# by reason.

import struct
from binascii import crc32

from .codec import BY_ID, BY_NAME, Message, Spec
from .stuffing import max_stuffed, stuff, unstuff
from .table import H2C, PROTOCOL_VERSION, RELIABLE

HEADER = "<BBH"
HEADER_SIZE = 4
CRC_SIZE = 4
MAX_PAYLOAD = 240
MAX_STUFFED = max_stuffed(HEADER_SIZE + MAX_PAYLOAD + CRC_SIZE)
DELIMITER = b"\x00"

MAX_BODY = HEADER_SIZE + MAX_PAYLOAD + CRC_SIZE


def _mask(n):
    """The whitening sequence: xorshift32 from 0x9e3779b9, low byte of each state, n bytes."""
    x, out = 0x9E3779B9, bytearray()
    for _ in range(n):
        x ^= (x << 13) & 0xFFFFFFFF
        x ^= x >> 17
        x ^= (x << 5) & 0xFFFFFFFF
        out.append(x & 0xFF)
    return int.from_bytes(bytes(out), "little")


_MASK = _mask(MAX_BODY)


def whiten(body):
    """XOR ``body`` with the whitening sequence (its own inverse)."""
    return (int.from_bytes(body, "little") ^ _MASK).to_bytes(MAX_BODY, "little")[:len(body)]


REJECTS = ("bad_stuffing", "short", "bad_crc", "bad_version", "unknown_id", "bad_payload",
           "wrong_direction", "oversize")


def encode(name, seq, fields):
    """The bytes of one frame, delimiters included, for message ``name`` with ``fields`` (dict)."""
    spec = BY_NAME[name]
    payload = spec.encode(fields)
    if len(payload) > MAX_PAYLOAD:
        raise ValueError("%s payload is %d bytes, at most %d" % (name, len(payload), MAX_PAYLOAD))
    body = struct.pack(HEADER, PROTOCOL_VERSION, spec.id, seq & 0xFFFF) + payload
    return DELIMITER + stuff(whiten(body + struct.pack("<I", crc32(body) & 0xFFFFFFFF))) + DELIMITER


def new_stats():
    """Counters of a decoder: frames and bytes in, and every rejected frame by reason."""
    stats = {"rx_frames": 0, "rx_bytes": 0, "discarded_bytes": 0}
    for reason in REJECTS:
        stats[reason] = 0
    return stats


class Decoder:
    """Bytes in, messages out. ``accept`` is the direction to accept (None: both). With
    ``malformed``, a frame that is whole (CRC right) but whose payload does not fit its message
    comes out too, as a Message whose ``fields`` is None (still counted as bad_payload): the
    controller refuses such a command by its number instead of leaving the host to resend it.
    A whole frame with an id the table does not know comes out so too (counted as unknown_id), its
    message named ``unknown``: the controller refuses it by its number, code 1, so that a host's
    later commands do not stall behind a number that is never acknowledged."""

    def __init__(self, accept=None, stats=None, malformed=False):
        self.accept = accept
        self.malformed = malformed
        self.stats = new_stats() if stats is None else stats
        self.peer_version = None  # version of the last frame refused for its version
        self._buf = bytearray()
        self._overflow = False

    def feed(self, data):
        """Feed received bytes; returns the list of messages completed by them."""
        out = []
        self.stats["rx_bytes"] += len(data)
        parts = bytes(data).split(DELIMITER)
        self._take(parts[0])
        if len(parts) == 1:
            return out
        self._end(out)
        for i in range(1, len(parts) - 1):  # whole frames: no buffering needed
            raw = parts[i]
            if not raw:
                continue
            if len(raw) > MAX_STUFFED:
                self.stats["oversize"] += 1
                self.stats["discarded_bytes"] += len(raw)
            else:
                self._complete(raw, out)
        self._take(parts[-1])
        return out

    def rejected(self):
        """Total of rejected frames."""
        total = 0
        for reason in REJECTS:
            total += self.stats[reason]
        return total

    def _take(self, chunk):
        if self._overflow:
            self.stats["discarded_bytes"] += len(chunk)
        elif len(self._buf) + len(chunk) > MAX_STUFFED:
            self._overflow = True
            self.stats["oversize"] += 1
            self.stats["discarded_bytes"] += len(self._buf) + len(chunk)
            self._buf = bytearray()
        else:
            self._buf.extend(chunk)

    def _end(self, out):
        if self._overflow:
            self._overflow = False
            return
        if not self._buf:
            return  # idle delimiter
        raw = bytes(self._buf)
        self._buf = bytearray()
        self._complete(raw, out)

    def _complete(self, raw, out):
        msg = self._decode(raw)
        if msg is None or msg.fields is None:
            self.stats["discarded_bytes"] += len(raw)
        else:
            self.stats["rx_frames"] += 1
        if msg is not None:
            out.append(msg)

    def _reject(self, reason):
        self.stats[reason] += 1
        return None

    def _decode(self, raw):
        try:
            body = unstuff(raw)
        except ValueError:
            return self._reject("bad_stuffing")
        if len(body) < HEADER_SIZE + CRC_SIZE:
            return self._reject("short")
        if len(body) > MAX_BODY:
            return self._reject("oversize")
        body = whiten(body)
        end = len(body) - CRC_SIZE
        if crc32(memoryview(body)[:end]) & 0xFFFFFFFF != struct.unpack_from("<I", body, end)[0]:
            return self._reject("bad_crc")
        version, mid, seq = struct.unpack_from(HEADER, body, 0)
        if version != PROTOCOL_VERSION:
            self.peer_version = version
            return self._reject("bad_version")
        spec = BY_ID.get(mid)
        if spec is None:
            self._reject("unknown_id")
            return Message(Spec(mid, "unknown", H2C, RELIABLE, ()), seq, None) if self.malformed else None
        if self.accept is not None and spec.direction != self.accept:
            return self._reject("wrong_direction")
        try:
            fields = spec.decode(body, HEADER_SIZE, end)
        except (ValueError, IndexError):
            self._reject("bad_payload")
            return Message(spec, seq, None) if self.malformed else None
        return Message(spec, seq, fields)
