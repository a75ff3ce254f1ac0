"""The I++ DME server on the virtual board, through its daemon, over real TCP and zenoh: the NIST
suite's command files replayed (reply shapes against its .res files), a bore measured as a lab's
CMM software would, and bad clients (a second one, one that vanishes mid-move)."""

from __future__ import annotations

import json
import socket
import sqlite3
import subprocess
import sys
import time

import numpy as np
import pytest

from microcmm import Machine
from microcmm.board import VirtualBoard, sim_config
from microcmm.board.virtual import free_port
from microcmm.fit import fit_circle
from microcmm.ippdme import grammar
from microcmm.ippdme.client import Client
from microcmm.ippdme.prg import read_entries, write_entries
from tests.host.daemon.test_daemon import spawn_daemon
from tests.host.ippdme import rig
from tests.waits import settled, still, until

# only the replay needs NIST's files; the rest of the module runs in any clone
nist = pytest.mark.skipif(not rig.SHARED.is_dir(), reason=f"no NIST I++ files at {rig.SHARED} "
                          "(../shared is the developers' material, not in a user's clone)")


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("ipp")
    path = rig.machine_file(tmp)
    m = Machine.load(path)
    cfg = sim_config(m, workpieces=rig.workpieces(m, rig.programs()), laser_noise=0.001, time_scale=5.0)
    zport, iport = free_port(), free_port()
    journal = tmp / "lab-1.db"
    with VirtualBoard(cfg) as board:
        d = spawn_daemon(board.url, zport, journal, "lab-1", "--quiet", "--machine", str(path))
        s = rig.spawn_ippd("lab-1", zport, iport, path)
        try:
            yield {"machine": m, "port": iport, "board": board, "journal": journal, "ippd": s}
        finally:
            s.kill()
            d.kill()


# ---------------------------------------------------------------- the NIST files
def shapes(lines, tag):
    """(kind, item names) of each reply of transaction ``tag``, in order (E0000 lines aside)."""
    out = []
    for line in lines:
        try:
            r = grammar.parse_response(line)
        except grammar.SyntaxFault as exc:  # only a .res can hold such a line: ours are checked by the client
            if line.startswith(tag):
                out.append(("unparsable", (str(exc),)))
            continue
        if r.tag == tag:
            out.append((r.kind, tuple(sorted(grammar.item_names(r)))))
    return out


def explain(name, cmd, ours, want, erred_before):
    """Why a transaction's replies differ from the .res, or None when the difference is unexplained."""
    ours_errors = {n for k, items in ours if k == "!" for n in items}
    command = cmd[6:]
    if command.startswith("OnMoveReportE") and ours[:len(want)] == want and all(k == "#" for k, _ in ours[len(want):]):
        return "the daemon's first report (# after its %, a multiple-shot event, §6.2.4)"
    if not want:
        return "defect: the .res has no reply for this tag"
    if "Error 0514" in ours_errors and erred_before:
        return "after an earlier error the server is in its error state (0514 until ClearAllErrors)"
    if "Error 0501" in ours_errors:
        return "unsupported command (0501): " + command.split("(")[0]
    if any(k == "unparsable" for k, _ in want):
        return "defect: the .res reply breaks the grammar of §6.1.4.2"
    if "Error 0509" in ours_errors and "R()" in command:
        return "R(): this CartCMM has no rotary table (0509)"
    if "Error 2505" in ours_errors:
        return "the stylus is fixed: a head angle other than 0 (2505)"
    if "Error 0506" in ours_errors and "CollisionVolume" in command:
        return "Tool.CollisionVolume is not described for this stylus (0506)"
    if "Error 1502" in ours_errors and "BaseTool" in command:
        return "ChangeTool(\"BaseTool\") is an error by the spec's table (§6.3.2.14)"
    if "Error 0504" in ours_errors and [s for s in ours if s != ("!", ("Error 0504",))] == want:
        return "a value outside Min…Max: clamped with warning 0504 (§6.3.6)"
    if "Error 1006" in ours_errors and name == "PtMeas.prg":
        return "no surface can sit at this nominal point: the file's own moves pass through it (1006)"
    if command.startswith("SetProp") and [x for x in want if x != ("!", ("Error 0504",))] == ours:
        return "inside this machine's Min…Max (the .res server had other limits): no warning"
    if "Error 1008" in ours_errors and "GoTo" in command:
        return "the target is outside this machine's 100 mm cube (1008)"
    if command.startswith(("EnumProp", "EnumAllProp")) and {k for k, _ in ours} <= {"&", "#", "%"}:
        return "the .res lists another server's properties"
    if command.startswith("GetXtdErrStatus"):
        return "GetXtdErrStatus lists this server's status and its latched errors (§6.3.2.10)"
    if command.startswith("StopAllDaemons") and "Error 0512" in ours_errors:
        return "StopAllDaemons with no daemon: warning 0512 (§6.3.1.4)"
    if command.startswith("GetErrorInfo") or command.startswith("GetMachineClass"):
        return "the .res answers with another server's form"
    return None


