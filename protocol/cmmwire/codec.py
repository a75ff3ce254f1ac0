# Payload codec driven by the message table: little-endian struct for the fixed fields,
# then each variable-length field as a u8 count and its elements. Runs on MicroPython.

import struct

from .table import MESSAGES, TYPES, VAR_TYPES


class Spec:
    """One message's compiled layout."""

    def __init__(self, mid, name, direction, delivery, fields):
        self.id, self.name, self.direction, self.delivery = mid, name, direction, delivery
        self.fields = fields
        fmt, self.fixed, self.var = "<", [], []
        for fname, ftype, _unit in fields:
            if ftype in VAR_TYPES:
                self.var.append((fname, ftype, VAR_TYPES[ftype]))
                continue
            count = 1
            if "*" in ftype:
                ftype, n = ftype.split("*")
                count = int(n)
            if ftype not in TYPES:
                raise ValueError("message %s field %s: unknown type %s" % (name, fname, ftype))
            fmt += TYPES[ftype] * count
            self.fixed.append((fname, count))
        self.fmt = fmt
        self.fixed_size = struct.calcsize(fmt)

    def encode(self, values):
        """Payload bytes from a dict of field values (arrays as lists or tuples)."""
        flat = []
        for fname, count in self.fixed:
            v = values[fname]
            if count == 1:
                flat.append(v)
            else:
                if len(v) != count:
                    raise ValueError("%s.%s needs %d values" % (self.name, fname, count))
                flat.extend(v)
        out = bytearray(struct.pack(self.fmt, *flat))
        for fname, ftype, code in self.var:
            v = values[fname]
            if ftype == "str":
                v = v.encode()
            if code == "s":
                data = bytes(v)
            else:
                data = struct.pack("<%d%s" % (len(v), code), *v)
            n = len(v)
            if n > 255:
                raise ValueError("%s.%s: %d elements, at most 255" % (self.name, fname, n))
            out.append(n)
            out.extend(data)
        return bytes(out)

    def decode(self, buf, start=0, stop=None):
        """Dict of field values from the payload ``buf[start:stop]``. Raises ValueError on a bad length."""
        stop = len(buf) if stop is None else stop
        if stop - start < self.fixed_size:
            raise ValueError("short payload")
        flat = struct.unpack_from(self.fmt, buf, start)
        values, i = {}, 0
        for fname, count in self.fixed:
            values[fname] = flat[i] if count == 1 else list(flat[i:i + count])
            i += count
        pos = start + self.fixed_size
        for fname, ftype, code in self.var:
            if pos >= stop:
                raise ValueError("short payload")
            n = buf[pos]
            size = n if code == "s" else n * struct.calcsize(code)
            end = pos + 1 + size
            if end > stop:
                raise ValueError("short payload")
            if code == "s":
                v = bytes(buf[pos + 1:end])
                values[fname] = v.decode() if ftype == "str" else v
            else:
                values[fname] = list(struct.unpack_from("<%d%s" % (n, code), buf, pos + 1))
            pos = end
        if pos != stop:
            raise ValueError("long payload")
        return values


BY_ID = {}
BY_NAME = {}
for _entry in MESSAGES:
    _spec = Spec(*_entry)
    BY_ID[_spec.id] = _spec
    BY_NAME[_spec.name] = _spec


class Message:
    """A decoded message: ``name``, ``id``, ``seq`` and its fields as attributes or ``fields``."""

    def __init__(self, spec, seq, fields):
        self.spec, self.name, self.id, self.seq = spec, spec.name, spec.id, seq
        self.fields = fields

    def __getattr__(self, key):
        try:
            return self.fields[key]
        except KeyError:
            raise AttributeError(key)

    def __repr__(self):
        return "<%s #%d %r>" % (self.name, self.seq, self.fields)
