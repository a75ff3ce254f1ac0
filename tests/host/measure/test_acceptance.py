"""Acceptance tests on the virtual board, as a user runs them on a real machine: the shipped
ISO 10360 program on an uncalibrated prototype-sized machine cannot be accepted (its errors are
within the MPE, but its U is larger than the MPE: ISO 14253-1 leaves that inconclusive), a
design-sized one passes, a failed one exits non-zero; every probed point's error is covered by
the error model's prediction; the report says it all."""

from __future__ import annotations

import json

from microcmm.cli import main


def run_accept(capsys, *args, rc=0):
    assert main(["accept", "--sim", "--json", *args]) == rc
    return json.loads(capsys.readouterr().out)


def test_iso10360_on_a_prototype_sized_virtual_machine(capsys, tmp_path):
    r = run_accept(capsys, "--out", str(tmp_path), rc=1)  # not accepted: a script sees it
    (p,) = r["probing"]
    assert p["points"] == 25 and 0 < p["P_FTU_mm"] <= p["MPE_mm"] and p["verdict"] == "pass"
    assert len(r["lengths"]) == 9 and {x["repeat"] for x in r["lengths"]} == {1, 2, 3}
    for x in r["lengths"]:
        assert abs(x["error_mm"]) <= x["MPE_mm"] and abs(x["error_mm"]) <= x["U95_mm"], x
        # ISO 14253-1: the errors are inside the MPE, but U (the whole uncalibrated budget) is larger
        assert x["U95_mm"] > x["MPE_mm"] and x["verdict"] == "inconclusive", x
    pts = r["points"]
    assert pts["n"] == 25 + 9 * 2
    assert pts["mean_abs_error_mm"] < pts["thesis_mean_error_mm"]  # the thesis's validation, Table C-2
    assert pts["within_2_sigma"] >= 0.9  # the error model covers the machine's real errors
    assert r["verdict"] == "inconclusive" and r["pass"] is False
    md = (tmp_path / "acceptance.md").read_text()
    assert "Verdict: **INCONCLUSIVE**" in md and "ISO 14253-1" in md and md.count("| inconclusive |") == 9, md
    assert json.loads((tmp_path / "acceptance.json").read_text())["verdict"] == "inconclusive"


def test_a_design_sized_virtual_machine_is_an_order_better(capsys, tmp_path):
    """A machine built to the design values, accepted against a tighter MPE (a shorter program:
    12 points on the sphere, one length twice). The virtual board keeps the prototype's 14-bit
    lasers and 1 µm pre-travel, so its errors stay at micrometres, far above the design budget's
    tenths of a micrometre (the closing note of issue 8 has the figures)."""
    from microcmm.programs import path

    ISO_PROGRAM = path("iso10360")

    text = ISO_PROGRAM.read_text().replace('strategy = "iso10360-5"', 'strategy = "hemisphere"\npoints = 12')
    text = text.replace("length_repeats = 3", "length_repeats = 2").replace("mpe_probing_mm = 0.05",
                                                                         "mpe_probing_mm = 0.02")
    text = text.replace("mpe_length_a_mm = 0.1", "mpe_length_a_mm = 0.015").replace("mpe_length_k = 200.0",
                                                                                    "mpe_length_k = 1000.0")
    cut = text.index('[[derived]]\nname = "length 20 mm, y"')
    prog = tmp_path / "iso-short.toml"
    prog.write_text(text[:cut])
    r = run_accept(capsys, str(prog), "--budget", "design")
    assert r["probing"][0]["points"] == 12 and r["probing"][0]["P_FTU_mm"] < 0.02
    assert len(r["lengths"]) == 2 and r["pass"] and r["verdict"] == "pass"
    assert all(abs(x["error_mm"]) + x["U95_mm"] <= x["MPE_mm"] for x in r["lengths"]), r["lengths"]
    assert r["points"]["mean_abs_error_mm"] < 0.01  # the prototype's is tens of micrometres


def test_a_failed_acceptance_exits_non_zero(capsys, tmp_path):
    """A verdict of FAIL is an exit status of 1 (a script or CI sees it), with the result still printed."""
    from microcmm.programs import path

    text = path("iso10360").read_text().replace('strategy = "iso10360-5"', 'strategy = "hemisphere"\npoints = 6')
    text = text.replace("length_repeats = 3", "length_repeats = 1").replace("mpe_probing_mm = 0.05",
                                                                         "mpe_probing_mm = 0.00001")
    prog = tmp_path / "iso-fail.toml"
    prog.write_text(text[:text.index('[[derived]]\nname = "length 20 mm, y"')])
    assert main(["accept", "--sim", "--json", str(prog)]) == 1
    r = json.loads(capsys.readouterr().out)
    assert r["pass"] is False and r["verdict"] == "fail" and r["probing"][0]["P_FTU_mm"] > 0.00001


def test_a_calibrated_file_is_accepted_on_the_machine_it_was_calibrated_on(tmp_path):
    """`accept --sim` builds its virtual machine from the file a calibrated one was derived from (its
    record's base, when that file is unchanged), not from the calibrated geometry: the same machine."""
    from microcmm import Machine, scene
    from microcmm.calibration import io

    base = Machine.load()
    path = io.write_machine(base, tmp_path / "cal.toml", "a test", [], {"note": "a record of provenance"})
    cal = Machine.load(path)
    assert cal.calibration["base_sha256"] == base.sha256
    assert scene.as_built(cal).sha256 == base.sha256 and scene.as_built(base) is base
    (tmp_path / "cal.toml").write_text((tmp_path / "cal.toml").read_text().replace(base.source, str(tmp_path / "x")))
    assert scene.as_built(Machine.load(tmp_path / "cal.toml")).source == str(tmp_path / "cal.toml")  # no base: itself
