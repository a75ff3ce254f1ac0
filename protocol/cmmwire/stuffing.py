# Byte stuffing: a COBS variant that removes both 0x00 (the frame delimiter) and 0x03
# (Ctrl-C, which mpremote and USB CDC treat as an interrupt) from a frame.
#
# Plain COBS removes one byte value; no maintained library removes two, so the codec is
# ours. The encoded frame is a sequence of blocks "code byte + n literal bytes". The code
# byte is taken from the 253-symbol alphabet 0x01..0xFF without 0x03 and says how many
# literals follow (n = 0..125) and which special byte, 0x00 or 0x03, the block stands
# for after them; one more code means "125 literals and no special byte". As in COBS the
# data is encoded with a virtual 0x00 appended, which the decoder checks and removes.
# Overhead: one byte per 125 bytes of data, plus one. Runs unchanged on MicroPython.

RUN_MAX = 125
_FULL = 2 * RUN_MAX + 2  # code index of a full block without a special byte
ALPHABET = bytes([v for v in range(1, 256) if v != 3])
_INDEX = bytearray(b"\xff" * 256)
for _i in range(len(ALPHABET)):
    _INDEX[ALPHABET[_i]] = _i


def max_stuffed(n):
    """Largest stuffed size (bytes) of ``n`` data bytes."""
    return n + 1 + (n + 1) // RUN_MAX + 1


def stuff(data):
    """Encode ``data`` (bytes-like) so that the result contains neither 0x00 nor 0x03."""
    data = bytes(data) + b"\x00"
    out = bytearray()
    pos, end = 0, len(data)
    while pos < end:
        k0 = data.find(b"\x00", pos)  # never -1: the virtual terminator is there
        k3 = data.find(b"\x03", pos, k0)
        k = k3 if k3 >= 0 else k0
        run = k - pos
        if run > RUN_MAX:
            out.append(ALPHABET[_FULL])
            out.extend(data[pos:pos + RUN_MAX])
            pos += RUN_MAX
            continue
        out.append(ALPHABET[2 * run + (1 if k == k3 else 0)])
        out.extend(data[pos:k])
        pos = k + 1
    return bytes(out)


def unstuff(enc):
    """Decode a stuffed frame (without its delimiter). Raises ValueError if it is malformed."""
    out = bytearray()
    pos, end = 0, len(enc)
    special = 0
    while pos < end:
        q = _INDEX[enc[pos]]
        if q == 0xFF:
            raise ValueError("reserved byte 0x%02x in a frame" % enc[pos])
        if q == _FULL:
            n, special = RUN_MAX, -1
        else:
            n, special = q >> 1, (3 if q & 1 else 0)
        if pos + 1 + n > end:
            raise ValueError("frame truncated inside a block")
        out.extend(enc[pos + 1:pos + 1 + n])
        if special >= 0:
            out.append(special)
        pos += 1 + n
    if special != 0:
        raise ValueError("frame does not end with its terminator block")
    return bytes(out[:-1])
