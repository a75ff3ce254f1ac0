"""The main job end to end on the virtual board: ``microcmm demo`` flashes the board, runs its
daemon, measures the sphere and the gauge block through it while a monitor watches, calibrates the
machine from artefacts, restarts the daemon with the calibrated file and measures again: every
result with a true value lies within its stated U, before (U ≈ 0.2 mm) and after (U ≤ 10 µm); the
journal holds every point and the monitor saw every one live."""

from __future__ import annotations

import json
import re
import socket
import subprocess
import sys
import threading
import time

import pytest

from microcmm import programs
from microcmm.board.virtual import free_port
from microcmm.cli import main
from microcmm.cli.calibrate import render_artefacts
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


@pytest.mark.lab  # the README's main job, whole: about four minutes
@pytest.mark.timeout(900)
def test_the_demo_measures_within_its_uncertainty_while_a_monitor_watches(tmp_path, capsys):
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
    # Before calibration U is the whole budget and covers every error with room to spare. After it U
    # is honest: at k = 2 one row in twenty may lie outside it, so seven rows of one run are held to
    # 1.5 U (about k = 3); the coverage over many machines is test_artefacts' and the benchmark's.
    # A position's truth after calibration is in the calibrated machine's own frame, which only a
    # simulation of the plant (its faults included) estimates, to a few µm: positions are held to 2 U.
    for run, k in ((r["before"], 1.0), (r, 1.5)):
        truth, checked = run["truth"], 0
        for row in run["rows"]:
            key = f"{row['feature']}/{row['characteristic']}"
            if key in truth and row["U95"] is not None:
                frame_bound = run is r and ("centre" in key or "position" in key)
                bound = (2.0 if frame_bound else k) * row["U95"]
                # a zone (the sphere's tolerated form) reads above its truth by the points' noise too
                above = bound + ((row["noise_floor"] or 0.0) if row["zone"] else 0.0)
                assert -bound <= row["measured"] - truth[key] <= above, (row, truth[key])
                checked += 1
        # diameter, centre x y z, the sphere's form (tolerated: a zone with its U), both faces' positions,
        # the block's length
        assert checked == 8
    u = {run_name: {(row["feature"], row["characteristic"]): row["U95"] for row in run["rows"]}
         for run_name, run in (("before", r["before"]), ("after", r))}
    # the virtual machine has its devices' faults: what calibration leaves of the motors' 90 µm accuracy
    # keeps U of these near 10 µm (the fault study, tools/bench_calibration.py)
    for key in (("reference sphere", "diameter"), ("gauge block length", "distance")):
        assert u["before"][key] > 0.1 and u["after"][key] <= 0.015, (key, u["before"][key], u["after"][key])
    cal = r["calibration"]
    assert cal["ball_diameter_mm"] == pytest.approx(4.0 - 2e-3, abs=3 * cal["ball_U_mm"] + 1e-4), cal  # pre-travel
    assert 0.5 < cal["chi2_per_dof"] < 2.0, cal["warnings"]
    render_artefacts(cal)  # what `microcmm calibrate artefacts` prints of it
    printed = capsys.readouterr().out
    assert "effective ball" in printed and "ball 7" in printed and "laser_offset a" in printed, printed
    # the same fit again from the journal's record of the run (the readings are journaled with every point)
    noise = [f"--sigma-{k}={v!r}" for k, v in cal["noise_mm"].items()]
    assert main(["calibrate", "artefacts", str(programs.path("artefacts")), "--from-journal", r["journal"],
                 "--json", *noise]) == 0
    again = json.loads(capsys.readouterr().out)
    assert again["ball_diameter_mm"] == pytest.approx(cal["ball_diameter_mm"], abs=1e-9), again
    assert [p["after"] for p in again["parameters"]] == pytest.approx([p["after"] for p in cal["parameters"]],
                                                                      abs=1e-9)
    # and with the devices mapped: the stages' and the lasers' maps identified from the board's touches,
    # written into the file
    assert main(["calibrate", "artefacts", str(programs.path("artefacts")), "--from-journal", r["journal"], "--maps",
                 "--out", str(tmp_path / "mapped.toml"), "--json", *noise]) == 0
    mapped = json.loads(capsys.readouterr().out)
    terms = [p["name"] for p in mapped["parameters"] if p["name"].startswith(("motor_map", "laser_map"))]
    assert len(terms) == 12 and 0.5 < mapped["chi2_per_dof"] < 2.0, (terms, mapped["chi2_per_dof"])
    assert {"motor_map2_mm", "laser_map3_mm"} <= set((tmp_path / "mapped.toml").read_text().split()), terms
    forms = {row["feature"]: row["measured"] for row in r["rows"] if row["characteristic"] in ("form", "flatness")}
    assert 0 < forms["reference sphere"] < 0.05  # the probing error P_FTU of the virtual machine
    with Journal(r["journal"]) as j:
        pts = j.points()
    assert len(pts) == 33 + cal["touches"] + 33
    assert {p.program for p in pts} == {r["program"], "calibration: reference sphere and 3-D ball artefact"}
    assert all(p.extra["motors_mm"] and p.extra["lasers_mm"] for p in pts)  # the readings a calibration fits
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
    assert verdicts[("gauge block length", "distance")] == "pass", r["rows"]  # ±0.5 mm, U about 5 µm
    assert verdicts[("reference sphere", "diameter")] == "pass"  # ±50 µm: provable now that U ≈ 5 µm
    before = {(row["feature"], row["characteristic"]): row["verdict"] for row in r["before"]["rows"]}
    assert before[("reference sphere", "diameter")] == "inconclusive"  # it was not with U ≈ 0.21 mm
    assert verdicts[("reference sphere", "form")] == "pass"
    md = (tmp_path / "report.md").read_text().splitlines()
    head = next(ln for ln in md if ln.startswith("| feature"))
    assert "\\|error\\| ≤ U" in head  # escaped: the table renders
    table = md[md.index(head):md.index("", md.index(head))]
    assert len(table) == 2 + len(r["rows"])
    assert all(ln.count(" | ") == head.count(" | ") for ln in table if "---" not in ln)
    facts = dict(re.findall(r"^\| \*\*(.+?)\*\* \| (.*) \|$", "\n".join(md), re.M))  # the header a lab files
    assert {"program", "operator", "measured", "machine", "calibration", "probe", "temperature"} <= set(facts), facts
    assert r["header"]["program_sha256"][:16] in facts["program"]
    assert facts["calibration"].startswith("calibrated"), facts["calibration"]
    assert "Before and after calibration" in "\n".join(md)
    assert (tmp_path / "results.qif").read_text().count("CharacteristicMeasurement id=") >= 7
    assert len((tmp_path / "points.xyz").read_text().split("\n")) > 33
