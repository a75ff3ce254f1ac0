"""The NIST test suite's command (``.prg``) and response (``.res``) files.

Entries are separated by a line holding only ``\\``; a file ends with two lines holding only
``:``; lines end in CR LF. A command file's entry is one command line.
"""

from __future__ import annotations

from pathlib import Path


def read_entries(path) -> list[str]:
    """The entries of a ``.prg`` or ``.res`` file, each one line (no CR LF), in order."""
    text = Path(path).read_bytes().decode("ascii", errors="replace")
    out = []
    for line in text.replace("\r\n", "\n").split("\n"):
        if line in ("\\\\", ":", ""):
            continue
        out.append(line)
    return out


def write_entries(path, lines) -> None:
    """Lines as a ``.res`` file: each followed by a ``\\`` line, then the two ``:`` lines."""
    body = "".join(f"{line}\r\n\\\\\r\n" for line in lines)
    Path(path).write_bytes((body + ":\r\n:\r\n").encode("ascii"))
