"""``microcmm proto decode``: a captured byte stream of the wire protocol, made readable."""

from __future__ import annotations

import sys

import cmmwire

from ..errors import MicroCMMError
from .args import add_json
from .output import console, table


def register(sub) -> None:
    p = sub.add_parser("proto", help="wire protocol tools")
    psub = p.add_subparsers(dest="proto_command", required=True, metavar="ACTION")
    d = psub.add_parser("decode", help="decode a captured byte stream (binary, or hex with --hex)")
    d.add_argument("file", nargs="?", default="-", help="capture file, '-' for standard input (default)")
    d.add_argument("--hex", action="store_true", help="the input is hex text (white space ignored)")
    add_json(d)
    d.set_defaults(run=run_decode, render=render_decode)
    i = psub.add_parser("info", help="protocol version, table hash and message table")
    add_json(i)
    i.set_defaults(run=run_info, render=render_info)


def _read(path: str, as_hex: bool) -> bytes:
    try:
        data = sys.stdin.buffer.read() if path == "-" else open(path, "rb").read()
    except OSError as exc:
        raise MicroCMMError(f"{path}: cannot read: {exc.strerror}") from exc
    if not as_hex:
        return data
    try:
        return bytes.fromhex("".join(data.decode("ascii").split()))
    except (UnicodeDecodeError, ValueError) as exc:
        raise MicroCMMError(f"{path}: not hex text: {exc}") from exc


def run_decode(args) -> dict:
    dec = cmmwire.Decoder()
    msgs = dec.feed(_read(args.file, args.hex))
    return {
        "messages": [{"name": m.name, "id": m.id, "seq": m.seq, "fields": _jsonable(m.fields)} for m in msgs],
        "stats": dec.stats,
        "rejected": dec.rejected(),
        "incomplete_bytes": len(dec._buf),
    }


def _jsonable(fields: dict) -> dict:
    return {k: v.hex() if isinstance(v, bytes) else v for k, v in fields.items()}


def render_decode(r: dict) -> None:
    c = console()
    t = table("#", "message", "seq", "fields")
    for k, m in enumerate(r["messages"]):
        t.add_row(str(k), f"{m['name']} (0x{m['id']:02x})", str(m["seq"]),
                  ", ".join(f"{k}={v}" for k, v in m["fields"].items()))
    c.print(t)
    s = r["stats"]
    rejects = ", ".join(f"{k} {s[k]}" for k in cmmwire.framing.REJECTS if s[k])
    c.print(f"{s['rx_frames']} frames from {s['rx_bytes']} bytes; rejected {r['rejected']}"
            + (f" ({rejects})" if rejects else "") + f"; {r['incomplete_bytes']} bytes of an unfinished frame")


def run_info(args) -> dict:
    return {"protocol_version": cmmwire.PROTOCOL_VERSION, "table_hash": f"0x{cmmwire.TABLE_HASH:08x}",
            "messages": [{"id": m[0], "name": m[1], "direction": m[2], "delivery": m[3],
                          "fields": [{"name": f, "type": t, "unit": u} for f, t, u in m[4]]}
                         for m in cmmwire.MESSAGES]}


def render_info(r: dict) -> None:
    c = console()
    c.print(f"protocol v{r['protocol_version']}, table hash {r['table_hash']}")
    t = table("id", "message", "direction", "delivery", "fields")
    for m in r["messages"]:
        t.add_row(f"0x{m['id']:02x}", m["name"], m["direction"], m["delivery"],
                  ", ".join(f"{f['name']}:{f['type']}" for f in m["fields"]))
    c.print(t)