@nist
@pytest.mark.lab  # two minutes of homing and motion on the 5x board: the lab tier (CI runs it beside make test)
def test_the_nist_command_files_replay_with_the_reply_shapes_of_their_res_files(server, capsys):
    table, unexplained = [], []
    with Client("127.0.0.1", server["port"], timeout_s=120) as c:
        for prg in rig.programs():
            commands = read_entries(prg)
            exchanges = c.replay(commands, linger_s=0.05)
            res = prg.with_suffix(".res")
            want_lines = [x for x in read_entries(res) if not x.startswith("E0000")] if res.exists() else []
            got_lines = [x for ex in exchanges for x in ex.lines]
            assert not c.faults, f"{prg.name}: replies that break the grammar: {c.faults}"
            match, reasons, erred = 0, {}, False
            for ex in exchanges:
                tag = ex.command[:5]
                ours, want = shapes(got_lines, tag), shapes(want_lines, tag)
                if ours == want:
                    match += 1
                    continue
                why = explain(prg.name, ex.command, ours, want, erred)
                erred = erred or any(k == "!" and items[0] not in ("Error 0504", "Error 0512") for k, items in ours)
                if why is None:
                    unexplained.append(f"{prg.name} {ex.command!r}: ours {ours}, .res {want}")
                    why = "UNEXPLAINED"
                reasons[why] = reasons.get(why, 0) + 1
            table.append((prg.name, len(commands), match, reasons))
    with capsys.disabled():
        print("\nI++ replay: file | commands | same shape | why the others differ")
        for name, n, match, reasons in table:
            print(f"  {name} | {n} | {match} | " + "; ".join(f"{k} ×{v}" for k, v in reasons.items()))
    assert not unexplained, "\n".join(unexplained)


