"""The command line, run as a user runs it: the console script, JSON output, exit codes."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from microcmm.cli import main


def run_cli(*args):
    return subprocess.run([sys.executable, "-m", "microcmm.cli", *args], capture_output=True, text=True,
                          timeout=120)


def test_workspace_json_and_plots(tmp_path):
    r = run_cli("workspace", "--json", "--no-optimise", "--out", str(tmp_path))
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert out["envelope"]["inside"]
    assert out["cube_at_envelope_centre"]["edge_mm"] > 100
    assert len(out["plots"]) == 4
    for p in out["plots"]:
        with open(p, "rb") as f:
            assert f.read(8) == b"\x89PNG\r\n\x1a\n"


def test_workspace_human_output(tmp_path, capsys):
    assert main(["workspace", "--no-optimise", "--no-plots"]) == 0
    text = capsys.readouterr().out
    assert "inside the workspace" in text and "bounded by" in text


def test_a_daemon_on_a_device_that_is_not_there_fails_at_once_in_words(capsys):
    """Not a line and then silence for ever: exit 2, the device named, the ports there are listed."""
    assert main(["daemon", "--board", "/dev/ttyACM-not-here", "--id", "nowhere"]) == 2
    err = capsys.readouterr().err
    assert "--board /dev/ttyACM-not-here: no such device" in err and "serial ports here:" in err, err


def test_inverse_refuses_unreachable_target_with_exit_2():
    r = run_cli("inverse", "14.4", "-217.7", "200")
    assert r.returncode == 2
    assert "unreachable" in r.stderr and "motor a" in r.stderr
    r = run_cli("inverse", "14.4", "-217.7", "200", "--json")
    assert r.returncode == 2 and json.loads(r.stdout)["type"] == "ReachError"


@pytest.mark.parametrize("cmd", [["forward", "300", "300", "300"], ["inverse", "14.4", "-217.7", "-9.3"]])
def test_pose_commands_json(cmd):
    r = run_cli(*cmd, "--json")
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert out["reachable"] and len(out["motor_mm"]) == 3


def test_machine_command_reports_bad_file(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("format = 'microcmm-machine/1'\nname = 'x'\n")
    r = run_cli("machine", "--machine", str(bad))
    assert r.returncode == 2 and "field 'pivots': missing" in r.stderr
    r = run_cli("machine", "--json")
    assert json.loads(r.stdout)["name"] == "prototype"


def test_proto_decode_reads_a_capture(tmp_path):
    import cmmwire

    state = {"tick": 5, "steps": [1, -2, 3], "flags": 0, "queue": 0, "segment_id": 0, "event_seq": 0}
    capture = cmmwire.encode("state", 3, state) + b"\x03garbage\x00" + cmmwire.encode("heartbeat", 0, {"nonce": 9})
    (tmp_path / "cap.bin").write_bytes(capture)
    (tmp_path / "cap.hex").write_text(capture.hex(" "))
    for args in (["cap.bin"], ["--hex", "cap.hex"]):
        r = run_cli("proto", "decode", str(tmp_path / args[-1]), *args[:-1], "--json")
        assert r.returncode == 0, r.stderr
        out = json.loads(r.stdout)
        assert [m["name"] for m in out["messages"]] == ["state", "heartbeat"]
        assert out["messages"][0]["fields"]["steps"] == [1, -2, 3] and out["rejected"] == 1
    r = run_cli("proto", "decode", str(tmp_path / "cap.bin"), "--hex")
    assert r.returncode == 2 and "not hex" in r.stderr


def test_errors_point_json_and_histograms(tmp_path):
    r = run_cli("errors", "point", "14.4", "-217.7", "-9.3", "--n", "5000", "--out", str(tmp_path), "--json")
    assert r.returncode == 0, r.stderr
    (p,) = json.loads(r.stdout)["points"]
    assert p["agree"] and len(p["am_sigma_um"]) == 3 and p["coverage_95"]["k"] == pytest.approx(2.796, abs=1e-3)
    assert open(p["plots"][0], "rb").read(4) == b"\x89PNG"


def test_errors_table8_and_agreement_human_output():
    r = run_cli("errors", "table8")
    assert r.returncode == 0 and "thesis" in r.stdout and "715.764" in r.stdout
    r = run_cli("errors", "agreement", "--points", "4", "--n", "4000", "--no-plots", "--json")
    assert r.returncode == 0 and len(json.loads(r.stdout)["points"]) == 4


def test_errors_points_csv_errors_name_the_line(tmp_path):
    good = tmp_path / "pts.csv"
    good.write_text("x_mm,y_mm,z_mm\n14.4,-217.7,-9.3\n20,-200,0\n")
    r = run_cli("errors", "points", str(good), "--n", "2000", "--json")
    assert r.returncode == 0 and len(json.loads(r.stdout)["points"]) == 2
    bad = tmp_path / "bad.csv"
    bad.write_text("x_mm,y_mm,z_mm\n14.4,-217.7,-9.3\n20,abc,0\n")
    r = run_cli("errors", "points", str(bad))
    assert r.returncode == 2 and "bad.csv:3" in r.stderr
    r = run_cli("errors", "point", "14.4", "-217.7", "-9.3", "--budget", "nope")
    assert r.returncode == 2 and "unknown budget 'nope'" in r.stderr
    r = run_cli("errors", "point", "14.4", "-217.7", "400")
    assert r.returncode == 2 and "unreachable" in r.stderr


def test_calibrate_simulate_identify_kinematic_and_use(tmp_path):
    sim = tmp_path / "sim"
    assert run_cli("calibrate", "simulate", "--out", str(sim)).returncode == 0
    r = run_cli("calibrate", "pivots", str(sim / "balls.csv"), "--json")
    assert r.returncode == 0, r.stderr
    assert set(json.loads(r.stdout)["legs"]) == {"a", "b", "c"}
    r = run_cli("calibrate", "kinematic", str(sim / "poses.csv"), "--out", str(tmp_path / "cal.toml"), "--json")
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert len(out["not_identifiable"]) == 3 and out["residual_rms_after_um"]["motor"] < 5
    r = run_cli("errors", "point", "14.4", "-217.7", "-9.3", "--machine", str(tmp_path / "cal.toml"), "--n", "2000",
                "--no-plots", "--json")
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["points"][0]["calibration_sigma_um"][0] < 20
    bad = tmp_path / "bad.csv"
    bad.write_text("leg,motor_mm,swivel,x_mm,y_mm,z_mm\nd,1,1,1,1,1\n")
    r = run_cli("calibrate", "pivots", str(bad))
    assert r.returncode == 2 and "bad.csv:2: field 'leg'" in r.stderr
