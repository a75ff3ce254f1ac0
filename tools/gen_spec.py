#!/usr/bin/env python3
"""Regenerate the tables of protocol/SPEC.md from the message table (between its markers).

    .venv/bin/python tools/gen_spec.py
"""

from __future__ import annotations

import re
from pathlib import Path

import cmmwire
from cmmwire.framing import HEADER_SIZE

SPEC = Path(__file__).resolve().parent.parent / "protocol" / "SPEC.md"
DIRECTION = {"h2c": "host → controller", "c2h": "controller → host"}


def messages() -> str:
    out = []
    for mid, name, direction, delivery, fields in cmmwire.MESSAGES:
        spec = cmmwire.BY_NAME[name]
        out.append(f"### `0x{mid:02x}` {name}\n\n{DIRECTION[direction]}, {delivery}; fixed part "
                   f"{spec.fixed_size} bytes (+{HEADER_SIZE + 4} header and CRC)\n")
        out.append("| field | type | unit / meaning |\n|---|---|---|")
        out += [f"| {f} | {t} | {u} |" for f, t, u in fields]
        out.append("")
    return "\n".join(out)


def codes(table: dict) -> str:
    return "| code | meaning |\n|---|---|\n" + "\n".join(f"| {k} | {v} |" for k, v in table.items())


def constants() -> str:
    """Every STATE_*, SEGMENT_* and DONE_* of the table with its value."""
    rows = [(k, v) for k, v in vars(cmmwire.table).items() if k.split("_")[0] in ("STATE", "SEGMENT", "DONE")]
    return "| name | value |\n|---|---|\n" + "\n".join(f"| `{k}` | 0x{v:04x} |" for k, v in rows)


def main() -> None:
    text = SPEC.read_text()
    for marker, body in (("messages", messages()), ("errors", codes(cmmwire.ERRORS)),
                         ("faults", codes(cmmwire.FAULTS)), ("constants", constants())):
        text = re.sub(f"<!-- {marker}:begin -->.*?<!-- {marker}:end -->",
                      lambda _m, b=body, k=marker: f"<!-- {k}:begin -->\n{b}\n<!-- {k}:end -->", text,
                      flags=re.S)
    text = re.sub(r"\*\*0x[0-9a-fA-F{}A-Z_]+\*\*", f"**0x{cmmwire.TABLE_HASH:08x}**", text)
    SPEC.write_text(text)
    print(f"updated {SPEC}")


if __name__ == "__main__":
    main()
