"""Results leave as QIF 3.0 and as points: the document is valid against the QIF 3.0 schemas
(the JDK's validator, QifValidate.java, which checks QIF's id references too), says what the
results say (values, U, tolerances, verdicts, traceability), and the same comes back afterwards
from the journal with ``microcmm export``."""

from __future__ import annotations

import json
import re
import time
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

from microcmm import Machine, programs
from microcmm.cli import main
from microcmm.journal import Journal, Point
from microcmm.measure import evaluate, header, load, qif, replay
from microcmm.measure.kinds import KINDS
from microcmm.measure.run import FeatureResult
from tests.host.measure.qifcheck import schemas, validate

NS = {"q": qif.NS}


@pytest.fixture(scope="module")
def machine():
    return Machine.load()


def synthetic(machine, seed=1, sigma=1e-3, drop=None):
    """Results of the shipped ``kinds`` program from its nominal targets plus noise (mm), with
    tolerances on forms, an angle and a size, and ``drop`` a feature left with too few points."""
    p = load(programs.path("kinds"), machine)
    p.features[0].tolerances = {"diameter": (-0.05, 0.05), "form": (0.0, 0.02), "centre x": (-0.01, 0.001)}
    p.features[1].tolerances = {"flatness": (0.0, 0.01)}
    p.features[-1].tolerances = {"half-angle": (-0.5, 0.5)}
    rng = np.random.default_rng(seed)
    frs = []
    for f in p.features:
        P = f.points + rng.normal(0, sigma, f.points.shape)
        if f.name == drop:
            P = P[:1]
        C = np.broadcast_to(np.eye(3) * sigma**2, (len(P), 3, 3)).copy()
        fit = KINDS[f.kind].fit(P, C, f.nominal) if len(P) >= KINDS[f.kind].min_points else None
        frs.append(FeatureResult(f, P, C, len(f.points) - len(P), fit, None if fit else "too few points"))
    res = evaluate(p, frs)
    res.header = header.make(p, machine, time.time() - 60, time.time(), "A. Metrologist", "SN-0042")
    return res


def test_the_qif_document_is_valid_and_a_broken_reference_is_not(tmp_path, machine):
    xsd = schemas(tmp_path)
    good = Path(qif.write(synthetic(machine, drop="ring bore"), machine, tmp_path / "good.qif"))
    text = good.read_text()
    broken = tmp_path / "broken.qif"
    first = re.search(r"<FeatureItemId>(\d+)</FeatureItemId>", text)
    broken.write_text(text.replace(first.group(0), "<FeatureItemId>99999</FeatureItemId>", 1))
    r = validate(xsd, good, broken)
    assert f"{good}: valid" in r.stdout, r.stdout + r.stderr
    assert f"{broken}:" in r.stdout and "99999" in r.stdout, r.stdout  # the validator checks id references
    assert r.returncode == 1


def test_the_document_says_what_the_results_say(machine):
    res = synthetic(machine)
    root = qif.document(res, machine).getroot()
    find = lambda path: root.findall(path, NS)  # noqa: E731
    (cmm,) = find(".//q:MeasurementDevices/q:ParallelLinkCMM")
    assert cmm.find("q:Name", NS).text == machine.name
    assert float(find(".//q:SimpleTactileProbeSensor/q:TipEndDiameter")[0].text) == machine.probe.ball_diameter
    kinds = [e.tag.split("}")[1] for e in find(".//q:MeasuredFeatures/*")]
    assert kinds == [f"{KINDS[f.feature.kind].qif}FeatureMeasurement" for f in res.features]
    assert all(KINDS[k].qif and set(KINDS[k].qif_characteristics) <= set(KINDS[k].characteristics) for k in KINDS)
    names = {e.find("q:FeatureName", NS).text for e in find(".//q:FeatureItems/*")}
    assert names == {f.feature.name for f in res.features}
    items = {e.get("id"): e.find("q:Name", NS).text for e in find(".//q:CharacteristicItems/*")}
    measured = {}
    for m in find(".//q:CharacteristicMeasurements/*"):
        value = m.find("q:Value", NS)
        attrs = {a.get("name"): a.get("value") for a in m.findall("q:Attributes/*", NS)}
        measured[items[m.find("q:CharacteristicItemId", NS).text]] = (
            m.find("q:Status/q:CharacteristicStatusEnum", NS).text, value, attrs)
    forms = {"form", "roundness", "cylindricity", "flatness", "straightness"}
    for row in res.rows:
        key = f"{row.feature}: {row.label}"
        if row.characteristic in forms and row.tolerance is None:
            assert key not in measured  # an untoleranced form is the measured feature's Form
            continue
        status, value, attrs = measured[key]
        assert status == qif.STATUS[row.verdict], key
        assert float(value.text) == pytest.approx(row.measured, abs=1e-12), key
        if row.U95 is not None:
            assert float(value.get("combinedUncertainty")) == pytest.approx(row.U95 / 2), key  # QIF's u is k = 1
            assert attrs["expanded uncertainty U (k = 2)"].startswith(f"{row.U95:.6g}"), key
    assert measured["reference sphere: diameter"][0] == "PASS"
    assert measured["reference sphere: centre x"][0] in ("FAIL", "INDETERMINATE")
    assert measured["cone: half-angle (deg)"][1].text and "reference sphere: form" in measured
    trace = {a.get("name"): a.get("value") for a in find(".//q:MeasurementResults/q:Attributes/*")}
    assert trace["program sha256"] == res.program.sha256 and trace["machine file sha256"] == machine.sha256
    assert trace["calibration"].startswith("uncalibrated") and "ISO 14253-1" in trace["decision rule"]
    assert find(".//q:InspectionOperator/q:Name")[0].text == "A. Metrologist"
    assert find(".//q:ActualComponent/q:SerialNumber")[0].text == "SN-0042"
    assert int(root.get("idMax")) == max(int(e.get("id")) for e in root.iter() if e.get("id"))


