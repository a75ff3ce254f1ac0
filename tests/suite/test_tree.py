"""The suite's own rule: a run leaves the work tree as it found it (tests write under tmp_path)."""

from __future__ import annotations

import subprocess
import sys

import pytest

from tests.conftest import ROOT, tree_status

STRAY = ROOT / "stray-file-of-a-test.txt"


def test_a_run_that_leaves_a_file_in_the_tree_fails_naming_it(tmp_path):
    if tree_status() is None:
        pytest.skip("not a git checkout: the rule has no status to compare")
    inner = tmp_path / "test_leaves_a_file.py"
    inner.write_text(f"def test_writes():\n    open({str(STRAY)!r}, 'w').write('x')\n")
    try:
        r = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "-p", "tests.conftest",
                            "--rootdir", str(tmp_path), "-c", "/dev/null", str(inner)],
                           cwd=ROOT, capture_output=True, text=True, timeout=120)
    finally:
        STRAY.unlink(missing_ok=True)
    assert r.returncode == 1, r.stdout + r.stderr
    assert "the tests left files in the work tree" in r.stdout and STRAY.name in r.stdout, r.stdout
