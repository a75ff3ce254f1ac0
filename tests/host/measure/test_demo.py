"""The main job end to end on the virtual board: ``microcmm demo`` flashes the board, runs its
daemon, measures the sphere and the gauge block through it while a monitor watches, and every
result with a true value lies within its stated U; the journal holds every point."""

from __future__ import annotations

import json
import re
import socket
import subprocess
import sys
import threading
import time

from microcmm.board.virtual import free_port
from microcmm.journal import Journal


def wait_port(port: int, timeout: float = 60.0) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        try:
            socket.create_connection(("127.0.0.1", port), timeout=0.5).close()
            return
        except OSError:
            time.sleep(0.2)
    raise AssertionError(f"nothing listens on {port}")


def test_the_demo_measures_within_its_uncertainty_while_a_monitor_watches(tmp_path):
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    demo = subprocess.Popen([sys.executable, "-m", "microcmm", "demo", "--json", "--out", str(tmp_path),
                             "--listen", endpoint], stdout=subprocess.PIPE, text=True)
    try:
        wait_port(port)
        mon = subprocess.Popen([sys.executable, "-m", "microcmm", "monitor", "demo", "--json", "--connect", endpoint],
                               stdout=subprocess.PIPE, text=True)
        seen = []
        reader = threading.Thread(target=lambda: seen.extend(json.loads(ln) for ln in mon.stdout), daemon=True)
        reader.start()  # a monitor in a terminal keeps up; a stuck one only misses telemetry (the daemon tests)
        out, _ = demo.communicate(timeout=900)
        time.sleep(1.0)
        mon.terminate()
        mon.wait(timeout=10)
        reader.join(timeout=5)
    finally:
        for p in (demo, mon):
            if p.poll() is None:
                p.kill()
    assert demo.returncode == 0
    r = json.loads(out)
    truth = r["truth"]
    checked = 0
    for row in r["rows"]:
        key = f"{row['feature']}/{row['characteristic']}"
        if key in truth and row["U95"] is not None:
            assert abs(row["measured"] - truth[key]) <= row["U95"], row
            checked += 1
    assert checked == 7  # diameter, centre x y z, both faces' positions, the block's length
    forms = {row["feature"]: row["measured"] for row in r["rows"] if row["characteristic"] in ("form", "flatness")}
    assert 0 < forms["reference sphere"] < 0.05  # the probing error P_FTU of the virtual machine
    with Journal(r["journal"]) as j:
        pts = j.points()
    assert len(pts) == 33 and {p.program for p in pts} == {r["program"]}
    kinds = {m["kind"] for m in seen}
    assert {"state", "point", "action"} <= kinds, kinds
    ids = {m["data"]["id"] for m in seen if m["kind"] == "point"}
    assert ids == {p.id for p in pts}  # joined while homing, it saw every point live
    for name in ("report.md", "report.html", "points.png", "deviations.png", "budget.png", "points.csv",
                 "results.csv"):
        assert (tmp_path / name).stat().st_size > 0
    page = (tmp_path / "report.html").read_text()
    assert "gauge block length" in page and "ISO 14253-1" in page
    assert "<img src='data:image/png;base64," in page  # the figures inside: one file to file
    verdicts = {(row["feature"], row["characteristic"]): row["verdict"] for row in r["rows"]}
    assert verdicts[("gauge block length", "distance")] == "pass", r["rows"]  # ±0.5 mm, U about 0.23 mm
    assert verdicts[("reference sphere", "diameter")] == "inconclusive"  # ±50 µm cannot be proven with U ≈ 0.21 mm
    assert verdicts[("reference sphere", "form")] == "pass"
    md = (tmp_path / "report.md").read_text().splitlines()
    head = next(ln for ln in md if ln.startswith("| feature"))
    assert "\\|error\\| ≤ U" in head  # escaped: the table renders
    table = md[md.index(head):md.index("", md.index(head))]
    assert len(table) == 2 + len(r["rows"])
    assert all(ln.count(" | ") == head.count(" | ") for ln in table if "---" not in ln)
    facts = dict(re.findall(r"^\| \*\*(.+?)\*\* \| (.*) \|$", "\n".join(md), re.M))  # the header a lab files
    assert {"program", "operator", "measured", "machine", "calibration", "probe", "temperature"} <= set(facts), facts
    assert r["header"]["program_sha256"][:16] in facts["program"] and facts["calibration"] == "uncalibrated"
    assert (tmp_path / "results.qif").read_text().count("CharacteristicMeasurement id=") >= 7
    assert len((tmp_path / "points.xyz").read_text().split("\n")) > 33