def test_points_as_xyz_ijk_text(tmp_path, machine):
    res = synthetic(machine)
    lines = Path(qif.points_text(res, tmp_path / "p.xyz")).read_text().splitlines()
    rows = np.array([[float(v) for v in ln.split()] for ln in lines if not ln.startswith("#")])
    assert rows.shape == (sum(len(f.points) for f in res.features), 6)
    np.testing.assert_allclose(rows[:, :3], np.concatenate([f.points for f in res.features]), atol=1e-6)
    np.testing.assert_allclose(np.linalg.norm(rows[:, 3:], axis=1), 1.0, atol=1e-5)
    assert [ln[2:] for ln in lines if ln.startswith("#")][0] == "reference sphere (sphere)"


def journal_of(res, path, machine, runs=1):
    """A journal holding ``runs`` runs of the results' points, as a measurement records them."""
    with Journal(path) as j:
        for k in range(runs):
            for f in res.features:
                for P, C in zip(f.points, f.covs, strict=True):
                    j.record(Point(tuple(P + 0.01 * k), tuple(C.ravel()), "fused", machine.sha256,
                                   program=res.program.name, feature=f.feature.name))


def test_export_from_the_journal_gives_the_newest_run_again(tmp_path, machine, capsys):
    res = synthetic(machine)
    db = tmp_path / "j.db"
    journal_of(res, db, machine, runs=2)
    prog = programs.path("kinds")
    with Journal(db) as j:
        again = replay.results(load(prog, machine), j, machine, operator="B")
    centre = {r.characteristic: r.measured for r in again.rows if r.feature == "reference sphere"}
    first = {r.characteristic: r.measured for r in res.rows if r.feature == "reference sphere"}
    assert centre["centre x"] == pytest.approx(first["centre x"] + 0.01, abs=1e-9)  # the second run, not the first
    assert [len(f.points) for f in again.features] == [len(f.points) for f in res.features]
    out = tmp_path / "again.qif"
    assert main(["export", "qif", str(db), "--program", str(prog), "--out", str(out), "--serial", "SN-7",
                 "--json"]) == 0
    r = json.loads(capsys.readouterr().out)
    assert r["qif"] == str(out) and r["header"]["serial"] == "SN-7"
    assert ET.parse(out).getroot().find(".//q:ActualComponent/q:SerialNumber", NS).text == "SN-7"
    assert main(["export", "points", str(db), "--program", str(prog), "--out", str(tmp_path / "p.csv")]) == 0
    assert (tmp_path / "p.csv").read_text().startswith("feature,x_mm")
    rep = tmp_path / "rep"
    assert main(["export", "report", str(db), "--program", str(prog), "--out", str(rep)]) == 0
    md = (rep / "report.md").read_text()
    assert "**operator**" in md and "results.qif" in md and (rep / "results.qif").is_file()


def test_export_refuses_a_journal_without_the_program_or_from_another_machine_file(tmp_path, machine, capsys):
    res = synthetic(machine)
    db = tmp_path / "j.db"
    journal_of(res, db, machine)
    demo = programs.path("demo")
    assert main(["export", "qif", str(db), "--program", str(demo), "--out", str(tmp_path / "x.qif")]) == 2
    assert "no points of program 'demo: reference sphere and gauge block'" in capsys.readouterr().err
    other = tmp_path / "other.toml"
    other.write_text(Path(machine.source).read_text() + "\n# another file\n")
    assert main(["export", "qif", str(db), "--program", str(programs.path("kinds")), "--out", str(tmp_path / "x.qif"),
                 "--machine", str(other)]) == 2
    assert "give that file with --machine" in capsys.readouterr().err
    assert main(["export", "qif", str(tmp_path / "none.db"), "--program", str(demo), "--out", "x.qif"]) == 2
    assert "no such journal" in capsys.readouterr().err
