"""QIF 3.0 validity for the tests: the schemas from the developers' ``../shared`` without their
remote xmldsig import, checked with the JDK's validator (``QifValidate.java``)."""

from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path

import pytest

SCHEMAS = Path(__file__).resolve().parents[3] / ".." / "shared" / "data" / "qif3" / "xsd"
VALIDATOR = Path(__file__).with_name("QifValidate.java")


def missing() -> str | None:
    """Why the QIF documents cannot be validated here, or None: the schemas are the developers'
    (``../shared``, not in a user's clone) and only the JDK's validator checks them (xmlschema and lxml
    cannot)."""
    if not SCHEMAS.is_dir():
        return f"no QIF 3.0 schemas at {SCHEMAS} (the developers' ../shared; a user's clone has none)"
    if shutil.which("java") is None:
        return "no java: the QIF schemas are checked with the JDK's validator (xmlschema and lxml cannot)"
    return None


def schemas(tmp_path) -> Path:
    """The QIF 3.0 schema set without its remote xmldsig import (no QIF type needs it; offline it cannot
    load); the test is skipped, saying why, where it cannot be had."""
    why = missing()
    if why:
        pytest.skip(why)
    out = tmp_path / "xsd"
    shutil.copytree(SCHEMAS, out)
    doc = out / "QIFDocument.xsd"
    text, n = re.subn(r'<xs:import namespace="http://www.w3.org/2000/09/xmldsig#"\s+schemaLocation="http[^"]*"/>',
                      "", doc.read_text(), count=1)
    assert n == 1, "the QIF schema's xmldsig import is not where it was"
    doc.write_text(text)
    return out


def validate(xsd: Path, *files) -> subprocess.CompletedProcess:
    return subprocess.run(["java", str(VALIDATOR), str(xsd), *map(str, files)], capture_output=True, text=True,
                          timeout=300)
