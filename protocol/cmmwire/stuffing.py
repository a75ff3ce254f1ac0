# Byte stuffing: a COBS variant that removes both 0x00 (the frame delimiter) and 0x03
# (Ctrl-C, which mpremote and USB CDC treat as an interrupt) from a frame.
#
# Plain COBS removes one byte value; no maintained library removes two, so the codec is
# ours. The encoded frame is a sequence of blocks "code byte + n literal bytes". The code
# byte is taken from the 253-symbol alphabet 0x01..0xFE without 0x03 and says how many
# literals follow (n = 0..125) and which special byte, 0x00 or 0x03, the block stands
# for after them; one more code (0xFE) means "125 literals and no special byte". 0xFF is
# reserved and, like a 0x03 anywhere, makes a frame malformed. As in COBS the
# data is encoded with a virtual 0x00 appended, which the decoder checks and removes.
# Overhead: one byte per 125 bytes of data, plus one. Runs unchanged on MicroPython.

RUN_MAX = 125
_FULL = 2 * RUN_MAX + 2  # code index of a full block without a special byte
ALPHABET = bytes([v for v in range(1, 255) if v != 3])  # 253 symbols: 0xFF stays reserved
_INDEX = bytearray(b"\xff" * 256)
for _i in range(len(ALPHABET)):
    _INDEX[ALPHABET[_i]] = _i


def max_stuffed(n):
    """Largest stuffed size (bytes) of ``n`` data bytes."""
    return n + 1 + (n + 1) // RUN_MAX + 1


def _emit(out, piece, special):
    """Append the blocks of one run of literals that ends in ``special`` (0 or 1 for 0x03)."""
    while len(piece) > RUN_MAX:
        out.append(ALPHABET[_FULL])
        out.extend(piece[:RUN_MAX])
        piece = piece[RUN_MAX:]
    out.append(ALPHABET[2 * len(piece) + special])
    out.extend(piece)


def stuff(data):
    """Encode ``data`` (bytes-like) so that the result contains neither 0x00 nor 0x03."""
    data = bytes(data)
    out = bytearray()
    # split() scans in C; the runs between zeros are short in binary payloads, so the common
    # case (no 0x03, no long run) is kept to two calls per run
    if b"\x03" not in data:
        extend, append = out.extend, out.append
        for part in data.split(b"\x00"):  # each part ends in a 0x00 (the last one: virtual)
            if len(part) > RUN_MAX:
                _emit(out, part, 0)
            else:
                append(ALPHABET[2 * len(part)])
                extend(part)
        return bytes(out)
    for part in data.split(b"\x00"):
        pieces = part.split(b"\x03")
        for piece in pieces[:-1]:
            _emit(out, piece, 1)
        _emit(out, pieces[-1], 0)
    return bytes(out)


def unstuff(enc):
    """Decode a stuffed frame (without its delimiter). Raises ValueError if it is malformed."""
    if b"\x03" in enc:  # no code and no literal is ever 0x03: line noise (a stray Ctrl-C)
        raise ValueError("byte 0x03 in a frame")
    out = bytearray()
    extend, append, index = out.extend, out.append, _INDEX
    pos, end = 0, len(enc)
    special = 0
    while pos < end:
        q = index[enc[pos]]
        if q == 0xFF:
            raise ValueError("reserved byte 0x%02x in a frame" % enc[pos])
        if q == _FULL:
            n, special = RUN_MAX, -1
        else:
            n, special = q >> 1, (3 if q & 1 else 0)
        pos += 1
        if n:
            if pos + n > end:
                raise ValueError("frame truncated inside a block")
            extend(enc[pos:pos + n])
            pos += n
        if special >= 0 and pos < end:  # the last block's special is the virtual 0x00
            append(special)
    if special != 0:
        raise ValueError("frame does not end with its terminator block")
    return bytes(out)