def test_the_command_line_replays_a_file_and_writes_its_res(server, tmp_path):
    prg, out = tmp_path / "GetDMEVersion.prg", tmp_path / "GetDMEVersion.res"
    write_entries(prg, ["00001 StartSession()", "00010 GetDMEVersion()", "09999 EndSession()"])  # NIST's file
    r = subprocess.run([sys.executable, "-m", "microcmm", "ipp", str(prg), "--server",
                        f"127.0.0.1:{server['port']}", "--out", str(out), "--json"],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    result = json.loads(r.stdout)
    assert result["commands"] == 3 and result["errors"] == 0 and not result["grammar_faults"], result
    lines = read_entries(out)
    assert lines == ["00001 &", "00001 %", "00010 &", '00010 # DMEVersion("1.4")', "00010 %", "09999 &", "09999 %"]


# ---------------------------------------------------------------- a lab's session
def test_a_bore_measured_by_eight_ptmeas_lies_on_the_ring(server, capsys):
    m, ring = server["machine"], rig.RING
    cx, cy = ring["centre"]
    z = (ring["z0"] + ring["z1"]) / 2
    lines = ["StartSession()", "Home()", 'ChangeTool("Probe1")', "SetProp(Tool.PtMeasPar.Approach(2))",
             "SetProp(Tool.PtMeasPar.Search(2))", "OnPtMeasReport(X(), Y(), Z(), IJK(), ER())",
             f"GoTo(X({cx}), Y({cy}), Z({z - 30}))", f"GoTo(X({cx}), Y({cy}), Z({z}))"]
    for k in range(8):
        a = 2 * np.pi * k / 8
        lines.append(f"PtMeas(X({cx + ring['radius'] * np.cos(a):.4f}), Y({cy + ring['radius'] * np.sin(a):.4f}), "
                     f"Z({z}), IJK({-np.cos(a):.6f}, {-np.sin(a):.6f}, 0))")
    lines += [f"GoTo(X({cx}), Y({cy}), Z({z - 30}))", "EndSession()"]
    with Client("127.0.0.1", server["port"], timeout_s=120) as c:
        exchanges = c.replay([f"{10 * (i + 1):05d} {text}" for i, text in enumerate(lines)])
    points, ijk = [], []
    for ex in exchanges:
        replies = [grammar.parse_response(x) for x in ex.lines]
        assert not [r for r in replies if r.kind == "!"], f"{ex.command}: {ex.lines}"
        if ex.command[6:].startswith("PtMeas("):
            data = [r for r in replies if r.kind == "#"]
            assert len(data) == 1, f"{ex.command}: {ex.lines}"
            data = data[0]
            v = {it.name: it.args for it in data.items}
            assert v["ER"] == (m.probe.ball_diameter / 2,)
            points.append([v["X"][0], v["Y"][0], v["Z"][0]])
            ijk.append(v["IJK"])
    P = np.array(points)  # ball centres, I++ mm: on a circle of the ring's radius less the ball's
    dev = np.hypot(P[:, 0] - cx, P[:, 1] - cy) - (ring["radius"] - m.probe.ball_diameter / 2)
    # the plant's lasers read 14-bit codes over 100 mm (6.1 µm, ±3 µm each, barely dithered by their 1 µm
    # noise) and the trigger is dated on a 5x board: ~3 µm RMS through the legs' geometry, 10.3 µm once
    # in CI; the stated U cannot bound it (the file's budget: 163 µm per point), so the plant's does
    assert np.abs(dev).max() < 0.015 and np.sqrt(np.mean(dev ** 2)) < 0.006, dev
    assert np.allclose(P[:, 2], z, atol=0.010) and np.allclose(np.linalg.norm(ijk, axis=1), 1.0)
    with sqlite3.connect(server["journal"]) as db:
        rows = db.execute("SELECT x_mm, y_mm, z_mm, cov_mm2 FROM points WHERE program = 'ippdme' "
                          "ORDER BY id DESC LIMIT 8").fetchall()
    assert len(rows) == 8  # every I++ point is in the daemon's journal like any other, with its covariance
    Q = np.array([row[:3] for row in rows])
    cov = np.array([np.array(json.loads(row[3])).reshape(3, 3) for row in rows])
    fit = fit_circle(Q, cov)
    sigma_r = float(np.sqrt(fit.cov[fit.cov_names.index("radius"), fit.cov_names.index("radius")]))
    err = fit.params["radius"] - ring["radius"]  # the surface points against the ring the plant carries
    with capsys.disabled():
        print(f"\nI++ bore: ball centres off the true circle by at most {1e3 * np.abs(dev).max():.2f} µm; "
              f"fitted diameter error {2e3 * err:+.2f} µm, stated U(k=2) {4e3 * sigma_r:.1f} µm")
    assert abs(err) <= 2 * sigma_r and abs(err) < 0.010, (err, sigma_r)


# ---------------------------------------------------------------- bad clients
def test_a_second_client_is_refused_and_a_vanished_client_stops_the_machine(server):
    board, port = server["board"], server["port"]
    with Client("127.0.0.1", port) as c:
        for line in ("00001 StartSession()", "00002 Home()", "00003 GoTo(X(0), Y(0), Z(0))"):
            assert c.transact(line).lines[-1].endswith("%")
        with socket.create_connection(("127.0.0.1", port), timeout=5) as other:  # one client at a time
            f = other.makefile("rb")
            assert f.readline() == b'E0000 ! Error(3, 0008, "Connect", "Protocol error")\r\n'
            assert f.readline() == b""  # and closed
        c.sock.sendall(b"00004 GoTo(X(0), Y(0), Z(40))\r\n")  # a 40 mm move: about 13 s at 3 mm/s
        assert c.lines(5.0) == ["00004 &"]
        moving = board.truth()["steps"]
        until(lambda: board.truth()["steps"] != moving, 10, "the 40 mm move under way")
    # the client is gone mid-move: the server sees it within 0.2 s and stops the machine
    settled(lambda: board.truth()["steps"], 3.0, 0.5, "the machine without its client")
    still(lambda: board.truth()["steps"], 2.0, "the machine without its client")
    with Client("127.0.0.1", port) as c:  # and the server listens again
        assert c.transact("00001 StartSession()").lines == ["00001 &", "00001 %"]
        ex = c.transact("00002 Get(X(), Y(), Z())")
        z = grammar.parse_response(ex.lines[1]).items[2].args[0]
        assert 0 < z < 30, ex.lines  # stopped part of the way
        assert c.transact("09999 EndSession()").lines[-1] == "09999 %"


def test_a_client_that_reconnects_at_once_is_served(server):
    """Closing and connecting again at once (a CMM program's next run) is not a second client, however
    soon the new connection comes after the old one's close."""
    for k in range(5):
        with Client("127.0.0.1", server["port"]) as c:
            assert c.transact("00001 StartSession()").lines[-1] == "00001 %", k
            assert c.transact("09999 EndSession()").lines[-1] == "09999 %", k


def test_bad_bytes_over_tcp_get_their_errors_and_the_server_serves_on(server):
    with Client("127.0.0.1", server["port"]) as c:
        assert c.transact("00001 Get(X())").lines[1] == '00001 ! Error(3, 0008, "Get", "Protocol error")'
        assert c.transact("00002 StartSession()").lines == ["00002 &", "00002 %"]
        c.sock.sendall(b"00003 Get(\x80\x00X())\r\n")
        assert c.lines(5.0)[1].startswith("00003 ! Error(3, 0007,")
        c.sock.sendall(b"00004 " + b"X" * 70_000 + b"\r\n")  # over the 65536 limit
        out = []
        while len(out) < 3:
            out += c.lines(5.0)
        assert out[1] == '00004 ! Error(2, 0000, "receive", "Buffer full")', out
        assert c.transact("00005 ClearAllErrors()").lines == ["00005 &", "00005 %"]
        assert c.transact("00006 Fly(X(3))").lines[1] == '00006 ! Error(3, 0501, "Fly", "Unsupported command")'
        assert c.transact("00007 ClearAllErrors()").lines[-1] == "00007 %"
        assert c.transact("09999 EndSession()").lines[-1] == "09999 %"
        assert not c.faults


def test_move_reports_flow_at_most_ten_a_second_during_a_goto(server):
    with Client("127.0.0.1", server["port"]) as c:
        for line in ("00001 StartSession()", "00002 Home()", "00003 GoTo(X(0), Y(0), Z(0))",
                     "E0004 OnMoveReportE(Time(0.1), Dis(0.1), X(), Y(), Z())"):
            assert c.transact(line).lines[-1].endswith("%"), line
        ex = c.transact("00005 GoTo(X(0), Y(0), Z(10))")
        reports = [grammar.parse_response(x) for x in ex.lines if x.startswith("E0004 #")]
        assert c.transact("00006 StopDaemon(E0004)").lines[-1] == "00006 %"
        zs = [r.items[2].args[0] for r in reports]
        assert 5 <= len(reports) <= 10 * ex.seconds + 2, (len(reports), ex.seconds)
        assert all(b >= a - 0.01 for a, b in zip(zs, zs[1:], strict=False)) and zs[-1] > 5, zs
        late = c.lines(0.5)
        assert not [x for x in late if x.startswith("E0004")]  # none after StopDaemon completed
        assert c.transact("09999 EndSession()").lines[-1] == "09999 %"


def test_a_collision_is_an_unsolicited_error_and_clear_all_errors_recovers(server):
    cx, cy = rig.RING["centre"]
    with Client("127.0.0.1", server["port"]) as c:
        for line in ("00001 StartSession()", "00002 Home()", f"00003 GoTo(X({cx}), Y({cy}), Z(20))"):
            assert c.transact(line).lines[-1].endswith("%"), line
        lines = c.transact(f"00004 GoTo(X({cx}), Y({cy + 15}), Z(45))").lines  # through the ring's wall
        # the fault's event and the move's end come by two zenoh keys, either first; one read returns
        # whatever has arrived, so read until both are here
        # both say collision (2504), as NIST's files answer a contact outside a probing move
        wanted = ('E0000 ! Error(3, 2504, "HealthCheck", "Collision")', '00004 ! Error(3, 2504, "GoTo", "Collision")')
        deadline = time.monotonic() + 10.0
        while not all(any(x.startswith(w) for x in lines) for w in wanted) and time.monotonic() < deadline:
            lines += c.lines(0.5)
        assert all(any(x.startswith(w) for x in lines) for w in wanted), lines
        assert c.transact("00005 GetErrStatusE()").lines[1] == "00005 # ErrStatus(1)"
        assert c.transact("00006 ClearAllErrors()").lines == ["00006 &", "00006 %"]  # the fault too
        assert c.transact(f"00007 GoTo(X({cx}), Y({cy}), Z(20))").lines == ["00007 &", "00007 %"]
        assert c.transact("09999 EndSession()").lines[-1] == "09999 %"
