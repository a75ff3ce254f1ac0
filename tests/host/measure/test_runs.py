"""Runs are records: a program run on the virtual board, then an interrupted rerun (Ctrl-C part way),
each in the journal as a run of its own; the report made later is made from one run alone, the
newest complete one unless told, and an incomplete run says so in the report, the QIF file and the
points' CSV; operator and serial come from the run, the time span is the run's."""

from __future__ import annotations

import csv
import json
import xml.etree.ElementTree as ET

import pytest

from microcmm import Machine, programs, scene
from microcmm.board import VirtualBoard, sim_config
from microcmm.cli import main
from microcmm.estimate import DEFAULT_ESTIMATOR
from microcmm.journal import Journal
from microcmm.measure import LocalProber, load, measure
from microcmm.sequencer import session

NS = {"q": "http://qifstandards.org/xsd/qif3"}
# the demo's two block faces, as features of a short program (test_program.py probes face A alone)
FACE_A = """
[[feature]]
name = "block face A"
kind = "plane"
point_mm = [25.0, -217.7315, -35.5]
normal = [-1, 0, 0]
strategy = "grid"
size_mm = [3.0, 3.0]
points = [2, 2]
"""
FACES = FACE_A + """
[[feature]]
name = "block face B"
kind = "plane"
point_mm = [35.0, -217.7315, -35.5]
normal = [1, 0, 0]
strategy = "grid"
size_mm = [3.0, 3.0]
points = [2, 2]
"""


@pytest.fixture(scope="module")
def journal(tmp_path_factory):
    """A journal with a complete run (Ann, SN-1) and a rerun interrupted after its 6th point (Bob, SN-2)."""
    tmp = tmp_path_factory.mktemp("runs")
    m = Machine.load()
    prog = tmp / "faces.toml"
    head = programs.path("demo").read_text().split("[[feature]]")[0]
    prog.write_text(head.replace('name = "demo: reference sphere and gauge block"', 'name = "faces"') + FACES)
    program = load(prog, m)
    db = tmp / "j.db"

    def stop_at(n):
        seen = [0]

        def on_point(feature, measured):
            seen[0] += 1
            if seen[0] == n:
                raise KeyboardInterrupt  # the operator's Ctrl-C, between two points

        return on_point

    with VirtualBoard(sim_config(m, workpieces=scene.WORKPIECES, time_scale=8.0)) as board, \
            session(board.url, m, "prototype", 8000, home=True) as seq, Journal(db) as j:
        prober = LocalProber(seq, j, program.name)
        first = measure(program, prober, m.probe.ball_diameter / 2, error_model=(m, DEFAULT_ESTIMATOR, "prototype"),
                        operator="ann", serial="SN-1")
        with pytest.raises(KeyboardInterrupt):
            measure(program, prober, m.probe.ball_diameter / 2, stop_at(6), operator="bob", serial="SN-2")
    return {"db": db, "program": prog, "first": first, "tmp": tmp}


def test_each_run_is_a_record_with_its_state_and_points(journal):
    with Journal(journal["db"]) as j:
        runs = j.runs()
        assert [(r.state, r.operator, r.serial) for r in runs] == [("complete", "ann", "SN-1"),
                                                                   ("interrupted", "bob", "SN-2")], runs
        assert "Ctrl-C" in runs[1].note
        assert len(j.points(run_id=runs[0].id)) == 8 and len(j.points(run_id=runs[1].id)) == 6
    assert journal["first"].header.run == runs[0].id and journal["first"].header.run_state == "complete"


def test_export_reports_the_newest_complete_run_alone(journal, capsys):
    out = journal["tmp"] / "report"
    assert main(["export", "report", str(journal["db"]), "--program", str(journal["program"]), "--out", str(out),
                 "--json"]) == 0
    r = json.loads(capsys.readouterr().out)
    h = r["header"]
    assert r["points"] == 8 and h["run"] == 1 and h["run_state"] == "complete", r  # not 8 mixed with 6
    assert (h["operator"], h["serial"]) == ("ann", "SN-1")  # the run's, not the exporter's login
    assert h["started"] == journal["first"].header.started  # the run's span, not its last feature's
    rows = list(csv.DictReader(open(out / "points.csv")))
    assert len(rows) == 8 and {(x["run"], x["run_state"]) for x in rows} == {("1", "complete")}


def test_an_incomplete_run_says_so_in_the_report_the_qif_file_and_the_csv(journal, capsys):
    out = journal["tmp"] / "incomplete"
    assert main(["export", "report", str(journal["db"]), "--program", str(journal["program"]), "--run", "2",
                 "--out", str(out), "--json"]) == 0
    r = json.loads(capsys.readouterr().out)
    assert r["points"] == 6 and r["header"]["run_state"] == "interrupted", r
    assert "INCOMPLETE: the run was interrupted" in (out / "report.md").read_text()
    root = ET.parse(out / "results.qif").getroot()
    assert "INCOMPLETE" in root.find(".//q:Header/q:Description", NS).text
    assert root.find(".//q:MeasurementResults/q:InspectionStatus/q:InspectionStatusEnum", NS).text != "PASS"
    rows = list(csv.DictReader(open(out / "points.csv")))
    assert len(rows) == 6 and {(x["run"], x["run_state"]) for x in rows} == {("2", "interrupted")}


def test_the_runs_are_listed_and_a_wrong_run_is_refused(journal, capsys):
    assert main(["export", "runs", str(journal["db"]), "--json"]) == 0
    listed = json.loads(capsys.readouterr().out)["runs"]
    assert [(x["id"], x["state"], x["points"]) for x in listed] == [(1, "complete", 8), (2, "interrupted", 6)]
    assert main(["export", "qif", str(journal["db"]), "--program", str(programs.path("demo")), "--run", "1",
                 "--out", str(journal["tmp"] / "x.qif")]) == 2
    assert "no run 1 of program 'demo" in capsys.readouterr().err  # run 1 is another program's
